"""The bench's own node: it owns ``/clock``, subscribes the recorder to the run topics, and
drives the other nodes through their standard parameter and lifecycle services.

Between runs the bench reconfigures the nodes as ros2_control's controller manager switches
controllers: set parameters, configure, activate; after the run deactivate and clean up (a
fresh core, fresh topics, no state carried over).  A node whose process was just started is
called only once its new process's own servers are in the graph (:meth:`BenchNode.expect_fresh`).
"""
from __future__ import annotations

import functools
import threading
import time

from hdd_bench.run.graph.errors import GraphError
from hdd_bench.run.graph.recorder import Recorder
from hdd_common.ros_node import CLOCK_QOS, FAULT_QOS, localhost_env, sample_qos, stamp
from hdd_common.topics import FAULT_TOPIC, clock_cdr, message_class

localhost_env()

from lifecycle_msgs.msg import State, Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rcl_interfaces.srv import SetParameters
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.time_source import TimeSource
from rosgraph_msgs.msg import Clock

GOAL_STATE = {Transition.TRANSITION_CONFIGURE: State.PRIMARY_STATE_INACTIVE,
              Transition.TRANSITION_ACTIVATE: State.PRIMARY_STATE_ACTIVE,
              Transition.TRANSITION_DEACTIVATE: State.PRIMARY_STATE_INACTIVE,
              Transition.TRANSITION_CLEANUP: State.PRIMARY_STATE_UNCONFIGURED}
# The bench asks for a transition by its label: a server resolves a label against its current
# state and answers a repeated request with success=False, whereas an id the current state has
# no transition for makes rclpy's LifecycleNode raise in its service callback, which ends the
# node's process (hdd_common.rclpy_compat says which rclpy does, and guards the bench's own nodes).
TRANSITION_LABEL = {Transition.TRANSITION_CONFIGURE: "configure", Transition.TRANSITION_ACTIVATE: "activate",
                    Transition.TRANSITION_DEACTIVATE: "deactivate", Transition.TRANSITION_CLEANUP: "cleanup"}


class BenchNode(Node):
    """Owns /clock, records the run topics, drives the other nodes' lifecycles."""

    def __init__(self, **kwargs):
        super().__init__("bench", **kwargs)
        self.clock_pub = None
        # the sim-time clocks of the nodes in this process (single mode: drive_clock_of), set
        # from each /clock this node publishes
        self.sim_clocks = TimeSource()
        self.sim_clocks.ros_time_is_active = True
        self.drives_clocks = False
        self._service_clients = {}
        self._subs = []
        # node name -> the ids of its services' endpoints that an earlier process left in the graph
        self._stale_servers: dict[str, set] = {}

    def publish_clock(self, k: int, ts_ns: int) -> None:
        # CDR bytes, as the samples go: making a message object and converting it to publish
        # cost more than delivering the bytes (docs/performance.md)
        self.clock_pub.publish(clock_cdr(k * ts_ns))
        if self.drives_clocks:
            self.sim_clocks.clock_callback(Clock(clock=stamp(k, ts_ns)))

    def drive_clock_of(self, node: Node) -> None:
        """Let ``node`` (``use_sim_time``, in the bench's process) take its sim time from the bench,
        which sets it as it publishes /clock, instead of from a /clock subscription of its own.

        Each node's rclpy ``TimeSource`` subscribes to /clock: in one process, eight subscriptions
        were a delivery and a Python callback each per /clock, and a run is faster without them
        (CHANGELOG.md has the figure).  The node keeps its ``use_sim_time`` parameter and its
        callback: set to false, its clock goes back to the system's."""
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
        for several asks, and in CI for longer than the service timeout (docs/faults.md)."""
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
