"""Plans: what a campaign file and a population file ask for, validated before anything runs.

Each name is loaded from its module on first use, so importing the layer costs nothing.
"""
from hdd_bench._exports import lazy_exports

_EXPORTS = {
    "check_keys": "campaign_file",
    "frozen_sets": "campaign_file",
    "load_campaign": "campaign_file",
    "name_list": "campaign_file",
    "order_by_weights": "campaign_file",
    "weights_ref": "campaign_file",
    "PlannedRun": "population_spec",
    "Population": "population_spec",
    "PopulationFile": "population_spec",
    "PopulationPlan": "population_spec",
    "PopulationSpec": "population_spec",
    "RANKED_METRICS": "population_spec",
    "draw_drive": "population_spec",
    "load_population": "population_spec",
    "nominal_designs": "population_spec",
    "parse_keep_bags": "population_spec",
    "parse_spec": "population_spec",
    "plan_population": "population_spec",
    "read_population": "population_spec",
    "BASE_PARAM_NODES": "score_suite",
    "MEASURES": "score_suite",
    "ScoreSuite": "score_suite",
    "SuiteProfile": "score_suite",
    "load_suite": "score_suite",
    "suite_hash": "score_suite",
    "MAX_POINTS": "sweeps",
    "Sweep": "sweeps",
    "parse_sweep": "sweeps",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
