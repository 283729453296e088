"""A plain rclpy reader for the replay tests, run in a process of its own: it subscribes to the
topics it is given (the types the bag says, nothing of the bench's) with the QoS it is given,
optionally sleeps in each callback, and writes the stamps it got per topic as JSON.

It ends once it holds ``expect`` (messages per topic, when given).  The stop file says the
replay is over: it then takes what its queue still holds and ends once nothing has come for
``idle_s`` (at once if nothing ever came); at ``deadline_s`` in any case.

    python replay_reader.py '{"name": ..., "topics": {topic: type}, "history": "last"|"all",
                              "depth": 10, "reliability": "reliable"|"best_effort",
                              "delay_s": 0.0, "out": PATH, "stop": PATH, "idle_s": 3, "deadline_s": 120,
                              "expect": {topic: count} or null}'
"""
import importlib
import json
import os
import sys
import time

import rclpy
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock


def _stamp_ns(stamp) -> int:
    return stamp.sec * 10**9 + stamp.nanosec


def main(cfg: dict) -> None:
    rclpy.init()
    node = rclpy.create_node(cfg["name"])
    qos = QoSProfile(history=HistoryPolicy.KEEP_ALL if cfg["history"] == "all" else HistoryPolicy.KEEP_LAST,
                     depth=cfg.get("depth", 10),
                     reliability=ReliabilityPolicy.BEST_EFFORT if cfg.get("reliability") == "best_effort"
                     else ReliabilityPolicy.RELIABLE)
    got = {t: [] for t in list(cfg["topics"]) + ["/clock"]}
    last = [None]
    delay = cfg.get("delay_s", 0.0)

    def record(topic, stamp):
        got[topic].append(stamp)
        last[0] = time.monotonic()
        if delay:
            time.sleep(delay)          # a slow consumer: the callback is what lags, not the middleware
    for topic, msgtype in cfg["topics"].items():
        pkg, _, name = msgtype.split("/")
        node.create_subscription(getattr(importlib.import_module(pkg + ".msg"), name), topic,
                                 lambda m, t=topic: record(t, _stamp_ns(m.header.stamp)), qos)
    node.create_subscription(Clock, "/clock", lambda m: record("/clock", _stamp_ns(m.clock)), qos)
    deadline = time.monotonic() + cfg.get("deadline_s", 120)
    expect = cfg.get("expect") or {}
    try:
        while time.monotonic() < deadline:
            if expect and all(len(got[t]) >= n for t, n in expect.items()):
                break
            if os.path.exists(cfg["stop"]) and (last[0] is None or time.monotonic() - last[0] > cfg.get("idle_s", 3)):
                break
            rclpy.spin_once(node, timeout_sec=0.05)
    finally:
        with open(cfg["out"], "w") as f:
            json.dump(got, f)
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main(json.loads(sys.argv[1]))
