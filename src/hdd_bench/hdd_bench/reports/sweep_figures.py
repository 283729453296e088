"""The report's sweep section: each metric of a campaign's swept runs against the swept values.

A campaign entry's ``sweep:`` (:mod:`hdd_bench.plans.sweeps`) makes one run per point, whose
summary.json entry holds its values under ``sweep``.  Runs of the same profile, controller set
and tag are one sweep: one figure of the main metrics against the first swept key (one line; with
a second key, one line per value of it; with more keys, the table only) and a table of the points.
"""
from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt

from hdd_bench.core import parse_run_id, sweep_value_text
from hdd_bench.reports.plots import save_figure
from hdd_common.md_table import header, row

# summary.json's metrics a sweep is drawn with, and their axis labels
METRICS = {"pes_amp_um": "PES amplitude at the drive frequency [um]", "pes_rms_um": "PES RMS [um]",
           "pes_3sigma_um": "PES 3-sigma [um]", "reduction_pct": "reduction against feedback only [%]"}


def sweep_groups(runs: dict[str, dict]) -> dict[tuple[str, str, str], dict[str, dict]]:
    """The swept runs of ``runs`` (summary.json's), by (profile, controller set, tag), each group's
    runs in the campaign's order (summary.json's, sorted by run id)."""
    groups: dict[tuple[str, str, str], dict[str, dict]] = {}
    for rid, m in runs.items():
        if not m.get("sweep") or "profile" not in m:
            continue
        try:
            p = parse_run_id(rid, m["profile"])
        except ValueError:
            continue
        groups.setdefault((p.profile, p.controller_set, p.tag), {})[rid] = m
    return groups


def _number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _text(v) -> str:
    try:
        return sweep_value_text(v)
    except ValueError:
        return str(v)


def _fmt(v) -> str:
    return "-" if v is None else f"{v:.3g}" if isinstance(v, float) else str(v)


def sweep_figure(points: list[tuple[dict, dict]], keys: list[str], metrics: list[str], title: str, path: Path) -> Path:
    """Each metric (a panel) against ``keys[0]``; with a second key, one line per value of it.

    ``points``: (swept values by full key, the run's summary entry) per point.  A key whose values
    are not all numbers (a string, a list) is drawn at evenly spaced positions, labelled.
    """
    x_key, line_key = keys[0], (keys[1] if len(keys) > 1 else None)
    xs = [v[x_key] for v, _ in points]
    numeric = all(_number(x) for x in xs)
    ticks = list(dict.fromkeys(_text(x) for x in xs))
    pos = (lambda x: float(x)) if numeric else (lambda x: float(ticks.index(_text(x))))
    lines: dict[str, list] = {}
    for v, m in points:
        lines.setdefault(_text(v[line_key]) if line_key else "", []).append((pos(v[x_key]), m))
    paired = bool(line_key) and len(lines) > 1 and all(len(pts) == 1 for pts in lines.values())
    if paired:
        # the keys vary together (zip): one line, each point labelled with the second key's value
        lines = {"": [(pos(v[x_key]), m) for v, m in points]}
    positive = numeric and all(x > 0 for x in xs)
    log_x = positive and max(xs) / min(xs) >= 20.0
    cols = min(2, len(metrics))
    rows = -(-len(metrics) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(5.6 * cols, 3.6 * rows), squeeze=False)
    for ax in axes.flat[len(metrics):]:
        ax.set_visible(False)
    for ax, metric in zip(axes.flat, metrics):
        for label, pts in lines.items():
            pts = sorted((x, m[metric]) for x, m in pts if m.get(metric) is not None)
            if pts:
                ax.plot([p[0] for p in pts], [p[1] for p in pts], "o-",
                        label=f"{line_key.split('.', 1)[1]} = {label}" if label else None)
        if paired:
            for v, m in points:
                if m.get(metric) is not None:
                    ax.annotate(_text(v[line_key]), (pos(v[x_key]), m[metric]), fontsize=7,
                                textcoords="offset points", xytext=(3, 3))
        if log_x:
            ax.set_xscale("log")
        if not numeric:
            ax.set_xticks(range(len(ticks)), ticks, rotation=30)
        ax.set_xlabel(x_key)
        ax.set_ylabel(METRICS[metric])
        ax.grid(True, alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
    fig.suptitle(title)
    return save_figure(fig, path)


def sweep_section(runs: dict[str, dict], out_dir: Path) -> list[str]:
    """The report's lines on the campaign's sweeps (``[]`` if it has none).

    Parameters
    ----------
    runs : dict
        summary.json's ``runs``: run id -> its entry (metrics, ``status``, and ``sweep``: the swept
        values by full key).
    out_dir : Path
        The report's folder: the figures go to ``out_dir/figures/sweep_<profile>_<set>[_<tag>].png``
        and the lines link them relative to it.

    Returns
    -------
    list of str
        Markdown: per sweep a heading, its figure (one or two swept keys) and a table of its points,
        each with its swept values, metrics, status and run id.
    """
    out_dir = Path(out_dir)
    groups = sweep_groups(runs)
    if not groups:
        return []
    lines = ["## Sweeps", "",
             "Each point of a campaign entry's sweep is one run; its reduction is against the feedback-only run "
             "of the same profile and tag (of the same point, when the entry sweeps fb too).", ""]
    for (profile, cset, tag), group in sorted(groups.items()):
        keys = list(dict.fromkeys(k for m in group.values() for k in m["sweep"]))
        points = [(rid, {k: m["sweep"].get(k) for k in keys}, m) for rid, m in group.items()]
        # the table in the order of the values (numbers as numbers: 1, 5, 20), not of the run ids
        points.sort(key=lambda pt: tuple((0, v, "") if _number(v) else (1, 0.0, str(v))
                                         for v in (pt[1][k] for k in keys)))
        ok = [(v, m) for _, v, m in points if m.get("status") == "ok" and all(v[k] is not None for k in keys)]
        metrics = [k for k in METRICS if any(m.get(k) is not None for _, m in ok)]
        name = f"{profile}_{cset}" + (f"@{tag}" if tag else "")
        lines += [f"### {name}: {', '.join(keys)}", ""]
        if ok and metrics and len(keys) <= 2:
            title = f"{name}: {', '.join(k.split('.', 1)[1] for k in keys)}"
            png = sweep_figure(ok, keys, metrics, title,
                               out_dir / "figures" / f"sweep_{profile}_{cset}{'_' + tag if tag else ''}.png")
            lines += [f"![sweep {name}]({png.relative_to(out_dir)})", ""]
        elif len(keys) > 2:
            lines += [f"{len(keys)} keys swept: the table only.", ""]
        lines += header(*keys, *metrics, "status", "run")
        for rid, v, m in points:
            lines.append(row(*(_text(v[k]) if v[k] is not None else "-" for k in keys),
                             *(_fmt(m.get(k)) for k in metrics), m.get("status", "?"), f"`{rid}`"))
        lines.append("")
    return lines
