"""Reports: the campaign and population reports, HTML, plots, generated docs, the command line's
result tables.

Each name is loaded from its module on first use, so importing the layer costs nothing.
"""
from hdd_bench._exports import lazy_exports

_EXPORTS = {
    "write_report": "campaign_report",
    "consistency_lines": "consistency_report",
    "consistency_section": "consistency_report",
    "pareto_figure": "consistency_report",
    "generated_blocks": "docs_gen",
    "write_docs": "docs_gen",
    "draw_observer_figures": "observer_figures",
    "bode_open_loop": "plots",
    "loop_figure": "loop_figures",
    "frequency_response_with_phase": "plots",
    "observer_tradeoff": "plots",
    "write_population_report": "population_report",
    "leaderboard_lines": "scorecard_report",
    "scorecard_markdown": "scorecard_report",
    "write_scorecard_report": "scorecard_report",
    "sweep_figure": "sweep_figures",
    "sweep_groups": "sweep_figures",
    "sweep_section": "sweep_figures",
    "analysis_lines": "tables",
    "campaign_lines": "tables",
    "controllers_lines": "tables",
    "failed_runs": "tables",
    "iir_design_lines": "tables",
    "observer_design_lines": "tables",
    "open_loop_lines": "tables",
    "set_loop_lines": "tables",
    "population_lines": "tables",
    "robust_observer_lines": "tables",
    "run_lines": "tables",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
