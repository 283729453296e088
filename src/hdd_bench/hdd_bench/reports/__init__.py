"""Reports: the campaign and population reports, HTML, plots, generated docs.

Each name is loaded from its module on first use, so importing the layer costs nothing.
"""
from hdd_bench._exports import lazy_exports

_EXPORTS = {
    "write_report": "campaign_report",
    "generated_blocks": "docs_gen",
    "write_docs": "docs_gen",
    "observer_figures": "observer_figures",
    "bode_open_loop": "plots",
    "frequency_response_with_phase": "plots",
    "observer_tradeoff": "plots",
    "write_population_report": "population_report",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
