"""Which runs of a population keep their bag (``keep_bags``), and the bags kept by simulating the
run again.

A run that keeps no bag computes its metrics as it runs and leaves its record
(:mod:`hdd_bench.campaigns.population.records`).  The bags a rule names before
anything runs (``all``, a seeded ``sample``, and every FxLMS training run, whose weights the
frozen runs load) are written as the runs run.  The bags a rule names from the results (``failed``,
the ``worst`` and ``best`` per profile, set and metric) are made afterwards by re-simulation: a
run is deterministic (its seeds are in its configuration), so the bag written the second time
holds the samples the first run had, to the last bit (tests/test_population_scale.py compares
them with the bags of a population that kept every bag).
"""
from __future__ import annotations

import numpy as np

from hdd_bench.core import parse_run_id, run_id_of
from hdd_bench.plans import RANKED_METRICS


def is_training(run_id: str) -> bool:
    return run_id.startswith("train_")


def bags_as_they_run(rules: list[dict], run_ids: list[str]) -> set[str] | None:
    """The runs whose bag is written as they run: None for every run's (``all``); otherwise the
    training runs and the runs of each ``sample`` rule (:func:`sampled`)."""
    if any("all" in r for r in rules):
        return None
    keep = {rid for rid in run_ids if is_training(rid)}
    for r in rules:
        if "sample" in r:
            keep |= sampled(r, run_ids)
    return keep


def sampled(rule: dict, run_ids: list[str]) -> set[str]:
    """``sample`` runs drawn without replacement by ``default_rng(seed)`` from the population's runs
    (not the training runs) in run-id order: the same runs whatever the workers or the order they ran in."""
    pool = sorted(rid for rid in run_ids if not is_training(rid))
    n = min(rule["sample"], len(pool))
    picks = np.random.default_rng(rule["seed"]).choice(len(pool), size=n, replace=False) if n else []
    return {pool[int(i)] for i in picks}


def bags_to_keep(rules: list[dict], runs: dict, statistics: dict, run_ids: list[str]) -> dict[str, list[str]]:
    """Every run whose bag the rules keep, with why (``all``, ``failed``, ``sample``, ``training``,
    ``worst 2 of pes_3sigma_um``, ...).

    ``runs`` is summary.json's, ``statistics`` the population's (:func:`population_statistics`: its
    ``per_drive`` values give the time off track).  ``failed`` keeps the runs that ran and failed
    (a run never started has its record only: there is no bag to make).  ``worst`` and ``best``
    rank the runs that ended ok in each group of one profile and controller set among the drawn
    drives (and apart among the sweep's), by ``metric``, the worse end as :data:`RANKED_METRICS` says;
    runs without the value (a metric the profile does not give) are not ranked."""
    why: dict[str, list[str]] = {}

    def add(rid: str, reason: str) -> None:
        why.setdefault(rid, []).append(reason)

    if not any("all" in r for r in rules):
        for rid in run_ids:
            if is_training(rid):
                add(rid, "training")
    for r in rules:
        if "all" in r:
            for rid in run_ids:
                add(rid, "all")
        elif "sample" in r:
            for rid in sorted(sampled(r, run_ids)):
                add(rid, "sample")
        elif "failed" in r:
            for rid in run_ids:
                status = str((runs.get(rid) or {}).get("status", "ok"))
                if status != "ok" and not status.startswith("failed: not run"):
                    add(rid, "failed")
        else:
            for rid, reason in _ranked(r, runs, statistics, run_ids):
                add(rid, reason)
    return why


def _ranked(rule: dict, runs: dict, statistics: dict, run_ids: list[str]):
    metric, higher_worse = rule["metric"], RANKED_METRICS[rule["metric"]]
    groups: dict[tuple, list] = {}
    for rid in run_ids:
        m = runs.get(rid) or {}
        if is_training(rid) or "@" not in rid or m.get("status") != "ok":
            continue
        p = parse_run_id(rid, m.get("profile"))
        kind = "drives" if p.tag.startswith("d") else "sweep" if p.tag.startswith("s") else None
        if kind is None:
            continue
        per_drive = statistics.get(kind, {}).get(run_id_of(p.profile, p.controller_set), {}).get("per_drive", {})
        value = m.get(metric, (per_drive.get(p.tag) or {}).get(metric))
        if isinstance(value, (int, float)) and np.isfinite(value):
            groups.setdefault((kind, p.profile, p.controller_set), []).append((float(value), rid))
    for g in groups.values():
        g.sort(reverse=higher_worse)          # worst first
        for side, part in (("worst", g[:rule["worst"]]), ("best", g[::-1][:rule["best"]])):
            for i, (_, rid) in enumerate(part):
                yield rid, f"{side} {i + 1} of {metric}"
