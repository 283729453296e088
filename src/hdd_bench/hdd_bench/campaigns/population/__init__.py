"""Drive populations run: every run of a population file (:mod:`hdd_bench.plans.population_spec`)
fanned out over workers, summarized across drives and reported.

Graph-mode runs on parallel workers each claim a free ROS domain.  A drive the bench refuses (an
unstable loop) gets a bag per run that records why; failed runs are left out of the statistics and
counted.  Nothing about a population stops it.
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from hdd_bench.bags import OutputLock, check_output_folder
from hdd_bench.campaigns.campaign import not_run_bag, runs_to_run, write_atomically
from hdd_bench.campaigns.population.cluster import check_runs_per_task, execute
from hdd_bench.campaigns.population.deaths import worker_deaths
from hdd_bench.campaigns.population.statistics import summarize_population
from hdd_bench.campaigns.population.tasks import aside, collect_attempts, failed_record
from hdd_bench.plans import load_population


def run_population(path: Path, out: Path, mode: str = "direct", workers: int = 1, scheduler: str | None = None,
                   quiet: bool = False, resume: bool = False, runs_per_task: int | None = None) -> dict:
    """Validate, run, summarize (``summary.json`` with its ``population`` section) and report.

    With ``resume``, runs whose bag in ``out`` is finished and ok with the same configuration are
    kept; the rest (absent, unfinished, failed: moved to ``<run id>.failed-N``) run again.
    ``runs_per_task``: how many of a drive's runs a Dask task runs (default:
    :func:`hdd_bench.campaigns.population.cluster.task_groups`)."""
    t0 = time.perf_counter()
    check_runs_per_task(runs_per_task)
    pop = load_population(path)
    out = check_output_folder(Path(out))
    with OutputLock(out):
        return _run_population(pop, out, mode, workers, scheduler, quiet, resume, t0, runs_per_task)


def _run_population(pop, out: Path, mode: str, workers: int, scheduler: str | None, quiet: bool, resume: bool,
                    t0: float, runs_per_task: int | None = None) -> dict:
    earlier = collect_attempts(out) if out.exists() else []      # a population killed as a whole
    runs = runs_to_run(pop.runs, out, resume, quiet)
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
                      summary_threshold_m=pop.spec.threshold_m, runs_per_task=runs_per_task, tasks=tasks)
    interrupted = collect_attempts(out)
    for cfg in runs:          # every run has its record, whatever happened to its task
        failed_record(cfg, out, "failed: not run: its task ended without a bag")
    header = {**pop.header, "wall_s": {"population_runs": round(time.perf_counter() - t0, 1), "mode": mode,
                                        "workers": workers if scheduler is None else scheduler}}
    summary, statistics = summarize_population(out, header, pop.spec, results)
    reran = {}
    for a in interrupted:
        reran[a["run_id"]] = reran.get(a["run_id"], 0) + 1
    for rid, n in reran.items():
        if rid in summary["runs"]:
            summary["runs"][rid]["interrupted_attempts"] = n
    summary["population"] = {**pop.header["population"],
                             "statistics": statistics,
                             "drives_drawn": pop.drives,
                             "runs_this_invocation": sorted(r.run_id for r in runs),
                             "worker_deaths": worker_deaths(events, interrupted, tasks, results),
                             "interrupted_attempts": interrupted + [{**a, "earlier": True} for a in earlier]}
    write_atomically(out / "summary.json", json.dumps(summary, indent=1))
    from hdd_bench.reports import write_population_report
    write_population_report(out, summary)
    if not quiet:
        failed = sum(r["status"] != "ok" for r in results) + len(pop.refused)
        print(f"population: {len(results) + len(pop.refused)} runs, {failed} failed; {out / 'population.md'}",
              file=sys.stderr)
        for d in summary["population"]["worker_deaths"]:
            print(f"population: worker {d['worker']} (pid {d['pid']}) died running {', '.join(d['running']) or '-'}; "
                  "Dask reran them", file=sys.stderr)
    return summary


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
