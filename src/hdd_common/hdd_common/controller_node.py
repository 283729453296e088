"""The node of any registered controller (managed, lifecycle): its declared inputs of sample k in,
its command of sample k out.  ``controller_node NAME --ros-args ...`` runs one; the built-in
controllers' console scripts are this node with their name.

Nothing here is specific to a controller: the inputs, the lags, the command topic, the parameter
schema and the core all come from its :class:`hdd_common.controller.ControllerSpec`.
"""
from __future__ import annotations

import math
import sys

from .env import hold_interrupt, stacks_on_request

stacks_on_request()         # SIGUSR1: this process's stacks to its log, for a bench that finds it deaf
_held = hold_interrupt()     # a Ctrl-C while the modules below import: raised once they have

from .controller import ControllerSpec, failure_reason
from .registry import load_spec, registered
from .ros_node import SampleJoinNode, spin_main, stamp
from .topics import TOPIC_BY_NAME, command_topic
from .wiring import topic_of

_held.release()


def snapshot_due(k: int, samples: int, every: int) -> bool:
    """Whether the snapshot after base sample ``k`` is recorded: every ``every`` samples and at the end."""
    return (k + 1) % every == 0 or k == samples - 1


class ControllerNode(SampleJoinNode):
    """A controller's node, made from its declaration."""

    def __init__(self, spec: ControllerSpec | str, **kwargs):
        self.spec = load_spec(spec) if isinstance(spec, str) else spec
        self.schema = self.spec.schema
        known = {**registered(), self.spec.name: self.spec}
        # one subscription per (topic, lag); each input picks its signal out of that topic's sample
        groups: list[tuple[str, int]] = []
        self.picks = []
        for inp in self.spec.inputs:
            topic = topic_of(inp.signal, known)
            key = (topic, inp.lag)
            if key not in groups:
                groups.append(key)
            t = self._topic(topic, known)
            self.picks.append((groups.index(key), list(t.signals).index(inp.signal)))
        self.inputs = tuple((self._topic(name, known), lag) for name, lag in groups)
        self.output = command_topic(self.spec.name, self.spec.command)
        super().__init__(self.spec.name, **kwargs)

    @staticmethod
    def _topic(name: str, known: dict):
        if name in TOPIC_BY_NAME:
            return TOPIC_BY_NAME[name]
        owner = next(s for s in known.values() if s.command_topic == name)
        return command_topic(owner.name, owner.command)

    def make_core(self, params):
        return self.spec.make_core(params)

    def setup_topics(self):
        super().setup_topics()
        self.snapshot_pub = None
        if self.spec.snapshots:
            from sensor_msgs.msg import JointState
            self._joint_state = JointState
            self.snapshot_pub = self.pub(JointState, self.spec.weights_topic)
            self.names = [f"w{i}" for i in range(self.core.snapshot().size)]

    def compute(self, k, values):
        args = [0.0 if values[g] is None else values[g][i] for g, i in self.picks]
        try:
            u = float(self.core.step(*args))
        except Exception as exc:       # a plugin's bug ends the run with its name, not the node
            return self._fail(k, f"raised {type(exc).__name__}: {exc}")
        if not math.isfinite(u):
            return self._fail(k, failure_reason(self.core, k, u))
        if self.snapshot_pub is not None and snapshot_due(k, self.samples, self.core.snapshot_every):
            msg = self._joint_state(name=self.names, position=[float(w) for w in self.core.snapshot()])
            msg.header.stamp = stamp(k, self.ts_ns)
            msg.header.frame_id = self.spec.name
            self.snapshot_pub.publish(msg)
        return (u,)

    def _fail(self, k: int, reason: str) -> None:
        """Fault the run at sample ``k``, its simulated time [s] after the reason."""
        self.fault(f"{reason} (t={k * self.ts_ns * 1e-9:.6f} s)")


def controller_main(ref: str, args=None) -> int:
    """``main()`` of a controller's console script (``ref``: a registered name or ``module:ATTR``).

    Returns 2 for a controller that cannot be loaded, 130 after a Ctrl-C while its modules import
    and its spec is built (held until then: see :func:`hdd_common.env.hold_interrupt`), and
    otherwise what :func:`spin_main` returns.
    """
    from .params import ConfigError
    held = hold_interrupt()
    spec = error = None
    try:
        spec = load_spec(ref)
    except ConfigError as exc:      # a plugin whose import a Ctrl-C broke is named too: the Ctrl-C wins
        error = exc
    except KeyboardInterrupt:       # a second Ctrl-C
        return 130
    finally:
        interrupted = held.release(deliver=False)
    if interrupted:
        return 130
    if error is not None:
        print(f"controller_node: error: {error}", file=sys.stderr)
        return 2
    return spin_main(lambda **kw: ControllerNode(spec, **kw), args, schema=spec.schema)


def controller_node_help(prog: str) -> str:
    """``controller_node --help``: the usage with the controllers it can run."""
    from .node_help import SAMPLE_NODE_AFTER, node_help
    return node_help(prog, "NAME", "the node of any controller: its declared inputs of sample k in, its command of "
                     f"sample k out; NAME is a registered controller ({', '.join(registered())}) or module:ATTR "
                     "of a ControllerSpec, and `controller_node NAME --help` tells that controller's",
                     usage="NAME [--ros-args [-r __node:=NAME] [-p NAME:=VALUE ...] [--params-file FILE]]",
                     after=SAMPLE_NODE_AFTER)


def main(args=None) -> int:
    """``controller_node NAME|module:ATTR [--ros-args ...]``: the node of a controller."""
    argv = sys.argv[1:] if args is None else list(args)
    if argv and argv[0] in ("-h", "--help"):
        print(controller_node_help("controller_node"), end="")
        return 0
    if not argv or argv[0].startswith("-"):
        print(f"controller_node: give a controller first (a registered name, or module:ATTR of a "
              f"ControllerSpec); registered: {', '.join(registered())}", file=sys.stderr)
        return 2
    return controller_main(argv[0], [sys.argv[0]] + argv[1:])


if __name__ == "__main__":
    sys.exit(main())
