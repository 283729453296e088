"""Reading a run bag back: :func:`read_run_bag` gives a :class:`RunBag` (configuration, status,
every signal as numpy arrays, decoded in bulk chunk by chunk: :mod:`hdd_common.cdr`), and
:func:`final_weights` a trained run's last FxLMS weights.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from rosbags.rosbag2 import Reader

from hdd_bench.bags.format import READ_FORMATS, STRING, TYPESTORE, BagError, bag_topics, unfinished_mcap
from hdd_bench.bags.status import RunStatus
from hdd_bench.bags.weights import decode_weights
from hdd_common.cdr import CdrLayoutError
from hdd_common.topics import COMMAND_TYPE, CONFIG_TOPIC, STATUS_TOPIC, TOPIC_BY_NAME, WEIGHTS_TOPIC, WEIGHTS_TYPE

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
    # every /<controller>/weights topic's snapshots, in time order: topic -> (stamps [ns], snapshot x weight)
    snapshots: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)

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
    MCAP index lets the reader skip the rest.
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
    for name, conn in conns.items():
        # each controller that records snapshots publishes them on /<controller>/weights
        if not (name.endswith("/weights") and conn.msgtype == WEIGHTS_TYPE and len(raw.get(name, ()))):
            continue
        try:
            snaps = decode_weights(raw[name])
        except Exception as exc:
            raise BagError(f"{path}: topic {name}: not {WEIGHTS_TYPE} weights ({exc})") from None
        order = np.argsort(stamps[name], kind="stable")     # a graph run's arrive interleaved with the chunks
        bag.snapshots[name] = (np.asarray(stamps[name], dtype=np.int64)[order], np.asarray(snaps)[order])
        if name == WEIGHTS_TOPIC:
            bag.set_weights(stamps[name], snaps)
    missing = [t for t in config.get("topics", []) if t not in conns and t != WEIGHTS_TOPIC]
    if missing:
        raise BagError(f"{path}: topics {missing} listed in the configuration are missing from the bag")
    return bag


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
