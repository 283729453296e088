"""Analysis of recorded samples and of the loop: metrics, the open loop, observer alignment, Wiener.

Each name is loaded from its module on first use, so importing the layer costs nothing.
"""
from hdd_bench._exports import lazy_exports

_EXPORTS = {
    "WienerProblem": "fxlms_wiener",
    "LinearLoop": "linear_loop",
    "closed_form_reduction_pct": "linear_loop",
    "controller_state_space": "linear_loop",
    "loop_report": "linear_loop",
    "tdf2_realization": "linear_loop",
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
    "controller_set_of": "metrics",
    "harmonic_phasors": "metrics",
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
