"""Run bags: rosbag2 directories with MCAP storage, written and read with rosbags.

A run bag holds every sample of every sample topic (:mod:`hdd_common.topics`),
the run's full configuration as a ``std_msgs/String`` JSON message at t = 0
and in ``metadata.yaml``'s ``custom_data``, and a status record at the end
saying how the run ended: the human ``status`` string and the same as data,
``run_status`` (:class:`RunStatus`).  Reading decodes each topic in bulk into
numpy arrays (:mod:`hdd_common.cdr`).
"""
from __future__ import annotations

import functools
import io
import json
import os
import re
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from rosbags.rosbag2 import Reader, Writer
from rosbags.rosbag2.enums import StoragePlugin
from rosbags.typesys import Stores, get_typestore

from hdd_bench.bags.mcap_bulk import CHUNK_COMPRESSIONS, BlockRecords, bulk_storage_class, channel_records, compress_chunks
from hdd_bench.core import BASE_NODES
from hdd_bench.bags.uncached import UncachedFile

from hdd_common.cdr import CdrLayoutError
from hdd_common.topics import (COMMAND_TYPE, CONFIG_TOPIC, STATUS_TOPIC, TOPIC_BY_NAME, WEIGHTS_TOPIC, WEIGHTS_TYPE,
                               Topic, command_topic)

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
STRING = "std_msgs/msg/String"
BAG_FORMAT = "hdd_bench.run/2"
# /1: the same, except that a bag written before controllers were declared has no
# controller_declarations in its configuration (its controllers are the registered built-ins)
OLD_BAG_FORMAT = "hdd_bench.run/1"
READ_FORMATS = (BAG_FORMAT, OLD_BAG_FORMAT)
# the close-time fsyncs this process made: bags synced and seconds spent (hdd-bench benchmark shows them)
SYNCS = {"bags": 0, "s": 0.0}


class DiskFull(OSError):
    """The disk filled while a bag was written: the bag keeps every whole block before it."""


class BagError(RuntimeError):
    """A bag that cannot be read as a bench run; the message says what is wrong."""


# what ended a run that is not ok: RunStatus.cause
CAUSES = {
    "controller": "a controller raised, or its command was not a finite number (node: the controller)",
    "diverged": "the PES ran away (bench.pes_limit_m), or a controller's own state did (node: that controller)",
    "dac_saturation": "the DAC clipped and bench.dac_saturation is fail",
    "node_stopped": "a node's process ended (node: that node)",
    "stalled": "no new sample for bench.stall_timeout_s (node: the node(s) the lockstep waits on)",
    "graph": "the node graph could not do what the run needs (a service unanswered, a parameter or a QoS "
             "refused, a sample out of order)",
    "disk_full": "the disk filled",
    "interrupted": "Ctrl-C or SIGTERM",
    "unfinished": "the bench stopped while writing the bag (recovered, or not finalized)",
    "worker_died": "the Dask worker running it died (a population)",
    "unreadable": "the bag could not be read (summary.json only)",
    "other": "anything else; the reason says what",
}
_TIME = r"t=(?P<t>[-+0-9.eE]+) s"
_CAUSE_PREFIXES = (("diverged", "diverged"), ("disk full", "disk_full"), ("interrupted", "interrupted"),
                   ("DAC saturated", "dac_saturation"), ("the bench stopped while writing", "unfinished"),
                   ("bag not finalized", "unfinished"), ("unreadable bag", "unreadable"),
                   ("topics not connected", "graph"))


@dataclass(frozen=True)
class RunStatus:
    """How a run ended, as data: the run's ``status`` string in fields.

    Attributes
    ----------
    state : {'ok', 'failed', 'not_run'}
        ``not_run``: the run could not start (its training run failed, the campaign stopped).
    reason : str
        What failed, in the status string's words ('' when ok): for a controller's fault its
        reason alone (``raised ValueError: ...``), without the name and the time.
    node : str or None
        The controller or node that failed, when known (several stalled ones: ``"servo, iir_ff"``).
    t_s : float or None
        Simulated time of the sample that failed the run [s], when known.
    cause : str or None
        One of :data:`CAUSES` (None when ok or not run).
    restarts : dict
        ``{node: why}`` of the nodes started afresh before the run (the record's ``node_restarts``).
    dac_saturated_samples : int
        Samples whose command lay beyond the DAC's range.
    """

    state: str
    reason: str = ""
    node: str | None = None
    t_s: float | None = None
    cause: str | None = None
    restarts: dict = field(default_factory=dict, hash=False)
    dac_saturated_samples: int = 0

    @property
    def ok(self) -> bool:
        return self.state == "ok"

    def to_json(self) -> dict:
        return {"state": self.state, "reason": self.reason, "node": self.node, "t_s": self.t_s, "cause": self.cause,
                "restarts": dict(self.restarts), "dac_saturated_samples": self.dac_saturated_samples}

    @classmethod
    def from_json(cls, data: dict) -> "RunStatus":
        return cls(str(data["state"]), str(data.get("reason", "")), data.get("node"), data.get("t_s"),
                   data.get("cause"), dict(data.get("restarts") or {}), int(data.get("dac_saturated_samples") or 0))

    @classmethod
    def of_record(cls, record: dict, controllers=()) -> "RunStatus":
        """The status record's ``run_status``, or, in a record written before it had one, the same
        derived from its ``status`` string (``controllers``: the run's, which the string names)."""
        if isinstance(record.get("run_status"), dict):
            return cls.from_json(record["run_status"])
        state, reason, node, t_s, cause = parse_status(str(record.get("status", "?")), controllers)
        return cls(state, reason, node, t_s, cause, dict(record.get("node_restarts") or {}),
                   int(record.get("dac_saturated_samples") or 0))


def with_run_status(record: dict, controllers=()) -> dict:
    """A status record with its ``run_status`` (derived from the rest when it has none)."""
    return {**record, "run_status": RunStatus.of_record(record, controllers).to_json()}


def parse_status(text: str, controllers=()) -> tuple[str, str, str | None, float | None, str | None]:
    """``(state, reason, node, t_s, cause)`` of a run's status string (:class:`RunStatus`'s fields).

    The strings have these forms: ``ok``; ``failed: not run: <why>``; ``failed: <node>: <reason>
    (t=<t> s)`` (a node's fault; a controller's own when ``<node>`` is one of ``controllers``);
    ``failed: <node>: <reason>`` (the graph); ``failed: <nodes> stopped|stalled at t=<t> s ...``;
    and ``failed: <what> ... at t=<t> s ...`` (diverged, disk full, interrupted, ...).
    """
    if text == "ok":
        return "ok", "", None, None, None
    if not text.startswith("failed: "):
        return "failed", text, None, _first_time(text), "other"
    body = text[len("failed: "):]
    if body.startswith("not run: "):
        return "not_run", body[len("not run: "):], None, None, None
    named = re.match(r"(?P<node>\w+): (?P<rest>.*)\Z", body, re.S)
    node = None
    if named and named["node"] in (*controllers, *BASE_NODES):
        node, body = named["node"], named["rest"]
    tail = re.search(r" \(" + _TIME + r"\)\Z", body)
    t_s = float(tail["t"]) if tail else _first_time(body)
    reason = body[:tail.start()] if tail else body
    return "failed", reason, node or _acting_node(reason), t_s, _cause(reason, node, controllers, tail is not None)


def _first_time(text: str) -> float | None:
    m = re.search(r"\b" + _TIME, text)
    return float(m["t"]) if m else None


def _acting_node(reason: str) -> str | None:
    """The nodes a ``<nodes> stopped|stalled at t=`` reason names (None for 'a node')."""
    m = re.match(r"(?P<who>[\w, ]+?) (stopped|stalled) at t=", reason)
    return m["who"] if m and m["who"] != "a node" else None


def _cause(reason: str, node: str | None, controllers, at_sample: bool) -> str:
    for prefix, cause in _CAUSE_PREFIXES:
        if reason.startswith(prefix):
            return cause
    acting = re.match(r"[\w, ]+? (stopped|stalled) at t=", reason)
    if acting:
        return "node_stopped" if acting[1] == "stopped" else "stalled"
    if re.match(r"worker .* died", reason):
        return "worker_died"
    if re.match(r"/[\w/]+: ", reason):
        return "graph"            # a topic's sample out of order, named by the node or the recorder
    if node is not None:
        return "controller" if at_sample and node in controllers else "graph"
    return "other"


def _string_msg(text: str) -> bytes:
    msg = TYPESTORE.types[STRING](data=text)
    return bytes(TYPESTORE.serialize_cdr(msg, STRING))


def weights_msg(stamp_ns: int, weights, frame_id: str = "fxlms_ff") -> bytes:
    """CDR of a snapshot message (sensor_msgs/JointState, names w0..wL, positions the array; the
    frame_id is the controller's name)."""
    T = TYPESTORE.types
    w = np.asarray(weights, dtype=np.float64)
    stamp = T["builtin_interfaces/msg/Time"](sec=int(stamp_ns // 1_000_000_000), nanosec=int(stamp_ns % 1_000_000_000))
    msg = T[WEIGHTS_TYPE](header=T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame_id),
                          name=[f"w{i}" for i in range(w.size)], position=w,
                          velocity=np.zeros(0), effort=np.zeros(0))
    return bytes(TYPESTORE.serialize_cdr(msg, WEIGHTS_TYPE))


class WeightsLayout:
    """The CDR of weights messages of ``taps`` weights, as a template: every snapshot of a run has
    the same names and so the same bytes but for its stamp and its positions."""

    def __init__(self, taps: int, frame_id: str = "fxlms_ff"):
        probe = np.arange(1.0, taps + 1.0)
        self.template = np.frombuffer(weights_msg(0, probe, frame_id), dtype=np.uint8).copy()
        self.positions = self.template.tobytes().find(probe.astype("<f8").tobytes())
        if self.positions < 0:
            raise AssertionError("weights message: positions not found in its CDR")
        self.taps = taps

    def encode(self, stamps_ns: np.ndarray, weights: np.ndarray) -> np.ndarray:
        """``(n,)`` stamps and ``(n, taps)`` weights -> ``(n, size)`` uint8 CDR."""
        n = stamps_ns.size
        out = np.tile(self.template, (n, 1))
        sec, nanosec = np.divmod(np.asarray(stamps_ns, dtype=np.int64), 1_000_000_000)
        out[:, 4:8] = sec.astype("<i4").view(np.uint8).reshape(n, 4)
        out[:, 8:12] = nanosec.astype("<u4").view(np.uint8).reshape(n, 4)
        p = self.positions
        out[:, p:p + 8 * self.taps] = np.ascontiguousarray(weights, dtype="<f8").view(np.uint8).reshape(n, -1)
        return out

    def decode(self, payloads: np.ndarray) -> np.ndarray | None:
        """``(n, size)`` uint8 CDR -> ``(n, taps)`` weights, or None unless every message is this
        template but for its stamp and its positions (then it is decoded message by message)."""
        p, size = self.positions, self.template.size
        if payloads.ndim != 2 or payloads.shape[1] != size:
            return None
        fixed = np.ones(size, dtype=bool)
        fixed[4:12] = fixed[p:p + 8 * self.taps] = False
        if not np.array_equal(payloads[:, fixed], np.broadcast_to(self.template[fixed], (len(payloads), fixed.sum()))):
            return None
        return np.ascontiguousarray(payloads[:, p:p + 8 * self.taps]).view("<f8").astype(np.float64, copy=False)


@functools.lru_cache(maxsize=8)
def _weights_layout(taps: int, frame_id: str) -> WeightsLayout:
    """The template of a controller's snapshots, made once per process (the writer's and the reader's)."""
    return WeightsLayout(taps, frame_id)


def decode_weights(payloads) -> np.ndarray:
    """Weights snapshots (``(n, size)`` uint8 CDR, or a list of each message's bytes) as an
    ``(n, taps)`` array: in one numpy step when they share the first one's layout (a bench bag's
    do: names, frame and taps are the run's), else one message at a time."""
    first = TYPESTORE.deserialize_cdr(bytes(payloads[0]), WEIGHTS_TYPE)
    if isinstance(payloads, np.ndarray) and first.velocity.size == 0 and first.effort.size == 0:
        got = _weights_layout(len(first.position), first.header.frame_id).decode(payloads)
        if got is not None:
            return got
    return np.array([TYPESTORE.deserialize_cdr(bytes(d), WEIGHTS_TYPE).position for d in payloads], dtype=float)


class _BulkWriter(Writer):
    """rosbags' writer whose MCAP storage also takes whole blocks (:mod:`hdd_bench.bags.mcap_bulk`),
    whose connections' message definitions are generated once per type in a process, and whose
    metadata (metadata.yaml, the MCAP's metadata record) is emitted by
    :mod:`hdd_bench.bags.rosbag2_metadata`: rosbags' own emission is ruamel's representer, 5 ms per bag.

    Each connection's QoS is still ruamel's YAML, which runs on libyaml when ``ruamel.yaml.clib``
    is installed (it is pinned), as does the reading: ruamel's pure-Python emitter and parser walk
    the run's 15 kB JSON configuration character by character, 40-80 ms per bag."""

    STORAGE_PLUGINS = {**Writer.STORAGE_PLUGINS, StoragePlugin.MCAP: bulk_storage_class()}

    def write_channel_block(self, conn, stamps_ns: np.ndarray, payloads: np.ndarray) -> None:
        """Messages of one connection, all of one size (``(n, size)`` uint8 CDR at ``stamps_ns``),
        as one chunk, counted for metadata.yaml."""
        records, offsets = channel_records(conn.id, stamps_ns, payloads)
        self.storage.write_block(stamps_ns, records, offsets)
        # rosbags (pinned 0.11.9) has no public way to count messages written around its writer;
        # metadata.yaml takes them from this private table (tests/test_bag.py checks the seam)
        self.counts[conn.id] += stamps_ns.size

    def add_connection(self, topic: str, msgtype: str, **kwargs):
        if "msgdef" not in kwargs and "rihs01" not in kwargs:
            kwargs.pop("typestore", None)
            kwargs["msgdef"], kwargs["rihs01"] = _definition(msgtype)
        return super().add_connection(topic, msgtype, **kwargs)

    def close(self) -> None:
        """rosbags' ``Writer.close`` for the uncompressed bags the bench writes (a compressed one
        is rosbags' own): the storage closed with the metadata as its record, then metadata.yaml."""
        from rosbags.rosbag2.enums import CompressionMode

        from hdd_bench.bags.rosbag2_metadata import bag_metadata, yaml_text
        if self.compression_mode != CompressionMode.NONE:
            return super().close()
        info = bag_metadata(self, self.storage.path.name)
        self.storage.close(self.version, yaml_text(info).strip())
        self.storage = None
        tmp = self.metapath.with_suffix(".yaml.tmp")
        tmp.write_text(yaml_text({"rosbag2_bagfile_information": info}), "utf8")
        tmp.replace(self.metapath)


@functools.lru_cache(maxsize=None)
def _definition(msgtype: str) -> tuple[str, str]:
    """A message type's definition (ROS 2 ``.msg`` form) and RIHS01 hash, as rosbags' writer
    generates them for every connection it adds."""
    msgdef, _ = TYPESTORE.generate_msgdef(msgtype, ros_version=2)
    return msgdef, TYPESTORE.hash_rihs01(msgtype)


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
    """

    def __init__(self, path: Path, topics: list[Topic], config: dict, weights: list[str] = (),
                 keep: frozenset[str] | set[str] = frozenset(), compression: str = "none"):
        if compression != "none" and compression not in CHUNK_COMPRESSIONS:
            raise BagError(f"bag compression {compression!r}; use none or one of {', '.join(CHUNK_COMPRESSIONS)}")
        self.path = Path(path)
        if self.path.exists():
            raise BagError(f"{self.path} exists already; choose another --out or remove it")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.topics = topics
        self._writer = _BulkWriter(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        self._writer.open()
        self._writer.storage.block_compression = "" if compression == "none" else compression
        self._conn = {t.name: self._writer.add_connection(t.name, t.msgtype, typestore=TYPESTORE) for t in topics}
        self._conn[CONFIG_TOPIC] = self._writer.add_connection(CONFIG_TOPIC, STRING, typestore=TYPESTORE)
        self._conn[STATUS_TOPIC] = self._writer.add_connection(STATUS_TOPIC, STRING, typestore=TYPESTORE)
        for w in weights:       # /<controller>/weights of each controller that records snapshots
            self._conn[w] = self._writer.add_connection(w, WEIGHTS_TYPE, typestore=TYPESTORE)
        text = json.dumps({"format": BAG_FORMAT, **config}, sort_keys=True)
        self._writer.set_custom_data("hdd_bench.config", text)
        self._writer.write(self._conn[CONFIG_TOPIC], 0, _string_msg(text))
        self._texts = {CONFIG_TOPIC: text}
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
        storage = self._writer.storage
        compressed = compress_chunks(storage.block_compression, [r for r, _ in parts]) \
            if storage.block_compression else [None] * len(parts)

        def write() -> None:
            for i, ((records, offsets), packed) in enumerate(zip(parts, compressed)):
                # flushed once, after the block's last chunk, so the file ends at a whole block; a
                # writer killed mid-block leaves whole chunks of some topics, and recovery keeps
                # the samples every topic has (recover_run_bag)
                storage.write_block(stamps_ns, records, offsets, flush=i == len(parts) - 1, compressed=packed)
        self._guarded(write)
        if self._keep:
            self._kept.append((stamps_ns.copy(), {s: np.array(v[:stamps_ns.size], dtype=float)
                                                  for s, v in signals.items() if s in self._keep}))
        # counted in rosbags' private table, as _BulkWriter.write_channel_block does
        for t in self.topics:
            self._writer.counts[self._conn[t.name].id] += stamps_ns.size
        self.samples += stamps_ns.size
        if stamps_ns.size:
            self.last_stamp_ns = int(stamps_ns[-1])

    def write_weights_block(self, topic: str, stamps_ns: np.ndarray, weights: np.ndarray) -> None:
        """Snapshots ``weights[i]`` at ``stamps_ns[i]`` on ``topic`` as one chunk (the direct mode's, per block)."""
        if not len(stamps_ns):
            return
        stamps_ns = np.asarray(stamps_ns, dtype=np.int64)
        layout = _weights_layout(weights.shape[1], topic.strip("/").split("/")[0])
        payloads = layout.encode(stamps_ns, weights)
        # counted inside the guard: a block the disk did not take is taken back with its counts
        self._guarded(lambda: self._writer.write_channel_block(self._conn[topic], stamps_ns, payloads),
                      new_block=False)
        if self._keep and topic == WEIGHTS_TOPIC:
            self._kept_weights.append((stamps_ns.copy(), np.array(weights, dtype=float)))

    def write_weights(self, topic: str, stamp_ns: int, data: bytes | np.ndarray) -> None:
        """One snapshot on ``topic``: the CDR a node sent, or the array itself."""
        if not isinstance(data, (bytes, bytearray, memoryview)):
            data = weights_msg(stamp_ns, data, topic.strip("/").split("/")[0])
        self._writer.write(self._conn[topic], int(stamp_ns), bytes(data))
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
        storage = self._writer.storage
        mark = self._unsettled or (storage.bio.tell(), dict(storage.channel_stats), len(storage.chunks),
                                   (storage.message_start_time, storage.message_end_time),
                                   dict(self._writer.counts), self.samples, self.last_stamp_ns,
                                   len(self._kept), len(self._kept_weights))
        self._unsettled = None
        try:
            write()
        except OSError as exc:
            self._take_back(mark, exc)
        if isinstance(storage.bio, UncachedFile):
            self._unsettled = mark

    def settle(self) -> None:
        """Wait until every block written so far is in the file; if the disk filled under the last
        one, take it back and raise :class:`DiskFull` (:attr:`samples` is then what the bag keeps)."""
        mark, self._unsettled = self._unsettled, None
        if mark is None:
            return
        try:
            self._writer.storage.bio.drain()
        except OSError as exc:
            self._take_back(mark, exc)

    def _take_back(self, mark: tuple, exc: OSError) -> None:
        import errno

        from hdd_bench.bags.outputs import release_reserve
        if exc.errno not in (errno.ENOSPC, errno.EDQUOT, errno.EFBIG):
            raise exc
        release_reserve(self.path.parent)
        storage = self._writer.storage
        start, stats, chunks, times, counts, self.samples, self.last_stamp_ns, kept, kept_weights = mark
        del self._kept[kept:], self._kept_weights[kept_weights:]
        if not isinstance(storage.bio, UncachedFile):     # its seek drops what did not fit
            storage.bio.flush()
        storage.bio.seek(start)
        storage.bio.truncate()
        storage.channel_stats.clear()
        storage.channel_stats.update(stats)
        del storage.chunks[chunks:]
        storage.message_start_time, storage.message_end_time = times
        self._writer.counts.clear()
        self._writer.counts.update(counts)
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
        self._writer.write(self._conn[STATUS_TOPIC], self.last_stamp_ns, _string_msg(text))
        self._writer.close()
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
        bag = RunBag(self.path, json.loads(self._texts[CONFIG_TOPIC]), json.loads(self._texts[STATUS_TOPIC]))
        for t in self.topics:
            names = [s for s in t.signals if s in self._keep]
            if not names:
                continue
            bag.stamps_ns[t.name] = np.concatenate([np.zeros(0, dtype=np.int64)] + [st for st, _ in self._kept])
            for s in names:
                bag.signals[s] = np.concatenate([np.zeros(0)] + [v[s] for _, v in self._kept])
        if self._kept_weights:
            bag.set_weights(np.concatenate([st for st, _ in self._kept_weights]),
                            np.concatenate([w for _, w in self._kept_weights]))
        return bag


@dataclass
class RunBag:
    """A run bag read back: configuration, status and every signal as arrays."""

    path: Path
    config: dict
    status: dict
    stamps_ns: dict[str, np.ndarray] = field(default_factory=dict)   # per topic
    signals: dict[str, np.ndarray] = field(default_factory=dict)
    weights_stamps_ns: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    weights: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))   # snapshot x tap [V/(rad/s^2)]

    @property
    def ts(self) -> float:
        return self.config["params"]["bench"]["sample_time_s"]

    @property
    def run_status(self) -> RunStatus:
        """How the run ended, as data (derived from the status string in a bag written before the
        record held it)."""
        return RunStatus.of_record(self.status, self.config.get("controllers", ()))

    def set_weights(self, stamps_ns, weights: np.ndarray) -> None:
        """The FxLMS snapshots ``weights[i]`` taken at ``stamps_ns[i]``, put in time order (a graph
        run's arrive as the controller sends them, interleaved with the blocks' chunks)."""
        stamps_ns = np.asarray(stamps_ns, dtype=np.int64)
        order = np.argsort(stamps_ns, kind="stable")
        self.weights_stamps_ns, self.weights = stamps_ns[order], np.asarray(weights)[order]

    def signal(self, name: str) -> np.ndarray:
        if name not in self.signals:
            raise BagError(f"{self.path}: no signal {name!r}; the bag has {sorted(self.signals)}")
        return self.signals[name]


def read_run_bag(path: Path | str, topics: set[str] | None = None) -> RunBag:
    """Read a bench run bag; raise :class:`BagError` with a plain reason otherwise.

    ``topics`` limits the reading to those topics (besides configuration and status): the
    MCAP index lets the reader skip the rest, e.g. the weights of a 20 s run in a tenth of
    the time.
    """
    path = Path(path)
    if not path.exists():
        raise BagError(f"{path}: no such bag")
    if path.is_file():
        raise BagError(f"{path}: a rosbag2 bag is a directory with metadata.yaml and the .mcap; give the directory")
    if not (path / "metadata.yaml").exists():
        if unfinished_mcap(path) is not None:
            raise BagError(f"{path}: not finalized (no metadata.yaml: the writer stopped before closing it); "
                           f"`hdd-bench recover {path}` rebuilds it from the MCAP's complete chunks")
        raise BagError(f"{path}: no metadata.yaml, so not a rosbag2 bag")
    try:
        with Reader(path) as reader:
            conns = {c.topic: c for c in reader.connections}
            if CONFIG_TOPIC not in conns:
                raise BagError(f"{path}: no {CONFIG_TOPIC} topic, so not a bag the bench wrote")
            expected = {**{n: t.msgtype for n, t in TOPIC_BY_NAME.items()}, CONFIG_TOPIC: STRING,
                        STATUS_TOPIC: STRING, WEIGHTS_TOPIC: WEIGHTS_TYPE,
                        **{n: COMMAND_TYPE for n in conns if n.endswith("/command")}}
            for name, conn in conns.items():
                if name in expected and conn.msgtype != expected[name]:
                    raise BagError(f"{path}: topic {name} has type {conn.msgtype}, expected {expected[name]}")
            wanted = None if topics is None else {t for t in conns if t in topics or t in (CONFIG_TOPIC, STATUS_TOPIC)}
            raw, stamps, columns = _messages(path, reader, conns, wanted)
    except BagError:
        raise
    except Exception as exc:  # rosbags raises several types for broken files
        raise BagError(f"{path}: cannot be read as rosbag2/MCAP ({type(exc).__name__}: {exc})") from None

    def text(topic: str) -> str:
        msg = TYPESTORE.deserialize_cdr(bytes(raw[topic][0]), STRING)
        return msg.data

    try:
        config = json.loads(text(CONFIG_TOPIC))
    except Exception:
        raise BagError(f"{path}: {CONFIG_TOPIC} does not hold the bench's JSON configuration") from None
    if config.get("format") not in READ_FORMATS:
        raise BagError(f"{path}: configuration format {config.get('format')!r}, expected one of "
                       f"{', '.join(repr(f) for f in READ_FORMATS)}")
    status = json.loads(text(STATUS_TOPIC)) if len(raw.get(STATUS_TOPIC, ())) else {
        "status": "failed: bag not finalized (no status record; the bench stopped while writing)"}
    bag = RunBag(path, config, status)
    for name, topic in bag_topics(config).items():
        if name not in conns or (topics is not None and name not in topics):
            continue
        if name in columns:            # decoded chunk by chunk as the file was read
            bag.stamps_ns[name], values = columns[name].result()
            for sig, (fld, _) in topic.signals.items():
                bag.signals[sig] = values[topic.layout.fields.index(fld)]
            continue
        try:
            data = raw[name]
            st, values = topic.layout.decode(data)
        except CdrLayoutError as exc:
            raise BagError(f"{path}: topic {name}: {exc}") from None
        bag.stamps_ns[name] = st
        for sig, (fld, _) in topic.signals.items():
            bag.signals[sig] = values[:, topic.layout.fields.index(fld)]
    if len(raw.get(WEIGHTS_TOPIC, ())):
        try:
            bag.weights = decode_weights(raw[WEIGHTS_TOPIC])
        except Exception as exc:
            raise BagError(f"{path}: topic {WEIGHTS_TOPIC}: not {WEIGHTS_TYPE} weights ({exc})") from None
        bag.set_weights(stamps[WEIGHTS_TOPIC], bag.weights)
    missing = [t for t in config.get("topics", []) if t not in conns and t != WEIGHTS_TOPIC]
    if missing:
        raise BagError(f"{path}: topics {missing} listed in the configuration are missing from the bag")
    return bag


def bag_topics(config: dict) -> dict[str, Topic]:
    """The sample topics a bag can hold: the fixed table and the command topic of each controller its
    configuration declares (so a bag stays readable where the plugin that wrote it is not installed)."""
    out = dict(TOPIC_BY_NAME)
    declared = config.get("controller_declarations")
    if declared is None and config.get("format") == OLD_BAG_FORMAT:   # the registered built-ins
        from hdd_common.registry import registered
        declared = {n: {"command": s.command} for n, s in registered().items() if n in config.get("controllers", [])}
    for name, d in (declared or {}).items():
        t = command_topic(name, d["command"])
        out[t.name] = t
    return out


def final_weights(path: Path | str) -> np.ndarray:
    """The FxLMS weights at the end of a finished, ok run (what a frozen run loads)."""
    bag = read_run_bag(path, topics={WEIGHTS_TOPIC})
    if bag.status.get("status") != "ok":
        raise BagError(f"{path}: run ended '{bag.status.get('status')}'; its weights are not a trained result")
    if bag.weights.size == 0:
        raise BagError(f"{path}: no {WEIGHTS_TOPIC} in this bag (its controller set has no fxlms_ff)")
    last = int(bag.status.get("samples", 0)) - 1
    if int(bag.weights_stamps_ns[-1]) != last * int(round(bag.ts * 1e9)):
        raise BagError(f"{path}: the last weights snapshot is not at the run's last sample")
    return bag.weights[-1].copy()


class _Columns:
    """One fixed-layout sample topic read chunk by chunk: its stamps and the message fields that
    carry its signals, into arrays sized once for the count the bag declares (grown should it
    hold more), so a bag's topic costs the memory of its signals, not of its messages.

    Every sample topic of a bench bag has the same stamps: with ``same_stamps_as`` the stamps
    are checked, chunk by chunk, against that topic's and not stored again (an array of 8 bytes
    a sample, 10 MB a topic for a minute at 20 kHz) until the first that differs.
    """

    def __init__(self, layout, fields: list[int], expected: int, same_stamps_as: _Columns | None = None):
        self.layout, self.n = layout, 0
        self.owner = same_stamps_as if same_stamps_as is not None and same_stamps_as.owner is None else None
        self.stamps = np.empty(0 if self.owner else expected, dtype=np.int64)   # [ns]
        self.values = {f: np.empty(expected) for f in sorted(set(fields))}     # field index -> SI values

    def add(self, payloads) -> None:
        """One chunk's messages (``(n, size)`` uint8 or a list of bytes); raises CdrLayoutError."""
        st, values = self.layout.decode(payloads)
        m = st.size
        n, capacity = self.n, next(iter(self.values.values())).size if self.values else self.stamps.size
        if n + m > capacity:
            capacity = max(n + m, 2 * capacity)
            self.values = {f: np.resize(v, capacity) for f, v in self.values.items()}
            if self.owner is None:
                self.stamps = np.resize(self.stamps, capacity)
        o = self.owner
        if o is not None and not (o.n >= n + m and np.array_equal(o.stamps[n:n + m], st)):
            self.stamps = np.empty(capacity, dtype=np.int64)        # stamps of its own from here on
            self.stamps[:n] = o.stamps[:n]
            self.owner = None
        if self.owner is None:
            if self.stamps.size < capacity:
                self.stamps = np.resize(self.stamps, capacity)
            self.stamps[n:n + m] = st
        for f, v in self.values.items():
            v[n:n + m] = values[:, f]
        self.n = n + m

    def result(self) -> tuple[np.ndarray, dict[int, np.ndarray]]:
        """Stamps [ns] and values by field index, of the messages read."""
        stamps = (self.owner.stamps if self.owner is not None else self.stamps)[:self.n]
        return stamps, {f: v[:self.n] for f, v in self.values.items()}


def _config_of(payloads) -> dict | None:
    """The bench's configuration from the first /bench/run_config message, or None."""
    try:
        config = json.loads(TYPESTORE.deserialize_cdr(bytes(payloads[0]), STRING).data)
    except Exception:
        return None             # read_run_bag says what is wrong with it
    return config if isinstance(config, dict) and config.get("format") in READ_FORMATS else None


def _messages(path: Path, reader, conns: dict, wanted: set[str] | None) -> tuple[dict, dict, dict]:
    """Read the bag's MCAP in one pass, chunk by chunk (:func:`hdd_bench.bags.mcap_bulk.stream_mcap`):
    the sample topics of the bag's configuration decoded into their signals as each chunk
    comes (``columns``: topic -> :class:`_Columns`), every other topic's payloads and log times
    kept whole (``raw``, ``stamps``).  When the file is something the bulk reader does not
    walk, every topic comes back raw, read one message at a time through rosbags.

    The configuration is the first message a bench bag holds, so the sample topics are known
    before their first chunk; chunks that come before it (not in a bag the bench wrote) are
    kept raw and decoded once it is known.
    """
    from hdd_bench.bags.mcap_bulk import MESSAGE_HEADER, McapFormatError, stream_mcap
    files = sorted(path.glob("*.mcap"))
    if len(files) == 1:
        try:
            size = files[0].stat().st_size
            raw: dict[str, list] = {t: [] for t in conns}
            stamps: dict[str, list] = {t: [] for t in conns}
            columns: dict[str, _Columns] = {}
            config = None
            for part in stream_mcap(files[0], wanted):
                name = part.topic
                if config is None and name == CONFIG_TOPIC:
                    config = _config_of(part.payloads)
                    if config is not None:
                        for t, topic in bag_topics(config).items():
                            if t in conns and (wanted is None or t in wanted) and t not in (CONFIG_TOPIC, STATUS_TOPIC):
                                # no more messages than the file can hold, whatever metadata.yaml says
                                most = size // (MESSAGE_HEADER + topic.layout.size)
                                fields = [topic.layout.fields.index(f) for f, _ in topic.signals.values()]
                                columns[t] = _Columns(topic.layout, fields, min(int(conns[t].msgcount), most),
                                                      same_stamps_as=next(iter(columns.values()), None))
                        for t in columns:       # what came before the configuration
                            for payloads in raw[t]:
                                _add(path, columns[t], t, payloads)
                            raw[t], stamps[t] = [], []
                if name in columns:
                    _add(path, columns[name], name, part.payloads)
                elif name in raw:
                    raw[name].append(part.payloads)
                    stamps[name].append(part.log_times)
            for t in conns:
                parts = raw[t]
                if parts and all(isinstance(p, np.ndarray) for p in parts) and len({p.shape[1] for p in parts}) == 1:
                    raw[t] = np.concatenate(parts)
                else:
                    raw[t] = [bytes(m) for p in parts for m in p]
                stamps[t] = np.concatenate(stamps[t]).astype(np.int64) if stamps[t] else np.zeros(0, np.int64)
            return raw, stamps, columns
        except McapFormatError:
            pass
    raw = {t: [] for t in conns}
    stamps = {t: [] for t in conns}
    for conn, stamp, data in reader.messages(connections=None if wanted is None else
                                             [c for t, c in conns.items() if t in wanted]):
        raw[conn.topic].append(data)
        stamps[conn.topic].append(stamp)
    return raw, stamps, {}


def _add(path: Path, cols: _Columns, topic: str, payloads) -> None:
    try:
        cols.add(payloads)
    except CdrLayoutError as exc:
        raise BagError(f"{path}: topic {topic}: {exc}") from None


def bag_megabytes(bag: Path | str) -> float:
    """The size of what a run has written so far [MB]: its MCAP file(s)."""
    try:
        return sum(f.stat().st_size for f in Path(bag).glob("*.mcap")) / 1e6
    except OSError:
        return 0.0


def disk_full_reason(exc: DiskFull, t_s: float) -> str:
    """A run's failure when the disk filled under the block that ends at ``t_s`` [s] (every
    recorder says it in these words: ``failed: disk full at t=...``)."""
    return f"disk full at t={t_s:.6f} s: {exc.strerror}"


def unfinished_mcap(path: Path) -> Path | None:
    """The MCAP file of a bag directory that has no metadata.yaml (a writer that was killed)."""
    files = sorted(Path(path).glob("*.mcap")) if Path(path).is_dir() else []
    return files[0] if files and not (Path(path) / "metadata.yaml").exists() else None


class _Prefix(io.RawIOBase):
    """The first ``end`` bytes of the binary file ``fh``, read from where it is."""

    def __init__(self, fh, end: int):
        self.fh, self.left = fh, end

    def readable(self) -> bool:
        return True

    def readinto(self, b) -> int:
        got = self.fh.readinto(memoryview(b)[:min(len(b), self.left)])
        self.left -= got
        return got


# samples per chunk in a recovered bag: the direct mode's block (hdd_bench.run.direct.DIRECT_BLOCK)
RECOVERY_BLOCK = 10_000


def _whole_prefix(mcap: Path) -> int | None:
    """Bytes of ``mcap`` a killed writer wrote whole: up to its first hole (None: no hole, or the
    system cannot tell).

    An uncached bag's pages are written behind, in order, while each block's last partial page goes
    through an ordinary descriptor: a writer killed in between leaves a hole of pages it never
    wrote and that page after it.  Only what lies before the hole was written whole (a reader would
    take the hole's zeros for records)."""
    fd = os.open(mcap, os.O_RDONLY)
    try:
        hole = os.lseek(fd, 0, os.SEEK_HOLE)
    except (OSError, AttributeError):
        return None
    finally:
        os.close(fd)
    return hole


def _definitions(mcap: Path, end: int | None) -> tuple[dict[str, str], str | None]:
    """The MCAP's channels (topic -> message type) defined before its configuration message, and
    that message's text (None if the file holds none whole).  The bench's writers define every
    channel before they write it."""
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import StreamReader
    schemas, channels, topics = {}, {}, {}
    with open(mcap, "rb") as fh:
        data = io.BufferedReader(_Prefix(fh, end)) if end is not None else fh
        try:
            for rec in StreamReader(data, record_size_limit=1 << 30).records:
                if isinstance(rec, Schema):
                    schemas[rec.id] = rec.name
                elif isinstance(rec, Channel):
                    channels[rec.id] = rec.topic
                    topics[rec.topic] = schemas.get(rec.schema_id, "")
                elif isinstance(rec, Message) and channels.get(rec.channel_id) == CONFIG_TOPIC:
                    return topics, TYPESTORE.deserialize_cdr(rec.data, STRING).data
        except Exception:          # the cut came first
            pass
    return topics, None


def recover_run_bag(path: Path | str) -> dict:
    """Rebuild a bag whose writer was killed: every message of the MCAP's complete chunks, cut to
    whole samples (every sample topic present), re-written as a finalized bag with a status record
    saying so.  The original file stays beside it as ``<name>.mcap.unfinished``.  Returns the status.

    The samples are copied a block at a time, one chunk per topic, compressed as the run's
    ``bench.bag_compression`` asks, as the bench writes a bag.  The MCAP is read twice, chunk by
    chunk (:func:`hdd_bench.bags.mcap_bulk.stream_mcap`): the first pass counts each topic's messages,
    the second copies them; what is held is a block or two, not the bag.
    """
    from hdd_bench.bags.mcap_bulk import McapFormatError, stream_mcap
    path = Path(path)
    mcap = unfinished_mcap(path)
    if mcap is None:
        raise BagError(f"{path}: nothing to recover (it is finalized, or holds no .mcap file)")
    end = _whole_prefix(mcap)
    types, text = _definitions(mcap, end)
    if text is None:
        raise BagError(f"{path}: the MCAP holds no complete {CONFIG_TOPIC} message; nothing the bench can rebuild")
    config = json.loads(text)
    ts_ns = int(round(config["params"]["bench"]["sample_time_s"] * 1e9))
    counts: dict[str, int] = {}
    try:
        for part in stream_mcap(mcap, end=end):
            counts[part.topic] = counts.get(part.topic, 0) + len(part.log_times)
            types.setdefault(part.topic, part.schema)
    except McapFormatError as exc:
        raise BagError(f"{path}: {exc}") from None
    sample_topics = [t for t in config.get("topics", []) if t in bag_topics(config)]
    samples = min((counts.get(t, 0) for t in sample_topics), default=0)
    work = path.with_name(f".{path.name}.recovering")
    if work.exists():
        raise BagError(f"{work} exists (an earlier recovery stopped?); remove it and recover again")
    work.mkdir()
    tmp = work / path.name          # so the rebuilt MCAP keeps the bag's own name
    writer = _BulkWriter(tmp, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.open()
    compression = config["params"]["bench"].get("bag_compression", "none")
    writer.storage.block_compression = compression if compression in CHUNK_COMPRESSIONS else ""
    conns = {topic: writer.add_connection(topic, msgtype) for topic, msgtype in types.items() if topic != STATUS_TOPIC}
    status_conn = writer.add_connection(STATUS_TOPIC, STRING)
    writer.set_custom_data("hdd_bench.config", text)
    copy = _SampleCopy(writer, {t: conns[t] for t in sample_topics}, samples)
    for part in stream_mcap(mcap, end=end):
        if part.topic in copy.pending:
            copy.add(part.topic, part.log_times, part.payloads)
        elif part.topic != STATUS_TOPIC:
            # a snapshot belongs to the samples kept if it was taken before their end
            keep = part.log_times < samples * ts_ns if part.topic.endswith("/weights") else \
                np.ones(len(part.log_times), dtype=bool)
            payloads = part.payloads[keep] if isinstance(part.payloads, np.ndarray) else \
                [m for m, k in zip(part.payloads, keep) if k]
            _write_messages(writer, conns[part.topic], part.log_times[keep], payloads)
    copy.flush()
    status = {"status": f"failed: the bench stopped while writing this bag; recovered {samples} whole samples "
                        f"(t < {samples * ts_ns * 1e-9:.6f} s) from the MCAP's complete chunks",
              "samples": samples, "sim_time_s": samples * ts_ns * 1e-9, "recovered_from": mcap.name}
    status = with_run_status(status, config.get("controllers", ()))
    status_text = json.dumps(status, sort_keys=True)
    writer.set_custom_data("hdd_bench.status", status_text)
    writer.write(status_conn, max(0, (samples - 1) * ts_ns), _string_msg(status_text))
    writer.close()
    mcap.rename(tmp / f"{mcap.name}.unfinished")
    for leftover in path.iterdir():
        raise BagError(f"{path}: unexpected file {leftover.name} beside the MCAP; the recovered bag is {tmp}")
    path.rmdir()
    tmp.rename(path)
    work.rmdir()
    sync_bag(path)
    return status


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


class _SampleCopy:
    """The first ``samples`` messages of each sample topic, written in blocks of
    :data:`RECOVERY_BLOCK` as their chunks come: one chunk per topic per block."""

    def __init__(self, writer: _BulkWriter, conns: dict, samples: int):
        self.writer, self.conns, self.samples = writer, conns, samples
        self.pending = {t: [] for t in conns}      # per topic, (log times, payloads) not yet written
        self.taken = dict.fromkeys(conns, 0)       # messages taken so far, per topic
        self.written = 0                           # samples written (of every topic)

    def add(self, topic: str, times: np.ndarray, payloads) -> None:
        n = min(len(times), self.samples - self.taken[topic])
        if n > 0:
            self.pending[topic].append((times[:n], payloads[:n]))
            self.taken[topic] += n
            self._write(final=False)

    def flush(self) -> None:
        self._write(final=True)

    def _write(self, final: bool) -> None:
        while True:
            n = min(RECOVERY_BLOCK, min(self.taken.values(), default=0) - self.written)
            if n <= 0 or (n < RECOVERY_BLOCK and not final):
                return
            for topic, parts in self.pending.items():
                times, payloads = _take(parts, n)
                _write_messages(self.writer, self.conns[topic], times, payloads)
            self.written += n


def _take(parts: list, n: int) -> tuple[np.ndarray, np.ndarray | list]:
    """The first ``n`` messages of ``parts`` ``[(log times, payloads)]``, taken out of it: their log
    times and payloads as :class:`hdd_bench.bags.mcap_bulk.ChannelData` joins them."""
    from hdd_bench.bags.mcap_bulk import ChannelData
    taken, got = ChannelData("", ""), 0
    while got < n:
        t, p = parts[0]
        k = min(n - got, len(t))
        taken.parts.append((t[:k], p[:k]))
        if k == len(t):
            parts.pop(0)
        else:
            parts[0] = (t[k:], p[k:])
        got += k
    return taken.times(), taken.payload()


def _write_messages(writer: _BulkWriter, conn, times: np.ndarray, payloads) -> None:
    """Messages of one channel: one chunk when they have one size (``(n, size)`` uint8), else one
    message at a time."""
    if not len(times):
        return
    stamps = np.asarray(times, dtype=np.int64)
    if isinstance(payloads, np.ndarray):
        writer.write_channel_block(conn, stamps, payloads)
    else:
        for stamp, data in zip(stamps, payloads):
            writer.write(conn, int(stamp), bytes(data))
