"""The campaign report: report.md (and report.html) with tables and figures,
every number read from the campaign's bags and its summary.json."""
from __future__ import annotations

import html
import json
from pathlib import Path

from .bag import read_run_bag
from .campaign import fb_run_id
from .config import build_run
from .loop import PAPER, OpenLoop
from .plots import bode_open_loop, convergence, frequency_response, pes_psd, pes_traces

# Published figures (MODEL.md section 8), feedback only.
PAPER_SINE_FB_UM = {"sine40": 1.93, "sine60": 2.39, "sine100": 3.19, "sine200": 3.63}
PAPER_RANDOM_FB = {"pes_rms_um": 1.28, "base_accel_rms_g": 0.53}
# ... and with the disturbance observer, Q at 5 kHz (the paper's simulation)
PAPER_SINE_DOB_UM = {"sine40": 0.07, "sine60": 0.12, "sine100": 0.28, "sine200": 0.62}

READING_NOTE = {
    "rigid_once": "G_r + G_s, rigid body once, servo gain x2: no 34 Hz antiresonance; fb PES follows "
                  "l_h theta''/(K |G_c|), largest near the lead-lag's 64-67 Hz zeros",
    "literal": "G_h + G_r + G_s as printed: the 34 Hz antiresonance of G_Fh raises the 40 Hz PES",
}


def _fmt(x, nd=2):
    return "-" if x is None else f"{x:.{nd}f}"


def _pct(x):
    return "-" if x is None else f"{x:.0f} %"


def _diff(bench, paper):
    return "-" if bench is None or not paper else f"{100 * (bench / paper - 1):+.0f} %"


def predicted_pes_per_g(bag) -> tuple[list, list]:
    """Feedback-only PES per G of base acceleration from the loop model alone.

    The track moves by ``l_h theta_b``; the loop leaves ``S = 1 / (1 + L)`` of
    it as PES, so |PES| / |theta_b''| = |S| l_h / w^2 (reaction torque ignored).
    """
    import numpy as np
    from hdd_shaker.profiles import G0
    p = bag.config["params"]
    ol = OpenLoop(p["drive_plant"], p["servo"])
    f = np.geomspace(p["shaker"]["profile.f_start_hz"], p["shaker"]["profile.f_stop_hz"], 200)
    s_mag = np.abs(1.0 / (1.0 + ol.response(f)))
    rad_per_g = G0 / p["shaker"]["g_radius_m"]
    return f.tolist(), (s_mag * p["drive_plant"]["actuator.l_h"] * rad_per_g / (2 * np.pi * f) ** 2 * 1e6).tolist()


def open_loop_section(readings: list[str], fig_dir: Path) -> tuple[list[str], dict]:
    loops = {}
    for r in readings:
        cfg = build_run("sine100", "fb", drive=r)
        ol = OpenLoop(cfg.params["drive_plant"], cfg.params["servo"])
        loops[r] = (ol, ol.report())
    png = bode_open_loop(loops, fig_dir / "open_loop_bode.png")
    lines = ["## Open loop (Fig. 2.12)", "",
             "| reading | crossover [Hz] | gain margin [dB] | phase margin [deg] | DAC update delay [us] | servo gain scale |",
             "|---|---|---|---|---|---|",
             f"| paper | {PAPER['crossover_hz']:.0f} | {PAPER['gain_margin_db']:.1f} | {PAPER['phase_margin_deg']:.1f} | - | - |"]
    for r, (_, rep) in loops.items():
        it = rep["interpretation"]
        lines.append(f"| {r} | {rep['crossover_hz']:.1f} | {rep['gain_margin_db']:.2f} | {rep['phase_margin_deg']:.1f} | "
                     f"{it['dac_update_delay_s'] * 1e6:.1f} | {it['servo.gain_scale']:g} |")
    lines += ["", f"![open loop]({png.relative_to(fig_dir.parent)})", ""]
    return lines, {r: rep for r, (_, rep) in loops.items()}


MATRIX_PROFILES = ("sine40", "sine60", "sine100", "sine200", "random", "shock")
MATRIX_SETS = ("iir", "fxlms", "dob", "dobq400", "fxlmsdob", "fxlmsad")


def reduction_matrix(runs: dict, bags: dict) -> list[str]:
    """Reduction against feedback only [%], controller set x profile, one table per drive tag."""
    lines = []
    tags = sorted({rid.split("@", 1)[1] if "@" in rid else "" for rid in bags})
    for tag in tags:
        suffix = f"@{tag}" if tag else ""
        sets = [c for c in MATRIX_SETS if any(f"{p}_{c}{suffix}" in runs for p in MATRIX_PROFILES)]
        if not sets:
            continue
        reading = next(b.config["params"]["drive_plant"]["actuator.reading"] for rid, b in bags.items()
                       if rid.endswith(suffix) or not tag)
        lines += [f"Reduction against feedback only, drive reading `{reading}` (sines: amplitude; random: RMS per "
                  "base RMS; shock: peak):", "",
                  "| set | " + " | ".join(MATRIX_PROFILES) + " |", "|---|" + "---|" * len(MATRIX_PROFILES)]
        for c in sets:
            cells = []
            for p in MATRIX_PROFILES:
                m = runs.get(f"{p}_{c}{suffix}")
                cells.append("-" if m is None else (_pct(m.get("reduction_pct")) if m.get("status") == "ok"
                                                    else "failed"))
            lines.append(f"| {c} | " + " | ".join(cells) + " |")
        lines.append("")
    return lines


def write_report(out: Path, bags_read: dict | None = None) -> Path:
    """Write ``out/report.md`` and ``out/report.html`` from ``out/summary.json`` and the bags
    (``bags_read``: bags already read, by run id)."""
    out = Path(out)
    summary = json.loads((out / "summary.json").read_text())
    runs = summary["runs"]
    fig_dir = out / "figures"
    lines = [f"# Campaign `{summary['campaign']}`", "", summary.get("description", "").strip(), "",
             f"bench version {summary['version']}, configuration hash `{summary['config_hash']}`, "
             f"{len(runs)} runs, {sum(1 for r in runs.values() if r.get('status') == 'ok')} ok.", ""]
    cache = bags_read or {}
    bags = {rid: cache.get(m["bag"]) or read_run_bag(out / m["bag"]) for rid, m in runs.items()
            if m.get("status") == "ok"}
    drives = {}
    for rid, b in bags.items():
        drives.setdefault(b.config["params"]["bench"]["drive"], []).append(rid)
    ol_lines, _ = open_loop_section(sorted(drives, key=lambda d: d != "rigid_once") or ["rigid_once"], fig_dir)
    lines += ol_lines

    lines += ["## Feedback only, sines at 1 G (Chapter 4)", "",
              "| run | drive reading | paper PES [um] | bench PES [um] | difference | base accel [G] |",
              "|---|---|---|---|---|---|"]
    order = list(PAPER_SINE_FB_UM)
    sine_rows = sorted((rid for rid, m in runs.items() if m.get("profile") in PAPER_SINE_FB_UM),
                       key=lambda r: (order.index(runs[r]["profile"]), r))
    for rid in sine_rows:
        m = runs[rid]
        prof = m["profile"]
        if rid in bags and bags[rid].config["controller_set"] == "fb":
            drive = bags[rid].config["params"]["drive_plant"]["actuator.reading"]
            lines.append(f"| {rid} | {drive} | {PAPER_SINE_FB_UM[prof]:.2f} | {_fmt(m['pes_amp_um'])} | "
                         f"{_diff(m['pes_amp_um'], PAPER_SINE_FB_UM[prof])} | {_fmt(m['base_accel_amp_g'], 3)} |")
    lines += ["", "Readings in force: "] + [f"- `{d}`: {READING_NOTE.get(d, '')}" for d in
                                             sorted({b.config['params']['drive_plant']['actuator.reading']
                                                     for b in bags.values()})] + [""]

    rnd = [(rid, m) for rid, m in runs.items() if m.get("profile") == "random" and rid in bags
           and bags[rid].config["controller_set"] == "fb"]
    if rnd:
        lines += ["## Feedback only, uniform random (Chapter 4)", "",
                  "| run | paper PES RMS [um] at 0.53 G | bench PES RMS [um] | bench base RMS [G] | "
                  "bench PES RMS scaled to 0.53 G [um] | difference | hold [ms] |", "|---|---|---|---|---|---|---|"]
        for rid, m in rnd:
            scaled = m["pes_rms_um"] * PAPER_RANDOM_FB["base_accel_rms_g"] / m["base_accel_rms_g"]
            hold = bags[rid].config["params"]["shaker"]["profile.hold_s"] * 1e3
            lines.append(f"| {rid} | {PAPER_RANDOM_FB['pes_rms_um']:.2f} | {_fmt(m['pes_rms_um'])} | "
                         f"{_fmt(m['base_accel_rms_g'], 3)} | {scaled:.2f} | {_diff(scaled, PAPER_RANDOM_FB['pes_rms_um'])} | "
                         f"{hold:g} |")
        lines.append("")

    ff_rows = [(rid, m) for rid, m in runs.items() if rid in bags and bags[rid].config["controller_set"] != "fb"]
    if ff_rows:
        lines += ["## With feedforward or observer: reduction against feedback only (Chapter 6)", ""]
        lines += reduction_matrix(runs, bags)
        lines += ["Per run:", "",
                  "| run | drive reading | metric | feedback only | with controller | reduction |",
                  "|---|---|---|---|---|---|"]
        for rid, m in sorted(ff_rows, key=lambda x: x[0]):
            fb = runs.get(fb_run_id(rid, m["profile"]))
            if not fb or fb.get("status") != "ok":
                continue
            if m.get("pes_amp_um") is not None:
                metric, a, b = "PES amplitude [um]", fb["pes_amp_um"], m["pes_amp_um"]
            elif m["profile"].startswith("shock"):
                metric, a, b = "PES peak [um]", fb["pes_peak_um"], m["pes_peak_um"]
            else:
                metric, a, b = "PES RMS [um] per base RMS [G]", fb["pes_rms_um"] / fb["base_accel_rms_g"], \
                    m["pes_rms_um"] / m["base_accel_rms_g"]
            drive = bags[rid].config["params"]["drive_plant"]["actuator.reading"]
            lines.append(f"| {rid} | {drive} | {metric} | {a:.3f} | {b:.3f} | {_pct(m.get('reduction_pct'))} |")
        lines.append("")

    dob_rows = [rid for rid in sine_rows if rid in bags and bags[rid].config["controller_set"] == "dob"]
    if dob_rows:
        lines += ["## Disturbance observer, Q at 5 kHz, sines at 1 G (paper's simulation, Chapter 6)", "",
                  "| run | drive reading | rho, sigma, d | paper fb -> dob [um] | bench fb -> dob [um] | "
                  "paper reduction | bench reduction | DAC saturations |", "|---|---|---|---|---|---|---|---|"]
        for rid in dob_rows:
            m, cfg = runs[rid], bags[rid].config["params"]
            fb = runs.get(fb_run_id(rid, m["profile"]), {})
            obs = cfg["disturbance_observer"]
            prof = m["profile"]
            paper_red = 100 * (1 - PAPER_SINE_DOB_UM[prof] / PAPER_SINE_FB_UM[prof])
            lines.append(f"| {rid} | {cfg['drive_plant']['actuator.reading']} | "
                         f"{obs['rho']}, {obs['sigma']}, "
                         f"{obs['delay_samples']} | {PAPER_SINE_FB_UM[prof]:.2f} -> {PAPER_SINE_DOB_UM[prof]:.2f} | "
                         f"{_fmt(fb.get('pes_amp_um'))} -> {_fmt(m['pes_amp_um'], 3)} | {paper_red:.0f} % | "
                         f"{_pct(m.get('reduction_pct'))} | {m.get('dac_saturations', '-')} |")
        lines += ["", "Below its bandwidth the observer leaves |1 - Q z^-d| of the feedback-only PES, about "
                  "2 pi f (d Ts + 1.4/(2 pi f_Q)): d samples of delay and the Q filter's lag. The paper's 96 % "
                  "at 40 Hz would need an effective delay near 0.14 ms, less than its own d = 4 samples (0.2 ms); "
                  "d here is 5 (rho = 3 with the hold inside the 150 us, sigma = 2 zeros outside the cancellable "
                  "region). The 10-bit PES quantization, amplified by the inverse's differentiators, shows as DAC "
                  "saturations.", ""]

    trained = [rid for rid in bags if bags[rid].config["controller_set"] == "fxlmsad"]
    if trained:
        lines += ["## FxLMS adaptation", "", "| run | taps | update period [us] | step bound | mu used | "
                  "fraction | PES RMS over the analysed window [um] |", "|---|---|---|---|---|---|---|"]
        for rid in trained:
            ff = bags[rid].config["params"]["fxlms_ff"]
            lines.append(f"| {rid} | {ff['taps']} | {ff['update_period_s'] * 1e6:g} | {ff['step_bound']:.4g} | "
                         f"{ff['mu']:.4g} | {ff['mu'] / ff['step_bound'] if ff['step_bound'] else float('nan'):.3g} | "
                         f"{_fmt(runs[rid].get('pes_rms_um'), 3)} |")
        lines += ["", "Step sizes in V^2/(m^2 (rad/s^2)^2): PES in m, base acceleration in rad/s^2, command in V.", ""]
        groups = {}
        for rid in trained:
            groups.setdefault(runs[rid]["profile"], []).append(rid)
        for prof, rids in groups.items():
            png = convergence({rid: (bags[rid].signal("pes"), bags[rid].ts, bags[rid].weights_stamps_ns * 1e-9,
                                     bags[rid].weights) for rid in rids},
                              f"FxLMS from zero weights, {prof}: PES and weights", fig_dir / f"fxlms_{prof}.png",
                              window_s=0.05 if bags[rids[0]].status.get("sim_time_s", 0) > 5 else 0.01)
            lines += [f"![FxLMS {prof}]({png.relative_to(out)})", ""]

    lines += ["## All runs", "", "| run | status | samples | PES amp [um] | RMS [um] | peak [um] | 3-sigma [um] | "
              "base RMS [G] | reduction vs fb |", "|---|---|---|---|---|---|---|---|---|"]
    for rid, m in runs.items():
        lines.append(f"| {rid} | {m.get('status')} | {m.get('samples', '-')} | {_fmt(m.get('pes_amp_um'))} | "
                     f"{_fmt(m.get('pes_rms_um'))} | {_fmt(m.get('pes_peak_um'))} | {_fmt(m.get('pes_3sigma_um'))} | "
                     f"{_fmt(m.get('base_accel_rms_g'), 3)} | {_pct(m.get('reduction_pct'))} |")
    lines.append("")

    lines += ["## Figures", ""]
    for drive, rids in drives.items():
        sines = {rid: (bags[rid].signal("pes"), bags[rid].ts) for rid in rids
                 if runs[rid].get("profile") in PAPER_SINE_FB_UM and bags[rid].config["controller_set"] == "fb"}
        if sines:
            png = pes_traces(sines, f"PES, feedback only, 1 G sines ({drive})", fig_dir / f"pes_sines_{drive}.png",
                             last_s=0.05)
            lines += [f"![PES sines {drive}]({png.relative_to(out)})", ""]
        pair = {rid: (bags[rid].signal("pes"), bags[rid].ts) for rid in rids if runs[rid].get("profile") == "sine100"}
        if len(pair) > 1:
            png = pes_traces(pair, f"PES at 100 Hz, 1 G, with and without each controller ({drive})",
                             fig_dir / f"pes_sine100_controllers_{drive}.png", last_s=0.05)
            lines += [f"![PES sine100 controllers {drive}]({png.relative_to(out)})", ""]
        rnd = {rid: bags[rid] for rid in rids if runs[rid].get("profile") == "random"}
        if rnd:
            png = pes_psd({rid: (b.signal("pes"), b.ts) for rid, b in rnd.items()},
                          f"PES PSD, random ({drive})", fig_dir / f"psd_pes_random_{drive}.png")
            png2 = pes_psd({rid: (b.signal("base_accel"), b.ts) for rid, b in rnd.items()},
                           f"Base angular acceleration PSD, random ({drive})", fig_dir / f"psd_base_random_{drive}.png",
                           unit="(rad/s^2)")
            lines += [f"![PES PSD]({png.relative_to(out)})", "", f"![base PSD]({png2.relative_to(out)})", ""]
        fr = {rid: (runs[rid]["freq_hz"], runs[rid]["pes_per_g_um"]) for rid in rids
              if runs[rid].get("profile") == "stepped" and runs[rid].get("pes_per_g_um")}
        if fr:
            first = bags[next(iter(fr))]
            f_model, g_model = predicted_pes_per_g(first)
            fr[f"model |S| l_h / w^2 ({drive})"] = (f_model, g_model)
            png = frequency_response(fr, "PES per base acceleration [um/G]",
                                     f"Frequency response, base acceleration to PES, each controller ({drive})",
                                     fig_dir / f"fr_stepped_{drive}.png")
            lines += [f"![frequency response]({png.relative_to(out)})", ""]
        shock = {rid: (bags[rid].signal("pes"), bags[rid].ts) for rid in rids if runs[rid].get("profile") == "shock"}
        if shock:
            png = pes_traces(shock, f"PES, 2 G 10 ms half-sine shock ({drive})", fig_dir / f"pes_shock_{drive}.png",
                             last_s=None)
            lines += [f"![PES shock]({png.relative_to(out)})", ""]
    md = "\n".join(lines) + "\n"
    (out / "report.md").write_text(md)
    (out / "report.html").write_text(markdown_to_html(md, summary["campaign"]))
    return out / "report.md"


def markdown_to_html(md: str, title: str) -> str:
    """Just enough Markdown (headings, tables, images, paragraphs) for the report."""
    body, table = [], []

    def flush():
        if table:
            rows = [r for r in table if not set(r.replace("|", "").strip()) <= set("-")]
            cells = [[html.escape(c.strip()) for c in r.strip().strip("|").split("|")] for r in rows]
            body.append("<table><tr>" + "".join(f"<th>{c}</th>" for c in cells[0]) + "</tr>" +
                        "".join("<tr>" + "".join(f"<td>{c}</td>" for c in r) + "</tr>" for r in cells[1:]) +
                        "</table>")
            table.clear()
    for line in md.splitlines():
        if line.startswith("|"):
            table.append(line)
            continue
        flush()
        if line.startswith("#"):
            level = len(line) - len(line.lstrip("#"))
            body.append(f"<h{level}>{html.escape(line.lstrip('#').strip())}</h{level}>")
        elif line.startswith("!["):
            alt, src = line[2:].split("](", 1)
            body.append(f'<p><img src="{html.escape(src.rstrip(")"))}" alt="{html.escape(alt)}"></p>')
        elif line.startswith("- "):
            body.append(f"<li>{html.escape(line[2:])}</li>")
        elif line.strip():
            body.append(f"<p>{html.escape(line)}</p>")
    flush()
    style = "body{font-family:sans-serif;max-width:60em;margin:auto}table{border-collapse:collapse}" \
            "td,th{border:1px solid #999;padding:2px 6px;font-size:90%}img{max-width:100%}"
    return f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>" \
           f"<style>{style}</style></head><body>{''.join(body)}</body></html>\n"
