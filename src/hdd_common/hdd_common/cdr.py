"""Bulk CDR encoding and decoding of fixed-layout standard messages.

The bench's sample topics are standard stamped types whose ``frame_id`` is
fixed per topic, so every message of a topic has the same byte layout.  That
lets a whole block of samples be encoded into CDR, and a whole bag's topic be
decoded back into numpy arrays, with one structured-array operation instead
of one Python object per message.  The bytes are exactly what a ROS 2 node
publishes (little-endian CDR, encapsulation ``00 01 00 00``), except that
padding bytes are zero rather than whatever memory held.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

ENCAPSULATION = b"\x00\x01\x00\x00"

# doubles after the header, in declaration order
TYPE_FIELDS = {
    "geometry_msgs/msg/Vector3Stamped": ("vector.x", "vector.y", "vector.z"),
    "geometry_msgs/msg/AccelStamped": ("accel.linear.x", "accel.linear.y", "accel.linear.z",
                                       "accel.angular.x", "accel.angular.y", "accel.angular.z"),
    "rosgraph_msgs/msg/Clock": (),
}


class CdrLayoutError(ValueError):
    """Bytes that do not have the expected fixed layout."""


@dataclass(frozen=True)
class FixedLayout:
    """Byte layout of one message type with a fixed ``frame_id``."""

    msgtype: str
    frame_id: str = ""

    @property
    def fields(self) -> tuple[str, ...]:
        return TYPE_FIELDS[self.msgtype]

    @property
    def has_header(self) -> bool:
        return self.msgtype != "rosgraph_msgs/msg/Clock"

    def dtype(self) -> np.dtype:
        names, formats, offsets = ["encap", "sec", "nanosec"], ["V4", "<i4", "<u4"], [0, 4, 8]
        if self.has_header:
            n_str = len(self.frame_id.encode()) + 1
            names += ["strlen", "frame"]
            formats += ["<u4", f"V{n_str}"]
            offsets += [12, 16]
            body = 16 + n_str - 4          # offset within the CDR body (after encapsulation)
            body = (body + 7) // 8 * 8     # float64 aligns to 8 in the body
            for i, _ in enumerate(self.fields):
                names.append(f"f{i}")
                formats.append("<f8")
                offsets.append(4 + body + 8 * i)
            size = 4 + body + 8 * len(self.fields)
        else:
            size = 12
        return np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": size})

    @property
    def size(self) -> int:
        return self.dtype().itemsize

    def encode(self, stamps_ns: np.ndarray, values: np.ndarray) -> np.ndarray:
        """``(n,)`` int64 stamps and ``(n, len(fields))`` values -> ``(n, size)`` uint8."""
        stamps_ns = np.asarray(stamps_ns, dtype=np.int64)
        rec = np.zeros(stamps_ns.size, dtype=self.dtype())
        rec["encap"] = np.frombuffer(ENCAPSULATION, dtype="V4")[0]
        rec["sec"] = stamps_ns // 1_000_000_000
        rec["nanosec"] = stamps_ns % 1_000_000_000
        if self.has_header:
            frame = self.frame_id.encode() + b"\x00"
            rec["strlen"] = len(frame)
            rec["frame"] = np.frombuffer(frame, dtype=f"V{len(frame)}")[0]
            values = np.asarray(values, dtype=np.float64).reshape(stamps_ns.size, len(self.fields))
            for i in range(len(self.fields)):
                rec[f"f{i}"] = values[:, i]
        return rec.view(np.uint8).reshape(stamps_ns.size, self.size)

    def decode(self, raw: list[bytes] | bytes | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Messages (a list, their concatenation, or an ``(n, size)`` uint8 array) ->
        ``(stamps_ns int64 (n,), values float64 (n, len(fields)))``.

        Raises
        ------
        CdrLayoutError
            If any message has another length, encapsulation or frame_id.
        """
        dtype = self.dtype()
        size = dtype.itemsize
        if isinstance(raw, (list, tuple)):
            lengths = set(map(len, raw))
            if lengths - {size}:
                bad = min(lengths - {size})
                raise CdrLayoutError(f"{self.msgtype}: a message of {bad} bytes where {size} were expected "
                                     f"(frame_id {self.frame_id!r})")
            raw = b"".join(raw)
        if isinstance(raw, np.ndarray):
            if raw.ndim != 2 or raw.shape[1] != size:
                raise CdrLayoutError(f"{self.msgtype}: messages of {raw.shape[-1]} bytes where {size} were expected "
                                     f"(frame_id {self.frame_id!r})")
            raw = np.ascontiguousarray(raw).reshape(-1)
        if len(raw) % size:
            raise CdrLayoutError(f"{self.msgtype}: {len(raw)} bytes is not a whole number of {size}-byte messages")
        rec = np.frombuffer(raw, dtype=dtype)
        if rec.size:
            if np.any(rec["encap"] != np.frombuffer(ENCAPSULATION, dtype="V4")[0]):
                raise CdrLayoutError(f"{self.msgtype}: not little-endian CDR")
            if self.has_header:
                frame = self.frame_id.encode() + b"\x00"
                if np.any(rec["strlen"] != len(frame)) or np.any(rec["frame"] != np.frombuffer(frame, f"V{len(frame)}")[0]):
                    raise CdrLayoutError(f"{self.msgtype}: frame_id differs from {self.frame_id!r}")
        stamps = rec["sec"].astype(np.int64) * 1_000_000_000 + rec["nanosec"].astype(np.int64)
        if not self.fields or rec.size == 0:
            # (a run that failed before its first sample has no records: the strided view below
            # would start past the end of an empty buffer)
            return stamps, np.zeros((rec.size, len(self.fields)))
        # the doubles are adjacent in every message: one strided view, one copy
        first = dtype.fields["f0"][1]
        width = len(self.fields) * 8
        values = np.ndarray(shape=(rec.size,), dtype=f"V{width}", buffer=raw, offset=first, strides=(size,))
        return stamps, np.array(values).view("<f8").reshape(rec.size, len(self.fields))
