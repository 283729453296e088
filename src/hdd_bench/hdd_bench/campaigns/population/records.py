"""The record a population run that keeps no bag leaves: ``out/records/<run id>.json``, written
whole by a rename and read back by the summary and ``--resume``."""
from __future__ import annotations

import json
from pathlib import Path

RECORDS = "records"          # out/records/<run id>.json: the runs that kept no bag
_MADE: set[Path] = set()     # the records folders this process made (write_record)


def record_path(out: Path, run_id: str) -> Path:
    """Where a run that keeps no bag leaves its record: ``out/records/<run id>.json``."""
    return Path(out) / RECORDS / f"{run_id}.json"


def write_record(out: Path, cfg, status: str, samples: int, summary: dict, config_hash: str | None = None) -> None:
    """The record of a run that kept no bag: its id, configuration hash, status, samples and what
    :func:`run_summary` computed as it ran (``summary``: metrics, time off track), one JSON file
    put in place by a rename (a file there is whole).  Not synced: a record a power cut takes is a
    run that ``--resume`` runs again."""
    import os
    path = record_path(out, cfg.run_id)
    if path.parent not in _MADE or not path.parent.is_dir():     # one mkdir a folder, not one a run
        path.parent.mkdir(parents=True, exist_ok=True)
        _MADE.add(path.parent)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    config_hash = config_hash or cfg.to_json()["config_hash"]
    tmp.write_text(json.dumps({"run_id": cfg.run_id, "config_hash": config_hash, "status": status,
                               "samples": int(samples), "summary": summary}))
    os.replace(tmp, path)


def read_records(out: Path, skip=frozenset()) -> dict[str, dict]:
    """Every whole record under ``out/records`` by run id (:func:`write_record`), but those of the
    run ids in ``skip``."""
    found = {}
    folder = Path(out) / RECORDS
    for f in sorted(folder.glob("*.json")) if folder.is_dir() else []:
        if f.stem in skip:
            continue
        try:
            r = json.loads(f.read_text())
            found[r["run_id"]] = r
        except (OSError, ValueError, KeyError, TypeError):
            continue           # not a whole record: its run runs again
    return found
