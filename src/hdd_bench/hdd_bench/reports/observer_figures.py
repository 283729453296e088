"""The disturbance observer's design figures: the Q filter with the sensitivity it leaves
(|Q| and |1 - Q z^-d|), the ZPET-like inverse against the exact one (paper Fig. 5.6), and the open
loop with and without the observer (Fig. 5.11).  Drawn from a run's validated parameters, so the
report shows the design the bag recorded."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from hdd_bench.analysis import open_loop_reports
from hdd_bench.reports.plots import bode_open_loop, frequency_response_with_phase, nyquist_open_loop
from hdd_controllers.designs import observer_design


def q_responses(obs: dict, f_hz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``Q(e^jwT)`` and ``1 - Q z^-d`` of the observer keys ``obs`` at ``f_hz``."""
    from hdd_controllers.dob import q_filter
    from hdd_controllers.iir import DiscreteFilter
    ts = obs["sample_time_s"]
    q = DiscreteFilter(*q_filter(obs["q_cutoff_hz"], ts)).freqresp(f_hz, ts)
    zinv_d = np.exp(-2j * np.pi * f_hz * ts * obs["delay_samples"])
    return q, 1.0 - q * zinv_d


def draw_observer_figures(param_sets: dict[str, dict], plot_dir: Path, name: str) -> dict[str, Path]:
    """Write the three figures for one drive; ``param_sets`` maps a label (e.g. 'Q 5000 Hz') to a run's
    params, so designs with different Q share the Q plot.  Returns figure kind -> PNG path."""
    plot_dir = Path(plot_dir)
    first = next(iter(param_sets.values()))
    obs = first["disturbance_observer"]
    d = observer_design(first)
    f = np.geomspace(5.0, 0.49 / obs["sample_time_s"], 600)
    figs = {}
    figs["inverse"] = frequency_response_with_phase(
        {"exact inverse 1/G_pn": (f, 1.0 / d.nominal_response(f)),
         f"ZPET-like inverse z^d (z^-d G_pn^-1), d = {d.d}": (f, d.inverse_response(f))},
        "inverse [V/m]", f"Inverse of the nominal plant (paper Fig. 5.6), {name}", plot_dir / f"dob_inverse_{name}.png")
    curves = {}
    for label, p in param_sets.items():
        q, s = q_responses(p["disturbance_observer"], f)
        curves[f"Q, {label}"] = (f, q)
        curves[f"1 - Q z^-{p['disturbance_observer']['delay_samples']}, {label}"] = (f, s)
    figs["q_filter"] = frequency_response_with_phase(
        curves, "gain [1]", f"Q filter and the disturbance it leaves, 1 - Q z^-d ({name})",
        plot_dir / f"dob_q_filter_{name}.png")
    for label, p in param_sets.items():
        tag = f"q{p['disturbance_observer']['q_cutoff_hz']:g}"
        reports = open_loop_reports(p)
        figs[f"open_loop_{tag}"] = bode_open_loop(
            reports, plot_dir / f"dob_open_loop_{name}_{tag}.png",
            title=f"Open loop with and without the observer (paper Fig. 5.11), {name}, {label}")
        figs[f"nyquist_{tag}"] = nyquist_open_loop(
            reports, plot_dir / f"dob_nyquist_{name}_{tag}.png",
            title=f"Nyquist, with and without the observer, {name}, {label}")
    return figs
