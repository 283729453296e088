"""The graph floor is the run's layout with no work in it: the wiring's topics, readers and QoS,
gated like the nodes (its speed is only measured in the benchmark, never asserted here)."""
import pytest

from hdd_bench.perf.benchmark import _full_set_specs, deliveries_per_sample
from hdd_bench.perf.floor import FloorNode, block_from_json, block_to_json, deliveries, floor_blocks, measure
from hdd_common.wiring import consumers, producers, run_topics


@pytest.fixture(scope="module")
def specs():
    return _full_set_specs()


def test_floor_subscribes_exactly_the_wirings_consumers(specs):
    fb = floor_blocks("base", specs)
    topics = {t.name: t for t in run_topics("base", specs)}
    readers = {name: sorted(b.name for b in fb for t, _ in b.inputs if t.name == name) for name in topics}
    assert readers == {name: sorted(consumers(specs)[name]) for name in topics}
    # each topic published by its producer, with the run's message type
    sent = {t.name: b.name for b in fb for t in b.outputs}
    assert sent == {name: producers(specs)[name] for name in topics}
    assert all(t == topics[t.name] for b in fb for t, _ in b.inputs)
    # every delivery of a sample: the nodes' and the bench's, as the benchmark counts them
    assert sorted(deliveries("base", specs)) == sorted(t for t, _ in deliveries_per_sample())
    assert len(deliveries("base", specs)) == 18


def test_a_floor_block_crosses_to_its_process_unchanged(specs):
    for b in floor_blocks("base", specs):
        assert block_from_json(block_to_json(b)) == b


class _Count:
    """Stands in for a publisher: counts what a floor node sends."""

    def __init__(self):
        self.sent = 0

    def publish(self, _data):
        self.sent += 1


_CREATED: list = []      # floor nodes of the unit tests, destroyed with their context


@pytest.fixture
def ros_context():
    import os

    import rclpy
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=int(os.environ["ROS_DOMAIN_ID"]))     # this test run's (conftest)
    yield ctx
    # a node left alive keeps its transient-local writers in the domain: a later test's graph
    # would receive their samples (test_foreign_node saw "sample 0 arrived while 1 was expected")
    from hdd_common.ros_node import close_context
    nodes = []
    while _CREATED:
        nodes.append(_CREATED.pop().node)
    close_context(ctx, nodes)


def _node(specs, name, ctx, samples=100, window=4):
    from hdd_common.ros_node import sample_qos
    block = next(b for b in floor_blocks("base", specs) if b.name == name)
    node = FloorNode(block, samples, window, 50_000, ctx)
    _CREATED.append(node)
    # the run's QoS on every sample endpoint
    assert all(s.qos_profile == sample_qos(window) for s in node.node.subscriptions if s.topic_name != "/clock")
    assert all(p.qos_profile == sample_qos(window) for p in node.node.publishers
               if p.topic_name not in ("/parameter_events",))
    counters = {}
    for i, (_, data, topic) in enumerate(node.pubs):
        counters[topic] = _Count()
        node.pubs[i] = (counters[topic], data, topic)
    if block.role == "plant":
        node.before = [p for p in node.pubs if p[2] in ("/drive/pes", "/drive/base_accel")]
        node.after = [p for p in node.pubs if p[2] == "/drive/actuation"]
    return node, counters


def _clock(m, ts_ns=50_000):
    from rclpy.serialization import serialize_message
    from rosgraph_msgs.msg import Clock

    from hdd_common.ros_node import stamp
    return bytes(serialize_message(Clock(clock=stamp(m, ts_ns))))


def test_floor_plant_is_gated_by_the_clock_window_and_its_inputs(specs, ros_context):
    node, sent = _node(specs, "drive_plant", ros_context)
    node.on_clock(_clock(0))
    assert sent["/drive/pes"].sent == 1 and sent["/drive/actuation"].sent == 0
    for _ in range(3):               # excitation and every command of samples 0 .. 2
        for i in range(len(node.counts)):
            node.on_input(i)
    # advanced to 3, sent the PES of 0 .. 3 (3 < clock + window = 4), the actuation of 0 .. 2
    assert sent["/drive/pes"].sent == 4 and sent["/drive/actuation"].sent == 3
    for i in range(len(node.counts)):
        node.on_input(i)
    assert sent["/drive/pes"].sent == 4          # sample 4 waits for the clock
    node.on_clock(_clock(2))
    assert sent["/drive/pes"].sent == 5 and sent["/drive/base_accel"].sent == 5


def test_floor_controller_answers_once_every_input_of_its_lag_is_in(specs, ros_context):
    node, sent = _node(specs, "disturbance_observer", ros_context)
    lags = dict((t.name, lag) for t, lag in node.block.inputs)
    assert lags == {"/drive/pes": 0, "/servo/command": 1}
    pes = [t.name for t, _ in node.block.inputs].index("/drive/pes")
    node.on_input(pes)               # sample 0 needs no servo command (lag 1)
    node.on_input(pes)               # sample 1 needs the servo's command of 0
    assert sent["/disturbance_observer/command"].sent == 1
    node.on_input(1 - pes)
    assert sent["/disturbance_observer/command"].sent == 2


def test_floor_sensor_runs_one_sample_ahead(specs, ros_context):
    node, sent = _node(specs, "accel_pair", ros_context, samples=3)
    assert sent["/accel_pair/base_accel"].sent == 0     # sample 0 went out on creation, before the counter
    for _ in range(3):
        node.on_input(0)
    assert sent["/accel_pair/base_accel"].sent == 2     # readings 1 and 2; none for sample 3


@pytest.mark.parametrize("mode", ["single", "processes"])
def test_floor_graph_closes_every_sample(specs, mode):
    row = measure(mode, 40, specs, 16, 50_000)
    assert row["samples"] == 40 and row["messages_per_sample"] == 18
    assert row["nodes"] == [b.name for b in floor_blocks("base", specs)] + ["bench"]
    assert row["us_per_sample"] > 0 and set(row["cpu_s"]) >= {"bench"}


def test_a_spin_slice_ends_at_its_future_at_its_timeout_or_at_shutdown():
    """``spin_for``, the slice every bench process spins in (runs and floors alike)."""
    import os
    import threading

    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.node import Node
    from rclpy.task import Future

    from hdd_common.ros_node import close_context, make_executor, spin_for
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=int(os.environ["ROS_DOMAIN_ID"]))
    node = Node("spin_slice", context=ctx, start_parameter_services=False, enable_rosout=False)
    executor = make_executor(ctx)
    executor.add_node(node)
    try:
        ticks, done = [], Future()
        node.create_timer(0.01, lambda: (ticks.append(1), len(ticks) == 3 and done.set_result(True)))
        spin_for(executor, 30.0, until=done)      # the future, not the 30 s, ends it
        assert done.done() and len(ticks) == 3    # a timer every 10 ms: a spin to 30 s would have ticked on
        spin_for(executor, 0.2)                   # no future: the timers keep firing to the end of the slice
        assert len(ticks) > 3
        threading.Timer(0.1, rclpy.try_shutdown, kwargs={"context": ctx}).start()
        with pytest.raises(ExternalShutdownException):
            spin_for(executor, 30.0)
    finally:
        executor.shutdown()
        close_context(ctx, [node])
