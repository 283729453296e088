"""The middleware floor of a graph run: the run's layout with no work in it.

One no-op node per block of the wiring (shaker, plant, accelerometer pair, each controller) and a
bench that counts: the run's topics (names, message types, QoS), each subscribed by the wiring's
consumers and by the bench, so every sample makes the deliveries a real run makes
(:func:`hdd_common.wiring.consumers`).  The nodes are gated the way the real ones are
(:mod:`hdd_common.ros_node`, the plant and shaker nodes): the shaker streams up to
``clock + window - 1``, the plant sends the PES of ``k`` only while ``k < clock + window`` and
advances once the excitation and every command of ``k`` are in, the accelerometers run one
sample ahead, a controller answers sample ``k`` once each input of ``k - lag`` is in, and the
bench publishes ``/clock = m Ts`` once every topic's samples below ``m`` are in, in steps of
``window // 2``.

What is left out is the work: each node sends a CDR made once (no physics, no packing) and counts
what it receives instead of decoding it; the bench keeps no bag.  Every node still has its ROS
time source on ``/clock`` (``use_sim_time``), as the real nodes do.

``hdd-bench benchmark`` runs it in one process and executor (``single``) or one process per node
plus the bench (``processes``), over the same Fast DDS as the runs.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from dataclasses import dataclass

from hdd_common.topics import Topic, clock_cdr, clock_index
from hdd_common.wiring import SAME_SAMPLE_TOPICS, SIGNAL_TOPIC, blocks, run_topics, topic_of


@dataclass(frozen=True)
class FloorBlock:
    """A block of the wiring as the floor runs it: what it subscribes to and what it sends."""

    name: str
    role: str                              # source, plant, sensor, controller (the wiring's)
    inputs: tuple[tuple[Topic, int], ...]  # one subscription per topic, with the smallest lag read from it
    outputs: tuple[Topic, ...]             # the run topics it publishes


def block_to_json(b: FloorBlock) -> str:
    """A block as the command-line argument of its floor process (which then imports nothing of
    the registry: its start is not the run's to pay either)."""
    from dataclasses import asdict
    return json.dumps({"name": b.name, "role": b.role, "inputs": [[asdict(t), lag] for t, lag in b.inputs],
                       "outputs": [asdict(t) for t in b.outputs]})


def block_from_json(text: str) -> FloorBlock:
    def topic(d):
        return Topic(**{**d, "signals": {k: tuple(v) for k, v in d["signals"].items()}})
    d = json.loads(text)
    return FloorBlock(d["name"], d["role"], tuple((topic(t), lag) for t, lag in d["inputs"]),
                      tuple(topic(t) for t in d["outputs"]))


def floor_blocks(target: str, specs: dict) -> list[FloorBlock]:
    """The wiring's blocks with their run topics (``target``: a ``profile.target``): the same
    subscriptions the nodes of a run make, one per (node, topic)."""
    topics = {t.name: t for t in run_topics(target, specs)}
    out = []
    for b in blocks(specs):
        lags: dict[str, int] = {}
        for inp in b.inputs:
            name = SIGNAL_TOPIC[inp.signal] if inp.signal in SIGNAL_TOPIC else topic_of(inp.signal, specs)
            if name in topics:             # the excitation the run does not drive has no topic
                lags[name] = min(inp.lag, lags.get(name, inp.lag))
        out.append(FloorBlock(b.name, b.role, tuple((topics[n], lag) for n, lag in lags.items()),
                              tuple(topics[o] for o in b.outputs if o in topics)))
    return out


def deliveries(target: str, specs: dict) -> list[str]:
    """Every delivery of one sample in the floor, by topic: each node's subscription and the bench's."""
    fb = floor_blocks(target, specs)
    return [t.name for b in fb for t, _ in b.inputs] + [t.name for t in run_topics(target, specs)]


def _premade(topic: Topic) -> bytes:
    """One message of ``topic`` as CDR, made once: every sample the floor sends is these bytes."""
    from hdd_common.topics import wire
    return wire(topic).pack(0, [0.0] * len(topic.signals))


class FloorNode:
    """A no-op node of ``block``: the real node's subscriptions, publishers and gating, no work.

    ``samples`` and ``window`` as in a run; ``ts_ns`` is the base period [ns] (to read /clock)."""

    def __init__(self, block: FloorBlock, samples: int, window: int, ts_ns: int, context=None):
        from rclpy.node import Node
        from rclpy.parameter import Parameter
        from rosgraph_msgs.msg import Clock

        from hdd_common.ros_node import CLOCK_QOS, sample_qos
        from hdd_common.topics import message_class
        self.block, self.n, self.window, self.ts_ns = block, samples, window, ts_ns
        self.node = Node(block.name, context=context, start_parameter_services=False, enable_rosout=False,
                         parameter_overrides=[Parameter("use_sim_time", value=True)])
        qos = sample_qos(window)
        self.pubs = [(self.node.create_publisher(message_class(t), t.name, qos), _premade(t), t.name)
                     for t in block.outputs]
        self.counts = [0] * len(block.inputs)
        self.lags = [lag for _, lag in block.inputs]
        for i, (t, _) in enumerate(block.inputs):
            self.node.create_subscription(message_class(t), t.name, lambda _d, i=i: self.on_input(i), qos, raw=True)
        self.k = 0
        if block.role in ("source", "plant"):
            self.clock = -1
            self.node.create_subscription(Clock, "/clock", self.on_clock, CLOCK_QOS, raw=True)
        if block.role == "plant":
            # the PES and base motion of k exist before the commands of k; the rest after them
            self.before = [p for p in self.pubs if p[2] in SAME_SAMPLE_TOPICS]
            self.after = [p for p in self.pubs if p[2] not in SAME_SAMPLE_TOPICS]
            self.sent = -1
        if block.role == "sensor":
            self.lead = block.inputs[0][1]
            for k in range(min(self.lead, self.n)):      # the readings before the first input, on activation
                self._send(self.pubs)

    @staticmethod
    def _send(pubs) -> None:
        for pub, data, _ in pubs:
            pub.publish(data)

    def on_clock(self, data: bytes) -> None:
        self.clock = max(self.clock, clock_index(data, self.ts_ns))
        if self.block.role == "source":
            upto = min(self.clock + self.window, self.n)
            while self.k < upto:
                self._send(self.pubs)
                self.k += 1
        else:
            self.advance()

    def on_input(self, i: int) -> None:
        self.counts[i] += 1
        role = self.block.role
        if role == "plant":
            self.advance()
        elif role == "sensor":
            if self.counts[0] - 1 + self.lead < self.n:
                self._send(self.pubs)
        else:
            # a controller: sample k once every input's sample k - lag is in (absent before 0)
            while self.k < self.n and all(c > self.k - lag for c, lag in zip(self.counts, self.lags)):
                self._send(self.pubs)
                self.k += 1

    def advance(self) -> None:
        """The plant node's gating (hdd_plant.drive_plant_node): the outputs of k go out once the
        plant is at k and the clock allows it; it steps to k+1 once every input of k is in."""
        while self.k < self.n:
            k = self.k
            if self.sent < k:
                if k >= self.clock + self.window:
                    return
                self._send(self.before)
                self.sent = k
            if any(c <= k for c in self.counts):
                return
            self.k += 1
            if self.k < self.n and self.k < self.clock + self.window:    # the PES of k+1 first, as the plant
                self._send(self.before)
                self.sent = self.k
            self._send(self.after)


class FloorBench:
    """The bench of the floor: subscribes every run topic (the recorder's QoS), counts, and
    publishes ``/clock`` as the recorder does; ``done`` once every topic has all ``samples``."""

    def __init__(self, topics: list[Topic], samples: int, window: int, ts_ns: int, context=None):
        from rclpy.node import Node
        from rclpy.task import Future
        from rosgraph_msgs.msg import Clock

        from hdd_common.ros_node import CLOCK_QOS, sample_qos
        from hdd_common.topics import message_class
        self.n, self.ts_ns = samples, ts_ns
        self.step = max(1, window // 2)
        self.node = Node("bench", context=context, start_parameter_services=False, enable_rosout=False)
        self.clock_pub = self.node.create_publisher(Clock, "/clock", CLOCK_QOS)
        qos = sample_qos(window)
        self.topics = topics
        self.counts = [0] * len(topics)
        self.complete = 0
        self.clock = 0
        self.done = Future()             # every sample in; a future, so the executor's spin ends at it
        for i, t in enumerate(topics):
            self.node.create_subscription(message_class(t), t.name, lambda _d, i=i: self.on_message(i), qos, raw=True)

    def publish_clock(self, m: int) -> None:
        self.clock_pub.publish(clock_cdr(m * self.ts_ns))

    def on_message(self, i: int) -> None:
        self.counts[i] += 1
        if self.counts[i] != self.complete + 1:
            return                       # another topic is still behind this one
        m = min(self.counts)
        if m == self.complete:
            return
        self.complete = m
        if m == self.n:
            self.done.set_result(m)
        elif m - self.clock >= self.step:
            self.clock = m
            self.publish_clock(m)

    def connected(self, fb: list[FloorBlock]) -> bool:
        """Every run topic has its publisher and its subscribers (the nodes' and ours), and /clock
        the shaker's, the plant's and every node's time source (endpoint counts)."""
        readers = {t.name: 1 for t in self.topics}
        for b in fb:
            for t, _ in b.inputs:
                readers[t.name] += 1
        clock = sum(b.role in ("source", "plant") for b in fb) + len(fb)
        return all(self.node.count_publishers(n) >= 1 and self.node.count_subscribers(n) >= r
                   for n, r in readers.items()) and self.node.count_subscribers("/clock") >= clock


def floor_layout(specs: dict, target: str = "base") -> tuple[list[FloorBlock], list[Topic]]:
    return floor_blocks(target, specs), run_topics(target, specs)


def node_main(block: FloorBlock, samples: int, window: int, ts_ns: int) -> int:
    """One floor node in its own process (``processes``): spins until terminated."""
    import rclpy

    from hdd_common.ros_node import localhost_env, make_executor, spin_until_shutdown
    localhost_env()
    rclpy.init()
    node = FloorNode(block, samples, window, ts_ns)
    ex = make_executor()
    ex.add_node(node.node)
    try:
        spin_until_shutdown(ex)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass
    finally:
        node.node.destroy_node()
        rclpy.try_shutdown()
    return 0


def stop_processes(procs, grace_s: float = 10.0) -> None:
    """Terminate each process, and kill one that has not ended within ``grace_s`` [s]."""
    for p in procs:
        p.terminate()
        try:
            p.wait(grace_s)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def measure(mode: str, samples: int, specs: dict, window: int, ts_ns: int, target: str = "base") -> dict:
    """Wall time of ``samples`` lockstep samples of the floor, from ``/clock = 0`` to the last
    sample counted by the bench (as a run's ``lockstep_wall_s``), in ``mode``: every node in this
    process's executor (``single``) or one process each (``processes``), and the CPU time each
    process spent in that interval [s]."""
    import rclpy

    from hdd_bench.run.graph import (  # the launcher's own: children end with their parent
        claim_domain,
        die_with_parent,
        processes_cpu_s,
        release_domain,
    )
    from hdd_common.ros_node import close_context, localhost_env, make_executor, spin_for
    localhost_env()
    fb, topics = floor_layout(specs, target)
    domain = claim_domain()
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    procs, nodes = [], []
    try:
        if mode == "processes":
            env = {**os.environ, "ROS_DOMAIN_ID": str(domain)}
            procs = [subprocess.Popen([sys.executable, "-m", "hdd_bench.perf.floor", block_to_json(b), str(samples),
                                       str(window), str(ts_ns)], env=env, preexec_fn=die_with_parent) for b in fb]
        else:
            nodes = [FloorNode(b, samples, window, ts_ns, ctx) for b in fb]
        bench = FloorBench(topics, samples, window, ts_ns, ctx)
        ex = make_executor(ctx)
        for n in nodes + [bench]:
            ex.add_node(n.node)
        deadline = time.monotonic() + 120
        seen = None
        while True:              # every endpoint there, then a moment for every pair to match
            spin_for(ex, 0.05)
            if bench.connected(fb):
                seen = seen or time.monotonic()
                if time.monotonic() - seen > 0.5:
                    break
            if time.monotonic() > deadline:
                raise RuntimeError("the floor graph did not connect in 120 s")
        pids = {b.name: p.pid for b, p in zip(fb, procs)} | {"bench": os.getpid()}
        cpu0 = processes_cpu_s(pids)
        t0 = time.perf_counter()
        bench.publish_clock(0)
        deadline = time.monotonic() + 600
        while not bench.done.done():
            if time.monotonic() > deadline:
                raise RuntimeError(f"the floor graph stalled at sample {bench.complete}: counts {bench.counts}")
            spin_for(ex, 0.05, until=bench.done)
        wall = time.perf_counter() - t0
        cpu = processes_cpu_s(pids, since=cpu0)
    finally:
        stop_processes(procs)
        # destroyed, not only left to the context's shutdown: a transient-local writer that outlives
        # this call would hand its samples to the next graph in the domain (a run saw "sample 0" twice)
        close_context(ctx, [n.node for n in nodes + ([bench] if "bench" in locals() else [])])
        release_domain(domain)
    return {"mode": mode, "layout": "graph", "samples": samples, "window": window,
            "messages_per_sample": len(deliveries(target, specs)), "nodes": [b.name for b in fb] + ["bench"],
            "path": [t.name for t in topics], "wall_s": wall, "us_per_sample": wall / samples * 1e6,
            "cpu_s": cpu, "cpu_us_per_sample": sum(cpu.values()) / samples * 1e6}


if __name__ == "__main__":     # a processes-mode floor node: BLOCK_JSON SAMPLES WINDOW TS_NS
    sys.exit(node_main(block_from_json(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])))


__all__ = ["FloorBlock", "FloorNode", "FloorBench", "floor_blocks", "deliveries", "measure", "node_main"]
