"""A run recorded in memory only: :class:`MemoryRecorder` takes the blocks a
:class:`~hdd_bench.bags.writer.RunBagWriter` takes and keeps the signals asked for, writing no bag.

A population that keeps no bag of a run computes the run's metrics from it as the run goes
(``run_direct(..., write_bag=False)``): :meth:`MemoryRecorder.kept` is the :class:`RunBag` that
:meth:`RunBagWriter.kept` would give for the same blocks (the same float64 samples, copied as the
writer copies them, the same configuration and status records), so
:func:`hdd_bench.analysis.analyze_run` of it gives the metrics of the bag the run would have
written, to the last bit.

The records are kept as the dicts they are, not as the JSON text a bag holds: a JSON round trip
gives back the values it was given (a float prints exactly), and in a population run that keeps no
bag, the round trip of a 4 kB configuration cost about 70 us, 4 % of what the run does besides its
loop (docs/performance.md).  The test of the metrics against the bag's, bit for bit, is what holds
the two the same.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from hdd_bench.bags.format import BAG_FORMAT
from hdd_bench.bags.reader import RunBag
from hdd_bench.bags.status import with_run_status
from hdd_bench.bags.writer import kept_bag
from hdd_common.topics import WEIGHTS_TOPIC, Topic


class MemoryRecorder:
    """What a :class:`RunBagWriter` of ``topics`` and ``config`` would keep of ``keep``, and nothing on disk.

    Parameters
    ----------
    path : path
        The bag the run would have written (only named in :attr:`RunBag.path` and messages).
    topics : list of Topic
        The run's topics, as the writer would take them.
    config : dict
        The run's configuration record.
    keep : set of str
        Signals to keep (names of :attr:`Topic.signals`), with the FxLMS weights.
    """

    def __init__(self, path: Path, topics: list[Topic], config: dict, weights=(), keep=frozenset(), compression="none"):
        self.path = Path(path)
        self.topics = topics
        self._config = {"format": BAG_FORMAT, **config}      # the writer's configuration record
        self._status: dict | None = None
        self._controllers = tuple(config.get("controllers", ()))
        self._keep = frozenset(keep)
        self._kept: list[tuple[np.ndarray, dict[str, np.ndarray]]] = []
        self._kept_weights: list[tuple[np.ndarray, np.ndarray]] = []
        self.samples = 0
        self.last_stamp_ns = 0
        self.closed = False
        self.disk_full = False

    def write_samples(self, stamps_ns: np.ndarray, signals: dict[str, np.ndarray]) -> None:
        """One block: the kept signals copied as :meth:`RunBagWriter.write_samples` copies them."""
        stamps_ns = np.asarray(stamps_ns, dtype=np.int64)
        if self._keep:
            self._kept.append((stamps_ns.copy(), {s: np.array(v[:stamps_ns.size], dtype=float)
                                                  for s, v in signals.items() if s in self._keep}))
        self.samples += stamps_ns.size
        if stamps_ns.size:
            self.last_stamp_ns = int(stamps_ns[-1])

    def write_weights_block(self, topic: str, stamps_ns: np.ndarray, weights: np.ndarray) -> None:
        if len(stamps_ns) and self._keep and topic == WEIGHTS_TOPIC:
            self._kept_weights.append((np.asarray(stamps_ns, dtype=np.int64).copy(), np.array(weights, dtype=float)))

    def settle(self) -> None:
        """Nothing is written behind: nothing to wait for."""

    def close(self, status: dict) -> None:
        """The status record as the writer would write it (with its ``run_status``)."""
        if self.closed:
            return
        self._status = with_run_status(status, self._controllers)
        self.closed = True

    def kept(self) -> RunBag:
        """The run as :meth:`RunBagWriter.kept` gives it: configuration, status, kept signals with
        their topics' stamps, the FxLMS weights."""
        if not self.closed:
            raise RuntimeError(f"{self.path}: close the recorder before asking what it keeps")
        return kept_bag(self.path, self._config, self._status, self.topics, self._keep, self._kept,
                        self._kept_weights)
