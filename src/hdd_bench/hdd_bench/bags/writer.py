"""Writing a run bag: :class:`RunBagWriter` (a block of samples at a time, one chunk per topic,
then the status record and the bag's close), the disk filling under it (:class:`DiskFull`), and
the close's fsync (:func:`sync_bag`, counted in :data:`SYNCS`).
"""
from __future__ import annotations

import json
import os
import threading
import time
from pathlib import Path

import numpy as np
from rosbags.rosbag2 import StoragePlugin

from hdd_bench.bags.format import BAG_FORMAT, STRING, TYPESTORE, BagError, string_msg
from hdd_bench.bags.mcap_bulk import CHUNK_COMPRESSIONS, BlockRecords, compress_chunks
from hdd_bench.bags.reader import RunBag
from hdd_bench.bags.rosbags_compat import BulkWriter
from hdd_bench.bags.status import with_run_status
from hdd_bench.bags.uncached import UncachedFile
from hdd_bench.bags.weights import decode_weights, weights_layout, weights_msg
from hdd_common.topics import CONFIG_TOPIC, STATUS_TOPIC, WEIGHTS_TOPIC, WEIGHTS_TYPE, Topic

# the close-time fsyncs this process made: bags synced and seconds spent (hdd-bench benchmark shows them)
SYNCS = {"bags": 0, "s": 0.0}


class DiskFull(OSError):
    """The disk filled while a bag was written: the bag keeps every whole block before it."""


class _RecordsPool:
    """Block layouts (:class:`BlockRecords`, one per topic) kept from one bag to the next in a
    process, by their channel and filled fields: a population worker writes a bag per run with the
    same topics, and laying 10 000-sample blocks out anew is 8.75 MB of new memory (and its
    constant bytes) per bag.  A layout is taken by one writer at a time; ``keep`` is about four
    bags' worth."""

    def __init__(self, keep: int = 32):
        self._free: dict[tuple, list[BlockRecords]] = {}
        self._lock = threading.Lock()
        self.keep = keep

    def take(self, channels: list, capacity: int, filled: tuple) -> BlockRecords:
        """A layout of ``channels`` for blocks of up to ``capacity`` samples; ``filled`` names the
        fields each block fills in (the topics and their columns), so the fields a block leaves
        out are zero in a layout taken again as they were in a new one."""
        key = (tuple(channels), filled)
        with self._lock:
            for i, rec in enumerate(self._free.get(key, [])):
                if rec.capacity >= capacity:
                    return self._free[key].pop(i)
        rec = BlockRecords(channels, capacity)
        rec.key = key
        return rec

    def give_back(self, rec: BlockRecords) -> None:
        with self._lock:
            if sum(map(len, self._free.values())) < self.keep:
                self._free.setdefault(rec.key, []).append(rec)


_RECORDS = _RecordsPool()


class RunBagWriter:
    """Write one run: ``write_samples`` per block, then ``close(status)``.

    ``keep``: signals (names of :attr:`Topic.signals`) also kept in memory as they are written,
    with the FxLMS weights; after ``close``, :meth:`kept` gives them as the bag holds them,
    without reading the file back (a population's worker summarizes its run from them).

    ``compression``: the samples' chunks as written (``none``), or compressed with ``lz4`` or
    ``zstd`` (the MCAP format's own chunk compression, which rosbags, the ``mcap`` library and
    MCAP viewers read): ``bench.bag_compression``.

    ``tap``: an observer of what the bag records (a live viewer's server,
    :class:`hdd_bench.run.live.LiveServer`), told on the writer's thread, after each write:
    ``begin(topics, {topic: msgtype}, config)``, ``samples(stamps_ns, signals)`` per block,
    ``message(topic, stamp_ns, cdr)`` and ``messages(topic, stamps_ns, payloads)`` for the other
    topics' messages, ``end()`` at the close.  It must return at once and never raise; the bag
    is the same with or without it.
    """

    def __init__(self, path: Path, topics: list[Topic], config: dict, weights: list[str] = (),
                 keep: frozenset[str] | set[str] = frozenset(), compression: str = "none", tap=None):
        if compression != "none" and compression not in CHUNK_COMPRESSIONS:
            raise BagError(f"bag compression {compression!r}; use none or one of {', '.join(CHUNK_COMPRESSIONS)}")
        self.path = Path(path)
        if self.path.exists():
            raise BagError(f"{self.path} exists already; choose another --out or remove it")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.topics = topics
        self._writer = BulkWriter(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        self._writer.open()
        self._writer.block_compression = "" if compression == "none" else compression
        self._conn = {t.name: self._writer.add_connection(t.name, t.msgtype, typestore=TYPESTORE) for t in topics}
        self._conn[CONFIG_TOPIC] = self._writer.add_connection(CONFIG_TOPIC, STRING, typestore=TYPESTORE)
        self._conn[STATUS_TOPIC] = self._writer.add_connection(STATUS_TOPIC, STRING, typestore=TYPESTORE)
        for w in weights:       # /<controller>/weights of each controller that records snapshots
            self._conn[w] = self._writer.add_connection(w, WEIGHTS_TYPE, typestore=TYPESTORE)
        text = json.dumps({"format": BAG_FORMAT, **config}, sort_keys=True)
        self._writer.set_custom_data("hdd_bench.config", text)
        self._writer.write(self._conn[CONFIG_TOPIC], 0, string_msg(text))
        self._texts = {CONFIG_TOPIC: text}
        self._tap = tap
        if tap is not None:
            tap.begin(list(topics), {CONFIG_TOPIC: STRING, STATUS_TOPIC: STRING, **{w: WEIGHTS_TYPE for w in weights}},
                      {"format": BAG_FORMAT, **config})
            tap.message(CONFIG_TOPIC, 0, string_msg(text))
        self._controllers = tuple(config.get("controllers", ()))     # the names a status string may give
        self._keep = frozenset(keep)
        self._kept: list[tuple[np.ndarray, dict[str, np.ndarray]]] = []     # per block: stamps, signals
        self._kept_weights: list[tuple[np.ndarray, np.ndarray]] = []        # WEIGHTS_TOPIC: stamps, weights
        self.samples = 0
        self.last_stamp_ns = 0
        self.closed = False
        self._records: dict[str, BlockRecords] = {}     # per topic, its block layout, made on the first block
        self.disk_full = False
        self._unsettled = None     # what the last block's rollback needs while its writes run behind

    def write_samples(self, stamps_ns: np.ndarray, signals: dict[str, np.ndarray]) -> None:
        """Write one message per topic per stamp: a chunk per topic per block.

        A chunk holds one topic, so a reader that wants some topics reads only their chunks
        (a population's summary reads the metrics' topics, under half of each bag's bytes);
        readers in log-time order (rosbags, the ``mcap`` library) merge the block's chunks back
        into the order a node graph sent them."""
        stamps_ns = np.asarray(stamps_ns, dtype=np.int64)
        parts = []
        for t in self.topics:
            cid = self._conn[t.name].id
            rec = self._records.get(t.name)
            if rec is None or rec.capacity < stamps_ns.size:
                if rec is not None:
                    _RECORDS.give_back(rec)
                rec = self._records[t.name] = _RECORDS.take([(cid, t.layout)], stamps_ns.size,
                                                            (t.name, tuple(t.columns())))
            names = list(t.signals)
            parts.append(rec.fill(stamps_ns, {cid: {j: signals[names[idx]] for j, idx in enumerate(t.columns())
                                                    if idx is not None}}))
        writer = self._writer
        compressed = compress_chunks(writer.block_compression, [r for r, _ in parts]) \
            if writer.block_compression else [None] * len(parts)

        def write() -> None:
            for i, ((records, offsets), packed) in enumerate(zip(parts, compressed)):
                # flushed once, after the block's last chunk, so the file ends at a whole block; a
                # writer killed mid-block leaves whole chunks of some topics, and recovery keeps
                # the samples every topic has (recover_run_bag)
                writer.write_block(stamps_ns, records, offsets, flush=i == len(parts) - 1, compressed=packed)
        self._guarded(write)
        if self._keep:
            self._kept.append((stamps_ns.copy(), {s: np.array(v[:stamps_ns.size], dtype=float)
                                                  for s, v in signals.items() if s in self._keep}))
        # counted for metadata.yaml, as BulkWriter.write_channel_block counts its own
        for t in self.topics:
            writer.count(self._conn[t.name], stamps_ns.size)
        self.samples += stamps_ns.size
        if stamps_ns.size:
            self.last_stamp_ns = int(stamps_ns[-1])
        if self._tap is not None:
            self._tap.samples(stamps_ns, signals)

    def write_weights_block(self, topic: str, stamps_ns: np.ndarray, weights: np.ndarray) -> None:
        """Snapshots ``weights[i]`` at ``stamps_ns[i]`` on ``topic`` as one chunk (the direct mode's, per block)."""
        if not len(stamps_ns):
            return
        stamps_ns = np.asarray(stamps_ns, dtype=np.int64)
        layout = weights_layout(weights.shape[1], topic.strip("/").split("/")[0])
        payloads = layout.encode(stamps_ns, weights)
        # counted inside the guard: a block the disk did not take is taken back with its counts
        self._guarded(lambda: self._writer.write_channel_block(self._conn[topic], stamps_ns, payloads),
                      new_block=False)
        if self._keep and topic == WEIGHTS_TOPIC:
            self._kept_weights.append((stamps_ns.copy(), np.array(weights, dtype=float)))
        if self._tap is not None:
            self._tap.messages(topic, stamps_ns, payloads)

    def write_weights(self, topic: str, stamp_ns: int, data: bytes | np.ndarray) -> None:
        """One snapshot on ``topic``: the CDR a node sent, or the array itself."""
        if not isinstance(data, (bytes, bytearray, memoryview)):
            data = weights_msg(stamp_ns, data, topic.strip("/").split("/")[0])
        self._writer.write(self._conn[topic], int(stamp_ns), bytes(data))
        if self._tap is not None:
            self._tap.message(topic, int(stamp_ns), bytes(data))
        if self._keep and topic == WEIGHTS_TOPIC:
            self._kept_weights.append((np.array([stamp_ns], dtype=np.int64), decode_weights([bytes(data)])))

    def _guarded(self, write, new_block: bool = True) -> None:
        """Run one block's ``write``; if the disk fills, give back the output folder's reserve, cut the
        MCAP back to where the block began and raise :class:`DiskFull` (the bag can still be closed).

        An uncached file writes a block's pages behind, while the caller goes on to simulate the
        next: the block is settled (its writes waited for) when the next one begins, or at
        :meth:`settle`.  A disk that filled under it is found then, and that block is the one
        taken back, its samples and counts with it.  ``new_block = False``: part of the block
        written last (its weight snapshots), settled and taken back with it."""
        import errno
        if self.disk_full:
            raise DiskFull(errno.ENOSPC, "the disk is full (an earlier block did not fit)")
        if new_block:
            self.settle()
        mark = self._unsettled or (self._writer.mark(), self.samples, self.last_stamp_ns,
                                   len(self._kept), len(self._kept_weights))
        self._unsettled = None
        try:
            write()
        except OSError as exc:
            self._take_back(mark, exc)
        if isinstance(self._writer.file, UncachedFile):
            self._unsettled = mark

    def settle(self) -> None:
        """Wait until every block written so far is in the file; if the disk filled under the last
        one, take it back and raise :class:`DiskFull` (:attr:`samples` is then what the bag keeps)."""
        mark, self._unsettled = self._unsettled, None
        if mark is None:
            return
        try:
            self._writer.file.drain()
        except OSError as exc:
            self._take_back(mark, exc)

    def _take_back(self, mark: tuple, exc: OSError) -> None:
        import errno

        from hdd_bench.bags.outputs import release_reserve
        if exc.errno not in (errno.ENOSPC, errno.EDQUOT, errno.EFBIG):
            raise exc
        release_reserve(self.path.parent)
        written, self.samples, self.last_stamp_ns, kept, kept_weights = mark
        del self._kept[kept:], self._kept_weights[kept_weights:]
        self._writer.cut_back(written)
        self.disk_full = True
        raise DiskFull(exc.errno, f"the disk filled while writing the bag ({exc.strerror}); it keeps the "
                                  f"{self.samples} whole samples written before") from None

    def close(self, status: dict) -> None:
        """Write the status record and finalize the bag (idempotent).  ``status`` holds the human
        ``status`` string and what the run measured; ``run_status`` (:class:`RunStatus`) is added
        from them."""
        if self.closed:
            return
        try:
            self.settle()
        except DiskFull as exc:      # the caller did not settle its last block: the status says what is kept
            done = status.get("samples")
            status = {**status, "samples": self.samples,
                      "status": status.get("status") if str(status.get("status", "ok")) != "ok"
                      else f"failed: disk full: {exc.strerror}"}
            if done and "sim_time_s" in status:
                status["sim_time_s"] = status["sim_time_s"] * self.samples / done
        status = with_run_status(status, self._controllers)
        text = self._texts[STATUS_TOPIC] = json.dumps(status, sort_keys=True)
        self._writer.set_custom_data("hdd_bench.status", text)
        self._writer.write(self._conn[STATUS_TOPIC], self.last_stamp_ns, string_msg(text))
        self._writer.close()
        if self._tap is not None:
            self._tap.message(STATUS_TOPIC, self.last_stamp_ns, string_msg(text))
            self._tap.end()
        sync_bag(self.path)
        self.closed = True
        for rec in self._records.values():
            _RECORDS.give_back(rec)
        self._records.clear()

    def kept(self) -> RunBag:
        """The closed bag as :func:`read_run_bag` reads it, limited to the kept signals, from memory:
        its configuration and status, the kept signals with their topics' stamps (the samples the
        bag keeps: a block the disk did not take is not among them) and the FxLMS weights."""
        if not self.closed:
            raise RuntimeError(f"{self.path}: close the bag before asking what it keeps")
        records = json.loads(self._texts[CONFIG_TOPIC]), json.loads(self._texts[STATUS_TOPIC])
        return kept_bag(self.path, *records, self.topics, self._keep,
                        self._kept, self._kept_weights)


def kept_bag(path: Path, config: dict, status: dict, topics, keep, kept: list, kept_weights: list) -> RunBag:
    """A :class:`RunBag` of the configuration and status records and the kept signals from their
    blocks (the RunBag holds the records themselves, not copies): ``kept`` holds ``(stamps_ns,
    {signal: samples})`` per block, ``kept_weights`` ``(stamps_ns, weights)`` per snapshot block
    (what a writer, or a recorder that writes nothing, kept of a run)."""
    bag = RunBag(path, config, status)
    for t in topics:
        names = [s for s in t.signals if s in keep]
        if not names:
            continue
        bag.stamps_ns[t.name] = np.concatenate([np.zeros(0, dtype=np.int64)] + [st for st, _ in kept])
        for s in names:
            bag.signals[s] = np.concatenate([np.zeros(0)] + [v[s] for _, v in kept])
    if kept_weights:
        bag.set_weights(np.concatenate([st for st, _ in kept_weights]), np.concatenate([w for _, w in kept_weights]))
    return bag


def disk_full_reason(exc: DiskFull, t_s: float) -> str:
    """A run's failure when the disk filled under the block that ends at ``t_s`` [s] (every
    recorder says it in these words: ``failed: disk full at t=...``)."""
    return f"disk full at t={t_s:.6f} s: {exc.strerror}"


def sync_bag(path: Path) -> float:
    """fsync a closed bag: each of its files, its folder (their names) and the folder above (the bag's
    own name), so a run reported as finished survives a power cut.  Once per bag, at its close: the
    blocks before are written without a sync.  Returns the seconds it took [s] (also counted in
    :data:`SYNCS`)."""
    t0 = time.perf_counter()
    for f in sorted(path.iterdir()):
        if f.is_file():
            fsync_path(f)
    fsync_path(path, directory=True)
    fsync_path(path.parent, directory=True)
    took = time.perf_counter() - t0
    SYNCS["bags"] += 1
    SYNCS["s"] += took
    return took


def fsync_path(path: Path, directory: bool = False) -> None:
    """fsync a file's contents, or a folder's entries (``directory``: the names made or renamed in it)."""
    fd = os.open(path, os.O_RDONLY | (getattr(os, "O_DIRECTORY", 0) if directory else 0))
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
