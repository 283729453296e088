"""The bench's recorder of a graph run: every sample of every run topic, kept as delivered,
written to the bag a block at a time; it tells the bench when the lockstep may advance /clock."""
from __future__ import annotations

import struct
import threading

import numpy as np

from hdd_bench.bags import DiskFull, RunBagWriter, disk_full_reason
from hdd_bench.run.direct import BLOCK, RunWatch
from hdd_common.cdr import CdrLayoutError
from hdd_common.ros_node import index

_STAMP = struct.Struct("<iI")      # header.stamp, after the 4-byte CDR encapsulation


class Recorder:
    """Collects every sample of every run topic; tells the clock when a sample is complete."""

    def __init__(self, topics, samples: int, ts_ns: int, bag: RunBagWriter, publish_clock, window: int,
                 weights: list[str] = (), watch: RunWatch | None = None, consumers: dict | None = None):
        self.topics = topics
        self.weights = list(weights)     # snapshot topics: the last snapshot of each completes the run
        self.weights_pending = set(self.weights)
        self.consumers = consumers or {}
        self.watch = watch
        self.n, self.ts_ns, self.bag = samples, ts_ns, bag
        self.publish_clock = publish_clock
        self.clock_step = max(1, window // 2)
        self.rows = {t.name: [] for t in topics}
        self.flushed = 0          # samples written to the bag
        self.complete = 0         # every topic recorded below this sample
        self.clock = 0
        # the next count of samples at which the recording acts (a /clock step, a block, the end),
        # and how many topics have reached it: a message only counts itself, and the recorder
        # looks at every topic once they all have (once a clock step, not once a message)
        self.target = min(self.clock_step, BLOCK, samples)
        self.at_target = 0
        self.error: str | None = None
        self.done = threading.Event()
        self.lock = threading.Lock()

    def on_message(self, topic, data: bytes) -> None:
        """One sample's CDR, as delivered (a raw subscription): kept as bytes, decoded in bulk when a
        block is flushed; only its stamp is read now."""
        sec, nanosec = _STAMP.unpack_from(data, 4)
        with self.lock:
            if self.done.is_set():
                return
            k = (sec * 1_000_000_000 + nanosec) // self.ts_ns
            rows = self.rows[topic.name]
            expected = self.flushed + len(rows)
            if k != expected:
                self.error = f"{topic.name}: sample {k} arrived while {expected} was expected"
                self.done.set()
                return
            rows.append(data)
            if k + 1 == self.target:
                self.at_target += 1
                if self.at_target == len(self.rows):
                    self._reached_target()

    def _recorded(self) -> int:
        """Samples every topic has recorded."""
        return self.flushed + min(len(rows) for rows in self.rows.values())

    def _reached_target(self) -> None:
        m = self.complete = self._recorded()
        if m - self.flushed >= BLOCK or m == self.n:
            self.flush()
        if m == self.n and not self.weights_pending:
            self.done.set()
        elif m - self.clock >= self.clock_step:
            self.clock = m
            self.publish_clock(m)
        # above m, so the topic at m has yet to reach it
        self.target = min(self.clock + self.clock_step, self.flushed + BLOCK, self.n)
        self.at_target = sum(self.flushed + len(rows) >= self.target for rows in self.rows.values())

    def on_weights(self, topic: str, msg) -> None:
        with self.lock:
            if self.done.is_set():
                return
            k = index(msg.header.stamp, self.ts_ns)
            self.bag.write_weights(topic, k * self.ts_ns, np.asarray(msg.position, dtype=float))
            if k == self.n - 1:
                self.weights_pending.discard(topic)
                if self.complete == self.n and not self.weights_pending:
                    self.done.set()

    def on_fault(self, msg) -> None:
        with self.lock:
            if self.error is None:
                self.error = msg.data
            self.done.set()

    def flush(self) -> None:
        m = self.complete = self._recorded()
        count = m - self.flushed
        if count <= 0 or self.bag.disk_full:      # a full disk ends the recording at the last whole block
            return
        signals = {}
        for t in self.topics:
            try:
                _, values = t.layout.decode(self.rows[t.name][:count])
            except CdrLayoutError as exc:
                self.error = f"{t.name}: {exc}"
                self.done.set()
                return
            del self.rows[t.name][:count]
            names = list(t.signals)
            for j, i in enumerate(t.columns()):
                if i is not None:
                    signals[names[i]] = values[:, j]
        try:
            # its pages are written behind, settled when the next block begins (the last one at
            # the run's end, settle): the executor thread, which runs the nodes' callbacks in
            # single mode, does not wait for the device (which stalls now and then)
            self.bag.write_samples((self.flushed + np.arange(count, dtype=np.int64)) * self.ts_ns, signals)
        except DiskFull as exc:
            self._disk_full(exc)
            return
        if self.error is None and self.watch is not None:
            st = self.watch.block(signals, self.flushed)
            if st != "ok":
                self.error = st.removeprefix("failed: ")
                self.done.set()
        self.flushed = m

    def settle(self) -> None:
        """Wait for the last block's writes (at the end of a run)."""
        try:
            self.bag.settle()
        except DiskFull as exc:
            self._disk_full(exc)

    def _disk_full(self, exc: DiskFull) -> None:
        self.flushed = self.bag.samples        # what the bag kept: a block found late is taken back
        if self.error is None:
            self.error = disk_full_reason(exc, self.bag.samples * self.ts_ns * 1e-9)
        self.done.set()

    def waiting_for(self) -> list[str]:
        """The topics whose next sample every other topic is past or at: what the lockstep waits for."""
        m = self._recorded()
        return [t.name for t in self.topics if self.flushed + len(self.rows[t.name]) <= m]

    def stalled_nodes(self) -> list[str]:
        """The nodes that stopped: producers of topics the lockstep waits for that do not
        themselves wait for one of those topics (in lockstep the others are only blocked)."""
        waiting = self.waiting_for()
        producers = {t.producer for t in self.topics if t.name in waiting}
        blocked = {c for name in waiting for c in self.consumers.get(name, [])}
        return sorted(producers - blocked) or sorted(producers)

