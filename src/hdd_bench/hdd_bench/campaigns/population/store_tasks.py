"""A population's run on a worker that shares no filesystem with the client: its bag is written in
a local temporary folder of the worker's and uploaded whole to the output store
(:class:`hdd_bench.bags.store.OutputStore`) when it is finalized, then removed.

While the run runs, ``.attempts/<run id>.<pid>.<random>/attempt.json`` on the store says which
worker and process runs it (as a local population's attempt folder does): a worker that dies
mid-run leaves it, and the population's bookkeeping reads it back as an interrupted attempt.

Dask pickles the task functions by their module path: a worker imports this module to run them.
"""
from __future__ import annotations

import contextlib
import json
import os
import tempfile
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

from hdd_bench.bags.store import OutputStore
from hdd_bench.campaigns.population.collector import set_population_collector
from hdd_bench.campaigns.population.records import RECORDS
from hdd_bench.plans import weights_ref
from hdd_common.params import ConfigError


def run_task_on_store(cfg, url: str, mode: str = "direct", **options) -> dict:
    """Run one run (:func:`hdd_bench.campaigns.population.tasks.run_task`, with its ``options``)
    into a local temporary folder and upload its bag to ``url/<run id>``; returns the run's result
    (a run that keeps no bag: its ``record``, which :func:`run_tasks` uploads with its task's).

    The training run a frozen run loads its weights from is downloaded first; a bag of this run
    already whole on the store (Dask rerunning a task whose result it lost) is downloaded, and
    :func:`run_task` keeps it.  A bag that another attempt uploaded first is left as it is."""
    from hdd_bench.campaigns.population.tasks import run_task, worker_address
    store = OutputStore(url)
    with tempfile.TemporaryDirectory(prefix=f"hdd-bench-{cfg.run_id}-") as tmp:
        local = Path(tmp) / "out"
        local.mkdir()
        marker = f".attempts/{cfg.run_id}.{os.getpid()}.{uuid.uuid4().hex[:8]}/attempt.json"
        with _store_call(store, f"fetching what run {cfg.run_id} starts from"):
            ref = weights_ref(cfg)
            if ref and "/" not in ref and store.has_bag(ref):
                store.get_bag(ref, local)
            had = store.has_bag(cfg.run_id)
            if had:
                store.get_bag(cfg.run_id, local)
            store.put_text(marker, json.dumps({"run_id": cfg.run_id, "pid": os.getpid(), "worker": worker_address(),
                                               "started": time.time(), "samples_planned": cfg.samples,
                                               "store": store.url}))
        result = run_task(cfg, str(local), mode, **options)
        with _store_call(store, f"uploading the bag of run {cfg.run_id}"):
            if (local / cfg.run_id).is_dir() and not (result.get("reused") and had) and not store.has_bag(cfg.run_id):
                store.put_bag(local / cfg.run_id)
            store.remove(marker)
    return result


@contextlib.contextmanager
def _store_call(store: OutputStore, doing: str):
    """Calls to ``store``: any failure of theirs is a :class:`hdd_bench.bags.StoreError` naming the
    store and what was being done."""
    from hdd_bench.bags import StoreError
    try:
        yield
    except StoreError:
        raise
    except Exception as exc:  # fsspec backends raise their own types (botocore's, aiohttp's)
        raise store.lost(exc, doing) from None


# the planned runs a task builds before it runs them, stage by stage (build_planned_together):
# building drives one after another, not between their loops, keeps the designs' code and data
# in the cache and takes a quarter off the builds, and each stage for every drive in turn takes
# another fifth (docs/performance.md); a few at a time, so that the fixed blocks' templates they
# make are still kept (FixedBlocks.SIZE) when their runs start
BUILD_AHEAD = 16


@dataclass
class BuiltRun:
    """A planned run built in the worker (:func:`build_planned`): its :class:`RunConfig` (None: the
    bench refused it, ``refusal`` says why), where the build's time went, and which designs it
    asked for."""

    planned: object
    built: object = None
    refusal: str | None = None
    timings: dict = field(default_factory=dict)
    wall_s: float = 0.0
    cpu_s: float = 0.0
    designs: dict = field(default_factory=dict)


def build_planned(cfg) -> BuiltRun:
    """Build a :class:`hdd_bench.plans.PlannedRun` here, in the worker that runs it (see
    :func:`run_task_at` for what the timings and designs say); an exception other than the
    bench's refusal (a bug) is raised."""
    built = build_planned_together([cfg])[0]
    if isinstance(built, Exception):
        raise built
    return built


def build_planned_together(cfgs: list) -> list:
    """Build planned runs here stage by stage (:func:`hdd_bench.run.run_together`: every run's
    layers, then every run's fixed blocks, checks and designs), each as :func:`build_planned` would
    alone: its :class:`BuiltRun`, or the exception other than a refusal that its build raised.

    Runs that share their per-drive designs (:meth:`hdd_bench.plans.PlannedRun.design_key`) go in
    later waves, each after the wave before has ended, so that the first of them designs and the
    others reuse its design as they would one after another."""
    from hdd_bench.run import run_together
    waves: list[list[int]] = []
    seen: dict[tuple, int] = {}
    for i, cfg in enumerate(cfgs):
        key = cfg.design_key()
        seen[key] = n = seen.get(key, -1) + 1          # the n-th run of its key goes in wave n
        if n == len(waves):
            waves.append([])
        waves[n].append(i)
    out: list = [None] * len(cfgs)
    for wave in waves:
        reused = {i: [] for i in wave}
        for i, staged in zip(wave, run_together([cfgs[i].build_stages(reused[i]) for i in wave])):
            out[i] = _built(cfgs[i], staged, reused[i])
    return out


def _built(cfg, staged, reused: list):
    """The :class:`BuiltRun` of ``cfg`` from its build taken in stages (a
    :class:`hdd_bench.run.StagedBuild`), or the exception other than a refusal that it raised."""
    if staged.error is not None and not isinstance(staged.error, ConfigError):
        return staged.error
    t = staged.times
    out = BuiltRun(cfg, wall_s=t.wall_s, cpu_s=t.cpu_s,
                   timings={stage: t.stages.get(stage, 0.0) for stage in ("build", "design", "stability")})
    if staged.error is not None:
        out.refusal = f"failed: not run: {staged.error}"
        return out
    out.built = staged.value
    observer = "disturbance_observer" in out.built.specs
    out.designs = {"observer": bool(reused and reused[0]) if observer else None, "impulses": list(t.impulses)}
    return out


def run_task_at(cfg, out: str, mode: str = "direct", **options) -> dict:
    """:func:`hdd_bench.campaigns.population.tasks.run_task` into a local folder ``out``, or
    :func:`run_task_on_store` when ``out`` is an object store's URL.

    ``cfg`` a :class:`hdd_bench.plans.PlannedRun` is built here first (in the worker that runs
    it), or a :class:`BuiltRun` was built before: the result's ``timings`` then have its build
    [s], within ``wall_s``: ``design`` (the controllers' design hooks: the observer, the FxLMS
    secondary path), ``stability`` (the checks before the run) and ``build`` (the rest: layers
    merged and validated, the fixed blocks' cores); ``designs`` says which per-drive designs it
    asked for and which were reused (made before from the same inputs): ``observer`` (None: not
    one of its set's) and ``impulses``, the FxLMS secondary paths ([asked, reused]).  A run the
    bench refuses gets the bag that says why (``failed: not run: ...``) and the result
    ``refused: True``."""
    from hdd_bench.bags import is_store_url
    from hdd_bench.campaigns.population.tasks import run_task
    from hdd_bench.plans import PlannedRun
    if isinstance(cfg, PlannedRun):
        cfg = build_planned(cfg)
    if not isinstance(cfg, BuiltRun):
        return (run_task_on_store if is_store_url(out) else run_task)(cfg, out, mode, **options)
    t0, cpu0 = time.perf_counter(), time.process_time()
    if cfg.refusal is not None:
        result = refused_task(cfg.planned, out, cfg.refusal)
        result.update(timings=dict(cfg.timings), wall_s=time.perf_counter() - t0 + cfg.wall_s,
                      cpu_s=time.process_time() - cpu0 + cfg.cpu_s)
        return result
    result = (run_task_on_store if is_store_url(out) else run_task)(cfg.built, out, mode, **options)
    result["timings"] = {**cfg.timings, **result.get("timings", {})}
    result["wall_s"] = result.get("wall_s", 0.0) + cfg.wall_s
    result["cpu_s"] = result.get("cpu_s", 0.0) + cfg.cpu_s
    result["designs"] = cfg.designs
    return result


def refused_task(planned, out: str, status: str) -> dict:
    """The record of a planned run the bench refused when it was built: a bag saying why (``status``)
    at ``out/<run id>`` (an unfinished folder there moved aside; one whole there already, Dask
    rerunning the task, kept), uploaded whole to a store's URL; returns the run's result."""
    from hdd_bench.bags import is_store_url
    from hdd_bench.campaigns.campaign import not_run_bag
    from hdd_bench.campaigns.population.tasks import aside
    result = {"run_id": planned.run_id, "status": status, "samples": 0, "refused": True, "pid": os.getpid()}
    if is_store_url(out):
        store = OutputStore(out)
        with _store_call(store, f"uploading the record of refused run {planned.run_id}"):
            if not store.has_bag(planned.run_id):
                with tempfile.TemporaryDirectory(prefix=f"hdd-bench-{planned.run_id}-") as tmp:
                    not_run_bag(planned.stub(), Path(tmp), status)
                    store.put_bag(Path(tmp) / planned.run_id)
        return result
    final = Path(out) / planned.run_id
    if not (final / "metadata.yaml").exists():
        if final.exists():
            aside(final)
        not_run_bag(planned.stub(), Path(out), status)
    return result


def _build_ahead(cfgs: list, start: int, earlier: dict) -> dict:
    """The planned runs of ``cfgs[start:]``, up to :data:`BUILD_AHEAD`, built in their order: index ->
    its :class:`BuiltRun`, or the exception its build raised (its run's, raised when it runs).
    A run recorded before (``earlier``) is left to the check that takes its record."""
    from hdd_bench.plans import PlannedRun
    todo = [j for j in range(start, min(len(cfgs), start + BUILD_AHEAD))
            if isinstance(cfgs[j], PlannedRun) and cfgs[j].run_id not in earlier]
    # a bug's exception is that run's entry, raised when it runs; the others run
    return dict(zip(todo, build_planned_together([cfgs[j] for j in todo])))


def _run_grouped(ahead: dict, out: str, bags: set, summary_threshold_m: float | None) -> dict:
    """Run the built runs of ``ahead`` that keep no bag and load no weights, together
    (:func:`hdd_bench.campaigns.population.tasks.run_bagless`): index -> its result, as
    :func:`run_task_at` gives it."""
    from hdd_bench.campaigns.population.tasks import bagless_groups, run_bagless
    plain = {j: b for j, b in ahead.items() if isinstance(b, BuiltRun) and b.built is not None
             and b.built.run_id not in bags and not weights_ref(b.built)}
    index = {id(b.built): j for j, b in plain.items()}
    done = {}
    for group in bagless_groups([b.built for b in plain.values()]):
        for cfg, result in zip(group, run_bagless(group, out, summary_threshold_m)):
            j = index[id(cfg)]
            b = ahead.pop(j)
            if "raised" not in result:
                result["timings"] = {**b.timings, **result["timings"]}
                result["wall_s"] += b.wall_s
                result["cpu_s"] += b.cpu_s
                result["designs"] = b.designs
            done[j] = result
    return done


def run_tasks(cfgs: list, out: str, mode: str = "direct", after=None, own_domain: bool = False,
              summary_threshold_m: float | None = None, bags=None) -> list[dict]:
    """Run ``cfgs`` one after another in this worker (one Dask task: :func:`run_task_at` for each);
    ``after`` only orders the task after the tasks of the training runs it loads.  ``bags``: the
    run ids among them whose bag is written (None: every run's; the rest record their metrics only).

    The records of the runs that keep no bag go into one file when the last run ends
    (:mod:`hdd_bench.campaigns.population.records`), on the store for a store's URL; a task that
    finds its file (Dask rerunning it after its result was lost) takes the records of this
    configuration from it instead of running those runs again.

    Planned runs are built :data:`BUILD_AHEAD` at a time, in order, before they run; those of them
    that keep no bag, into a local folder, then go through their steps together
    (:func:`hdd_bench.campaigns.population.tasks.run_bagless`), the others one by one.

    A run that raises does not stop the others: its entry is ``{"run_id": ..., "raised": "<type>: <why>"}``
    and the main process records it (:func:`hdd_bench.campaigns.population.deaths.failed_records`).
    Python's collector runs as :func:`hdd_bench.campaigns.population.collector.set_population_collector`
    sets it, in this process from now on."""
    from hdd_bench.bags import is_store_url
    from hdd_bench.campaigns.population.records import parse_records, read_task_records, records_name, records_text, write_records
    from hdd_bench.campaigns.population.tasks import config_hash_of, reused_record
    from hdd_bench.plans import PlannedRun
    set_population_collector()
    bagless = [c.run_id for c in cfgs if bags is not None and c.run_id not in bags and mode == "direct"]
    store = OutputStore(out) if bagless and is_store_url(out) else None
    rel = f"{RECORDS}/{records_name(bagless)}" if bagless else None
    earlier: dict[str, dict] = {}
    if store is not None:
        with _store_call(store, "fetching the records of a task run before"):
            earlier = {r["run_id"]: r for r in parse_records(store.get_text(rel) or "")}
    elif bagless:
        earlier = read_task_records(Path(out), bagless)
    results, ahead, grouped = [], {}, {}
    # runs that keep no bag into a local folder go through their steps together (run_bagless)
    together = mode == "direct" and bags is not None and not is_store_url(out)
    for i, cfg in enumerate(cfgs):
        rec = earlier.get(cfg.run_id)
        if i not in grouped and rec is not None and rec.get("config_hash") == config_hash_of(cfg):
            results.append({**reused_record(rec, reused=True, pid=os.getpid()), "record": rec})
            continue
        if isinstance(cfg, PlannedRun) and i not in ahead and i not in grouped and cfg.run_id not in earlier:
            ahead = _build_ahead(cfgs, i, earlier)
            if together:
                grouped.update(_run_grouped(ahead, out, bags, summary_threshold_m))
        if i in grouped:
            results.append(grouped.pop(i))
            continue
        try:
            todo = ahead.pop(i, cfg)
            if isinstance(todo, Exception):
                raise todo
            results.append(run_task_at(todo, out, mode, own_domain=own_domain, summary_threshold_m=summary_threshold_m,
                                       bag=bags is None or cfg.run_id in bags))
        except Exception as exc:  # one run's failure is its record, not its task's end
            results.append({"run_id": cfg.run_id, "raised": f"{type(exc).__name__}: {exc}"})
    entries = [r["record"] for r in results if "record" in r]
    if entries and not all(r.get("reused") for r in results if "record" in r):
        if store is not None:
            with _store_call(store, f"uploading the records of {len(entries)} runs"):
                store.put_text(rel, records_text(entries))
        else:
            write_records(Path(out), bagless, entries)
    for r in results:
        r.pop("record", None)
    return results
