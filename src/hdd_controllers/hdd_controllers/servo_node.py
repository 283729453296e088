"""Feedback servo node (managed): PES reading of sample k in, DAC command of k out."""
from hdd_plant.ros_node import SampleNode, index, spin_main
from hdd_plant.topics import TOPIC_BY_NAME, get_signals, message_class

from .lead_lag import LeadLagServo
from .schema import SERVO


class ServoNode(SampleNode):
    schema = SERVO

    def __init__(self, **kwargs):
        super().__init__("servo", **kwargs)

    def make_core(self, params):
        return LeadLagServo(params)

    def setup_topics(self):
        self.send = self.publisher_for(TOPIC_BY_NAME["/servo/command"])
        t = TOPIC_BY_NAME["/drive/pes"]
        self.sub(message_class(t), t.name, lambda m: self.on_pes(m, t))
        self.k = 0

    def on_pes(self, msg, topic):
        k = index(msg.header.stamp, self.ts_ns)
        if not self.active or k != self.k:
            if self.active:
                self.get_logger().error(f"PES of sample {k} while expecting {self.k}")
            return
        pes_adc = get_signals(msg, topic)[0]
        self.send(k, (self.core.step(pes_adc),))
        self.k += 1


def main(args=None):
    return spin_main(ServoNode, args)


if __name__ == "__main__":
    main()
