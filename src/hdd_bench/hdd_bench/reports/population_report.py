"""The population report: ``population.md``, the same as one HTML page (``population.html``,
:mod:`hdd_bench.reports.report_html`) and its figures, from ``summary.json``'s population section (itself
computed from the bags)."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.ticker import MaxNLocator

from hdd_bench.reports.plots import save_figure
from hdd_bench.reports.report_html import render
from hdd_common.md_table import header, row


def _fmt(v, nd=2) -> str:
    return "-" if v is None else f"{v:.{nd}f}"


def table(stats: dict) -> list[str]:
    rows = header("profile", "controller set", "drives", "failed", "PES RMS mean / 3-sigma / worst [um]",
                  "reduction vs fb mean / worst [%]", "time off track mean / worst [%]", "events mean / worst",
                  "yield")
    for name, s in stats.items():
        p, r, f, e = s["pes_rms_um"], s["reduction_pct"], s["off_track_fraction"], s["off_track_events"]
        yld = "-" if s["yield"] is None else f"{100 * s['yield']:.0f} %"
        rows.append(row(s["profile"], s["controller_set"], s["drives"], s["failed"],
                        f"{_fmt(p['mean'], 3)} / {_fmt(p['three_sigma'], 3)} / {_fmt(p['worst'], 3)}",
                        f"{_fmt(r['mean'], 1)} / {_fmt(r['worst'], 1)}",
                        f"{_fmt(None if f['mean'] is None else 100 * f['mean'], 3)} / "
                        f"{_fmt(None if f['worst'] is None else 100 * f['worst'], 3)}",
                        f"{_fmt(e['mean'], 1)} / {_fmt(e['worst'], 0)}", yld))
    return rows


def zero_yield_note(stats: dict, threshold_um: float) -> str | None:
    """A sentence for the sets whose every drive ran and left the track at least once (a yield
    of 0 % reads like a failure, but at a strong profile every drive can cross the threshold):
    None when no such set."""
    zero = [s for s in stats.values() if s["yield"] == 0.0 and s["off_track_events"].get("n")]
    if not zero:
        return None
    names = ", ".join(f"{s['profile']} {s['controller_set']}" for s in zero)
    return (f"Yield 0 % ({names}): every drive ran, and each crossed {threshold_um:.3f} um at least once. "
            "The yield counts drives with no excursion at all; at this profile the time off track and the "
            "events per drive tell the sets apart.")


def box_and_histograms(stats: dict, path: Path) -> Path:
    # a set whose every run failed has no value to draw: it is left out (the table says so)
    data = {n: [d["pes_rms_um"] for d in s["per_drive"].values() if d.get("pes_rms_um") is not None]
            for n, s in stats.items() if s["drives"]}
    names = [n for n, values in data.items() if values]
    fig, (ax_b, ax_h) = plt.subplots(1, 2, figsize=(11, 4.2))
    if names:
        ax_b.boxplot([data[n] for n in names], tick_labels=[stats[n]["controller_set"] for n in names], showfliers=True)
    else:
        ax_b.text(0.5, 0.5, "no run finished", ha="center", va="center", transform=ax_b.transAxes)
    ax_b.set_ylabel("PES RMS across drives [um]")
    ax_b.set_title("PES per controller set (box: quartiles, whiskers 1.5 IQR)")
    ax_b.grid(True, axis="y", alpha=0.3)
    reductions = {n: [d["reduction_pct"] for d in stats[n]["per_drive"].values() if d["reduction_pct"] is not None]
                  for n in names}
    every = [r for red in reductions.values() for r in red]
    bins = np.linspace(min(every), max(every), 41) if every else 20      # one set of bins for every set
    for n, red in reductions.items():
        if red:
            ax_h.hist(red, bins=bins, alpha=0.6, label=stats[n]["controller_set"])
    ax_h.set_xlabel("PES RMS reduction against feedback only, same drive [%]")
    ax_h.set_ylabel("drives")
    ax_h.yaxis.set_major_locator(MaxNLocator(integer=True))     # a count of drives has no half drive
    ax_h.set_title("Distribution of reductions")
    if ax_h.get_legend_handles_labels()[0]:
        ax_h.legend()
    ax_h.grid(True, alpha=0.3)
    return save_figure(fig, path)


def sweep_figure(sweep: dict, drives: dict, key: str, nominal: float | None, path: Path) -> Path:
    node, name = key.split(".", 1)
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for n, s in sweep.items():
        pts = sorted((drives[t][node][name], d["reduction_pct"]) for t, d in s["per_drive"].items()
                     if d["reduction_pct"] is not None)
        if pts:
            x = np.array([p[0] for p in pts]) - (nominal or 0.0)
            ax.plot(x * 1e3, [p[1] for p in pts], "o-", label=s["controller_set"])
    ax.set_xlabel(f"{name} offset from the nominal [mm]" if nominal is not None else f"{name} [x1e-3]")
    ax.set_ylabel("PES RMS reduction against feedback only [%]")
    ax.set_title(f"Sweep of {key}\nthe fixed IIR (designed on the nominal) against the FxLMS (trained per drive)")
    ax.grid(True, alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend()
    return save_figure(fig, path)


def write_population_report(out: Path, summary: dict) -> Path:
    out = Path(out)
    pop = summary["population"]
    st = pop["statistics"]
    lines = [f"# Population {summary.get('campaign', '')}", "",
             f"{pop['drives']} drives drawn with seed {pop['seed']}; FxLMS: {pop['fxlms']}. "
             f"Off track: |PES| beyond {st['threshold_um']:.3f} um ({100 * pop['write_inhibit_fraction']:.0f} % of a "
             f"{pop['track_pitch_m'] * 1e6:.1f} um track pitch); an event is one excursion beyond it, the yield the "
             "fraction of drives with none. Failed runs are counted and left out of the statistics.", "",
             "Varied: " + ", ".join(f"`{k}` {v}" for k, v in pop["vary"].items()), ""]
    if st["drives"]:
        lines += ["## Across the drives", ""] + table(st["drives"]) + [""]
        note = zero_yield_note(st["drives"], st["threshold_um"])
        lines += [note, ""] if note else []
        fig = box_and_histograms(st["drives"], out / "figures" / "population_pes.png")
        lines += [f"![PES across drives]({fig.relative_to(out)})", ""]
    if st["sweep"] and pop.get("sweep"):
        lines += ["## Sweep", ""] + table(st["sweep"]) + [""]
        nominal = None
        key = pop["sweep"]["key"]
        if "offsets" in pop["sweep"]:
            # the first sweep drive is the nominal value plus the first offset
            node, name = key.split(".", 1)
            nominal = pop["drives_drawn"]["s000"][node][name] - pop["sweep"]["offsets"][0]
        fig = sweep_figure(st["sweep"], pop["drives_drawn"], key, nominal, out / "figures" / "population_sweep.png")
        lines += [f"![sweep]({fig.relative_to(out)})", ""]
    failed = [f for s in list(st["drives"].values()) + list(st["sweep"].values()) for f in s["failed_runs"]]
    if failed:
        lines += ["## Failed runs", ""] + [f"- {f['run']}: {f['status']}" for f in failed] + [""]
    kept = pop.get("bags_kept")
    if isinstance(kept, dict):         # keep_bags other than all: the bags there are, and why
        rule = ", ".join(", ".join(f"{k} {v}" if v is not True else k for k, v in r.items())
                         for r in pop.get("keep_bags", [])) or "none"
        lines += ["## Bags kept", "",
                  f"keep_bags: {rule}. Every other run computed its metrics as it ran and left its record "
                  "(in `records/`, one file a task) only; the failed, worst and best runs' bags were made by simulating "
                  "them again.", ""]
        lines += [f"- {rid}: {', '.join(v['why'])}" + (f" (simulated again it ended {v['status_again']})"
                                                       if "status_again" in v else "")
                  for rid, v in sorted(kept.items())] + [""]
    deaths, cut = pop.get("worker_deaths") or [], pop.get("interrupted_attempts") or []
    if deaths or cut:
        lines += ["## Workers that died", "",
                  "Dask reruns the runs a dead worker was running (up to its allowed-failures); the run's bag is "
                  "the attempt that finished. An interrupted attempt's bag, recovered to its complete chunks, is "
                  "kept aside as `<run id>.failed-N` and counted nowhere.", ""]
        lines += [f"- worker {d['worker']} (pid {d['pid']}): running {', '.join(d['running']) or '-'}; "
                  f"queued on it {', '.join(d['queued']) or '-'}" for d in deaths]
        lines += [f"- interrupted attempt of {a['run_id']} (pid {a['pid']}): {a['samples_kept']} of "
                  f"{a['samples_planned']} samples on disk, kept as {a['moved_to'] or '-'}"
                  f"{' (an earlier invocation)' if a.get('earlier') else ''}" for a in cut]
        lines += [""]
    md = "\n".join(lines) + "\n"
    path = out / "population.md"
    path.write_text(md, encoding="utf-8")
    # beside it the same as one page, figures by their relative paths, as the campaign report's
    (out / "population.html").write_text(render(md, f"Population {summary.get('campaign', '')}"), encoding="utf-8")
    return path
