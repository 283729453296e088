"""Analysis of recorded samples and of the loop: metrics, the open loop, observer alignment, Wiener.

Each name is loaded from its module on first use, so importing the layer costs nothing.
"""
from hdd_bench._exports import lazy_exports

_EXPORTS = {
    "WienerProblem": "fxlms_wiener",
    "Margins": "loop",
    "ObserverOpenLoop": "loop",
    "OpenLoop": "loop",
    "PAPER": "loop",
    "exact_stability_margin": "loop",
    "margins": "loop",
    "open_loop_reports": "loop",
    "sensitivity_ratio": "loop",
    "METRIC_SIGNALS": "metrics",
    "UM": "metrics",
    "analyze_run": "metrics",
    "metric_topics": "metrics",
    "pair_reductions": "metrics",
    "psd": "metrics",
    "psd_summary": "metrics",
    "reduction_pct": "metrics",
    "sine_amplitude": "metrics",
    "window": "metrics",
    "PAPER_RHO": "observer_alignment",
    "PAPER_SIGMA": "observer_alignment",
    "SWEEP_D": "observer_alignment",
    "filter_leftover": "observer_alignment",
    "filter_response": "observer_alignment",
    "implied_alignment": "observer_alignment",
    "leftover": "observer_alignment",
    "sine_reduction_pct": "observer_alignment",
    "spectral_ratio": "observer_alignment",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
