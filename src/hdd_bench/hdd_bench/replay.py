"""Replay a run bag onto the ROS graph: every recorded message as it was recorded (the CDR
bytes themselves), in log-time order, with ``/clock`` set from the stamps, so a node or tool
with ``use_sim_time`` sees the run again.

The pace is ``rate`` times real time in simulated seconds (20 kHz runs are dense: a subscriber
that cannot keep up at 1x is better served at ``--rate 0.1``).  Topics are reliable with a deep
queue; ``wait_subscribers`` holds the start until that many subscribers have matched every
sample topic, so a subscriber started first misses nothing.
"""
from __future__ import annotations

import importlib
import time
from pathlib import Path

from hdd_common.ros_node import localhost_env

from .bag import BagError, read_run_bag


def _message_class(msgtype: str):
    pkg, _, name = msgtype.split("/")
    try:
        return getattr(importlib.import_module(f"{pkg}.msg"), name)
    except (ImportError, AttributeError):
        raise BagError(f"message type {msgtype} is not installed here; cannot publish it") from None


def replay(path: Path | str, rate: float = 1.0, loop: bool = False, wait_subscribers: int = 0,
           wait_timeout_s: float = 30.0, log=print) -> int:
    """Publish the bag at ``path``; returns the number of messages published (one pass)."""
    if not rate > 0:
        raise ValueError(f"--rate {rate}: give a positive factor of real time, e.g. 1 or 0.1")
    path = Path(path)
    read_run_bag(path, topics=set())          # refuses a foreign or broken bag with its reason
    localhost_env()
    import rclpy
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from rosbags.rosbag2 import Reader
    from rosgraph_msgs.msg import Clock

    from .domain import install_stop_signals
    install_stop_signals()
    context = rclpy.Context()
    rclpy.init(context=context, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    node = rclpy.create_node("hdd_replay", context=context)
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5000, reliability=ReliabilityPolicy.RELIABLE)
    published = 0
    try:
        with Reader(path) as reader:
            pubs = {c.id: node.create_publisher(_message_class(c.msgtype), c.topic, qos) for c in reader.connections}
            clock = node.create_publisher(Clock, "/clock", qos)
            sample_topics = [c.topic for c in reader.connections if not c.topic.startswith("/bench/")]
            if wait_subscribers:
                deadline = time.monotonic() + wait_timeout_s
                while any(node.count_subscribers(t) < wait_subscribers for t in sample_topics):
                    if time.monotonic() > deadline:
                        short = [t for t in sample_topics if node.count_subscribers(t) < wait_subscribers]
                        raise BagError(f"replay: no {wait_subscribers} subscriber(s) on {', '.join(short)} "
                                       f"after {wait_timeout_s:.0f} s")
                    time.sleep(0.02)
            log(f"replaying {path} ({', '.join(sorted({c.topic for c in reader.connections}))}) at {rate:g}x")
            while True:
                t0_wall, t0_sim, last = time.monotonic(), None, None
                count = 0
                for conn, stamp, data in reader.messages():
                    if t0_sim is None:
                        t0_sim = stamp
                    ahead = t0_wall + (stamp - t0_sim) * 1e-9 / rate - time.monotonic()
                    if ahead > 0.002:
                        time.sleep(ahead)
                    if stamp != last:
                        clock.publish(Clock(clock=_time(stamp)))
                        last = stamp
                    pubs[conn.id].publish(bytes(data))
                    count += 1
                published = published or count
                if not loop:
                    break
            # reliable delivery ends with the publisher: wait until every reader has acknowledged
            from rclpy.duration import Duration
            for pub in list(pubs.values()) + [clock]:
                pub.wait_for_all_acked(Duration(seconds=wait_timeout_s))
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    return published


def _time(stamp_ns: int):
    from builtin_interfaces.msg import Time
    return Time(sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000)
