"""The one place the ROS graph is kept on loopback (no rclpy import here: it must run before any
rclpy context exists)."""
import os


def localhost_env() -> None:
    """Default ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` unless the user set a range."""
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
