"""The sample topics' wire format: the CDR a node publishes as bytes is the standard message."""
from rclpy.serialization import deserialize_message, serialize_message

from hdd_common.ros_node import stamp
from hdd_common.topics import TOPICS, command_topic, get_signals, message_class, set_signals, wire


def test_wire_bytes_are_the_standard_message_both_ways():
    for t in TOPICS + (command_topic("my_ff", "u_my"),):
        cls = message_class(t)
        msg = cls()
        msg.header.stamp = stamp(123457, 50_000)
        msg.header.frame_id = t.frame_id
        values = tuple(0.5 + i for i in range(len(t.signals)))
        set_signals(msg, t, values)
        ours = wire(t).pack(123457 * 50_000, values)
        theirs = bytes(serialize_message(msg))
        assert len(ours) == len(theirs), t.name      # padding may differ: rclpy leaves it as memory held
        back = deserialize_message(ours, cls)
        assert back.header == msg.header and get_signals(back, t) == values, t.name
        assert wire(t).unpack(theirs) == (123457 * 50_000, values), t.name


def test_signals_out_of_field_order_and_unused_fields():
    """A topic whose table lists its signals against the message's field order, and fields no
    signal uses: they travel as zeros and come back in the table's order."""
    from hdd_common.topics import Topic
    t = Topic("/x/backwards", "geometry_msgs/msg/AccelStamped", "x",
              {"c": ("accel.angular.z", "1"), "a": ("accel.linear.x", "1"), "b": ("accel.angular.x", "1")}, "x", "")
    data = wire(t).pack(7 * 50_000, (3.0, 1.0, 2.0))
    msg = deserialize_message(data, message_class(t))
    assert (msg.accel.linear.x, msg.accel.linear.y, msg.accel.linear.z) == (1.0, 0.0, 0.0)
    assert (msg.accel.angular.x, msg.accel.angular.y, msg.accel.angular.z) == (2.0, 0.0, 3.0)
    assert wire(t).unpack(data) == (7 * 50_000, (3.0, 1.0, 2.0))


def test_clock_bytes_are_the_standard_message_both_ways():
    from rosgraph_msgs.msg import Clock

    from hdd_common.topics import clock_cdr, clock_index
    for k in (0, 1, 19_999, 20_000, 123_457, 2**31 // 50):      # across whole seconds
        msg = Clock(clock=stamp(k, 50_000))
        assert clock_cdr(k * 50_000) == bytes(serialize_message(msg)), k
        assert deserialize_message(clock_cdr(k * 50_000), Clock) == msg, k
        assert clock_index(bytes(serialize_message(msg)), 50_000) == k, k
