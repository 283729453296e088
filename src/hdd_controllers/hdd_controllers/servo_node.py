"""Feedback servo node (managed): PES reading of sample k in, DAC command of k out."""
from hdd_plant.ros_node import SampleFilterNode, spin_main

from .lead_lag import LeadLagServo
from .schema import SERVO


class ServoNode(SampleFilterNode):
    schema = SERVO
    input_topic = "/drive/pes"        # vector.x: the PES as the servo ADC reads it
    output_topic = "/servo/command"

    def __init__(self, **kwargs):
        super().__init__("servo", **kwargs)

    def make_core(self, params):
        return LeadLagServo(params)

    def compute(self, values):
        return (self.core.step(values[0]),)


def main(args=None):
    return spin_main(ServoNode, args)


if __name__ == "__main__":
    main()
