"""The node graph: the same samples in every execution mode (with the controller set swapped
between runs), none lost, isolated domains, clean shutdown, nodes started alone, controller
processes started and stopped around runs."""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import psutil
import pytest

from hdd_bench.bags.reader import read_run_bag

BIN = Path(sys.executable).parent
CAMPAIGN = """campaign: modes
runs:
  - profiles: [sine100, random]
    controllers: [fb, iir]
    bench: {duration_s: 0.06, settle_s: 0.01, seed: 4}
  - profiles: [inputfr]
    controllers: [fb]
    params: {shaker: {profile.points: 2, profile.f_start_hz: 200.0, profile.f_stop_hz: 400.0,
                      profile.dwell_s: 0.02}}
    bench: {settle_s: 0.005}
  # the adaptive and observer nodes, and a frozen run that loads the weights a training run saved
  - profiles: [sine100]
    controllers: [fxlmsad, dob]
    bench: {duration_s: 0.06, settle_s: 0.01, seed: 4}
  - profiles: [train]
    controllers: [fxlmsad]
    bench: {duration_s: 0.06, settle_s: 0.01, seed: 4}
  - profiles: [sine100]
    controllers: [fxlmsdob]
    bench: {duration_s: 0.06, settle_s: 0.01, seed: 4}
"""


def env_without_domain():
    env = dict(os.environ)
    env.pop("ROS_DOMAIN_ID", None)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    return env


def campaign(tmp_path, mode, name, extra=(), env=None, text=CAMPAIGN):
    f = tmp_path / "c.yaml"
    f.write_text(text)
    out = tmp_path / name
    r = subprocess.run([sys.executable, "-m", "hdd_bench.cli", "campaign", str(f), "--out", str(out), "--mode", mode,
                        *extra], capture_output=True, text=True, timeout=900, env=env or env_without_domain())
    return r, out


@pytest.fixture(scope="module")
def three_modes(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("modes")
    return {mode: campaign(tmp, mode, mode) for mode in ("direct", "single", "processes")}


def test_every_mode_records_the_same_samples(three_modes):
    for mode, (r, out) in three_modes.items():
        assert r.returncode == 0, f"{mode}: {r.stderr[-2000:]}"
    direct = three_modes["direct"][1]
    for run in ("sine100_fb", "sine100_iir", "random_fb", "random_iir", "inputfr_fb", "sine100_fxlmsad",
                "sine100_dob", "train_fxlmsad", "sine100_fxlmsdob"):
        ref = read_run_bag(direct / run)
        for mode in ("single", "processes"):
            bag = read_run_bag(three_modes[mode][1] / run)
            assert bag.status["status"] == "ok" and bag.config["mode"] == mode
            assert bag.config["config_hash"] == ref.config["config_hash"]
            assert set(bag.signals) == set(ref.signals)
            for sig, values in ref.signals.items():
                np.testing.assert_array_equal(bag.signals[sig], values, err_msg=f"{mode} {run} {sig}")
            np.testing.assert_array_equal(bag.weights, ref.weights, err_msg=f"{mode} {run} weights")
            np.testing.assert_array_equal(bag.weights_stamps_ns, ref.weights_stamps_ns)
    # the frozen run started from the training run's last weights and kept them
    train, frozen = read_run_bag(direct / "train_fxlmsad"), read_run_bag(direct / "sine100_fxlmsdob")
    assert np.any(train.weights[-1] != 0)
    np.testing.assert_array_equal(frozen.weights[0], train.weights[-1])
    np.testing.assert_array_equal(frozen.weights[-1], train.weights[-1])


def test_no_sample_is_lost_in_the_graph(three_modes):
    for mode in ("single", "processes"):
        out = three_modes[mode][1]
        for run in ("sine100_fb", "sine100_iir", "random_fb", "random_iir"):
            bag = read_run_bag(out / run)
            n = bag.config["samples"]
            assert n == 1200
            for topic, stamps in bag.stamps_ns.items():
                if topic.startswith("/bench"):
                    continue
                np.testing.assert_array_equal(stamps, np.arange(n) * 50_000, err_msg=f"{mode} {run} {topic}")


def test_controller_sets_swap_between_runs(three_modes):
    for mode in ("single", "processes"):
        out = three_modes[mode][1]
        fb, iir = read_run_bag(out / "sine100_fb"), read_run_bag(out / "sine100_iir")
        assert "/iir_ff/command" not in fb.stamps_ns and "/iir_ff/command" in iir.stamps_ns
        assert fb.config["controllers"] == ["servo"] and iir.config["controllers"] == ["servo", "iir_ff"]
        # the feedforward run that follows an fb run (and precedes another fb run) really acts
        assert np.std(iir.signal("pes")) < 0.6 * np.std(fb.signal("pes"))
        assert read_run_bag(out / "random_fb").config["controllers"] == ["servo"]


def test_campaign_shows_progress(three_modes):
    r, _ = three_modes["processes"]
    assert "[1/9] train_fxlmsad" in r.stderr and "[2/9] sine100_fb" in r.stderr   # training first
    assert "real time" in r.stderr and "ETA" in r.stderr


def test_two_benches_side_by_side_stay_apart(tmp_path):
    text = "campaign: twin\nruns:\n  - profiles: [sine200]\n    controllers: [fb]\n" \
           "    bench: {duration_s: 0.1, settle_s: 0.01}\n"
    procs = []
    for name in ("a", "b"):
        (tmp_path / name).mkdir()
        f = tmp_path / name / "c.yaml"
        f.write_text(text)
        procs.append(subprocess.Popen([sys.executable, "-m", "hdd_bench.cli", "campaign", str(f), "--out",
                                       str(tmp_path / name / "out"), "--mode", "processes", "--quiet"],
                                      env=env_without_domain(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                      text=True))
    results = [p.communicate(timeout=600) for p in procs]
    assert all(p.returncode == 0 for p in procs), results
    bags = [read_run_bag(tmp_path / n / "out" / "sine200_fb") for n in ("a", "b")]
    domains = {b.status["ros_domain_id"] for b in bags}
    assert len(domains) == 2
    # had they shared a graph, each recorder would have seen the other's samples twice over
    for b in bags:
        assert b.status["status"] == "ok"
        assert all(len(s) == 2000 for t, s in b.stamps_ns.items() if not t.startswith("/bench"))


def test_interrupt_finalizes_the_bag_and_leaves_no_node_process(tmp_path):
    out = tmp_path / "out"
    log = tmp_path / "stderr.log"
    with open(log, "w") as err:
        p = subprocess.Popen([sys.executable, "-m", "hdd_bench.cli", "run", "--profile", "sine100", "--duration", "20",
                              "--mode", "processes", "--out", str(out)], env=env_without_domain(),
                             stdout=subprocess.PIPE, stderr=err, text=True)
    me = psutil.Process(p.pid)
    deadline = time.monotonic() + 120
    children = []
    while time.monotonic() < deadline:           # until samples flow: a progress line with time > 0
        children = me.children(recursive=True) or children
        lines = [x for x in log.read_text().splitlines() if "s simulated" in x and not x.split(": ")[1].startswith("0.00/")]
        if lines:
            break
        time.sleep(0.2)
    p.send_signal(signal.SIGINT)
    try:
        p.communicate(timeout=60)
    finally:   # never leave a run behind, whatever the outcome
        for c in children + [me]:
            if c.is_running():
                c.kill()
    assert len(children) >= 4
    gone, alive = psutil.wait_procs(children, timeout=10)
    assert not alive, [c.cmdline() for c in alive]
    bag = read_run_bag(out / "sine100_fb")
    assert bag.status["status"].startswith("failed: interrupted at t=")
    n = bag.status["samples"]
    assert n > 0 and all(len(s) == n for t, s in bag.stamps_ns.items() if not t.startswith("/bench"))


def test_nodes_started_alone_with_ros_args(tmp_path):
    env = env_without_domain()
    env["ROS_DOMAIN_ID"] = str(150 + os.getpid() % 50)
    params = Path(__file__).resolve().parents[1] / "config" / "params"
    nodes = [subprocess.Popen([str(BIN / f"{n}_node"), "--ros-args", "--params-file", str(params / f"{n}.yaml"),
                               "-p", "use_sim_time:=true"], env=env, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)
             for n in ("shaker", "drive_plant", "accel_pair", "servo")]
    try:
        f = tmp_path / "c.yaml"
        f.write_text("campaign: alone\nruns:\n  - profiles: [sine100]\n    controllers: [fb]\n"
                     "    bench: {duration_s: 0.03, settle_s: 0.01}\n")
        r = subprocess.run([str(BIN / "bench_node"), "--ros-args", "-p", f"campaign:={f}", "-p",
                            f"out:={tmp_path / 'out'}"], env=env, capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr[-2000:]
    finally:
        for n in nodes:
            n.send_signal(signal.SIGINT)
        for n in nodes:
            n.wait(timeout=20)
    bag = read_run_bag(tmp_path / "out" / "sine100_fb")
    assert bag.status["status"] == "ok" and bag.status["samples"] == 600
    assert json.loads(json.dumps(bag.config))["params"]["servo"]["gain_scale"] == 2.0


def test_controller_processes_can_live_for_one_run(tmp_path):
    text = "campaign: swap\nruns:\n  - profiles: [sine100, sine200]\n    controllers: [iir]\n" \
           "    bench: {duration_s: 0.03, settle_s: 0.01}\n"
    r, out = campaign(tmp_path, "processes", "out", extra=("--quiet",), text=text)
    assert r.returncode == 0, r.stderr
    # the launcher keeps controllers for the campaign by default
    a, b = (read_run_bag(out / x).status["node_pids"] for x in ("sine100_iir", "sine200_iir"))
    assert a == b
    f = tmp_path / "c2.yaml"
    f.write_text(text)
    r = subprocess.run([str(BIN / "hdd-launch"), "--mode", "processes", "--campaign", str(f), "--out",
                        str(tmp_path / "swap"), "--controller-processes", "run"], env=env_without_domain(),
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    a, b = (read_run_bag(tmp_path / "swap" / x).status["node_pids"] for x in ("sine100_iir", "sine200_iir"))
    assert a["servo"] != b["servo"] and a["iir_ff"] != b["iir_ff"]   # fresh controller processes each run
    assert a["drive_plant"] == b["drive_plant"]           # the plant stays up


def test_a_diverging_controller_node_stops_the_run_with_its_reason(tmp_path):
    """The FxLMS node reports divergence on /bench/faults; the bench ends the run there, with a
    readable bag holding the same samples the direct mode keeps."""
    args = ["run", "--profile", "sine100", "--controllers", "fxlmsad", "--duration", "0.05",
            "--set", "fxlms_ff.weight_limit=1e-6", "--set", "bench.settle_s=0.01"]
    bags = {}
    for mode in ("direct", "single"):
        r = subprocess.run([sys.executable, "-m", "hdd_bench.cli", *args, "--mode", mode,
                            "--out", str(tmp_path / mode)], capture_output=True, text=True, timeout=300,
                           env=env_without_domain())
        assert r.returncode == 1 and "Traceback" not in r.stderr, r.stderr[-2000:]
        bags[mode] = read_run_bag(tmp_path / mode / "sine100_fxlmsad")
    for b in bags.values():
        assert b.status["status"].startswith("failed: fxlms_ff: diverged"), b.status
        assert 0 < b.status["samples"] < 1000
    assert bags["single"].status["samples"] == bags["direct"].status["samples"]
    np.testing.assert_array_equal(bags["single"].signal("pes"), bags["direct"].signal("pes"))


def test_a_graph_run_records_each_process_cpu_over_its_lockstep(three_modes):
    """Where a graph run's CPU went: each node process's and the bench's, from the first /clock to
    the last sample, bounded by what the machine's cores could give over that time."""
    for mode, nodes in (("single", set()), ("processes", {"shaker", "drive_plant", "accel_pair", "servo",
                                                          "fxlms_ff", "disturbance_observer"})):
        status = read_run_bag(three_modes[mode][1] / "sine100_fxlmsdob").status
        cpu, wall = status["lockstep_cpu_s"], status["lockstep_wall_s"]
        assert set(cpu) == nodes | {"bench"}, (mode, cpu)
        tick = 1.0 / os.sysconf("SC_CLK_TCK")               # /proc counts CPU in clock ticks
        assert all(v >= 0 for v in cpu.values()) and cpu["bench"] > 0, (mode, cpu)
        assert sum(cpu.values()) <= os.cpu_count() * wall + len(cpu) * tick, (mode, cpu, wall)


def test_in_one_process_every_node_keeps_sim_time_from_the_bench_clock_not_a_subscription_each(tmp_path):
    """Single mode: every node runs on sim time (``use_sim_time`` true, its clock the run's), set
    as the bench publishes /clock; the only /clock readers are the nodes that gate on it.  A node
    told ``use_sim_time := false`` goes back to the system clock."""
    from rclpy.parameter import Parameter

    from hdd_bench.run.build import build_run
    from hdd_bench.run.graph.runner import GraphRunner
    cfg = build_run("sine100", "fb", bench={"duration_s": 0.02, "settle_s": 0.0})
    with GraphRunner("single", tmp_path / "logs") as graph:
        sent, readers = [], []
        publish = graph.bench.publish_clock

        def publish_clock(k, ts_ns):
            if len(sent) == 10:     # mid-run: the /clock readers, and the nodes' own /clock subscriptions
                readers.append((graph.bench.count_subscribers("/clock"),
                                sum(s.topic_name == "/clock" for n in graph.nodes.values() for s in n.subscriptions)))
            sent.append(k * ts_ns)
            publish(k, ts_ns)
        graph.bench.publish_clock = publish_clock
        assert graph.run(cfg, tmp_path / "run").status == "ok"
        assert sent[-1] > 0
        for name, node in graph.nodes.items():
            assert node.get_parameter("use_sim_time").value is True, name
            assert node.get_clock().ros_time_is_active, name
            assert node.get_clock().now().nanoseconds == sent[-1], name
        (count, gating), = readers
        assert 0 < gating < len(graph.nodes) and count == gating
        plant = graph.nodes["drive_plant"]
        assert plant.set_parameters([Parameter("use_sim_time", value=False)])[0].successful
        assert not plant.get_clock().ros_time_is_active
        assert abs(plant.get_clock().now().nanoseconds - time.time_ns()) < 5e9


def test_a_graph_that_ends_leaves_no_dds_participant_behind(tmp_path):
    """A single-mode graph's participant (its threads and UDP sockets) closes when the runner
    exits, not when the garbage collector next runs: a scorecard runs graph after graph in one
    process, and a dozen leftover participants hid a new graph's own services for 20-60 s."""
    from hdd_bench.run.build import build_run
    from hdd_bench.run.graph.runner import GraphRunner
    me = psutil.Process()
    cfg = build_run("sine100", "fb", bench={"duration_s": 0.01, "settle_s": 0.0})
    with GraphRunner("single", tmp_path / "logs") as graph:     # the first one loads what stays loaded
        assert graph.run(cfg, tmp_path / "run0").status == "ok"
    def threads_and_udp():
        return me.num_threads(), len(me.net_connections(kind="udp"))
    before = threads_and_udp()
    for i in range(3):
        with GraphRunner("single", tmp_path / "logs") as graph:
            assert graph.run(cfg, tmp_path / f"run{i + 1}").status == "ok"
            during = threads_and_udp()
        after = threads_and_udp()
        # a participant left behind is 8 threads and 5 sockets; an earlier test's thread may end meanwhile
        assert after[0] <= before[0] + 2 and after[1] <= before[1], (before, during, after)
    assert during[0] >= before[0] + 6 and during[1] >= before[1] + 4     # a graph that runs has a participant


def test_what_a_graph_runs_writer_keeps_is_what_its_bag_reads_back(tmp_path):
    """A population's worker summarizes a graph run from what the recorder's writer kept: the
    blocks and the weights the nodes sent, as the bag holds them."""
    from test_bag import assert_same_bag

    from hdd_bench.analysis.metrics import METRIC_SIGNALS, metric_topics
    from hdd_bench.run.build import build_run
    from hdd_bench.run.graph.runner import GraphRunner
    cfg = build_run("random", "fxlms", bench={"duration_s": 0.3, "settle_s": 0.05},
                    layers=[("t", {"fxlms_ff": {"mode": "adapt"}})])
    with GraphRunner("single", tmp_path / "logs") as graph:
        res = graph.run(cfg, tmp_path / "run", keep=METRIC_SIGNALS)
    assert res.status == "ok" and res.kept.signals["pes"].size == cfg.samples and res.kept.weights.shape[0] > 1
    assert_same_bag(res.kept, read_run_bag(tmp_path / "run", topics=metric_topics()))
