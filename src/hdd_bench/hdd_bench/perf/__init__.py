"""Performance: the benchmark, its floors, the machine's probes and the benchmark's child processes.

Each name is loaded from its module on first use, so importing the layer costs nothing.
"""
from hdd_bench._exports import lazy_exports

_EXPORTS = {
    "main": "benchmark",
    "measure_score_time": "score_time",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
