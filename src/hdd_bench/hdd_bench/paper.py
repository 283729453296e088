"""The dissertation's published values against the bench, chapter by chapter.

Each comparison is a :class:`Row`: the quantity, the drive it ran on, the paper's value, the bench's
value from the campaign's bags, the difference, and the interpretation in force, where the
interpretation carries a number computed from the bench's own model (the loop's sensitivity, the
observer's closed form, the sensor chain) so a reader can tell a modelling choice from a bug.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from hdd_common.md_table import header, row

from .loop import PAPER, ObserverOpenLoop, OpenLoop, open_loop_reports, sensitivity_ratio
from .run_ids import run_id_of, tag_of

# Feedback only (Chapter 4) and with the observer, Q at 5 kHz (Chapter 6), sines at 1 G [um].
PAPER_SINE_FB_UM = {"sine40": 1.93, "sine60": 2.39, "sine100": 3.19, "sine200": 3.63}
PAPER_SINE_DOB_UM = {"sine40": 0.07, "sine60": 0.12, "sine100": 0.28, "sine200": 0.62}
PAPER_RANDOM_FB = {"pes_rms_um": 1.28, "base_accel_rms_g": 0.53}
PAPER_FXLMS = {"taps": 40, "update_period_s": 100e-6, "mu": "1.5e-7 (units not stated)"}
SINES = tuple(PAPER_SINE_FB_UM)
NOT_PUBLISHED = "not given"


@dataclass
class Row:
    quantity: str
    drive: str
    paper: str
    bench: str
    difference: str
    interpretation: str


def _diff(bench: float | None, paper: float | None) -> str:
    return "-" if bench is None or not paper else f"{100 * (bench / paper - 1):+.0f} %"


def _points(bench: float | None, paper: float | None) -> str:
    return "-" if bench is None or paper is None else f"{bench - paper:+.0f} points"


run_tag = tag_of
_rid = run_id_of


def drive_label(tag: str, params: dict) -> str:
    """How a table names a drive: its reading, and the campaign tag when that says more."""
    reading = params["drive_plant"]["actuator.reading"]
    return reading if tag in ("", reading) else f"{tag} ({reading})"


def fb_pes_model_um(params: dict, f_hz: float) -> float:
    """Feedback-only PES amplitude per G of base acceleration from the loop model: |S| l_h / w^2 [um/G]."""
    from hdd_shaker.profiles import G0
    s = abs(1.0 / (1.0 + OpenLoop(params["drive_plant"], params["servo"]).response(np.array([f_hz]))[0]))
    return float(s * params["drive_plant"]["actuator.l_h"] * G0 / params["shaker"]["g_radius_m"]
                 / (2 * np.pi * f_hz) ** 2 * 1e6)


def observer_ratio(params: dict, f_hz: float) -> float:
    """|PES with observer / PES without| = |1 + L_fb| / |1 + L_dob| at ``f_hz`` (the closed form)."""
    f = np.array([f_hz])
    plain = OpenLoop(params["drive_plant"], params["servo"]).response(f)
    obs = ObserverOpenLoop(params["drive_plant"], params["servo"], params["disturbance_observer"]).response(f)
    return float(sensitivity_ratio(plain, obs)[0])


def _lowpass(f_hz: float, fn_hz: float, zeta: float, order: int) -> complex:
    """The plant's own low-pass model (:func:`hdd_plant.electronics.lowpass`) at ``f_hz``."""
    from hdd_plant.electronics import lowpass
    return complex(lowpass(fn_hz, zeta, order).freqresp([f_hz])[0, 0, 0])


def feedforward_chain_residual(params: dict, f_hz: float, delay_s: float = 0.0) -> float:
    """|1 - (1 + gain error) H_acc_lpf H_vcm_lpf e^(-jw delay)|: what a feedforward fitted to G_ref
    (3.1) leaves at ``f_hz`` because G_ref does not contain the accelerometer pair's low-pass and gain
    error nor the VCM low-pass, with ``delay_s`` of latency on top."""
    a, d = params["accel_pair"], params["drive_plant"]
    h = (_lowpass(f_hz, a["lpf.freq_hz"], a["lpf.zeta"], a["lpf.order"])
         * _lowpass(f_hz, d["vcm_lpf.freq_hz"], d["vcm_lpf.zeta"], d["vcm_lpf.order"]))
    gain = 1 + 0.5 * (a["gain_error_a"] + a["gain_error_b"])
    return float(abs(1 - gain * h * np.exp(-2j * np.pi * f_hz * delay_s)))


def equivalent_delay_s(params: dict, f_hz: float, residual: float) -> float | None:
    """The latency that, with the filters of :func:`feedforward_chain_residual`, leaves ``residual``."""
    delays = np.linspace(0.0, 1e-3, 2001)
    err = np.abs([feedforward_chain_residual(params, f_hz, t) - residual for t in delays])
    i = int(np.argmin(err))
    return float(delays[i]) if err[i] < 0.02 else None


def _fr_ratio(runs: dict, rid: str, fb: str, key: str, f_hz: float) -> float | None:
    """|H_rid / H_fb| of two frequency-response runs at the grid point nearest ``f_hz``."""
    a, b = runs.get(rid, {}), runs.get(fb, {})
    if not a.get(key) or not b.get(key):
        return None
    f = np.asarray(a["freq_hz"])
    i = int(np.argmin(abs(np.log(f / f_hz))))
    return float(a[key][i] / b[key][i])


def _first_worse(runs: dict, rid: str, fb: str, key: str) -> float | None:
    """Lowest grid frequency from which on the run's response exceeds feedback only's."""
    a, b = runs.get(rid, {}), runs.get(fb, {})
    if not a.get(key) or not b.get(key):
        return None
    worse = np.asarray(a[key]) > np.asarray(b[key])
    if not worse.any():
        return None
    return float(np.asarray(a["freq_hz"])[int(np.argmax(worse))])


def chapter_tables(runs: dict, bags: dict, open_loops: dict) -> list[tuple[str, list[Row]]]:
    """The comparison tables, one per chapter; ``open_loops`` maps tag -> OpenLoop.report()."""
    ok = {rid: m for rid, m in runs.items() if m.get("status") == "ok" and rid in bags}
    tags = sorted({run_tag(r) for r in ok}, key=lambda t: (t != "", t))
    params = {t: next(bags[r].config["params"] for r in ok if run_tag(r) == t) for t in tags}
    label = {t: drive_label(t, params[t]) for t in tags}
    tables = []

    rows = []
    for t in tags:
        rep = open_loops.get(t)
        if rep is None:
            continue
        it = rep["interpretation"]
        why = (f"exact ZOH model, DAC update delay {it['dac_update_delay_s'] * 1e6:.0f} us, servo gain "
               f"x{it['servo.gain_scale']:g}; the delay split and LPF damping are options (an independent "
               "check gave 607 Hz, 21 deg, 3.3 dB)")
        for key, name, unit, fmt in (("crossover_hz", "crossover", "Hz", ".0f"),
                                     ("gain_margin_db", "gain margin", "dB", ".1f"),
                                     ("phase_margin_deg", "phase margin", "deg", ".1f")):
            rows.append(Row(f"{name} [{unit}]", label[t], f"{PAPER[key]:{fmt}}", f"{rep[key]:{fmt}}",
                            _diff(rep[key], PAPER[key]), why))
    tables.append(("Chapter 2: the open loop (Fig. 2.12)", rows))

    rows = []
    for prof in SINES:
        for t in tags:
            m = ok.get(_rid(prof, "fb", t))
            if not m:
                continue
            f = m["drive_freq_hz"]
            model = fb_pes_model_um(params[t], f) * m["base_accel_amp_g"]
            why = f"loop model |S| l_h/w^2 gives {model:.2f} um"
            if params[t]["drive_plant"]["actuator.reading"] == "literal" and f < 50:
                why += "; the 34 Hz antiresonance of G_Fh raises it (an independent literal model: 2.3x at 40 Hz)"
            elif params[t]["drive_plant"]["actuator.reading"] != "literal":
                why += "; largest near the lead-lag's 64/67 Hz zeros, so it falls at 200 Hz where the paper's rises"
            rows.append(Row(f"PES, {prof} at 1 G [um]", label[t], f"{PAPER_SINE_FB_UM[prof]:.2f}",
                            f"{m['pes_amp_um']:.2f}", _diff(m["pes_amp_um"], PAPER_SINE_FB_UM[prof]), why))
    for t in tags:
        m = ok.get(_rid("random", "fb", t))
        if not m:
            continue
        scaled = m["pes_rms_um"] * PAPER_RANDOM_FB["base_accel_rms_g"] / m["base_accel_rms_g"]
        hold = bags[_rid("random", "fb", t)].config["params"]["shaker"]["profile.hold_s"] * 1e3
        rows.append(Row("PES RMS, random, scaled to 0.53 G RMS [um]", label[t], f"{PAPER_RANDOM_FB['pes_rms_um']:.2f}",
                        f"{scaled:.2f}", _diff(scaled, PAPER_RANDOM_FB["pes_rms_um"]),
                        f"uniform random held {hold:g} ms (profile.hold_s; per-sample white gives far less); "
                        f"measured {m['pes_rms_um']:.2f} um at {m['base_accel_rms_g']:.3f} G"))
    tables.append(("Chapter 4: feedback only", rows))

    rows = []
    for prof in SINES:
        for t in tags:
            m, fb = ok.get(_rid(prof, "dob", t)), ok.get(_rid(prof, "fb", t))
            if not m or not fb or m.get("reduction_pct") is None:
                continue
            p = bags[_rid(prof, "dob", t)].config["params"]
            o = p["disturbance_observer"]
            closed = fb["pes_amp_um"] * observer_ratio(p, m["drive_freq_hz"])
            paper_red = 100 * (1 - PAPER_SINE_DOB_UM[prof] / PAPER_SINE_FB_UM[prof])
            rows.append(Row(f"PES with observer, {prof} [um] (reduction)", label[t],
                            f"{PAPER_SINE_DOB_UM[prof]:.2f} ({paper_red:.0f} %)",
                            f"{m['pes_amp_um']:.3f} ({m['reduction_pct']:.0f} %)",
                            _points(m["reduction_pct"], paper_red),
                            f"closed form |1+L_fb|/|1+L_dob| x bench fb gives {closed:.3f} um; d = rho + sigma = "
                            f"{o['rho']} + {o['sigma']} = {o['delay_samples']} samples (paper 3 + 1): |1 - Q z^-d| "
                            "sets the floor"))
    for t in tags:
        rid = next((r for r in sorted(ok) if run_tag(r) == t and r.split("@")[0].endswith("_dob")), None)
        if rid is None:
            continue
        (_, fb), (_, ob) = open_loop_reports(bags[rid].config["params"]).values()
        rows.append(Row("margins with the observer (Q 5 kHz)", label[t], "virtually unchanged",
                        f"PM {fb['phase_margin_deg']:.1f} -> {ob['phase_margin_deg']:.1f} deg, "
                        f"GM {fb['gain_margin_db']:.1f} -> {ob['gain_margin_db']:.1f} dB",
                        f"PM {ob['phase_margin_deg'] - fb['phase_margin_deg']:+.1f} deg",
                        f"the bench's observer lowers the phase margin: |L| = 1 at "
                        + ", ".join(f"{c['freq_hz']:.0f}" for c in ob["gain_crossings"])
                        + f" Hz, the smallest margin at {ob['crossover_hz']:.0f} Hz; min |1+L| "
                        f"{fb['stability_margin']:.2f} -> {ob['stability_margin']:.2f}, sensitivity peak "
                        f"{fb['sensitivity_peak_db']:.1f} -> {ob['sensitivity_peak_db']:.1f} dB"))
    for t in tags:
        m = ok.get(_rid("sine200", "dobq400", t))
        if m and m.get("reduction_pct") is not None:
            q = bags[_rid("sine200", "dobq400", t)].config["params"]["disturbance_observer"]["q_cutoff_hz"]
            rows.append(Row("reduction with Q lowered to 400 Hz, sine200", label[t],
                            "degraded 200 Hz - 1 kHz (no value)", f"{m['reduction_pct']:.0f} %", "-",
                            f"Q {q:g} Hz and PES noise on: the observer's band ends below 200 Hz"))
        worse = _first_worse(runs, _rid("inputfr", "dobq400", t), _rid("inputfr", "fb", t), "pes_per_v_um")
        low = _fr_ratio(runs, _rid("inputfr", "dobq400", t), _rid("inputfr", "fb", t), "pes_per_v_um", 20.0)
        if low is not None:
            rows.append(Row("input disturbance to PES, dobq400 / fb (Fig. 6.15)", label[t],
                            "rejected at low frequency, degraded from ~200 Hz",
                            f"x{low:.2f} at 20 Hz; above fb from {worse:.0f} Hz" if worse else f"x{low:.2f} at 20 Hz",
                            "-", "stepped sines at the plant input; the observer adds an integrator, so the ratio "
                                 "falls towards DC"))
    tables.append(("Chapters 5-6: the disturbance observer", rows))

    rows = []
    for prof in SINES:
        for t in tags:
            m = ok.get(_rid(prof, "iir", t))
            if not m or m.get("reduction_pct") is None:
                continue
            p = bags[_rid(prof, "iir", t)].config["params"]
            stepped = _fr_ratio(runs, _rid("stepped", "iir", t), _rid("stepped", "fb", t), "pes_per_g_um",
                                m["drive_freq_hz"])
            why = (f"IIR fitted to G_ref (3.1), which leaves out the sensors' {p['accel_pair']['lpf.freq_hz']:g} Hz "
                   f"LPF and gain error and the VCM LPF: these alone leave "
                   f"{100 * feedforward_chain_residual(p, m['drive_freq_hz']):.0f} %")
            if stepped is not None:
                why += f"; the stepped run leaves {100 * stepped:.0f} %"
                tau = equivalent_delay_s(p, m["drive_freq_hz"], stepped)
                if tau is not None:
                    why += f", as if the feedforward also arrived {tau * 1e6:.0f} us late"
            rows.append(Row(f"reduction, fixed IIR, {prof}", label[t], NOT_PUBLISHED, f"{m['reduction_pct']:.0f} %",
                            "-", why))
    tables.append(("Chapter 6: fixed IIR acceleration feedforward", rows))

    rows = []
    for t in tags:
        train = ok.get(_rid("train", "fxlmsad", t))
        if train:
            ff = bags[_rid("train", "fxlmsad", t)].config["params"]["fxlms_ff"]
            rows.append(Row("FIR taps, update period", label[t],
                            f"{PAPER_FXLMS['taps']} taps, {PAPER_FXLMS['update_period_s'] * 1e6:g} us",
                            f"{ff['taps']} taps, {ff['update_period_s'] * 1e6:g} us", "-", "the paper's best choice"))
            rows.append(Row("step size mu", label[t], PAPER_FXLMS["mu"],
                            f"{ff['mu']:.3g} V^2/(m^2 (rad/s^2)^2) = {ff['mu'] / ff['step_bound']:.2g} x bound",
                            "-", "SI units; a tenth of the bound diverged on sine100, so the default is 0.02"))
        for prof in SINES:
            m = ok.get(_rid(prof, "fxlms", t))
            if m and m.get("reduction_pct") is not None:
                literal = params[t]["drive_plant"]["actuator.reading"] == "literal"
                rows.append(Row(f"reduction, frozen FxLMS, {prof}", label[t], NOT_PUBLISHED,
                                f"{m['reduction_pct']:.0f} %", "-",
                                "a 40-tap FIR (4 ms) cannot follow the 34 Hz pole pair of G_ref (an independent least-squares check)"
                                if literal and m["drive_freq_hz"] < 150 else
                                "trained on random, frozen; learns through the actual sensor chain"))
    tables.append(("Chapter 6: adaptive FIR feedforward (FxLMS)", rows))
    return [(title, rows) for title, rows in tables if rows]


def markdown(tables: list[tuple[str, list[Row]]]) -> list[str]:
    lines = []
    for title, rows in tables:
        lines += [f"### {title}", "",
                  *header("quantity", "drive", "paper", "bench", "difference", "interpretation in force")]
        lines += [row(r.quantity, r.drive, r.paper, r.bench, r.difference, r.interpretation) for r in rows]
        lines.append("")
    return lines

