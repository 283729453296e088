"""Accelerometer-pair node: base acceleration of sample k in, the pair's readings of k out."""
from hdd_plant.ros_node import SampleFilterNode, spin_main

from .accelerometer import AccelerometerPair
from .schema import ACCEL_PAIR


class AccelPairNode(SampleFilterNode):
    schema = ACCEL_PAIR
    input_topic = "/drive/base_accel"
    output_topic = "/accel_pair/base_accel"

    def __init__(self, **kwargs):
        super().__init__("accel_pair", **kwargs)

    def make_core(self, params):
        return AccelerometerPair(params)

    def compute(self, values):
        return self.core.step(values[0])


def main(args=None):
    return spin_main(AccelPairNode, args)


if __name__ == "__main__":
    main()
