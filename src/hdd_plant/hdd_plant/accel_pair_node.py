"""Accelerometer-pair node: base acceleration of sample k in, the pair's readings of k+1 out.

A reading depends on the base motion up to the previous sample (the sensors' low-pass is held
over the sample), so the node sends the readings of k+1 as soon as it has taken in the base
acceleration of k, and those of sample 0 on activation.  The feedforwards then have their
reading before the plant's sample arrives: the accelerometers are off the loop's critical path.
"""
from hdd_plant.ros_node import SampleNode, spin_main
from hdd_plant.topics import TOPIC_BY_NAME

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
        self.sample_sub(TOPIC_BY_NAME["/drive/base_accel"], self.on_base_accel)
        self.k = 0        # the base sample expected next

    def on_activate(self, state):
        result = super().on_activate(state)
        if self.samples > 0:
            self.send(0, self.core.read())
        return result

    def on_base_accel(self, k: int, values: tuple):
        if not self.active:
            return
        if k != self.k:
            self.get_logger().error(f"/drive/base_accel: sample {k} while expecting {self.k}")
            return
        self.core.take(values[0])
        self.k += 1
        if self.k < self.samples:
            self.send(self.k, self.core.read())


def main(args=None):
    return spin_main(AccelPairNode, args)


if __name__ == "__main__":
    main()
