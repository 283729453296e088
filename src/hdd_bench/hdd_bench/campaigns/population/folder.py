"""``hdd-bench report`` on a population's folder: its summary and report rebuilt from what the
folder holds, the bags kept and the records of the runs that kept none (``records/``), as the
population itself summarized them (:func:`hdd_bench.campaigns.population.statistics.summarize_population`).
"""
from __future__ import annotations

import json
from pathlib import Path

from hdd_bench.campaigns.campaign import write_atomically
from hdd_bench.campaigns.population.statistics import summarize_population
from hdd_bench.plans import PopulationSpec

# what summary.json's population section must hold for its folder to be summarized again
POPULATION_KEYS = ("drives", "seed", "vary", "fixed", "fxlms", "track_pitch_m", "write_inhibit_fraction")


def population_summary(out: Path) -> dict | None:
    """``out/summary.json`` if a population wrote it (its ``population`` section has what the
    statistics need), else None."""
    try:
        old = json.loads((Path(out) / "summary.json").read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        return None
    pop = old.get("population") if isinstance(old, dict) else None
    return old if isinstance(pop, dict) and all(k in pop for k in POPULATION_KEYS) else None


def report_population_folder(out: Path, old: dict) -> tuple[dict, Path]:
    """Rebuild ``out/summary.json`` (its runs and the statistics across drives) from the bags and
    the records in ``out``, the population's header and section kept from ``old`` (its summary.json),
    and write ``population.md`` from it; returns the summary and the report's path.

    A run whose record is in ``records/`` and that kept no bag is in the summary as the population
    left it (``bag_kept: false``); a bag kept is read again."""
    from hdd_bench.reports import write_population_report
    pop = old["population"]
    spec = PopulationSpec(drives=pop["drives"], seed=pop["seed"], vary=pop["vary"], fixed=pop["fixed"],
                          profiles=[], controllers=[], fxlms=pop["fxlms"], track_pitch_m=pop["track_pitch_m"],
                          write_inhibit_fraction=pop["write_inhibit_fraction"], sweep=pop.get("sweep"),
                          keep_bags=pop.get("keep_bags", [{"all": True}]))
    header = {k: v for k, v in old.items() if k not in ("runs", "open_loop", "population")}
    summary, statistics = summarize_population(Path(out), header, spec, [])
    before = {rid: m for rid, m in (old.get("runs") or {}).items() if isinstance(m, dict)}
    for rid, m in summary["runs"].items():       # what the population added to a run's entry
        if "interrupted_attempts" in before.get(rid, {}):
            m["interrupted_attempts"] = before[rid]["interrupted_attempts"]
    summary["population"] = {**pop, "statistics": statistics}
    write_atomically(Path(out) / "summary.json", json.dumps(summary, indent=1))
    return summary, write_population_report(Path(out), summary)
