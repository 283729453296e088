"""The scorecards' page: ``scorecard.md`` (``hdd-bench score``) or ``leaderboard.md``
(``hdd-bench leaderboard``), the same as one HTML page, and one figure per profile comparing the
sets, all from a merged leaderboard (plain dicts: ``{"suite", "closed", "open", "cards",
"notes"}``, as :func:`hdd_bench.campaigns.merge_scorecards` makes it from scorecards).

Nothing here runs or reads a bag: a leaderboard of scorecards made on other machines is drawn the
same way as one made here.
"""
from __future__ import annotations

from pathlib import Path

import matplotlib
import matplotlib.ticker

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from hdd_bench.reports.plots import save_figure
from hdd_bench.reports.report_html import render
from hdd_common.md_table import header, row

MEASURE_UNITS = {"amplitude": "um", "rms_per_g": "um/G", "peak": "um", "rro": "um", "three_sigma": "um",
                 "response": "um/G"}
MEASURE_WORDS = {"amplitude": "PES amplitude at the drive frequency", "rms_per_g": "PES RMS per base RMS",
                 "peak": "PES peak", "rro": "repeatable PES (RMS of the spindle harmonics)",
                 "three_sigma": "PES 3-sigma", "response": "PES per G, geometric mean over the stepped frequencies"}


def _f(v, nd: int = 3, scale: float = 1.0, unit: str = "") -> str:
    return "-" if v is None else f"{v * scale:.{nd}f}{unit}"


def _pct(v, nd: int = 0) -> str:
    return "-" if v is None else f"{100 * v:.{nd}f} %"


def entries(board: dict) -> list[dict]:
    """Every entry of the leaderboard, closed then open, in rank order."""
    return board["closed"] + board["open"]


def _margins_text(m: dict | None) -> str:
    if not m:
        return "-"
    return f"{_f(m['phase_margin_deg'], 1)} / {_f(m['gain_margin_db'], 2)} / {_f(m['stability_margin'], 3)}"


def leaderboard_rows(board: dict, side: str) -> list[str]:
    """The ranked table of ``board[side]`` (``closed`` or ``open``)."""
    cols = ["rank", "set", "score (PES x fb)", "reduction", "yield", "worst drives' score",
            "nominal PM [deg] / GM [dB] / min |1+L|", "digest", "note"]
    if side == "open":
        cols.insert(8, "changes to the suite")
    rows = header(*cols)
    for e in board[side]:
        card = board["cards"][e["key"]]
        s = e["score"]
        margins = card["margins"]
        m = margins.get("nominal") if margins.get("declared") else None
        cells = [e["rank"] or "-", e["set"], _f(s["value"]), _f(s["reduction_pct"], 1, unit=" %"), _pct(s["yield"]),
                 _f(s["worst_drive_value"]), _margins_text(m) if m else (margins.get("reason") or "-"),
                 f"`{e['digest'][7:19]}`", s["reason"] or ""]
        if side == "open":
            cells.insert(8, "; ".join(f"{c['key']} = {c['value']!r} (suite {c['suite']!r})" for c in card["open"]["changes"]))
        rows.append(row(*cells))
    return rows


def headline_table(board: dict) -> list[str]:
    """The table behind the headline: each profile's measure and weight, and each set's nominal
    ratio to fb on it; the last row the weighted geometric mean, the score."""
    es = entries(board)
    cards = [board["cards"][e["key"]] for e in es]
    if not cards:
        return []
    rows = header("profile", "measure", "weight", *[e["set"] for e in es])
    for name, p in cards[0]["profiles"].items():
        rows.append(row(name, p["measure"], f"{p['weight']:g}",
                        *[_f(c["profiles"].get(name, {}).get("nominal", {}).get("ratio")) for c in cards]))
    rows.append(row("**score**", "weighted geometric mean", f"{sum(p['weight'] for p in cards[0]['profiles'].values()):g}",
                    *[f"**{_f(c['score']['value'])}**" for c in cards]))
    return rows


def profile_rows(board: dict, name: str) -> list[str]:
    """One profile's table: each set's nominal run and its drawn drives."""
    es = entries(board)
    first = board["cards"][es[0]["key"]]["profiles"][name]
    unit = MEASURE_UNITS[first["measure"]]
    rows = header("set", f"measure [{unit}]", f"fb [{unit}]", "ratio", "reduction", "PES 3-sigma [um]",
                  "off track", "DAC saturated", "drawn drives ok", "worst drive: ratio (drive)",
                  "worst drive: 3-sigma [um]", "status")
    for e in es:
        p = board["cards"][e["key"]]["profiles"][name]
        n, pop = p["nominal"], p["population"]
        rows.append(row(e["set"], _f(n.get("measure")), _f(n.get("fb_measure")), _f(n.get("ratio")),
                        _f(n.get("reduction_pct"), 1, unit=" %"), _f(n.get("pes_3sigma_um")),
                        _pct(n.get("off_track_fraction"), 2), _pct(n.get("dac_saturation_fraction"), 2),
                        f"{pop['ok']} / {pop['drives']}",
                        f"{_f(pop['ratio']['worst'])} ({pop['ratio']['worst_drive'] or '-'})",
                        f"{_f(pop['pes_3sigma_um']['worst'])} ({pop['pes_3sigma_um']['worst_drive'] or '-'})",
                        n["status"]))
    return rows


def margins_rows(board: dict) -> list[str]:
    rows = header("set", "profile", "nominal: PM [deg] / GM [dB] / min |1+L|", "crossover [Hz]",
                  "worst drawn drive", "its PM / GM / min |1+L|", "its largest pole |z|")
    for e in entries(board):
        m = board["cards"][e["key"]]["margins"]
        if not m.get("declared"):
            rows.append(row(e["set"], m.get("profile", "-"), m.get("reason") or "-", "-", "-", "-", "-"))
            continue
        w = m.get("worst_drive") or {}
        nominal = m.get("nominal") or {}
        rows.append(row(e["set"], m["profile"], _margins_text(nominal), _f(nominal.get("crossover_hz"), 0),
                        w.get("drive", "-"), _margins_text(w) if w else "-", _f(w.get("max_pole_radius"), 6)))
    return rows


def cost_rows(board: dict) -> list[str]:
    rows = header("set", "direct, us per sample", "fb, us per sample", "the controllers' us per sample", "compiled",
                  "single mode", "processes mode", "time to score [s]")
    for e in entries(board):
        c = board["cards"][e["key"]].get("cost") or {}
        step, graph = c.get("step") or {}, c.get("graph_modes") or {}

        def mode(name):
            g = graph.get(name)
            if g is None:
                return "not checked"
            if not g.get("runs"):
                return f"no: {g.get('status') or g.get('why')}"
            return "runs, the same metrics as direct" if g.get("same_as_direct") else "runs, metrics differ from direct"
        rows.append(row(e["set"], _f(step.get("us_per_sample"), 2), _f(step.get("fb_us_per_sample"), 2),
                        _f(step.get("controllers_us_per_sample"), 2), "yes" if step.get("compiled") else
                        ("no" if step else "-"), mode("single"), mode("processes"), _f(c.get("score_wall_s"), 1)))
    return rows


def set_section(card: dict) -> list[str]:
    s = card["set"]
    lines = [f"### {s['name']}", "",
             f"{s['description'] or 'controllers ' + ' + '.join(s['controllers'])}. Controllers "
             f"{', '.join(s['controllers'])}; declared in {s['declared_in'] or '-'}; the set's parameters "
             f"`{s['params'] or {}}`; from the command line: "
             + ("; ".join(f"{c['from']}: `{c['values']}`" for c in s["command_line"]) or "none") + ".", "",
             f"Digest `{card['digest']}`{'; **open**' if card['open']['open'] else ''}.", ""]
    lost = card["population"]["lost"]
    if lost:
        lines += [f"Drawn drives lost ({len(lost)} of {card['population']['drives']}):", ""]
        lines += [f"- {x['drive']}: {x['why']}" for x in lost] + [""]
    lines += header("controller", "source", "compiled", "linear model", "parameters (nominal drive, "
                    f"{next(iter(card['controllers'].values()), {}).get('profile', '-')})")
    for name, c in card["controllers"].items():
        params = ", ".join(f"{k} = {v['length']} values" if isinstance(v, dict) and "sha256" in v else f"{k} = {v}"
                           for k, v in c["parameters"].items() if k != "sample_time_s")
        lines.append(row(name, c["source"], "yes" if c["compiled"] else "no", "yes" if c["linear_model"] else "no", params))
    prov = card.get("provenance") or {}
    if prov:
        pk = ", ".join(f"{k} {v}" for k, v in {**(prov.get("packages") or {}), **(prov.get("plugins") or {})}.items()
                       if v)
        lines += ["", f"Made with Python {prov.get('python')} on {prov.get('platform')}, {prov.get('mode')} mode, "
                      f"{prov.get('workers')} worker(s), {prov.get('created')}; {pk}.", ""]
    return lines


def profile_figure(board: dict, name: str, path: Path) -> Path:
    """One profile's figure: each set's nominal PES ratio to fb (bars, log scale, fb at 1) with the
    drawn drives' median and worst; for stepped sines beside it the ratio per frequency."""
    es = entries(board)
    cards = [board["cards"][e["key"]] for e in es]
    first = cards[0]["profiles"][name]
    stepped = first["measure"] == "response"
    fig, axes = plt.subplots(1, 2 if stepped else 1, figsize=(12 if stepped else 7.5, 4.8), squeeze=False)
    ax = axes[0, 0]
    x = np.arange(len(es))
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    nominal = [c["profiles"][name]["nominal"].get("ratio") for c in cards]
    med = [c["profiles"][name]["population"]["ratio"]["median"] for c in cards]
    worst = [c["profiles"][name]["population"]["ratio"]["worst"] for c in cards]
    heights = [v if v is not None else np.nan for v in nominal]
    ax.bar(x, heights, color=[colors[i % len(colors)] for i in range(len(es))], alpha=0.8, label="nominal drive")
    ax.plot(x, [v if v is not None else np.nan for v in med], "k_", markersize=18, mew=2, label="drawn drives: median")
    ax.plot(x, [v if v is not None else np.nan for v in worst], "rv", label="drawn drives: worst")
    for i, v in enumerate(nominal):
        top = max([y for y in (v, med[i], worst[i]) if y is not None] or [1.0])     # above the markers
        ax.annotate("not run" if v is None else f"{v:.3g}", (x[i], top), ha="center", va="bottom", fontsize=8,
                    xytext=(0, 6), textcoords="offset points")
    ax.axhline(1.0, color="0.3", lw=1, ls="--", label="feedback only")
    ax.set_yscale("log")
    ax.set_xticks(x, [e["set"] + (" (open)" if e["open"] else "") for e in es], rotation=30, ha="right")
    ax.set_ylabel(f"{first['measure']}: ratio to feedback only\n(the same drive)")
    ax.yaxis.set_major_formatter(matplotlib.ticker.FormatStrFormatter("%g"))
    ax.yaxis.set_minor_locator(matplotlib.ticker.LogLocator(subs=(2.0, 5.0)))
    ax.yaxis.set_minor_formatter(matplotlib.ticker.FormatStrFormatter("%g"))
    ax.margins(y=0.15)
    ax.tick_params(axis="y", which="minor", labelsize=7)
    shown = name if name == first["profile"] else f"{name} ({first['profile']})"
    ax.set_title(f"{shown}: PES against feedback only (lower is better)")
    ax.grid(True, axis="y", which="both", alpha=0.3)
    ax.legend(fontsize=8, loc="lower left", bbox_to_anchor=(0.0, 1.08), ncol=4, frameon=False)
    if stepped:
        ax2 = axes[0, 1]
        for i, (e, c) in enumerate(zip(es, cards)):
            n = c["profiles"][name]["nominal"]
            if n.get("ratio_per_freq"):
                ax2.semilogx(n["freq_hz"], 20 * np.log10(n["ratio_per_freq"]), "o-", ms=3, color=colors[i % len(colors)],
                             label=e["set"])
        ax2.axhline(0.0, color="0.3", lw=1, ls="--")
        ax2.set_xlabel("frequency [Hz]")
        ax2.set_ylabel("|PES / PES_fb| [dB], nominal drive")
        ax2.set_title("stepped sines: the ratio at each frequency")
        ax2.grid(True, which="both", alpha=0.3)
        if ax2.get_legend_handles_labels()[0]:
            ax2.legend(fontsize=8)
    return save_figure(fig, path)


def scorecard_markdown(board: dict, figures: dict[str, str], title: str, note: str = "") -> str:
    """The page's Markdown; ``figures`` maps each profile to its figure's path relative to the page."""
    suite = board["suite"]
    es = entries(board)
    any_card = board["cards"][es[0]["key"]] if es else None
    lines = [f"# {title}", ""]
    if note:
        lines += [note, ""]
    lines += [f"Suite `{suite['name']}` version {suite['version']}, content hash `{suite['hash']}`"
              f"{'; baseline ' + suite['baseline_hash'] if suite.get('baseline_hash') else ''}. {suite['description']}", ""]
    if any_card:
        s = any_card["score"]
        lines += [f"The score is the weighted geometric mean, over the profiles, of the nominal drive's PES ratio to "
                  f"feedback only on the same drive (lower is better; feedback only is 1.000). A set is ranked by it "
                  f"when it is stable and accepted on at least {100 * s['min_yield']:.0f} % of the "
                  f"{any_card['population']['drives']} drawn drives (its yield: a refused or failed run loses its "
                  "drive); 'worst drives' score' is the same mean over each profile's worst drawn drive. Open "
                  "scorecards (a plant, profile or bench value of the suite changed) are ranked apart. The "
                  "definitions are in docs/scoring.md.", ""]
    lines += ["## Leaderboard", ""] + leaderboard_rows(board, "closed") + [""]
    if board["open"]:
        lines += ["## Open scorecards, ranked apart", "",
                  "These runs changed a value the suite fixes, so they are not comparable with the closed ones.", ""]
        lines += leaderboard_rows(board, "open") + [""]
    if board["notes"]:
        lines += ["## Notes", ""] + [f"- {n}" for n in board["notes"]] + [""]
    if not es:
        return "\n".join(lines) + "\n"
    lines += ["## The headline's table", "",
              "Each set's nominal ratio to feedback only per profile, with the profile's weight; the score is "
              "exp(sum w ln ratio / sum w).", ""] + headline_table(board) + [""]
    lines += ["## Profiles", ""]
    for name, p in any_card["profiles"].items():
        lines += [f"### {name}", "", f"`{p['profile']}`; measure `{p['measure']}`: {MEASURE_WORDS[p['measure']]} "
                  f"[{MEASURE_UNITS[p['measure']]}]; weight {p['weight']:g}.", ""]
        if name in figures:
            lines += [f"![{name}]({figures[name]})", ""]
        lines += profile_rows(board, name) + [""]
    lines += ["## Stability margins", "",
              "From the declared linear models, on the nominal drive and on the drawn drive of smallest "
              "min |1 + L|, each as designed for the margins' profile.", ""] + margins_rows(board) + [""]
    lines += ["## Cost", "",
              "Wall-clock figures of the machine that scored (outside the digest): the direct mode's time per "
              "sample, the fastest of a few runs, beside feedback only's; whether a short run of the set runs in "
              "the graph modes and gives the direct mode's metrics; the time its runs took.", ""] + cost_rows(board) + [""]
    lines += ["## The sets", ""]
    for e in es:
        lines += set_section(board["cards"][e["key"]])
    return "\n".join(lines) + "\n"


def write_scorecard_report(out: Path, board: dict, name: str = "scorecard", title: str = "Scorecards",
                           note: str = "") -> Path:
    """Write ``out/<name>.md``, ``out/<name>.html`` and ``out/figures/<name>_<profile>.png``;
    returns the Markdown's path."""
    out = Path(out)
    figures = {}
    es = entries(board)
    if es:
        for profile in board["cards"][es[0]["key"]]["profiles"]:
            fig = profile_figure(board, profile, out / "figures" / f"{name}_{profile}.png")
            figures[profile] = fig.relative_to(out).as_posix()
    md = scorecard_markdown(board, figures, title, note)
    path = out / f"{name}.md"
    path.write_text(md, encoding="utf-8")
    (out / f"{name}.html").write_text(render(md, title), encoding="utf-8")
    return path


def leaderboard_lines(board: dict, page: Path | None = None) -> list[str]:
    """The ranked table as the command line prints it."""
    s = board["suite"]
    lines = [f"suite {s['name']} v{s['version']} ({s['hash'][:19]}...)"]
    width = max([len(e["set"]) for e in entries(board)] + [3])
    for side in ("closed", "open"):
        if not board[side]:
            continue
        if side == "open":
            lines.append("open scorecards (a value of the suite changed), ranked apart:")
        lines.append(f"  {'rank':>4}  {'set':<{width}}  {'score':>6}  {'reduction':>9}  {'yield':>5}  {'worst drives':>12}")
        for e in board[side]:
            sc = e["score"]
            lines.append(f"  {e['rank'] or '-':>4}  {e['set']:<{width}}  {_f(sc['value']):>6}  "
                         f"{_f(sc['reduction_pct'], 1, unit=' %'):>9}  {_pct(sc['yield']):>5}  "
                         f"{_f(sc['worst_drive_value']):>12}" + (f"  {sc['reason']}" if sc["reason"] else ""))
    lines += [f"note: {n}" for n in board["notes"]]
    if page is not None:
        lines.append(f"page: {page} (and .html)")
    return lines
