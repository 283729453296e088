"""The campaign report: report.md (and report.html) with tables and figures,
every number read from the campaign's bags and its summary.json.

The comparison with the paper, chapter by chapter, is :mod:`hdd_bench.studies.paper`; this module lays
out the document and draws its figures.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from hdd_bench.analysis import OpenLoop, leftover, open_loop_reports
from hdd_bench.bags import read_run_bag
from hdd_bench.core import fb_run_id, parse_run_id, run_id_of, tag_of
from hdd_bench.reports.consistency_report import consistency_section
from hdd_bench.reports.observer_figures import draw_observer_figures
from hdd_bench.reports.plots import (
    alignment_sweep,
    bode_open_loop,
    convergence,
    pes_psd,
    pes_traces,
    training_study,
)
from hdd_bench.reports.profile_sections import profile_sections
from hdd_bench.reports.report_html import render
from hdd_bench.reports.sweep_figures import sweep_section
from hdd_bench.studies import (
    PAPER_DOB_RANDOM,
    PAPER_DOB_SHOCK,
    PAPER_DOB_STEPPED,
    PAPER_FXLMS_FROZEN,
    PAPER_SHOCK_FB_UM,
    REPRODUCED_POINTS,
    SINES,
    campaign_studies,
    chapter_tables,
    drive_label,
    markdown,
    paper_sine_reductions,
    run_tag,
    verdict_summary,
)
from hdd_common.md_table import header, row


def _fmt(x, nd=2):
    return "-" if x is None else f"{x:.{nd}f}"


def _pct(x):
    return "-" if x is None else f"{x:.0f} %"


MATRIX_PROFILES = ("sine40", "sine60", "sine100", "sine200", "random", "shock", "stepped", "inputfr")
MATRIX_SETS = ("iir", "fxlms", "dob", "dobq400", "fxlmsdob", "fxlmsad")
FR_KEYS = ("pes_per_g_um", "pes_per_v_um")


def reduction_matrix(runs: dict, labels: dict[str, str]) -> list[str]:
    """Reduction against feedback only [%], controller set x profile, one table per drive tag."""
    lines = []
    for tag, label in labels.items():
        # the paper's sets first, then any other set the campaign ran (a user's controllers)
        found = {parse_run_id(r, m.get("profile")).controller_set for r, m in runs.items()
                 if m.get("profile") and tag_of(r) == tag}
        order = list(MATRIX_SETS) + sorted(found - set(MATRIX_SETS) - {"fb"})
        profiles = [p for p in MATRIX_PROFILES if any(run_id_of(p, c, tag) in runs for c in order)]
        sets = [c for c in order if any(run_id_of(p, c, tag) in runs for p in profiles)]
        if not sets:
            continue
        lines += [f"Drive `{label}`:", "", *header("set", *profiles)]
        for c in sets:
            cells = []
            for p in profiles:
                m = runs.get(run_id_of(p, c, tag))
                cells.append("-" if m is None else (_pct(m.get("reduction_pct")) if m.get("status") == "ok"
                                                    else "failed"))
            lines.append(row(c, *cells))
        lines.append("")
    return lines


def beyond_the_paper(bags: dict) -> list[str]:
    """What the sets in the tables that the paper does not have are, from the bags' own records:
    their controllers and where each controller was declared (a user's plugin, an external node)."""
    paper = set(MATRIX_SETS) | {"fb"}
    sets: dict[str, dict] = {}
    for bag in bags.values():
        c = bag.config
        if c.get("controller_set") not in paper and c.get("controller_declarations"):
            sets.setdefault(c["controller_set"], c)
    if not sets:
        return []
    lines = ["Sets beyond the paper, as their runs recorded them:", "", *header("set", "controllers", "declared in")]
    for name, c in sorted(sets.items()):
        decl = c["controller_declarations"]
        where = "; ".join(f"{n}: {d.get('source', '?')}" for n, d in decl.items() if n != "servo")
        lines.append(row(name, " + ".join(c["controllers"]), where))
    return lines + [""]


def per_run_table(runs: dict, bags: dict, labels: dict[str, str]) -> list[str]:
    lines = header("run", "drive", "metric", "feedback only", "with controller", "reduction")
    for rid in sorted(r for r in bags if bags[r].config["controller_set"] != "fb"):
        m = runs[rid]
        fb = runs.get(fb_run_id(rid, m["profile"]))
        if not fb or fb.get("status") != "ok" or m.get("reduction_pct") is None:
            continue
        if any(m.get(k) for k in FR_KEYS):
            key = next(k for k in FR_KEYS if m.get(k))
            unit = "um/G" if key == "pes_per_g_um" else "um/V"
            metric = f"frequency response [{unit}], geometric mean over {len(m[key])} points"
            a, b = (float(np.exp(np.mean(np.log(x[key])))) for x in (fb, m))
        elif m.get("pes_rro_um") is not None:       # runout: the repeatable PES at the spindle harmonics
            metric, a, b = "repeatable PES RMS [um]", fb["pes_rro_um"], m["pes_rro_um"]
        elif m.get("pes_amp_um") is not None:
            metric, a, b = "PES amplitude [um]", fb["pes_amp_um"], m["pes_amp_um"]
        elif m["profile"].startswith("shock"):
            metric, a, b = "PES peak [um]", fb["pes_peak_um"], m["pes_peak_um"]
        else:
            metric, a, b = "PES RMS [um] per base RMS [G]", fb["pes_rms_um"] / fb["base_accel_rms_g"], \
                m["pes_rms_um"] / m["base_accel_rms_g"]
        lines.append(row(rid, labels[run_tag(rid)], metric, f"{a:.3f}", f"{b:.3f}", _pct(m["reduction_pct"])))
    return lines + [""]


def open_loop_section(params: dict[str, dict], labels: dict[str, str], fig_dir: Path) -> tuple[list[str], dict]:
    """The open loop of each drive in the campaign (from the bags' own parameters)."""
    loops = {}
    for tag, p in params.items():
        ol = OpenLoop(p["drive_plant"], p["servo"])
        loops[labels[tag]] = (ol, ol.report())
    png = bode_open_loop(loops, fig_dir / "open_loop_bode.png")
    lines = ["## Open loop (Fig. 2.12)", "",
             "The margins are the smallest over every crossing (python-control's choice; each crossing is "
             "found on the exact response); a negative gain margin is a gain decrease that destabilizes.", "",
             *header("drive", "crossover [Hz]", "phase margin [deg]", "gain margin [dB]",
                     "gain decrease to instability [dB]", "min |1+L|", "sensitivity peak [dB]",
                     "DAC update delay [us]", "servo gain scale")]
    for label, (_, rep) in loops.items():
        it = rep["interpretation"]
        lines.append(row(label, f"{rep['crossover_hz']:.1f}", f"{rep['phase_margin_deg']:.1f}",
                         f"{rep['gain_margin_db']:.2f}", _fmt(rep["lower_gain_margin_db"]),
                         f"{rep['stability_margin']:.3f}", f"{rep['sensitivity_peak_db']:.1f}",
                         f"{it['dac_update_delay_s'] * 1e6:.1f}", f"{it['servo.gain_scale']:g}"))
    lines += ["", f"![open loop]({png.relative_to(fig_dir.parent)})", ""]
    return lines, {tag: loops[labels[tag]][1] for tag in params}


def margins_table(loops: dict[str, dict[str, tuple[object, dict]]]) -> list[str]:
    """Margins of the feedback-only loop and the observer loop of each design, every crossing listed."""
    lines = header("design", "loop", "phase margin [deg] at [Hz]", "gain margin [dB] at [Hz]", "min |1+L|",
                   "sensitivity peak [dB]", "gain crossings [Hz]", "phase crossings [Hz]")
    for design, reports in loops.items():
        for loop, (_, r) in reports.items():
            lines.append(row(design, loop, f"{r['phase_margin_deg']:.1f} at {r['crossover_hz']:.0f}",
                             f"{r['gain_margin_db']:.2f} at {r['phase_crossover_hz']:.0f}",
                             f"{r['stability_margin']:.3f}", f"{r['sensitivity_peak_db']:.1f}",
                             ", ".join(f"{c['freq_hz']:.0f}" for c in r["gain_crossings"]),
                             ", ".join(f"{c['freq_hz']:.0f}" for c in r["phase_crossings"])))
    return lines + [""]


def observer_section(bags: dict, labels: dict[str, str], out: Path) -> list[str]:
    """Q filter, inverse and open loop of every observer design the campaign ran, per drive."""
    lines = []
    for tag, label in labels.items():
        designs = {}
        for rid in sorted(bags):
            b = bags[rid]
            if run_tag(rid) == tag and "disturbance_observer" in b.config["controllers"]:
                p = b.config["params"]
                designs.setdefault(f"Q {p['disturbance_observer']['q_cutoff_hz']:g} Hz", p)
        if not designs:
            continue
        figs = draw_observer_figures(designs, out / "figures", label.split()[0] if not tag else tag)
        rows = [row(q, p["disturbance_observer"]["rho"], p["disturbance_observer"]["sigma"],
                    p["disturbance_observer"]["delay_samples"]) for q, p in designs.items()]
        lines += [f"Drive `{label}`:", "", *header("design", "rho", "sigma", "d"), *rows, ""]
        lines += margins_table({q: open_loop_reports(p) for q, p in designs.items()})
        lines += [f"![observer {kind} {label}]({png.relative_to(out)})" + "\n" for kind, png in figs.items()]
    if lines:
        lines = ["## Disturbance observer design (Figs. 5.6, 5.11)", "",
                 "Below its bandwidth the observer leaves |1 - Q z^-d| of the feedback-only PES: d samples of delay "
                 "and the Q filter's lag set the floor, which the Q-filter figure shows directly.", ""] + lines
    return lines


def observer_dac_section(runs: dict, bags: dict) -> list[str]:
    """Where the observer's DAC saturations come from: the same runs with the servo ADC ideal, and
    runs with no disturbance at all, with and without PES noise (every number from the bags)."""
    rows = []
    for rid in sorted(bags):
        b = bags[rid]
        observed = "disturbance_observer" in b.config["controllers"]
        if runs[rid].get("status") != "ok" or not (observed or b.config["controllers"] == ["servo"]):
            continue
        p = b.config["params"]
        plant = p["drive_plant"]
        q = p["disturbance_observer"]["q_cutoff_hz"] if observed else None
        rows.append((rid, q, plant["adc.quantize"], plant["pes.noise_rms_m"], runs[rid]))
    ideal = [r for r in rows if not r[2] and r[1] is not None]
    quiet = [r for r in rows if r[0].startswith("quiet_")]
    if not ideal and not quiet:
        return []
    profiles = {bags[r[0]].config["profile"] for r in ideal + quiet}
    shown = [r for r in rows if bags[r[0]].config["profile"] in profiles and not tag_of(r[0])]
    bits = next(iter(bags.values())).config["params"]["drive_plant"]["adc.bits"]
    def saturations(which):
        return sum(int(m.get("dac_saturations") or 0) for rid, q, quant, noise, m in shown if which(q, quant, noise))
    fb_sat = saturations(lambda q, quant, noise: q is None)
    obs_sat = saturations(lambda q, quant, noise: q is not None and quant and noise == 0)
    ideal_sat = saturations(lambda q, quant, noise: q is not None and not quant)
    lines = ["## The observer and the DAC", "",
             f"In the runs below the DAC saturated on {obs_sat} samples with the observer and a quantized PES, "
             f"{ideal_sat} with the same observer and an ideal servo ADC, and {fb_sat} with feedback alone. The same "
             "runs with an ideal servo ADC (`drive_plant.adc.quantize: false`, set `dobideal`) and runs with no disturbance "
             f"at all (profile `quiet`), with and without PES noise, show what does it: the {bits}-bit PES (one count is "
             f"{pes_count_um(bags):.3f} um) and any PES noise pass through the inverse's "
             "differentiators, which Q passes up to near Nyquist.", "",
             *header("run", "Q [Hz]", "servo ADC", "PES noise [um RMS]", "DAC saturations", "PES amplitude [um]",
                     "PES RMS [um]", "PES peak [um]")]
    for rid, q, quant, noise, m in sorted(shown, key=lambda r: (bags[r[0]].config["profile"], r[0])):
        lines.append(row(rid, "-" if q is None else f"{q:g}", f"{bits} bit" if quant else "ideal", f"{noise * 1e6:g}",
                         m.get("dac_saturations", "-"), _fmt(m.get("pes_amp_um"), 3), _fmt(m.get("pes_rms_um"), 3),
                         _fmt(m.get("pes_peak_um"), 3)))
    return lines + [""]


def pes_count_um(bags: dict) -> float:
    """One count of the servo ADC in micrometres of PES: span / 2^bits / k_pes (the first bag's drive)."""
    plant = next(iter(bags.values())).config["params"]["drive_plant"]
    return plant["adc.span_v"] / 2 ** plant["adc.bits"] / plant["pes.k_pes"] * 1e6


def fxlms_section(runs: dict, bags: dict, out: Path) -> list[str]:
    trained = [rid for rid in sorted(bags) if bags[rid].config["controller_set"] == "fxlmsad"]
    if not trained:
        return []
    lines = ["## FxLMS adaptation", "",
             *header("run", "taps", "update period [us]", "step bound", "mu used", "fraction",
                     "PES RMS over the analysed window [um]", "weights within 10 % of final from [s]")]
    for rid in trained:
        ff = bags[rid].config["params"]["fxlms_ff"]
        settle = (runs[rid].get("fxlms_weights") or {}).get("settling_time_s")
        fraction = ff["mu"] / ff["step_bound"] if ff["step_bound"] else float("nan")
        lines.append(row(rid, ff["taps"], f"{ff['update_period_s'] * 1e6:g}", f"{ff['step_bound']:.4g}",
                         f"{ff['mu']:.4g}", f"{fraction:.3g}", _fmt(runs[rid].get("pes_rms_um"), 3),
                         _fmt(settle, 3)))
    lines += ["", "Step sizes in V^2/(m^2 (rad/s^2)^2): PES in m, base acceleration in rad/s^2, command in V.", ""]
    groups = {}
    for rid in trained:
        groups.setdefault(runs[rid]["profile"], []).append(rid)
    for prof, rids in groups.items():
        png = convergence({rid: (bags[rid].signal("pes"), bags[rid].ts, bags[rid].weights_stamps_ns * 1e-9,
                                 bags[rid].weights) for rid in rids},
                          f"FxLMS from zero weights, {prof}: PES and weights", out / "figures" / f"fxlms_{prof}.png",
                          window_s=0.05 if bags[rids[0]].status.get("sim_time_s", 0) > 5 else 0.01)
        lines += [f"![FxLMS {prof}]({png.relative_to(out)})", ""]
    return lines


def alignment_figure(al: dict, runs: dict, bags: dict, tag: str, label: str, out: Path) -> Path:
    """1 - Q z^-d over frequency for each d, with Table 6.1, Fig. 6.1's band ends, and this campaign's
    observer runs (sines and the stepped sine)."""
    rid = next(r for r in sorted(bags) if tag_of(r) == tag and bags[r].config.get("controller_set") == "dob")
    obs = bags[rid].config["params"]["disturbance_observer"]
    f = np.geomspace(10.0, 2000.0, 300)
    curves = {f"1 - Q z^-{d}" + (" (the bench's design)" if d == al["design_d"] else ""):
              (f, -20 * np.log10(np.abs(leftover(obs, f, d)))) for d in al["d"]}
    to_db = lambda pct: -20 * np.log10(1 - np.asarray(pct) / 100)
    paper = paper_sine_reductions()
    points = {"paper, Table 6.1": (list(paper), to_db(list(paper.values())))}
    bands = [(b, v) for b, v in PAPER_DOB_STEPPED]
    points["paper, Fig. 6.1 band ends"] = ([x for b, _ in bands for x in b], [x for _, v in bands for x in v])
    sines = [(m["drive_freq_hz"], m["reduction_pct"]) for p in SINES if (m := runs.get(run_id_of(p, "dob", tag)))
             and m.get("reduction_pct") is not None]
    if sines:
        points["bench, sine runs"] = ([s[0] for s in sines], to_db([s[1] for s in sines]))
    a, b = runs.get(run_id_of("stepped", "dob", tag), {}), runs.get(run_id_of("stepped", "fb", tag), {})
    if a.get("pes_per_g_um") and b.get("pes_per_g_um"):
        points["bench, stepped run"] = (a["freq_hz"],
                                        20 * np.log10(np.asarray(b["pes_per_g_um"]) / np.asarray(a["pes_per_g_um"])))
    name = tag or label.split()[0]
    return alignment_sweep(curves, points, f"Observer reduction and its alignment d, Q {obs['q_cutoff_hz']:g} Hz ({label})",
                           out / "figures" / f"dob_alignment_{name}.png")


def alignment_section(studies: dict, labels: dict[str, str], runs: dict, bags: dict, out: Path) -> list[str]:
    """The observer's d-sweep against the paper and the bench, per drive (:mod:`hdd_bench.studies.report_studies`)."""
    lines = []
    for tag, label in labels.items():
        al = (studies.get(tag) or {}).get("alignment")
        if not al:
            continue
        png = alignment_figure(al, runs, bags, tag, label, out)
        sines = list(al["sines"])
        cols = [*sines] + [c for c in ("random", "shock") if al.get(c)]
        designs = al.get("designs", {})

        def cells(get):
            return [_pct(get(c)) for c in cols]
        lines += [f"Drive `{label}` (Q {al['q_cutoff_hz']:g} Hz; random and shock from this campaign's feedback-only "
                  "runs):", "", *header("alignment", *cols, "a design that aligns by d (modelled delay, rho + sigma)",
                                        "that loop on this drive")]
        for d in al["d"]:
            des = designs.get(d)
            what = [w for w, hit in (("the bench's design", d == al["design_d"]),
                                     ("the paper's rho + sigma", d == al["paper_d"]),
                                     ("what Table 6.1 implies", d == al["implied"]["d"])) if hit]
            name = f"1 - Q z^-{d}" + (f" ({', '.join(what)})" if what else "")

            def closed(c, d=d):
                return (al["sines"][c] if c in al["sines"] else al[c])["closed_form_pct"][d]
            lines.append(row(name, *cells(closed),
                             f"{des['extra_delay_s'] * 1e6:.0f} us ({des['rho']} + {des['sigma']})" if des else "-",
                             design_loop_text(des) if des else "-"))
        lines.append(row(f"the bench's loop, exact (d = {al['design_d']})",
                         *cells(lambda c: al["sines"][c]["loop_pct"] if c in al["sines"] else al[c]["loop_pct"]), "-", "-"))
        lines.append(row("the paper", *cells(lambda c: al["sines"][c]["paper_pct"] if c in al["sines"] else
                                              {"random": PAPER_DOB_RANDOM["reduction_pct"], "shock": PAPER_DOB_SHOCK[2]}[c]),
                         "rho + sigma = 3 + 1", "-"))
        imp = al["implied"]
        lines += ["", f"The paper's Table 6.1 matches d = {imp['d']} ({imp['alignment_us']:.0f} us) to within "
                  f"{imp['worst_points']:.1f} points at all four frequencies. The bench's causal design of eq. (5.15) "
                  f"needs d = rho + sigma = {al['rho']} + {al['sigma']} = {al['design_d']}; an observer aligned by fewer "
                  "samples must model less delay than the plant has. " + causes_text(designs, al["design_d"])
                  + " The default design stays causal; `disturbance_observer.alignment_extra_samples` (off at 0) runs a "
                  "longer alignment as a what-if, and a shorter one cannot be offered.", "",
                  f"![observer alignment {label}]({png.relative_to(out)})", ""]
    if lines:
        lines = ["## Why the observer falls short: the alignment d", "",
                 "Below its bandwidth the observer leaves 1 - Q z^-d of the feedback-only PES, whatever the servo. "
                 "Reductions [%]: sines from the closed form at the drive frequency, random from the measured "
                 "feedback-only PES spectrum weighted by |1 - Q z^-d|^2, shock from the measured feedback-only trace "
                 "filtered by 1 - Q z^-d. The exact loop ratio (1 + L_fb) / (1 + L_dob) of the bench's design is "
                 "the row below the sweep; the tests check both against simulated runs.", ""] + lines
    return lines


CAUSE_WORDS = {"arm_mode": "the arm-bending mode as read", "stated_delays": "the delays the paper states",
               "flexible_modes": "the flexible modes (pivot and arm bending together)",
               "unexplained": "none of the readings tried"}


def pole_cause_text(p: dict) -> str:
    """One unstable closed-loop pole and its cause, from :func:`hdd_bench.studies.report_studies.instability_causes`."""
    pole = f"pole |z| {p['radius']:.4f} at {p['freq_hz']:.0f} Hz"
    if p["cause"] == "arm_mode":
        return (f"{pole}: {CAUSE_WORDS['arm_mode']} (x{p['arm_mode_scale']:g}); stable with x{p['stable_with']:g}")
    if p["cause"] == "stated_delays":
        w = p["without_modes"]
        sets = " or ".join(" and ".join(s) for s in p["removed_by"])
        return (f"{pole}: {CAUSE_WORDS['stated_delays']} (the notches, the VCM low-pass, the 40 us): without the "
                f"flexible modes it stays (|z| {w['radius']:.4f} at {w['freq_hz']:.0f} Hz), and goes once {sets} "
                "are taken out")
    return f"{pole}: {CAUSE_WORDS[p['cause']]}"


def design_loop_text(des: dict) -> str:
    """A design's loop on this drive: stable with its margins, or unstable with each pole's cause."""
    text = ("stable" if des["stable"] else "unstable") + (f", PM {des['phase_margin_deg']:.1f} deg, "
                                                          f"min |1+L| {des['stability_margin']:.3f}")
    poles = des.get("unstable_poles") or []
    if not des["stable"] and not poles:
        text += "; refused by the bench's check: its slowest poles do not decay within the horizon"
    return text + "".join(f"; {pole_cause_text(p)}" for p in poles)


def causes_text(designs: dict, design_d: int) -> str:
    """What makes each shorter alignment unstable, said from the computed causes: per cause, the d it
    holds for and the pole's frequencies."""
    by: dict[str, list] = {}
    for d, des in sorted(designs.items()):
        if d < design_d and not des["stable"]:
            for p in des.get("unstable_poles") or []:
                by.setdefault(p["cause"], []).append((d, p))
    if not by:
        return ""
    parts = []
    for cause, found in by.items():
        ds = sorted({d for d, _ in found})
        freqs = sorted({round(p["freq_hz"], -1) for _, p in found})
        what = CAUSE_WORDS[cause]
        if cause == "arm_mode":
            what += (f" (x{found[0][1]['arm_mode_scale']:g}; stable at "
                     + ", ".join(f"x{p['stable_with']:g} for d = {d}" for d, p in sorted(found, key=lambda x: x[0])) + ")")
        parts.append(f"{what}: d = {', '.join(str(d) for d in ds)} (closed-loop poles near "
                     + " and ".join(f"{f:.0f}" for f in freqs) + " Hz)")
    return ("What makes each shorter alignment unstable on this plant: " + "; ".join(parts)
            + ". Each cause is found by changing the plant until that pole is stable, the observer as designed "
            "(the last column).")


def fxlms_study_section(studies: dict, labels: dict[str, str], runs: dict, out: Path) -> list[str]:
    """The Wiener optimum of the FIR against the frozen LMS, and the training study, per drive."""
    lines = []
    for tag, label in labels.items():
        st = (studies.get(tag) or {}).get("fxlms")
        if not st:
            continue
        lines += [f"Drive `{label}`, the same FIR (40 taps at 100 us) on each profile:", "",
                  *header("profile", "frozen LMS, this campaign (20 s of training)", "Wiener within the DAC, predicted",
                          "Wiener within the DAC, run frozen", "command penalty [m^2/V^2]", "max |w*| [V/(rad/s^2)]",
                          "Wiener unconstrained, predicted / run (DAC saturations)", "w* fitted on random, run here")]
        for prof in st["profiles"]:
            w = st["wiener"][prof]
            lms = runs.get(run_id_of(prof, "fxlms", tag), {}).get("reduction_pct")
            u = w["unconstrained"]
            lines.append(row(prof, _pct(lms), _pct(w["predicted_pct"]), _pct(w["simulated_pct"]),
                             f"{w['command_penalty']:.2g}", f"{w['max_abs_weight']:.3g}",
                             f"{_pct(u['predicted_pct'])} / {_pct(u['simulated_pct'])} ({u['dac_saturations']})",
                             _pct(w.get("random_weights_pct"))))
        lines += ["", "Training from zero weights, then frozen and run on each profile (reduction against feedback "
                  "only):", "", *header("training signal", "seconds", *st["profiles"], "max |w| [V/(rad/s^2)]")]
        for r in st["training"]:
            lines.append(row(r["signal"], f"{r['seconds']:g}", *[_pct(r["reduction_pct"][p]) for p in st["profiles"]],
                             f"{r['max_abs_weight']:.3g}"))
        lines += ["", fxlms_verdict(st, runs.get(run_id_of("random", "fxlms", tag), {}).get("reduction_pct")), ""]
        shown = ("random", "sine40", "shock")
        series = {}
        for r in st["training"]:
            for p in shown:
                t, pct = series.setdefault(f"{r['signal'].split(' (')[0]}, {p}", ([], []))
                t.append(r["seconds"])
                pct.append(r["reduction_pct"][p])
        ceilings = {p: st["wiener"][p].get("random_weights_pct", st["wiener"][p]["simulated_pct"]) for p in shown}
        png = training_study(series, ceilings, f"FxLMS: reduction after training, and the Wiener optimum ({label})",
                             out / "figures" / f"fxlms_training_{tag or label.split()[0]}.png")
        lines += [f"![FxLMS training {label}]({png.relative_to(out)})", ""]
    if lines:
        lines = ["## Why the FxLMS falls short: structure or convergence?", "",
                 "The Wiener optimum w* is the least-squares FIR of the same taps and update period for the measured "
                 "base acceleration and feedback-only PES, through the same command-to-PES path the LMS uses; a "
                 "penalty on the command's energy keeps it inside the DAC's range (the smallest that leaves the DAC "
                 "unsaturated, found by running it). Every run here is simulated in memory with the campaign's drive "
                 "and seed.", ""] + lines
    return lines


def fxlms_verdict(st: dict, lms_random: float | None) -> str:
    """One sentence from the study's own numbers: on random, is the frozen LMS limited by the FIR or
    by how far it trained?"""
    wiener = st["wiener"].get("random")
    held = {r["seconds"]: r["reduction_pct"]["random"] for r in st["training"] if r["signal"].startswith("held")}
    if wiener is None or not held or lms_random is None:
        return ""
    longest = max(held)
    paper = PAPER_FXLMS_FROZEN["random"][2]
    best = wiener["simulated_pct"]
    if best < paper - REPRODUCED_POINTS:
        cause = (f"structure: even the Wiener optimum of this FIR stays below the paper's {paper} %"
                 + ("" if best - lms_random <= REPRODUCED_POINTS else ", and this LMS does not reach that optimum either"))
    elif best - lms_random > REPRODUCED_POINTS:
        cause = ("convergence: the FIR could reach the paper's reduction"
                 + (", and this LMS gets closer the longer it trains" if held[longest] > lms_random
                    else ", and longer training does not close the gap at this step size"))
    else:
        cause = "neither: the LMS is at what a FIR of this size can do"
    return (f"Verdict on random: the frozen LMS gives {lms_random:.0f} %, the same FIR at its Wiener optimum within "
            f"the DAC {best:.0f} %, and this LMS after {longest:g} s of training {held[longest]:.0f} %; the limit is "
            f"{cause}.")


def shock_section(studies: dict, labels: dict[str, str]) -> list[str]:
    lines = []
    for tag, label in labels.items():
        st = (studies.get(tag) or {}).get("shock")
        if not st:
            continue
        rows, mount = st["variants"], st["mount"]
        lines += [f"Drive `{label}`, feedback only:", "",
                  *header("reading", "PES peak [um]", "change", "peak at [ms]", "PES spectrum peaks at [Hz]")]
        lines += [row(r["variant"], f"{r['pes_peak_um']:.3f}", f"{r['change_pct']:+.1f} %", f"{r['peak_time_ms']:.2f}",
                      f"{r['pes_spectrum_peak_hz']:.1f}") for r in rows]
        biggest = max(rows[1:], key=lambda r: abs(r["change_pct"]))
        first = rows[0]
        grid = next((r for r in rows if "grid" in r["variant"]), None)
        lines += ["", f"The peak comes {first['peak_time_ms'] - first['onset_ms']:.1f} ms after the pulse's onset: the "
                  "PES follows the pulse itself, whose energy the loop lets through where the PES spectrum peaks "
                  f"({first['pes_spectrum_peak_hz']:.0f} Hz). The drive turns on its shock mounts at "
                  f"{mount['freq_hz']:.0f} Hz with a damping ratio of {mount['zeta']:.1f} as printed"
                  + (", overdamped: no resonance" if mount["zeta"] > 1 else "")
                  + f". Of the readings, the {biggest['variant'].split(' (')[0]} moves the peak most "
                  f"({biggest['change_pct']:+.1f} %)"
                  + (f"; where the pulse falls on the 50 us grid moves it {grid['change_pct']:+.1f} %" if grid else "")
                  + ".", ""]
    if lines:
        lines = ["## Shock: what sets the peak", "",
                 "The 2 G, 10 ms half-sine with one reading changed at a time (each a named option), simulated in "
                 f"memory beside the run as configured. The paper gives {PAPER_SHOCK_FB_UM} um feedback only.", ""] + lines
    return lines


def figures_section(runs: dict, bags: dict, labels: dict[str, str], out: Path) -> list[str]:
    """The paper's figures the sections by profile do not draw, per drive: the feedback-only PES of
    the four 1 G sines together, and the base acceleration's PSD on random."""
    fig_dir = out / "figures"
    lines = []
    for tag, label in labels.items():
        name = tag or next(iter(label.split()))
        rids = [r for r in bags if run_tag(r) == tag]

        def pick(profile, fb_only=False):
            return [r for r in rids if runs[r].get("profile") == profile
                    and (not fb_only or bags[r].config["controller_set"] == "fb")]
        sines = {r: (bags[r].signal("pes"), bags[r].ts) for p in SINES for r in pick(p, fb_only=True)}
        if len(sines) > 1:
            png = pes_traces(sines, f"PES, feedback only, 1 G sines ({label})", fig_dir / f"pes_sines_{name}.png",
                             last_s=0.05)
            lines += [f"![PES sines {label}]({png.relative_to(out)})", ""]
        rnd = {r: bags[r] for r in sorted(pick("random"))}
        if rnd:
            png = pes_psd({r: (b.signal("base_accel"), b.ts) for r, b in rnd.items()},
                          f"Base angular acceleration PSD, random ({label})",
                          fig_dir / f"psd_base_random_{name}.png", unit="(rad/s^2)")
            lines += [f"![base PSD]({png.relative_to(out)})", ""]
    return ["## Figures", "", "PES traces, PSDs and frequency responses of every run are in the sections by profile "
            "above; these are the paper's figures beside them.", ""] + lines if lines else []


def seconds_text(seconds: float) -> str:
    """A wall time as a person reads it, short runs to the hundredth: ``0.24 s``, ``42.1 s``,
    ``3 min 20 s``, ``5 h 07 min``."""
    if seconds < 10:
        return f"{seconds:.2f} s"
    if seconds < 60:
        return f"{seconds:.1f} s"
    s = int(round(seconds))
    return f"{s // 60} min {s % 60:02d} s" if s < 3600 else f"{s // 3600} h {s % 3600 // 60:02d} min"


def wall_time_text(runs: dict, wall: dict) -> str:
    """The header's wall time: the runs' own, as their bags record it, and the last campaign's."""
    recorded = [m["wall_s"] for m in runs.values() if m.get("wall_s") is not None]
    text = "Wall time: " + (f"runs {seconds_text(sum(recorded))} in all (from their bags"
                            + (f"; {len(recorded)} of {len(runs)} record one" if len(recorded) < len(runs) else "")
                            + ")" if recorded else "not in these bags")
    if wall.get("campaign_runs") is not None:
        text += f"; the last campaign invocation {seconds_text(wall['campaign_runs'])} in `{wall.get('mode', '?')}` mode"
    return text + "."


def paper_chapter(runs: dict, bags: dict, labels: dict[str, str], params: dict, open_loops: dict, out: Path,
                  log=None) -> list[str]:
    """The comparison with the dissertation and its studies, where the folder holds the paper's
    runs (those :func:`hdd_bench.studies.chapter_tables` compares: ``sine40_fb``, ``random_dob``,
    ...); ``[]`` for a folder of other runs."""
    if not chapter_tables(runs, bags, {}, {}):       # the open loop aside, nothing the paper has
        return []
    studies = campaign_studies(bags, params, log=log)
    (out / "studies.json").write_text(json.dumps(studies, indent=1, default=float) + "\n")
    lines = ["## Paper against bench", "",
             "The paper's published value, the bench's from this folder's bags, the difference, what the "
             "bench's own model predicts, and the interpretation in force. The verdict says whether the bench "
             "reproduces the paper (within 15 % or 5 points), falls short for a reason the bench shows (the "
             "studies below), or differs for a reason the printed dissertation cannot settle. Only the paper's "
             "runs found here are compared.", ""]
    tables = chapter_tables(runs, bags, open_loops, studies)
    lines += verdict_summary(tables) + markdown(tables)
    lines += ["## Reduction against feedback only", "",
              "Sines: amplitude at the drive frequency; random: RMS per base RMS; shock: peak; stepped and "
              "inputfr: geometric mean of the frequency-response ratio over the grid.", ""]
    lines += reduction_matrix(runs, labels) + beyond_the_paper(bags) + ["Per run:", ""] + \
        per_run_table(runs, bags, labels)
    lines += observer_dac_section(runs, bags)
    lines += alignment_section(studies, labels, runs, bags, out)
    lines += fxlms_section(runs, bags, out)
    lines += fxlms_study_section(studies, labels, runs, out)
    lines += shock_section(studies, labels)
    lines += consistency_section(runs, bags, labels, params, open_loops, out, log=log)
    lines += figures_section(runs, bags, labels, out)
    return lines


def write_report(out: Path, bags_read: dict | None = None, log=None) -> Path:
    """Write ``out/report.md`` and ``out/report.html`` from ``out/summary.json`` and the bags
    (``bags_read``: bags already read, by run id).

    The report holds, for any folder of runs: the failed runs and refused bags, a section per
    profile (:mod:`hdd_bench.reports.profile_sections`), the open loop of each drive, the observer
    designs run, the sweeps (:mod:`hdd_bench.reports.sweep_figures`) and every run's metrics; and
    where the paper's runs are there, the comparison with the paper and its studies
    (:func:`paper_chapter`)."""
    out = Path(out)
    summary = json.loads((out / "summary.json").read_text())
    runs = summary["runs"]
    cache = bags_read or {}
    bags = {rid: cache.get(m["bag"]) or read_run_bag(out / m["bag"]) for rid, m in runs.items()
            if m.get("status") == "ok"}
    failed = {rid: m for rid, m in runs.items() if m.get("status") != "ok"}
    refused = [rid for rid, m in failed.items() if (m.get("run_status") or {}).get("cause") == "unreadable"]
    lines = [f"# Campaign `{summary['campaign']}`", "", summary.get("description", "").strip(), "",
             f"bench version {summary.get('version', '?')}, configuration hash `{summary.get('config_hash', '-')}`, "
             f"{len(runs)} runs, {len(runs) - len(failed)} ok, {len(failed)} failed"
             + (f" ({len(refused)} of them bags that could not be read)" if refused else "") + ". "
             + wall_time_text(runs, summary.get("wall_s") or {}), ""]
    if failed:
        lines += ["## Failed runs and refused bags", "",
                  "The rest of the report leaves them out; a refused bag's status says why it could not be read.", "",
                  *header("run", "status", "samples")] + [row(rid, m.get("status"), m.get("samples", "-"))
                                                          for rid, m in failed.items()] + [""]
    tags = sorted({run_tag(r) for r in bags}, key=lambda t: (t != "", t))
    params = {t: next(bags[r].config["params"] for r in sorted(bags) if run_tag(r) == t) for t in tags}
    labels = {t: drive_label(t, params[t]) for t in tags}
    paper = []
    if not bags:
        lines += ["No run finished ok, so there is nothing to compare.", ""]
    lines += profile_sections(runs, bags, out)
    if bags:
        ol_lines, open_loops = open_loop_section(params, labels, out / "figures")
        paper = paper_chapter(runs, bags, labels, params, open_loops, out, log=log)
        if paper:
            lines[6:6] = ["The paper's runs are among these: *Paper against bench* below sets them against the "
                          "published values.", ""]
        lines += ol_lines
        lines += observer_section(bags, labels, out)
    lines += sweep_section(runs, out)
    lines += ["## All runs", "", *header("run", "status", "samples", "PES amp [um]", "RMS [um]", "peak [um]",
                                         "3-sigma [um]", "base RMS [G]", "reduction vs fb", "DAC saturations",
                                         "wall [s]")]
    for rid, m in runs.items():
        status = m.get("status") + "".join(f" ({w})" for w in m.get("warnings") or [])
        lines.append(row(rid, status, m.get("samples", "-"), _fmt(m.get("pes_amp_um")), _fmt(m.get("pes_rms_um")),
                         _fmt(m.get("pes_peak_um")), _fmt(m.get("pes_3sigma_um")),
                         _fmt(m.get("base_accel_rms_g"), 3), _pct(m.get("reduction_pct")),
                         m.get("dac_saturations", "-"), _fmt(m.get("wall_s"), 3)))
    lines.append("")
    lines += paper
    md = "\n".join(lines) + "\n"
    (out / "report.md").write_text(md, encoding="utf-8")
    (out / "report.html").write_text(render(md, f"Campaign {summary['campaign']}"), encoding="utf-8")
    return out / "report.md"
