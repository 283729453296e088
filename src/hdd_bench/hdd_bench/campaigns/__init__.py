"""Campaigns and populations: many runs, their summaries.

Each name is loaded from its module on first use, so importing the layer costs nothing.
"""
from hdd_bench._exports import lazy_exports

_EXPORTS = {
    "Progress": "campaign",
    "run_campaign": "campaign",
    "summarize": "campaign",
    "PopulationFile": "population",
    "draw_drive": "population",
    "execute": "population",
    "load_population": "population",
    "local_cluster": "population",
    "nominal_designs": "population",
    "read_population": "population",
    "run_population": "population",
    "summarize_population": "population",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
