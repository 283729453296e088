"""FxLMS feedforward node (managed): measured base acceleration and PES of sample k in, command of k out.

Publishes the weights on /fxlms_ff/weights on the core's schedule; divergence is reported on
/bench/faults and the node stops, so the bench ends the run with the reason.
"""
from hdd_plant.ros_node import SampleJoinNode, spin_main, stamp
from hdd_plant.topics import WEIGHTS_TOPIC
from sensor_msgs.msg import JointState

from .fxlms import Diverged, FxlmsFeedforward, snapshot_due
from .schema import FXLMS_FF


class FxlmsFeedforwardNode(SampleJoinNode):
    schema = FXLMS_FF
    inputs = (("/accel_pair/base_accel", 0), ("/drive/pes", 0))
    output_topic = "/fxlms_ff/command"

    def __init__(self, **kwargs):
        super().__init__("fxlms_ff", **kwargs)

    def make_core(self, params):
        return FxlmsFeedforward(params)

    def setup_topics(self):
        super().setup_topics()
        self.weights_pub = self.pub(JointState, WEIGHTS_TOPIC)
        self.names = [f"w{i}" for i in range(self.core.weights.size)]

    def compute(self, k, values):
        accel, pes = values
        try:
            u = self.core.step(accel[2], pes[0])
        except Diverged as exc:
            self.fault(f"diverged: {exc} (t={k * self.ts_ns * 1e-9:.6f} s)")
            return None
        if snapshot_due(k, self.samples, self.core.snapshot_every):
            msg = JointState(name=self.names, position=[float(w) for w in self.core.weights])
            msg.header.stamp = stamp(k, self.ts_ns)
            msg.header.frame_id = "fxlms_ff"
            self.weights_pub.publish(msg)
        return (u,)


def main(args=None):
    return spin_main(FxlmsFeedforwardNode, args)


if __name__ == "__main__":
    main()
