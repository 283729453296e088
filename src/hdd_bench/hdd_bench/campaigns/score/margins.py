"""A set's stability margins on the scoring suite: the linear loop of its controllers' declared
models (:class:`hdd_bench.analysis.LinearLoop`) on the nominal drive and on the drawn drive with the
smallest min |1 + L|, each as designed for the suite's ``margins_profile``."""
from __future__ import annotations

import numpy as np

from hdd_bench.analysis import LinearLoop
from hdd_bench.core import RunConfig

# the coarse grid the drawn drives are screened on [points, log-spaced, 1 Hz to Nyquist]: min |1 + L|
# of these loops is a broad dip near the crossover, so the grid ranks the drives; the exact
# margins (LinearLoop.margins: 6000 points, each crossing refined) of the FxLMS's 100-state loop
# take seconds a drive, so only the CANDIDATES drives of smallest screened value get them
SCREEN_POINTS = 300
CANDIDATES = 3          # the drives of smallest screened min |1 + L| whose margins are found exactly


def loop_margins(cfg: RunConfig) -> dict:
    """Phase margin [deg], gain margin [dB], min |1 + L| [1] and where [Hz], the crossover [Hz],
    the sensitivity peak [dB] and the closed loop's largest pole radius, from :meth:`LinearLoop.margins`."""
    loop = LinearLoop(cfg.params, cfg.specs)
    m = loop.margins()
    _, radius, f_pole = loop.worst_pole()
    return {"phase_margin_deg": m.phase_margin_deg, "gain_margin_db": m.gain_margin_db,
            "stability_margin": m.stability_margin, "stability_margin_hz": m.stability_margin_hz,
            "crossover_hz": m.crossover_hz, "sensitivity_peak_db": m.sensitivity_peak_db,
            "max_pole_radius": radius, "max_pole_hz": f_pole}


def screened_margin(cfg: RunConfig) -> float:
    """min |1 + L| on a coarse log grid from 1 Hz to just below Nyquist (the screen that picks the
    drives whose margins are then found exactly)."""
    loop = LinearLoop(cfg.params, cfg.specs)
    f = np.geomspace(1.0, 0.999 * 0.5 / loop.ts, SCREEN_POINTS)
    return float(np.min(np.abs(1.0 + loop.loop_gain(f))))


def set_margins(profile: str, nominal: RunConfig | None, drawn: dict[str, RunConfig]) -> dict:
    """The margins of the nominal drive's run and of the drawn drives' runs (accepted ones only:
    a refused drive's loop is unstable and has none) on ``profile``.

    Returns ``{"declared": False, "reason": ...}`` when a controller declares no linear model;
    else ``{"declared": True, "profile", "nominal", "worst_drive"}``, the worst drive the one of
    smallest min |1 + L| (its tag under ``drive``)."""
    any_cfg = nominal or next(iter(drawn.values()), None)
    if any_cfg is None:
        return {"declared": None, "profile": profile, "reason": "no run of the margins' profile was accepted"}
    missing = [n for n, s in any_cfg.specs.items() if s.linear_model is None]
    if missing:
        return {"declared": False, "profile": profile,
                "reason": f"{', '.join(missing)} declares no linear model (ControllerSpec.linear_model)"}
    out = {"declared": True, "profile": profile, "nominal": loop_margins(nominal) if nominal is not None else None,
           "worst_drive": None}
    if drawn:
        screened = sorted((screened_margin(cfg), tag) for tag, cfg in sorted(drawn.items()))
        exact = [(m["stability_margin"], tag, m) for tag, m in
                 ((tag, loop_margins(drawn[tag])) for _, tag in screened[:CANDIDATES])]
        _, tag, m = min(exact, key=lambda x: (x[0], x[1]))
        out["worst_drive"] = {"drive": tag, **m}
    return out
