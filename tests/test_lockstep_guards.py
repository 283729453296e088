"""What the lockstep refuses: an endpoint whose QoS cannot match it is refused before the first
sample, naming the node, the topic, its QoS and the QoS to use; a sample that arrives out of
order or twice at a node ends the run through the fault topic, with the reason in its status."""
import os
import threading
import time

import pytest
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from hdd_bench.bags.reader import read_run_bag
from hdd_bench.run.build import build_run
from hdd_common.ros_node import lockstep_qos_problem, sample_qos

SHORT = {"duration_s": 0.05, "settle_s": 0.0}


def test_the_lockstep_qos_is_reliable_and_transient_local():
    assert lockstep_qos_problem(sample_qos(16)) is None
    volatile = QoSProfile(depth=40, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
    assert lockstep_qos_problem(volatile) == "durability VOLATILE"
    lossy = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE)
    assert lockstep_qos_problem(lossy) == "reliability BEST_EFFORT, durability VOLATILE"


def test_a_command_publisher_with_the_wrong_durability_is_refused_before_the_first_sample(tmp_path, monkeypatch):
    """The servo's command publisher made VOLATILE: it matches none of the transient-local readers,
    so counted as an endpoint it would pass and the run would stall at t = 0."""
    from hdd_bench.run.graph.runner import GraphRunner
    from hdd_common import ros_node
    make_pub = ros_node.SampleNode.pub

    def pub(self, msg_type, topic, qos=None):
        if topic == "/servo/command":
            qos = QoSProfile(depth=40, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
        return make_pub(self, msg_type, topic, qos)
    monkeypatch.setattr(ros_node.SampleNode, "pub", pub)
    cfg = build_run("sine100", "fb", bench={**SHORT, "stall_timeout_s": 120.0})
    with GraphRunner("single", tmp_path / "logs") as graph:
        res = graph.run(cfg, tmp_path / "bag")
    assert res.status.startswith("failed: servo: its publisher on /servo/command has durability VOLATILE"), res.status
    assert "durability TRANSIENT_LOCAL" in res.status and "stalled" not in res.status
    bag = read_run_bag(tmp_path / "bag")
    assert bag.status["status"] == res.status and bag.status["samples"] == 0


@pytest.fixture
def active_accel_pair(spin_node):
    """An accelerometer-pair node configured and active in a context of its own, with a listener on
    the fault topic; no other node runs, so the test hands it samples itself."""
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from std_msgs.msg import String

    from hdd_common.ros_node import FAULT_QOS
    from hdd_common.topics import FAULT_TOPIC
    from hdd_plant.accel_pair_node import AccelPairNode
    domain = int(os.environ["ROS_DOMAIN_ID"])
    node, raised = spin_node(lambda ctx: AccelPairNode(context=ctx, parameter_overrides=[
        Parameter("run.samples", value=100)]), domain)
    faults, got = [], threading.Event()
    listener, _ = spin_node(lambda ctx: Node("fault_listener", context=ctx), domain)
    listener.create_subscription(String, FAULT_TOPIC, lambda m: (faults.append(m.data), got.set()), FAULT_QOS)
    node.trigger_configure()
    node.trigger_activate()
    return node, faults, got, raised


def test_a_sample_out_of_order_at_a_filter_node_is_a_fault(active_accel_pair):
    node, faults, got, raised = active_accel_pair
    zero = (0.0,)          # /drive/base_accel carries one signal
    node.on_sample(0, zero)
    node.on_sample(2, zero)                   # sample 1 skipped
    deadline = time.monotonic() + 60
    while not got.is_set() and time.monotonic() < deadline:
        got.wait(0.1)
    assert faults and faults[0].startswith("accel_pair: /drive/base_accel: sample 2 arrived while 1 was expected"), faults
    assert node.failed and node.k == 1 and raised == []
    node.on_sample(1, zero)                   # a failed node computes nothing more
    assert node.k == 1
