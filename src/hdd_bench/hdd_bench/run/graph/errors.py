"""The node-graph modes' error: what a graph run could not do (no rclpy here, so the API and the
command line can catch it without loading ROS)."""


class GraphError(RuntimeError):
    """The graph could not do what a run needs; the message says which node and what."""
