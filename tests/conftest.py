"""Test-wide setup: keep any ROS 2 graph on loopback, in a domain of this run's own."""
import os
import random

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", str(random.Random(os.getpid()).randint(1, 100)))
os.environ.setdefault("MPLBACKEND", "Agg")
# as the command line does, so in-process runs and the nodes they start share one BLAS setting
from hdd_common.env import single_thread_blas  # noqa: E402
single_thread_blas()

import pytest  # noqa: E402


@pytest.fixture
def defaults():
    """Validated default parameters of every node, for the rigid_once drive."""
    from hdd_bench.config import build_run
    return build_run("sine100", "fb").params


@pytest.fixture
def literal():
    from hdd_bench.config import build_run
    return build_run("sine100", "fb", drive="literal").params
