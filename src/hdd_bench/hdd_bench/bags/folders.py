"""Which entries of a folder are run bags: what ``hdd-bench report`` and a campaign's summary read.

A folder of runs is what ``hdd-bench run --out DIR``, ``hdd_bench.api.Bench(mode, DIR)`` and
``hdd-bench campaign FILE --out DIR`` leave: one sub-folder per run, named by its run id, holding
``metadata.yaml`` and the ``.mcap`` (``DIR/sine100_fb/``).
"""
from __future__ import annotations

from pathlib import Path

# what a bench folder holds besides its bags: the graph modes' node logs and the report's figures
NOT_BAGS = frozenset({"logs", "figures"})
# a bag a resumed campaign moved aside (``<run id>.failed-N``): kept for a look, never reported
MOVED_ASIDE = ".failed-"

BAG_FOLDER_TEXT = ("a run bag is a sub-folder named by its run id holding metadata.yaml and a .mcap file "
                   "(DIR/sine100_fb/metadata.yaml), as `hdd-bench run --out DIR`, "
                   "hdd_bench.api.Bench(mode, DIR).run(...) and `hdd-bench campaign FILE --out DIR` write them")


def run_bag_folders(folder: Path | str) -> list[Path]:
    """The sub-folders of ``folder`` that are, or claim to be, run bags, sorted by name.

    A claim is a ``metadata.yaml`` or a ``.mcap`` file (a bag whose writer was killed has only the
    latter); whether the bag can be read is the reader's business
    (:func:`hdd_bench.bags.reader.read_run_bag` says why not).  The node logs, the report's figures,
    hidden folders and bags moved aside by a resumed campaign are left out.

    Parameters
    ----------
    folder : path
        A folder of runs.

    Returns
    -------
    list of Path
        The bag folders; empty when there is none (or ``folder`` is no folder).
    """
    folder = Path(folder)
    if not folder.is_dir():
        return []
    found = []
    for p in folder.iterdir():
        if not p.is_dir() or p.name in NOT_BAGS or p.name.startswith(".") or MOVED_ASIDE in p.name:
            continue
        if (p / "metadata.yaml").exists() or any(p.glob("*.mcap")):
            found.append(p)
    return sorted(found)
