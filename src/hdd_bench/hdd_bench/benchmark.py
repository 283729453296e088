"""The performance benchmark (issue 7): the full node set in every execution mode, measured in one
invocation, beside the middleware floor of the same layout.

Each measurement runs in a fresh child process, so its peak memory is its own:

- a run with the full node set (shaker, plant, accelerometer pair, servo, FxLMS adapting, disturbance
  observer, the bench recording every topic) for a fixed simulated duration, per mode;
- the floor: a lockstep ring with the same message types and the same number of messages on the
  critical path per base sample, and no work in the callbacks (one executor in one process for
  ``single``, one process per ring node for ``processes``);
- the analysis of the bag just written: messages decoded into arrays and analysed per second.

``hdd-bench benchmark [--json]`` prints the table; speed is only ever measured here, never asserted
in a test.
"""
from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

# The messages in series per base sample with run.window = 1, full node set: the bench's clock
# releases the shaker, whose table sample the plant needs for the base motion, whose base
# acceleration the accelerometer pair reads, whose reading the feedforward needs, whose command
# the plant needs before it publishes the sample's actuation, which the bench records last.
CRITICAL_PATH = [("/clock", "rosgraph_msgs/msg/Clock"),
                 ("/shaker/table_accel", "geometry_msgs/msg/AccelStamped"),
                 ("/drive/base_accel", "geometry_msgs/msg/AccelStamped"),
                 ("/accel_pair/base_accel", "geometry_msgs/msg/AccelStamped"),
                 ("/fxlms_ff/command", "geometry_msgs/msg/Vector3Stamped"),
                 ("/drive/actuation", "geometry_msgs/msg/Vector3Stamped")]
FULL_SET = "fxlmsdob"


def full_run_config(duration_s: float):
    from .config import build_run
    return build_run("sine100", FULL_SET, bench={"duration_s": duration_s, "settle_s": 0.0},
                     layers=[("benchmark: the FxLMS adapts", {"fxlms_ff": {"mode": "adapt"}})])


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def measure_simulation(duration_s: float) -> dict:
    """The direct mode's fused loop alone (no bag): what the compiled cores cost per sample."""
    import numpy as np
    from .direct import DIRECT_BLOCK, SIGNALS, Cores, simulate_block
    cfg = full_run_config(duration_s)
    cores = Cores(cfg)
    simulate_block(cores, cores.shaker.block(10), "base", {}, 0, cfg.samples)   # compiled before timing
    t0 = time.perf_counter()
    done = 10
    while done < cfg.samples:
        m = min(DIRECT_BLOCK, cfg.samples - done)
        simulate_block(cores, cores.shaker.block(m), "base", {s: np.zeros(m) for s in SIGNALS}, done, cfg.samples)
        done += m
    wall = time.perf_counter() - t0
    return {"samples": done - 10, "wall_s": wall, "rtf": (done - 10) * cfg.ts / wall,
            "us_per_sample": wall / (done - 10) * 1e6}


def measure_disk(folder: Path, megabytes: float) -> float:
    """MB/s of plain sequential writes of ``megabytes`` to a new file in ``folder`` (the most any
    recording to that disk can sustain), written in the bag's chunk size and synced."""
    import numpy as np
    block = np.random.default_rng(0).integers(0, 255, 1 << 23, dtype=np.uint8)   # 8 MB
    path = Path(folder) / "disk-probe"
    t0 = time.perf_counter()
    with open(path, "wb") as f:
        for _ in range(max(1, int(megabytes / 8.4))):
            f.write(memoryview(block))
        f.flush()
        os.fsync(f.fileno())
    wall = time.perf_counter() - t0
    size = path.stat().st_size / 1e6
    path.unlink()
    return size / wall


def measure_mode(mode: str, duration_s: float, out: Path) -> dict:
    """One run of the full node set; wall time excludes process start and discovery.

    Dirty pages of earlier measurements are written out first (``os.sync``), so one mode's
    bag does not slow the next one's writes."""
    from .analysis import analyze_run
    from .bag import read_run_bag
    from .direct import run_direct
    cfg = full_run_config(duration_s)
    path = out / mode
    if mode == "direct":
        run_direct(full_run_config(0.01), out / "warm-up")     # compiles the cores (cached on disk)
    os.sync()
    if mode == "direct":
        t0 = time.perf_counter()
        res = run_direct(cfg, path)
        wall = time.perf_counter() - t0
    else:
        from .graph import GraphRunner
        with GraphRunner(mode, out / "logs") as graph:
            t0 = time.perf_counter()
            res = graph.run(cfg, path)
            wall = time.perf_counter() - t0
    run_rss = _peak_rss_mb()          # recording only; the analysis below holds the whole bag in memory
    if res.status != "ok":
        raise RuntimeError(f"{mode}: the benchmark run ended {res.status}")
    bag_bytes = sum(f.stat().st_size for f in path.glob("*.mcap"))
    t1 = time.perf_counter()
    bag = read_run_bag(path)
    analyze_run(bag)
    analysis_s = time.perf_counter() - t1
    msgs = sum(s.size for s in bag.stamps_ns.values()) + bag.weights.shape[0]
    return {"mode": mode, "samples": res.samples, "sim_s": res.samples * cfg.ts, "wall_s": wall,
            "rtf": res.samples * cfg.ts / wall, "us_per_sample": wall / res.samples * 1e6,
            "peak_rss_mb": run_rss, "analysis_peak_rss_mb": _peak_rss_mb(), "bag_mb": bag_bytes / 1e6, "bag_write_mb_per_s": bag_bytes / 1e6 / wall,
            "bag_messages": msgs, "bag_write_msgs_per_s": msgs / wall,
            "analysis_msgs_per_s": msgs / analysis_s, "analysis_s": analysis_s,
            "bag_mb_per_sim_s": bag_bytes / 1e6 / (res.samples * cfg.ts)}


# ---- the floor: a lockstep ring of forwarding nodes with no work in the callbacks ----

def _msg_class(msgtype: str):
    import importlib
    pkg, _, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{pkg}.msg"), name)


def _ring_node(i: int, context=None):
    """Node ``i`` of the ring: takes hop i's message, sends hop i+1's (the same stamp)."""
    from rclpy.node import Node
    from hdd_plant.ros_node import CLOCK_QOS, sample_qos
    topic_in, type_in = CRITICAL_PATH[i]
    topic_out, type_out = CRITICAL_PATH[i + 1]
    node = Node(f"ring_{i}", context=context, start_parameter_services=False, enable_rosout=False)
    out_cls = _msg_class(type_out)
    pub = node.create_publisher(out_cls, topic_out, sample_qos(1))

    def forward(msg):
        m = out_cls()
        m.header.stamp = msg.clock if i == 0 else msg.header.stamp
        pub.publish(m)
    node.create_subscription(_msg_class(type_in), topic_in, forward, CLOCK_QOS if i == 0 else sample_qos(1))
    return node


def ring_node_main(i: int) -> int:
    """A ring node in its own process (``processes`` floor)."""
    import rclpy
    from hdd_plant.ros_node import localhost_env
    localhost_env()
    rclpy.init()
    node = _ring_node(i)
    ex = _executor(os.environ.get("HDD_BENCH_FLOOR_EXECUTOR", "default"))
    ex.add_node(node)
    try:
        ex.spin()
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def _executor(kind: str, context=None):
    if kind == "events":
        from rclpy.experimental import EventsExecutor
        return EventsExecutor(context=context)
    from hdd_plant.ros_node import make_executor
    return make_executor(context)


def measure_floor(mode: str, samples: int, executor: str = "default") -> dict:
    import threading
    import rclpy
    from rclpy.node import Node
    from rosgraph_msgs.msg import Clock
    from hdd_plant.ros_node import CLOCK_QOS, localhost_env, sample_qos, stamp
    from .domain import claim_domain, release_domain
    from .graph import _die_with_parent      # the launcher's own: children end with their parent
    localhost_env()
    domain = claim_domain()
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    hops = len(CRITICAL_PATH) - 1
    procs, ring = [], []
    try:
        if mode == "processes":
            env = {**os.environ, "ROS_DOMAIN_ID": str(domain), "HDD_BENCH_FLOOR_EXECUTOR": executor}
            procs = [subprocess.Popen([sys.executable, "-m", "hdd_bench.benchmark", "--ring-node", str(i)], env=env,
                                      preexec_fn=_die_with_parent) for i in range(hops)]
        else:
            ring = [_ring_node(i, ctx) for i in range(hops)]
        bench = Node("ring_bench", context=ctx, start_parameter_services=False, enable_rosout=False)
        clock = bench.create_publisher(Clock, "/clock", CLOCK_QOS)
        done = threading.Event()
        state = {"k": 0}
        ts_ns = 50_000

        def closed(msg):
            state["k"] += 1
            if state["k"] >= samples:
                done.set()
            else:
                clock.publish(Clock(clock=stamp(state["k"], ts_ns)))
        last_topic, last_type = CRITICAL_PATH[-1]
        bench.create_subscription(_msg_class(last_type), last_topic, closed, sample_qos(1))
        ex = _executor(executor, ctx)
        for n in ring + [bench]:
            ex.add_node(n)
        # the first clock goes out from a timer once the ring is connected, so everything spins in
        # this thread (the events executor does not like being spun from another)
        start = {}

        def kick():
            connected = bench.count_subscribers(CRITICAL_PATH[0][0]) >= 1 and bench.count_publishers(last_topic) >= 1
            if connected and "t0" not in start:
                start.setdefault("seen", time.monotonic())
                if time.monotonic() - start["seen"] > 0.5:      # every hop matched, not only the ends
                    start["t0"] = time.perf_counter()
                    clock.publish(Clock(clock=stamp(0, ts_ns)))
        bench.create_timer(0.1, kick)
        deadline = time.monotonic() + 600
        while not done.is_set():
            if time.monotonic() > deadline or ("t0" not in start and time.monotonic() > deadline - 540):
                raise RuntimeError("the floor ring did not connect or stalled")
            ex.spin_once(timeout_sec=0.05)
        wall = time.perf_counter() - start["t0"]
    finally:
        for p in procs:
            p.terminate()
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        rclpy.try_shutdown(context=ctx)
        release_domain(domain)
    return {"mode": mode, "executor": executor, "samples": samples, "hops_per_sample": hops + 1, "wall_s": wall,
            "us_per_sample": wall / samples * 1e6}


def _child(kind: str, mode: str, value: float, *extra: str) -> dict:
    """Run one measurement in a fresh process and return its JSON."""
    r = subprocess.run([sys.executable, "-m", "hdd_bench.benchmark", f"--{kind}", mode, str(value), *extra],
                       capture_output=True, text=True, timeout=3600)
    if r.returncode != 0:
        raise RuntimeError(f"benchmark {kind} {mode} failed:\n{r.stderr[-3000:]}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def run_benchmark(direct_s: float = 10.0, graph_s: float = 0.05, floor_samples: int = 2000) -> dict:
    rows = {m: _child("mode", m, direct_s if m == "direct" else graph_s) for m in ("direct", "single", "processes")}
    # the direct mode's two floors: the compiled loop without a bag, and the disk the bag goes to
    sim = _child("simulation", "direct", direct_s)
    d = rows["direct"]
    d["simulation_rtf"], d["simulation_us_per_sample"] = sim["rtf"], sim["us_per_sample"]
    with tempfile.TemporaryDirectory() as tmp:
        os.sync()
        d["disk_mb_per_s"] = measure_disk(Path(tmp), d["bag_mb"])
    d["disk_rtf"] = d["disk_mb_per_s"] / d["bag_mb_per_sim_s"]
    floors = {m: _child("floor", m, floor_samples) for m in ("single", "processes")}
    for m, f in floors.items():
        rows[m]["floor_us_per_sample"] = f["us_per_sample"]
        rows[m]["ratio_to_floor"] = rows[m]["us_per_sample"] / f["us_per_sample"]
    # what the experimental events executor would allow on the same ring (the nodes do not use it yet);
    # in one process only: a ring of processes spinning it never closed here (rclpy 7.1.6 wheels)
    events = {m: _child("floor", m, floor_samples, "--executor", "events") for m in ("single",)}
    for m, f in events.items():
        rows[m]["events_floor_us_per_sample"] = f["us_per_sample"]
        rows[m]["events_floor_rtf"] = 50e-6 / (f["us_per_sample"] * 1e-6)
    floors.update({f"{m}_events": f for m, f in events.items()})
    return {"full_set": FULL_SET, "critical_path": [t for t, _ in CRITICAL_PATH],
            "rows": list(rows.values()), "floors": list(floors.values()),
            "machine": {"cpus": os.cpu_count(), "python": sys.version.split()[0]}}


def print_table(result: dict) -> None:
    print(f"full node set ({result['full_set']}, FxLMS adapting), 20 kHz; critical path per sample: "
          f"{' -> '.join(result['critical_path'])}")
    print(f"{'mode':<10} {'sim s':>6} {'RTF':>9} {'us/sample':>10} {'floor us':>9} {'x floor':>8} "
          f"{'run MB':>7} {'bag MB/s':>9} {'bag msg/s':>10} {'analysis msg/s':>15}")
    for r in result["rows"]:
        floor = f"{r['floor_us_per_sample']:9.0f} {r['ratio_to_floor']:8.2f}" if "floor_us_per_sample" in r else \
            f"{'-':>9} {'-':>8}"
        print(f"{r['mode']:<10} {r['sim_s']:6.2f} {r['rtf']:9.3f} {r['us_per_sample']:10.1f} {floor} "
              f"{r['peak_rss_mb']:7.0f} {r['bag_write_mb_per_s']:9.1f} {r['bag_write_msgs_per_s']:10.3g} "
              f"{r['analysis_msgs_per_s']:15.3g}")
    d = next(r for r in result["rows"] if r["mode"] == "direct")
    print(f"  direct: the fused loop alone (no bag) {d['simulation_rtf']:.0f}x real time "
          f"({d['simulation_us_per_sample'] * 1e3:.0f} ns per sample); the bag takes {d['bag_mb_per_sim_s']:.1f} MB "
          f"per simulated second, and this disk writes {d['disk_mb_per_s']:.0f} MB/s synced: recording every topic "
          f"cannot beat {d['disk_rtf']:.0f}x real time here")
    for r in result["rows"]:
        if "events_floor_us_per_sample" in r:
            print(f"  {r['mode']}: the same ring with rclpy's EventsExecutor: {r['events_floor_us_per_sample']:.0f} us "
                  f"per sample, at most {r['events_floor_rtf']:.2f}x real time with {len(result['critical_path'])} "
                  "messages in series per sample")


def main(argv: list[str] | None = None) -> int:
    import argparse
    ap = argparse.ArgumentParser(prog="hdd-bench benchmark", description=__doc__.split("\n\n")[0])
    ap.add_argument("--direct-s", type=float, default=10.0, help="simulated seconds in direct mode (default 10)")
    ap.add_argument("--graph-s", type=float, default=0.05, help="simulated seconds in the graph modes")
    ap.add_argument("--floor-samples", type=int, default=2000, help="ring round trips per floor measurement")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--mode", nargs=2, metavar=("MODE", "SECONDS"), help=argparse.SUPPRESS)
    ap.add_argument("--floor", nargs=2, metavar=("MODE", "SAMPLES"), help=argparse.SUPPRESS)
    ap.add_argument("--simulation", nargs=2, metavar=("MODE", "SECONDS"), help=argparse.SUPPRESS)
    ap.add_argument("--ring-node", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--executor", default="default", choices=("default", "events"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.ring_node is not None:
        return ring_node_main(args.ring_node)
    if args.mode:
        with tempfile.TemporaryDirectory() as tmp:
            print(json.dumps(measure_mode(args.mode[0], float(args.mode[1]), Path(tmp))))
        return 0
    if args.simulation:
        print(json.dumps(measure_simulation(float(args.simulation[1]))))
        return 0
    if args.floor:
        print(json.dumps(measure_floor(args.floor[0], int(float(args.floor[1])), args.executor)))
        return 0
    result = run_benchmark(args.direct_s, args.graph_s, args.floor_samples)
    if args.json:
        print(json.dumps(result, indent=1))
    else:
        print_table(result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
