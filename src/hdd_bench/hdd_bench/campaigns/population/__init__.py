"""Drive populations run: every run of a population file (:mod:`hdd_bench.plans.population_spec`)
fanned out over workers, summarized across drives and reported.

The runs are planned here and built where they run (:class:`hdd_bench.plans.PlannedRun`): a task
carries each run's drive, profile and set, not its built configuration, so the workers build in
parallel what the main process would build one run after another (``--resume`` builds them here:
it compares each bag with its run's configuration).  Graph-mode runs on parallel workers each
claim a free ROS domain.  A drive the bench refuses (an unstable loop) gets a bag per run that
records why; failed runs are left out of the statistics and counted.  Nothing about a population
stops it.
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from hdd_bench.bags import OutputLock, StoreURL, check_disk, check_output_folder, output_store, staged_store
from hdd_bench.campaigns.campaign import not_run_bag, plan_resume, write_atomically
from hdd_bench.campaigns.population.cluster import check_runs_per_task, execute
from hdd_bench.campaigns.population.deaths import worker_deaths
from hdd_bench.campaigns.population.keep import bags_as_they_run, bags_to_keep
from hdd_bench.campaigns.population.records import read_records, record_of
from hdd_bench.campaigns.population.statistics import summarize_population
from hdd_bench.campaigns.population.tasks import aside, collect_attempts, config_hash_of, failed_record
from hdd_bench.plans import PlannedRun, plan_population
from hdd_common.params import ConfigError


def run_population(path: Path, out: Path, mode: str = "direct", workers: int = 1, scheduler: str | None = None,
                   quiet: bool = False, resume: bool = False, runs_per_task: int | None = None) -> dict:
    """Validate, run, summarize (``summary.json`` with its ``population`` section) and report.

    With ``resume``, runs whose bag in ``out`` is finished and ok with the same configuration are
    kept; the rest (absent, unfinished, failed: moved to ``<run id>.failed-N``) run again.
    ``runs_per_task``: how many of a drive's runs a Dask task runs (default:
    :func:`hdd_bench.campaigns.population.cluster.task_groups`).  ``out`` may be an object store's
    URL (``s3://bucket/prefix``, :class:`hdd_bench.bags.OutputStore`): the tasks upload each bag
    whole, and the summary and report are made in a local staging folder mirroring it."""
    t0 = time.perf_counter()
    check_runs_per_task(runs_per_task)
    pop = plan_population(path)
    store = output_store(out)
    if store is not None:         # issue 37, object store (P2): a staging folder mirrors it; the tasks write to it
        # one population at a time under a prefix (two would take each other's bags for their own),
        # held until its summary and report are up there too
        store.check()             # a store it cannot write to is refused as such, before its lock is asked for
        with store.locked(f"population {Path(path).name}"), store.staged() as local, OutputLock(local):
            return _run_population(pop, local, mode, workers, scheduler, quiet, resume, t0, runs_per_task)
    out = check_output_folder(Path(out))
    with OutputLock(out):
        return _run_population(pop, out, mode, workers, scheduler, quiet, resume, t0, runs_per_task)


def _run_population(pop, out: Path, mode: str, workers: int, scheduler: str | None, quiet: bool, resume: bool,
                    t0: float, runs_per_task: int | None = None) -> dict:
    earlier = collect_attempts(out) if out.exists() else []      # a population killed as a whole
    if resume:            # each bag and record is compared with its run's configuration: built here
        pop = pop.built()
    rules = pop.spec.keep_bags
    # every run the file plans, refused or not (a planned run's refusal is found where it is built):
    # the same sample of bags whichever builds them
    run_ids = [r.run_id for r in pop.runs] + [r[0] for r in pop.refused]
    # graph modes record through the bench's recorder: every run's bag
    bags = bags_as_they_run(rules, run_ids) if mode == "direct" else None
    runs = _runs_to_run(pop, out, resume, quiet, bags)
    out.mkdir(parents=True, exist_ok=True)
    for rid, profile, cset, reason in pop.refused:
        if resume and (out / rid / "metadata.yaml").exists():
            continue
        if (out / rid).exists():
            aside(out / rid)
        not_run_bag({"run_id": rid, "profile": profile, "controller_set": cset}, out, f"failed: not run: {reason}")
    progress = None if quiet else PopulationProgress(len(runs))
    events: list = []
    tasks: dict = {}
    results = execute(runs, out, mode, workers, scheduler, progress, deaths=events,
                      summary_threshold_m=pop.spec.threshold_m, runs_per_task=runs_per_task, tasks=tasks, bags=bags)
    interrupted = collect_attempts(out)
    hashes = {r["run_id"]: r.get("config_hash") for r in results}
    refused_now = {r["run_id"] for r in results if r.get("refused")}     # found where they were built
    records = read_records(out) if bags is not None else {}
    for cfg in runs:          # every run has its record, whatever happened to its task
        if bags is None or cfg.run_id in bags or record_of(records, cfg.run_id, hashes.get(cfg.run_id)
                                                          or config_hash_of(cfg)) is None:
            failed_record(cfg, out, "failed: not run: its task ended without a bag")
    header = {**pop.header, "wall_s": {"population_runs": round(time.perf_counter() - t0, 1), "mode": mode,
                                        "workers": workers if scheduler is None else scheduler}}
    summary, statistics = summarize_population(out, header, pop.spec, results)
    kept = _keep_bags(pop, out, mode, workers, scheduler, quiet, summary, statistics, runs_per_task, run_ids)
    reran = {}
    for a in interrupted:
        reran[a["run_id"]] = reran.get(a["run_id"], 0) + 1
    for rid, n in reran.items():
        if rid in summary["runs"]:
            summary["runs"][rid]["interrupted_attempts"] = n
    summary["population"] = {**pop.header["population"],
                             "statistics": statistics,
                             "drives_drawn": pop.drives,
                             "runs_this_invocation": sorted(r.run_id for r in runs if r.run_id not in refused_now),
                             "bags_kept": kept,
                             "worker_deaths": worker_deaths(events, interrupted, tasks, results),
                             "interrupted_attempts": interrupted + [{**a, "earlier": True} for a in earlier]}
    write_atomically(out / "summary.json", json.dumps(summary, indent=1))
    from hdd_bench.reports import write_population_report
    write_population_report(out, summary)
    if not quiet:
        failed = sum(r["status"] != "ok" for r in results) + len(pop.refused)
        store = staged_store(out)         # issue 37 (P2): the store's URL, not its staging folder
        shown = StoreURL(store.url) if store is not None else out
        print(f"population: {len(results) + len(pop.refused)} runs, {failed} failed; {shown / 'population.md'}",
              file=sys.stderr)
        for d in summary["population"]["worker_deaths"]:
            print(f"population: worker {d['worker']} (pid {d['pid']}) died running {', '.join(d['running']) or '-'}; "
                  "Dask reran them", file=sys.stderr)
    return summary


def _runs_to_run(pop, out: Path, resume: bool, quiet: bool, bags: set | None) -> list:
    """The runs to run into ``out`` (:func:`hdd_bench.campaigns.campaign.runs_to_run`, with the disk
    checked for the bags that will be written: those written as they run, and the ``worst`` and
    ``best`` of each profile and set; a record without samples takes a few kB)."""
    runs = pop.runs
    if resume:
        recorded = []              # runs that kept no bag and ended ok: their record stands
        if bags is not None and out.exists():
            records = read_records(out)
            for r in runs:
                rec = record_of(records, r.run_id, config_hash_of(r)) if r.run_id in records and r.run_id not in bags \
                    else None
                if rec is not None and rec["status"] == "ok" and not (out / r.run_id).exists():
                    recorded.append(r)
            ids = {r.run_id for r in recorded}
            runs = [r for r in runs if r.run_id not in ids]
        runs, done = plan_resume(runs, out) if out.exists() else (runs, [])
        if not quiet:
            print(f"resume: {len(done) + len(recorded)} finished run(s) kept, {len(runs)} to run", file=sys.stderr)
    else:
        records = read_records(out)
        clash = [r.run_id for r in runs if (out / r.run_id).exists() or r.run_id in records]
        if clash:
            raise ConfigError(f"{out}: bags {', '.join(clash[:3])}{' ...' if len(clash) > 3 else ''} exist already; "
                              "choose another --out, remove them, or add --resume to keep finished runs")
    if runs:
        written = runs if bags is None else [r for r in runs if r.run_id in bags]
        ranked = sum(r.get("worst", 0) + r.get("best", 0) for r in pop.spec.keep_bags)
        groups = {(r.profile, r.controller_set) for r in runs}
        written += [r for r in runs if bags is not None and r.run_id not in bags][:ranked * len(groups)]
        check_disk(out, _disk_estimates(pop, written))
    return runs


def _disk_estimates(pop, runs: list) -> list:
    """Built runs whose bags weigh what those of ``runs`` will (:func:`hdd_bench.bags.check_disk`):
    a planned run is stood for by one built run of its profile and set (a bag's size depends on
    its length, topics and compression, which the drawn values leave alone), or is built itself
    where the file varies a bench key."""
    keys = list(pop.spec.vary) + ([pop.spec.sweep["key"]] if pop.spec.sweep else [])
    if any(k.startswith("bench.") for k in keys):
        return [r.build() if isinstance(r, PlannedRun) else r for r in runs]
    built: dict[tuple, object] = {}
    out = []
    for r in runs:
        if not isinstance(r, PlannedRun):
            out.append(r)
            continue
        group = (r.profile, r.controller_set)
        if group not in built:
            built[group] = None
            for other in [x for x in pop.runs if isinstance(x, PlannedRun) and (x.profile, x.controller_set) == group][:5]:
                try:
                    built[group] = other.build()
                    break
                except ConfigError:
                    continue          # a refused drive: its bag says why, a few kB
        if built[group] is not None:
            out.append(built[group])
    return out


def _keep_bags(pop, out: Path, mode: str, workers: int, scheduler: str | None, quiet: bool, summary: dict,
               statistics: dict, runs_per_task: int | None, run_ids: list[str]) -> dict | str:
    """The bags ``keep_bags`` names that are records only, made by simulating their runs again
    (:mod:`hdd_bench.campaigns.population.keep`); returns ``{run id: why}`` of every bag kept
    (``"all"`` for ``keep_bags: all``), and
    marks summary.json's runs (``bag_kept``).  A run whose second status differs from its first
    (it should not: the runs are deterministic) is said on stderr and in ``status_again``."""
    if any("all" in r for r in pop.spec.keep_bags):
        return "all"
    why = bags_to_keep(pop.spec.keep_bags, summary["runs"], statistics, run_ids)
    again = [cfg for cfg in pop.runs if cfg.run_id in why and summary["runs"].get(cfg.run_id, {}).get("bag_kept") is False]
    if again and not quiet:
        print(f"population: keep_bags: simulating {len(again)} run(s) again for their bags", file=sys.stderr)
    kept = {rid: {"why": reasons} for rid, reasons in why.items()}
    for r in execute(again, out, mode, workers, scheduler, runs_per_task=runs_per_task) if again else []:
        m = summary["runs"].get(r["run_id"], {})
        m["bag_kept"] = r["status"] == m.get("status")
        m["bag"] = r["run_id"]
        if r["status"] != m.get("status"):
            kept[r["run_id"]]["status_again"] = r["status"]
            print(f"population: {r['run_id']}: simulated again for its bag, it ended {r['status']!r}, "
                  f"not {m.get('status')!r}", file=sys.stderr)
    return {rid: v for rid, v in kept.items() if summary["runs"].get(rid, {}).get("bag_kept", True)
            or "status_again" in v}


class PopulationProgress:
    """Runs done and failed, and the ETA, one line at a time on stderr."""

    def __init__(self, total: int, stream=sys.stderr):
        self.total, self.done, self.failed = total, 0, 0
        self.t0 = time.perf_counter()
        self.stream = stream

    def __call__(self, result: dict) -> None:
        self.done += 1
        self.failed += result["status"] != "ok"
        elapsed = time.perf_counter() - self.t0
        eta = elapsed / self.done * (self.total - self.done)
        self.stream.write(f"[{self.done}/{self.total}] {self.failed} failed, {elapsed:.0f} s, ETA {eta:.0f} s: "
                          f"{result['run_id']} {result['status']}\n")
        self.stream.flush()
