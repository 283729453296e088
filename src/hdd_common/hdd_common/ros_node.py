"""What every bench node shares on the ROS side (not a core: this module uses rclpy).

- :func:`localhost_env`: the graph stays on loopback unless the user asked otherwise.
- :class:`SampleNode`: a managed (lifecycle) node whose parameters are declared from its
  schema, that builds its core on *configure*, computes only while *active*, and drops its
  core and topics on *cleanup* (ros2_control's controller lifecycle).
- The lockstep conventions: sample k is stamped k Ts; ``run.window`` bounds how far a
  node may run ahead of the bench's ``/clock`` (1 = strict lockstep).
"""
from __future__ import annotations

import functools

from .env import localhost_env
from .lockstep import DEFAULT_WINDOW, sample_depth
from .params import ConfigError, Schema
from .rclpy_compat import RCLError, refuse_unregistered_transitions

localhost_env()

import rclpy
import rclpy.executors
from builtin_interfaces.msg import Time
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.duration import Duration
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.task import Future

RUN_PARAMS = {
    "run.samples": (0, "samples in the run (set by the bench)"),
    "run.window": (DEFAULT_WINDOW, "samples a node may run ahead of /clock (1 = strict lockstep; set by the bench)"),
    "run.controllers": (["servo"], "controllers whose commands the plant sums (set by the bench)"),
    "run.excitation": ("base", "what the shaker drives: base (table acceleration), plant_input (volts) or "
                               "track (runout, metres)"),
}


def sample_qos(window: int) -> QoSProfile:
    """Reliable, and deep enough that lockstep never overwrites an unread sample; transient-local
    so a subscription matched a moment late still receives what was already sent."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=sample_depth(window),
                      reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)


def lockstep_qos_problem(qos) -> str | None:
    """What keeps an endpoint of a sample topic with ``qos`` out of the lockstep, or None.

    Every publisher and every lockstep reader of a sample topic is RELIABLE and TRANSIENT_LOCAL
    (:func:`sample_qos`): a best-effort reader loses samples, and a volatile publisher matches
    none of the transient-local readers, so either would stall the run at its first sample.
    Only reliability and durability are checked: DDS discovery does not carry an endpoint's
    history or depth (rclpy reports them as unknown and 0 for every endpoint)."""
    wrong = []
    if qos.reliability != ReliabilityPolicy.RELIABLE:
        wrong.append(f"reliability {qos.reliability.name}")
    if qos.durability != DurabilityPolicy.TRANSIENT_LOCAL:
        wrong.append(f"durability {qos.durability.name}")
    return ", ".join(wrong) or None


LOCKSTEP_QOS_TEXT = "reliability RELIABLE, durability TRANSIENT_LOCAL, history KEEP_LAST depth >= max(16, 2 * run.window + 8)"

FAULT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL)

CLOCK_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL)


def stamp(k: int, ts_ns: int) -> Time:
    t = k * ts_ns
    return Time(sec=t // 1_000_000_000, nanosec=t % 1_000_000_000)


def index(t: Time, ts_ns: int) -> int:
    """Sample index of a stamp (stamps are exact multiples of Ts)."""
    return (t.sec * 1_000_000_000 + t.nanosec) // ts_ns


def _ros_value(p, value):
    if p.type == "float_list":
        return [float(v) for v in value]
    return value


class SampleNode(LifecycleNode):
    """Lifecycle node with schema-declared parameters; subclasses set up topics and a core."""

    schema: Schema

    def __init__(self, node_name: str, **kwargs):
        super().__init__(node_name, **kwargs)
        refuse_unregistered_transitions(self)     # a transition its state lacks: success=False, as rclcpp
        for p in self.schema.params:
            desc = ParameterDescriptor(description=f"{p.description} [{p.unit}]; allowed: {p.allowed()}")
            if p.type == "float_list" and not p.default:
                # an empty list would be typed as a byte array; declare the type instead
                self.declare_parameter(p.name, Parameter.Type.DOUBLE_ARRAY, desc)
            else:
                self.declare_parameter(p.name, _ros_value(p, p.default), desc)
        for name, (default, text) in RUN_PARAMS.items():
            self.declare_parameter(name, default, ParameterDescriptor(description=text))
        self.add_on_set_parameters_callback(self._check_parameters)
        self.core = None
        self.active = False
        self._entities = []

    def _check_parameters(self, params) -> SetParametersResult:
        """Refuse a value outside the schema in the schema's own words."""
        known = {p.name: p for p in self.schema.params}
        for prm in params:
            if prm.name in known:
                try:
                    known[prm.name].check(prm.value, self.get_name())
                except ConfigError as exc:
                    return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def schema_values(self) -> dict:
        from rclpy.exceptions import ParameterUninitializedException
        values = {}
        for p in self.schema.params:
            try:
                values[p.name] = self.get_parameter(p.name).value
            except ParameterUninitializedException:
                values[p.name] = p.default
        return self.schema.validate(values, self.get_name())

    def run_value(self, name: str):
        return self.get_parameter(name).value

    # lifecycle -------------------------------------------------------------
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        from std_msgs.msg import String

        from .topics import FAULT_TOPIC
        # first, so that a refusal reaches the bench with its reason, not only this node's log
        self._fault_pub = self.pub(String, FAULT_TOPIC, FAULT_QOS)
        self.failed = False
        try:
            params = self.schema_values()
            self.ts_ns = int(round(params["sample_time_s"] * 1e9))
            self.samples = int(self.run_value("run.samples"))
            self.window = max(1, int(self.run_value("run.window")))
            self.qos = sample_qos(self.window)
            self.core = self.make_core(params)
            if hasattr(self.core, "precompile"):
                self.core.precompile()      # the compiled steps, loaded now rather than at sample 0
            self.setup_topics()
        except Exception as exc:        # a plugin's core may raise anything: refuse, named, and stay up
            self.fault(f"configure refused: {type(exc).__name__}: {exc}")
            # delivered before the publisher goes: its transient-local history must not outlive
            # this configure and fail the next run
            self._fault_pub.wait_for_all_acked(Duration(seconds=2))
            self._destroy_entities()
            return TransitionCallbackReturn.FAILURE
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.active = True
        return super().on_activate(state)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.active = False
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.active = False
        self._destroy_entities()
        self.core = None
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.active = False
        self._destroy_entities()
        return TransitionCallbackReturn.SUCCESS

    # helpers for subclasses -------------------------------------------------
    def fault(self, reason: str) -> None:
        """Stop computing and tell the bench why (it stops the run and records the reason)."""
        from std_msgs.msg import String
        self.failed = True
        self.get_logger().error(reason)
        self._fault_pub.publish(String(data=f"{self.get_name()}: {reason}"))

    def publisher_for(self, topic):
        """Publisher of a :class:`hdd_common.topics.Topic` and a function that sends one sample
        (its CDR, made with :class:`hdd_common.topics.Wire`)."""
        from .topics import message_class, wire
        pub = self.pub(message_class(topic), topic.name)
        pack, ts_ns = wire(topic).pack, self.ts_ns

        def send(k: int, values: tuple) -> None:
            pub.publish(pack(k * ts_ns, values))
        return send

    def sample_sub(self, topic, callback):
        """Subscribe to a sample topic; ``callback(k, signals)`` gets each sample's index and signals
        (read from the CDR as delivered, without a message object)."""
        from .topics import message_class, wire
        unpack, ts_ns = wire(topic).unpack, self.ts_ns

        def on_cdr(data: bytes) -> None:
            stamp_ns, values = unpack(data)
            callback(stamp_ns // ts_ns, values)
        return self.sub(message_class(topic), topic.name, on_cdr, raw=True)

    def clock_sub(self, callback):
        """Subscribe to ``/clock``; ``callback(k)`` gets the sample index of each clock message
        (read from the CDR as delivered, as :meth:`sample_sub` does)."""
        from rosgraph_msgs.msg import Clock

        from .topics import clock_index
        ts_ns = self.ts_ns
        return self.sub(Clock, "/clock", lambda data: callback(clock_index(data, ts_ns)), CLOCK_QOS, raw=True)

    def pub(self, msg_type, topic: str, qos=None):
        p = self.create_publisher(msg_type, topic, qos or self.qos)
        self._entities.append(p)
        return p

    def sub(self, msg_type, topic: str, callback, qos=None, raw: bool = False):
        s = self.create_subscription(msg_type, topic, callback, qos or self.qos, raw=raw)
        self._entities.append(s)
        return s

    def _destroy_entities(self) -> None:
        for e in self._entities:
            if hasattr(e, "publish"):
                self.destroy_publisher(e)
            else:
                self.destroy_subscription(e)
        self._entities = []

    def make_core(self, params: dict):
        raise NotImplementedError

    def setup_topics(self) -> None:
        raise NotImplementedError


class SampleFilterNode(SampleNode):
    """A node that turns each sample of one topic into a sample of another, in order
    (the servo, the accelerometer pair): subclasses name the topics and ``compute``.

    ``output_lead = 1``: input sample k gives output sample k+1 (an output that depends on the
    input up to the previous sample); the node then sends output 0 (``first_output()``) on
    activation, and none after the run's last sample."""

    input_topic: str
    output_topic: str
    output_lead = 0

    def setup_topics(self):
        from .topics import TOPIC_BY_NAME
        self.send = self.publisher_for(TOPIC_BY_NAME[self.output_topic])
        self.sample_sub(TOPIC_BY_NAME[self.input_topic], self.on_sample)
        self.k = 0

    def on_sample(self, k: int, values: tuple):
        if not self.active or self.failed:
            return
        if k != self.k:       # a producer's bug: the samples after it would be wrong, so end the run
            self.fault(f"{self.input_topic}: sample {k} arrived while {self.k} was expected "
                       f"(t={self.k * self.ts_ns * 1e-9:.6f} s)")
            return
        out = self.compute(values)
        self.k += 1
        if k + self.output_lead < self.samples:
            self.send(k + self.output_lead, out)

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        result = super().on_activate(state)
        if self.output_lead and self.samples > 0:
            self.send(0, self.first_output())
        return result

    def compute(self, values: tuple) -> tuple:
        raise NotImplementedError

    def first_output(self) -> tuple:
        """Output sample 0 of a node with ``output_lead = 1``."""
        raise NotImplementedError


class SampleJoinNode(SampleNode):
    """A node whose sample k needs several topics: ``inputs`` lists ``(topic, lag)``, meaning
    sample ``k - lag`` of that :class:`hdd_common.topics.Topic` (a lag of 1 is the previous sample,
    absent at k = 0).  Samples are joined by stamp, so arrival order across topics does not matter."""

    inputs: tuple[tuple, ...]
    output: object          # the Topic it publishes

    def setup_topics(self):
        self.send = self.publisher_for(self.output)
        self._bufs = [{} for _ in self.inputs]
        self._lagged = [(buf, lag) for buf, (_, lag) in zip(self._bufs, self.inputs)]
        for i, (topic, _) in enumerate(self.inputs):
            # a partial, not a lambda: one Python frame less per delivery
            self.sample_sub(topic, functools.partial(self.on_input, i))
        self.k = 0

    def _ready(self, k: int) -> bool:
        for buf, lag in self._lagged:
            if k >= lag and k - lag not in buf:
                return False
        return True

    def on_input(self, i: int, k: int, values: tuple) -> None:
        if not self.active or self.failed or k >= self.samples:
            return
        buf, lag = self._lagged[i]
        if k in buf or k < self.k - lag:     # sent twice: a producer's bug, the join would go wrong
            self.fault(f"{self.inputs[i][0].name}: sample {k} arrived twice (t={self.k * self.ts_ns * 1e-9:.6f} s)")
            return
        buf[k] = values
        while not self.failed:
            k = self.k
            if not self._ready(k):
                return
            values = [buf.pop(k - lag) if k >= lag else None for buf, lag in self._lagged]
            out = self.compute(k, values)
            if out is None:
                return
            self.send(k, out)
            self.k += 1
            if self.k >= self.samples:
                return

    def compute(self, k: int, values: list) -> tuple | None:
        """Output of sample k from each input's signals (None for a lagged input before it exists);
        None after :meth:`fault`."""
        raise NotImplementedError


def make_executor(context=None):
    """The executor every bench process spins (one per process): rclpy's EventsExecutor.

    It dispatches each message as it arrives instead of rebuilding a wait set over every
    entity (the SingleThreadedExecutor's cost grows with the services a lifecycle node has: a
    message hop costs it many times the EventsExecutor's, docs/performance.md).  Spin it in
    slices (:func:`spin_for`, in a loop: :func:`spin_until_shutdown`): its ``spin()`` (in the
    rclpy of :mod:`hdd_common.rclpy_compat`) neither ends on SIGTERM nor answers the lifecycle
    services of a node in another process.
    """
    from rclpy.experimental import EventsExecutor
    return EventsExecutor(context=context)


def close_context(context, nodes=()) -> None:
    """Destroy ``nodes``, shut ``context`` down and close its DDS participant now.

    ``try_shutdown`` alone leaves the participant up: it closes when the context's last user is
    gone, and rclpy's nodes hold reference cycles (a node and its parameter service, its time
    source) that only the garbage collector breaks.  A process that ran graph after graph in
    fresh contexts (a scorecard's nominal runs) kept every earlier participant, eight threads and
    five sockets each, and after a dozen a new graph's own services went unseen for 20-60 s.
    """
    import gc
    for node in nodes:
        node.destroy_node()
    rclpy.try_shutdown(context=context)
    context.destroy()
    gc.collect()


def spin_for(executor, timeout_sec: float, until=None) -> None:
    """Run ``executor``'s callbacks for ``timeout_sec`` [s], or until the future ``until`` is done.

    ``spin_once`` of the EventsExecutor returns to Python after every callback, and each return
    costs a ``Context.ok()`` and enum lookups; ``spin_until_future_complete`` stays in its C++
    loop until the timeout or the future, which makes a single-mode sample markedly cheaper
    (docs/performance.md).  Raises rclpy's ``ExternalShutdownException`` once the context shuts
    down.
    """
    executor.spin_until_future_complete(until if until is not None else Future(), timeout_sec=timeout_sec)


def spin_until_shutdown(executor, context=None, keep_going=lambda: True) -> None:
    """Spin ``executor`` until its context shuts down (SIGINT, SIGTERM) or ``keep_going()`` is
    false (checked every 0.1 s)."""
    ok = (lambda: context.ok()) if context is not None else rclpy.ok
    try:
        while ok() and keep_going():
            spin_for(executor, 0.1)
    except rclpy.executors.ExternalShutdownException:
        return


def spin_main(node_class, args=None, schema: Schema | None = None) -> int:
    """``main()`` of a node console script: init, spin, shut down cleanly (ros2/examples).

    ``-h``/``--help`` before ``--ros-args`` prints the node's usage (what it is, from ``schema``,
    by default ``node_class.schema``; its ROS arguments; its parameter file) and returns 0
    without starting rclpy.

    Returns the process's exit status: 130 after a Ctrl-C (SIGINT), 0 after SIGTERM, wherever
    it comes: while rclpy starts, the node is made, a lifecycle transition builds and compiles
    its core, or the node spins; 2, with the reason on stderr, for ``--ros-args`` the node cannot
    take (a malformed rule, a parameter value of the wrong type, a bad node name).

    The two signals only ask the spin to stop (it looks every 0.1 s) rather than raise where
    they land: raised inside a callback, a ``KeyboardInterrupt`` is logged by rclpy's
    EventsExecutor with its stack, and rclpy's own handlers would shut the context down under
    a transition still running.  A second Ctrl-C ends the process at once.
    """
    import os
    import signal
    import sys
    import threading
    from pathlib import Path

    from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException, NameValidationException
    from rclpy.signals import SignalHandlerOptions

    from .node_help import SAMPLE_NODE_AFTER, node_help, print_help_if_asked, prog_name
    schema = getattr(node_class, "schema", None) if schema is None else schema
    argv = sys.argv if args is None else list(args)
    if schema is not None and print_help_if_asked(
            lambda: node_help(prog_name(argv), schema.node, schema.description, after=SAMPLE_NODE_AFTER), argv):
        return 0
    prog = Path(sys.argv[0]).stem
    stops = []

    def stop(signum, frame):
        if stops and signum == signal.SIGINT:
            sys.stderr.flush()
            os._exit(130)
        stops.append(signum)
    ours = threading.current_thread() is threading.main_thread()      # signal.signal's condition
    previous = {sig: signal.signal(sig, stop) for sig in (signal.SIGINT, signal.SIGTERM)} if ours else {}
    localhost_env()
    try:
        try:
            rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO if ours else None)
        except RCLError as exc:          # rcl's parse of --ros-args
            print(f"{prog}: error: --ros-args: {str(exc).split(', at ')[0]}", file=sys.stderr)
            return 2
        node = None
        try:
            node = node_class()
            executor = make_executor()
            executor.add_node(node)
            spin_until_shutdown(executor, keep_going=lambda: not stops)
        except (InvalidParameterTypeException, InvalidParameterValueException, NameValidationException) as exc:
            print(f"{prog}: error: --ros-args: {exc}", file=sys.stderr)
            return 2
        finally:
            if node is not None:
                node.destroy_node()
            rclpy.try_shutdown()
    except KeyboardInterrupt:       # signals left to rclpy (not the main thread): its Ctrl-C raises
        stops.append(signal.SIGINT)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return 130 if signal.SIGINT in stops else 0


__all__ = ["SampleNode", "SampleFilterNode", "SampleJoinNode", "spin_main", "spin_for", "spin_until_shutdown", "stamp", "index",
           "sample_qos", "lockstep_qos_problem", "CLOCK_QOS", "localhost_env", "Parameter"]
