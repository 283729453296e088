"""Start-up and shutdown are clean: a Ctrl-C (SIGINT) at any point of a node's start-up ends it
with status 130 and no traceback, a refused bench_node leaves no folder it made behind, and
hdd-launch writes its logs under the output folder it was given (or, keeping a node set up
without one, under ROS 2's log directory), never under the folder it was started from.

Status 130 is what a shell shows: a node exits 130 once its ``main`` runs; interrupted before
Python handles signals, or while its modules import, it ends by the signal itself, as Python
programs do (``returncode == -SIGINT`` here, 130 in a shell).  Every wait is for an event (a line
in the node's output, its lifecycle service answering, the process ending) with a deadline
generous enough for a loaded machine.
"""
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest

BIN = Path(sys.executable).parent
DEADLINE_S = 180.0          # for anything a loaded 2-core machine may be slow at
INTERRUPTED = (130, -signal.SIGINT)

# the node processes, started as the bench starts them (graph.node_command)
NODES = {"drive_plant": [sys.executable, "-m", "hdd_plant.drive_plant_node"],
         "shaker": [sys.executable, "-m", "hdd_shaker.shaker_node"],
         "accel_pair": [sys.executable, "-m", "hdd_plant.accel_pair_node"],
         "servo": [sys.executable, "-m", "hdd_common.controller_node", "servo"]}
# and through their console scripts (the built-in controllers' own, too)
SCRIPTS = {"drive_plant": [sys.executable, str(BIN / "drive_plant_node")],
           "servo": [sys.executable, str(BIN / "servo_node")]}
# -X importtime prints a line as each import completes: once numpy's is out the node's own modules
# are importing (rclpy's C extension, the core's numba and scipy); once rclpy's is, the last of
# them, rclpy.init and the node's construction are under way
IMPORTED = {"importing": re.compile(r"\|\s+numpy$", re.M), "rclpy_imported": re.compile(r"\|\s+rclpy$", re.M)}
TINY = "campaign: tiny\nruns:\n  - profiles: [sine100]\n    controllers: [fb]\n" \
       "    bench: {duration_s: 0.05, settle_s: 0.0}\n"


class NodeProcess:
    """A node process whose output goes to files in ``folder``; ended by the test whatever happens."""

    def __init__(self, cmd: list[str], name: str, folder: Path, importtime: bool = False):
        self.name = name
        self.out, self.err = folder / f"{name}.out", folder / f"{name}.err"
        if importtime:
            cmd = [cmd[0], "-X", "importtime", *cmd[1:]]
        with open(self.out, "w") as fo, open(self.err, "w") as fe:
            self.proc = subprocess.Popen(cmd + ["--ros-args", "-r", f"__node:={name}", "-p", "use_sim_time:=true"],
                                         stdout=fo, stderr=fe, stdin=subprocess.DEVNULL)

    def stderr(self) -> str:
        return self.err.read_text(errors="replace")

    def wait_for(self, pattern: re.Pattern) -> None:
        deadline = time.monotonic() + DEADLINE_S
        while not pattern.search(self.stderr()):
            assert self.proc.poll() is None, f"{self.name} ended ({self.proc.returncode}) first: {self.stderr()[-2000:]}"
            assert time.monotonic() < deadline, f"{self.name}: no {pattern.pattern!r} in {DEADLINE_S:.0f} s"
            time.sleep(0.01)

    def interrupt(self, sig: int = signal.SIGINT) -> tuple[int, str]:
        """``sig`` (Ctrl-C's SIGINT), and the exit status and stderr once the process has ended."""
        self.proc.send_signal(sig)
        return self.proc.wait(timeout=DEADLINE_S), self.stderr()

    def end(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()


def assert_clean(name: str, status: int, err: str, statuses=INTERRUPTED) -> None:
    # rclpy's EventsExecutor logs an exception out of a callback with its stack ("Error occurred
    # at:", then 'File "...", line N' lines) rather than as a Python traceback: neither may appear
    assert status in statuses, f"{name}: exit status {status}\n{err[-3000:]}"
    assert "Traceback" not in err and 'File "' not in err, f"{name}:\n{err[-3000:]}"


@pytest.fixture(scope="module")
def ros():
    """A probe node in the test's ROS domain, to ask the nodes for their lifecycle state."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from hdd_common.ros_node import close_context
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("startup_probe", context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    yield node, executor
    executor.shutdown()
    close_context(ctx, [node])


def wait_ready(ros, node: NodeProcess) -> None:
    """Until the node answers its lifecycle ``get_state`` (it is made and spinning)."""
    from lifecycle_msgs.srv import GetState
    probe, executor = ros
    client = probe.create_client(GetState, f"/{node.name}/get_state")
    deadline = time.monotonic() + DEADLINE_S
    try:
        while True:
            assert node.proc.poll() is None, f"{node.name} ended ({node.proc.returncode}): {node.stderr()[-2000:]}"
            assert time.monotonic() < deadline, f"{node.name}: no lifecycle answer in {DEADLINE_S:.0f} s"
            if client.wait_for_service(timeout_sec=0.2):
                future = client.call_async(GetState.Request())
                executor.spin_until_future_complete(future, timeout_sec=2.0)
                if future.done():
                    assert future.result().current_state.label == "unconfigured"
                    return
    finally:
        probe.destroy_client(client)


def ask_configure(ros, node: NodeProcess) -> None:
    """Send the node its configure request (it builds and compiles its core) without waiting."""
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState
    probe, _ = ros
    client = probe.create_client(ChangeState, f"/{node.name}/change_state")
    assert client.wait_for_service(timeout_sec=DEADLINE_S)
    client.call_async(ChangeState.Request(transition=Transition(label="configure")))


# 1. Ctrl-C at any point of a node's start-up ------------------------------------------------

def test_a_ctrl_c_at_once_ends_a_node_quietly(tmp_path):
    """SIGINT as soon as the process exists: before Python handles signals it ends by the signal;
    each node is tried in turn.  A Ctrl-C that lands in CPython's own start-up (its site module,
    before any code of the bench runs) is CPython's to report ("Fatal Python error:
    init_import_site"); that attempt is made again."""
    for name, cmd in NODES.items():
        for attempt in range(3):
            node = NodeProcess(cmd, f"{name}_at_once_{attempt}", tmp_path)
            try:
                status, err = node.interrupt()
            finally:
                node.end()
            if "init_import_site" not in err:
                break
        assert_clean(name, status, err)


@pytest.mark.parametrize("point", ["importing", "rclpy_imported"])
@pytest.mark.parametrize("name, cmd", [*NODES.items(), *((f"{n}_script", c) for n, c in SCRIPTS.items())])
def test_a_ctrl_c_while_a_node_imports_or_starts_ends_it_quietly(tmp_path, name, cmd, point):
    node = NodeProcess(cmd, f"{name}_{point}", tmp_path, importtime=True)
    try:
        node.wait_for(IMPORTED[point])
        status, err = node.interrupt()
    finally:
        node.end()
    assert_clean(name, status, err)


@pytest.mark.parametrize("name", list(NODES))
def test_a_ctrl_c_once_a_node_is_ready_or_configuring_ends_it_with_130_and_sigterm_with_0(tmp_path, ros, name):
    """Ready: its lifecycle service answers.  Configuring: its core is being built and compiled,
    inside the service's callback (a short delay after the request; wherever the signal lands)."""
    for point, sig, status_wanted in (("ready", signal.SIGINT, 130), ("configuring", signal.SIGINT, 130),
                                      ("terminated", signal.SIGTERM, 0)):
        node = NodeProcess(NODES[name], f"{name}_{point}", tmp_path)
        try:
            wait_ready(ros, node)
            if point == "configuring":
                ask_configure(ros, node)
                time.sleep(0.1)
            status, err = node.interrupt(sig)
        finally:
            node.end()
        assert_clean(f"{name} {point}", status, err, statuses=(status_wanted,))


@pytest.mark.parametrize("name, where", [*((n, "rclpy") for n in NODES), ("servo", "hdd_controllers.plugins")])
def test_a_keyboard_interrupt_raised_while_a_node_imports_ends_it_quietly(tmp_path, name, where):
    """A ``KeyboardInterrupt`` raised by the import of ``where``: rclpy at module level, or the
    built-in controllers' declarations, which the controller node's ``main`` loads."""
    module, *rest = NODES[name][2:]
    script = (f"import runpy, sys\n"
              f"class Interrupting:\n"
              f"    def find_spec(self, fullname, path=None, target=None):\n"
              f"        if fullname == {where!r}:\n"
              f"            raise KeyboardInterrupt\n"
              f"sys.meta_path.insert(0, Interrupting())\n"
              f"sys.argv = [{module!r}, *{rest!r}]\n"
              f"runpy.run_module({module!r}, run_name='__main__', alter_sys=True)\n")
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=DEADLINE_S,
                       cwd=tmp_path)
    assert_clean(name, r.returncode, r.stderr)


def test_a_held_ctrl_c_is_raised_on_release_and_the_handler_put_back():
    from hdd_common.env import hold_interrupt, rclpy_handles_signals
    if rclpy_handles_signals():
        pytest.skip("rclpy's own handlers are installed in this process: a Ctrl-C is theirs")
    before = signal.getsignal(signal.SIGINT)
    held = hold_interrupt()
    assert signal.getsignal(signal.SIGINT) == held._hold       # or the SIGINT below would stop pytest
    os.kill(os.getpid(), signal.SIGINT)
    deadline = time.monotonic() + DEADLINE_S
    while not held.arrived:              # Python runs the handler between bytecodes: held, not raised
        assert time.monotonic() < deadline
        time.sleep(0.001)
    with pytest.raises(KeyboardInterrupt):
        held.release()
    assert signal.getsignal(signal.SIGINT) is before
    quiet = hold_interrupt()
    assert quiet.release() is False and signal.getsignal(signal.SIGINT) is before


# 2. a refused bench_node leaves no folder it made -------------------------------------------

REFUSALS = {   # name: (campaign file text, extra --ros-args, what the message says)
    "a campaign file with a mistake": (TINY.replace("sine100", "sine101"), [], "'sine101' is not a named profile"),
    "a window of the wrong type": (TINY, ["-p", "window:=abc"], "-p window: give an integer >= 1"),
    "a window below 1": (TINY, ["-p", "window:=0"], "-p window:=0: give an integer >= 1"),
    "a malformed rule": (TINY, ["-p"], "--ros-args: failed to initialize rcl"),
    # refused once the folder is made and locked
    "runs too big for the disk": (TINY.replace("duration_s: 0.05", "duration_s: 1.0e+9"), [], "need about"),
}


def _bench_node(campaign: Path, out: Path, extra=(), cwd=None) -> subprocess.CompletedProcess:
    return subprocess.run([str(BIN / "bench_node"), "--ros-args", "-p", f"campaign:={campaign}", "-p", f"out:={out}",
                           *extra], capture_output=True, text=True, timeout=DEADLINE_S, cwd=cwd)


@pytest.mark.parametrize("refusal", list(REFUSALS))
def test_a_refused_bench_node_leaves_no_folder_behind(tmp_path, refusal):
    text, extra, message = REFUSALS[refusal]
    camp = tmp_path / "c.yaml"
    camp.write_text(text)
    r = _bench_node(camp, tmp_path / "new" / "out", extra, cwd=tmp_path)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr[-2000:]
    assert message in r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.yaml"]


def test_a_bench_node_refused_by_a_bench_already_on_the_nodes_leaves_no_folder_behind(tmp_path):
    from hdd_bench.run.graph.domain import claim_domain, release_domain
    camp = tmp_path / "c.yaml"
    camp.write_text(TINY)
    domain = claim_domain(int(os.environ["ROS_DOMAIN_ID"]), role="join")     # that other bench
    try:
        r = _bench_node(camp, tmp_path / "new" / "out", cwd=tmp_path)
    finally:
        release_domain(domain)
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr[-2000:]
    assert "another bench is running a campaign on these nodes" in r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.yaml"]


def test_a_refused_campaign_leaves_a_folder_that_was_there_as_it_was(tmp_path):
    camp = tmp_path / "c.yaml"
    camp.write_text(TINY.replace("duration_s: 0.05", "duration_s: 1.0e+9"))
    empty, mine = tmp_path / "empty", tmp_path / "mine"
    empty.mkdir()
    mine.mkdir()
    (mine / "notes.txt").write_text("mine")
    for out in (empty, mine):
        r = _bench_node(camp, out, cwd=tmp_path)
        assert r.returncode == 2 and "need about" in r.stderr, r.stderr[-2000:]
    assert list(empty.iterdir()) == []
    assert [p.name for p in mine.iterdir()] == ["notes.txt"] and (mine / "notes.txt").read_text() == "mine"
    # hdd-launch's campaigns are taken back the same way
    r = subprocess.run([str(BIN / "hdd-launch"), "--mode", "direct", "--campaign", str(camp), "--out",
                        str(tmp_path / "new" / "out")], capture_output=True, text=True, timeout=DEADLINE_S, cwd=tmp_path)
    assert r.returncode == 2 and "need about" in r.stderr and "Traceback" not in r.stderr, r.stderr[-2000:]
    assert not (tmp_path / "new").exists()


# 3. hdd-launch's logs ---------------------------------------------------------------------

def _keep_up(tmp_path: Path, extra: list[str], env: dict) -> tuple[str, int, str]:
    """hdd-launch keeping a drive plant up, started in an empty folder of its own; its start-up
    line, then its exit status and stderr after Ctrl-C.  The node it started is ended too."""
    here = tmp_path / "started_here"
    here.mkdir()
    out, err = tmp_path / "launch.out", tmp_path / "launch.err"
    with open(out, "w") as fo, open(err, "w") as fe:
        launch = subprocess.Popen([str(BIN / "hdd-launch"), "--mode", "processes", "--nodes", "drive_plant", *extra],
                                  stdout=fo, stderr=fe, env=env, cwd=here, start_new_session=True)
    children = []
    try:
        deadline = time.monotonic() + DEADLINE_S
        while "ROS_DOMAIN_ID=" not in out.read_text():
            assert launch.poll() is None, f"hdd-launch ended ({launch.returncode}): {err.read_text()[-2000:]}"
            assert time.monotonic() < deadline, "hdd-launch printed no start-up line"
            time.sleep(0.1)
        children = psutil.Process(launch.pid).children(recursive=True)
        launch.send_signal(signal.SIGINT)
        status = launch.wait(timeout=DEADLINE_S)
        assert not psutil.wait_procs(children, timeout=DEADLINE_S)[1]
    finally:
        if launch.poll() is None:
            launch.kill()
            launch.wait()
        for child in children:
            if child.is_running():
                child.kill()
    assert list(here.iterdir()) == [], "hdd-launch wrote where it was started"
    return out.read_text(), status, err.read_text()


def test_hdd_launch_keeps_its_node_logs_under_its_out_folder(tmp_path):
    line, status, err = _keep_up(tmp_path, ["--out", str(tmp_path / "out")], dict(os.environ))
    assert status == 130 and "Traceback" not in err, err[-2000:]
    assert f"logs in {tmp_path / 'out' / 'logs'}" in line
    assert (tmp_path / "out" / "logs" / "drive_plant.log").is_file()


def test_hdd_launch_without_out_logs_under_the_ros_log_directory(tmp_path):
    env = {**os.environ, "ROS_LOG_DIR": str(tmp_path / "ros_log")}
    line, status, err = _keep_up(tmp_path, [], env)
    assert status == 130 and "Traceback" not in err, err[-2000:]
    (folder,) = (tmp_path / "ros_log").glob("hdd-launch-*")
    assert f"logs in {folder}" in line and (folder / "drive_plant.log").is_file()


def test_hdd_launch_says_where_its_logs_go():
    r = subprocess.run([str(BIN / "hdd-launch"), "--help"], capture_output=True, text=True, timeout=DEADLINE_S)
    assert r.returncode == 0
    text = " ".join(r.stdout.split())
    assert "OUT/logs" in text and "$ROS_LOG_DIR, else $ROS_HOME/log, else ~/.ros/log" in text


def test_a_hdd_launch_campaign_logs_under_its_out_folder(tmp_path):
    camp, here, out = tmp_path / "c.yaml", tmp_path / "started_here", tmp_path / "out"
    camp.write_text(TINY)
    here.mkdir()
    r = subprocess.run([str(BIN / "hdd-launch"), "--mode", "processes", "--campaign", str(camp), "--out", str(out)],
                       capture_output=True, text=True, timeout=DEADLINE_S * 2, cwd=here, start_new_session=True)
    assert r.returncode == 0, r.stderr[-2000:]
    assert {p.name for p in (out / "logs").iterdir()} >= {"shaker.log", "drive_plant.log", "accel_pair.log",
                                                          "servo.log"}
    assert list(here.iterdir()) == []
