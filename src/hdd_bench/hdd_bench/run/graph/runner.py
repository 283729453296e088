"""The node-graph execution modes' runner: ``single`` (every node in this process, one executor)
and ``processes`` (one OS process per node, over Fast DDS), or ``external`` (the user's nodes).

The bench node owns ``/clock`` and records: it publishes ``/clock = m Ts`` once every
topic's samples below m are recorded, and the nodes may compute up to
``m + run.window - 1`` (lockstep; the window only bounds how far ahead they may run,
never what a sample contains).  A run brings the nodes up through their lifecycles
(:mod:`hdd_bench.run.graph.bench_node`), watches the lockstep until the recording is done, a
node dies or it stalls, writes the bag's status and takes the nodes back to *unconfigured*.
"""
from __future__ import annotations

import importlib
import os
import signal
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from hdd_bench.bags import RunBagWriter
from hdd_bench.core import BASE_NODES, RunConfig
from hdd_bench.run.direct import RunResult, RunWatch
from hdd_bench.run.graph.bench_node import BenchNode
from hdd_bench.run.graph.domain import claim_domain, release_domain
from hdd_bench.run.graph.errors import GraphError
from hdd_bench.run.graph.processes import BASE_NODE_CLASSES, NodeProcesses, processes_cpu_s, stopped_processes
from hdd_bench.run.graph.recorder import Recorder
from hdd_common.controller_node import ControllerNode
from hdd_common.lockstep import DEFAULT_WINDOW
from hdd_common.registry import registered
from hdd_common.ros_node import LOCKSTEP_QOS_TEXT, close_context, localhost_env, lockstep_qos_problem, make_executor, spin_for
from hdd_common.wiring import consumers, run_topics

localhost_env()

import rclpy
from lifecycle_msgs.msg import Transition
from rclpy.parameter import Parameter


@dataclass
class GraphRun:
    """One run on the graph, from bring-up to its status record: what the runner's steps share."""

    cfg: RunConfig
    nodes: list[str]               # the run's nodes, the fixed blocks first
    external: list[str]            # the nodes the user started (never restarted by the bench)
    topics: list                   # the run topics (hdd_common.wiring.run_topics)
    readers: dict                  # topic name: the nodes that consume it
    ts_ns: int                     # sample time [ns]
    bag: RunBagWriter
    rec: Recorder
    t0: float                      # time.perf_counter() at the run's start [s]
    pids: dict[str, int]           # node: pid of its process (processes mode)
    restarts: dict[str, str] = field(default_factory=dict)    # node: why it was started afresh
    status: str = "ok"
    detected: float | None = None  # a failure seen this long after the last progress [s]
    recording: bool = False        # the recorder is subscribed (a node's refusal reaches it)
    lockstep_t0: float | None = None   # time.perf_counter() at /clock 0 [s]
    lockstep_pids: dict[str, int] = field(default_factory=dict)      # the lockstep's processes
    lockstep_cpu0: dict[str, float] = field(default_factory=dict)    # their CPU time at /clock 0 [s]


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
        # context itself: a second check per message was a noticeable share of the executor's
        # time, docs/performance.md)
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
    # machine two graphs starting side by side took longer than the service timeout to answer it
    # (docs/faults.md)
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
        calls went unanswered for the whole service timeout) is killed, started afresh, brought to *unconfigured*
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

    def run(self, cfg: RunConfig, bag_path: Path, progress=None, keep: frozenset[str] = frozenset(),
            live=None) -> RunResult:
        """Run ``cfg`` on the graph into ``bag_path``; ``keep`` and ``live`` as for
        :func:`hdd_bench.run.direct.run_direct`."""
        t0 = time.perf_counter()
        nodes = list(BASE_NODES) + list(cfg.controllers)
        external = [n for n, s in cfg.specs.items() if s.external]
        self.ensure_nodes([n for n in nodes if n not in external])
        pids = self.procs.pids() if self.procs else {}
        topics = run_topics(cfg.params["shaker"]["profile.target"], cfg.specs)
        readers = consumers(cfg.specs)
        n, ts_ns = cfg.samples, int(round(cfg.ts * 1e9))
        config = {**cfg.to_json(), "topics": [t.name for t in topics], "mode": self.mode, "samples": n,
                  "window": self.window}
        weights = [s.weights_topic for s in cfg.specs.values() if s.snapshots]
        bag = RunBagWriter(bag_path, topics, config, weights=weights, keep=keep,
                           compression=cfg.bench["bag_compression"], tap=live)
        rec = Recorder(topics, n, ts_ns, bag, lambda k: self.bench.publish_clock(k, ts_ns), self.window,
                       weights=weights, watch=RunWatch(cfg), consumers=readers)
        r = GraphRun(cfg, nodes, external, topics, readers, ts_ns, bag, rec, t0, pids)
        stall_s = self.stall_s if self.stall_s is not None else cfg.bench["stall_timeout_s"]
        try:
            self._bring_up(r)
            self._watch(r, stall_s, progress)
            if rec.error:
                r.status = f"failed: {rec.error}"
        except GraphError as exc:
            if r.recording:     # a node that refused a transition says why on the fault topic, beside its answer
                rec.done.wait(2.0)
            r.status = f"failed: {rec.error or exc}"
        except KeyboardInterrupt:
            r.status = f"failed: interrupted at t={rec.complete * cfg.ts:.6f} s"
            raise
        finally:
            self._record_status(r)
            self._release_nodes(r)
            self.retire_controllers()
        if progress:
            progress(rec.flushed, n, time.perf_counter() - t0)
        return RunResult(cfg.run_id, bag_path, rec.flushed, r.status, time.perf_counter() - t0,
                         bag.kept() if keep else None)

    def _bring_up(self, r: GraphRun) -> None:
        """Bring the run's nodes up: each to *unconfigured* with the run's parameters, then the
        recorder subscribed, each node configured and activated, every run topic matched.  A node
        started afresh meanwhile (see :meth:`_prepare`, :meth:`_redo`) updates ``r.pids``."""
        cfg = r.cfg
        run_params = {"run.samples": cfg.samples, "run.window": self.window, "run.controllers": list(cfg.controllers),
                      "run.excitation": cfg.params["shaker"]["profile.target"]}
        for name in r.nodes:
            self._prepare(name, {**cfg.params[name], **run_params}, r.restarts)
        if r.restarts:
            r.pids = self.procs.pids()
        self.bench.record(r.rec, self.window)
        r.recording = True
        for name in r.nodes:
            self._configure(name, {**cfg.params[name], **run_params}, r.restarts)
        # consumers first, so nothing a node sends on activation finds its reader still inactive
        for name in reversed(r.nodes):
            self._activate(name, {**cfg.params[name], **run_params}, r.restarts)
        if r.restarts:
            r.pids = self.procs.pids()
        self._wait_matched(r.topics, r.nodes, r.readers)

    def _watch(self, r: GraphRun, stall_s: float, progress=None) -> None:
        """Start the lockstep (``/clock`` 0) and watch it until the recording is done, a node
        process ends, or no sample completes for ``stall_s`` [s]; a failure goes to ``r.status``,
        how long after the last progress it was seen to ``r.detected``."""
        # this run's nodes and the bench (in single mode, every node)
        r.lockstep_pids = {**{name: pid for name, pid in r.pids.items() if name in r.nodes}, "bench": os.getpid()}
        r.lockstep_cpu0 = processes_cpu_s(r.lockstep_pids)
        r.lockstep_t0 = time.perf_counter()
        self.bench.publish_clock(0, r.ts_ns)
        rec, cfg = r.rec, r.cfg
        last, last_t = -1, time.monotonic()
        while not rec.done.wait(0.25):
            if rec.complete != last:
                last, last_t = rec.complete, time.monotonic()
                if progress:
                    progress(rec.complete, cfg.samples, time.perf_counter() - r.t0)
            dead = [p for p in r.nodes if self.procs is not None and p not in r.external and not self.procs.alive(p)]
            if dead:
                proc = self.procs.procs.get(dead[0])
                code = proc.poll() if proc is not None else None
                how = "gone" if code is None else f"killed by signal {-code}" if code < 0 else f"exit code {code}"
                r.status = f"failed: {dead[0]} stopped at t={rec.complete * cfg.ts:.6f} s ({how})"
                r.detected = time.monotonic() - last_t
                return
            if time.monotonic() - last_t > stall_s:
                who, r.status = self._diagnose_stall(r, stall_s)
                r.detected = time.monotonic() - last_t
                if self.procs is not None:
                    r.status += self._stalled_stacks(r, who)
                    for name in who:       # alive but not answering: the next run starts it afresh
                        self.procs.kill(name)
                return

    def _stalled_stacks(self, r: GraphRun, who: list[str]) -> str:
        """Where the threads of the stalled nodes' running processes are, for the run's status
        (``; <node> at <frame>; ...``): a node stuck in its own step names the step (a stopped
        one gives nothing: :meth:`NodeProcesses.stacks`)."""
        words = []
        for name in who:
            frames = self.procs.stacks(name)
            if frames:
                words.append(f"{name} at {'; '.join(frames)}")
        return "".join(f"; {w}" for w in words)

    def _diagnose_stall(self, r: GraphRun, stall_s: float) -> tuple[list[str], str]:
        """The nodes that stalled the lockstep, and the run's status naming them and the topics
        it waits for: a node process the kernel shows stopped, else what the recorder infers."""
        rec = r.rec
        with rec.lock:
            who, waiting = rec.stalled_nodes(), rec.waiting_for()
        # the topics name the node whose output is missing; a stopped writer can also
        # leave a sample delivered to the bench but not yet to its consumer (its
        # resends stopped with it), which then looks like the consumer's stall
        if self.procs is not None:
            who = stopped_processes({p: pid for p, pid in self.procs.pids().items() if p in r.nodes}) or who
        status = (f"failed: {', '.join(who) or 'a node'} stalled at t={rec.complete * r.cfg.ts:.6f} s: "
                  f"no new sample for {stall_s:g} s, waiting for {', '.join(waiting)}")
        return who, status

    def _record_status(self, r: GraphRun) -> None:
        """End the recording (its last block flushed and settled) and close the bag with the run's
        status record; a last block the disk refused fails a run that was ok."""
        rec, cfg = r.rec, r.cfg
        lockstep_s = time.perf_counter() - r.lockstep_t0 if r.lockstep_t0 is not None else None
        lockstep_cpu = processes_cpu_s(r.lockstep_pids, since=r.lockstep_cpu0) if r.lockstep_t0 is not None else None
        with rec.lock:
            rec.done.set()
            rec.flush()
            rec.settle()
        if rec.error and r.status == "ok":       # the last block did not fit
            r.status = f"failed: {rec.error}"
        self.bench.stop_recording()
        r.bag.close({"status": r.status, "samples": rec.flushed, "sim_time_s": rec.flushed * cfg.ts, "mode": self.mode,
                     "ros_domain_id": self.domain, "node_pids": r.pids,
                     "wall_s": round(time.perf_counter() - r.t0, 3), **rec.watch.record(),
                     **({"lockstep_wall_s": round(lockstep_s, 3), "lockstep_cpu_s": lockstep_cpu}
                        if lockstep_s is not None else {}),
                     **({"node_restarts": r.restarts} if r.restarts else {}),
                     **({"detected_after_s": round(r.detected, 3)} if r.detected is not None else {})})

    def _release_nodes(self, r: GraphRun) -> None:
        """Take the run's nodes back to *unconfigured* (a fresh core and topics for the next run)."""
        for name in r.nodes:
            if self.procs is not None and name not in r.external and not self.procs.alive(name):
                continue       # dead or killed: the next run starts it afresh
            try:
                self.bench.to_unconfigured(name, timeout=5.0)
            except GraphError:
                pass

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
        nodes = list(self.nodes.values()) + [self.bench]
        self.nodes, self.bench, self.executor = {}, None, None    # the runner holds none of them on
        close_context(self.context, nodes)
        release_domain(self.domain)
