"""hdd-bench run --live: a run served on the Foxglove WebSocket protocol while it runs, checked
with a client of the protocol's own (tests/foxglove_client.py, on the websockets library): the
decimated samples arrive in order, equal to the bag's at those indices; a client that never reads
or goes away changes nothing in the bag."""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from rosbags.typesys import Stores, get_typestore

from hdd_bench.bags import read_run_bag
from hdd_bench.run import Bench, LiveServer, serve_bag
from hdd_common.topics import STATUS_TOPIC

sys.path.insert(0, str(Path(__file__).parent))
from foxglove_client import FoxgloveClient, StalledClient  # from tests/, put on sys.path above

STORE = get_typestore(Stores.ROS2_JAZZY)
TOPICS = ["/drive/pes", "/clock", "/drive/base_accel", "/fxlms_ff/weights", "/bench/run_status"]


def bag_messages(path: Path) -> list[tuple[str, int, bytes]]:
    """Every message of a bag's MCAP, in the file's order: (topic, log time [ns], CDR)."""
    with open(next(Path(path).glob("*.mcap")), "rb") as f:
        return [(ch.topic, m.log_time, bytes(m.data)) for _, ch, m in make_reader(f).iter_messages(log_time_order=False)]


def run(out: Path, live=None, duration_s=0.1, controllers="fxlmsad", mode="direct"):
    with Bench(mode, out, live=live) as bench:
        cfg = bench.configure("sine40", controllers, duration_s=duration_s, bench={"settle_s": 0})
        res = bench.run_config(cfg)
    assert res.status == "ok"
    return res.bag


@pytest.mark.parametrize("mode", ["direct", "single"])
def test_client_receives_the_decimated_samples_of_the_bag(tmp_path, mode):
    # the direct mode's recorder thread and the graph modes' recorder feed it alike
    with LiveServer(port=0, rate_hz=1000.0) as live:
        client = FoxgloveClient(live.url)
        # advertised before any run: the viewer subscribes first
        client.subscribe(["/drive/pes", "/clock"])
        assert live.wait_for_subscriber("/drive/pes", 10)
        assert client.channels["/drive/pes"]["encoding"] == "cdr"
        assert client.channels["/drive/pes"]["schemaEncoding"] == "ros2msg"
        bag_path = run(tmp_path, live=live, duration_s=0.1 if mode == "direct" else 0.03, mode=mode)
        live.flush()
        bag = read_run_bag(bag_path)
        ts_ns = int(round(bag.ts * 1e9))
        step = int(round(1 / (bag.ts * 1000.0)))          # 20 kHz to 1 kHz: every 20th sample
        n = bag.signals["pes"].size
        want = np.arange(0, n, step)
        got = client.wait_for("/drive/pes", want.size)
        clock = client.wait_for("/clock", want.size)
        client.close()
    assert live.error == ""
    assert [t for t, _ in got] == list(want * ts_ns)            # in order, at those indices, none missing
    raw = {t: d for topic, t, d in bag_messages(bag_path) if topic == "/drive/pes"}
    assert [d for _, d in got] == [raw[int(k) * ts_ns] for k in want]     # the bag's own CDR
    msgs = [STORE.deserialize_cdr(d, "geometry_msgs/msg/Vector3Stamped") for _, d in got]
    np.testing.assert_array_equal([m.vector.y for m in msgs], bag.signals["pes"][want])
    np.testing.assert_array_equal([m.vector.x for m in msgs], bag.signals["pes_adc"][want])
    assert [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in msgs] == list(want * ts_ns)
    assert [t for t, _ in clock] == list(want * ts_ns)
    # the channel's schema is the message definition Foxglove parses
    schema = client.channels["/drive/pes"]["schema"]
    assert schema.startswith("std_msgs/Header header\ngeometry_msgs/Vector3 vector\n") and "MSG: geometry_msgs/Vector3" in schema


def _same_bag(a: Path, b: Path) -> None:
    ma, mb = bag_messages(a), bag_messages(b)
    assert [m for m in ma if m[0] != STATUS_TOPIC] == [m for m in mb if m[0] != STATUS_TOPIC]
    status = [[json.loads(STORE.deserialize_cdr(d, "std_msgs/msg/String").data) for t, _, d in m if t == STATUS_TOPIC]
              for m in (ma, mb)]
    for s in status:          # the wall time is the only thing two runs of the same configuration differ in
        s[0].pop("wall_s")
    assert status[0] == status[1]


def test_stalled_and_vanished_clients_leave_the_bag_unchanged(tmp_path):
    plain = run(tmp_path / "plain", duration_s=2.0)
    # a tiny queue and backlog, so the stalled viewer's frames and the served blocks are dropped
    with LiveServer(port=0, queue_blocks=1, backlog=8) as live:
        gone = FoxgloveClient(live.url)
        gone.subscribe(TOPICS)
        stalled = StalledClient(live.url, [gone.channels[t]["id"] for t in TOPICS])
        with live._subscribed:
            assert live._subscribed.wait_for(lambda: live.subscriptions["/drive/pes"] == 2, 10)
        gone.close()                  # goes away before the run
        live_bag = run(tmp_path / "live", live=live, duration_s=2.0)
        live.flush()
        assert live.sent > 0
        # the stalled viewer's queue filled: it lost its oldest messages, the run nothing
        (client,) = live._server.clients
        assert client.dropped > 0
        stalled.vanish()
    _same_bag(plain, live_bag)


def test_replay_live_serves_the_bag(tmp_path):
    bag_path = run(tmp_path, controllers="fb")
    bag = read_run_bag(bag_path)
    ts_ns = int(round(bag.ts * 1e9))
    with LiveServer(port=0, rate_hz=500.0) as live:
        client = FoxgloveClient(live.url)
        client.subscribe(["/drive/pes"])
        assert live.wait_for_subscriber("/drive/pes", 10)
        serve_bag(bag_path, live, rate=0)
        live.flush()
        want = np.arange(0, bag.signals["pes"].size, 40)
        got = client.wait_for("/drive/pes", want.size)
        client.close()
    raw = {t: d for topic, t, d in bag_messages(bag_path) if topic == "/drive/pes"}
    assert [t for t, _ in got] == list(want * ts_ns)
    assert [d for _, d in got] == [raw[int(k) * ts_ns] for k in want]


def test_a_bad_rate_is_refused():
    with pytest.raises(ValueError, match="--live-rate"):
        LiveServer(port=0, rate_hz=0)


def test_the_benchmark_measures_live_in_the_same_invocation():
    from hdd_bench.perf.benchmark import measure_live
    row = measure_live(0.05, pairs=1)
    # a 0.05 s run at 20 kHz served at 1 kHz: 50 samples per sample topic, with /clock beside them
    assert row["sim_s"] == pytest.approx(0.05) and row["rate_hz"] == 1000.0
    assert row["messages_sent"] >= 50 * 2 and row["frames_received"] > 0 and row["slowdown"] > 0


def test_the_live_server_module_does_not_import_rclpy():
    import subprocess
    code = ("import sys, hdd_bench.run.live as m; s = m.LiveServer(port=0); s.close(); "
            "sys.exit(1 if 'rclpy' in sys.modules else 0)")
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0


def test_the_commands_take_live(tmp_path):
    import subprocess
    exe = [sys.executable, "-m", "hdd_bench.cli"]
    run_ = subprocess.run(exe + ["run", "--profile", "sine40", "--controllers", "fb", "--duration", "0.05",
                                 "--set", "bench.settle_s=0", "--out", str(tmp_path), "--live", "0"],
                          capture_output=True, text=True, timeout=300)
    assert run_.returncode == 0, run_.stderr
    assert "live on ws://127.0.0.1:" in run_.stderr
    replay = subprocess.run(exe + ["replay", str(tmp_path / "sine40_fb"), "--live", "0", "--rate", "0"],
                            capture_output=True, text=True, timeout=300)
    assert replay.returncode == 0, replay.stderr
    assert "served" in replay.stderr and "rclpy" not in replay.stderr
    bad = subprocess.run(exe + ["run", "--profile", "sine40", "--duration", "0.05", "--out", str(tmp_path / "b"),
                                "--live", "0", "--live-rate", "-1"], capture_output=True, text=True, timeout=300)
    assert bad.returncode == 2 and "--live-rate" in bad.stderr


def test_a_campaign_serves_each_run_in_a_session_of_its_own(tmp_path):
    from hdd_bench.campaigns import run_campaign
    camp = tmp_path / "c.yaml"
    camp.write_text("campaign: tiny\ndefaults:\n  bench: {duration_s: 0.05, settle_s: 0}\nruns:\n"
                    "  - profiles: [sine200]\n    controllers: [fb]\n"
                    "  - profiles: [sine200]\n    controllers: [fb]\n    tag: again\n")
    with LiveServer(port=0) as live:
        client = FoxgloveClient(live.url)
        client.subscribe(["/drive/pes"])
        assert live.wait_for_subscriber("/drive/pes", 10)
        run_campaign(camp, tmp_path / "out", quiet=True, live=live)
        live.flush()
        got = client.wait_for("/drive/pes", 100)
        client.close()
    # 0.05 s at 1 kHz per run, each run's time from 0 again, in a new session
    stamps = [t for t, _ in got]
    assert stamps == 2 * [k * 1_000_000 for k in range(50)]
    assert len(set(client.sessions)) == 2
