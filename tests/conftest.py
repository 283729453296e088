"""Test-wide setup: keep any ROS 2 graph on loopback, in a domain of this run's own."""
import os
import random

import pytest

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", str(random.Random(os.getpid()).randint(1, 100)))
os.environ.setdefault("MPLBACKEND", "Agg")
# as the command line does, so in-process runs and the nodes they start share one BLAS setting
from hdd_common.env import single_thread_blas

single_thread_blas()


@pytest.fixture
def defaults():
    """Validated default parameters of every node, for the rigid_once drive."""
    from hdd_bench.run.build import build_run
    return build_run("sine100", "fb").params


@pytest.fixture
def literal():
    from hdd_bench.run.build import build_run
    return build_run("sine100", "fb", drive="literal").params


@pytest.fixture
def spin_node():
    """``spin_node(make_node, domain)``: a node in a context of its own, spun on a thread the way a
    node process spins it (:func:`hdd_common.ros_node.spin_for` slices); returns ``(node, raised)``,
    ``raised`` holding what ended the spin (an exception out of a callback ends a node process).
    Shut down after the test."""
    import threading

    import rclpy
    from rclpy.executors import ExternalShutdownException

    from hdd_common.ros_node import close_context, make_executor, spin_for
    started = []

    def start(make_node, domain: int):
        ctx = rclpy.Context()
        rclpy.init(context=ctx, domain_id=domain)
        node = make_node(ctx)
        executor = make_executor(ctx)
        executor.add_node(node)
        raised = []

        def spin():
            while ctx.ok():
                try:
                    spin_for(executor, 0.1)
                except ExternalShutdownException:
                    return
                except Exception as exc:     # recorded for the test
                    raised.append(exc)
                    return
        thread = threading.Thread(target=spin, daemon=True)
        thread.start()
        started.append((ctx, thread, executor, node))
        return node, raised
    yield start
    for ctx, thread, executor, node in started:
        rclpy.try_shutdown(context=ctx)
        thread.join(timeout=5.0)
        executor.shutdown()
        close_context(ctx, [node])
