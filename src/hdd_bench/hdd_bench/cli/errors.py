"""The errors a user can cause, which ``hdd-bench``, ``hdd-launch`` and ``bench_node`` print as one
line naming the thing and the fix (exit status 2), never as a traceback."""
from __future__ import annotations


def user_errors() -> tuple[type[Exception], ...]:
    """A refused configuration or file, a bag that cannot be read, a graph run or ROS domain that
    cannot be had.  Their modules load no rclpy, so a direct-mode command catches them without it."""
    from hdd_bench.bags import BagError
    from hdd_bench.run.graph import DomainError, GraphError
    from hdd_common.params import ConfigError
    return ConfigError, BagError, GraphError, DomainError
