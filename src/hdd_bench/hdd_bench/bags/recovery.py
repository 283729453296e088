"""Recovering a bag whose writer was killed (:func:`recover_run_bag`): the samples of its MCAP's
complete chunks, up to the first hole a killed uncached writer left, re-written as a finalized
bag whose status record says so.
"""
from __future__ import annotations

import io
import json
import os
from pathlib import Path

import numpy as np
from rosbags.rosbag2 import StoragePlugin

from hdd_bench.bags.format import STRING, TYPESTORE, BagError, bag_topics, string_msg, unfinished_mcap
from hdd_bench.bags.mcap_bulk import CHUNK_COMPRESSIONS
from hdd_bench.bags.rosbags_compat import BulkWriter
from hdd_bench.bags.status import with_run_status
from hdd_bench.bags.writer import sync_bag
from hdd_common.topics import CONFIG_TOPIC, STATUS_TOPIC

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
    writer = BulkWriter(tmp, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.open()
    compression = config["params"]["bench"].get("bag_compression", "none")
    writer.block_compression = compression if compression in CHUNK_COMPRESSIONS else ""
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
    writer.write(status_conn, max(0, (samples - 1) * ts_ns), string_msg(status_text))
    writer.close()
    mcap.rename(tmp / f"{mcap.name}.unfinished")
    for leftover in path.iterdir():
        raise BagError(f"{path}: unexpected file {leftover.name} beside the MCAP; the recovered bag is {tmp}")
    path.rmdir()
    tmp.rename(path)
    work.rmdir()
    sync_bag(path)
    return status


class _SampleCopy:
    """The first ``samples`` messages of each sample topic, written in blocks of
    :data:`RECOVERY_BLOCK` as their chunks come: one chunk per topic per block."""

    def __init__(self, writer: BulkWriter, conns: dict, samples: int):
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


def _write_messages(writer: BulkWriter, conn, times: np.ndarray, payloads) -> None:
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
