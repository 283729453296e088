"""Drive plant node: publishes PES and base motion of sample k, takes the controls of k.

Lockstep: outputs of k go out once the plant has advanced to k and the bench's clock
allows it (``k < clock + run.window``); the plant advances to k+1 only when the
excitation of k and the command of k of every active controller have arrived.
"""
import functools
import sys

from hdd_common.env import hold_interrupt, stacks_on_request

stacks_on_request()         # SIGUSR1: this process's stacks to its log, for a bench that finds it deaf
_held = hold_interrupt()     # a Ctrl-C while the modules below import: raised once they have

from hdd_common.ros_node import SampleNode, spin_main
from hdd_common.topics import TOPIC_BY_NAME, command_topic
from hdd_common.wiring import SIGNAL_TOPIC, excitation_signal, plant_block

from .drive import DrivePlant, sum_commands, target_code
from .schema import DRIVE_PLANT

_held.release()


class DrivePlantNode(SampleNode):
    schema = DRIVE_PLANT

    def __init__(self, **kwargs):
        super().__init__("drive_plant", **kwargs)

    def make_core(self, params):
        return DrivePlant(params)

    def setup_topics(self):
        # whatever controllers the run names: each publishes /<name>/command (the bench checked the set)
        self.controllers = list(self.run_value("run.controllers"))
        if not self.controllers or not all(c.isidentifier() for c in self.controllers):
            raise ValueError(f"run.controllers = {self.controllers}: name the run's controllers")
        # the shaker's one signal goes to the plant input the run's profile.target names
        self.target = target_code(self.run_value("run.excitation"))
        pes, base_accel, actuation = plant_block({}).outputs         # the wiring's
        self.send_pes = self.publisher_for(TOPIC_BY_NAME[pes])
        self.send_base = self.publisher_for(TOPIC_BY_NAME[base_accel])
        self.send_act = self.publisher_for(TOPIC_BY_NAME[actuation])
        exc = TOPIC_BY_NAME[SIGNAL_TOPIC[excitation_signal(self.run_value("run.excitation"))]]
        self.sample_sub(exc, functools.partial(self.on_input, None))
        for c in self.controllers:
            self.sample_sub(command_topic(c, "u"), functools.partial(self.on_input, c))
        self.clock_sub(self.on_clock)
        self.k = 0                 # the plant's state is at sample k
        self.sent = -1             # outputs published up to this sample
        self.clock = -1
        self.excitation = {}
        self.commands = {c: {} for c in self.controllers}
        self.last = None

    def on_clock(self, k: int):
        self.clock = max(self.clock, k)
        self.advance()

    def on_input(self, controller, k: int, values: tuple):
        (self.excitation if controller is None else self.commands[controller])[k] = values[0]
        self.advance()

    def advance(self):
        while self.active and self.k < self.samples:
            k = self.k
            if self.sent < k:
                if k >= self.clock + self.window:
                    return
                self.send_outputs(k)
            if k not in self.excitation:
                return
            for c in self.controllers:
                if k not in self.commands[c]:
                    return
            e = self.excitation.pop(k)
            u = sum_commands({c: self.commands[c].pop(k) for c in self.controllers})
            v = self.core.excite(u, self.target, e)
            actuation = (v, self.last.force_n, u)
            self.k += 1
            # the PES of k+1 before the actuation of k: the controllers wait for the PES (the loop's
            # critical path); only the bench reads the actuation, and it is not waiting for it
            if self.k < self.samples and self.k < self.clock + self.window:
                self.send_outputs(self.k)
            self.send_act(k, actuation)

    def send_outputs(self, k: int) -> None:
        """The PES and base motion of sample k (the plant is at k)."""
        y = self.core.output()
        self.send_pes(k, (y.pes_adc_m, y.pes_true_m, y.track_m))
        self.send_base(k, (y.base_accel,))
        self.last = y
        self.sent = k


def main(args=None) -> int:
    """``drive_plant_node [--ros-args ...]``: the node until SIGTERM (status 0) or Ctrl-C (130, at any
    point of its start-up too)."""
    return spin_main(DrivePlantNode, args)


if __name__ == "__main__":
    sys.exit(main())
