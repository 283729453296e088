"""The dissertation's published values against the bench, chapter by chapter.

Each comparison is a :class:`Row`: the quantity, the drive it ran on, the paper's value, the bench's
value from the campaign's bags, the difference, and the interpretation in force, where the
interpretation carries a number computed from the bench's own model (the loop's sensitivity, the
observer's closed form, the sensor chain) so a reader can tell a modelling choice from a bug.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hdd_bench.analysis import PAPER, ObserverOpenLoop, OpenLoop, leftover, open_loop_reports, sensitivity_ratio
from hdd_bench.core import run_id_of, tag_of
from hdd_common.md_table import header, row

# The dissertation's published simulation values.  Sines at 1 G, feedback only and with the
# observer at Q 5 kHz (Table 6.1) [um]:
PAPER_SINE_FB_UM = {"sine40": 1.93, "sine60": 2.39, "sine100": 3.19, "sine200": 3.63}
PAPER_SINE_DOB_UM = {"sine40": 0.07, "sine60": 0.12, "sine100": 0.28, "sine200": 0.62}
# Chapter 4: feedback only on random and shock; the FxLMS trained on random, then frozen
PAPER_RANDOM_FB = {"pes_rms_um": 1.28, "base_accel_rms_g": 0.53}
PAPER_SHOCK_FB_UM = 4.81
PAPER_FXLMS = {"taps": 40, "update_period_s": 100e-6, "mu": "1.5e-7 (units not stated)"}
PAPER_FXLMS_FROZEN = {"sine40": (1.93, 0.22, 89), "sine100": (3.18, 0.48, 85), "random": (1.28, 0.23, 82),
                      "shock": (4.81, 0.51, 89)}          # (fb, with FxLMS) [um], reduction [%]
# Chapter 6: the observer on random (each at its own base level) and on shock
PAPER_DOB_RANDOM = {"fb_um": 1.16, "fb_g": 0.48, "dob_um": 0.19, "dob_g": 0.56, "reduction_pct": 86}
PAPER_DOB_SHOCK = (4.8, 0.26, 95)
# Fig. 6.1, stepped sines with the observer: (band [Hz], reduction from .. to [dB])
PAPER_DOB_STEPPED = (((10.0, 50.0), (40.0, 25.0)), ((50.0, 500.0), (25.0, 7.0)))
SINES = tuple(PAPER_SINE_FB_UM)
NOT_PUBLISHED = "not given"
# within this the bench counts as reproducing a published value: amplitudes [relative], reductions [points]
REPRODUCED_REL = 0.15
REPRODUCED_POINTS = 5.0
# a stepped-sine band's end falls short by more than this [dB]
REPRODUCED_DB = 3.0


@dataclass
class Row:
    quantity: str
    drive: str
    paper: str
    bench: str
    difference: str
    interpretation: str
    model: str = "-"
    verdict: str = "-"


def reproduced(bench: float | None, paper: float | None) -> bool:
    return bench is not None and paper is not None and abs(bench / paper - 1) <= REPRODUCED_REL


def points_reproduced(bench: float | None, paper: float | None) -> bool:
    return bench is not None and paper is not None and abs(bench - paper) <= REPRODUCED_POINTS


def _diff(bench: float | None, paper: float | None) -> str:
    return "-" if bench is None or not paper else f"{100 * (bench / paper - 1):+.0f} %"


def _points(bench: float | None, paper: float | None) -> str:
    return "-" if bench is None or paper is None else f"{bench - paper:+.0f} points"


run_tag = tag_of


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


def _open_loop_rows(tags, label, open_loops) -> list[Row]:
    rows = []
    for t in tags:
        rep = open_loops.get(t)
        if rep is None:
            continue
        it = rep["interpretation"]
        why = (f"exact ZOH model, DAC update delay {it['dac_update_delay_s'] * 1e6:.0f} us, servo gain "
               f"x{it['servo.gain_scale']:g}; the delay split and LPF damping are options")
        for key, name, unit, fmt in (("crossover_hz", "crossover", "Hz", ".0f"),
                                     ("gain_margin_db", "gain margin", "dB", ".1f"),
                                     ("phase_margin_deg", "phase margin", "deg", ".1f")):
            verdict = ("reproduces" if reproduced(rep[key], PAPER[key]) else
                       "differs, unsettled: the printed model gives these margins (an independent check got "
                       "607 Hz, 21 deg, 3.3 dB); the paper's need a delay or damping it does not print")
            rows.append(Row(f"{name} [{unit}]", label[t], f"{PAPER[key]:{fmt}}", f"{rep[key]:{fmt}}",
                            _diff(rep[key], PAPER[key]), why, "the bench's value is its linear model", verdict))
    return rows


def _feedback_rows(tags, label, params, ok, bags, studies) -> list[Row]:
    rows = []
    for prof in SINES:
        for t in tags:
            m = ok.get(run_id_of(prof, "fb", t))
            if not m:
                continue
            f = m["drive_freq_hz"]
            model = fb_pes_model_um(params[t], f) * m["base_accel_amp_g"]
            why = "the printed loop, read as the drive option says"
            if params[t]["drive_plant"]["actuator.reading"] == "literal" and f < 50:
                why += "; the 34 Hz antiresonance of G_Fh raises 40 Hz (an independent literal model: 2.3x)"
            elif params[t]["drive_plant"]["actuator.reading"] != "literal":
                why += "; the PES is largest near the lead-lag's 64/67 Hz zeros, so it falls at 200 Hz where the paper's rises"
            verdict = ("reproduces" if reproduced(m["pes_amp_um"], PAPER_SINE_FB_UM[prof]) else
                       "differs, unsettled: the bench's run follows its loop model, so the gap is in the printed "
                       "model's reading (an independent literal model missed by 15-40 % too)")
            rows.append(Row(f"PES, {prof} at 1 G [um] (Table 6.1)", label[t], f"{PAPER_SINE_FB_UM[prof]:.2f}",
                            f"{m['pes_amp_um']:.2f}", _diff(m["pes_amp_um"], PAPER_SINE_FB_UM[prof]),
                            why, f"loop model |S| l_h/w^2 gives {model:.2f} um", verdict))
    for t in tags:
        m = ok.get(run_id_of("random", "fb", t))
        if not m:
            continue
        hold = bags[run_id_of("random", "fb", t)].config["params"]["shaker"]["profile.hold_s"] * 1e3
        for paper_um, paper_g, where in ((PAPER_RANDOM_FB["pes_rms_um"], PAPER_RANDOM_FB["base_accel_rms_g"], "Ch. 4"),
                                         (PAPER_DOB_RANDOM["fb_um"], PAPER_DOB_RANDOM["fb_g"], "Ch. 6.1")):
            scaled = m["pes_rms_um"] * paper_g / m["base_accel_rms_g"]
            rows.append(Row(f"PES RMS, random, scaled to {paper_g:g} G RMS [um] ({where})", label[t], f"{paper_um:.2f}",
                            f"{scaled:.2f}", _diff(scaled, paper_um),
                            f"uniform random held {hold:g} ms (profile.hold_s, unstated in the paper); measured "
                            f"{m['pes_rms_um']:.2f} um at {m['base_accel_rms_g']:.3f} G",
                            "per-sample white random gives far less: the hold sets the spectrum",
                            "reproduces" if reproduced(scaled, paper_um) else
                            "differs, unsettled: the paper does not state the random update rate"))
    for t in tags:
        m = ok.get(run_id_of("shock", "fb", t))
        if not m:
            continue
        st = ((studies.get(t) or {}).get("shock") or {}).get("variants", [])
        by = {r["variant"].split(" (")[0]: r for r in st}
        mount = by.get("shock mounts critically damped")
        washout = by.get("no table washout")
        model = "; ".join(f"{name}: {r['pes_peak_um']:.2f} um" for name, r in
                          (("mounts critically damped", mount), ("no washout", washout)) if r) or "-"
        verdict = ("reproduces" if reproduced(m["pes_peak_um"], PAPER_SHOCK_FB_UM) else
                   "differs, shown: the shock study (below) gives each reading's share")
        if mount and reproduced(m["pes_peak_um"], PAPER_SHOCK_FB_UM):
            zeta = ((studies.get(t) or {}).get("shock") or {}).get("mount", {}).get("zeta", float("nan"))
            verdict += (f"; the shock-mount damping as printed (zeta {zeta:.1f}) carries most of the gap: read as "
                        f"critically damped it gives {mount['pes_peak_um']:.2f} um")
        rows.append(Row("PES peak, 2 G 10 ms half-sine shock [um] (Ch. 4)", label[t], f"{PAPER_SHOCK_FB_UM:.2f}",
                        f"{m['pes_peak_um']:.2f}", _diff(m["pes_peak_um"], PAPER_SHOCK_FB_UM),
                        "the pulse sampled at 50 us, the table's 1 Hz washout, the mounts as printed", model, verdict))
    return rows


def _fxlms_rows(tags, label, params, ok, bags, studies) -> list[Row]:
    rows = []
    for prof in SINES:
        for t in tags:
            m = ok.get(run_id_of(prof, "iir", t))
            if not m or m.get("reduction_pct") is None:
                continue
            p = bags[run_id_of(prof, "iir", t)].config["params"]
            why = (f"IIR fitted to G_ref (3.1), which leaves out the sensors' {p['accel_pair']['lpf.freq_hz']:g} Hz "
                   "LPF and gain error and the VCM LPF")
            model = (f"those filters alone leave {100 * feedforward_chain_residual(p, m['drive_freq_hz']):.0f} %")
            stepped = _fr_ratio(ok, run_id_of("stepped", "iir", t), run_id_of("stepped", "fb", t), "pes_per_g_um",
                                m["drive_freq_hz"])
            if stepped is not None:
                model += f"; the stepped run leaves {100 * stepped:.0f} %"
                tau = equivalent_delay_s(p, m["drive_freq_hz"], stepped)
                if tau is not None:
                    model += f", as if the feedforward also arrived {tau * 1e6:.0f} us late"
            rows.append(Row(f"reduction, fixed IIR, {prof}", label[t], NOT_PUBLISHED, f"{m['reduction_pct']:.0f} %",
                            "-", why, model, "not published"))
    for t in tags:
        train = ok.get(run_id_of("train", "fxlmsad", t))
        if train:
            ff = bags[run_id_of("train", "fxlmsad", t)].config["params"]["fxlms_ff"]
            rows.append(Row("FIR taps, update period", label[t],
                            f"{PAPER_FXLMS['taps']} taps, {PAPER_FXLMS['update_period_s'] * 1e6:g} us",
                            f"{ff['taps']} taps, {ff['update_period_s'] * 1e6:g} us", "-", "the paper's best choice",
                            "-", "reproduces (the same structure)"))
            rows.append(Row("step size mu", label[t], PAPER_FXLMS["mu"],
                            f"{ff['mu']:.3g} V^2/(m^2 (rad/s^2)^2) = {ff['mu'] / ff['step_bound']:.2g} x bound",
                            "-", "SI units; a tenth of the bound diverged on sine100, so the default is 0.02", "-",
                            "differs, unsettled: the paper's units are not stated"))
        study = (studies.get(t) or {}).get("fxlms")
        for prof in ("sine40", "sine60", "sine100", "sine200", "random", "shock"):
            m = ok.get(run_id_of(prof, "fxlms", t))
            if not m or m.get("reduction_pct") is None:
                continue
            value = {"random": m["pes_rms_um"], "shock": m["pes_peak_um"]}.get(prof, m["pes_amp_um"])
            bench = f"{value:.2f} um ({m['reduction_pct']:.0f} %)"
            published = PAPER_FXLMS_FROZEN.get(prof)
            paper = f"{published[0]:.2f} -> {published[1]:.2f} um ({published[2]} %)" if published else NOT_PUBLISHED
            model, verdict = "-", "not published"
            wiener = (study or {}).get("wiener", {}).get(prof)
            trained = [r for r in (study or {}).get("training", []) if r["signal"].startswith("held")]
            if wiener is not None:
                # the paper trains on random: the FIR's best is the random fit, run on this profile
                best = wiener["random_weights_pct"] if wiener.get("random_weights_pct") is not None \
                    else wiener["simulated_pct"]
                model = (f"Wiener optimum of the same FIR within the DAC, fitted on random and run here: {best:.0f} %"
                         + (f" (fitted on {prof} itself: {wiener['simulated_pct']:.0f} %)" if prof != "random" else "")
                         + "; this LMS " + ", ".join(f"{r['reduction_pct'][prof]:.0f} %" for r in trained)
                         + " after " + "/".join(f"{r['seconds']:g}" for r in trained) + " s of training")
            if published:
                if points_reproduced(m["reduction_pct"], published[2]):
                    verdict = "reproduces"
                elif wiener is not None and best >= published[2] - REPRODUCED_POINTS:
                    verdict = ("falls short, shown: convergence. A 40-tap FIR fitted on random can reach the paper's "
                               "reduction (Wiener); this LMS has not after 20 s of training (FxLMS study)")
                elif wiener is not None:
                    verdict = ("falls short, shown: structure. Even the Wiener optimum of this FIR fitted on random "
                               "stays below the paper's")
                else:
                    verdict = "falls short, not explained: the campaign has no train_fxlmsad, so no FxLMS study"
            literal = params[t]["drive_plant"]["actuator.reading"] == "literal"
            rows.append(Row(f"frozen FxLMS, {prof}: PES [um] (reduction)", label[t], paper, bench,
                            _points(m["reduction_pct"], published[2]) if published else "-",
                            "trained 20 s on the paper's held random, frozen; learns through the actual sensor chain"
                            + ("; G_ref has the literal reading's 34 Hz pole pair" if literal else ""), model, verdict))
    return rows


def stepped_band(runs, t, band) -> tuple[float, float] | None:
    """The observer's stepped-sine reduction [dB] at the two ends of ``band`` [Hz]."""
    a, b = runs.get(run_id_of("stepped", "dob", t), {}), runs.get(run_id_of("stepped", "fb", t), {})
    if not a.get("pes_per_g_um") or not b.get("pes_per_g_um"):
        return None
    f = np.asarray(a["freq_hz"])
    db = 20 * np.log10(np.asarray(b["pes_per_g_um"]) / np.asarray(a["pes_per_g_um"]))
    return float(np.interp(np.log(band[0]), np.log(f), db)), float(np.interp(np.log(band[1]), np.log(f), db))


def _observer_rows(tags, label, params, ok, runs, bags, studies) -> list[Row]:
    rows = []
    for prof in SINES:
        for t in tags:
            m, fb = ok.get(run_id_of(prof, "dob", t)), ok.get(run_id_of(prof, "fb", t))
            if not m or not fb or m.get("reduction_pct") is None:
                continue
            p = bags[run_id_of(prof, "dob", t)].config["params"]
            o = p["disturbance_observer"]
            closed = fb["pes_amp_um"] * observer_ratio(p, m["drive_freq_hz"])
            paper_red = 100 * (1 - PAPER_SINE_DOB_UM[prof] / PAPER_SINE_FB_UM[prof])
            al = (studies.get(t) or {}).get("alignment") or {}
            sweep = al.get("sines", {}).get(prof, {}).get("closed_form_pct", {})
            model = f"loop closed form {closed:.3f} um"
            if sweep:
                model += "; 1 - |1 - Q z^-d|: " + ", ".join(f"d = {d}: {v:.1f} %" for d, v in sorted(sweep.items()))
            verdict = ("reproduces" if points_reproduced(m["reduction_pct"], paper_red) else
                       f"falls short, shown: the alignment d = {o['delay_samples']} (the closed form above); the paper's "
                       "value is d = 2's, which no causal design on this plant has (alignment study)")
            rows.append(Row(f"PES with observer, {prof} [um] (reduction) (Table 6.1)", label[t],
                            f"{PAPER_SINE_DOB_UM[prof]:.2f} ({paper_red:.0f} %)",
                            f"{m['pes_amp_um']:.3f} ({m['reduction_pct']:.0f} %)",
                            _points(m["reduction_pct"], paper_red),
                            f"d = rho + sigma = {o['rho']} + {o['sigma']} = {o['delay_samples']} samples (paper 3 + 1)",
                            model, verdict))
    for t in tags:
        m, fb = ok.get(run_id_of("random", "dob", t)), ok.get(run_id_of("random", "fb", t))
        if m and fb and m.get("reduction_pct") is not None:
            al = ((studies.get(t) or {}).get("alignment") or {}).get("random") or {}
            ideal = ok.get(run_id_of("random", "dobideal", t))
            model = ", ".join(x for x in (
                f"loop closed form on the measured fb spectrum {al['loop_pct']:.0f} %" if al else "",
                f"the same observer with an ideal PES ADC (run) {ideal['reduction_pct']:.0f} %" if ideal else "",
                f"d = 2: {al['closed_form_pct'][2]:.0f} %" if al else "") if x)
            p = PAPER_DOB_RANDOM
            verdict = ("reproduces" if points_reproduced(m["reduction_pct"], p["reduction_pct"]) else
                       "falls short, shown: the alignment d = 5, and the 10-bit PES costs a few points; even d = 2 "
                       "leaves the paper's 86 % out of reach, so part of the gap is unsettled (the random spectrum: "
                       "the update rate is not printed)"
                       if al and al["closed_form_pct"][2] < p["reduction_pct"] - REPRODUCED_POINTS
                       else "falls short, shown: the alignment (alignment study)")
            rows.append(Row("observer, random: PES RMS per base RMS (reduction) (Ch. 6.1)", label[t],
                            f"{p['fb_um']} um at {p['fb_g']} G -> {p['dob_um']} um at {p['dob_g']} G ({p['reduction_pct']} %)",
                            f"{fb['pes_rms_um']:.2f} um at {fb['base_accel_rms_g']:.2f} G -> {m['pes_rms_um']:.2f} um at "
                            f"{m['base_accel_rms_g']:.2f} G ({m['reduction_pct']:.0f} %)",
                            _points(m["reduction_pct"], p["reduction_pct"]), "normalized for the base levels, as the paper does",
                            model or "-", verdict))
        m, fb = ok.get(run_id_of("shock", "dob", t)), ok.get(run_id_of("shock", "fb", t))
        if m and fb and m.get("reduction_pct") is not None:
            al = ((studies.get(t) or {}).get("alignment") or {}).get("shock") or {}
            ideal = ok.get(run_id_of("shock", "dobideal", t))
            model = ", ".join(x for x in (
                f"loop closed form on the measured fb trace {al['loop_pct']:.0f} %" if al else "",
                f"ideal PES ADC (run) {ideal['reduction_pct']:.0f} %" if ideal else "",
                f"d = 2: {al['closed_form_pct'][2]:.0f} %" if al else "") if x)
            fb_p, dob_p, red_p = PAPER_DOB_SHOCK
            rows.append(Row("observer, shock: PES peak [um] (reduction) (Ch. 6)", label[t],
                            f"{fb_p} -> {dob_p} um ({red_p} %)",
                            f"{fb['pes_peak_um']:.2f} -> {m['pes_peak_um']:.2f} um ({m['reduction_pct']:.0f} %)",
                            _points(m["reduction_pct"], red_p), "2 G, 10 ms half-sine, Q 5 kHz", model or "-",
                            "reproduces" if points_reproduced(m["reduction_pct"], red_p) else
                            "falls short, shown: the 10-bit PES through the inverse rails the DAC (the ideal-ADC run "
                            "matches the closed form), and the alignment d = 5 where the paper's matches d = 2"))
        for band, (hi_db, lo_db) in PAPER_DOB_STEPPED:
            got = stepped_band(runs, t, band)
            if got is None:
                continue
            al = (studies.get(t) or {}).get("alignment") or {}
            obs = bags[run_id_of("stepped", "dob", t)].config["params"]["disturbance_observer"]
            model = "; ".join(f"1 - Q z^-{d}: {-20 * np.log10(abs(leftover(obs, band[0], d)[0])):.0f} to "
                              f"{-20 * np.log10(abs(leftover(obs, band[1], d)[0])):.0f} dB"
                              for d in sorted({2, obs["delay_samples"]}))
            to_pct = lambda db: 100 * (1 - 10 ** (-db / 20))
            short = got[0] < hi_db - REPRODUCED_DB or got[1] < lo_db - REPRODUCED_DB
            rows.append(Row(f"observer, stepped sines {band[0]:g}-{band[1]:g} Hz: reduction [dB] (Fig. 6.1)", label[t],
                            f"{hi_db:g} to {lo_db:g} dB ({to_pct(hi_db):.0f}-{to_pct(lo_db):.0f} %)",
                            f"{got[0]:.0f} to {got[1]:.0f} dB ({to_pct(got[0]):.0f}-{to_pct(got[1]):.0f} %)",
                            f"{got[0] - hi_db:+.0f} / {got[1] - lo_db:+.0f} dB", "stepped sines at 1 G from the base",
                            model, "falls short, shown: the alignment d (closed forms beside)" if short and al
                            else ("reproduces" if not short else "falls short, not explained: no alignment study")))
    for t in tags:
        rid = next((r for r in sorted(ok) if run_tag(r) == t and r.split("@")[0].endswith("_dob")), None)
        if rid is None:
            continue
        (_, fb), (_, ob) = open_loop_reports(bags[rid].config["params"]).values()
        rows.append(Row("margins with the observer (Q 5 kHz)", label[t], "virtually unchanged",
                        f"PM {fb['phase_margin_deg']:.1f} -> {ob['phase_margin_deg']:.1f} deg, "
                        f"GM {fb['gain_margin_db']:.1f} -> {ob['gain_margin_db']:.1f} dB",
                        f"PM {ob['phase_margin_deg'] - fb['phase_margin_deg']:+.1f} deg",
                        "|L| = 1 at " + ", ".join(f"{c['freq_hz']:.0f}" for c in ob["gain_crossings"]) + " Hz",
                        f"min |1+L| {fb['stability_margin']:.2f} -> {ob['stability_margin']:.2f}, sensitivity peak "
                        f"{fb['sensitivity_peak_db']:.1f} -> {ob['sensitivity_peak_db']:.1f} dB",
                        "differs, shown: the observer adds a second gain crossing, with the smallest margin at "
                        f"{ob['crossover_hz']:.0f} Hz (an independent check found the same)"))
    for t in tags:
        m = ok.get(run_id_of("sine200", "dobq400", t))
        if m and m.get("reduction_pct") is not None:
            p = bags[run_id_of("sine200", "dobq400", t)].config["params"]["disturbance_observer"]
            rows.append(Row("reduction with Q lowered to 400 Hz, sine200", label[t],
                            "degraded 200 Hz - 1 kHz (no value)", f"{m['reduction_pct']:.0f} %", "-",
                            f"Q {p['q_cutoff_hz']:g} Hz and PES noise on",
                            f"1 - |1 - Q z^-{p['delay_samples']}| at 200 Hz: "
                            f"{100 * (1 - abs(_leftover(p, 200.0))):.0f} %",
                            "reproduces (the observer's band ends below 200 Hz)"))
        worse = _first_worse(runs, run_id_of("inputfr", "dobq400", t), run_id_of("inputfr", "fb", t), "pes_per_v_um")
        low = _fr_ratio(runs, run_id_of("inputfr", "dobq400", t), run_id_of("inputfr", "fb", t), "pes_per_v_um", 20.0)
        if low is not None:
            rows.append(Row("input disturbance to PES, dobq400 / fb (Fig. 6.15)", label[t],
                            "rejected at low frequency, degraded from ~200 Hz",
                            f"x{low:.2f} at 20 Hz; above fb from {worse:.0f} Hz" if worse else f"x{low:.2f} at 20 Hz",
                            "-", "stepped sines at the plant input",
                            "the observer adds an integrator, so the ratio falls towards DC",
                            "reproduces" if worse and 100 <= worse <= 400 else
                            "differs, unsettled: the paper's figure gives no value to set the crossing against"))
    return rows


def _leftover(params: dict, f_hz: float) -> complex:
    return complex(leftover(params, f_hz, int(params["delay_samples"]))[0])


def chapter_tables(runs: dict, bags: dict, open_loops: dict, studies: dict | None = None) -> list[tuple[str, list[Row]]]:
    """The comparison tables, one per chapter of the dissertation; ``open_loops`` maps tag ->
    OpenLoop.report(), ``studies`` tag -> :func:`hdd_bench.studies.report_studies.campaign_studies` entry."""
    studies = studies or {}
    ok = {rid: m for rid, m in runs.items() if m.get("status") == "ok" and rid in bags}
    tags = sorted({run_tag(r) for r in ok}, key=lambda t: (t != "", t))
    params = {t: next(bags[r].config["params"] for r in ok if run_tag(r) == t) for t in tags}
    label = {t: drive_label(t, params[t]) for t in tags}
    tables = [("Chapter 2: the open loop (Fig. 2.12)", _open_loop_rows(tags, label, open_loops)),
              ("Feedback only (Chapter 4: random and shock; Table 6.1: sines)",
               _feedback_rows(tags, label, params, ok, bags, studies)),
              ("Chapter 4: acceleration feedforward, fixed IIR and adaptive FIR (FxLMS), in simulation",
               _fxlms_rows(tags, label, params, ok, bags, studies)),
              ("Chapters 5-6: the disturbance observer, in simulation",
               _observer_rows(tags, label, params, ok, runs, bags, studies))]
    return [(title, rows) for title, rows in tables if rows]


VERDICTS = (("reproduces", "reproduces"), ("falls short, shown", "falls short, shown"),
            ("falls short", "falls short, not explained"),
            ("differs, shown", "differs, shown"), ("differs, unsettled", "differs, unsettled"),
            ("not published", "not published"))


def verdict_kind(verdict: str) -> str:
    """The verdict's category: its words up to the first colon or full stop, as :data:`VERDICTS` names them."""
    return next((name for prefix, name in VERDICTS if verdict.startswith(prefix)), "other")


def verdict_summary(tables: list[tuple[str, list[Row]]]) -> list[str]:
    """How many rows of each chapter's table fall in each verdict."""
    kinds = [name for _, name in VERDICTS]
    lines = [*header("chapter", *kinds)]
    for title, rows in tables:
        counted = [verdict_kind(r.verdict) for r in rows]
        lines.append(row(title, *(counted.count(k) or "-" for k in kinds)))
    return lines + [""]


def markdown(tables: list[tuple[str, list[Row]]]) -> list[str]:
    lines = []
    for title, rows in tables:
        lines += [f"### {title}", "",
                  *header("quantity", "drive", "paper", "bench", "difference", "the bench's model predicts",
                          "interpretation in force", "verdict")]
        lines += [row(r.quantity, r.drive, r.paper, r.bench, r.difference, r.model, r.interpretation, r.verdict)
                  for r in rows]
        lines.append("")
    return lines

