"""Recording: run bags written, read, recovered; their statuses; MCAP chunks; output folders.

Each name is loaded from its module on first use, so importing the layer costs nothing.
"""
from hdd_bench._exports import lazy_exports

_EXPORTS = {
    "BagError": "format",
    "bag_megabytes": "format",
    "bag_topics": "format",
    "unfinished_mcap": "format",
    "RunStatus": "status",
    "BAG_FOLDER_TEXT": "folders",
    "run_bag_folders": "folders",
    "NoSignal": "arrays",
    "RunData": "arrays",
    "read_run": "arrays",
    "recorded_signals": "arrays",
    "DiskFull": "writer",
    "RunBagWriter": "writer",
    "MemoryRecorder": "memory",
    "SYNCS": "writer",
    "disk_full_reason": "writer",
    "fsync_path": "writer",
    "RunBag": "reader",
    "final_weights": "reader",
    "read_run_bag": "reader",
    "recover_run_bag": "recovery",
    "OutputLock": "outputs",
    "check_disk": "outputs",
    "check_output_folder": "outputs",
    "taken_back_if_refused": "outputs",
    "reopen_uncached": "uncached",
    "OutputStore": "store",
    "StoreError": "store",
    "StoreURL": "store",
    "is_store_url": "store",
    "output_path": "store",
    "output_store": "store",
    "staged_store": "store",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
