"""Disturbance observer node (managed): PES of sample k and the servo's command of k-1 in, command of k out."""
from hdd_plant.ros_node import SampleJoinNode, spin_main

from .dob import DisturbanceObserver
from .schema import DISTURBANCE_OBSERVER


class DisturbanceObserverNode(SampleJoinNode):
    schema = DISTURBANCE_OBSERVER
    # x of /drive/pes: the servo ADC's reading; the servo's command of the previous sample
    inputs = (("/drive/pes", 0), ("/servo/command", 1))
    output_topic = "/disturbance_observer/command"

    def __init__(self, **kwargs):
        super().__init__("disturbance_observer", **kwargs)

    def make_core(self, params):
        return DisturbanceObserver(params)

    def compute(self, k, values):
        pes, servo = values
        return (self.core.step(pes[0], 0.0 if servo is None else servo[0]),)


def main(args=None):
    return spin_main(DisturbanceObserverNode, args)


if __name__ == "__main__":
    main()
