"""The joint search of the interpretation keys (:mod:`hdd_bench.studies.consistency`) as
``hdd-bench consistency`` prints it, its Pareto figure, and the campaign report's section that sets the
three named readings (``rigid_once``, ``literal`` and the search's ``joint_fit``) against every
published figure at once.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

from hdd_bench.core import config_dir, run_id_of
from hdd_bench.reports.plots import save_figure
from hdd_bench.studies import (
    FIGURE_GROUPS,
    INTERPRETATION_KEY,
    INTERPRETATION_KEYS,
    MARGIN_CRITERIA,
    PARETO_GROUPS,
    PRUNE_RESIDUAL,
    PUBLISHED_FIGURES,
    Reading,
    ReadingEvaluation,
    evaluate_reading,
    figure_residuals,
    figures_from_runs,
    group_residuals,
    key_contributions,
    key_values,
    margins_of,
    reading_of,
)
from hdd_common.md_table import header, row

# the named drive configuration the study offers (config/drives/<name>.yaml)
PROPOSAL = "joint_fit"


def _r(x) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{x:+.2f}"


def _g(x) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{x:.2f}"


def _bench(f, value) -> str:
    if value is None:
        return "-"
    return f"{value:.2f}" if f.kind == "relative" else (f"{value:.0f} %" if f.kind == "points" else f"{value:.0f} dB")


def _paper(f) -> str:
    return f"{f.paper:.2f}" if f.kind == "relative" else (f"{f.paper:.0f} %" if f.kind == "points" else f"{f.paper:g} dB")


def key_table(readings: dict[str, dict[str, float]]) -> list[str]:
    """Each key's bounds and its value in every reading (``name -> key values``)."""
    lines = header("key", "bounds the text allows", *readings)
    for k in INTERPRETATION_KEYS:
        lines.append(row(f"{k.label} (`{k.where}`)", f"{k.text(k.lo)} to {k.text(k.hi)}",
                         *(k.text(v[k.name]) for v in readings.values())))
    return lines + [""]


def figure_table(evals: dict[str, dict]) -> list[str]:
    """Every figure: the paper, and per reading the bench's value with its residual; then each group's
    RMS residual and the count within the report's tolerance (``name -> {figures, residuals}``)."""
    lines = header("figure", "paper", *(f"{n}: bench (residual)" for n in evals))
    for f in PUBLISHED_FIGURES:
        lines.append(row(f.label, _paper(f), *(f"{_bench(f, e['figures'].get(f.id))} ({_r(e['residuals'].get(f.id))})"
                                               for e in evals.values())))
    for g in (*FIGURE_GROUPS, "all"):
        lines.append(row(f"**RMS residual, {'every figure' if g == 'all' else g}**", "-",
                         *(_g(e["groups"][g]) for e in evals.values())))
    lines.append(row("figures within the tolerance (|r| <= 1)", "-",
                     *(f"{sum(1 for r in e['residuals'].values() if r is not None and abs(r) <= 1)} of {len(PUBLISHED_FIGURES)}"
                       for e in evals.values())))
    return lines + [""]


def margins_table(margins: dict[str, dict]) -> list[str]:
    lines = header("reading", "feedback only: fc [Hz], PM [deg], GM [dB], min |1+L|",
                   "with the observer: PM [deg], GM [dB], min |1+L|", "largest closed-loop pole |z|",
                   "a servo engineer's margins")
    for name, m in margins.items():
        if not m:
            lines.append(row(name, "-", "-", "-", "-"))
            continue
        fb, ob = m["fb"], m["dob"]
        lines.append(row(name, f"{fb['crossover_hz']:.0f}, {fb['phase_margin_deg']:.1f}, {fb['gain_margin_db']:.2f}, "
                               f"{fb['stability_margin']:.3f}",
                         f"{ob['phase_margin_deg']:.1f}, {ob['gain_margin_db']:.2f}, {ob['stability_margin']:.3f}",
                         f"{ob['spectral_radius']:.4f}", "kept" if m["accepted"] else "not kept"))
    return lines + [""]


def criteria_text(c: dict) -> str:
    return (f"the feedback loop's phase margin >= {c['fb_phase_margin_deg']:g} deg and gain margin >= "
            f"{c['fb_gain_margin_db']:g} dB (the default's own, rounded down), and with the observer a stable closed "
            f"loop, min |1+L| >= {c['dob_stability_margin']:g} and a phase margin of at least "
            f"{c['dob_phase_margin_deg']:g} deg (what the robust observer asks of every drive of a population)")


def contributions_table(contrib: list[dict]) -> list[str]:
    lines = header("key", "default", "in the reading", "residual with it put back (open loop / observer / all)",
                   "the default with only it moved (open loop / observer / all)")
    for c in contrib:
        k = INTERPRETATION_KEY[c["key"]]
        lines.append(row(k.label, k.text(c["default"]), k.text(c["value"]),
                         f"{_g(c['reset'][PARETO_GROUPS[0]])} / {_g(c['reset'][PARETO_GROUPS[1]])} / {_g(c['reset']['all'])}",
                         f"{_g(c['alone'][PARETO_GROUPS[0]])} / {_g(c['alone'][PARETO_GROUPS[1]])} / {_g(c['alone']['all'])}"))
    return lines + [""]


def pareto_table(front: list[dict]) -> list[str]:
    lines = header("reading", f"RMS residual, {PARETO_GROUPS[0]}", f"RMS residual, {PARETO_GROUPS[1]}", "every figure",
                   "margins kept")
    for e in front:
        lines.append(row(e["label"], _g(e["groups"][PARETO_GROUPS[0]]), _g(e["groups"][PARETO_GROUPS[1]]), _g(e["groups"]["all"]),
                         "yes" if e["margins"].get("accepted") else "no"))
    return lines + [""]


def pareto_figure(result: dict, path: Path) -> Path:
    """Every reading the search evaluated: its open-loop residual against its observer residual, one
    colour per actuator reading, the Pareto front joined, the named readings and the proposal marked."""
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7.5, 4.8))
    for i, drive in enumerate(("rigid_once", "literal")):
        pts = [(c[PARETO_GROUPS[0]], c[PARETO_GROUPS[1]]) for c in result["cloud"] if c["drive"] == drive]
        if pts:
            ax.plot(*zip(*pts), ls="none", marker=".", ms=4, color=f"C{i}", alpha=0.45,
                    label=f"evaluated, {drive} ({len(pts)})")
    front = [(e["groups"][PARETO_GROUPS[0]], e["groups"][PARETO_GROUPS[1]]) for e in result["pareto"]]
    if front:
        ax.plot(*zip(*front), "k-", lw=1, marker="o", ms=4, mfc="none", label="Pareto front")
    marks = [(f"{d} (named)", result["named"][d], m) for d, m in (("rigid_once", "s"), ("literal", "D"))]
    marks.append((f"{PROPOSAL} (proposed)", result["overall"], "*"))
    for label, e, m in marks:
        ax.plot(e["groups"][PARETO_GROUPS[0]], e["groups"][PARETO_GROUPS[1]], ls="none", marker=m, ms=11 if m == "*" else 8,
                color="C3" if m == "*" else "0.2", label=f"{label}: all {e['groups']['all']:.2f}")
    ax.set_xlabel(f"RMS residual, {PARETO_GROUPS[0]} figures (fc, PM, GM)")
    ax.set_ylabel(f"RMS residual, {PARETO_GROUPS[1]} figures")
    ax.set_title("Every reading the search evaluated: the open loop against the observer\n"
                 "(RMS residual; 1 is the report's tolerance for 'reproduces')", fontsize=10)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return save_figure(fig, path)


def consistency_lines(result: dict, png: Path | None = None, drive_file: Path | None = None) -> list[str]:
    """What ``hdd-bench consistency`` prints (Markdown tables; the same as the report's section)."""
    named, best, overall = result["named"], result["best"], result["overall"]
    lines = [f"Joint search of the interpretation keys ({'quick grids' if result['quick'] else 'full grids'}, seed "
             f"{result['seed']}): {result['evaluations']} readings evaluated ({result['refused']} refused: an unstable "
             f"loop or a run that diverged) in {result['wall_s']:.0f} s.", "",
             f"Residual: each of the {len(PUBLISHED_FIGURES)} published simulation figures' deviation over the report's "
             "tolerance for 'reproduces' (15 % of a value, 5 points of a reduction, 3 dB of a stepped band), RMS over "
             "the figures.",
             ""]
    readings = {"rigid_once (default)": named["rigid_once"], "literal": named["literal"],
                **{f"best on {d}": best[d] for d in best}, f"proposed ({PROPOSAL})": overall}
    lines += ["The keys:", ""] + key_table({n: e["reading"]["values"] for n, e in readings.items()})
    lines += ["Every figure:", ""] + figure_table(readings)
    lines += ["Margins (" + criteria_text(result["criteria"]) + "):", ""]
    lines += margins_table({n: e["margins"] for n, e in readings.items()})
    lines += [f"What each key of the proposal contributes (keys that buy less than {PRUNE_RESIDUAL:g} of residual are put back "
              f"at their default; the search's best before that: {result['found']['label']}, residual "
              f"{result['found']['groups']['all']:.2f}):", ""] + contributions_table(result["contributions"])
    lines += [f"The Pareto front between the {PARETO_GROUPS[0]} and the {PARETO_GROUPS[1]} figures, over every reading "
              "evaluated:", ""]
    lines += pareto_table(result["pareto"])
    v = result["verdict"]
    lines += [verdict_text(v, named["rigid_once"], overall), ""]
    if png:
        lines += [f"figure: {png}"]
    if drive_file:
        lines += [f"drive configuration: {drive_file}"]
    return lines


def verdict_text(v: dict, default: dict, proposed: dict) -> str:
    g0, g1 = default["groups"], proposed["groups"]
    head = (f"The proposal ({proposed['label']}) has a residual of {g1['all']:.2f} against the default's "
            f"{g0['all']:.2f} ({proposed['reproduced']} figures within the tolerance against {default['reproduced']}); ")
    if v["replace_default"]:
        return head + ("it fits every group at least as well and keeps the margins: a candidate for the default. "
                       "The default stays rigid_once, which moves no key to the edge of what the text allows "
                       "(docs/model.md, section 9); --drive joint_fit runs the fitted reading.")
    why = []
    if not v["better_overall"]:
        why.append("it does not fit better overall")
    if v["worse_groups"]:
        why.append("it fits " + ", ".join(v["worse_groups"]) + " worse")
    if not v["margins_accepted"]:
        why.append("it does not keep the margins")
    return head + "the default stays: " + "; ".join(why) + "."


# ---- the campaign report's section ------------------------------------------------------------------

def _complete(figs: dict) -> bool:
    return all(figs.get(f.id) is not None for f in PUBLISHED_FIGURES)


def consistency_section(runs: dict, bags: dict, labels: dict[str, str], params: dict[str, dict],
                        open_loops: dict[str, dict], out: Path, log=None) -> list[str]:
    """Every reading of the campaign that has every figure's runs, and the proposal ``joint_fit``
    (simulated in memory with the campaign's seed where the campaign did not run it), against every
    published figure at once: the residual per figure, the margins, what each of the proposal's keys
    contributes; with ``consistency.json`` in the folder (``hdd-bench consistency --out``), the search's
    Pareto front too.  Empty for a folder without a whole paper campaign on some drive."""
    log = log or (lambda _m: None)
    ok = {rid: m for rid, m in runs.items() if m.get("status") == "ok" and rid in bags}
    evals: dict[str, dict] = {}
    margins: dict[str, dict] = {}
    values: dict[str, dict] = {}
    seed = None
    for tag, label in labels.items():
        figs = figures_from_runs(ok, tag, open_loops.get(tag))
        if not _complete(figs):
            continue
        res = figure_residuals(figs)
        evals[label] = {"figures": figs, "residuals": res, "groups": group_residuals(res)}
        dob = bags[run_id_of("sine100", "dob", tag)].config["params"]
        margins[label] = margins_of(dob)
        values[label] = key_values(dob)
        seed = params[tag]["bench"]["seed"] if seed is None else seed
    if not evals:
        return []
    proposal_file = config_dir() / "drives" / f"{PROPOSAL}.yaml"
    contrib = []
    if proposal_file.exists() and not any(label.split()[0] == PROPOSAL or label.startswith(f"{PROPOSAL} ")
                                          for label in evals):
        log(f"consistency: the {PROPOSAL} reading, simulated in memory")
        ev = evaluate_reading(Reading.of(PROPOSAL), seed)
        if not ev.error:
            evals[PROPOSAL] = {"figures": ev.figures, "residuals": ev.residuals, "groups": ev.groups}
            margins[PROPOSAL] = ev.margins
            from hdd_bench.run import build_run
            p = build_run("sine100", "dob", drive=PROPOSAL, bench={"seed": seed}).params
            values[PROPOSAL] = key_values(p)
            base = reading_of(p)
            contrib = key_contributions(ReadingEvaluation(base, ev.figures, ev.residuals, ev.margins), seed)
    lines = ["## Every interpretation key at once: which reading fits the paper", "",
             "The tables above judge each reading one key at a time. Here every published simulation figure is set "
             "beside the bench's at once, for each named reading: its residual is the deviation over the tolerance "
             "these tables give 'reproduces' (15 % of a value, 5 points of a reduction, 3 dB of a stepped band), so "
             f"|r| <= 1 is that verdict, and a reading's residual is the RMS over the {len(PUBLISHED_FIGURES)} figures. "
             f"`{PROPOSAL}` is the reading `hdd-bench consistency` proposes from a joint search of the keys within the "
             "bounds the text allows (docs/model.md, section 9)"
             + ("; it is simulated here in memory with the campaign's seed, its runs as the campaign's." if PROPOSAL in evals
                else "."), "",
             *key_table(values), *figure_table(evals),
             "Margins (" + criteria_text(MARGIN_CRITERIA) + "):", "",
             *margins_table(margins)]
    if contrib:
        lines += [f"What each key of `{PROPOSAL}` contributes:", "", *contributions_table(contrib)]
    study = Path(out) / "consistency.json"
    if study.exists():
        result = json.loads(study.read_text())
        png = pareto_figure(result, Path(out) / "figures" / "consistency_pareto.png")
        lines += [f"The search (`{study.name}`, {result['evaluations']} readings in {result['wall_s']:.0f} s): the "
                  f"Pareto front between the {PARETO_GROUPS[0]} and the {PARETO_GROUPS[1]} figures.", "",
                  *pareto_table(result["pareto"]),
                  f"![consistency Pareto front]({png.relative_to(out)})", ""]
    else:
        lines += ["`hdd-bench consistency --out DIR` runs the search (about 30 s on two idle cores) and writes "
                  "`consistency.json`; with it in this folder the report adds the Pareto front between the open-loop "
                  "figures and the observer results.", ""]
    return lines
