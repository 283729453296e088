"""Shaker node: publishes the excitation, ``run.window`` samples ahead of ``/clock``."""
import sys

from hdd_common.env import hold_interrupt, stacks_on_request

stacks_on_request()         # SIGUSR1: this process's stacks to its log, for a bench that finds it deaf
_held = hold_interrupt()     # a Ctrl-C while the modules below import: raised once they have

from hdd_common import wiring
from hdd_common.ros_node import SampleNode, spin_main
from hdd_common.topics import TOPIC_BY_NAME

from .schema import SHAKER
from .shaker import Shaker

_held.release()


class ShakerNode(SampleNode):
    schema = SHAKER

    def __init__(self, **kwargs):
        super().__init__("shaker", **kwargs)

    def make_core(self, params):
        self.target = params["profile.target"]
        return Shaker(params)

    def setup_topics(self):
        # the wiring's topic of the signal this profile's target drives
        name = wiring.SIGNAL_TOPIC[wiring.excitation_signal(self.target)]
        self.send = self.publisher_for(TOPIC_BY_NAME[name])
        self.clock_sub(self.on_clock)
        self.next_k = 0

    def on_clock(self, k: int):
        if not self.active:
            return
        upto = min(k + self.window, self.samples)
        if upto > self.next_k:
            block = self.core.block(upto - self.next_k)
            for i, value in enumerate(block.tolist()):
                self.send(self.next_k + i, (value,))
            self.next_k = upto


def main(args=None) -> int:
    """``shaker_node [--ros-args ...]``: the node until SIGTERM (status 0) or Ctrl-C (130, at any
    point of its start-up too)."""
    return spin_main(ShakerNode, args)


if __name__ == "__main__":
    sys.exit(main())
