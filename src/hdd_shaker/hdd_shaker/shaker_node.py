"""Shaker node: publishes the excitation, ``run.window`` samples ahead of ``/clock``."""
from hdd_common.ros_node import CLOCK_QOS, SampleNode, index, spin_main
from hdd_common.topics import TOPIC_BY_NAME
from hdd_common import wiring
from rosgraph_msgs.msg import Clock

from .schema import SHAKER
from .shaker import Shaker


class ShakerNode(SampleNode):
    schema = SHAKER

    def __init__(self, **kwargs):
        super().__init__("shaker", **kwargs)

    def make_core(self, params):
        self.target = params["profile.target"]
        return Shaker(params)

    def setup_topics(self):
        table_accel, input_injection = wiring.SHAKER.outputs     # the wiring's
        name = table_accel if self.target == "base" else input_injection
        self.send = self.publisher_for(TOPIC_BY_NAME[name])
        self.sub(Clock, "/clock", self.on_clock, CLOCK_QOS)
        self.next_k = 0

    def on_clock(self, msg: Clock):
        if not self.active:
            return
        upto = min(index(msg.clock, self.ts_ns) + self.window, self.samples)
        if upto > self.next_k:
            block = self.core.block(upto - self.next_k)
            for i, value in enumerate(block.tolist()):
                self.send(self.next_k + i, (value,))
            self.next_k = upto


def main(args=None):
    return spin_main(ShakerNode, args)


if __name__ == "__main__":
    main()
