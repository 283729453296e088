"""The report's three studies of a campaign, one drive reading at a time, as JSON.

- ``alignment``: the observer's closed forms on the campaign's own feedback-only PES (sines, random,
  shock): ``1 - Q z^-d`` for d = 2 ... 5, the bench's exact loop ratio for its design, which ``d`` the
  paper's Table 6.1 implies, and what a design with that alignment would do to this loop;
- ``fxlms``: the Wiener optimum of the same FIR against training for 5 ... 120 s
  (:mod:`hdd_bench.studies.fxlms`);
- ``shock``: what sets the feedback-only peak (:mod:`hdd_bench.studies.shock`).

:func:`campaign_studies` writes ``studies.json`` beside the report; every number in it comes from
the campaign's bags or from runs simulated in memory with the campaign's drive and seed.
"""
from __future__ import annotations

import itertools

import numpy as np

from hdd_bench.analysis import (
    PAPER_RHO,
    PAPER_SIGMA,
    SWEEP_D,
    ObserverOpenLoop,
    OpenLoop,
    filter_leftover,
    filter_response,
    implied_alignment,
    leftover,
    sine_reduction_pct,
    spectral_ratio,
    window,
)
from hdd_bench.core import run_id_of, tag_of
from hdd_bench.run import build_run, loop_verdict
from hdd_bench.studies.fxlms import study as fxlms_study
from hdd_bench.studies.robust_observer import closed_loop
from hdd_bench.studies.shock import mount_mode, shock_peaks

# Table 6.1: feedback only and with the observer at Q 5 kHz [um], 1 G sines
PAPER_TABLE_6_1 = {40.0: (1.93, 0.07), 60.0: (2.39, 0.12), 100.0: (3.19, 0.28), 200.0: (3.63, 0.62)}
SINE_PROFILES = {40.0: "sine40", 60.0: "sine60", 100.0: "sine100", 200.0: "sine200"}
# the modelled delays tried when asking which observer design aligns by d samples, up to the
# design's own 150 us (a longer model only lengthens d) [s]
MODEL_DELAYS_S = tuple(k * 25e-6 for k in range(1, 7))
# grid of those loops' margins: the report's margins tables use 20 000 points; a design that is only
# compared here needs its sign and size, not the third digit
MARGIN_POINTS = 4000


def paper_sine_reductions() -> dict[float, float]:
    """Table 6.1 as reductions [%] by frequency [Hz]."""
    return {f: 100 * (1 - dob / fb) for f, (fb, dob) in PAPER_TABLE_6_1.items()}


def loop_ratio(params: dict):
    """``f -> (1 + L_fb) / (1 + L_dob)`` (complex) of a run's drive, servo and observer."""
    plain = OpenLoop(params["drive_plant"], params["servo"])
    observed = ObserverOpenLoop(params["drive_plant"], params["servo"], params["disturbance_observer"])

    def ratio(f_hz):
        f = np.maximum(np.asarray(f_hz, dtype=float), 1e-3)    # the loops' integrators at DC
        return (1.0 + plain.response(f)) / (1.0 + observed.response(f))
    return ratio


# What an unstable design's plant is tried with, to name the cause of each unstable closed-loop pole
# (the observer stays as designed).  The arm-bending mode's scale times these factors, smallest first:
ARM_MODE_FACTORS = (3.0, 10.0)
# the plant without its flexible modes: the arm-bending mode's gain gone, the pivot infinitely stiff
# (G_r is then the rigid body)
WITHOUT_FLEXIBLE_MODES = {"actuator.arm_mode_scale": 1e6, "actuator.k_r": 1e12}
# the lags the paper states (Sec. 2.4), each taken out of that plant: the notches, the VCM low-pass
# (moved to 1 MHz), the 40 us (the DAC updating at the sample, only the hold's own Ts/2 left)
STATED_DELAYS = (("the notches", lambda p: {"notch.freqs_hz": []}),
                 ("the VCM low-pass", lambda p: {"vcm_lpf.freq_hz": 1e6}),
                 ("the 40 us", lambda p: {"loop.delay_s": 0.5 * p["sample_time_s"], "loop.delay_includes_hold": True}))
# an unstable pole counts as the same one after a change to the plant within this much of its frequency
SAME_POLE = 0.15


def unstable_poles(params: dict) -> list[tuple[float, float]]:
    """The closed loop's poles outside the unit circle, one per complex pair: ``(|z|, frequency [Hz])``,
    the largest first, from the linearized loop of plant, servo and observer
    (:func:`hdd_bench.studies.robust_observer.closed_loop`)."""
    ts = params["drive_plant"]["sample_time_s"]
    z = np.linalg.eigvals(closed_loop(params).A)
    z = z[(np.abs(z) > 1.0) & (z.imag >= 0.0)]
    return sorted(((float(abs(p)), float(abs(np.angle(p)) / (2 * np.pi * ts))) for p in z), reverse=True)


def _with_plant(params: dict, change: dict) -> dict:
    return {**params, "drive_plant": {**params["drive_plant"], **change}}


def _keeps(pole: tuple[float, float], poles: list[tuple[float, float]]) -> tuple[float, float] | None:
    """The pole of ``poles`` that is ``pole`` after a change (the nearest within :data:`SAME_POLE` of
    its frequency, or 100 Hz), or None: the change made it stable."""
    near = [p for p in poles if abs(p[1] - pole[1]) <= max(SAME_POLE * pole[1], 100.0)]
    return min(near, key=lambda p: abs(p[1] - pole[1])) if near else None


def instability_causes(params: dict) -> list[dict]:
    """Each unstable closed-loop pole of a run's loop with its cause, found by changing the plant (the
    observer as designed) until that pole is stable:

    - ``arm_mode``: the arm-bending mode as read (``actuator.arm_mode_scale``); the smallest of the
      scales :data:`ARM_MODE_FACTORS` times it that makes the pole stable is ``stable_with``;
    - ``stated_delays``: the pole stays on the plant without its flexible modes
      (:data:`WITHOUT_FLEXIBLE_MODES`, its pole there is ``without_modes``), and that loop is stable
      once some of the lags the paper states (:data:`STATED_DELAYS`) are taken out: ``removed_by`` lists
      the smallest such sets;
    - ``flexible_modes``: it goes without the flexible modes, not with the arm mode's scale alone;
    - ``unexplained``: none of these makes it stable.
    """
    poles = unstable_poles(params)
    plant = params["drive_plant"]
    out = []
    for pole in poles:
        entry = {"radius": pole[0], "freq_hz": pole[1], "arm_mode_scale": plant["actuator.arm_mode_scale"]}
        for factor in ARM_MODE_FACTORS:
            scale = plant["actuator.arm_mode_scale"] * factor
            if _keeps(pole, unstable_poles(_with_plant(params, {"actuator.arm_mode_scale": scale}))) is None:
                out.append({**entry, "cause": "arm_mode", "stable_with": scale})
                break
        else:
            free = _with_plant(params, WITHOUT_FLEXIBLE_MODES)
            still = _keeps(pole, unstable_poles(free))
            if still is None:
                out.append({**entry, "cause": "flexible_modes"})
                continue
            removed: list[list[str]] = []
            names = [n for n, _ in STATED_DELAYS]
            for size in range(1, len(STATED_DELAYS) + 1):
                for combo in itertools.combinations(range(len(STATED_DELAYS)), size):
                    if any(set(r) <= {names[i] for i in combo} for r in removed):
                        continue            # a smaller set does it already
                    change = {}
                    for i in combo:
                        change.update(STATED_DELAYS[i][1](plant))
                    if not unstable_poles(_with_plant(free, change)):      # that loop stable: every pole
                        removed.append([names[i] for i in combo])
            out.append({**entry, "cause": "stated_delays" if removed else "unexplained",
                        "without_modes": {"radius": still[0], "freq_hz": still[1]}, "removed_by": removed})
    return out


def designs_by_alignment(drive: str, seed: int) -> dict[int, dict]:
    """For each d: the largest modelled delay (``disturbance_observer.extra_delay_s``, at most the
    design's) whose design aligns by d samples, and what it does to this drive's loop (stable or
    not by its closed-loop poles, margins; for an unstable one, each unstable pole and its cause,
    :func:`instability_causes`).  A shorter alignment needs a model with less delay than the plant
    has: that is the only way a causal eq. (5.15) gets one."""
    found: dict[int, dict] = {}
    built = {}
    for delay in MODEL_DELAYS_S:
        try:
            cfg = build_run("sine100", "dob", drive=drive, bench={"seed": seed, "allow_unstable": True},
                            layers=[("study: modelled delay", {"disturbance_observer": {"extra_delay_s": delay}})])
        except Exception:        # a delay below the hold's half sample: not a design
            continue
        obs = cfg.params["disturbance_observer"]
        stable = loop_verdict(cfg).stable
        m = ObserverOpenLoop(cfg.params["drive_plant"], cfg.params["servo"], obs).margins(MARGIN_POINTS).to_dict()
        found[int(obs["delay_samples"])] = {"extra_delay_s": delay, "rho": obs["rho"], "sigma": obs["sigma"],
                                            "stable": bool(stable), "phase_margin_deg": m["phase_margin_deg"],
                                            "stability_margin": m["stability_margin"]}
        built[int(obs["delay_samples"])] = cfg
    for d, row in found.items():
        row["unstable_poles"] = [] if row["stable"] else instability_causes(built[d].params)
    return found


def alignment_study(bags: dict, tag: str, drive: str, seed: int) -> dict | None:
    """The d-sweep on this drive's feedback-only runs of the campaign (None without an observer run)."""
    # the set and profile as the bags recorded them: a script's run ids need not say them
    rid = next((r for r in sorted(bags) if tag_of(r) == tag and bags[r].config.get("controller_set") == "dob"), None)
    if rid is None:
        return None
    params = bags[rid].config["params"]
    obs = params["disturbance_observer"]
    ratio = loop_ratio(params)
    ds = sorted(set(SWEEP_D) | {int(obs["delay_samples"])})
    out = {"design_d": int(obs["delay_samples"]), "rho": obs["rho"], "sigma": obs["sigma"],
           "paper_d": PAPER_RHO + PAPER_SIGMA, "q_cutoff_hz": obs["q_cutoff_hz"], "d": ds, "sines": {},
           "random": None, "shock": None}
    for f, prof in SINE_PROFILES.items():
        out["sines"][prof] = {"freq_hz": f, "closed_form_pct": {d: sine_reduction_pct(obs, f, d) for d in ds},
                              "loop_pct": float(100 * (1 - abs(ratio([f])[0]))),
                              "paper_pct": paper_sine_reductions()[f]}
    d_paper, worst = implied_alignment(obs, paper_sine_reductions())
    out["implied"] = {"d": d_paper, "worst_points": worst, "alignment_us": d_paper * obs["sample_time_s"] * 1e6}
    fb_random = bags.get(run_id_of("random", "fb", tag))
    if fb_random is not None:
        x = fb_random.signal("pes")[window(fb_random)]
        out["random"] = {"closed_form_pct": {d: 100 * (1 - spectral_ratio(x, fb_random.ts, lambda f, d=d: leftover(obs, f, d)))
                                             for d in ds},
                         "loop_pct": 100 * (1 - spectral_ratio(x, fb_random.ts, ratio))}
    fb_shock = bags.get(run_id_of("shock", "fb", tag))
    if fb_shock is not None:
        x = fb_shock.signal("pes")[window(fb_shock)]
        peak = float(np.max(np.abs(x)))
        out["shock"] = {"closed_form_pct": {d: 100 * (1 - float(np.max(np.abs(filter_leftover(x, obs, d)))) / peak)
                                            for d in ds},
                        "loop_pct": 100 * (1 - float(np.max(np.abs(filter_response(x, fb_shock.ts, ratio)))) / peak)}
    out["designs"] = designs_by_alignment(drive, seed)
    return out


def campaign_studies(bags: dict, params_by_tag: dict[str, dict], log=None) -> dict[str, dict]:
    """tag -> {alignment, fxlms, shock} for every drive reading of the campaign, each study where the
    campaign ran what it is about: an observer run, the FxLMS training run (``train_fxlmsad``), the
    feedback-only shock.

    The FxLMS studies need nothing from the bags, so they run in processes of their own (one per
    drive, up to the machine's cores) while this one does the rest."""
    import concurrent.futures
    import multiprocessing
    import os
    log = log or (lambda _m: None)
    out = {}
    # the paper's FxLMS setup: trained on random, then frozen (a campaign that trains the same way)
    trained = [t for t, p in params_by_tag.items() if run_id_of("train", "fxlmsad", t) in bags]
    # spawned, not forked: the caller may hold a ROS context whose threads a fork would not carry
    pool = concurrent.futures.ProcessPoolExecutor(max_workers=max(1, min(len(trained), os.cpu_count() or 1)),
                                                  mp_context=multiprocessing.get_context("spawn")) if trained else None
    try:
        fxlms = {t: pool.submit(fxlms_study, params_by_tag[t]["bench"]["drive"], params_by_tag[t]["bench"]["seed"])
                 for t in trained}
        if trained:
            log(f"fxlms study: Wiener optimum and 5-120 s of training on {len(trained)} drive reading(s)")
        for tag, params in params_by_tag.items():
            drive, seed = params["bench"]["drive"], params["bench"]["seed"]
            log(f"observer alignment and shock studies ({drive})")
            entry = {"drive": drive, "seed": seed, "alignment": alignment_study(bags, tag, drive, seed)}
            shock = bags.get(run_id_of("shock", "fb", tag))
            entry["shock"] = None if shock is None else {
                "mount": mount_mode(shock.config["params"]),
                "variants": shock_peaks(drive, seed, shock.config["params"])}
            out[tag] = entry
        for tag in params_by_tag:
            out[tag]["fxlms"] = fxlms[tag].result() if tag in fxlms else None
    finally:
        if pool is not None:
            pool.shutdown(cancel_futures=True)
    return out
