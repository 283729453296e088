"""The records population runs that keep no bag leave: one file a task, ``out/records/<first run
id>.<digest>.json``, written whole by a rename and read back by the summary and ``--resume``.

A record is a run's id, configuration hash, status, samples and the summary it computed as it
ran (:func:`hdd_bench.campaigns.population.tasks.run_summary`).  A task writes its runs' records
together when its last run ends: making a file costs about as much as a run's metrics on a
shared disk (0.3 ms, docs/performance.md), and an object store counts one PUT for the task, not
one a run.  A worker that dies mid-task leaves no file, and Dask's rerun runs the task's runs
again; a rerun that finds the file takes it.  A folder of an earlier version holds one file a run
(``out/records/<run id>.json``, the record itself): it is read alike.
"""
from __future__ import annotations

import hashlib
import json
import os
import time
from pathlib import Path

RECORDS = "records"          # out/records/: the records of the runs that kept no bag
_MADE: set[Path] = set()     # the records folders this process made (write_records)


def records_name(run_ids: list[str]) -> str:
    """The name of the file of a task's records, under ``records/``: its first run's id and a
    digest of every id, the same for the same task (Dask's rerun finds it), another for another."""
    digest = hashlib.sha256("\n".join(run_ids).encode()).hexdigest()[:12]
    return f"{run_ids[0]}.{digest}.json"


def records_path(out: Path, run_ids: list[str]) -> Path:
    """Where a task whose runs ``run_ids`` keep no bag leaves their records."""
    return Path(out) / RECORDS / records_name(run_ids)


def record(run_id: str, config_hash: str, status: str, samples: int, summary: dict) -> dict:
    """One run's record: what the summary and ``--resume`` read of a run that kept no bag."""
    return {"run_id": run_id, "config_hash": config_hash, "status": status, "samples": int(samples),
            "summary": summary}


def records_text(entries: list[dict]) -> str:
    """The text of a task's records file, with when it was written (``written``, Unix time [s])."""
    return json.dumps({"written": time.time(), "records": entries})


def parse_records(text: str) -> list[dict]:
    """The records in a file's ``text``: a task's (``{"written": ..., "records": [...]}``) or one
    run's (an earlier version's, written 0); each record with its file's ``written``.  A record
    without its id or summary, or text that is not JSON, gives none."""
    try:
        doc = json.loads(text)
    except ValueError:
        return []
    task = isinstance(doc, dict) and "records" in doc
    entries = doc["records"] if task else [doc]
    written = doc.get("written", 0.0) if task else 0.0
    if not isinstance(entries, list) or not isinstance(written, (int, float)):
        return []
    return [{**r, "written": written} for r in entries
            if isinstance(r, dict) and isinstance(r.get("run_id"), str) and "summary" in r]


def write_records(out: Path, run_ids: list[str], entries: list[dict]) -> Path:
    """The records ``entries`` of the task of ``run_ids`` (the runs it ran without a bag; one that
    raised has none), one JSON file put in place by a rename (a file there is whole); returns its
    path.  Not synced: records a power cut takes are runs that ``--resume`` runs again."""
    path = records_path(out, run_ids)
    if path.parent not in _MADE or not path.parent.is_dir():     # one mkdir a folder, not one a task
        path.parent.mkdir(parents=True, exist_ok=True)
        _MADE.add(path.parent)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(records_text(entries))
    os.replace(tmp, path)
    return path


def read_task_records(out: Path, run_ids: list[str]) -> dict[str, dict]:
    """The records of the task of ``run_ids`` if its file is there (a rerun of a task whose result
    Dask lost with its worker), by run id; else none."""
    try:
        return {r["run_id"]: r for r in parse_records(records_path(out, run_ids).read_text())}
    except OSError:
        return {}


def read_records(out: Path, skip=frozenset()) -> dict[str, dict]:
    """Every whole record under ``out/records`` by run id, but those of the run ids in ``skip``.
    A run recorded twice (it failed, and ``--resume`` ran it again in a task of another grouping)
    is its latest record."""
    found: dict[str, dict] = {}
    folder = Path(out) / RECORDS
    for f in sorted(folder.glob("*.json")) if folder.is_dir() else []:
        try:
            entries = parse_records(f.read_text())
        except OSError:
            continue           # not readable: its runs run again
        for r in entries:
            if r["run_id"] not in skip and r["written"] >= found.get(r["run_id"], {}).get("written", -1.0):
                found[r["run_id"]] = r
    return found


def record_of(records: dict[str, dict], run_id: str, config_hash: str | None) -> dict | None:
    """The record of ``run_id`` among ``records`` (:func:`read_records`) if it is of this
    configuration (``config_hash``), else None."""
    r = records.get(run_id)
    return r if r is not None and config_hash is not None and r.get("config_hash") == config_hash else None
