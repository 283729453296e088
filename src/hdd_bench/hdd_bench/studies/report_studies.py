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


def designs_by_alignment(drive: str, seed: int) -> dict[int, dict]:
    """For each d: the largest modelled delay (``disturbance_observer.extra_delay_s``, at most the
    design's) whose design aligns by d samples, and what it does to this drive's loop (stable or
    not by its closed-loop poles, margins).  A shorter alignment needs a model with less delay than
    the plant has: that is the only way a causal eq. (5.15) gets one."""
    found: dict[int, dict] = {}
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
