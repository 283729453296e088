"""Accelerometer-pair node: base acceleration of sample k in, the pair's readings of k out."""
from hdd_plant.ros_node import SampleNode, index, spin_main
from hdd_plant.topics import TOPIC_BY_NAME, get_signals, message_class

from .accelerometer import AccelerometerPair
from .schema import ACCEL_PAIR


class AccelPairNode(SampleNode):
    schema = ACCEL_PAIR

    def __init__(self, **kwargs):
        super().__init__("accel_pair", **kwargs)

    def make_core(self, params):
        return AccelerometerPair(params)

    def setup_topics(self):
        self.send = self.publisher_for(TOPIC_BY_NAME["/accel_pair/base_accel"])
        t = TOPIC_BY_NAME["/drive/base_accel"]
        self.sub(message_class(t), t.name, lambda m: self.on_base_accel(m, t))
        self.k = 0

    def on_base_accel(self, msg, topic):
        k = index(msg.header.stamp, self.ts_ns)
        if not self.active or k != self.k:
            if self.active:
                self.get_logger().error(f"base acceleration of sample {k} while expecting {self.k}")
            return
        self.send(k, self.core.step(get_signals(msg, topic)[0]))
        self.k += 1


def main(args=None):
    return spin_main(AccelPairNode, args)


if __name__ == "__main__":
    main()
