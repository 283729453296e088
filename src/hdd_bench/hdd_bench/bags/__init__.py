"""Recording: run bags written, read, recovered; MCAP chunks; output folders.

Each name is loaded from its module on first use, so importing the layer costs nothing.
"""
from hdd_bench._exports import lazy_exports

_EXPORTS = {
    "BagError": "bag",
    "DiskFull": "bag",
    "RunBag": "bag",
    "RunBagWriter": "bag",
    "RunStatus": "bag",
    "SYNCS": "bag",
    "bag_megabytes": "bag",
    "bag_topics": "bag",
    "disk_full_reason": "bag",
    "final_weights": "bag",
    "fsync_path": "bag",
    "read_run_bag": "bag",
    "recover_run_bag": "bag",
    "unfinished_mcap": "bag",
    "CHUNK_COMPRESSIONS": "mcap_bulk",
    "OutputLock": "outputs",
    "check_disk": "outputs",
    "check_output_folder": "outputs",
    "taken_back_if_refused": "outputs",
    "reopen_uncached": "uncached",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
