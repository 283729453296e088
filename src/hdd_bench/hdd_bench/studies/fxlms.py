"""Structure or convergence: what limits the frozen FxLMS feedforward on a drive.

Two studies, every number from runs simulated here (in memory, :mod:`hdd_bench.run.offline`: two
minutes of training would be 2 GB of bag):

- **the Wiener optimum** (:mod:`hdd_bench.analysis.fxlms_wiener`) of the same FIR (taps, update period) from
  the feedback-only run of each profile, the smallest command penalty that keeps the DAC out of
  saturation, and the same weights run frozen: what a fixed FIR of this size can do;
- **training**: the FxLMS of the bench, from zero weights, trained on the paper's held random and on
  broadband random, its weights frozen after 5, 20, 60 and 120 s and run on each profile: what this
  LMS reaches, and how fast.

Profiles: random (the paper's held random), broadband random, the four sines and the shock.
"""
from __future__ import annotations

import copy
import dataclasses
import math

import numpy as np

from hdd_bench.analysis import WienerProblem, analyze_run, reduction_pct, sine_amplitude, window
from hdd_bench.run import build_run, simulate

TRAINING_S = (5.0, 20.0, 60.0, 120.0)
# training signal -> shaker parameters (both at the profile's 0.53 G RMS)
TRAINING = {"held random (the paper's)": {"profile.kind": "random_uniform"},
            "broadband random 20 Hz - 1 kHz": {"profile.kind": "random_band"}}
EVALUATED = ("random", "random_band", "sine40", "sine60", "sine100", "sine200", "shock")
# command penalties tried, lowest first [m^2/V^2]: 0, then decades up to where the FIR does nothing
PENALTIES = (0.0,) + tuple(10.0 ** e for e in range(-16, -7))
REFINE_STEPS = 4


class FrozenRuns:
    """Runs of the frozen FxLMS on one drive with any weights: each profile's run is built and
    designed once (G_out_hat, the checks), then only its weights change."""

    def __init__(self, drive: str, seed: int):
        self.drive, self.seed = drive, seed
        self._built: dict[str, object] = {}

    def metrics(self, profile: str, weights) -> dict:
        cfg = self._built.get(profile)
        if cfg is None:
            cfg = self._built[profile] = build_run(
                profile, "fxlms", drive=self.drive, bench={"seed": self.seed},
                layers=[("study: frozen weights", {"fxlms_ff": {"weights": [0.0] * len(weights), "weights_from": ""}})])
        params = copy.deepcopy(cfg.params)
        params["fxlms_ff"]["weights"] = [float(w) for w in weights]
        return analyze_run(simulate(dataclasses.replace(cfg, params=params)))


def _ff_setup(profile: str, drive: str, seed: int) -> tuple[np.ndarray, int, int]:
    """The FIR's command-to-PES impulse response, update period and taps for ``profile``."""
    ff = build_run(profile, "fxlmsad", drive=drive, bench={"seed": seed}).params["fxlms_ff"]
    every = int(round(ff["update_period_s"] / ff["sample_time_s"]))
    return np.asarray(ff["g_out_hat.impulse"]), every, int(ff["taps"])


def predicted_pct(sol, fb_metrics: dict, ts_update: float) -> float:
    """The reduction the residual promises, in the analysis's own measure (amplitude for sines, peak
    for shock, RMS otherwise), at the update instants [%]."""
    f = fb_metrics.get("drive_freq_hz")
    if f:
        return 100 * (1 - sine_amplitude(sol.residual, f, ts_update) / sine_amplitude(sol.pes_fb, f, ts_update))
    if fb_metrics["profile"].startswith("shock"):
        return float(100 * (1 - np.max(np.abs(sol.residual)) / np.max(np.abs(sol.pes_fb))))
    return 100 * (1 - sol.rms_ratio)


def dac_limited_wiener(profile: str, frozen: FrozenRuns, fb_bag, fb_metrics: dict) -> dict:
    """The Wiener optimum for ``profile`` with the smallest command penalty whose frozen run leaves
    the DAC unsaturated (decades, then a bisection in log), run frozen."""
    h, every, taps = _ff_setup(profile, frozen.drive, frozen.seed)
    problem = WienerProblem(fb_bag.signal("base_accel_meas"), fb_bag.signal("pes_adc"), h, every, taps,
                            window(fb_bag).start)

    def attempt(lam):
        sol = problem.solve(lam)
        return sol, frozen.metrics(profile, sol.weights)

    tried = {}
    ok_lam = None
    for lam in PENALTIES:
        tried[lam] = attempt(lam)
        if tried[lam][1]["dac_saturations"] == 0:
            ok_lam = lam
            break
    if ok_lam is None:
        raise RuntimeError(f"fxlms study, {profile}: every command penalty saturates the DAC")
    i = PENALTIES.index(ok_lam)
    if i > 1:     # refine between the last saturating decade and this one
        lo, hi = math.log10(PENALTIES[i - 1]), math.log10(ok_lam)
        for _ in range(REFINE_STEPS):
            mid = 10 ** (0.5 * (lo + hi))
            tried[mid] = attempt(mid)
            if tried[mid][1]["dac_saturations"] == 0:
                hi, ok_lam = math.log10(mid), mid
            else:
                lo = math.log10(mid)
    sol, run = tried[ok_lam]
    unconstrained_sol, unconstrained_run = tried[0.0]
    ts = fb_bag.ts * every
    return {"profile": profile, "command_penalty": ok_lam, "weights": sol.weights.tolist(),
            "max_abs_weight": float(np.max(np.abs(sol.weights))),
            "predicted_pct": predicted_pct(sol, fb_metrics, ts), "simulated_pct": reduction_pct(run, fb_metrics),
            "dac_saturations": int(run["dac_saturations"]),
            "unconstrained": {"predicted_pct": predicted_pct(unconstrained_sol, fb_metrics, ts),
                              "simulated_pct": reduction_pct(unconstrained_run, fb_metrics),
                              "dac_saturations": int(unconstrained_run["dac_saturations"]),
                              "max_abs_weight": float(np.max(np.abs(unconstrained_sol.weights)))}}


def training_run(signal: dict, drive: str, seed: int, seconds: float):
    """The FxLMS from zero weights on ``signal`` (shaker parameters) for ``seconds``: snapshots only."""
    cfg = build_run("train", "fxlmsad", drive=drive, bench={"seed": seed, "duration_s": seconds},
                    layers=[("study: training signal", {"shaker": signal})])
    return simulate(cfg, keep=())


def weights_at(bag, t_s: float) -> np.ndarray:
    """The snapshot nearest ``t_s`` [s] of simulated time."""
    t = bag.weights_stamps_ns * 1e-9
    return bag.weights[int(np.argmin(np.abs(t - t_s)))]


def study(drive: str, seed: int, lengths=TRAINING_S, profiles=EVALUATED, log=None) -> dict:
    """Both studies on one drive reading with the bench seed ``seed`` (a campaign's), as JSON."""
    log = log or (lambda _m: None)
    fb_bags = {p: simulate(build_run(p, "fb", drive=drive, bench={"seed": seed}),
                           keep=("pes", "pes_adc", "base_accel", "base_accel_meas", "u_cmd")) for p in profiles}
    fb = {p: analyze_run(b) for p, b in fb_bags.items()}
    log(f"fxlms study ({drive}): Wiener optimum on {', '.join(profiles)}")
    frozen = FrozenRuns(drive, seed)
    wiener = {p: dac_limited_wiener(p, frozen, fb_bags[p], fb[p]) for p in profiles}
    random_w = wiener["random"]["weights"] if "random" in wiener else None
    if random_w is not None:
        for p in profiles:
            wiener[p]["random_weights_pct"] = reduction_pct(frozen.metrics(p, random_w), fb[p])
    training = []
    for name, sig in TRAINING.items():
        log(f"fxlms study ({drive}): {max(lengths):g} s of training on {name}")
        trained = training_run(sig, drive, seed, max(lengths))
        for t in lengths:
            w = weights_at(trained, t)
            training.append({"signal": name, "seconds": t, "max_abs_weight": float(np.max(np.abs(w))),
                             "reduction_pct": {p: reduction_pct(frozen.metrics(p, w), fb[p]) for p in profiles}})
    return {"drive": drive, "seed": seed, "profiles": list(profiles),
            "fb": {p: {k: fb[p][k] for k in ("pes_amp_um", "pes_rms_um", "pes_peak_um", "base_accel_rms_g")}
                   for p in profiles},
            "wiener": wiener, "training": training}
