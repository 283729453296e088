"""Replay: a subscriber in another process receives every recorded message, in order, with the
recorded stamps, and /clock follows the stamps."""
import itertools
import json
import os
import re
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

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


# A deliberately slow reader in another process: a plain rclpy subscriber (KEEP_ALL, reliable)
# that sleeps in each callback and counts what it gets; it ends 3 s after the last message.
# Its middleware queue is kept small (Fast DDS's default reader limits, lowered by a profile in
# its environment only), so a short bag already leaves it behind at the DDS level, where the
# replay's publishers would overwrite what it has not acknowledged.
SLOW_READER = textwrap.dedent("""
    import importlib, json, sys, time
    import rclpy
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock
    topics, out, delay = json.loads(sys.argv[1]), sys.argv[2], float(sys.argv[3])
    rclpy.init()
    node = rclpy.create_node("slow_reader")
    qos = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE)
    got = dict.fromkeys(list(topics) + ["/clock"], 0)
    last = [None]
    def counter(t):
        def callback(_msg):
            got[t] += 1
            last[0] = time.monotonic()
            time.sleep(delay)
        return callback
    for t, msgtype in topics.items():
        pkg, _, name = msgtype.split("/")
        node.create_subscription(getattr(importlib.import_module(pkg + ".msg"), name), t, counter(t), qos)
    node.create_subscription(Clock, "/clock", counter("/clock"), qos)
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline and (last[0] is None or time.monotonic() - last[0] < 3):
        rclpy.spin_once(node, timeout_sec=0.1)
    json.dump(got, open(out, "w"))
""")

SMALL_READER_QUEUE = """<?xml version="1.0" encoding="UTF-8" ?>
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_reader profile_name="small_queue" is_default_profile="true">
    <topic><resourceLimitsQos><max_samples>50</max_samples><max_instances>1</max_instances>
      <max_samples_per_instance>50</max_samples_per_instance><allocated_samples>50</allocated_samples>
    </resourceLimitsQos></topic>
  </data_reader>
</profiles>
"""


@pytest.fixture(scope="module")
def short_bag(tmp_path_factory):
    """0.05 s of a recorded run: 1000 messages on each of six sample topics, 1000 /clock stamps."""
    out = tmp_path_factory.mktemp("replay") / "bag"
    run_direct(build_run("sine100", "fb", bench={"duration_s": 0.05, "settle_s": 0.005}), out)
    bag = read_run_bag(out)
    from hdd_bench.bag import bag_topics
    topics = [t for t in bag.stamps_ns if not t.startswith("/bench/")]
    sent = {t: int(bag.stamps_ns[t].size) for t in topics}
    from rosbags.rosbag2 import Reader
    with Reader(out) as reader:                     # one /clock per change of log time, as replay sends
        stamps = [stamp for _c, stamp, _d in reader.messages()]
    sent["/clock"] = 1 + sum(a != b for a, b in itertools.pairwise(stamps))
    return out, {t: bag_topics(bag.config)[t].msgtype for t in topics}, sent


def _replay_to_slow_reader(tmp_path, short_bag, *replay_args):
    bag, types, sent = short_bag
    (tmp_path / "small.xml").write_text(SMALL_READER_QUEUE)
    domain = claim_domain()
    try:
        env = {**os.environ, "ROS_DOMAIN_ID": str(domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
        for v in ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE"):
            env.pop(v, None)
        reader = subprocess.Popen([sys.executable, "-c", SLOW_READER, json.dumps(types), str(tmp_path / "got.json"),
                                   "0.001"], env={**env, "FASTRTPS_DEFAULT_PROFILES_FILE": str(tmp_path / "small.xml")})
        t0 = time.monotonic()
        r = subprocess.run([sys.executable, "-m", "hdd_bench.cli", "replay", str(bag), "--wait-subscribers", "1",
                            "--window", "100", *replay_args], env=env, capture_output=True, text=True, timeout=60)
        took = time.monotonic() - t0
        reader.wait(timeout=60)
    finally:
        release_domain(domain)
    got = json.loads((tmp_path / "got.json").read_text())
    print(f"replay {' '.join(replay_args)}: exit {r.returncode} after {took:.1f} s; sent {sent}; got {got}\n{r.stderr}")
    return r, sent, got


def test_lossless_replay_waits_for_a_slow_reader_in_another_process(tmp_path, short_bag):
    r, sent, got = _replay_to_slow_reader(tmp_path, short_bag, "--rate", "1")     # lossless: --wait-subscribers
    assert r.returncode == 0, r.stderr[-3000:]
    assert "lossless" in r.stderr and "replayed" in r.stderr
    assert got == sent


def test_paced_replay_never_claims_success_when_a_reader_missed_messages(tmp_path, short_bag):
    r, sent, got = _replay_to_slow_reader(tmp_path, short_bag, "--rate", "1000", "--no-lossless")
    short = {t: sent[t] - got[t] for t in sent if got[t] < sent[t]}
    if not short:
        assert r.returncode == 0, r.stderr[-3000:]
        return
    assert r.returncode == 1, f"the reader missed {short} and the replay said: {r.stderr[-3000:]}"
    assert "replayed" not in r.stderr and "Traceback" not in r.stderr
    for t, missed in short.items():
        # the topic, the reader by its node's name, and an upper bound of what it missed
        line = re.search(rf"^  {re.escape(t)}: reader\(s\) [^:]*slow_reader[^:]*: may have missed up to (\d+) of "
                         rf"{sent[t]} messages", r.stderr, re.MULTILINE)
        assert line, (t, r.stderr[-3000:])
        assert int(line.group(1)) >= missed, (t, missed, line.group(0))
