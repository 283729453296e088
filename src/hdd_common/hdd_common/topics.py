"""The bench's topics: the fixed table (shaker, plant, sensors) that the runners, the bag code,
the analysis and the docs read, and the command topic of each controller, made from its
declaration (:func:`command_topic`).  Who reads which topic is the wiring's
(:mod:`hdd_common.wiring`).

Each sample topic carries named signals in fields of a standard stamped
message (SI units on the wire).  ``header.stamp`` of sample k is k * Ts of
simulated time; the bag's log time equals it.
"""
from __future__ import annotations

import operator
import struct
from dataclasses import dataclass

from .cdr import ENCAPSULATION, FixedLayout


@dataclass(frozen=True)
class Topic:
    name: str
    msgtype: str
    frame_id: str
    signals: dict[str, tuple[str, str]]   # signal name -> (message field, SI unit)
    producer: str
    description: str
    when: str = "every run"

    @property
    def layout(self) -> FixedLayout:
        return FixedLayout(self.msgtype, self.frame_id)

    def columns(self) -> list[int | None]:
        """For each message field, the index of the signal stored there (None = zero)."""
        fields = self.layout.fields
        by_field = {f: i for i, (f, _) in enumerate(self.signals.values())}
        return [by_field.get(f) for f in fields]


TOPICS: tuple[Topic, ...] = (
    Topic("/shaker/table_accel", "geometry_msgs/msg/AccelStamped", "shaker_table",
          {"table_accel": ("accel.angular.z", "rad/s^2")},
          "shaker", "angular acceleration of the shake table", "base-excitation profiles"),
    Topic("/shaker/input_injection", "geometry_msgs/msg/Vector3Stamped", "drive",
          {"injection_v": ("vector.x", "V")},
          "shaker", "signal added at the DAC output (plant-input frequency response)",
          "plant-input profiles (inputfr)"),
    Topic("/shaker/track_runout", "geometry_msgs/msg/Vector3Stamped", "drive",
          {"runout_m": ("vector.x", "m")},
          "shaker", "repeatable runout added to the track's position (from the next sample on)",
          "track profiles (runout)"),
    Topic("/drive/pes", "geometry_msgs/msg/Vector3Stamped", "drive",
          {"pes_adc": ("vector.x", "m"), "pes": ("vector.y", "m"), "track": ("vector.z", "m")},
          "drive_plant",
          "x: PES as the servo ADC reads it (noise, 10-bit quantization); y: true head-to-track error "
          "x_h - x_t; z: track position x_t = l_h theta_base (+ the runout of the sample before)"),
    Topic("/drive/base_accel", "geometry_msgs/msg/AccelStamped", "drive_base",
          {"base_accel": ("accel.angular.z", "rad/s^2")},
          "drive_plant", "true angular acceleration of the drive base"),
    Topic("/drive/actuation", "geometry_msgs/msg/Vector3Stamped", "drive",
          {"dac_v": ("vector.x", "V"), "force": ("vector.y", "N"), "u_cmd": ("vector.z", "V")},
          "drive_plant",
          "x: DAC output (quantized, clipped, plus any injection); y: coil force; z: sum of controller commands"),
    Topic("/accel_pair/base_accel", "geometry_msgs/msg/AccelStamped", "drive_base",
          {"accel_a": ("accel.linear.x", "m/s^2"), "accel_b": ("accel.linear.y", "m/s^2"),
           "base_accel_meas": ("accel.angular.z", "rad/s^2")},
          "accel_pair",
          "linear.x/y: the two digitized tangential readings; angular.z: their difference over the separation"),
)

TOPIC_BY_NAME = {t.name: t for t in TOPICS}
COMMAND_TYPE = "geometry_msgs/msg/Vector3Stamped"
COMMAND_FRAME = "drive"


def command_topic(controller: str, signal: str) -> Topic:
    """The topic a controller publishes its command on: ``/<controller>/command``, vector.x [V]."""
    return Topic(f"/{controller}/command", COMMAND_TYPE, COMMAND_FRAME, {signal: ("vector.x", "V")}, controller,
                 f"{controller}'s command, a DAC input [V]", f"controller sets with {controller}")


# the FxLMS weights w_0..w_L [V/(rad/s^2)] in JointState.position (a standard stamped array),
# every fxlms_ff.snapshot_period_s and at the run's last sample; the last one is what a later
# run loads
WEIGHTS_TOPIC = "/fxlms_ff/weights"
WEIGHTS_TYPE = "sensor_msgs/msg/JointState"
# a node that cannot go on (diverged, refused input) says why here; the bench stops the run
FAULT_TOPIC = "/bench/faults"      # std_msgs/String, "<node>: <reason>"

CONFIG_TOPIC = "/bench/run_config"   # std_msgs/String, JSON, one message at t = 0
STATUS_TOPIC = "/bench/run_status"   # std_msgs/String, JSON, one message at the end


class Wire:
    """One message of a topic as the CDR bytes rclpy publishes and delivers (``publish(bytes)``,
    ``create_subscription(..., raw=True)``): one ``struct`` call each way instead of a message
    object, whose conversion costs more than the bench's work on the sample.  The bytes are the
    type's standard serialization (little-endian CDR, the topic's frame_id), so any subscriber
    reads them as the message."""

    def __init__(self, topic: Topic):
        layout = topic.layout
        dtype = layout.dtype()
        frame = topic.frame_id.encode() + b"\x00"
        fields = len(layout.fields)
        first = dtype.fields["f0"][1] if fields else 16 + len(frame)
        header = f"I{len(frame)}s{first - 16 - len(frame)}x"     # strlen, frame_id, alignment
        self.frame = frame
        self.fields = fields
        # field index of each signal, in the table's order
        self.at = [layout.fields.index(f) for f, _ in topic.signals.values()]
        # the fields no signal uses are pad bytes (zeros when packed, skipped when unpacked), so
        # one struct call moves the signals alone (a command is one double of three fields)
        order = sorted(range(len(self.at)), key=self.at.__getitem__)
        in_order = order == list(range(len(self.at)))
        self._sort = None if in_order else operator.itemgetter(*order)
        self._unsort = None if in_order else operator.itemgetter(*sorted(range(len(order)), key=order.__getitem__))
        doubles = "".join("d" if j in self.at else "8x" for j in range(fields))
        packer = struct.Struct(f"<4siI{header}{doubles}")
        if packer.size != dtype.itemsize:
            raise AssertionError(f"{topic.name}: wire layout of {packer.size} bytes, CDR {dtype.itemsize}")
        self._pack = packer.pack
        self._unpack = struct.Struct(f"<4xiI{4 + len(frame)}x{first - 16 - len(frame)}x{doubles}").unpack
        self._frame_len = len(frame)

    def pack(self, stamp_ns: int, values) -> bytes:
        """CDR of the sample stamped ``stamp_ns`` whose signals (table order) are ``values``."""
        sec, nanosec = divmod(stamp_ns, 1_000_000_000)
        if self._sort is not None:
            values = self._sort(values)
        return self._pack(ENCAPSULATION, sec, nanosec, self._frame_len, self.frame, *values)

    def unpack(self, data: bytes) -> tuple[int, tuple]:
        """``(stamp_ns, signals in table order)`` of one message's CDR."""
        items = self._unpack(data)
        values = items[2:]
        if self._unsort is not None:
            values = self._unsort(values)
        return items[0] * 1_000_000_000 + items[1], values


_CLOCK = struct.Struct("<4siI")        # a rosgraph_msgs/Clock: the encapsulation, clock.sec, clock.nanosec


def clock_cdr(stamp_ns: int) -> bytes:
    """The CDR of the ``/clock`` message (``rosgraph_msgs/Clock``) at ``stamp_ns`` [ns]."""
    sec, nanosec = divmod(stamp_ns, 1_000_000_000)
    return _CLOCK.pack(ENCAPSULATION, sec, nanosec)


def clock_index(data: bytes, ts_ns: int) -> int:
    """The sample index a ``/clock`` message's CDR gives, at a base period of ``ts_ns`` [ns]."""
    _, sec, nanosec = _CLOCK.unpack_from(data)
    return (sec * 1_000_000_000 + nanosec) // ts_ns


_WIRES: dict[tuple, Wire] = {}


def wire(topic: Topic) -> Wire:
    """The (cached) :class:`Wire` of a topic."""
    key = (topic.name, topic.msgtype, topic.frame_id, tuple(f for f, _ in topic.signals.values()))
    if key not in _WIRES:
        _WIRES[key] = Wire(topic)
    return _WIRES[key]


def message_class(topic: Topic):
    """The rclpy message class of a topic (imported on demand: this module needs no ROS)."""
    return msgtype_class(topic.msgtype)


def msgtype_class(msgtype: str):
    """The rclpy message class of a type string ``pkg/msg/Name``, imported on demand.

    Raises ``ImportError`` (no package ``pkg`` here) or ``AttributeError`` (no message ``Name``
    in it)."""
    import importlib
    pkg, _, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{pkg}.msg"), name)


def _setter(path: str):
    head, last = path.rsplit(".", 1)
    parts = head.split(".")

    def set_(msg, value):
        for p in parts:
            msg = getattr(msg, p)
        setattr(msg, last, value)
    return set_


def _getter(path: str):
    parts = path.split(".")

    def get(msg):
        for p in parts:
            msg = getattr(msg, p)
        return msg
    return get


def set_signals(msg, topic: Topic, values) -> None:
    """Write the topic's signals (in table order) into a message."""
    for (field, _), v in zip(topic.signals.values(), values):
        _setter(field)(msg, float(v))


def get_signals(msg, topic: Topic) -> tuple:
    """Read the topic's signals (in table order) from a message."""
    return tuple(_getter(field)(msg) for field, _ in topic.signals.values())
