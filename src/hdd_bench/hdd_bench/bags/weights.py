"""The FxLMS weights snapshots' CDR (``sensor_msgs/JointState``, a weight per position): one
message encoded, and a run's snapshots encoded and decoded in one numpy step through the layout
they all share (:class:`WeightsLayout`).
"""
from __future__ import annotations

import functools

import numpy as np

from hdd_bench.bags.format import TYPESTORE
from hdd_common.topics import WEIGHTS_TYPE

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
def weights_layout(taps: int, frame_id: str) -> WeightsLayout:
    """The template of a controller's snapshots, made once per process (the writer's and the reader's)."""
    return WeightsLayout(taps, frame_id)


def decode_weights(payloads) -> np.ndarray:
    """Weights snapshots (``(n, size)`` uint8 CDR, or a list of each message's bytes) as an
    ``(n, taps)`` array: in one numpy step when they share the first one's layout (a bench bag's
    do: names, frame and taps are the run's), else one message at a time."""
    first = TYPESTORE.deserialize_cdr(bytes(payloads[0]), WEIGHTS_TYPE)
    if isinstance(payloads, np.ndarray) and first.velocity.size == 0 and first.effort.size == 0:
        got = weights_layout(len(first.position), first.header.frame_id).decode(payloads)
        if got is not None:
            return got
    return np.array([TYPESTORE.deserialize_cdr(bytes(d), WEIGHTS_TYPE).position for d in payloads], dtype=float)
