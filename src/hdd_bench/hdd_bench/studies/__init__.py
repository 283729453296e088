"""The paper's studies: the published figures, the FxLMS, shock and robust-observer studies.

Each name is loaded from its module on first use, so importing the layer costs nothing.
"""
from hdd_bench._exports import lazy_exports

_EXPORTS = {
    "PAPER_DOB_RANDOM": "paper",
    "PAPER_DOB_SHOCK": "paper",
    "PAPER_DOB_STEPPED": "paper",
    "PAPER_FXLMS_FROZEN": "paper",
    "PAPER_SHOCK_FB_UM": "paper",
    "REPRODUCED_POINTS": "paper",
    "SINES": "paper",
    "chapter_tables": "paper",
    "drive_label": "paper",
    "fb_pes_model_um": "paper",
    "markdown": "paper",
    "run_tag": "paper",
    "verdict_summary": "paper",
    "FIGURE_GROUPS": "consistency",
    "INTERPRETATION_KEY": "consistency",
    "INTERPRETATION_KEYS": "consistency",
    "MARGIN_CRITERIA": "consistency",
    "PARETO_GROUPS": "consistency",
    "PRUNE_RESIDUAL": "consistency",
    "PUBLISHED_FIGURES": "consistency",
    "Reading": "consistency",
    "ReadingEvaluation": "consistency",
    "consistency_study": "consistency",
    "drive_yaml": "consistency",
    "evaluate_reading": "consistency",
    "figure_residuals": "consistency",
    "figures_from_runs": "consistency",
    "group_residuals": "consistency",
    "key_contributions": "consistency",
    "key_values": "consistency",
    "margins_of": "consistency",
    "reading_of": "consistency",
    "campaign_studies": "report_studies",
    "paper_sine_reductions": "report_studies",
    "DEFAULT_Q_HZ": "robust_observer",
    "MIN_PHASE_MARGIN_DEG": "robust_observer",
    "MIN_STABILITY_MARGIN": "robust_observer",
    "NOMINAL_Q_HZ": "robust_observer",
    "robust_design": "robust_observer",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
