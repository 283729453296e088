"""What sets the feedback-only shock peak: the same 2 G, 10 ms half-sine with one reading changed.

Each variant is a named layer of options (the table washout, the shock-mount damping, the
actuator's reaction torque on the base, the converters, where the pulse falls on the 50 us grid),
simulated in memory (:mod:`hdd_bench.run.offline`) beside the run as configured; the peak's change
says how much of it each one carries.  The PES spectrum of the event says at which frequency the
loop lets the pulse through.
"""
from __future__ import annotations

import math

import numpy as np
from scipy import signal

from hdd_bench.analysis import UM, analyze_run
from hdd_bench.run import build_run, simulate

SPECTRUM_POINTS = 1 << 18     # 0.08 Hz bins at 20 kHz


def variants(params: dict) -> dict[str, dict]:
    """Variant name -> option layer, from the run's own parameters (``params`` of a shock run)."""
    base = params["drive_plant"]
    critical = 2 * math.sqrt(base["base.k_sm"] * base["base.J_d"])
    return {
        "as configured": {},
        "no table washout (shaker.washout_hz: 0)": {"shaker": {"washout_hz": 0.0}},
        f"shock mounts critically damped (drive_plant.base.b_sm: {critical:.1f})":
            {"drive_plant": {"base.b_sm": critical}},
        "no reaction torque on the base (drive_plant.base.reaction_torque: false)":
            {"drive_plant": {"base.reaction_torque": False}},
        "ideal converters (drive_plant.adc.quantize, dac.quantize: false)":
            {"drive_plant": {"adc.quantize": False, "dac.quantize": False}},
        "pulse half a sample later on the grid (shaker.profile.start_s + Ts/2)":
            {"shaker": {"profile.start_s": params["shaker"]["profile.start_s"] + 0.5 * params["bench"]["sample_time_s"]}},
    }


def mount_mode(params: dict) -> dict:
    """The drive's rotation on its shock mounts: ``sqrt(k_sm / J_d)`` [Hz] and the damping ratio
    ``b_sm / (2 sqrt(k_sm J_d))`` [1] of the parameters as given."""
    base = params["drive_plant"]
    k, j, b = base["base.k_sm"], base["base.J_d"], base["base.b_sm"]
    return {"freq_hz": math.sqrt(k / j) / (2 * math.pi), "zeta": b / (2 * math.sqrt(k * j))}


def shock_peaks(drive: str, seed: int, params: dict) -> list[dict]:
    """Feedback-only PES peak [um] of each variant, its change against the configured run [%], and
    where the PES spectrum of the event peaks [Hz]."""
    rows = []
    ref = None
    for name, layer in variants(params).items():
        cfg = build_run("shock", "fb", drive=drive, bench={"seed": seed},
                        layers=[(f"study: {name}", layer)] if layer else [])
        bag = simulate(cfg)
        m = analyze_run(bag)
        # the whole record, zero-padded: a 0.3 s event has no room for averaged windows
        f, p = signal.periodogram(bag.signal("pes") * UM, fs=1.0 / bag.ts, nfft=SPECTRUM_POINTS)
        ref = m["pes_peak_um"] if ref is None else ref
        rows.append({"variant": name, "pes_peak_um": m["pes_peak_um"],
                     "change_pct": 100 * (m["pes_peak_um"] / ref - 1),
                     "onset_ms": cfg.params["shaker"]["profile.start_s"] * 1e3,
                     "peak_time_ms": float(np.argmax(np.abs(bag.signal("pes"))) * bag.ts * 1e3),
                     "pes_spectrum_peak_hz": float(f[1:][np.argmax(p[1:])])})
    return rows
