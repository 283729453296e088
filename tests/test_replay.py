"""Replay: a subscriber in another process receives every recorded message, in order, with the
recorded stamps, and /clock follows the stamps."""
import json
import os
import subprocess
import sys
import textwrap

import numpy as np

from hdd_bench.bag import read_run_bag
from hdd_bench.config import build_run
from hdd_bench.direct import run_direct
from hdd_bench.domain import claim_domain, release_domain

SUBSCRIBER = textwrap.dedent("""
    import json, sys, time
    import rclpy
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock
    import importlib
    topics, expected, out, n_clock = json.loads(sys.argv[1]), int(sys.argv[2]), sys.argv[3], int(sys.argv[4])
    rclpy.init()
    node = rclpy.create_node("replay_listener")
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5000, reliability=ReliabilityPolicy.RELIABLE)
    got = {t: [] for t in topics}
    clocks = []
    for t, msgtype in topics.items():     # a plain subscriber: the types the bag says, nothing of ours
        pkg, _, name = msgtype.split("/")
        node.create_subscription(getattr(importlib.import_module(pkg + ".msg"), name), t,
            lambda m, t=t: got[t].append(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec), qos)
    node.create_subscription(Clock, "/clock", lambda m: clocks.append(m.clock.sec * 10**9 + m.clock.nanosec), qos)
    deadline = time.monotonic() + 120
    # topics are independent streams: wait for all of each, /clock included
    while (sum(map(len, got.values())) < expected or len(clocks) < n_clock) and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.1)
    json.dump({"got": got, "clocks": clocks}, open(out, "w"))
""")


def test_replay_delivers_every_message_in_order_with_its_stamp(tmp_path):
    cfg = build_run("sine100", "fb", bench={"duration_s": 0.02, "settle_s": 0.005})
    run_direct(cfg, tmp_path / "bag")
    bag = read_run_bag(tmp_path / "bag")
    topics = [t for t in bag.stamps_ns if not t.startswith("/bench/")]
    expected = sum(bag.stamps_ns[t].size for t in topics)
    from hdd_bench.bag import bag_topics
    types = {t: bag_topics(bag.config)[t].msgtype for t in topics}
    domain = claim_domain()
    try:
        env = {**os.environ, "ROS_DOMAIN_ID": str(domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
        listener = subprocess.Popen([sys.executable, "-c", SUBSCRIBER, json.dumps(types), str(expected),
                                     str(tmp_path / "got.json"), str(bag.stamps_ns["/drive/pes"].size)], env=env)
        r = subprocess.run([sys.executable, "-m", "hdd_bench.cli", "replay", str(tmp_path / "bag"), "--rate", "0.5",
                            "--wait-subscribers", "1"], env=env, capture_output=True, text=True, timeout=180)
        assert r.returncode == 0, r.stderr[-2000:]
        listener.wait(timeout=150)
    finally:
        release_domain(domain)
    got = json.loads((tmp_path / "got.json").read_text())
    for t in topics:
        np.testing.assert_array_equal(np.array(got["got"][t], dtype=np.int64), bag.stamps_ns[t], err_msg=t)
    clocks = np.array(got["clocks"])
    assert np.all(np.diff(clocks) > 0)
    assert set(bag.stamps_ns["/drive/pes"].tolist()) <= set(clocks.tolist())


def test_replay_refuses_a_foreign_bag_plainly(tmp_path):
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "metadata.yaml").write_text("not: a bag\n")
    r = subprocess.run([sys.executable, "-m", "hdd_bench.cli", "replay", str(tmp_path / "junk")],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "Traceback" not in r.stderr and "junk" in r.stderr
