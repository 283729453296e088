"""The node-graph execution modes: ``single`` (every node in this process, one executor)
and ``processes`` (one OS process per node, over Fast DDS).

The bench node owns ``/clock`` and records: it publishes ``/clock = m Ts`` once every
topic's samples below m are recorded, and the nodes may compute up to
``m + run.window - 1`` (lockstep; the window only bounds how far ahead they may run,
never what a sample contains).  Between runs the bench reconfigures the nodes through
their standard parameter and lifecycle services, as ros2_control's controller manager
switches controllers: set parameters, configure, activate; after the run deactivate
and clean up (a fresh core, fresh topics, no state carried over).
"""
from __future__ import annotations

import ctypes
import functools
import importlib
import os
import signal
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

from hdd_common.ros_node import (CLOCK_QOS, DEFAULT_WINDOW, FAULT_QOS, LOCKSTEP_QOS_TEXT, index, localhost_env,
                                 lockstep_qos_problem, make_executor, sample_qos, spin_for, stamp)
from hdd_common.cdr import CdrLayoutError
from hdd_common.controller_node import ControllerNode
from hdd_common.registry import registered
from hdd_common.topics import FAULT_TOPIC, clock_cdr, message_class
from hdd_common.wiring import consumers, run_topics

from hdd_bench.bags import DiskFull, RunBagWriter, disk_full_reason
from hdd_bench.run.direct import BLOCK, RunResult, RunWatch
from hdd_bench.core import BASE_NODES, RunConfig
from hdd_bench.run.graph.domain import claim_domain, release_domain

localhost_env()

import rclpy  # noqa: E402
from lifecycle_msgs.msg import State, Transition  # noqa: E402
from lifecycle_msgs.srv import ChangeState, GetState  # noqa: E402
from rcl_interfaces.srv import SetParameters  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.time_source import TimeSource  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402

# the fixed blocks' nodes; every controller's node is the generic one (hdd_common.controller_node)
BASE_NODE_CLASSES = {"shaker": ("hdd_shaker.shaker_node", "ShakerNode"),
                     "drive_plant": ("hdd_plant.drive_plant_node", "DrivePlantNode"),
                     "accel_pair": ("hdd_plant.accel_pair_node", "AccelPairNode")}


def node_command(name: str, spec=None) -> list[str]:
    """The command that starts a node's process (a controller's: ``controller_node NAME``, or its
    declaration's ``module:ATTR`` when it is not registered)."""
    if name in BASE_NODE_CLASSES:
        return [sys.executable, "-m", BASE_NODE_CLASSES[name][0]]
    ref = name if name in registered() or spec is None or not spec.locator else spec.locator
    return [sys.executable, "-m", "hdd_common.controller_node", ref]


def node_names() -> list[str]:
    """Every node a launcher can start: the fixed blocks and each registered controller."""
    return list(BASE_NODE_CLASSES) + list(registered())


GOAL_STATE = {Transition.TRANSITION_CONFIGURE: State.PRIMARY_STATE_INACTIVE,
              Transition.TRANSITION_ACTIVATE: State.PRIMARY_STATE_ACTIVE,
              Transition.TRANSITION_DEACTIVATE: State.PRIMARY_STATE_INACTIVE,
              Transition.TRANSITION_CLEANUP: State.PRIMARY_STATE_UNCONFIGURED}
# The bench asks for a transition by its label: a server resolves a label against its current
# state and answers a repeated request with success=False, whereas an id the current state has
# no transition for makes rclpy's LifecycleNode (Jazzy) raise in its service callback, which
# ends the node's process (ros2/rclpy#1209).
TRANSITION_LABEL = {Transition.TRANSITION_CONFIGURE: "configure", Transition.TRANSITION_ACTIVATE: "activate",
                    Transition.TRANSITION_DEACTIVATE: "deactivate", Transition.TRANSITION_CLEANUP: "cleanup"}


class GraphError(RuntimeError):
    """The graph could not do what a run needs; the message says which node and what."""


def die_with_parent() -> None:
    """In the child: get SIGTERM when the bench dies, so no node outlives it."""
    try:
        ctypes.CDLL("libc.so.6").prctl(1, signal.SIGTERM)   # PR_SET_PDEATHSIG
    except OSError:
        pass


class NodeProcesses:
    """The launcher's process table: one OS process per node, logs under ``log_dir``."""

    def __init__(self, log_dir: Path):
        self.log_dir = Path(log_dir)
        self.procs: dict[str, subprocess.Popen] = {}

    def start(self, name: str, spec=None) -> None:
        if name in self.procs and self.procs[name].poll() is None:
            return
        self.log_dir.mkdir(parents=True, exist_ok=True)
        log = open(self.log_dir / f"{name}.log", "ab")
        cmd = node_command(name, spec) + ["--ros-args", "-r", f"__node:={name}", "-p", "use_sim_time:=true"]
        self.procs[name] = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                            env=dict(os.environ), preexec_fn=die_with_parent)
        log.close()

    def alive(self, name: str) -> bool:
        return name in self.procs and self.procs[name].poll() is None

    def describe(self, name: str) -> str:
        """The node process's state and the last line of its log, for an error message."""
        p = self.procs.get(name)
        state = ("not started" if p is None else f"process {p.pid} running" if p.poll() is None
                 else f"process {p.pid} ended with {p.returncode}")
        log = self.log_dir / f"{name}.log"
        try:
            lines = log.read_text(errors="replace").strip().splitlines()
        except OSError:
            lines = []
        return f"{state}; log {log}" + (f": {lines[-1][-200:]}" if lines else " is empty")

    def pids(self) -> dict[str, int]:
        return {n: p.pid for n, p in self.procs.items() if p.poll() is None}

    def kill(self, name: str) -> None:
        """End a node that stopped answering (SIGKILL works on a stopped process too)."""
        p = self.procs.pop(name, None)
        if p is not None and p.poll() is None:
            p.kill()
            p.wait()

    def stop(self, name: str, timeout: float = 5.0) -> None:
        p = self.procs.pop(name, None)
        if p is None or p.poll() is not None:
            return
        p.send_signal(signal.SIGINT)
        try:
            p.wait(timeout)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()

    def stop_all(self) -> None:
        for name in list(self.procs):
            self.stop(name)


_STAMP = struct.Struct("<iI")      # header.stamp, after the 4-byte CDR encapsulation


class Recorder:
    """Collects every sample of every run topic; tells the clock when a sample is complete."""

    def __init__(self, topics, samples: int, ts_ns: int, bag: RunBagWriter, publish_clock, window: int,
                 weights: list[str] = (), watch: RunWatch | None = None, consumers: dict | None = None):
        self.topics = topics
        self.weights = list(weights)     # snapshot topics: the last snapshot of each completes the run
        self.weights_pending = set(self.weights)
        self.consumers = consumers or {}
        self.watch = watch
        self.n, self.ts_ns, self.bag = samples, ts_ns, bag
        self.publish_clock = publish_clock
        self.clock_step = max(1, window // 2)
        self.rows = {t.name: [] for t in topics}
        self.flushed = 0          # samples written to the bag
        self.complete = 0         # every topic recorded below this sample
        self.clock = 0
        # the next count of samples at which the recording acts (a /clock step, a block, the end),
        # and how many topics have reached it: a message only counts itself, and the recorder
        # looks at every topic once they all have (once a clock step, not once a message)
        self.target = min(self.clock_step, BLOCK, samples)
        self.at_target = 0
        self.error: str | None = None
        self.done = threading.Event()
        self.lock = threading.Lock()

    def on_message(self, topic, data: bytes) -> None:
        """One sample's CDR, as delivered (a raw subscription): kept as bytes, decoded in bulk when a
        block is flushed; only its stamp is read now."""
        sec, nanosec = _STAMP.unpack_from(data, 4)
        with self.lock:
            if self.done.is_set():
                return
            k = (sec * 1_000_000_000 + nanosec) // self.ts_ns
            rows = self.rows[topic.name]
            expected = self.flushed + len(rows)
            if k != expected:
                self.error = f"{topic.name}: sample {k} arrived while {expected} was expected"
                self.done.set()
                return
            rows.append(data)
            if k + 1 == self.target:
                self.at_target += 1
                if self.at_target == len(self.rows):
                    self._reached_target()

    def _recorded(self) -> int:
        """Samples every topic has recorded."""
        return self.flushed + min(len(rows) for rows in self.rows.values())

    def _reached_target(self) -> None:
        m = self.complete = self._recorded()
        if m - self.flushed >= BLOCK or m == self.n:
            self.flush()
        if m == self.n and not self.weights_pending:
            self.done.set()
        elif m - self.clock >= self.clock_step:
            self.clock = m
            self.publish_clock(m)
        # above m, so the topic at m has yet to reach it
        self.target = min(self.clock + self.clock_step, self.flushed + BLOCK, self.n)
        self.at_target = sum(self.flushed + len(rows) >= self.target for rows in self.rows.values())

    def on_weights(self, topic: str, msg) -> None:
        with self.lock:
            if self.done.is_set():
                return
            k = index(msg.header.stamp, self.ts_ns)
            self.bag.write_weights(topic, k * self.ts_ns, np.asarray(msg.position, dtype=float))
            if k == self.n - 1:
                self.weights_pending.discard(topic)
                if self.complete == self.n and not self.weights_pending:
                    self.done.set()

    def on_fault(self, msg) -> None:
        with self.lock:
            if self.error is None:
                self.error = msg.data
            self.done.set()

    def flush(self) -> None:
        m = self.complete = self._recorded()
        count = m - self.flushed
        if count <= 0 or self.bag.disk_full:      # a full disk ends the recording at the last whole block
            return
        signals = {}
        for t in self.topics:
            try:
                _, values = t.layout.decode(self.rows[t.name][:count])
            except CdrLayoutError as exc:
                self.error = f"{t.name}: {exc}"
                self.done.set()
                return
            del self.rows[t.name][:count]
            names = list(t.signals)
            for j, i in enumerate(t.columns()):
                if i is not None:
                    signals[names[i]] = values[:, j]
        try:
            # its pages are written behind, settled when the next block begins (the last one at
            # the run's end, settle): the executor thread, which runs the nodes' callbacks in
            # single mode, does not wait for the device (it stalls for up to 0.2 s at times)
            self.bag.write_samples((self.flushed + np.arange(count, dtype=np.int64)) * self.ts_ns, signals)
        except DiskFull as exc:
            self._disk_full(exc)
            return
        if self.error is None and self.watch is not None:
            st = self.watch.block(signals, self.flushed)
            if st != "ok":
                self.error = st.removeprefix("failed: ")
                self.done.set()
        self.flushed = m

    def settle(self) -> None:
        """Wait for the last block's writes (at the end of a run)."""
        try:
            self.bag.settle()
        except DiskFull as exc:
            self._disk_full(exc)

    def _disk_full(self, exc: DiskFull) -> None:
        self.flushed = self.bag.samples        # what the bag kept: a block found late is taken back
        if self.error is None:
            self.error = disk_full_reason(exc, self.bag.samples * self.ts_ns * 1e-9)
        self.done.set()

    def waiting_for(self) -> list[str]:
        """The topics whose next sample every other topic is past or at: what the lockstep waits for."""
        m = self._recorded()
        return [t.name for t in self.topics if self.flushed + len(self.rows[t.name]) <= m]

    def stalled_nodes(self) -> list[str]:
        """The nodes that stopped: producers of topics the lockstep waits for that do not
        themselves wait for one of those topics (in lockstep the others are only blocked)."""
        waiting = self.waiting_for()
        producers = {t.producer for t in self.topics if t.name in waiting}
        blocked = {c for name in waiting for c in self.consumers.get(name, [])}
        return sorted(producers - blocked) or sorted(producers)


class BenchNode(Node):
    """Owns /clock, records the run topics, drives the other nodes' lifecycles."""

    def __init__(self, **kwargs):
        super().__init__("bench", **kwargs)
        self.clock_pub = None
        # the sim-time clocks of the nodes in this process (single mode: follow_bench_clock), set
        # from each /clock this node publishes
        self.sim_clocks = TimeSource()
        self.sim_clocks.ros_time_is_active = True
        self.drives_clocks = False
        self._service_clients = {}
        self._subs = []
        # node name -> the ids of its services' endpoints that an earlier process left in the graph
        self._stale_servers: dict[str, set] = {}

    def publish_clock(self, k: int, ts_ns: int) -> None:
        # CDR bytes, as the samples go: a message object and its conversion cost more than the
        # bytes' delivery (4.9 us to make one, 7.9 to publish it, against 3.7 for the bytes)
        self.clock_pub.publish(clock_cdr(k * ts_ns))
        if self.drives_clocks:
            self.sim_clocks.clock_callback(Clock(clock=stamp(k, ts_ns)))

    def drive_clock_of(self, node: Node) -> None:
        """Let ``node`` (``use_sim_time``, in the bench's process) take its sim time from the bench,
        which sets it as it publishes /clock, instead of from a /clock subscription of its own.

        Each node's rclpy ``TimeSource`` subscribes to /clock: in one process, eight subscriptions
        were a delivery and a Python callback each per /clock (a run came out 1-40 us per sample
        faster without them, in alternated pairs).  The node keeps its ``use_sim_time`` parameter
        and its callback: set to false, its clock goes back to the system's."""
        for sub in list(node.subscriptions):
            own = getattr(sub.callback, "__self__", None)
            if isinstance(own, TimeSource) and sub.topic_name == "/clock":
                own.detach_node()          # drops that subscription only
        self.sim_clocks.attach_clock(node.get_clock())
        self.drives_clocks = True

    # the services the bench calls on a node; ROS 2's DDS mapping carries a service's requests on
    # rq/<service>Request (the server's reader) and its answers on rr/<service>Reply (its writer)
    LIFECYCLE_SERVICES = ("get_state", "change_state", "set_parameters")

    def _server_endpoints(self, node: str) -> set:
        """The ids of every endpoint in the graph that serves ``node``'s lifecycle and parameter services."""
        ids = set()
        for srv in self.LIFECYCLE_SERVICES:
            for e in (self.get_subscriptions_info_by_topic(f"rq/{node}/{srv}Request", no_mangle=True)
                      + self.get_publishers_info_by_topic(f"rr/{node}/{srv}Reply", no_mangle=True)):
                ids.add((srv, e.endpoint_type.name, str(e.endpoint_gid)))
        return ids

    def expect_fresh(self, node: str) -> None:
        """``node``'s process is about to be started: its first service call waits for the new
        process's own servers.

        A process that was killed stays in every participant's discovery until its lease runs out
        (20 s in Fast DDS), so its dead servers keep ``wait_for_service`` satisfied; a request sent
        before the fresh process's servers are matched is lost (service requests are volatile).
        Before this wait, the first call to a restarted node on a loaded machine went unanswered
        for 2-12 s (1-7 asks) and, in CI, for over 30 s."""
        self._stale_servers[node] = self._server_endpoints(node)

    def _await_fresh(self, node: str, deadline: float) -> None:
        stale = self._stale_servers.get(node)
        if stale is None:
            return
        want = {(srv, kind) for srv in self.LIFECYCLE_SERVICES for kind in ("SUBSCRIPTION", "PUBLISHER")}
        while True:
            fresh = {(srv, kind) for srv, kind, gid in self._server_endpoints(node) - stale}
            if fresh >= want:
                del self._stale_servers[node]
                # its discovery of this node's clients can lag this node's of its servers, and
                # rmw_fastrtps drops an answer whose client it has not matched within 100 ms
                time.sleep(min(0.5, max(0.0, deadline - time.monotonic())))
                return
            if time.monotonic() >= deadline:
                missing = ", ".join(sorted(f"{srv} {kind.lower()}" for srv, kind in want - fresh))
                raise GraphError(f"/{node}: its new process's services are not in the graph after the wait "
                                 f"(missing: {missing})")
            time.sleep(0.05)

    def _call(self, srv_type, name: str, request, timeout: float):
        cli = self._service_clients.get(name)
        if cli is None:
            cli = self._service_clients[name] = self.create_client(srv_type, name)
        deadline = time.monotonic() + timeout
        self._await_fresh(name.split("/")[1], deadline)
        if not cli.wait_for_service(timeout_sec=max(0.0, deadline - time.monotonic())):
            raise GraphError(f"{name}: service not available after {timeout:.0f} s (is the node running?)")
        # A request can go unanswered: sent while discovery still lists a server that has gone
        # (a node of an earlier graph in this domain), or answered only when the next request
        # arrives (a server whose executor missed one request event then lags one behind).  So
        # ask again every 2 s until the deadline and take the first answer to any of the asks:
        # every request here (state, parameters, a transition) may be repeated.
        answered = threading.Event()
        pending = []
        try:
            while True:
                fut = cli.call_async(request)
                fut.add_done_callback(lambda _f: answered.set())
                pending.append(fut)
                answered.wait(min(2.0, max(0.0, deadline - time.monotonic())))
                done = [f for f in pending if f.done()]
                if done:
                    return done[0].result()
                if time.monotonic() >= deadline:
                    raise GraphError(f"{name}: no answer in {timeout:.0f} s")
        finally:
            for f in pending:
                if not f.done():
                    cli.remove_pending_request(f)

    def set_parameters(self, node: str, values: dict, timeout: float = 10.0) -> None:
        def param(k, v):
            # an empty list has no element type; every list parameter of the schemas is float
            if isinstance(v, list) and not v:
                return Parameter(k, Parameter.Type.DOUBLE_ARRAY, [])
            return Parameter(k, value=v)
        req = SetParameters.Request(parameters=[param(k, v).to_parameter_msg() for k, v in values.items()])
        res = self._call(SetParameters, f"/{node}/set_parameters", req, timeout)
        for (k, _), r in zip(values.items(), res.results):
            if not r.successful:
                raise GraphError(f"{node}: parameter {k} refused: {r.reason}")

    def state(self, node: str, timeout: float = 10.0) -> int:
        return self._call(GetState, f"/{node}/get_state", GetState.Request(), timeout).current_state.id

    def transition(self, node: str, transition_id: int, timeout: float = 10.0) -> None:
        req = ChangeState.Request(transition=Transition(id=transition_id, label=TRANSITION_LABEL[transition_id]))
        if not self._call(ChangeState, f"/{node}/change_state", req, timeout).success:
            # a repeated request (see _call) finds the transition already made
            if self.state(node, timeout) != GOAL_STATE.get(transition_id):
                raise GraphError(f"{node}: lifecycle transition {transition_id} failed (see the node's log)")

    def to_unconfigured(self, node: str, timeout: float = 10.0) -> None:
        s = self.state(node, timeout)
        if s == State.PRIMARY_STATE_ACTIVE:
            self.transition(node, Transition.TRANSITION_DEACTIVATE, timeout)
            s = State.PRIMARY_STATE_INACTIVE
        if s == State.PRIMARY_STATE_INACTIVE:
            self.transition(node, Transition.TRANSITION_CLEANUP, timeout)

    def record(self, recorder: Recorder, window: int) -> None:
        # a fresh /clock publisher per run: its transient-local history must not hand a node
        # the last clock of the previous run
        self.clock_pub = self.create_publisher(Clock, "/clock", CLOCK_QOS)
        qos = sample_qos(window)
        for t in recorder.topics:
            self._subs.append(self.create_subscription(message_class(t), t.name,
                                                       functools.partial(recorder.on_message, t), qos, raw=True))
        from std_msgs.msg import String
        self._subs.append(self.create_subscription(String, FAULT_TOPIC, recorder.on_fault, FAULT_QOS))
        if recorder.weights:
            from sensor_msgs.msg import JointState
            for topic in recorder.weights:
                self._subs.append(self.create_subscription(JointState, topic,
                                                           lambda m, t=topic: recorder.on_weights(t, m), qos))

    def stop_recording(self) -> None:
        for s in self._subs:
            self.destroy_subscription(s)
        self._subs = []
        if self.clock_pub is not None:
            self.destroy_publisher(self.clock_pub)
            self.clock_pub = None


def _proc_stat(pid: int) -> list[str]:
    """The fields of ``/proc/<pid>/stat`` after the command name, from the state on."""
    with open(f"/proc/{pid}/stat") as f:
        return f.read().rsplit(")", 1)[1].split()


def process_cpu_s(pid: int) -> float:
    """User and system CPU time of process ``pid`` so far [s] (Linux /proc)."""
    fields = _proc_stat(pid)
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def stopped_processes(pids: dict[str, int]) -> list[str]:
    """The names in ``pids`` (name: pid) whose process is stopped by a signal or a tracer (state
    T or t): a lockstep that stalls behind one is that process's doing, whatever the topics say."""
    stopped = []
    for name, pid in pids.items():
        try:
            if _proc_stat(pid)[0] in ("T", "t"):
                stopped.append(name)
        except (OSError, IndexError):
            continue
    return sorted(stopped)


def processes_cpu_s(pids: dict[str, int], since: dict | None = None) -> dict[str, float]:
    """CPU time [s] of each process in ``pids`` (name: pid), so far or ``since`` an earlier reading
    of the same; a process gone is left out.  A graph run's lockstep and its floor use it alike."""
    out = {}
    for name, pid in pids.items():
        if since is not None and name not in since:
            continue
        try:
            now = process_cpu_s(pid)
        except (OSError, IndexError, ValueError):
            continue
        out[name] = now if since is None else round(now - since[name], 3)
    return out


class GraphRunner:
    """Runs bench runs on a node graph; use as a context manager around a campaign."""

    def __init__(self, mode: str, log_dir: Path, window: int = DEFAULT_WINDOW, stall_s: float | None = None,
                 controller_processes: str = "campaign", role: str | None = None, specs: dict | None = None):
        if mode not in ("single", "processes", "external"):
            raise ValueError(f"graph mode {mode!r}")
        self.mode, self.window, self.stall_s = mode, window, stall_s
        self.service_timeout_s = 30.0     # a node's lifecycle and parameter services, before a run
        self.log_dir = Path(log_dir)
        self.controller_processes = controller_processes   # 'campaign' keeps them, 'run' starts/stops per run
        self.nodes = {}
        self.procs = NodeProcesses(self.log_dir) if mode == "processes" else None
        # external: the nodes are someone else's (join their domain); otherwise the graph is ours
        self.role = role or ("join" if mode == "external" else "bench")
        # the controllers this graph may run (default: the registered ones)
        self.specs = {n: s for n, s in (specs if specs is not None else registered()).items() if not s.external}

    def __enter__(self):
        self.domain = claim_domain(role=self.role)
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=self.domain, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
        self.executor = make_executor(self.context)
        self.bench = BenchNode(context=self.context)
        self.executor.add_node(self.bench)
        if self.mode == "single":
            # every node exists before the executor spins (an events executor does not
            # pick up nodes added while it spins); unconfigured nodes cost nothing per sample
            self.ensure_nodes(list(BASE_NODE_CLASSES) + list(self.specs))
        self.spinning = True
        self.thread = threading.Thread(target=self._spin, name="bench-executor", daemon=True)
        self.thread.start()
        return self

    def _spin(self) -> None:
        # in slices of 0.1 s, so the loop ends soon after the runner exits (the slice checks the
        # context itself: a second check per message cost a tenth of the executor's time)
        while self.spinning:
            try:
                spin_for(self.executor, 0.1)
            except rclpy.executors.ExternalShutdownException:
                return
            except Exception as exc:  # a callback raised: the run that owns it fails on the stall check
                self.bench.get_logger().error(f"executor: {type(exc).__name__}: {exc}")

    def ensure_nodes(self, names) -> None:
        """Start (processes) or create (single) the nodes a run needs."""
        for name in names:
            if self.mode == "external":
                continue       # started by the user (their console scripts); the bench waits for their services
            if self.mode == "processes":
                if not self.procs.alive(name):
                    self.bench.expect_fresh(name)
                self.procs.start(name, self.specs.get(name))
            elif name not in self.nodes:
                kwargs = dict(context=self.context, parameter_overrides=[Parameter("use_sim_time", value=True)])
                if name in BASE_NODE_CLASSES:
                    module, cls = BASE_NODE_CLASSES[name]
                    node = getattr(importlib.import_module(module), cls)(**kwargs)
                else:
                    node = ControllerNode(self.specs[name], **kwargs)
                self.bench.drive_clock_of(node)
                self.nodes[name] = node
                self.executor.add_node(node)

    def retire_controllers(self) -> None:
        """With ``controller_processes='run'``, controller processes live for one run only."""
        if self.mode == "processes" and self.controller_processes == "run":
            for name in list(self.procs.procs):
                if name not in BASE_NODE_CLASSES:
                    self.procs.stop(name)

    def _wait_matched(self, topics, nodes, readers: dict, timeout: float = 30.0) -> None:
        """Wait until every run topic has its publisher and its readers (the bench's recorder and
        the run's consumers), and refuse at once an endpoint of the run's nodes whose QoS cannot
        match the lockstep's: counted alone, such an endpoint passes and the run stalls at t = 0."""
        deadline = time.monotonic() + timeout
        want = {t.name: 1 + sum(1 for c in readers.get(t.name, []) if c in nodes) for t in topics}
        want["/clock"] = 2   # shaker and plant (the nodes' time sources add more)
        ours = set(nodes) | {self.bench.get_name()}
        while True:
            for t in topics:
                self._refuse_qos(t.name, ours)
            missing = [f"{name} ({self.bench.count_subscribers(name)}/{n} subscribers)" for name, n in want.items()
                       if self.bench.count_subscribers(name) < n or
                       (name != "/clock" and self.bench.count_publishers(name) < 1)]
            if not missing:
                return
            if time.monotonic() > deadline:
                raise GraphError(f"topics not connected after {timeout:.0f} s: {', '.join(missing)}")
            time.sleep(0.02)

    def _refuse_qos(self, topic: str, nodes: set) -> None:
        """GraphError naming the first endpoint of ``nodes`` on ``topic`` whose QoS the lockstep
        cannot use, with the QoS to use (other readers, a viewer say, are not the run's)."""
        for kind, endpoints in (("publisher", self.bench.get_publishers_info_by_topic(topic)),
                                ("subscription", self.bench.get_subscriptions_info_by_topic(topic))):
            for e in endpoints:
                if e.node_name not in nodes:
                    continue
                wrong = lockstep_qos_problem(e.qos_profile)
                if wrong:
                    raise GraphError(f"{e.node_name}: its {kind} on {topic} has {wrong}, which the lockstep cannot "
                                     f"use; create it with {LOCKSTEP_QOS_TEXT} (hdd_common.ros_node.sample_qos)")

    def _prepare(self, name: str, params: dict, restarts: dict) -> None:
        """Bring ``name`` to *unconfigured* and give it the run's parameters.  In processes mode a
        node that is alive but does not answer is started afresh once (nothing of the run depends
        on it yet), and ``restarts`` records why."""
        try:
            self.bench.to_unconfigured(name, timeout=self.service_timeout_s)
            self.bench.set_parameters(name, params, timeout=self.service_timeout_s)
            return
        except GraphError as exc:
            if self.procs is None or name not in self.procs.procs:
                raise
            first = f"{exc} ({self.procs.describe(name)})"
        self._restart(name, params, restarts, first)

    def _restart(self, name: str, params: dict, restarts: dict, why: str, transitions: tuple = ()) -> None:
        """Kill ``name``, start it afresh, bring it to *unconfigured* with ``params`` and take it
        through ``transitions``; ``restarts`` records ``why``.  A second failure ends the run."""
        self.procs.kill(name)
        self.ensure_nodes([name])
        restarts[name] = why
        try:     # a fresh process needs its imports and discovery first
            self.bench.to_unconfigured(name, timeout=max(self.service_timeout_s, 60.0))
            self.bench.set_parameters(name, params, timeout=self.service_timeout_s)
            for t in transitions:
                self.bench.transition(name, t, timeout=self._transition_timeout(t))
        except GraphError as exc:
            raise GraphError(f"{exc} ({self.procs.describe(name)}), after a restart because {why}") from None

    def _transition_timeout(self, transition: int) -> float:
        if transition == Transition.TRANSITION_CONFIGURE:
            return max(self.service_timeout_s, self.configure_timeout_s)
        return self.service_timeout_s

    # configuring loads (or, on a fresh cache, compiles) a node's compiled steps: on a loaded
    # machine two graphs starting side by side took over 30 s to answer it
    configure_timeout_s = 90.0

    def _configure(self, name: str, params: dict, restarts: dict) -> None:
        """CONFIGURE ``name``; a node alive but deaf to it is started afresh once (see _redo)."""
        self._redo(name, params, restarts, (Transition.TRANSITION_CONFIGURE,))

    def _activate(self, name: str, params: dict, restarts: dict) -> None:
        """ACTIVATE the configured ``name``; a node alive but deaf to it is started afresh once
        and configured again (see _redo)."""
        self._redo(name, params, restarts, (Transition.TRANSITION_CONFIGURE, Transition.TRANSITION_ACTIVATE),
                   start=1)

    def _redo(self, name: str, params: dict, restarts: dict, transitions: tuple, start: int = 0) -> None:
        """Make ``transitions[start:]`` of ``name``.  In processes mode a node that is alive but
        does not answer (seen after a node of the graph was killed and restarted: its service
        calls went unanswered for 30 s) is killed, started afresh, brought to *unconfigured*
        with its parameters, and taken through all of ``transitions``, once; ``restarts``
        records why.  No sample has flowed yet: the lockstep starts after activation."""
        try:
            for t in transitions[start:]:
                self.bench.transition(name, t, timeout=self._transition_timeout(t))
            return
        except GraphError as exc:
            if self.procs is None or name not in self.procs.procs or name in restarts or "no answer" not in str(exc):
                raise
            first = f"{exc} ({self.procs.describe(name)})"
        self._restart(name, params, restarts, first, transitions)

    def run(self, cfg: RunConfig, bag_path: Path, progress=None, keep: frozenset[str] = frozenset()) -> RunResult:
        """Run ``cfg`` on the graph into ``bag_path``; ``keep`` as for :func:`hdd_bench.run.direct.run_direct`."""
        t0 = time.perf_counter()
        nodes = list(BASE_NODES) + list(cfg.controllers)
        external = [n for n, s in cfg.specs.items() if s.external]
        self.ensure_nodes([n for n in nodes if n not in external])
        pids = self.procs.pids() if self.procs else {}
        target = cfg.params["shaker"]["profile.target"]
        topics = run_topics(target, cfg.specs)
        readers = consumers(cfg.specs)
        n, ts_ns = cfg.samples, int(round(cfg.ts * 1e9))
        config = {**cfg.to_json(), "topics": [t.name for t in topics], "mode": self.mode, "samples": n,
                  "window": self.window}
        weights = [s.weights_topic for s in cfg.specs.values() if s.snapshots]
        bag = RunBagWriter(bag_path, topics, config, weights=weights, keep=keep,
                           compression=cfg.bench["bag_compression"])
        rec = Recorder(topics, n, ts_ns, bag, lambda k: self.bench.publish_clock(k, ts_ns), self.window,
                       weights=weights, watch=RunWatch(cfg), consumers=readers)
        status = "ok"
        detected = None
        lockstep_t0 = None
        stall_s = self.stall_s if self.stall_s is not None else cfg.bench["stall_timeout_s"]
        restarts = {}
        recording = False
        try:
            run_params = {"run.samples": n, "run.window": self.window, "run.controllers": list(cfg.controllers),
                          "run.excitation": target}
            for name in nodes:
                self._prepare(name, {**cfg.params[name], **run_params}, restarts)
            if restarts:
                pids = self.procs.pids()
            self.bench.record(rec, self.window)
            recording = True
            for name in nodes:
                self._configure(name, {**cfg.params[name], **run_params}, restarts)
            # consumers first, so nothing a node sends on activation finds its reader still inactive
            for name in reversed(nodes):
                self._activate(name, {**cfg.params[name], **run_params}, restarts)
            if restarts:
                pids = self.procs.pids()
            self._wait_matched(topics, nodes, readers)
            # this run's nodes and the bench (in single mode, every node)
            lockstep_pids = {**{name: pid for name, pid in pids.items() if name in nodes}, "bench": os.getpid()}
            lockstep_cpu0 = processes_cpu_s(lockstep_pids)
            lockstep_t0 = time.perf_counter()
            self.bench.publish_clock(0, ts_ns)
            last, last_t = -1, time.monotonic()
            while not rec.done.wait(0.25):
                if rec.complete != last:
                    last, last_t = rec.complete, time.monotonic()
                    if progress:
                        progress(rec.complete, n, time.perf_counter() - t0)
                dead = [p for p in nodes if self.procs is not None and p not in external and not self.procs.alive(p)]
                if dead:
                    proc = self.procs.procs.get(dead[0])
                    code = proc.poll() if proc is not None else None
                    how = "gone" if code is None else f"killed by signal {-code}" if code < 0 else f"exit code {code}"
                    status = f"failed: {dead[0]} stopped at t={rec.complete * cfg.ts:.6f} s ({how})"
                    detected = time.monotonic() - last_t
                    break
                if time.monotonic() - last_t > stall_s:
                    with rec.lock:
                        who, waiting = rec.stalled_nodes(), rec.waiting_for()
                    # the topics name the node whose output is missing; a stopped writer can also
                    # leave a sample delivered to the bench but not yet to its consumer (its
                    # resends stopped with it), which then looks like the consumer's stall
                    if self.procs is not None:
                        who = stopped_processes({p: pid for p, pid in self.procs.pids().items() if p in nodes}) or who
                    status = (f"failed: {', '.join(who) or 'a node'} stalled at t={rec.complete * cfg.ts:.6f} s: "
                              f"no new sample for {stall_s:g} s, waiting for {', '.join(waiting)}")
                    detected = time.monotonic() - last_t
                    if self.procs is not None:
                        for name in who:       # alive but not answering: the next run starts it afresh
                            self.procs.kill(name)
                    break
            if rec.error:
                status = f"failed: {rec.error}"
        except GraphError as exc:
            if recording:     # a node that refused a transition says why on the fault topic, beside its answer
                rec.done.wait(2.0)
            status = f"failed: {rec.error or exc}"
        except KeyboardInterrupt:
            status = f"failed: interrupted at t={rec.complete * cfg.ts:.6f} s"
            raise
        finally:
            lockstep_s = time.perf_counter() - lockstep_t0 if lockstep_t0 is not None else None
            lockstep_cpu = processes_cpu_s(lockstep_pids, since=lockstep_cpu0) if lockstep_t0 is not None else None
            with rec.lock:
                rec.done.set()
                rec.flush()
                rec.settle()
            if rec.error and status == "ok":       # the last block did not fit
                status = f"failed: {rec.error}"
            self.bench.stop_recording()
            bag.close({"status": status, "samples": rec.flushed, "sim_time_s": rec.flushed * cfg.ts, "mode": self.mode,
                       "ros_domain_id": self.domain, "node_pids": pids,
                       "wall_s": round(time.perf_counter() - t0, 3), **rec.watch.record(),
                       **({"lockstep_wall_s": round(lockstep_s, 3), "lockstep_cpu_s": lockstep_cpu}
                          if lockstep_s is not None else {}),
                       **({"node_restarts": restarts} if restarts else {}),
                       **({"detected_after_s": round(detected, 3)} if detected is not None else {})})
            for name in nodes:
                if self.procs is not None and name not in external and not self.procs.alive(name):
                    continue       # dead or killed: the next run starts it afresh
                try:
                    self.bench.to_unconfigured(name, timeout=5.0)
                except GraphError:
                    pass
            self.retire_controllers()
        if progress:
            progress(rec.flushed, n, time.perf_counter() - t0)
        return RunResult(cfg.run_id, bag_path, rec.flushed, status, time.perf_counter() - t0,
                         bag.kept() if keep else None)

    def __exit__(self, *exc):
        # a second Ctrl-C must not cut the teardown short (that is what leaves orphans)
        main = threading.current_thread() is threading.main_thread()
        old = {sig: signal.signal(sig, signal.SIG_IGN) for sig in (signal.SIGINT, signal.SIGTERM)} if main else {}
        try:
            self._teardown()
        finally:
            for sig, handler in old.items():
                signal.signal(sig, handler)
        return False

    def _teardown(self) -> None:
        if self.procs is not None:
            self.procs.stop_all()
        self.spinning = False
        rclpy.try_shutdown(context=self.context)   # wakes and ends the executor's spin
        self.thread.join(timeout=5.0)
        self.executor.shutdown()
        for node in list(self.nodes.values()) + [self.bench]:
            node.destroy_node()
        release_domain(self.domain)
