"""Bulk reading of an MCAP file, chunk by chunk: every message's log time and payload, per
channel, gathered with numpy through the chunks' message indexes instead of one Python object
per message.

The bench's sample topics have a fixed payload size per topic, so a chunk's messages of one
channel are a strided copy out of the chunk's bytes.  Messages of varying size (the
configuration, the status, the weights) come back as a list of ``bytes``.  The file is read one
record at a time into one reused buffer (:func:`stream_mcap`), so reading holds one chunk, not
the file: a caller that keeps only what it needs of each chunk
(:func:`hdd_bench.bags.reader.read_run_bag` keeps the signals) reads a bag of any length in the
memory of its result.  Only what the MCAP specification defines is read (https://mcap.dev/spec):
records, chunks, message indexes; compressed chunks are decompressed with the ``mcap`` library's
own decoders.  A file cut short yields the complete chunks before the cut.

The writing side's numpy is here too: a block's message records laid out for one chunk
(:class:`BlockRecords`, :func:`channel_records`) and compressed (:func:`compress_chunks`); the
storage that writes the chunk is rosbags' (:func:`hdd_bench.bags.rosbags_compat.bulk_storage_class`).
"""
from __future__ import annotations

import os
import struct
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import numpy as np

from hdd_common.jit import njit, store_unaligned

from hdd_bench.core import CHUNK_COMPRESSIONS     # what a block's chunks are compressed with ("" none)

MAGIC = b"\x89MCAP0\r\n"
OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK, OP_MESSAGE_INDEX, OP_DATA_END = 0x03, 0x04, 0x05, 0x06, 0x07, 0x0F
MESSAGE_HEADER = 1 + 8 + 2 + 4 + 8 + 8      # opcode, length, channel id, sequence, log time, publish time
INDEX_ENTRY = np.dtype([("log_time", "<u8"), ("offset", "<u8")])


class McapFormatError(ValueError):
    """Bytes that are not an MCAP file the bulk reader can walk."""


@dataclass
class ChannelData:
    """One channel's messages, chunk by chunk: ``parts`` is ``[(log times (n,) uint64 [ns],
    payloads)]``, the payloads ``(n, size)`` uint8 when that chunk's messages have one size, else
    a list of ``bytes``."""

    topic: str
    schema: str
    parts: list = field(default_factory=list)

    def times(self) -> np.ndarray:
        if not self.parts:
            return np.zeros(0, np.int64)
        return np.concatenate([p[0] for p in self.parts]).astype(np.int64)

    def payload(self) -> np.ndarray | list[bytes]:
        """``(n, size)`` uint8 when every message has one size, else a list of ``bytes``."""
        widths = {p[1].shape[1] if isinstance(p[1], np.ndarray) else None for p in self.parts}
        if len(widths) == 1 and None not in widths:
            return np.concatenate([p[1] for p in self.parts])
        return [bytes(m) for _, payloads in self.parts for m in payloads]


@dataclass(frozen=True)
class ChunkMessages:
    """The messages of one channel in one chunk, in the order of its message index."""

    topic: str
    schema: str
    log_times: np.ndarray               # (n,) uint64 [ns]
    payloads: np.ndarray | list         # (n, size) uint8 when they have one size, else a list of bytes


def _string(buf, pos: int) -> tuple[str, int]:
    (n,) = struct.unpack_from("<I", buf, pos)
    return bytes(buf[pos + 4:pos + 4 + n]).decode(), pos + 4 + n


def _decompress(compression: str, data: bytes, size: int) -> bytes:
    if compression == "zstd":
        import zstandard
        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if compression == "lz4":
        import lz4.frame
        return lz4.frame.decompress(data)
    raise McapFormatError(f"chunk compression {compression!r} is not supported")


def compress_chunk(compression: str, data: np.ndarray) -> bytes:
    """A chunk's records compressed as the MCAP format names it: an LZ4 frame at its fastest
    level, or zstd at level 1 (both release the interpreter lock: the simulation goes on)."""
    if compression == "lz4":
        import lz4.frame
        return lz4.frame.compress(data)
    if compression == "zstd":
        import zstandard
        return zstandard.ZstdCompressor(level=1).compress(data)
    raise ValueError(f"chunk compression {compression!r}; use one of {CHUNK_COMPRESSIONS}")


_COMPRESSORS: tuple[int, object] | None = None      # (the process it belongs to, its thread pool)


def compress_chunks(compression: str, records: list[np.ndarray]) -> list[bytes]:
    """Each of a block's chunks compressed (:func:`compress_chunk`), two at a time: the compressors
    release the interpreter lock, so the block's chunks share the cores with the simulation
    instead of queueing on the recorder's thread."""
    global _COMPRESSORS
    if _COMPRESSORS is None or _COMPRESSORS[0] != os.getpid():
        # a forked child has the pool but not its threads: it makes its own
        from concurrent.futures import ThreadPoolExecutor
        _COMPRESSORS = (os.getpid(), ThreadPoolExecutor(max_workers=2, thread_name_prefix="chunk-compress"))
    return list(_COMPRESSORS[1].map(lambda r: compress_chunk(compression, r), records))


def read_mcap(path: Path | str, topics: set[str] | None = None) -> dict[str, ChannelData]:
    """Every message of every channel (or of ``topics``), by topic, from the complete chunks
    (all of them in memory: :func:`stream_mcap` takes them one chunk at a time)."""
    out: dict[str, ChannelData] = {}
    for part in stream_mcap(path, topics):
        ch = out.setdefault(part.topic, ChannelData(part.topic, part.schema))
        ch.parts.append((part.log_times, part.payloads))
    return out


def stream_mcap(path: Path | str, topics: set[str] | None = None, end: int | None = None) -> Iterator[ChunkMessages]:
    """The messages of every channel (or of ``topics``) of the file's complete chunks, chunk by
    chunk and channel by channel (:class:`ChunkMessages`, copies: valid after the next one).
    ``end``: read no record that ends past this byte (a killed writer's file, up to where what
    it wrote is whole).

    The file is read record by record into one buffer reused from chunk to chunk, so the memory
    is one chunk's, whatever the file's length.  A record cut short ends the reading, as does
    the data end record; records the reader does not need are skipped without being read.

    Raises
    ------
    McapFormatError
        If the file does not start with the MCAP magic, or a message index points outside
        its chunk or at something that is not a message.
    """
    path = Path(path)
    with open(path, "rb") as fh:
        end = os.fstat(fh.fileno()).st_size if end is None else min(end, os.fstat(fh.fileno()).st_size)
        if end < len(MAGIC) * 2:
            raise McapFormatError(f"{path}: {end} bytes is too short for an MCAP file")
        if fh.read(len(MAGIC)) != MAGIC:
            raise McapFormatError("not an MCAP file (no magic bytes)")
        from hdd_bench.bags.uncached import AlignedBuffer, open_uncached_read
        fd = open_uncached_read(path)
        if fd is not None and hasattr(os, "posix_fadvise"):
            # the chunks come through fd; this descriptor reads records' headers and indexes,
            # and the kernel's readahead (8 MB on this VM's disk) would read the chunks around
            # them as well: a population's summary read 12 MB of a bag for the 5.5 MB it wanted
            os.posix_fadvise(fh.fileno(), 0, 0, os.POSIX_FADV_RANDOM)
        try:
            yield from _walk(fh, end, topics, None if fd is None else (fd, AlignedBuffer()))
        finally:
            if fd is not None:
                os.close(fd)


class _Chunk:
    """A chunk record met in the file, whose records are read (and decompressed) only when one of
    its messages is wanted, into ``buffer`` (reused from chunk to chunk): reading a bag's status
    alone reads its index records, not its samples."""

    def __init__(self, fd: int, at: int, n: int, compression: str, size: int, uncached=None):
        self.fd, self.at, self.n, self.compression, self.size = fd, at, n, compression, size
        self.uncached = uncached          # (O_DIRECT descriptor, its AlignedBuffer), or None
        self.records: np.ndarray | None = None

    def load(self, buffer: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """(the buffer, grown if need be; the chunk's uncompressed records, or None if cut short)."""
        if self.records is None and self.uncached is not None and not self.compression:
            from hdd_bench.bags.uncached import pread_uncached
            try:
                self.records = pread_uncached(self.uncached[0], self.at, self.n, self.uncached[1])
                return buffer, self.records
            except OSError:
                self.uncached = None          # the filesystem took the open, not the read: read it buffered
        if self.records is None:
            if buffer.size < self.n:
                buffer = np.empty(self.n, dtype=np.uint8)
            view = memoryview(buffer)[:self.n]
            if os.preadv(self.fd, [view], self.at) != self.n:
                return buffer, None
            raw = buffer[:self.n]
            self.records = np.frombuffer(_decompress(self.compression, raw.tobytes(), self.size), dtype=np.uint8) \
                if self.compression else raw
        return buffer, self.records


FIRST_PAGE = 4096                # bytes of a chunk read first for the schemas and channels it starts with
DEFINITIONS_PREFIX = 1 << 16     # and then, if they go on past it


def _walk(fh, end: int, topics: set[str] | None, uncached=None) -> Iterator[ChunkMessages]:
    schemas: dict[int, str] = {}
    channels: dict[int, tuple[str, int]] = {}
    buffer = np.empty(0, dtype=np.uint8)       # the loaded chunk's records, reused for the next
    chunk: _Chunk | None = None
    # compressed chunks passed over unread: the bench's writer keeps the definitions in uncompressed
    # chunks, so one is decompressed only for a message a reader wants, or (a writer that
    # compresses its definitions too, as rosbags' storage compression does) for a message of a
    # channel not met yet, whose definition it may hold
    unscanned: list[_Chunk] = []
    pos = len(MAGIC)
    while pos + 9 <= end:
        head = fh.read(9)
        if len(head) < 9:
            return
        op = head[0]
        length = int.from_bytes(head[1:9], "little")
        body = pos + 9
        if body + length > end:
            return                                      # cut short: stop at the last whole record
        pos = body + length
        if op == OP_CHUNK:
            header = fh.read(min(length, 4096))
            try:
                _, _, size, _ = struct.unpack_from("<QQQI", header, 0)
                compression, p = _string(header, 28)
                (n,) = struct.unpack_from("<Q", header, p)
            except (struct.error, UnicodeDecodeError):
                return                                  # a chunk header cut in half: the same as a cut
            if p + 8 + n > length:
                return
            chunk = _Chunk(fh.fileno(), body + p + 8, n, compression, size, uncached)
            # the schemas and channels a chunk starts with, from its first bytes when it is not
            # compressed: a page, which is all of a chunk that starts with a message, then more
            complete = False
            for first in (FIRST_PAGE, DEFINITIONS_PREFIX) if not compression else ():
                prefix = np.frombuffer(os.pread(fh.fileno(), min(n, first), chunk.at), dtype=np.uint8)
                complete = _scan_definitions(prefix, schemas, channels) or prefix.size == n
                if complete:
                    break
            if compression:
                unscanned.append(chunk)
            elif not complete:
                buffer, records = chunk.load(buffer)
                if records is None:
                    return
                _scan_definitions(records, schemas, channels)
            fh.seek(pos)
        elif op == OP_MESSAGE_INDEX and chunk is not None:
            if length < 6:
                return
            cid, nbytes = struct.unpack("<HI", fh.read(6))
            known = channels.get(cid)
            if nbytes == 0 or (known is not None and topics is not None and known[0] not in topics):
                fh.seek(pos)                            # not wanted: its entries are not read
                continue
            data = fh.read(length - 6)
            if len(data) != length - 6:
                return
            entries = np.frombuffer(data, dtype=INDEX_ENTRY, count=min(nbytes, len(data)) // INDEX_ENTRY.itemsize)
            if not entries.size:
                continue
            buffer, records = chunk.load(buffer)
            if records is None:
                return
            if cid not in channels:
                _scan_definitions(records, schemas, channels, whole=True)
            if cid not in channels and unscanned:
                for earlier in unscanned:
                    if earlier is not chunk:       # into a buffer of its own: the current chunk's records stay
                        _, defs = earlier.load(np.empty(0, dtype=np.uint8))
                        earlier.records = None
                        if defs is not None:
                            _scan_definitions(defs, schemas, channels, whole=True)
                unscanned = []
            if cid in channels:
                topic, sid = channels[cid]
                if topics is None or topic in topics:
                    times, payloads = _gather(records, entries)
                    yield ChunkMessages(topic, schemas.get(sid, ""), times, payloads)
        elif op in (OP_SCHEMA, OP_CHANNEL):
            data = fh.read(length)
            if len(data) != length:
                return
            try:
                if op == OP_SCHEMA:
                    (sid,) = struct.unpack_from("<H", data, 0)
                    schemas[sid], _ = _string(data, 2)
                else:
                    cid, sid = struct.unpack_from("<HH", data, 0)
                    channels[cid] = (_string(data, 4)[0], sid)
            except (struct.error, UnicodeDecodeError):
                return
        elif op == OP_DATA_END:
            return
        else:
            fh.seek(pos)                                # a record the reader has no use for


def _scan_definitions(records: np.ndarray, schemas: dict, channels: dict, whole: bool = False) -> bool:
    """Schemas and channels written inside a chunk: those before its first message, or with
    ``whole`` every one (a channel added after messages; one Python step per record).  Returns
    whether it met a record that is not a definition (False: ``records`` ended first, so a
    prefix of a chunk may hold more)."""
    buf = memoryview(records)
    pos = 0
    while pos + 9 <= len(buf):
        op = buf[pos]
        (length,) = struct.unpack_from("<Q", buf, pos + 1)
        if op in (OP_SCHEMA, OP_CHANNEL) and pos + 9 + length > len(buf):
            return False                                # a definition cut by the end of a prefix
        if op == OP_SCHEMA:
            (sid,) = struct.unpack_from("<H", buf, pos + 9)
            schemas[sid], _ = _string(buf, pos + 11)
        elif op == OP_CHANNEL:
            cid, sid = struct.unpack_from("<HH", buf, pos + 9)
            channels[cid] = (_string(buf, pos + 13)[0], sid)
        elif not whole:
            return True                                 # definitions usually come first; the rest are messages
        pos += 9 + length
    return False


def _rows(records: np.ndarray, offsets: np.ndarray, width: int, out: np.ndarray) -> None:
    """Copy ``width`` bytes from each offset into the rows of ``out``.  The bench writes every
    sample's topics in one order, so the offsets come in runs of one step: each run is one
    strided copy, not a gather."""
    n = offsets.size
    if n == 0:
        return
    step = np.diff(offsets)
    change = np.flatnonzero(step[1:] != step[:-1]) + 1 if n > 2 else np.zeros(0, np.int64)
    bounds = [0, *change.tolist(), n - 1]
    rows = out.view(f"V{width}").reshape(n) if width else None   # whole messages as items: a memcpy each
    if rows is None:
        return
    for a, b in zip(bounds[:-1], bounds[1:]):
        if b > a:
            rows[a:b] = strided_items(records, int(offsets[a]), b - a, int(step[a]), width)
    out[n - 1] = records[offsets[-1]:offsets[-1] + width]


def strided_items(buf: np.ndarray, start: int, count: int, step: int, width: int) -> np.ndarray:
    """``count`` items of ``width`` bytes, ``step`` bytes apart from ``start`` in ``buf``, as a view."""
    return np.ndarray(shape=(count,), dtype=f"V{width}", buffer=buf, offset=start, strides=(step,))


def _gather(records: np.ndarray, entries: np.ndarray) -> tuple[np.ndarray, np.ndarray | list]:
    """The log times and payloads (copies) of the messages ``entries`` index in ``records``."""
    offsets = entries["offset"].astype(np.int64)
    if offsets.min() < 0 or offsets.max() + MESSAGE_HEADER > records.size:
        raise McapFormatError("a message index points past its chunk")
    head = np.empty((offsets.size, 9), dtype=np.uint8)
    _rows(records, offsets, 9, head)
    if np.any(head[:, 0] != OP_MESSAGE):
        raise McapFormatError("a message index points at something that is not a message")
    sizes = head[:, 1:9].copy().view("<u8")[:, 0].astype(np.int64) - (MESSAGE_HEADER - 9)
    if np.any(sizes < 0) or np.any(offsets + MESSAGE_HEADER + sizes > records.size):
        raise McapFormatError("a message runs past its chunk")
    times = entries["log_time"].copy()
    if sizes.min() == sizes.max():
        out = np.empty((offsets.size, int(sizes[0])), dtype=np.uint8)
        _rows(records, offsets + MESSAGE_HEADER, int(sizes[0]), out)
        return times, out
    return times, [records[o + MESSAGE_HEADER:o + MESSAGE_HEADER + s].tobytes() for o, s in zip(offsets, sizes)]


# ---------------------------------------------------------------------------------------------
# Writing: whole blocks of fixed-size messages as one chunk, laid out with numpy.

@njit
def fill_rows(records, row, stamp_offsets, sec_offsets, nanosec_offsets, field_offsets,
              stamps, secs, nanosecs, values) -> None:
    """Write each sample's varying bytes into its row of ``records`` (uint8, ``row`` bytes a
    sample): its stamp (uint64 [ns]) at every ``stamp_offsets``, its seconds (int32 [s]) and
    nanoseconds (uint32 [ns]) at ``sec_offsets`` / ``nanosec_offsets``, and its doubles
    ``values[f, i]`` at ``field_offsets[f]``.  Row by row, so the block is written in one pass
    however large it is; each value in one unaligned store (:func:`store_unaligned`), since the
    MCAP message header (31 bytes) leaves the payloads at odd offsets."""
    for i in range(stamps.shape[0]):
        base = i * row
        for o in stamp_offsets:
            store_unaligned(records, base + o, stamps[i])
        for o in sec_offsets:
            store_unaligned(records, base + o, secs[i])
        for o in nanosec_offsets:
            store_unaligned(records, base + o, nanosecs[i])
        for f in range(field_offsets.size):
            store_unaligned(records, base + field_offsets[f], values[f, i])


class BlockRecords:
    """The MCAP message records of blocks of samples, one message per channel per sample, in a
    buffer laid out once: every constant byte (opcodes, lengths, channel ids, CDR encapsulation,
    frame ids) is written when the buffer is made, and a block only fills in its stamps and its
    doubles (:func:`fill_rows`).

    ``channels`` is ``[(channel id, FixedLayout)]`` in the order the messages of a sample follow
    each other; ``capacity`` the largest block.
    """

    HEAD = (("op", "u1", 0), ("len", "<u8", 1), ("ch", "<u2", 9), ("seq", "<u4", 11), ("log", "<u8", 15),
            ("pub", "<u8", 23))

    def __init__(self, channels, capacity: int):
        if sys.byteorder != "little":
            # fill_rows stores the machine's bytes; MCAP and CDR (as the bench writes it) are little-endian
            raise RuntimeError("writing bags in blocks needs a little-endian machine")
        names, formats, offsets, col = [], [], [], 0
        self.columns = {}
        for cid, layout in channels:
            payload = layout.dtype()
            for name, fmt, off in self.HEAD:
                names.append(f"{cid}.{name}"), formats.append(fmt), offsets.append(col + off)
            for name in payload.names:
                fmt, off = payload.fields[name][:2]
                names.append(f"{cid}.{name}"), formats.append(fmt), offsets.append(col + MESSAGE_HEADER + off)
            self.columns[cid] = (col, layout, payload.itemsize)
            col += MESSAGE_HEADER + payload.itemsize
        self.row = col
        self.records = np.zeros(capacity, dtype=np.dtype({"names": names, "formats": formats, "offsets": offsets,
                                                           "itemsize": col}))
        for cid, (_, layout, size) in self.columns.items():
            r = self.records
            r[f"{cid}.op"], r[f"{cid}.len"], r[f"{cid}.ch"] = OP_MESSAGE, MESSAGE_HEADER - 9 + size, cid
            template = layout.encode(np.zeros(1, dtype=np.int64), np.zeros((1, len(layout.fields))))[0]
            r[f"{cid}.encap"] = template[:4].tobytes()
            if layout.has_header:
                r[f"{cid}.strlen"] = len(layout.frame_id.encode()) + 1
                r[f"{cid}.frame"] = layout.frame_id.encode() + b"\x00"
        # where each block's varying bytes go in a row, and each channel's message offsets
        at = lambda name: self.records.dtype.fields[name][1]
        self._stamp_offsets = np.array([at(f"{cid}.{h}") for cid in self.columns for h in ("log", "pub")],
                                       dtype=np.int64)
        self._sec_offsets = np.array([at(f"{cid}.sec") for cid in self.columns], dtype=np.int64)
        self._nanosec_offsets = np.array([at(f"{cid}.nanosec") for cid in self.columns], dtype=np.int64)
        self._field_offsets: dict[tuple, np.ndarray] = {}       # per set of given fields
        self._message_offsets = {cid: np.arange(capacity, dtype=np.int64) * self.row + col
                                 for cid, (col, _, _) in self.columns.items()}

    @property
    def capacity(self) -> int:
        return self.records.size

    def fill(self, stamps_ns: np.ndarray, values: dict[int, dict[int, np.ndarray]]) -> tuple[np.ndarray, dict]:
        """Records of the samples at ``stamps_ns``; ``values[channel id][field index]`` is that
        field's column (fields left out stay zero).  Returns the records as uint8 and each
        channel's message offsets in them; both are valid until the next ``fill``."""
        m = stamps_ns.size
        if m > self.capacity:
            raise ValueError(f"a block of {m} samples in records made for {self.capacity}")
        key = tuple((cid, tuple(cols)) for cid, cols in values.items())
        field_offsets = self._field_offsets.get(key)
        if field_offsets is None:
            field_offsets = self._field_offsets[key] = np.array(
                [self.records.dtype.fields[f"{cid}.f{j}"][1] for cid, cols in key for j in cols], dtype=np.int64)
        # field-major: each column one contiguous copy (a sample-major array would be a strided one)
        columns = np.empty((field_offsets.size, m), dtype=np.float64)
        f = 0
        for cols in values.values():
            for column in cols.values():
                columns[f] = column
                f += 1
        stamps = np.asarray(stamps_ns, dtype=np.int64)
        sec, nanosec = np.divmod(stamps, 1_000_000_000)
        records = self.records[:m].view(np.uint8).reshape(-1)
        fill_rows(records, self.row, self._stamp_offsets, self._sec_offsets, self._nanosec_offsets, field_offsets,
                  stamps.astype(np.uint64), sec.astype(np.int32), nanosec.astype(np.uint32), columns)
        return records, {cid: offs[:m] for cid, offs in self._message_offsets.items()}


def channel_records(cid: int, stamps_ns: np.ndarray, payloads: np.ndarray) -> tuple[np.ndarray, dict]:
    """The message records of one channel's messages of equal size: ``payloads`` is ``(n, size)``
    uint8; returns the records as uint8 and the messages' offsets, as :meth:`BlockRecords.fill`."""
    n, size = payloads.shape
    row = MESSAGE_HEADER + size
    head = np.zeros(n, dtype=np.dtype({"names": [h[0] for h in BlockRecords.HEAD],
                                       "formats": [h[1] for h in BlockRecords.HEAD],
                                       "offsets": [h[2] for h in BlockRecords.HEAD], "itemsize": MESSAGE_HEADER}))
    head["op"], head["len"], head["ch"] = OP_MESSAGE, MESSAGE_HEADER - 9 + size, cid
    head["log"] = head["pub"] = stamps_ns
    out = np.empty((n, row), dtype=np.uint8)
    out[:, :MESSAGE_HEADER] = head.view(np.uint8).reshape(n, MESSAGE_HEADER)
    out[:, MESSAGE_HEADER:] = payloads
    return out.reshape(-1), {cid: np.arange(n, dtype=np.int64) * row}
