"""A population's tasks: a run, or several of one drive's runs, on whichever worker, each run
through an attempt folder; what a run that died there left is moved aside.

A run writes its bag into an attempt folder, out/.attempts/<run id>.<pid>.<random>/<run id>
(beside it attempt.json: the worker and process that runs it), and renames the finished bag to
out/<run id> in one step: out/<run id> is always a whole, finalized bag or absent.  A worker
that dies mid-run leaves its attempt folder behind; Dask reruns the task elsewhere (a fresh
attempt folder, no collision), and after the population the leftover is recovered (its complete
chunks) and moved to out/<run id>.failed-N, which summaries leave out.

Dask pickles the task functions by their module path: a worker imports this module to run them.
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from hdd_bench.bags import RunBag
from hdd_bench.campaigns.campaign import not_run_bag, resolve_weights
from hdd_bench.campaigns.population.records import record
from hdd_bench.campaigns.population.statistics import off_track
from hdd_common.params import ConfigError

ATTEMPTS = ".attempts"


def aside(path: Path, place: Path | None = None) -> Path:
    """``path`` renamed to the first free ``<name>.failed-N`` beside ``place`` and named after it
    (default: ``path`` itself); returns the new path."""
    place = place or path
    n = 1
    while place.with_name(f"{place.name}.failed-{n}").exists():
        n += 1
    target = place.with_name(f"{place.name}.failed-{n}")
    path.rename(target)
    return target


def worker_address() -> str | None:
    """The Dask worker this task runs on, or None (run in this process: Dask is not imported
    for it: a serial population would wait for an import it has no use for)."""
    if "distributed" not in sys.modules:
        return None
    from dask.distributed import get_worker
    try:
        return get_worker().address
    except ValueError:
        return None


def result_of(path: Path, run_id: str, t0: float, **extra) -> dict:
    from hdd_bench.bags import read_run_bag
    bag = read_run_bag(path, topics=set())
    return {"run_id": run_id, "status": bag.status.get("status"), "samples": int(bag.status.get("samples", 0) or 0),
            "wall_s": time.perf_counter() - t0, **extra}


def run_summary(bag: RunBag | Path, threshold_m: float) -> dict:
    """What the population's summary needs of one finished bag: its metrics
    (:func:`hdd_bench.analysis.metrics.analyze_run`, as summary.json has them) and, for a run that ended ok,
    the time off track beyond ``threshold_m`` [m] in the analysis window (fraction, excursions;
    not with ``threshold_m`` None).

    Run in the worker that wrote the bag, so the population's summary reads no bag of its own.
    ``bag``: what the writer kept of the metrics' signals (:meth:`RunBagWriter.kept`, the run this
    worker just wrote), or the bag's folder, read back for the topics the metrics need
    (:func:`hdd_bench.analysis.metrics.metric_topics`; a bag of an earlier invocation)."""
    from hdd_bench.analysis import analyze_run, metric_topics, window
    from hdd_bench.bags import read_run_bag
    if not isinstance(bag, RunBag):
        bag = read_run_bag(bag, topics=metric_topics())
    metrics = analyze_run(bag)
    out = {"metrics": metrics}
    if threshold_m is not None and metrics.get("status") == "ok" and "pes" in bag.signals:
        frac, events = off_track(bag.signal("pes")[window(bag)], threshold_m)
        out["off_track"] = [frac, events]
    return out


def run_task(cfg, out: str, mode: str = "direct", after=None, own_domain: bool = False,
             summary_threshold_m: float | None = None, bag: bool = True) -> dict:
    """Run one run into ``out/<run id>`` (in a worker process); ``after`` only orders it after its
    training run.  Returns what the progress line needs, where the task's time went
    (``timings``, seconds of wall time: ``config`` before the run, ``simulate`` and ``write`` of a
    direct run, ``run`` of a graph run, ``summarize``, ``other``; their sum is ``wall_s``) and the
    CPU time of the worker process meanwhile (``cpu_s``, every thread's), and of a direct run the
    wall time within ``simulate`` in the fused loop itself (``loop_s``); the bag is the record.

    With ``summary_threshold_m`` [m] the worker also summarizes the run for the population's
    summary (:func:`run_summary`: ``summary`` in the result), so that runs in parallel on the
    workers instead of one bag after another in the main process.  A run it wrote is summarized
    from the metrics' signals its writer kept as the bag holds them; a bag it did not write
    (kept from an earlier attempt) is read back.

    The bag is written in an attempt folder under ``out/.attempts`` and renamed into place when
    finalized.  If ``out/<run id>`` is there already, finalized with this configuration, this is
    Dask rerunning a task whose result it lost with its worker: the bag is the result, it is kept.

    ``own_domain``: runs on other workers run at the same time, so a graph run claims a free ROS
    domain even if ``ROS_DOMAIN_ID`` names one (they cannot all have it).

    ``bag = False`` (direct mode; the graph modes always write the bag): no bag is written; the
    run's metrics are computed as it runs (``run_direct(..., write_bag=False)``: the same numbers
    as its bag's) and its record is the result's ``record``, which the task writes with its other
    runs' (:func:`hdd_bench.campaigns.population.store_tasks.run_tasks`, one file a task under
    ``out/records``); the result says ``bag_kept: False``.

    ``out`` an object store's URL (:func:`hdd_bench.bags.is_store_url`): the run runs into a local
    temporary folder and its bag is uploaded whole (:mod:`hdd_bench.campaigns.population.store_tasks`)."""
    import os
    import tempfile

    from hdd_bench.analysis import METRIC_SIGNALS
    from hdd_bench.bags import BagError, read_run_bag
    out_path = Path(out)
    final = out_path / cfg.run_id
    t0 = time.perf_counter()
    cpu0 = time.process_time()
    timings: dict[str, float] = {}
    mark = [t0]

    def phase(name: str, until: float | None = None) -> None:
        """The wall time since the last mark goes to ``name``."""
        now = time.perf_counter() if until is None else until
        timings[name] = timings.get(name, 0.0) + now - mark[0]
        mark[0] = now

    def result(path: Path, status: str | None = None, samples: int | None = None, kept: RunBag | None = None,
               summarized: dict | None = None, **extra) -> dict:
        if status is None:         # a bag this task did not write: its status is in the bag
            r = result_of(path, cfg.run_id, t0, **extra)
        else:
            r = {"run_id": cfg.run_id, "status": status, "samples": int(samples), **extra}
        phase("other")
        if summarized is not None:             # computed as the run ran (no bag)
            r["summary"] = summarized
        elif summary_threshold_m is not None:
            try:
                r["summary"] = run_summary(kept if kept is not None else path, summary_threshold_m)
            except BagError:
                pass               # the main process records it as unreadable, as for any bag
            phase("summarize")
        r["wall_s"] = time.perf_counter() - t0
        r["timings"] = timings
        r["cpu_s"] = time.process_time() - cpu0
        r["pid"] = os.getpid()
        r["worker"] = worker_address()
        return r

    try:
        resolve_weights(cfg, out_path)
        weights_error = None
    except ConfigError as exc:
        weights_error = exc
    if not bag and mode == "direct" and weights_error is None:
        return _bagless(cfg, out_path, summary_threshold_m, result, phase)
    if final.exists():
        try:
            if read_run_bag(final, topics=set()).config.get("config_hash") == cfg.to_json()["config_hash"]:
                phase("config")
                return result(final, reused=True)
        except BagError:
            pass
        moved = aside(final)
        print(f"{cfg.run_id}: {final} was not a finished bag of this run; moved to {moved.name}", file=sys.stderr)
    attempts = out_path / ATTEMPTS
    attempts.mkdir(parents=True, exist_ok=True)
    attempt = Path(tempfile.mkdtemp(prefix=f"{cfg.run_id}.{os.getpid()}.", dir=attempts))
    (attempt / "attempt.json").write_text(json.dumps(
        {"run_id": cfg.run_id, "pid": os.getpid(), "worker": worker_address(), "started": time.time(),
         "samples_planned": cfg.samples}))
    bag_path = attempt / cfg.run_id
    keep = METRIC_SIGNALS if summary_threshold_m is not None else frozenset()
    phase("config")
    if weights_error is not None:
        not_run_bag(cfg, attempt, f"failed: not run: {weights_error}")
        res = None
        phase("write")
    elif mode == "direct":
        from hdd_bench.run import run_direct
        simulated = [None]

        def progress(_done, _total, _wall):
            simulated[0] = time.perf_counter()     # the last block is simulated; the rest is the recording's
        res = run_direct(cfg, bag_path, progress, keep=keep)
        if simulated[0] is not None:
            phase("simulate", simulated[0])
        phase("write")
    else:
        from hdd_bench.run.graph import GraphRunner
        if own_domain:
            os.environ.pop("ROS_DOMAIN_ID", None)
        with GraphRunner(mode, out_path / "logs" / cfg.run_id) as graph:
            res = graph.run(cfg, bag_path, keep=keep)
        phase("run")
    try:
        os.rename(bag_path, final)           # atomic: out/<run id> is whole or absent
    except OSError:                          # another attempt finished first (a duplicate): keep that one
        moved = aside(bag_path, final)
        (attempt / "attempt.json").unlink()
        attempt.rmdir()
        print(f"{cfg.run_id}: another attempt finished first; this one is {moved}", file=sys.stderr)
        return result(final, reused=True)
    (attempt / "attempt.json").unlink()
    attempt.rmdir()
    if res is None:
        return result(final)
    # the run's own result: what its bag's status says, without reading the bag back
    return result(final, res.status, res.samples, res.kept, **({"loop_s": res.loop_s} if res.loop_s is not None else {}))


def _bagless(cfg, out: Path, threshold_m: float | None, result, phase) -> dict:
    """:func:`run_task` of a run that keeps no bag: simulated with its metrics computed as it runs;
    its record is the result's ``record``, which the task writes with its other runs' records
    (:func:`hdd_bench.campaigns.population.store_tasks.run_tasks`)."""
    from hdd_bench.analysis import METRIC_SIGNALS
    from hdd_bench.run import run_direct
    phase("config")
    res = run_direct(cfg, out / cfg.run_id, keep=METRIC_SIGNALS, write_bag=False)
    phase("simulate")
    done = bagless_outcome(cfg, res, threshold_m)
    phase("write")
    return result(None, res.status, res.samples, summarized=done["summary"], bag_kept=False,
                  config_hash=done["config_hash"], loop_s=res.loop_s, record=done["record"])


def bagless_outcome(cfg, res, threshold_m: float | None) -> dict:
    """What a run that kept no bag leaves (``res``, its :class:`hdd_bench.run.direct.RunResult`):
    its ``summary`` (:func:`run_summary` of what it kept), its ``config_hash`` and its ``record``."""
    summary = run_summary(res.kept, threshold_m)
    config_hash = res.kept.config["config_hash"]
    return {"summary": summary, "config_hash": config_hash,
            "record": record(cfg.run_id, config_hash, res.status, res.samples, summary)}


# the simulated samples of the runs a group of bagless runs holds at once (run_bagless keeps the
# metrics' signals of each, with their stamps, about 32 bytes a sample): 13 MB at most, more than
# sixteen 1 s runs (a task builds no more ahead)
BAGLESS_GROUP_SAMPLES = 400_000


def bagless_groups(cfgs: list) -> list[list]:
    """``cfgs`` (built runs) in consecutive groups for :func:`run_bagless`, each holding at most
    :data:`BAGLESS_GROUP_SAMPLES` samples (one run at least, however long)."""
    groups, size = [], 0
    for cfg in cfgs:
        if groups and size + cfg.samples <= BAGLESS_GROUP_SAMPLES:
            groups[-1].append(cfg)
            size += cfg.samples
        else:
            groups.append([cfg])
            size = cfg.samples
    return groups


def run_bagless(cfgs: list, out: str, summary_threshold_m: float | None = None) -> list[dict]:
    """:func:`run_task` of several direct runs that keep no bag and load no weights, into a local
    folder ``out``, one step at a time for all of them (:class:`hdd_bench.run.DirectRun`): each
    run set up, then each simulated, then each finished, summarized and recorded.

    The results are :func:`run_task`'s, in order, their times each run's own.  A run that raises
    in a step is that run's entry ``{"run_id": ..., "raised": "<type>: <why>"}`` (as
    :func:`hdd_bench.campaigns.population.store_tasks.run_tasks` gives one), and the others go on."""
    import os

    from hdd_bench.analysis import METRIC_SIGNALS
    from hdd_bench.run import DirectRun
    out_path = Path(out)
    steps = [{"cfg": cfg, "cpu_s": 0.0} for cfg in cfgs]

    def step(s: dict, name: str, do) -> None:
        if "error" in s and name != "finish":
            return
        c0 = time.process_time()
        try:
            do(s)
        except Exception as exc:  # the run's entry says it, the others go on
            s.setdefault("error", exc)
        finally:
            s["cpu_s"] += time.process_time() - c0

    def setup(s):
        s["run"] = DirectRun(s["cfg"], out_path / s["cfg"].run_id, METRIC_SIGNALS, write_bag=False)

    def finish(s):
        if "run" not in s:
            return
        res = s["run"].finish()         # the bag closed, whatever ended the run
        if "error" in s:
            return
        t0 = time.perf_counter()
        done = bagless_outcome(s["cfg"], res, summary_threshold_m)
        write_s = time.perf_counter() - t0
        s["result"] = {"run_id": s["cfg"].run_id, "status": res.status, "samples": int(res.samples),
                       "bag_kept": False, "loop_s": res.loop_s, **done, "wall_s": res.wall_s + write_s,
                       "timings": {"simulate": res.wall_s, "write": write_s}}
    for s in steps:
        step(s, "setup", setup)
    for s in steps:
        step(s, "simulate", lambda s: s["run"].simulate())
    for s in steps:
        step(s, "finish", finish)
    results = []
    for s in steps:
        if "error" in s:
            results.append({"run_id": s["cfg"].run_id, "raised": f"{type(s['error']).__name__}: {s['error']}"})
        else:
            results.append({**s["result"], "cpu_s": s["cpu_s"], "pid": os.getpid(), "worker": worker_address()})
    return results


def reused_record(rec: dict, **extra) -> dict:
    """The result of a run that kept no bag, from its record (written before: a task's rerun, or
    a run that finished before its worker died)."""
    return {"run_id": rec["run_id"], "status": rec["status"], "samples": rec["samples"], "summary": rec["summary"],
            "bag_kept": False, "config_hash": rec["config_hash"], **extra}


def config_hash_of(cfg) -> str | None:
    """A run's configuration hash; a planned run (:class:`hdd_bench.plans.PlannedRun`) is built here
    for it (None: the bench refuses it)."""
    from hdd_bench.plans import PlannedRun
    if isinstance(cfg, PlannedRun):
        try:
            cfg = cfg.build()
        except ConfigError:
            return None
    return cfg.to_json()["config_hash"]


def collect_attempts(out: Path) -> list[dict]:
    """The attempts under ``out/.attempts`` that never finished (their process died): each bag is
    recovered from its complete chunks where it can be and moved to ``out/<run id>.failed-N``."""
    from hdd_bench.bags import BagError, read_run_bag, recover_run_bag, unfinished_mcap
    attempts = Path(out) / ATTEMPTS
    found = []
    for d in sorted(attempts.iterdir()) if attempts.is_dir() else []:
        try:
            info = json.loads((d / "attempt.json").read_text())
        except (OSError, ValueError):
            info = {"run_id": d.name.split(".")[0]}
        rid = info["run_id"]
        entry = {"run_id": rid, "worker": info.get("worker"), "pid": info.get("pid"), "started": info.get("started"),
                 "samples_planned": info.get("samples_planned"), "samples_kept": 0, "moved_to": None}
        bag = d / rid
        if bag.exists():
            if unfinished_mcap(bag) is not None:
                try:
                    entry["samples_kept"] = recover_run_bag(bag)["samples"]
                except BagError as exc:
                    entry["recovery"] = str(exc)
            else:
                try:
                    entry["samples_kept"] = int(read_run_bag(bag, topics=set()).status.get("samples", 0) or 0)
                except BagError as exc:
                    entry["recovery"] = str(exc)
            n = 1
            while (Path(out) / f"{rid}.failed-{n}").exists():
                n += 1
            target = Path(out) / f"{rid}.failed-{n}"
            bag.rename(target)
            entry["moved_to"] = target.name
        for f in d.iterdir():
            f.unlink() if f.is_file() else None
        try:
            d.rmdir()
        except OSError:
            pass
        found.append(entry)
    try:
        attempts.rmdir()
    except OSError:
        pass
    return found


def failed_record(cfg, out: Path, status: str) -> dict:
    """A bag saying why (``status``) in the place of a run that has no finished bag (an unfinished
    folder there is moved aside; a finished bag is left alone); returns the run's record."""
    if not (out / cfg.run_id / "metadata.yaml").exists():
        if (out / cfg.run_id).exists():
            aside(out / cfg.run_id)
        not_run_bag(cfg if hasattr(cfg, "to_json") else cfg.stub(), out, status)     # a planned run: its stub
    return {"run_id": cfg.run_id, "status": status, "samples": 0, "wall_s": 0.0}
