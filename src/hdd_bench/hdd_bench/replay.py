"""Replay a run bag onto the ROS graph: every recorded message as it was recorded (the CDR
bytes themselves), in log-time order, with ``/clock`` set from the stamps, so a node or tool
with ``use_sim_time`` sees the run again.

The pace is ``rate`` times real time in simulated seconds (20 kHz runs are dense: a subscriber
that cannot keep up at 1x is better served at ``--rate 0.1``).  Topics are reliable and keep
the last ``window`` messages; ``wait_subscribers`` holds the start until that many subscribers
have matched every sample topic, so a subscriber started first misses nothing.

Nothing is lost silently.  A reliable publisher that keeps the last ``window`` messages drops
the oldest when a reader is more than ``window`` behind, so the replay watches, per topic,
how far the matched reliable readers' acknowledgements lag:

- ``lossless`` (the default with ``wait_subscribers``): before a message would push one that
  is not yet acknowledged out of the history, the replay waits until every matched reliable
  reader has acknowledged everything sent on that topic, so the pace slows to the slowest
  reader and every message reaches every such reader.  A reader that acknowledges nothing for
  ``wait_timeout_s`` ends the replay with :class:`ReplayIncomplete` naming it.
- paced (``lossless=False``): the pace is kept; each message pushed out of the history before
  it was known to be acknowledged is counted as possibly missed, and the replay ends with
  :class:`ReplayIncomplete` naming the topic, its readers and that count (an upper bound: the
  acknowledgement state is only seen when all of a topic's messages are acknowledged).
"""
from __future__ import annotations

import importlib
import os
import tempfile
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from hdd_common.ros_node import localhost_env
from hdd_common.topics import clock_cdr

from .bag import BagError, read_run_bag

DEFAULT_WINDOW = 5000
PACED_GRACE_S = 0.05      # paced mode: how long a topic at its window waits for acknowledgements


class ReplayIncomplete(RuntimeError):
    """A matched reliable reader did not get every message; ``str()`` names the topics, readers
    and counts, ``published`` is what was sent, ``shortfalls`` the per-topic details."""

    def __init__(self, message: str, published: int, shortfalls: list[dict]):
        super().__init__(message)
        self.published = published
        self.shortfalls = shortfalls


@dataclass
class _Stream:
    """One publisher's acknowledgement bookkeeping (counts are messages sent on this topic)."""
    topic: str
    pub: object
    sent: int = 0
    acked: int = 0              # every message before this one is known acknowledged
    dropped: int = 0            # pushed out of the history before known acknowledged
    warned: bool = False
    behind: bool = False        # the last look at the boundary found unacknowledged messages
    tail: int = 0               # unacknowledged when the replay ended
    readers: dict = field(default_factory=dict)   # endpoint gid -> 'namespace/node' (None: not yet known)


# Fast DDS asks its readers for acknowledgements with a heartbeat every 3 s by default, so
# waiting for "all acknowledged" would take up to 3 s each time; the replay's writers beat every
# 10 ms instead (loopback traffic of a few bytes).  Only when the user has no Fast DDS profile of
# their own, and only where this process has not started Fast DDS yet (the CLI); otherwise the
# waits are as long as the heartbeat period in force, never less safe.
_WRITER_PROFILE = """<?xml version="1.0" encoding="UTF-8" ?>
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_writer profile_name="hdd_replay_writer" is_default_profile="true">
    <times><heartbeatPeriod><sec>0</sec><nanosec>10000000</nanosec></heartbeatPeriod></times>
  </data_writer>
</profiles>
"""
_PROFILE_VARS = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")


@contextmanager
def _prompt_heartbeats():
    if any(os.environ.get(v) for v in _PROFILE_VARS) or \
            os.environ.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp") not in ("", "rmw_fastrtps_cpp",
                                                                           "rmw_fastrtps_dynamic_cpp"):
        yield
        return
    fd, name = tempfile.mkstemp(prefix="hdd_replay_", suffix=".xml")
    try:
        with os.fdopen(fd, "w") as f:
            f.write(_WRITER_PROFILE)
        os.environ[_PROFILE_VARS[0]] = name
        yield
    finally:
        os.environ.pop(_PROFILE_VARS[0], None)
        os.unlink(name)


def _message_class(msgtype: str):
    pkg, _, name = msgtype.split("/")
    try:
        return getattr(importlib.import_module(f"{pkg}.msg"), name)
    except (ImportError, AttributeError):
        raise BagError(f"message type {msgtype} is not installed here; cannot publish it") from None


def replay(path: Path | str, rate: float = 1.0, loop: bool = False, wait_subscribers: int = 0,
           wait_timeout_s: float = 30.0, log=print, lossless: bool | None = None,
           window: int = DEFAULT_WINDOW) -> int:
    """Publish the bag at ``path``; returns the number of messages published (one pass).

    ``lossless`` defaults to ``bool(wait_subscribers)``.  Raises :class:`ReplayIncomplete` when
    a matched reliable reader fell behind (paced) or stopped acknowledging (lossless)."""
    if not rate > 0:
        raise ValueError(f"--rate {rate}: give a positive factor of real time, e.g. 1 or 0.1")
    if not window >= 1:
        raise ValueError(f"--window {window}: give a positive number of messages per topic")
    if lossless is None:
        lossless = bool(wait_subscribers)
    path = Path(path)
    read_run_bag(path, topics=set())          # refuses a foreign or broken bag with its reason
    localhost_env()
    import rclpy
    from rclpy.duration import Duration
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from rosbags.rosbag2 import Reader
    from rosgraph_msgs.msg import Clock

    from .domain import install_stop_signals
    install_stop_signals()
    context = rclpy.Context()
    with _prompt_heartbeats():
        rclpy.init(context=context, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    node = rclpy.create_node("hdd_replay", context=context)
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=window, reliability=ReliabilityPolicy.RELIABLE)
    now = Duration(seconds=0)
    grace = Duration(seconds=PACED_GRACE_S)
    probe_every = max(1, window // 8)
    published = 0

    unknown = "_NODE_NAME_UNKNOWN_"

    def note_readers(s: _Stream) -> None:
        """Remember the matched reliable readers of ``s.topic`` by endpoint, each by the best name
        rclpy has for it (``namespace/node``; a node's name arrives a moment after its endpoint)."""
        for info in node.get_subscriptions_info_by_topic(s.topic):
            if info.qos_profile.reliability != ReliabilityPolicy.RELIABLE:
                continue
            gid = tuple(info.endpoint_gid)
            if info.node_name and info.node_name != unknown:
                ns = info.node_namespace.rstrip("/")
                s.readers[gid] = f"{ns}/{info.node_name}"
            else:
                s.readers.setdefault(gid, None)

    def describe(s: _Stream) -> str:
        note_readers(s)
        names = sorted({n for n in s.readers.values() if n})
        nameless = sum(1 for n in s.readers.values() if not n)
        if nameless:
            names.append(f"{nameless} reader(s) whose node rclpy did not name")
        return ", ".join(names) or "a reader that has since gone"

    try:
        with Reader(path) as reader:
            streams = {c.id: _Stream(c.topic, node.create_publisher(_message_class(c.msgtype), c.topic, qos))
                       for c in reader.connections}
            clock = _Stream("/clock", node.create_publisher(Clock, "/clock", qos))
            everything = list(streams.values()) + [clock]
            sample_topics = [c.topic for c in reader.connections if not c.topic.startswith("/bench/")]
            if wait_subscribers:
                deadline = time.monotonic() + wait_timeout_s
                while any(node.count_subscribers(t) < wait_subscribers for t in sample_topics):
                    if time.monotonic() > deadline:
                        short = [t for t in sample_topics if node.count_subscribers(t) < wait_subscribers]
                        raise BagError(f"replay: no {wait_subscribers} subscriber(s) on {', '.join(short)} "
                                       f"after {wait_timeout_s:.0f} s")
                    time.sleep(0.02)
            for s in everything:
                note_readers(s)
            log(f"replaying {path} ({', '.join(sorted({c.topic for c in reader.connections}))}) at {rate:g}x, "
                + (f"lossless (waits for the slowest reliable reader every {window} messages per topic)"
                   if lossless else f"paced (a reader more than {window} messages behind loses some; "
                                    "the replay then says so)"))
            stalled = 0.0

            def send(s: _Stream, msg) -> None:
                nonlocal stalled
                if s.sent - s.acked >= window:
                    # the next message pushes s.acked out of the history: is it acknowledged?
                    if lossless:
                        t = time.monotonic()
                        if not s.pub.wait_for_all_acked(Duration(seconds=wait_timeout_s)):
                            lagging = [{"topic": s.topic, "readers": describe(s), "unacknowledged_max": s.sent - s.acked,
                                        "sent": s.sent}]
                            raise ReplayIncomplete(
                                f"replay stopped: {describe(s)} on {s.topic} had not acknowledged all of the last "
                                f"{s.sent - s.acked} messages within {wait_timeout_s:g} s "
                                f"({s.sent} sent on that topic); those readers miss the rest of the bag",
                                sum(x.sent for x in streams.values()), lagging)
                        s.acked = s.sent
                        stalled += time.monotonic() - t
                    elif s.pub.wait_for_all_acked(grace if not s.behind else now):
                        # (acknowledgements come in bursts: a reader that keeps up is seen caught up
                        # within a few ms, one that does not costs that wait once, not per message)
                        s.acked, s.behind = s.sent, False
                    else:
                        s.behind = True
                        s.dropped += 1
                        if not s.warned:
                            log(f"replay: a reader of {s.topic} ({describe(s)}) is more than {window} messages "
                                "behind in acknowledging; it may be losing messages (try --lossless or a lower --rate)")
                            s.warned = True
                elif s.sent % probe_every == 0 and s.sent > s.acked and s.pub.wait_for_all_acked(now):
                    s.acked = s.sent
                s.pub.publish(msg)
                s.sent += 1

            while True:
                t0_wall, t0_sim, last = time.monotonic(), None, None
                stalled = 0.0
                count = 0
                for conn, stamp, data in reader.messages():
                    if t0_sim is None:
                        t0_sim = stamp
                    # time spent waiting for readers moves the schedule on, it is not made up in a burst
                    ahead = t0_wall + stalled + (stamp - t0_sim) * 1e-9 / rate - time.monotonic()
                    if ahead > 0.002:
                        time.sleep(ahead)
                    if stamp != last:
                        send(clock, clock_cdr(stamp))      # the CDR, as the recorded topics go
                        last = stamp
                    send(streams[conn.id], bytes(data))
                    count += 1
                published = published or count
                if not loop:
                    break
            # reliable delivery ends with the publisher: wait until every reader has acknowledged
            for s in everything:
                note_readers(s)
                if not s.pub.wait_for_all_acked(Duration(seconds=wait_timeout_s)):
                    s.tail = s.sent - s.acked
                else:
                    s.acked, s.tail = s.sent, 0
            short = [s for s in everything if s.dropped or s.tail]
            if short:
                shortfalls = [{"topic": s.topic, "readers": describe(s), "sent": s.sent, "dropped_max": s.dropped,
                               "unacknowledged_at_end_max": min(s.tail, window)} for s in short]
                lines = []
                for f in shortfalls:
                    parts = []
                    if f["dropped_max"]:
                        parts.append(f"may have missed up to {f['dropped_max']} of {f['sent']} messages (dropped before "
                                     "all were acknowledged)")
                    if f["unacknowledged_at_end_max"]:
                        parts.append(f"up to {f['unacknowledged_at_end_max']} still unacknowledged "
                                     f"{wait_timeout_s:g} s after the end")
                    lines.append(f"  {f['topic']}: reader(s) {f['readers']}: {'; '.join(parts)}")
                raise ReplayIncomplete(f"replay incomplete: {len(short)} topic(s) had a reader that fell behind\n"
                                       + "\n".join(lines)
                                       + "\n  (replay with --lossless, or a lower --rate, to deliver everything)",
                                       published, shortfalls)
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    return published
