"""The lockstep's numbers, without ROS, for the nodes and for whoever sets them (the bench, its
command line, a launcher script): how far a node may run ahead of ``/clock``, and how deep a
sample topic's history is for that."""

# How far the nodes may run ahead of the bench's recording [samples].  The samples never depend
# on it; with 1 the bench's clock is on every sample's critical path, with 16 the loop is only
# plant -> PES -> controllers -> commands -> plant, and the shaker streams ahead.
DEFAULT_WINDOW = 16


def sample_depth(window: int) -> int:
    """History depth of every sample topic's endpoints for ``window`` [samples]: deep enough that
    the lockstep never overwrites an unread sample."""
    return max(16, 2 * window + 8)
