"""The project's workarounds for rclpy: every use of rclpy's private API is here, and
:data:`RECHECK` lists all that depends on rclpy's version.

Written for rclpy 7.1.6 (ROS 2 Jazzy: ``ros-rclpy`` and ``ros-jazzy-rclpy`` 7.1.6 in
requirements.lock).  tests/test_compat.py fails when another version is installed: then
re-check each item of :data:`RECHECK` against it and set :data:`RCLPY_VERSION`.

- :data:`RCLError`: the error rcl raises through rclpy (a malformed ``--ros-args``, a lifecycle
  transition the current state does not have).  rclpy exports it only from its private
  ``rclpy.impl.implementation_singleton``.
- :func:`refuse_unregistered_transitions`: rclpy's ``LifecycleNode`` raises in its change_state
  service when asked, by id, for a transition the current state does not have, and the exception
  ends the node's spin (upstream issue ros2/rclpy#1209, fixed by ros2/rclpy#1319 after Jazzy).
  It wraps the service's callback, reached through the private ``_service_change_state``, so the
  node answers ``success = False`` instead.
- Not private, so not here: the bench spins rclpy's ``EventsExecutor`` in slices, as its
  ``spin()`` neither ends on SIGTERM nor answers the lifecycle services of a node in another
  process (:func:`hdd_common.ros_node.make_executor`).
"""
from __future__ import annotations

from .env import localhost_env

localhost_env()

from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

# the distribution that installs the rclpy package, and its version these workarounds were written for
RCLPY_DISTRIBUTION = "ros-rclpy"
RCLPY_VERSION = "7.1.6"

# what to re-check when rclpy changes
RECHECK = (
    "RCLError: still only in rclpy.impl.implementation_singleton, or exported publicly now?",
    "refuse_unregistered_transitions: does LifecycleNode still keep its change_state service as "
    "_service_change_state, and does it still raise for a transition the state lacks (ros2/rclpy#1209; "
    "ros2/rclpy#1319 makes it answer success=False, and the guard can go)?",
    "hdd_common.ros_node.make_executor: does EventsExecutor.spin() still neither end on SIGTERM nor answer "
    "the lifecycle services of a node in another process (the reason the bench spins in slices)?",
)

RCLError = _rclpy.RCLError


def refuse_unregistered_transitions(node) -> None:
    """Make ``node``'s (a ``LifecycleNode``'s) change_state service answer ``success = False``
    where rclpy would raise.

    rclcpp answers a request for a transition the current state does not have (a client's
    repeated request, a wrong id) ``success = False`` and stays up; so do our nodes.  A node
    without the service (an rclpy that names it otherwise) is left as it is.
    """
    srv = getattr(node, "_service_change_state", None)
    if srv is not None:
        srv.callback = _refusing_unregistered(srv.callback, node.get_logger())


def _refusing_unregistered(on_change_state, logger):
    """``on_change_state`` answering ``success = False`` where it would raise.

    The raise comes before any state change, so refusing leaves the node where it was.
    """
    def guarded(request, response):
        try:
            return on_change_state(request, response)
        except RCLError as exc:
            logger.warning(f"change_state {request.transition.id} {request.transition.label!r} refused: {exc}")
            response.success = False
            return response
    return guarded
