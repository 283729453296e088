"""Worker deaths: the records of the runs of a Dask task whose workers died, and each death as
the scheduler's event log tells it (the run it was running, those it had finished or queued)."""
from __future__ import annotations

import json
import time
from pathlib import Path

from hdd_bench.campaigns.population.records import read_records, record_of
from hdd_bench.campaigns.population.tasks import ATTEMPTS, config_hash_of, failed_record, result_of, reused_record


def failed_records(cfgs: list, out: Path, exc: BaseException, key: str) -> list[dict]:
    """The records of the runs of a Dask task that erred (its workers died, or the task of a
    training run it waits for did): a run whose bag (or record, a run that keeps no bag) is
    finished keeps it and its status (it ended before the worker died); every other run gets a
    bag saying why."""
    from dask.distributed import KilledWorker

    from hdd_bench.bags import BagError
    records, written = [], read_records(out)
    for cfg in cfgs:
        final = out / cfg.run_id
        rec = record_of(written, cfg.run_id, config_hash_of(cfg)) if cfg.run_id in written and not final.exists() \
            else None
        if rec is not None:        # a run that kept no bag and finished before the worker died
            records.append(reused_record(rec, kept_after_death=True))
            continue
        if (final / "metadata.yaml").exists():
            try:
                records.append(result_of(final, cfg.run_id, time.perf_counter(), kept_after_death=True))
                continue
            except BagError:       # not a readable bag after all: recorded as failed below
                pass
        if isinstance(exc, KilledWorker) and getattr(exc, "task", key) == key:
            status = _death_status(cfg, out, exc)
        elif isinstance(exc, KilledWorker):
            status = f"failed: not run: the task it waits for, {exc.task}, killed its workers"
        else:
            status = f"failed: the run raised on its worker: {type(exc).__name__}: {exc}"
        records.append(failed_record(cfg, out, status))
    return records


def _death_status(cfg, out: Path, exc) -> str:
    """Why a run of a task whose workers kept dying has no bag: it was running on the last worker
    that died, or it had not started there (queued on it, or after the run that was running)."""
    last = getattr(exc, "last_worker", None)
    who = getattr(last, "address", None) or "?"
    pid = getattr(last, "pid", None)
    who = f"{who}{f' (pid {pid})' if pid else ''}"
    started = False
    for a in (out / ATTEMPTS).glob(f"{cfg.run_id}.*/attempt.json"):
        try:
            started |= json.loads(a.read_text()).get("worker") == getattr(last, "address", None)
        except (OSError, ValueError):
            pass
    if started:
        return (f"failed: worker {who} died while running it "
                f"(Dask reran it {getattr(exc, 'allowed_failures', '?')} times)")
    # Dask fails every task queued on a dying worker as well as the one it ran
    return (f"failed: not run: worker {who} died with it in its queue, and Dask counts that as a "
            f"failure of its task (allowed-failures {getattr(exc, 'allowed_failures', '?')})")


def worker_deaths(events: list, attempts: list[dict], tasks: dict[str, list[str]] | None = None,
                  results: list[dict] = ()) -> list[dict]:
    """Unexpected worker removals from the scheduler's event log: for each, the run it was running
    (its interrupted attempt, with the pid that attempt recorded), the runs of its tasks it had
    finished (``finished``: bags kept, not rerun) and those it had not started (``queued``).

    ``tasks``: each Dask key's run ids (:func:`hdd_bench.campaigns.population.cluster.task_key`);
    without it a key ``run-<id>`` is one run.
    ``results``: the runs' results, whose ``reused`` or ``kept_after_death`` mark a finished bag kept."""
    tasks = tasks or {}
    kept = {r["run_id"] for r in results if r.get("reused") or r.get("kept_after_death")}
    out = []
    for stamp, msg in events:
        if not isinstance(msg, dict) or msg.get("action") != "remove-worker" or msg.get("expected"):
            continue
        addr = msg.get("worker")

        def runs_of(keys):
            ids = []
            for k in keys:
                k = str(k)
                ids += tasks.get(k) or ([k[len("run-"):]] if k.startswith("run-") else [])
            return sorted(ids)
        # Dask's processing tasks of a worker are the one it runs and those queued on it
        assigned = runs_of(msg.get("processing-tasks", ()))
        lost = runs_of(msg.get("lost-computed-tasks", ()))
        mine = [a for a in attempts if a.get("worker") == addr]
        pids = sorted({a["pid"] for a in mine if a.get("pid")})
        started = {a["run_id"] for a in mine}
        out.append({"worker": addr, "pid": pids[0] if len(pids) == 1 else (pids or None), "detected": stamp,
                    "running": [r for r in assigned if r in started],
                    "finished": [r for r in assigned if r not in started and r in kept],
                    "queued": [r for r in assigned if r not in started and r not in kept],
                    "results_lost_and_recomputed": lost})
    return out
