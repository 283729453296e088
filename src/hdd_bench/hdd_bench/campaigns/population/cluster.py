"""The Dask side of a population: its runs cut into tasks, the local cluster, and the execution of
every task (one after another in this process, or on the cluster's workers)."""
from __future__ import annotations

import sys
import time
from pathlib import Path

from hdd_bench.bags import staged_store
from hdd_bench.campaigns.population.collector import population_collector
from hdd_bench.campaigns.population.deaths import failed_records
from hdd_bench.campaigns.population.store_tasks import run_tasks
from hdd_bench.campaigns.population.tasks import failed_record
from hdd_bench.core import tag_of
from hdd_common.params import ConfigError

MAX_RUNS_PER_TASK = 8                 # a Dask task's runs, at most (task_groups)
# ... where the runs keep no bag: a 1 s run then takes 4-10 ms, less than Dask's cost of a task
MAX_BAGLESS_RUNS_PER_TASK = 64
TASKS_PER_SLOT = 8                    # Dask tasks per worker thread, at least, where runs allow (task_groups)
# where tasks span drives, the last ones get smaller, down to this many runs, so that the workers
# end together: one left with a last task of 64 runs (a third of a second) kept the other idle
MIN_TAIL_RUNS_PER_TASK = 8


def task_groups(runs: list, slots: int, runs_per_task: int | None = None, span_drives: bool = False) -> list[list]:
    """The runs cut into Dask tasks: each drive's runs (one run-id tag) in their order, training
    run first, in tasks of at most ``runs_per_task`` consecutive runs.

    Each task costs Dask CPU time in the scheduler and the worker whatever it runs, a fair share
    of a short run's own (docs/performance.md); a task of several runs shares it.  By default a
    task takes up to ``MAX_RUNS_PER_TASK`` runs, and fewer where the population would then have
    less than ``TASKS_PER_SLOT`` tasks per worker thread (``slots``), which keeps the last tasks
    short enough to balance the workers.

    ``span_drives`` (a population whose runs keep no bag, each a few ms): a task takes the next
    runs whichever drives they are of, up to ``MAX_BAGLESS_RUNS_PER_TASK``, each drive's runs still
    consecutive and in order (a frozen run in a later task than its training run waits for it).
    By default the last of these tasks are smaller (:func:`tapered`), so that the workers end
    together; a ``runs_per_task`` given is each task's size."""
    cap = MAX_BAGLESS_RUNS_PER_TASK if span_drives else MAX_RUNS_PER_TASK
    taper = runs_per_task is None
    if runs_per_task is None:
        runs_per_task = min(cap, -(-len(runs) // (TASKS_PER_SLOT * max(1, slots))))
    check_runs_per_task(runs_per_task)
    drives: dict[str, list] = {}
    for cfg in runs:
        drives.setdefault(tag_of(cfg.run_id), []).append(cfg)
    if span_drives:
        ordered = [cfg for d in drives.values() for cfg in d]
        if taper:
            return tapered(ordered, runs_per_task, slots)
        return [ordered[i:i + runs_per_task] for i in range(0, len(ordered), runs_per_task)]
    return [d[i:i + runs_per_task] for d in drives.values() for i in range(0, len(d), runs_per_task)]


def tapered(runs: list, size: int, slots: int) -> list[list]:
    """``runs`` cut into consecutive tasks of ``size`` runs, the last ones smaller: a task takes at
    most a ``2 * slots``-th of the runs left from it, and no fewer than
    :data:`MIN_TAIL_RUNS_PER_TASK` (the last, what is left).  Dask hands each worker thread its
    next task as it ends one, so when the last task starts, every other thread is at most one
    small task from its end."""
    groups, i = [], 0
    while i < len(runs):
        k = min(size, max(MIN_TAIL_RUNS_PER_TASK, -(-(len(runs) - i) // (2 * max(1, slots)))))
        groups.append(runs[i:i + k])
        i += k
    return groups


def check_runs_per_task(runs_per_task: int | None) -> None:
    """Refuse a task size below one run (None: the default of :func:`task_groups`)."""
    if runs_per_task is not None and (not isinstance(runs_per_task, int) or runs_per_task < 1):
        raise ConfigError(f"runs_per_task (--runs-per-task) = {runs_per_task!r}: a task runs at least one run; "
                          "give a whole number, 1 or more")


def weights_source(cfg) -> str:
    """The run a run loads its FxLMS weights from (``fxlms_ff.weights_from``), or ``""``; a planned
    run (:class:`hdd_bench.plans.PlannedRun`, not built yet) knows it from its set."""
    from hdd_bench.plans import PlannedRun, weights_ref
    return cfg.weights_from if isinstance(cfg, PlannedRun) else weights_ref(cfg)


def task_key(cfgs: list) -> str:
    """A task's Dask key: ``run-<run id>``, or ``runs-<first>..<last>`` for several runs."""
    return f"run-{cfgs[0].run_id}" if len(cfgs) == 1 else f"runs-{cfgs[0].run_id}..{cfgs[-1].run_id}"


# the local cluster's Dask settings (its scheduler's, and its workers': a nanny hands its worker the
# configuration it was made with).  Without a dashboard nothing reads the workers' statistical
# profile (a stack sample of the task's thread every 10 ms), and the event loops' health ticks
# (every 20 ms) and system monitors (every 0.5 s) wake each process, scheduler included, while the
# workers' runs want both cores: fewer wake-ups leave the runs more of them (docs/performance.md).
# Dask's nannies also set MALLOC_TRIM_THRESHOLD_ in their workers by default, which turns off
# glibc's adaptive mmap threshold: each block's arrays (a few hundred kB) are then mapped and
# unmapped afresh, their pages faulted in each time, and a run took 11 % longer than in a plain
# process beside it.  The workers keep Dask's single-thread BLAS settings without it.
LOCAL_CLUSTER_CONFIG = {
    "distributed.nanny.pre-spawn-environ": {"OMP_NUM_THREADS": 1, "MKL_NUM_THREADS": 1, "OPENBLAS_NUM_THREADS": 1},
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "1s",
    "distributed.admin.system-monitor.interval": "2s",
    "distributed.worker.memory.monitor-interval": "1s",
}


def local_cluster(workers: int):
    """A Dask ``LocalCluster`` of ``workers`` single-threaded worker processes on 127.0.0.1 (the
    one :func:`execute` starts, and the benchmark's), with :data:`LOCAL_CLUSTER_CONFIG`; each
    worker's logging set up by :mod:`hdd_bench.campaigns.worker_logs`."""
    import dask
    from dask.distributed import LocalCluster
    with dask.config.set(LOCAL_CLUSTER_CONFIG):
        return LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                            dashboard_address=None, silence_logs=40,
                            preload=["hdd_bench.campaigns.worker_logs"])


@population_collector()
def execute(runs: list, out: Path, mode: str = "direct", workers: int = 1, scheduler: str | None = None,
            progress=None, deaths: list | None = None, summary_threshold_m: float | None = None,
            client=None, runs_per_task: int | None = None, tasks: dict | None = None,
            bags: set | None = None) -> list[dict]:
    """Run every run; training runs before the runs that load them.

    ``workers = 1`` and no scheduler: one after another in this process.  Otherwise on Dask: a
    ``LocalCluster`` of ``workers`` single-threaded worker processes on 127.0.0.1, or the cluster
    at ``scheduler`` (its workers must see ``out`` at the same path).  A task runs several runs of
    one drive (:func:`task_groups`, ``runs_per_task``), and its runs' progress arrives together.
    A worker that dies while it runs a task: Dask reruns the task (up to
    ``distributed.scheduler.allowed-failures`` times), which keeps the bags its runs had finished;
    then the runs left are recorded as failed; either way the population goes on.  ``deaths``, if
    given, receives the scheduler's ``remove-worker`` events ``(time, message)``, and ``tasks``
    each task's key and run ids.  With ``summary_threshold_m``, each task also summarizes its runs
    for the summary (:func:`hdd_bench.campaigns.population.tasks.run_task`).  ``client``: a
    connected Dask client to submit to instead (left open).  ``bags``: the run ids whose bag is
    written (None: every run's); the others' metrics are computed as they run and their records go
    into ``out/records``, one file a task (:func:`hdd_bench.campaigns.population.store_tasks.run_tasks`);
    mostly such runs go to Dask in tasks across drives (:func:`task_groups`, ``span_drives``).
    Python's collector runs meanwhile as :mod:`hdd_bench.campaigns.population.collector` sets it
    (in this process: a local cluster's scheduler is here, a serial population's runs too).
    """
    progress = progress or (lambda result: None)
    results = []
    # issue 37, object store (P2): ``out`` the staging folder of a store (hdd_bench.bags.staged_store):
    # the bench's own records go up first (bags moved aside, refused drives), the tasks write to
    # the store, and what they wrote comes down after
    store = staged_store(out)
    target = store.url if store is not None else str(out)
    if store is not None:
        store.push(out)
    if scheduler is None and workers == 1 and client is None:
        # in their order; where runs keep no bag, in tasks as on a cluster (their records in one
        # file a task: run_tasks), else one at a time (a progress line each)
        check_runs_per_task(runs_per_task)
        size = (runs_per_task or MAX_BAGLESS_RUNS_PER_TASK) if bags is not None else 1
        groups = [runs[i:i + size] for i in range(0, len(runs), size)]
        for cfgs in groups:
            records = run_tasks(cfgs, target, mode, summary_threshold_m=summary_threshold_m,
                                bags=None if bags is None else {c.run_id for c in cfgs if c.run_id in bags})
            for cfg, r in zip(cfgs, records):
                if "raised" in r:
                    r = failed_record(cfg, out, f"failed: the run raised: {r['raised']}")
                results.append(r)
                progress(r)
        if store is not None:
            store.pull(out)
        return results
    from dask.distributed import Client, as_completed
    cluster, own_client = None, client is None
    if client is None and scheduler is None:
        cluster = local_cluster(workers)
    if client is None:
        client = Client(scheduler or cluster)
    try:
        t_start = time.time()
        groups = task_groups(runs, sum(client.nthreads().values()) or workers, runs_per_task,
                             span_drives=bags is not None and len(bags) * 2 < len(runs))
        futures, trainer, by_key = [], {}, {}
        for cfgs in groups:
            refs = {weights_source(cfg) for cfg in cfgs}
            after = [trainer[r] for r in sorted(refs) if r in trainer]
            fut = client.submit(run_tasks, cfgs, target, mode, after=after, own_domain=True,
                                summary_threshold_m=summary_threshold_m, key=task_key(cfgs), pure=False,
                                bags=None if bags is None else {c.run_id for c in cfgs if c.run_id in bags})
            trainer.update({cfg.run_id: fut for cfg in cfgs if cfg.controller_set == "fxlmsad" and cfg.profile == "train"})
            futures.append(fut)
            by_key[fut.key] = cfgs
        if tasks is not None:
            tasks.update({k: [c.run_id for c in cfgs] for k, cfgs in by_key.items()})
        done = as_completed(futures)
        del futures, trainer           # a result gathered is released: a dying worker takes nothing done with it
        for fut in done:
            cfgs = by_key[fut.key]
            try:
                records = fut.result()
            except Exception as exc:   # one task's failure is its runs' records, not the population's end
                records = failed_records(cfgs, out, exc, fut.key)
            fut.release()
            del fut
            for cfg, r in zip(cfgs, records):
                if "raised" in r:
                    r = failed_record(cfg, out, f"failed: the run raised on its worker: {r['raised']}")
                results.append(r)
                progress(r)
        if deaths is not None:
            try:
                deaths += [(t, m) for t, m in client.get_events("all") if t >= t_start - 1]
            except Exception as exc:  # the runs are recorded; the log is a bonus
                print(f"population: could not read the scheduler's events ({exc})", file=sys.stderr)
    finally:
        if own_client:
            client.close()
        if cluster is not None:
            cluster.close()
    if store is not None:
        store.pull(out)
    return results
