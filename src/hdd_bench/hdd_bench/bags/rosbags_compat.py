"""The project's workarounds for rosbags: every use of rosbags' private API is here, and
:data:`RECHECK` lists all that depends on rosbags' version.

Written for rosbags 0.11.9 (requirements.lock).  rosbags publishes its ``Reader`` and ``Writer``
(``open``, ``add_connection``, ``set_custom_data``, ``write``, ``close``) and its type store; what
is here goes past them.  tests/test_compat.py fails when another version is installed: then
re-check each item of :data:`RECHECK` against it and set :data:`ROSBAGS_VERSION` (tests/test_bag.py
reads every kind of bag back with rosbags and the ``mcap`` library).  The workarounds, and what
each is for:

- :func:`bulk_storage_class`: ``rosbags.rosbag2.storage_mcap.McapWriter`` with ``write_block``,
  a block of samples as one chunk with its message indexes laid out by numpy, not a Python
  call per message.  It writes records with that module's ``write_uint64``, ``write_uint32``
  and ``write_string``, closes the writer's pending chunk (``chunk``, ``close_chunk``), keeps
  the summary's tables (``chunks``, ``channel_stats``, ``message_start_time``,
  ``message_end_time``) as rosbags' own ``write`` does, and swaps its file (``bio``) for one
  written past the page cache (:mod:`hdd_bench.bags.uncached`).
- :class:`BulkWriter`: that storage put in ``Writer.STORAGE_PLUGINS``; the messages written
  past ``Writer.write`` counted in ``Writer.counts``, which metadata.yaml's counts come from.
- :meth:`BulkWriter.close`: ``Writer.close`` for an uncompressed bag, with the metadata that
  :func:`bag_metadata` builds from the writer's attributes as rosbags' close does (QoS by
  ``rosbags.rosbag2.metadata``'s ``dump_qos_v8``/``dump_qos_v9``), emitted by
  :mod:`hdd_bench.bags.rosbag2_metadata` instead of ruamel's representer, in Python.
- :meth:`BulkWriter.mark` and :meth:`BulkWriter.cut_back`: a block the disk did not take cut off
  the file and out of those tables and counts, so the bag can still be closed.
- :meth:`BulkWriter.add_connection`: a type's message definition and hash generated once per
  process and given as ``msgdef``/``rihs01`` (rosbags generates them for every connection).
"""
from __future__ import annotations

import functools

import numpy as np
from rosbags.interfaces import ConnectionExtRosbag2
from rosbags.rosbag2 import CompressionMode, StoragePlugin, Writer
from rosbags.rosbag2.metadata import dump_qos_v8, dump_qos_v9

from hdd_bench.bags.format import TYPESTORE
from hdd_bench.bags.mcap_bulk import INDEX_ENTRY, OP_CHUNK, OP_MESSAGE_INDEX, channel_records, compress_chunk
from hdd_bench.bags.rosbag2_metadata import yaml_text
from hdd_bench.bags.uncached import UncachedFile

# the rosbags these workarounds were written for
ROSBAGS_VERSION = "0.11.9"

# what to re-check when rosbags changes
RECHECK = (
    "bulk_storage_class: does rosbags.rosbag2.storage_mcap still have McapWriter with its pending chunk (chunk, "
    "close_chunk), its summary's tables (chunks, channel_stats, message_start_time, message_end_time), its file "
    "as bio, and write_uint64, write_uint32 and write_string?",
    "BulkWriter: does Writer still take its storage classes from STORAGE_PLUGINS and metadata.yaml's message "
    "counts from Writer.counts?",
    "BulkWriter.close and bag_metadata: does Writer.close still build the same rosbag2_bagfile_information, with "
    "rosbags.rosbag2.metadata's dump_qos_v8 and dump_qos_v9 (tests/test_bag.py compares the two documents)?",
    "BulkWriter.mark and cut_back: is a block still all in those tables, the counts and the file, so that cutting "
    "them back leaves a bag rosbags closes and reads?",
    "BulkWriter.add_connection: does Writer.add_connection still take msgdef and rihs01?",
)


def bulk_storage_class():
    """rosbags' MCAP storage writer with one more method, ``write_block``: a block of samples
    becomes one chunk with its message indexes in a few numpy operations.  Everything else
    (schemas, channels, summary, statistics, metadata.yaml) stays rosbags' own.

    It reaches into McapWriter's chunk state (``chunk``, ``close_chunk``), which rosbags does not
    publish: written against rosbags :data:`ROSBAGS_VERSION`, and the tests read every such bag
    back with the mcap library and rosbags message for message (tests/test_bag.py)."""
    from rosbags.rosbag2.storage_mcap import McapWriter, write_string, write_uint32, write_uint64

    from hdd_bench.bags.uncached import reopen_uncached
    from io import BytesIO

    class BulkMcapStorage(McapWriter):
        def __init__(self, path, compression):
            super().__init__(path, compression)
            self.bio = reopen_uncached(self.bio)        # past the page cache: hdd_bench.bags.uncached
            # the compression of the chunks write_block writes (CHUNK_COMPRESSIONS, "" for none);
            # rosbags' own chunks (the definitions, the configuration, the status) stay uncompressed,
            # so a reader finds the channels without decompressing anything
            self.block_compression = ""

        def write_block(self, stamps_ns: np.ndarray, records: np.ndarray, offsets: dict[int, np.ndarray],
                        flush: bool = True, compressed: bytes | None = None) -> None:
            """One chunk: the message ``records`` (uint8) of the samples at ``stamps_ns``, with
            each channel's message ``offsets`` in them (:meth:`hdd_bench.bags.mcap_bulk.BlockRecords.fill`); ``flush``:
            hand it to the file now (else with the next chunk flushed).  With
            ``block_compression``, ``compressed`` is the records compressed already
            (:func:`hdd_bench.bags.mcap_bulk.compress_chunks`), or they are compressed here."""
            if stamps_ns.size == 0:
                return
            if self.chunk.bio.tell():
                self.close_chunk()              # whatever single messages came before, in order
            t0, t1 = int(stamps_ns[0]), int(stamps_ns[-1])
            # schema and channel records written so far sit in the pending chunk: keep them first
            data = memoryview(records) if not self.block_compression else \
                compressed if compressed is not None else compress_chunk(self.block_compression, records)
            rec = BytesIO()
            write_uint64(rec, t0)
            write_uint64(rec, t1)
            write_uint64(rec, records.size)         # uncompressed; the CRC 0: not computed
            write_uint32(rec, 0)
            write_string(rec, self.block_compression)
            write_uint64(rec, len(data))
            chunk_start = self.bio.tell()
            self.bio.write(bytes([OP_CHUNK]))
            self.bio.write((rec.tell() + len(data)).to_bytes(8, "little"))
            self.bio.write(rec.getvalue())
            self.bio.write(data)
            chunk_end = self.bio.tell()
            index = []
            pair = np.empty(stamps_ns.size, dtype=INDEX_ENTRY)
            pair["log_time"] = stamps_ns
            for cid, offs in offsets.items():
                index.append((cid, self.bio.tell()))
                pair["offset"] = offs
                body = pair.tobytes()
                self.bio.write(bytes([OP_MESSAGE_INDEX]))
                self.bio.write((2 + 4 + len(body)).to_bytes(8, "little"))
                self.bio.write(cid.to_bytes(2, "little"))
                self.bio.write(len(body).to_bytes(4, "little"))
                self.bio.write(body)
                self.channel_stats[cid] += stamps_ns.size
            ci = BytesIO()
            write_uint64(ci, t0)
            write_uint64(ci, t1)
            write_uint64(ci, chunk_start)
            write_uint64(ci, chunk_end - chunk_start)
            write_uint32(ci, len(index) * 10)
            for cid, off in index:
                ci.write(cid.to_bytes(2, "little"))
                write_uint64(ci, off)
            write_uint64(ci, self.bio.tell() - chunk_end)
            write_string(ci, self.block_compression)
            write_uint64(ci, len(data))
            write_uint64(ci, records.size)
            self.chunks.append(ci)
            self.message_start_time = min(t0, self.message_start_time)
            self.message_end_time = max(t1, self.message_end_time)
            if flush:
                self.bio.flush()      # the chunk is in the file: a killed writer leaves whole chunks

    return BulkMcapStorage


class BulkWriter(Writer):
    """rosbags' writer whose MCAP storage also takes whole blocks (:func:`bulk_storage_class`),
    whose connections' message definitions are generated once per type in a process, and whose
    metadata (metadata.yaml, the MCAP's metadata record) is emitted by
    :mod:`hdd_bench.bags.rosbag2_metadata`: rosbags' own emission is ruamel's representer, in Python.

    Each connection's QoS is still ruamel's YAML, which runs on libyaml when ``ruamel.yaml.clib``
    is installed (it is pinned), as does the reading: ruamel's pure-Python emitter and parser walk
    the run's 15 kB JSON configuration character by character.

    The bench's writers use it through its methods (:meth:`write_block`, :meth:`count`,
    :meth:`mark`, :meth:`cut_back`, :attr:`block_compression`, :attr:`file`) and rosbags' public
    ones, never its storage's attributes."""

    STORAGE_PLUGINS = {**Writer.STORAGE_PLUGINS, StoragePlugin.MCAP: bulk_storage_class()}

    def write_channel_block(self, conn, stamps_ns: np.ndarray, payloads: np.ndarray) -> None:
        """Messages of one connection, all of one size (``(n, size)`` uint8 CDR at ``stamps_ns``),
        as one chunk, counted for metadata.yaml."""
        records, offsets = channel_records(conn.id, stamps_ns, payloads)
        self.storage.write_block(stamps_ns, records, offsets)
        self.count(conn, stamps_ns.size)

    def write_block(self, stamps_ns: np.ndarray, records: np.ndarray, offsets: dict[int, np.ndarray],
                    flush: bool = True, compressed: bytes | None = None) -> None:
        """One block's chunk (the storage's ``write_block``); its messages are counted apart
        (:meth:`count`)."""
        self.storage.write_block(stamps_ns, records, offsets, flush=flush, compressed=compressed)

    def count(self, conn, n: int) -> None:
        """``n`` more messages of ``conn`` written past ``Writer.write``, for metadata.yaml."""
        # rosbags has no public way to count messages written around its writer; metadata.yaml
        # takes them from this private table (tests/test_bag.py checks the seam)
        self.counts[conn.id] += n

    @property
    def block_compression(self) -> str:
        """The compression of the chunks :meth:`write_block` writes (``""``: none)."""
        return self.storage.block_compression

    @block_compression.setter
    def block_compression(self, compression: str) -> None:
        self.storage.block_compression = compression

    @property
    def file(self):
        """The open MCAP file (an :class:`~hdd_bench.bags.uncached.UncachedFile` where the
        filesystem allows)."""
        return self.storage.bio

    def mark(self) -> tuple:
        """Where the MCAP and the tables its summary and metadata.yaml are made from stand now:
        what :meth:`cut_back` returns to."""
        storage = self.storage
        return (storage.bio.tell(), dict(storage.channel_stats), len(storage.chunks),
                (storage.message_start_time, storage.message_end_time), dict(self.counts))

    def cut_back(self, mark: tuple) -> None:
        """The MCAP cut back to ``mark`` (:meth:`mark`) and its tables with it, as if what came
        after had never been written: a block the disk did not take, so the bag can still be closed."""
        storage = self.storage
        start, stats, chunks, times, counts = mark
        if not isinstance(storage.bio, UncachedFile):     # its seek drops what did not fit
            storage.bio.flush()
        storage.bio.seek(start)
        storage.bio.truncate()
        storage.channel_stats.clear()
        storage.channel_stats.update(stats)
        del storage.chunks[chunks:]
        storage.message_start_time, storage.message_end_time = times
        self.counts.clear()
        self.counts.update(counts)

    def add_connection(self, topic: str, msgtype: str, **kwargs):
        if "msgdef" not in kwargs and "rihs01" not in kwargs:
            kwargs.pop("typestore", None)
            kwargs["msgdef"], kwargs["rihs01"] = _definition(msgtype)
        return super().add_connection(topic, msgtype, **kwargs)

    def close(self) -> None:
        """rosbags' ``Writer.close`` for the uncompressed bags the bench writes (a compressed one
        is rosbags' own): the storage closed with the metadata as its record, then metadata.yaml."""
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


def bag_metadata(writer, file_name: str) -> dict:
    """What rosbags' ``Writer.close`` (:data:`ROSBAGS_VERSION`) writes as ``rosbag2_bagfile_information``
    for an uncompressed bag: the same keys, counts and times, for ``writer``'s connections."""
    duration = max(0, writer.max_timestamp - writer.min_timestamp)
    start = writer.min_timestamp
    count = sum(writer.counts.values())
    dump_qos = dump_qos_v9 if writer.version >= 9 else dump_qos_v8
    return {
        "version": writer.version,
        "storage_identifier": writer.storage_plugin.name.lower(),
        "relative_file_paths": [file_name],
        "duration": {"nanoseconds": duration},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": count,
        "topics_with_message_count": [
            {"topic_metadata": {"name": c.topic, "type": c.msgtype, "serialization_format": c.ext.serialization_format,
                                "offered_qos_profiles": dump_qos(c.ext.offered_qos_profiles),
                                "type_description_hash": c.digest},
             "message_count": writer.counts[c.id]}
            for c in writer.connections if isinstance(c.ext, ConnectionExtRosbag2)],
        "compression_format": "",
        "compression_mode": "",
        "files": [{"path": file_name, "starting_time": {"nanoseconds_since_epoch": start},
                   "duration": {"nanoseconds": duration}, "message_count": count}],
        "custom_data": writer.custom_data or None,
        "ros_distro": "rosbags",
    }
