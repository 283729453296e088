"""The bench's topics: one table that the runners, the bag code, the analysis
and the README all read.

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
    consumers: str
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
          "shaker", "drive_plant", "angular acceleration of the shake table", "base-excitation profiles"),
    Topic("/shaker/input_injection", "geometry_msgs/msg/Vector3Stamped", "drive",
          {"injection_v": ("vector.x", "V")},
          "shaker", "drive_plant", "signal added at the DAC output (plant-input frequency response)",
          "plant-input profiles (inputfr)"),
    Topic("/drive/pes", "geometry_msgs/msg/Vector3Stamped", "drive",
          {"pes_adc": ("vector.x", "m"), "pes": ("vector.y", "m"), "track": ("vector.z", "m")},
          "drive_plant", "servo, controllers, bench",
          "x: PES as the servo ADC reads it (noise, 10-bit quantization); y: true head-to-track error "
          "x_h - x_t; z: track position x_t = l_h theta_base"),
    Topic("/drive/base_accel", "geometry_msgs/msg/AccelStamped", "drive_base",
          {"base_accel": ("accel.angular.z", "rad/s^2")},
          "drive_plant", "accel_pair, bench", "true angular acceleration of the drive base"),
    Topic("/drive/actuation", "geometry_msgs/msg/Vector3Stamped", "drive",
          {"dac_v": ("vector.x", "V"), "force": ("vector.y", "N"), "u_cmd": ("vector.z", "V")},
          "drive_plant", "bench",
          "x: DAC output (quantized, clipped, plus any injection); y: coil force; z: sum of controller commands"),
    Topic("/accel_pair/base_accel", "geometry_msgs/msg/AccelStamped", "drive_base",
          {"accel_a": ("accel.linear.x", "m/s^2"), "accel_b": ("accel.linear.y", "m/s^2"),
           "base_accel_meas": ("accel.angular.z", "rad/s^2")},
          "accel_pair", "iir_ff, fxlms_ff, bench",
          "linear.x/y: the two digitized tangential readings; angular.z: their difference over the separation"),
    Topic("/servo/command", "geometry_msgs/msg/Vector3Stamped", "drive",
          {"u_servo": ("vector.x", "V")},
          "servo", "drive_plant, disturbance_observer", "lead-lag servo output, a DAC command"),
    Topic("/iir_ff/command", "geometry_msgs/msg/Vector3Stamped", "drive",
          {"u_iir": ("vector.x", "V")},
          "iir_ff", "drive_plant", "fixed IIR acceleration feedforward output, a DAC command", "controller sets with iir_ff"),
    Topic("/fxlms_ff/command", "geometry_msgs/msg/Vector3Stamped", "drive",
          {"u_fxlms": ("vector.x", "V")},
          "fxlms_ff", "drive_plant", "filtered-x LMS feedforward output, held over its update period, a DAC command",
          "controller sets with fxlms_ff"),
    Topic("/disturbance_observer/command", "geometry_msgs/msg/Vector3Stamped", "drive",
          {"u_dob": ("vector.x", "V")},
          "disturbance_observer", "drive_plant", "minus the observer's input-disturbance estimate, a DAC command",
          "controller sets with disturbance_observer"),
)

TOPIC_BY_NAME = {t.name: t for t in TOPICS}
# the command topic each controller publishes and the plant sums
COMMAND_TOPICS = {"servo": "/servo/command", "iir_ff": "/iir_ff/command", "fxlms_ff": "/fxlms_ff/command",
                  "disturbance_observer": "/disturbance_observer/command"}
SIGNAL_TOPIC = {s: t for t in TOPICS for s in t.signals}

# the FxLMS weights w_0..w_L [V/(rad/s^2)] in JointState.position (a standard stamped array),
# every fxlms_ff.snapshot_period_s and at the run's last sample; the last one is what a later
# run loads
WEIGHTS_TOPIC = "/fxlms_ff/weights"
WEIGHTS_TYPE = "sensor_msgs/msg/JointState"
# a node that cannot go on (diverged, refused input) says why here; the bench stops the run
FAULT_TOPIC = "/bench/faults"      # std_msgs/String, "<node>: <reason>"

CONFIG_TOPIC = "/bench/run_config"   # std_msgs/String, JSON, one message at t = 0
STATUS_TOPIC = "/bench/run_status"   # std_msgs/String, JSON, one message at the end


def run_topics(target: str, controllers=("servo",)) -> list[Topic]:
    """The sample topics a run records, given the shaker's target and the active controllers."""
    skip = {"/shaker/input_injection" if target == "base" else "/shaker/table_accel"}
    skip |= {topic for c, topic in COMMAND_TOPICS.items() if c not in controllers}
    return [t for t in TOPICS if t.name not in skip]


def markdown_table() -> str:
    rows = ["| topic | type | field: signal [SI unit] | rate | producer | consumers | recorded |",
            "|---|---|---|---|---|---|---|"]
    for t in TOPICS:
        fields = "<br>".join(f"`{f}`: {s} [{u}]" for s, (f, u) in t.signals.items())
        rows.append(f"| `{t.name}` | `{t.msgtype.replace('/msg/', '/')}` | {fields} | 1/Ts (20 kHz) | "
                    f"{t.producer} | {t.consumers} | {t.when} |")
    rows.append(f"| `{WEIGHTS_TOPIC}` | `{WEIGHTS_TYPE.replace('/msg/', '/')}` | `position`: weights w_0..w_L "
                "[V/(rad/s^2)], `name`: w0..wL | every fxlms_ff.snapshot_period_s and at the last sample | "
                "fxlms_ff | bench | controller sets with fxlms_ff |")
    rows.append(f"| `{FAULT_TOPIC}` | `std_msgs/String` | `data`: `<node>: <reason>` | when a node cannot go on | "
                "any node | bench (stops the run) | in the run's status |")
    rows.append("| `/clock` | `rosgraph_msgs/Clock` | `clock`: simulated time [s] | 1/Ts | bench | every node "
                "(`use_sim_time`) | not recorded: replay rebuilds it from the stamps |")
    rows.append(f"| `{CONFIG_TOPIC}` | `std_msgs/String` | `data`: the run's full configuration (JSON) | once, t = 0 | "
                "bench | analysis, replay | every run |")
    rows.append(f"| `{STATUS_TOPIC}` | `std_msgs/String` | `data`: how the run ended (JSON) | once, at the end | "
                "bench | analysis | every run |")
    return "\n".join(rows) + "\n"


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
        self.struct = struct.Struct(f"<4siII{len(frame)}s{first - 16 - len(frame)}x{fields}d")
        if self.struct.size != dtype.itemsize:
            raise AssertionError(f"{topic.name}: wire layout of {self.struct.size} bytes, CDR {dtype.itemsize}")
        self.frame = frame
        self.fields = fields
        # field index of each signal, in the table's order
        self.at = [layout.fields.index(f) for f, _ in topic.signals.values()]
        # the signals among struct's items (encapsulation, sec, nanosec, strlen, frame, doubles...)
        picks = [5 + j for j in self.at]
        self._pick = operator.itemgetter(*picks) if len(picks) > 1 else (lambda items, i=picks[0]: (items[i],))

    def pack(self, stamp_ns: int, values) -> bytes:
        """CDR of the sample stamped ``stamp_ns`` whose signals (table order) are ``values``."""
        doubles = [0.0] * self.fields
        for j, v in zip(self.at, values):
            doubles[j] = float(v)
        sec, nanosec = divmod(stamp_ns, 1_000_000_000)
        return self.struct.pack(ENCAPSULATION, sec, nanosec, len(self.frame), self.frame, *doubles)

    def unpack(self, data: bytes) -> tuple[int, tuple]:
        """``(stamp_ns, signals in table order)`` of one message's CDR."""
        items = self.struct.unpack(data)
        return items[1] * 1_000_000_000 + items[2], self._pick(items)


WIRE = {t.name: Wire(t) for t in TOPICS}


def message_class(topic: Topic):
    """The rclpy message class of a topic (imported on demand: this module needs no ROS)."""
    import importlib
    pkg, _, name = topic.msgtype.split("/")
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


_SETTERS = {t.name: [_setter(f) for f, _ in t.signals.values()] for t in TOPICS}
_GETTERS = {t.name: [_getter(f) for f, _ in t.signals.values()] for t in TOPICS}


def set_signals(msg, topic: Topic, values) -> None:
    """Write the topic's signals (in table order) into a message."""
    for setter, v in zip(_SETTERS[topic.name], values):
        setter(msg, float(v))


def get_signals(msg, topic: Topic) -> tuple:
    """Read the topic's signals (in table order) from a message."""
    return tuple(g(msg) for g in _GETTERS[topic.name])
