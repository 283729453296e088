"""A population's summary: summary.json's runs and the statistics across drives (PES, reduction,
time off track, yield) per profile and controller set."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from hdd_bench.campaigns.campaign import summarize
from hdd_bench.core import parse_run_id, run_id_of
from hdd_bench.plans import PopulationSpec


def summarize_population(out: Path, header: dict, spec: PopulationSpec, results: list[dict]) -> tuple[dict, dict]:
    """summary.json's runs (:func:`hdd_bench.campaigns.campaign.summarize`) and the statistics across drives
    (:func:`population_statistics`) of the bags in ``out``.  What the tasks of ``results`` summarized
    already (their ``summary``, :func:`hdd_bench.campaigns.population.tasks.run_summary`) is taken
    as it is: only the other bags (of earlier invocations, or unreadable in the worker) are read here.

    The runs that kept no bag have their record only (``out/records``,
    :mod:`hdd_bench.campaigns.population.records`): their metrics are the ones they
    computed as they ran, and the reductions against the same drive's fb run are paired again
    over every run; every run of summary.json has ``bag_kept``."""
    from hdd_bench.analysis import pair_reductions
    from hdd_bench.campaigns.population.records import read_records
    read = {r["run_id"]: r["summary"] for r in results if "summary" in r and (Path(out) / r["run_id"]).is_dir()}
    summary = summarize(out, header, metrics={rid: v["metrics"] for rid, v in read.items()})
    records = {r["run_id"]: r["summary"] for r in results if r.get("bag_kept") is False and "summary" in r}
    records.update({rid: r["summary"] for rid, r in read_records(out, skip=set(records)).items()})
    runs = summary["runs"]
    for rid, m in runs.items():
        m["bag_kept"] = True
    for rid, rec in records.items():
        if rid not in runs:
            runs[rid] = {**rec["metrics"], "bag": None, "bag_kept": False}
            read[rid] = rec
    if records:
        summary["runs"] = runs = dict(sorted(runs.items()))
        pair_reductions(runs)
    statistics = population_statistics(summary["runs"], out, spec,
                                       off_track_of={rid: v["off_track"] for rid, v in read.items() if "off_track" in v})
    return summary, statistics


def off_track(pes_m: np.ndarray, threshold_m: float) -> tuple[float, int]:
    """Fraction of samples with |PES| beyond ``threshold_m``, and the number of excursions (events:
    runs of consecutive samples beyond it)."""
    above = np.abs(np.asarray(pes_m)) > threshold_m
    if above.size == 0:
        return 0.0, 0
    starts = int(above[0]) + int(np.count_nonzero(above[1:] & ~above[:-1]))
    return float(np.mean(above)), starts


def _stats(values: list[float], worse: str = "higher") -> dict:
    """Mean, 3 sigma, worst and best of ``values`` across drives; ``worse`` says which way is worse
    (``higher`` for PES and time off track, ``lower`` for a reduction)."""
    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], dtype=float)
    if v.size == 0:
        return {"n": 0, "mean": None, "three_sigma": None, "worst": None, "best": None}
    hi, lo = float(np.max(v)), float(np.min(v))
    worst, best = (hi, lo) if worse == "higher" else (lo, hi)
    return {"n": int(v.size), "mean": float(np.mean(v)), "three_sigma": float(3 * np.std(v)), "worst": worst,
            "best": best}


def population_statistics(runs: dict, out: Path, spec: PopulationSpec, off_track_of: dict | None = None) -> dict:
    """Per profile and controller set, across the drawn drives (tags d###) and the sweep (s###).

    ``runs`` is summary.json's; the off-track figures are ``off_track_of[run id]`` (fraction,
    excursions) where given (the workers' :func:`hdd_bench.campaigns.population.tasks.run_summary`),
    else read from each run's PES in its bag in ``out``, one bag at a time."""
    given = off_track_of or {}
    from hdd_bench.analysis import window
    from hdd_bench.bags import read_run_bag
    groups: dict[tuple, dict] = {}
    for rid, m in sorted(runs.items()):
        if "@" not in rid:
            continue
        parsed = parse_run_id(rid, m.get("profile"))
        tag, profile, cset = parsed.tag, parsed.profile, parsed.controller_set
        kind = "drives" if tag.startswith("d") else "sweep" if tag.startswith("s") else None
        if kind is None or rid.startswith("train_"):
            continue
        g = groups.setdefault((kind, profile, cset),
                              {"tags": [], "pes_rms_um": [], "reduction_pct": [], "off_track_fraction": [],
                               "off_track_events": [], "failed": []})
        if m.get("status") != "ok":
            g["failed"].append({"run": rid, "status": m.get("status")})
            continue
        if rid in given:
            frac, events = given[rid]
        else:
            bag = read_run_bag(Path(out) / rid, topics={"/drive/pes"})
            frac, events = off_track(bag.signal("pes")[window(bag)], spec.threshold_m)
        g["tags"].append(tag)
        g["pes_rms_um"].append(m.get("pes_rms_um"))
        g["reduction_pct"].append(m.get("reduction_pct"))
        g["off_track_fraction"].append(frac)
        g["off_track_events"].append(events)
    out = {"drives": {}, "sweep": {}, "threshold_um": spec.threshold_m * 1e6}
    for (kind, profile, cset), g in groups.items():
        ev = np.asarray(g["off_track_events"])
        out[kind][run_id_of(profile, cset)] = {
            "profile": profile, "controller_set": cset, "drives": len(g["tags"]), "failed": len(g["failed"]),
            "failed_runs": g["failed"], "pes_rms_um": _stats(g["pes_rms_um"]),
            "reduction_pct": _stats(g["reduction_pct"], worse="lower"),
            "off_track_fraction": _stats(g["off_track_fraction"]),
            "off_track_events": _stats([float(e) for e in ev]),
            # a drive whose controller could not run (refused as unstable, or failed) is a lost
            # drive: the yield counts every drawn drive
            "yield": float(np.sum(ev == 0) / (ev.size + len(g["failed"]))) if ev.size + len(g["failed"]) else None,
            "per_drive": {t: {"pes_rms_um": p, "reduction_pct": r, "off_track_fraction": f, "off_track_events": int(e)}
                          for t, p, r, f, e in zip(g["tags"], g["pes_rms_um"], g["reduction_pct"],
                                                   g["off_track_fraction"], g["off_track_events"])}}
    return out
