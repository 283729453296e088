"""Fixed IIR feedforward node (managed): measured base acceleration of sample k in, command of k out."""
from hdd_plant.ros_node import SampleFilterNode, spin_main

from .feedforward import IirFeedforward
from .schema import IIR_FF


class IirFeedforwardNode(SampleFilterNode):
    schema = IIR_FF
    input_topic = "/accel_pair/base_accel"   # angular.z: the pair's combined base angular acceleration
    output_topic = "/iir_ff/command"

    def __init__(self, **kwargs):
        super().__init__("iir_ff", **kwargs)

    def make_core(self, params):
        return IirFeedforward(params)

    def compute(self, values):
        return (self.core.step(values[2]),)


def main(args=None):
    return spin_main(IirFeedforwardNode, args)


if __name__ == "__main__":
    main()
