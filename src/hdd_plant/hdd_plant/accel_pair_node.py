"""Accelerometer-pair node: base acceleration of sample k in, the pair's readings of k+1 out.

A reading depends on the base motion up to the previous sample (the sensors' low-pass is held
over the sample), so the node sends the readings of k+1 as soon as it has taken in the base
acceleration of k, and those of sample 0 on activation.  The feedforwards then have their
reading before the plant's sample arrives: the accelerometers are off the loop's critical path.
"""
import sys

from hdd_common.env import hold_interrupt, stacks_on_request

stacks_on_request()         # SIGUSR1: this process's stacks to its log, for a bench that finds it deaf
_held = hold_interrupt()     # a Ctrl-C while the modules below import: raised once they have

from hdd_common import wiring
from hdd_common.ros_node import SampleFilterNode, spin_main

from .accelerometer import AccelerometerPair
from .schema import ACCEL_PAIR

_held.release()


class AccelPairNode(SampleFilterNode):
    schema = ACCEL_PAIR
    # the wiring's: the base acceleration of sample k - 1 makes the readings of k
    input_topic = wiring.SIGNAL_TOPIC[wiring.ACCEL_PAIR.inputs[0].signal]
    output_topic = wiring.ACCEL_PAIR.outputs[0]
    output_lead = wiring.ACCEL_PAIR.inputs[0].lag

    def __init__(self, **kwargs):
        super().__init__("accel_pair", **kwargs)

    def make_core(self, params):
        return AccelerometerPair(params)

    def first_output(self):
        return self.core.read()

    def compute(self, values):
        self.core.take(values[0])
        return self.core.read()


def main(args=None) -> int:
    """``accel_pair_node [--ros-args ...]``: the node until SIGTERM (status 0) or Ctrl-C (130, at any
    point of its start-up too)."""
    return spin_main(AccelPairNode, args)


if __name__ == "__main__":
    sys.exit(main())
