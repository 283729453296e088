"""Faults provoked on purpose, and what the bench keeps: a node killed or stalled mid-run, the
bench itself killed, a campaign told to stop at the first failure, numerical faults named in the
run's status, isolation from other benches and the network, and determinism under load."""
import json
import multiprocessing
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from hdd_bench.bags.reader import read_run_bag
from hdd_bench.campaigns.campaign import run_campaign, summarize
from hdd_bench.run.build import build_run
from hdd_bench.run.direct import run_direct

sys.path.insert(0, str(Path(__file__).resolve().parent))
import user_controllers as uc

SHORT = {"duration_s": 0.1, "settle_s": 0.01}


def _assert_every_sample_kept(path, at_least):
    """The bag reads with rosbags and with the mcap library, each topic holds the same whole samples."""
    bag = read_run_bag(path)
    n = bag.status["samples"]
    assert n >= at_least, bag.status
    for topic, stamps in bag.stamps_ns.items():
        if not topic.startswith("/bench") and topic != "/fxlms_ff/weights":
            np.testing.assert_array_equal(stamps, np.arange(n) * 50_000, err_msg=topic)
    (mcap,) = path.glob("*.mcap")
    with open(mcap, "rb") as fh:
        counts = {}
        for _, channel, _ in make_reader(fh).iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    assert counts["/drive/pes"] == n
    return bag


def _kill_when(runner, node, sig, after_samples):
    state = {}

    def progress(done, n, wall):
        if done >= after_samples and "t" not in state:
            os.kill(runner.procs.procs[node].pid, sig)
            state["t"] = time.monotonic()
    return progress, state


# each node in turn, in a controller set that has it
KILLS = [("shaker", "fb"), ("drive_plant", "fb"), ("accel_pair", "iir"), ("servo", "fb"), ("iir_ff", "iir"),
         ("fxlms_ff", "fxlmsad"), ("disturbance_observer", "dob")]


@pytest.fixture(scope="module")
def graph(tmp_path_factory):
    from hdd_bench.run.graph.runner import GraphRunner
    with GraphRunner("processes", tmp_path_factory.mktemp("logs")) as runner:
        yield runner


def test_a_killed_node_fails_its_run_keeps_its_samples_and_the_next_run_goes_on(graph, tmp_path):
    detections = []
    for node, cset in KILLS:
        cfg = build_run("sine100", cset, bench=SHORT)
        progress, state = _kill_when(graph, node, signal.SIGKILL, 300)
        res = graph.run(cfg, tmp_path / node, progress=progress)
        assert res.status.startswith(f"failed: {node} stopped at t="), res.status
        assert "killed by signal 9" in res.status
        bag = _assert_every_sample_kept(tmp_path / node, 300)
        assert bag.status["status"] == res.status
        detections.append(bag.status["detected_after_s"])
    # after seven deaths the graph is whole again: the next run is complete
    res = graph.run(build_run("sine100", "fxlmsdob", bench=SHORT,
                              layers=[("test", {"fxlms_ff": {"mode": "adapt"}})]), tmp_path / "after")
    assert res.status == "ok"
    _assert_every_sample_kept(tmp_path / "after", 2000)
    summary = summarize(tmp_path, {"campaign": "kills"})
    assert summary["runs"]["servo"]["status"].startswith("failed: servo stopped at t=")
    print(f"worst detection of a killed node: {max(detections):.2f} s")


@pytest.mark.parametrize("node, cset", [("servo", "fb"), ("fxlms_ff", "fxlmsad")])
def test_a_stalled_node_is_named_and_replaced(graph, tmp_path, node, cset):
    # long enough that a loaded machine's pauses are not taken for a stall before the SIGSTOP
    cfg = build_run("sine100", cset, bench={**SHORT, "stall_timeout_s": 6.0})
    progress, state = _kill_when(graph, node, signal.SIGSTOP, 300)
    res = graph.run(cfg, tmp_path / "stalled", progress=progress)
    assert "t" in state, res.status                  # the node was stopped before the run ended
    assert res.status.startswith(f"failed: {node} stalled at t="), res.status
    bag = _assert_every_sample_kept(tmp_path / "stalled", 300)
    assert bag.status["detected_after_s"] >= 6.0     # not before the stall timeout
    print(f"stalled {node} detected after {bag.status['detected_after_s']:.2f} s")
    res = graph.run(build_run("sine100", cset, bench=SHORT), tmp_path / "next")
    assert res.status == "ok"


def test_a_stopped_process_is_told_from_a_waiting_one():
    from hdd_bench.run.graph.processes import stopped_processes
    procs = {name: subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"]) for name in ("a", "b")}
    try:
        os.kill(procs["b"].pid, signal.SIGSTOP)
        pids = {name: p.pid for name, p in procs.items()}
        deadline = time.monotonic() + 10
        while stopped_processes(pids) != ["b"] and time.monotonic() < deadline:
            time.sleep(0.01)
        assert stopped_processes(pids) == ["b"]
        os.kill(procs["b"].pid, signal.SIGCONT)
        procs["a"].kill()
        procs["a"].wait()
        assert stopped_processes({**pids, "gone": 2 ** 22 + 1}) == []     # a waiting or ended process is not
    finally:
        for p in procs.values():
            p.kill()
            p.wait()


STUCK_AT_START = """from hdd_common.env import stacks_on_request
stacks_on_request()
import time
def waiting_for_the_middleware():
    time.sleep(120)
waiting_for_the_middleware()
"""


@pytest.mark.parametrize("handler", [True, False])
def test_a_node_process_that_never_answers_is_described_by_where_it_is(tmp_path, monkeypatch, handler):
    # the one-off a fresh clone's suite once met: a node process running, its log empty, its
    # services never there; the description now says where its threads are, and the process
    # goes on (the bench kills it itself); a process with no handler is not sent the signal
    import hdd_bench.run.graph.processes as processes
    code = STUCK_AT_START if handler else STUCK_AT_START.replace("stacks_on_request()\n", "")
    monkeypatch.setattr(processes, "node_command", lambda name, spec=None: [sys.executable, "-c", code])
    procs = processes.NodeProcesses(tmp_path)
    procs.start("drive_plant")
    try:
        deadline = time.monotonic() + 60
        while handler and not processes.catches_signal(procs.procs["drive_plant"].pid, signal.SIGUSR1):
            assert time.monotonic() < deadline
            time.sleep(0.05)
        time.sleep(0.5)                       # into its sleep
        words = procs.describe("drive_plant")
        assert procs.alive("drive_plant"), words
        if handler:
            assert ", at <string>:5 in waiting_for_the_middleware;" in words, words
            assert words.endswith("(its stacks at the end) has nothing else"), words
            assert "most recent call first" in (tmp_path / "drive_plant.log").read_text()
            # a stopped process cannot answer: not asked, nothing waited for
            os.kill(procs.procs["drive_plant"].pid, signal.SIGSTOP)
            deadline = time.monotonic() + 30
            while not processes.stopped_processes({"drive_plant": procs.procs["drive_plant"].pid}):
                assert time.monotonic() < deadline
                time.sleep(0.05)
            t0 = time.monotonic()
            assert procs.stacks("drive_plant") == [] and time.monotonic() - t0 < 1.0
        else:
            assert words == f"process {procs.procs['drive_plant'].pid} running; log {tmp_path / 'drive_plant.log'} is empty"
    finally:
        procs.kill("drive_plant")


def test_every_node_program_gives_its_stacks_and_runs_on(graph, tmp_path):
    assert graph.run(build_run("sine100", "iir", bench=SHORT), tmp_path / "first").status == "ok"
    for name in ("shaker", "drive_plant", "accel_pair", "servo", "iir_ff"):
        frames = graph.procs.stacks(name)
        # idle between runs: the main thread in the executor's spin (hdd_common.ros_node)
        assert any(f.startswith("hdd_common/ros_node.py:") for f in frames), (name, frames)
        assert graph.procs.alive(name), name
    assert graph.run(build_run("sine100", "iir", bench=SHORT), tmp_path / "after").status == "ok"


def test_a_bench_node_refuses_a_transition_its_state_has_not_and_stays_up(graph, spin_node):
    """Asked by id for a transition its current state has not (ACTIVATE or CLEANUP while
    unconfigured; a client's repeated request is the same case), a node of ours answers
    success=False, as an rclcpp node does, and goes on answering; rclpy's own LifecycleNode
    would raise in its service and end its spin."""
    from lifecycle_msgs.msg import State, Transition
    from lifecycle_msgs.srv import ChangeState

    from hdd_plant.drive_plant_node import DrivePlantNode

    # renamed: the graph's own drive_plant may be up in this domain
    _, raised = spin_node(lambda ctx: DrivePlantNode(context=ctx, cli_args=["--ros-args", "-r", "__node:=refusing_plant"]),
                          graph.domain)

    def by_id(transition: int) -> bool:
        req = ChangeState.Request(transition=Transition(id=transition))
        return graph.bench._call(ChangeState, "/refusing_plant/change_state", req, 10.0).success
    assert by_id(Transition.TRANSITION_ACTIVATE) is False
    assert graph.bench.state("refusing_plant") == State.PRIMARY_STATE_UNCONFIGURED
    assert by_id(Transition.TRANSITION_CLEANUP) is False
    assert raised == []
    assert graph.bench.state("refusing_plant") == State.PRIMARY_STATE_UNCONFIGURED


def _assert_restarted(graph, res, tmp_path, node: str, old_pid: int, why_starts: str) -> None:
    """The run "after" went through on a fresh ``node``; its bag names the restart and why, and
    holds every sample, the same as the run "before"."""
    assert res.status == "ok", res.status
    assert graph.procs.procs[node].pid != old_pid
    bag = _assert_every_sample_kept(tmp_path / "after", 2000)
    why = bag.status["node_restarts"][node]
    assert why.startswith(why_starts) and f"process {old_pid} running" in why, why
    assert bag.status["node_pids"][node] == graph.procs.procs[node].pid
    np.testing.assert_array_equal(bag.signal("pes"), read_run_bag(tmp_path / "before").signal("pes"))


def test_a_node_that_stops_answering_between_runs_is_started_afresh(graph, tmp_path):
    """A node process alive but deaf to its services before a run (here SIGSTOPped) is replaced
    once, the run goes through, and its bag says which node was restarted and why."""
    cfg = build_run("sine100", "fb", bench=SHORT)
    assert graph.run(cfg, tmp_path / "before").status == "ok"
    old = graph.procs.procs["drive_plant"].pid
    os.kill(old, signal.SIGSTOP)
    graph.service_timeout_s = 3.0
    try:
        res = graph.run(cfg, tmp_path / "after")
    finally:
        graph.service_timeout_s = 30.0
    _assert_restarted(graph, res, tmp_path, "drive_plant", old, "/drive_plant/get_state: no answer in 3 s")


@pytest.mark.parametrize("deaf_after", ["_prepare", "_configure"])
def test_a_node_that_stops_answering_during_its_transitions_is_started_afresh(graph, tmp_path, monkeypatch, deaf_after):
    """A node that goes deaf after it took its parameters (its CONFIGURE unanswered) or after
    it was configured (its ACTIVATE unanswered) is replaced once and taken through its
    transitions again; the run goes through and its bag says why."""
    cfg = build_run("sine100", "fb", bench=SHORT)
    assert graph.run(cfg, tmp_path / "before").status == "ok"
    old = graph.procs.procs["servo"].pid
    step = getattr(type(graph), deaf_after)

    def then_stop(self, name, *args):
        step(self, name, *args)
        if name == "servo" and self.procs.procs["servo"].pid == old:
            os.kill(old, signal.SIGSTOP)
    monkeypatch.setattr(type(graph), deaf_after, then_stop)
    monkeypatch.setattr(graph, "service_timeout_s", 3.0)
    monkeypatch.setattr(graph, "configure_timeout_s", 3.0)
    try:
        res = graph.run(cfg, tmp_path / "after")
    finally:
        monkeypatch.undo()
    _assert_restarted(graph, res, tmp_path, "servo", old, "/servo/change_state: no answer in ")


def test_nodes_run_with_localhost_discovery_and_the_bench_domain(graph, tmp_path):
    # a run of its own first, so the node processes exist whatever ran before in this module
    assert graph.run(build_run("sine200", "fb", bench=SHORT), tmp_path / "env").status == "ok"
    pids = graph.procs.pids()
    assert {"shaker", "drive_plant", "accel_pair", "servo"} <= set(pids)
    for name, pid in pids.items():
        env = dict(line.split("=", 1) for line in open(f"/proc/{pid}/environ").read().split("\0") if "=" in line)
        assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST", name
        assert env["ROS_DOMAIN_ID"] == str(graph.domain), name


def _multicast_sent():
    lines = open("/proc/net/netstat").read().splitlines()
    names, values = (line.split() for line in lines if line.startswith("IpExt:"))
    row = dict(zip(names, values))
    return int(row["OutMcastPkts"]) + int(row["OutBcastPkts"])


def test_a_graph_run_sends_no_multicast_or_broadcast(graph, tmp_path):
    before = _multicast_sent()
    assert graph.run(build_run("sine200", "fb", bench=SHORT), tmp_path / "quiet").status == "ok"
    assert _multicast_sent() == before


def _burn(stop):
    while not stop.is_set():
        sum(i * i for i in range(10000))


def test_the_same_run_is_bit_identical_with_both_cores_busy(graph, tmp_path):
    cfg = build_run("sine100", "fxlmsad", bench={"duration_s": 0.05, "settle_s": 0.01})
    assert graph.run(cfg, tmp_path / "idle").status == "ok"
    stop = multiprocessing.Event()
    burners = [multiprocessing.Process(target=_burn, args=(stop,)) for _ in range(2)]
    for b in burners:
        b.start()
    try:
        assert graph.run(cfg, tmp_path / "busy").status == "ok"
    finally:
        stop.set()
        for b in burners:
            b.join()
    idle, busy = read_run_bag(tmp_path / "idle"), read_run_bag(tmp_path / "busy")
    for sig, values in idle.signals.items():
        np.testing.assert_array_equal(busy.signals[sig], values, err_msg=sig)
    np.testing.assert_array_equal(busy.weights, idle.weights)


def test_killing_the_bench_keeps_finished_bags_and_resume_recovers_the_rest(tmp_path):
    # the middle run's feedforward stops it at sample PAUSE_AT, after two whole blocks were simulated:
    # the kill comes mid-run on any machine, and leaves a complete chunk set to recover
    camp = tmp_path / "c.yaml"
    camp.write_text("campaign: k\ncontroller_sets:\n  paused: {controllers: [servo, pause_once]}\n"
                    "defaults:\n  bench: {duration_s: 4.0, settle_s: 0.1}\nruns:\n"
                    "  - profiles: [sine100]\n    controllers: [fb]\n"
                    "  - profiles: [sine200]\n    controllers: [paused]\n"
                    "  - profiles: [sine40]\n    controllers: [fb]\n")
    out, marker = tmp_path / "out", tmp_path / "paused-here"
    env = uc.installed_env(tmp_path, ("pause_once",), HDD_TEST_PAUSE_MARKER=str(marker))
    command = [sys.executable, "-m", "hdd_bench.cli", "campaign", str(camp), "--out", str(out), "--quiet"]
    p = subprocess.Popen(command, env=env)
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and p.poll() is None:
        mcaps = list((out / "sine200_paused").glob("*.mcap")) if marker.exists() else []
        # the recorder writes the two blocks simulated before the pause (about 9 MB each)
        if mcaps and mcaps[0].stat().st_size > 12_000_000:
            break
        time.sleep(0.05)
    assert p.poll() is None, "the campaign ended before its pause"
    p.send_signal(signal.SIGKILL)
    p.wait()
    first = read_run_bag(out / "sine100_fb")            # finished before the kill: intact
    assert first.status["status"] == "ok" and first.status["samples"] == 80000
    assert not (out / "sine200_paused" / "metadata.yaml").exists()
    subprocess.run(command + ["--resume"], env=env, check=True, timeout=600)
    summary = json.loads((out / "summary.json").read_text())
    assert all(m["status"] == "ok" for m in summary["runs"].values() if "failed-" not in m["bag"])
    recovered = read_run_bag(out / "sine200_paused.failed-1")
    assert recovered.status["status"].startswith("failed: the bench stopped while writing this bag; recovered")
    n = recovered.status["samples"]
    assert n in (10_000, 20_000) and n <= uc.PAUSE_AT
    np.testing.assert_array_equal(recovered.signal("pes"), read_run_bag(out / "sine200_paused").signal("pes")[:n])
    assert (out / "sine200_paused.failed-1" / "sine200_paused.mcap.unfinished").exists()
    # the finished run was kept, not rerun
    assert read_run_bag(out / "sine100_fb").status["wall_s"] == first.status["wall_s"]


def test_a_campaign_can_stop_at_its_first_failure(tmp_path):
    camp = tmp_path / "c.yaml"
    camp.write_text("campaign: s\ndefaults:\n  bench: {on_failure: stop, duration_s: 0.2, settle_s: 0.01}\nruns:\n"
                    "  - profiles: [sine100]\n    controllers: [fb]\n    tag: unstable\n"
                    "    params: {servo: {gain_scale: 0.01}}\n    bench: {allow_unstable: true}\n"
                    "  - profiles: [sine200, sine40]\n    controllers: [fb]\n")
    summary = run_campaign(camp, tmp_path / "out", quiet=True)
    runs = summary["runs"]
    assert runs["sine100_fb@unstable"]["status"].startswith("failed: diverged: |PES| = ")
    for rid in ("sine200_fb", "sine40_fb"):
        assert runs[rid]["status"] == ("failed: not run: the campaign stopped after sine100_fb@unstable failed "
                                       "(bench.on_failure: stop)")
    assert "3 failed" in (tmp_path / "out" / "report.md").read_text()


def test_dac_saturation_is_named_in_the_status_and_can_fail_the_run(tmp_path):
    layers = [("test", {"shaker": {"profile.amplitude_g": 4.0, "profile.accept_level_g": 4.0,
                                   "profile.freq_hz": 20.0}})]
    cfg = build_run("sine100", "dob", bench={"duration_s": 0.2, "settle_s": 0.01}, layers=layers)
    res = run_direct(cfg, tmp_path / "warn")
    bag = read_run_bag(tmp_path / "warn")
    assert res.status == "ok"
    (warning,) = bag.status["warnings"]
    assert warning.startswith("DAC saturated: ") and f"{bag.status['dac_saturated_samples']} samples" in warning
    assert bag.status["dac_saturated_samples"] == summarize(tmp_path, {})["runs"]["warn"]["dac_saturations"]
    cfg = build_run("sine100", "dob", bench={"duration_s": 0.2, "settle_s": 0.01, "dac_saturation": "fail"},
                    layers=layers)
    res = run_direct(cfg, tmp_path / "fail")
    assert res.status.startswith("failed: DAC saturated: ") and res.status.endswith("(bench.dac_saturation: fail)")
    assert 0 < res.samples < cfg.samples


@pytest.mark.parametrize("gain_scale, pole, caught", [
    # a limit cycle at the DAC's rails: the PES stays bounded, the status names the railing
    (8.0, "1.1101, 1130 Hz", "ok"),
    # a slow runaway: the PES limit stops it
    (0.01, "1.0019, 25 Hz", "failed: diverged: |PES| = "),
])
def test_an_unstable_drive_is_refused_before_the_run_and_caught_at_run_time_if_run(tmp_path, gain_scale, pole, caught):
    from hdd_common.params import ConfigError
    layers = [("unstable.yaml", {"servo": {"gain_scale": gain_scale}})]
    with pytest.raises(ConfigError, match=rf"feedback loop .* unstable \(closed-loop pole at \|z\| = {pole}; "
                                          r"values from .*unstable.yaml"):
        build_run("sine100", "fb", layers=layers)
    cfg = build_run("sine100", "fb", layers=layers, bench={"allow_unstable": True, "duration_s": 0.5})
    res = run_direct(cfg, tmp_path / "warn")
    assert res.status.startswith(caught), res.status
    status = read_run_bag(tmp_path / "warn").status
    assert status["status"] == res.status
    if caught == "ok":
        (warning,) = status["warnings"]
        assert "railed in 8" in warning and "the loop oscillates against the DAC's limits" in warning
        cfg = build_run("sine100", "fb", layers=layers,
                        bench={"allow_unstable": True, "duration_s": 0.5, "dac_saturation": "fail"})
        res = run_direct(cfg, tmp_path / "fail")
        assert res.status.startswith("failed: DAC saturated: ") and res.samples < cfg.samples
    else:
        assert res.samples < cfg.samples
