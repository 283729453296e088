"""The report of any folder of run bags (``hdd-bench report DIR``): a campaign's, or the bags a
script (:class:`hdd_bench.api.Bench`) or ``hdd-bench run --out DIR`` left.

The bags are the record: ``summary.json`` is rebuilt from them each time.  A campaign's header
(its name, description, configuration hash) is kept; a folder without one gets a header saying
it was built by ``hdd-bench report`` from its bags, named after the folder.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from hdd_bench import __version__
from hdd_bench.bags import BAG_FOLDER_TEXT, BagError, OutputLock, StoreURL, output_store, run_bag_folders
from hdd_bench.campaigns.campaign import summarize, write_atomically
from hdd_bench.core import config_hash
from hdd_bench.reports import write_report
from hdd_common.params import ConfigError

BUILT_BY = "hdd-bench report"        # a header this module wrote, rewritten on each report


@dataclass
class FolderReport:
    """What :func:`report_folder` wrote.

    Attributes
    ----------
    report : Path
        ``report.md`` (``report.html`` beside it).
    summary : dict
        ``summary.json`` as written.
    refused : dict
        ``{bag folder name: why}`` of the bags that could not be read (also in the report).
    """

    report: Path
    summary: dict
    refused: dict


def folder_header(out: Path, runs: dict, bags: dict, note: str = "") -> dict:
    """summary.json's header for a folder no campaign wrote: the folder's name as the campaign's,
    how it was made, the bench versions and a hash of the runs' configuration hashes.

    ``runs`` are summary.json's runs, ``bags`` the bags read (by run id); ``note`` is added to the
    description (an unreadable summary.json replaced)."""
    versions = sorted({str(b.config["version"]) for b in bags.values() if b.config.get("version")})
    hashes = sorted(str(b.config.get("config_hash", "")) for b in bags.values())
    return {"campaign": Path(out).resolve().name,
            "description": f"Built by `{BUILT_BY}` from the {len(runs)} bag(s) in this folder, with no campaign file: "
                           "the bags are the record." + (f" {note}" if note else ""),
            "built_by": BUILT_BY, "bags": len(runs), "version": ", ".join(versions) or __version__,
            "config_hash": config_hash(hashes)}


def _campaign_header(path: Path) -> tuple[dict | None, str]:
    """The header of an existing summary.json that a campaign wrote (None: none, or one this module
    wrote), and a note when the file could not be read."""
    if not path.exists():
        return None, ""
    try:
        old = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        return None, f"The summary.json found here could not be read ({type(exc).__name__}) and was replaced."
    if not isinstance(old, dict):
        return None, "The summary.json found here was not a summary and was replaced."
    if old.get("built_by") == BUILT_BY:
        return None, ""
    return {k: v for k, v in old.items() if k not in ("runs", "open_loop")}, ""


def report_folder(out: Path | str, log=None) -> FolderReport:
    """Rebuild ``out/summary.json`` from the bags in ``out`` and write the report from it.

    Parameters
    ----------
    out : path or str
        A folder of run bags (:func:`hdd_bench.bags.run_bag_folders`), or an object store's URL
        (``s3://bucket/prefix``: :class:`hdd_bench.bags.OutputStore`).
    log : callable, optional
        Receives progress lines (the studies the report runs).

    Returns
    -------
    FolderReport

    Raises
    ------
    ConfigError
        ``out`` is no folder, or another bench is writing there.
    BagError
        ``out`` holds no run bag.  A bag that cannot be read does not raise: it is listed as
        refused, with its reason, and the rest are reported.
    """
    store = output_store(out)
    if store is not None:         # an object store's URL: its bags downloaded, summary.json and the report uploaded
        with store.staged() as local:
            done = report_folder(local, log)
        return FolderReport(StoreURL(store.url) / done.report.relative_to(local).as_posix(), done.summary, done.refused)
    out = Path(out)
    if not out.is_dir():
        raise ConfigError(f"{out}: no such folder; give the folder the runs were written into ({BAG_FOLDER_TEXT})")
    from hdd_bench.campaigns.population.folder import population_summary, report_population_folder
    population = population_summary(out)
    if population is not None:     # a population's: its records (records/) too, and its statistics across drives
        with OutputLock(out):
            summary, report = report_population_folder(out, population)
        return FolderReport(report, summary, {rid: m["status"] for rid, m in summary["runs"].items()
                                              if (m.get("run_status") or {}).get("cause") == "unreadable"})
    if not run_bag_folders(out):
        raise BagError(f"{out}: no run bag in this folder; {BAG_FOLDER_TEXT}")
    with OutputLock(out):          # not while a bench writes a bag here
        header, note = _campaign_header(out / "summary.json")
        bags: dict = {}
        summary = summarize(out, header or {}, bags)
        if header is None:
            summary = {**folder_header(out, summary["runs"], bags, note), **summary}
        write_atomically(out / "summary.json", json.dumps(summary, indent=1))
        report = write_report(out, bags, log=log)
    refused = {rid: m["status"] for rid, m in summary["runs"].items()
               if (m.get("run_status") or {}).get("cause") == "unreadable"}
    return FolderReport(report, summary, refused)
