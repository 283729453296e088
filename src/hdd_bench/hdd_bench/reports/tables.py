"""The command line's results as text: a run's metrics and designs, open loops and their
crossings, the IIR fit, the disturbance observer (one drive, and over a population), the
controllers listing, a campaign's and a population's outcome, and bags analysed.

Each function returns the lines to print, from the numbers the commands computed (their
``--json`` holds the same numbers).
"""
from __future__ import annotations

from pathlib import Path


def failed_runs(summary: dict) -> list[str]:
    """The ids of a campaign summary's runs that did not end ok."""
    return [k for k, v in summary["runs"].items() if v.get("status") != "ok"]


def campaign_lines(summary: dict, out: Path) -> list[str]:
    """A campaign's outcome (``run_campaign`` wrote ``out``): its runs, how many failed, where the
    summary and report are, and each failed run with its status."""
    failed = failed_runs(summary)
    return ([f"campaign {summary['campaign']}: {len(summary['runs'])} runs, {len(failed)} failed; "
             f"summary {out / 'summary.json'}, report {out / 'report.md'}"]
            + [f"  {k}: {summary['runs'][k].get('status')}" for k in failed])


def population_lines(summary: dict, out: Path) -> list[str]:
    """A population's statistics per drive group and sweep point, and where its files are."""
    stats = summary["population"]["statistics"]
    lines = []
    for name, s in [(n, s) for n, s in stats["drives"].items()] + [(f"sweep {n}", s) for n, s in stats["sweep"].items()]:
        p = s["pes_rms_um"]
        if p["n"]:
            lines.append(f"{name}: {s['drives']} drives, {s['failed']} failed; PES RMS mean {p['mean']:.3f} um, "
                         f"3-sigma {p['three_sigma']:.3f} um, worst {p['worst']:.3f} um; yield {100 * s['yield']:.0f} %")
        else:
            lines.append(f"{name}: no drive ran ({s['failed']} failed)")
    lines.append(f"population {summary['campaign']}: {len(summary['runs'])} runs; summary {out / 'summary.json'}, "
                 f"report {out / 'population.md'}")
    return lines


def metrics_lines(m: dict) -> list[str]:
    """A run's status and PES metrics (``analyze_run``'s dict)."""
    lines = [f"  status {m['status']}, {m['samples']} samples"]
    if m.get("pes_amp_um") is not None:
        lines.append(f"  PES amplitude at {m['drive_freq_hz']:g} Hz: {m['pes_amp_um']:.3f} um "
                     f"(base {m['base_accel_amp_g']:.3f} G)")
    if m.get("pes_harmonics_um") is not None:      # a runout run: the PES at each spindle harmonic
        at = ", ".join(f"{a:.3f}" for a in m["pes_harmonics_um"])
        lines.append(f"  PES at {m['spindle_hz']:g} Hz x 1..{len(m['pes_harmonics_um'])} (the runout's harmonics): "
                     f"{at} um; repeatable RMS {m['pes_rro_um']:.3f} um")
    if m.get("pes_rms_um") is None:
        return lines
    lines.append(f"  PES RMS {m['pes_rms_um']:.3f} um, peak {m['pes_peak_um']:.3f} um, 3-sigma "
                 f"{m['pes_3sigma_um']:.3f} um, base RMS {m['base_accel_rms_g']:.3f} G")
    return lines


def design_lines(cfg) -> list[str]:
    """What the bench designed for a run's controllers (the numbers the bag records); none for a
    set without a designed controller."""
    lines = []
    if "fxlms_ff" in cfg.controllers:
        p = cfg.params["fxlms_ff"]
        line = f"  fxlms_ff: {p['taps']} taps every {p['update_period_s'] * 1e6:g} us, mode {p['mode']}"
        if p["mode"] == "adapt":
            line += (f", mu = {p['mu']:.4g} V^2/(m^2 (rad/s^2)^2)"
                     + (f" = {p['step_fraction']:g} x bound {p['step_bound']:.4g}" if p["step_bound"] else ""))
        if p["weights_from"]:
            line += f", weights from {p['weights_from']}"
        lines.append(line)
    if "disturbance_observer" in cfg.controllers:
        p = cfg.params["disturbance_observer"]
        lines.append(f"  disturbance_observer: Q {p['q_cutoff_hz']:g} Hz, d = {p['delay_samples']} samples "
                     f"(hdd-bench dob-design shows rho, sigma and the zeros)")
    return lines


def run_lines(cfg, path: Path, wall_s: float, samples: int, m: dict) -> list[str]:
    """One run (``hdd-bench run``): its bag and speed, the designs, the metrics."""
    return ([f"{cfg.run_id}: bag {path} ({wall_s:.2f} s wall, {samples * cfg.ts / wall_s:.2f}x real time)"]
            + design_lines(cfg) + metrics_lines(m))


def analysis_lines(results: dict[str, dict]) -> list[str]:
    """Bags analysed (``hdd-bench analyze``): each one's metrics, its reduction against the
    feedback-only run, its FxLMS weights' convergence and its PES spectrum's peak."""
    from hdd_bench.core import fb_run_id
    lines = []
    for name, m in results.items():
        lines.append(name)
        lines += metrics_lines(m)
        if m.get("reduction_pct") is not None:
            against = m.get("reduction_against") or fb_run_id(name, m["profile"], results)
            lines.append(f"  reduction against {against}: {m['reduction_pct']:.1f} %")
        if m.get("fxlms_weights"):
            c = m["fxlms_weights"]
            lines.append(f"  FxLMS weights: {c['snapshots']} snapshots, final |w| = {c['final_norm']:.4g} V/(rad/s^2), "
                         f"within {100 * c['tolerance']:g} % of the final weights from t = {c['settling_time_s']:.3f} s")
        if m.get("psd"):
            lines.append(f"  PES PSD peak at {m['psd']['pes_peak_hz']:.0f} Hz (--json for the spectra)")
    return lines


def crossing_lines(rep: dict, indent: str = "  ") -> list[str]:
    """Every crossing of an open loop, and how close it comes to -1 (the margins' dict)."""
    return [f"{indent}|L| = 1 at " + ", ".join(f"{c['freq_hz']:.0f} Hz (PM {c['phase_margin_deg']:.1f} deg)"
                                               for c in rep["gain_crossings"]),
            f"{indent}phase -180 deg at " + (", ".join(f"{c['freq_hz']:.0f} Hz (GM {c['gain_margin_db']:+.1f} dB)"
                                                      for c in rep["phase_crossings"]) or "no frequency"),
            f"{indent}min |1 + L| {rep['stability_margin']:.3f} at {rep['stability_margin_hz']:.0f} Hz, "
            f"sensitivity peak {rep['sensitivity_peak_db']:.1f} dB"]


def open_loop_lines(rep: dict, drive: str, png: Path) -> list[str]:
    """The nominal feedback loop's margins beside the paper's (``hdd-bench loop``)."""
    p = rep["paper"]
    return ([f"open loop, drive {drive}:",
             f"  crossover     {rep['crossover_hz']:8.1f} Hz   (paper {p['crossover_hz']:.0f})",
             f"  gain margin   {rep['gain_margin_db']:8.2f} dB   (paper {p['gain_margin_db']:.0f}) at "
             f"{rep['phase_crossover_hz']:.0f} Hz",
             f"  phase margin  {rep['phase_margin_deg']:8.1f} deg  (paper {p['phase_margin_deg']:.0f})"]
            + crossing_lines(rep) + [f"  Bode plot     {png}"])


def set_loop_lines(rep: dict, label: str, drive: str, png: Path, notes: list[str], exported: list[str]) -> list[str]:
    """A controller set's linear loop (``hdd-bench loop --controllers``): margins at every crossing,
    the closed loop's poles, the |S| and |T| peaks, the closed-form reductions, the files."""
    w = rep["poles"]["worst"]
    lines = [f"linear loop of {label} ({', '.join(rep['controllers'])}), drive {drive}:",
             f"  closed loop   {'stable' if rep['stable'] else 'UNSTABLE'}: {rep['poles']['count']} poles, the largest "
             f"|z| = {rep['poles']['max_radius']:.6f} at {w['freq_hz']:.1f} Hz",
             f"  crossover     {rep['crossover_hz']:8.1f} Hz, phase margin {rep['phase_margin_deg']:.1f} deg",
             f"  gain margin   {rep['gain_margin_db']:8.2f} dB at {rep['phase_crossover_hz']:.0f} Hz (upper "
             f"{_db(rep['upper_gain_margin_db'])}, lower {_db(rep['lower_gain_margin_db'])})"]
    lines += crossing_lines(rep)
    lines.append(f"  |T| peak      {rep['complementary_peak_db']:.1f} dB at {rep['complementary_peak_hz']:.0f} Hz")
    red = rep.get("reduction_vs_fb_pct")
    if red:
        for source, words in (("table_accel", "base vibration"), ("runout_m", "track runout")):
            lines.append(f"  PES reduction against fb, {words} (closed form): "
                         # + 0.0: a feedforward's runout reduction is -1e-13, not "-0.0 %"
                         + ", ".join(f"{f} Hz {round(v, 1) + 0.0:.1f} %" for f, v in red[source].items()))
    lines += [f"  note: {n}" for n in notes]
    lines.append(f"  figure        {png}")
    lines += [f"  exported      {e}" for e in exported]
    return lines


def _db(value) -> str:
    return "none" if value is None else f"{value:+.2f} dB"


def iir_design_lines(design, drive: str, png: Path) -> list[str]:
    """The IIR feedforward's fit to G_ref (``hdd-bench iir-design``): its coefficients and errors."""
    import numpy as np
    d = design
    return [f"IIR feedforward fit to G_ref, drive {drive}, {d.f_lo:g}-{d.f_hi:g} Hz:",
            f"  B(s) = {np.array2string(d.num, precision=6)}",
            f"  A(s) = {np.array2string(d.den, precision=6)}",
            f"  b(z^-1) = {np.array2string(d.b, precision=8)}",
            f"  a(z^-1) = {np.array2string(d.a, precision=8)}",
            f"  fit error: max {d.max_mag_err_db:.4f} dB (RMS {d.rms_mag_err_db:.4f} dB), max "
            f"{d.max_phase_err_deg:.3f} deg",
            f"  plot {png}"]


def _roots(zs) -> str:
    return ", ".join(f"{z.real:.4g}{z.imag:+.4g}j" if abs(z.imag) > 1e-12 else f"{z.real:.4g}" for z in zs)


def observer_design_lines(drive: str, obs: dict, design, reports: dict, stable: bool, verdict: str,
                          plots: list) -> list[str]:
    """The disturbance observer designed for one drive (``hdd-bench dob-design``): its delays and
    zeros, each open loop's margins and crossings, the linear loop's decay, the plots."""
    d = design
    lines = [f"disturbance observer, drive {drive}, Q {obs['q_cutoff_hz']:g} Hz, extra delay "
             f"{obs['extra_delay_s'] * 1e6:g} us ({'hold inside' if obs['delay_includes_hold'] else 'hold on top'}):",
             f"  rho = {d.rho} (plant delay), sigma = {d.sigma} (uncancellable zeros), d = rho + sigma = {d.d} samples",
             f"  zeros of B: cancellable [{_roots(d.cancellable)}], uncancellable [{_roots(d.uncancellable)}]"]
    for label, r in reports.items():
        lines.append(f"  open loop {label}: PM {r['phase_margin_deg']:.1f} deg at {r['crossover_hz']:.0f} Hz, "
                     f"GM {r['gain_margin_db']:.2f} dB at {r['phase_crossover_hz']:.0f} Hz (the smallest over every "
                     f"crossing)")
        lines += crossing_lines(r, indent="    ")
    lines.append(f"  linear loop {'stable' if stable else 'UNSTABLE'} ({verdict})")
    lines.append(f"  plots {', '.join(str(p) for p in plots)}")
    return lines


def _pct(x) -> str:
    return "-" if x is None else f"{100 * x:.0f} %"


def _observer_rows(r, n: int) -> tuple[list[str], list[list[str]]]:
    """The robust design's table: a row per Q cut-off, and the feedback loop alone."""
    f_hz = r.sine_hz
    head = (["Q [Hz]", "stable", "run", "worst min|1+L|", "worst PM [deg]"] + [f"red. {f:g} Hz" for f in f_hz]
            + ["red. random", "quiet DAC sat.", "meets"])
    rows = []
    for c in r.candidates:
        (sm, sm_tag), (pm, pm_tag) = c.worst("stability_margin"), c.worst("phase_margin_deg")
        qr = c.quiet
        sat = "-" if qr is None else ("refused" if qr["refused"] else
                                      f"{qr['dac_saturations']} (peak {qr['u_cmd_peak_v']:.2f} V)")
        meets = c.meets(r.min_stability_margin, r.min_phase_margin_deg)
        rows.append([f"{c.q_cutoff_hz:g}", f"{len(c.stable)}/{n}", f"{len(c.working)}/{n}", f"{sm:.3f} ({sm_tag})",
                     f"{pm:.1f} ({pm_tag})"]
                    + [_pct(c.mean_reduction(f)) for f in f_hz] + [_pct(c.mean_reduction()), sat,
                                                                    "yes" if meets and c.quiet_ok() else
                                                                    ("margins only" if meets else "no")])
    (fsm, fsm_tag), (fpm, fpm_tag) = r.feedback_worst("stability_margin"), r.feedback_worst("phase_margin_deg")
    rows.append(["fb only", f"{n}/{n}", f"{n}/{n}", f"{fsm:.3f} ({fsm_tag})", f"{fpm:.1f} ({fpm_tag})"]
                + ["0 %"] * len(f_hz) + ["0 %", "-", "(the floor)"])
    return head, rows


def robust_observer_lines(r, population: str, png: Path) -> list[str]:
    """The disturbance observer over a population's drives (``hdd-bench dob-design --population``):
    the criteria, a row per Q cut-off, the proposed cut-off and what it costs against the nominal
    design."""
    from hdd_bench.studies import NOMINAL_Q_HZ
    n = len(r.candidates[0].drives)
    f_hz = r.sine_hz
    lines = [f"robust disturbance observer over {n} drawn drives of {population} (designed on the nominal drive):",
             f"  criteria: every drive stable (closed-loop eigenvalues) and run (not refused by the bench), worst min "
             f"|1 + L| >= {r.min_stability_margin:g}, worst phase margin >= {r.min_phase_margin_deg:g} deg, no DAC "
             f"saturation in a {r.quiet['seconds']:g} s quiet run on the nominal drive (PES noise "
             f"{r.quiet['pes_noise_rms_m'] * 1e6:g} um RMS, quantized converters)"]
    head, rows = _observer_rows(r, n)
    widths = [max(len(h), *(len(row[i]) for row in rows)) for i, h in enumerate(head)]
    lines.append("  " + "  ".join(h.rjust(w) for h, w in zip(head, widths)))
    lines += ["  " + "  ".join(x.rjust(w) for x, w in zip(row, widths)) for row in rows]
    lines.append("  (stable: closed-loop eigenvalues inside |z| = 1; run: stable and not refused by the bench's impulse "
                 "check, which also refuses a loop still ringing after 0.2 s; worst: over every drive, unstable ones "
                 "included, with the drive; reductions: the closed form 1 - |1+L_fb|/|1+L_dob|, mean over the drives "
                 "that run)")
    nominal = r.candidate(NOMINAL_Q_HZ)
    (fsm, _), (fpm, _) = r.feedback_worst("stability_margin"), r.feedback_worst("phase_margin_deg")
    if r.proposed is not None:
        c = r.proposed
        (sm, sm_tag), (pm, pm_tag) = c.worst("stability_margin"), c.worst("phase_margin_deg")
        lines.append(f"  proposed: Q {c.q_cutoff_hz:g} Hz: {n}/{n} drives stable and run, worst min |1 + L| {sm:.3f} "
                     f"({sm_tag}), worst PM {pm:.1f} deg ({pm_tag}), no DAC saturation when quiet")
    else:
        lines.append(f"  proposed: none: no candidate meets min |1 + L| >= {r.min_stability_margin:g} and PM >= "
                     f"{r.min_phase_margin_deg:g} deg on every drive with a quiet DAC (the feedback loop alone reaches "
                     f"{fsm:.3f} and {fpm:.1f} deg); relax the thresholds or redesign the servo")
        c = r.highest_all_stable
        if c is not None:
            (sm, sm_tag), (pm, pm_tag) = c.worst("stability_margin"), c.worst("phase_margin_deg")
            lines.append(f"  highest Q with every drive stable and run: {c.q_cutoff_hz:g} Hz (worst min |1 + L| "
                         f"{sm:.3f} ({sm_tag}), worst PM {pm:.1f} deg ({pm_tag}))")
    f_top = max(f_hz)
    if c is not None and nominal is not None and c is not nominal:
        a_c, a_n = r.nominal[c.q_cutoff_hz], r.nominal[NOMINAL_Q_HZ]
        lines.append(f"  cost at {f_top:g} Hz against the nominal {NOMINAL_Q_HZ:g} Hz design: mean predicted reduction "
                     f"{_pct(c.mean_reduction(f_top))} over {len(c.working)} drives instead of "
                     f"{_pct(nominal.mean_reduction(f_top))} over the {len(nominal.working)} drives {NOMINAL_Q_HZ:g} Hz "
                     f"runs on; on the nominal drive {_pct(a_c.reduction[f_top])} instead of "
                     f"{_pct(a_n.reduction[f_top])}; random {_pct(c.mean_reduction())} instead of "
                     f"{_pct(nominal.mean_reduction())}")
    lines.append(f"  {r.wall_s['total']:.1f} s (linear loops {r.wall_s['linear']:.1f} s, quiet runs "
                 f"{r.wall_s['quiet_runs']:.1f} s); plot {png}")
    return lines


def controllers_lines(listing: dict, campaign: str | None = None) -> list[str]:
    """``hdd-bench controllers``: every controller (inputs, command, kind, update period), the
    signals a controller may read, and every set, each with where it was declared."""
    import json
    lines = ["controllers (registered under the entry-point group hdd_bench.controllers"
             + (f", and external ones declared in {campaign}" if campaign else "") + "):"]
    for name, c in listing["controllers"].items():
        ins = ", ".join(f"{i['signal']}" + (f"[k-{i['lag']}]" if i["lag"] else "[k]") for i in c["inputs"])
        kind = "external node" if c["external"] else "compiled step" if c["compiled"] else "Python step"
        period = c["update_period_s"]
        period = f"{period * 1e6:g} us" if isinstance(period, float) else period
        lines.append(f"  {name:22s} {ins} -> {c['command']} on {c['command_topic']}; {kind}; update {period}"
                     + ("; in the loop" if c["in_loop"] else "") + ("; required" if c["required"] else "")
                     + ("; linear model" if c.get("linear_model") else ""))
        lines.append(f"  {'':22s} {c['description']}  [{c['source']}]")
    lines.append("signals a controller may read (smallest lag in samples):")
    lines.append("  " + ", ".join(f"{sig} ({lag})" for sig, lag in listing["readable_signals"].items()))
    lines.append("controller sets:")
    for name, c in listing["controller_sets"].items():
        extra = f"; sets {json.dumps(c['params'])}" if c["params"] else ""
        lines.append(f"  {name:10s} {' + '.join(c['controllers'])}{extra}  [{c['source']}]")
    return lines
