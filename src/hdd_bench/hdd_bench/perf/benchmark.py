"""The performance benchmark: the full node set in every execution mode, measured in one
invocation, beside the middleware floor of the same layout.

Each measurement runs in a fresh child process (:mod:`hdd_bench.perf._children`), so its peak
memory is its own, and each is set beside what the machine gives it at that time
(:mod:`hdd_bench.perf.probes`: the disk, two processes against one, steal time):

- a run with the full node set (shaker, plant, accelerometer pair, servo, FxLMS adapting, disturbance
  observer, the bench recording every topic) for a fixed simulated duration, per mode;
- the floor, with no work in the callbacks: for ``single``, a ring of the same message types closed
  once per base sample, every delivery of a sample in one executor (one thread makes them one after
  another); for ``processes``, the run's own layout (:mod:`hdd_bench.perf.floor`): a no-op process per
  node and the bench, the run's topics and QoS, every delivery of a sample, lockstep-gated by the
  clock and the window as the nodes are.  Beside it, the ring of the loop's two messages across
  processes (the latency of the critical path alone);
- for ``direct``, its two ceilings: the fused loop without a bag, and the disk's synced write rate
  (the run and both ceilings each the median of five, taken in turn), and its ratio to the lower;
  and the seconds of the run spent in its bag's one fsync, at the close;
- population throughput: runs per minute of a small drive population on 1 and 2 local workers
  (five pairs, back to back in alternating order; the speed-up is the median pair's), with where
  each worker's time went;
- the analysis of the bag just written: messages decoded into arrays and analysed per second.
- the analysis of a 60 s bag (about 1 GB, written in direct mode and deleted after) in a process
  of its own: its peak memory and messages per second (``analysis_60s``).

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

from hdd_bench.perf.probes import (
    cpu_steal,
    disk_counters,
    disk_traffic,
    folder_megabytes,
    measure_disk,
    measure_disk_writers,
    measure_parallel_cpu,
    measure_parallel_memory,
    steal_fraction,
)
from hdd_common.topics import msgtype_class

FULL_SET = "fxlmsdob"
CHILDREN = "hdd_bench.perf._children"       # the module a measurement's child process runs


def child_command(kind: str, *args) -> list[str]:
    """The command line of a child process that runs measurement ``kind`` with ``args``
    (:mod:`hdd_bench.perf._children` parses it)."""
    return [sys.executable, "-m", CHILDREN, f"--{kind}", *(str(a) for a in args)]


def run_child(kind: str, mode: str, value: float, *extra: str) -> dict:
    """Run one measurement in a fresh process and return its JSON."""
    r = subprocess.run(child_command(kind, mode, value, *extra), capture_output=True, text=True, timeout=3600)
    if r.returncode != 0:
        raise RuntimeError(f"benchmark {kind} {mode} failed:\n{r.stderr[-3000:]}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def _full_set_specs():
    from hdd_bench.core import builtin_sets
    from hdd_common.registry import registered
    return {n: registered()[n] for n in builtin_sets()[FULL_SET].controllers}


def loop_path() -> list[tuple[str, str]]:
    """The messages in series per base sample when the nodes run ahead of the bench's clock (the
    window), from the wiring's critical path: the plant's PES, then a controller's command."""
    from hdd_common.wiring import critical_path, run_topics
    specs = _full_set_specs()
    types = {t.name: t.msgtype for t in run_topics("base", specs)}
    return [(name, types[name]) for name in critical_path(specs)]


def deliveries_per_sample() -> list[tuple[str, str]]:
    """Every delivery of one base sample of the full set: each run topic to each of its readers,
    the bench included (the wiring's consumers).  In one process one executor makes them one after
    another, so for the ``single`` mode all of them are in series."""
    from hdd_common.wiring import consumers, run_topics
    specs = _full_set_specs()
    readers = consumers(specs)
    out = []
    for t in run_topics("base", specs):
        out += [(t.name, t.msgtype)] * (len(readers.get(t.name, [])) + 1)
    return out


def floor_path(mode: str) -> list[tuple[str, str]]:
    """The ring of the ``single`` floor (every delivery), or the loop's messages (``processes``'s ring)."""
    return deliveries_per_sample() if mode == "single" else loop_path()


FLOOR_LAYOUT = {"single": "ring", "processes": "graph"}     # what each mode's floor_us_per_sample is


def measure_graph_floor(mode: str, samples: int) -> dict:
    """The floor in the run's layout (:mod:`hdd_bench.perf.floor`): the full set's blocks as no-op nodes,
    the window of the runs, the base period of the benchmark's runs."""
    from hdd_bench.perf import floor
    from hdd_common.lockstep import DEFAULT_WINDOW
    ts_ns = int(round(full_run_config(0.001).ts * 1e9))
    return floor.measure(mode, samples, _full_set_specs(), DEFAULT_WINDOW, ts_ns)


def full_run_config(duration_s: float):
    from hdd_bench.run import build_run
    return build_run("sine100", FULL_SET, bench={"duration_s": duration_s, "settle_s": 0.0},
                     layers=[("benchmark: the FxLMS adapts", {"fxlms_ff": {"mode": "adapt"}})])


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


# The direct mode's run and its two ceilings are short, and the machine's other load moves one
# such measurement a long way within seconds: the three are taken in turn, this many times, in one
# process, and each is the median of its own.
DIRECT_REPEATS = 5
# each graph mode's run and floor, measured in turn (graph_turns): five, since three turns of one
# invocation spread so far that their median moved with one turn (docs/performance.md)
GRAPH_TURNS = 5


def measure_simulation(duration_s: float, repeats: int = 1) -> dict:
    """The direct mode's fused loop alone (no bag): what the compiled cores cost per sample
    (the median of ``repeats`` runs, each on fresh cores)."""
    import statistics

    from hdd_bench.run import DIRECT_BLOCK, Cores, next_block
    cfg = full_run_config(duration_s)
    walls = []
    for _ in range(repeats):
        cores = Cores(cfg)
        next_block(cores, 10, "base", 0, cfg.samples)   # compiled before timing
        t0 = time.perf_counter()
        done = 10
        while done < cfg.samples:       # the direct run's blocks, as run_direct makes them, not recorded
            done += next_block(cores, min(DIRECT_BLOCK, cfg.samples - done), "base", done, cfg.samples, {})[1]
        walls.append(time.perf_counter() - t0)
    wall = statistics.median(walls)
    return {"samples": done - 10, "wall_s": wall, "rtf": (done - 10) * cfg.ts / wall,
            "us_per_sample": wall / (done - 10) * 1e6, "rtf_runs": [(done - 10) * cfg.ts / w for w in walls]}


def measure_mode(mode: str, duration_s: float, out: Path, repeats: int = 1) -> dict:
    """One run of the full node set.  The graph modes are timed from the first /clock to the last
    recorded sample (the bag's ``lockstep_wall_s``), after a short warm-up run that starts the
    nodes; the direct mode over the whole run, the median of ``repeats`` runs, each beside a run
    of its two ceilings (the fused loop alone, the disk), so all three see the same load.

    Dirty pages of earlier measurements are written out first (``os.sync``), so one mode's
    bag does not slow the next one's writes."""
    import shutil
    import statistics

    from hdd_bench.analysis import analyze_run
    from hdd_bench.bags import SYNCS, bag_megabytes, read_run_bag
    from hdd_bench.run import run_direct
    cfg = full_run_config(duration_s)
    path = out / mode
    if mode == "direct":
        run_direct(full_run_config(0.01), out / "warm-up")     # compiles the cores (cached on disk)
    os.sync()
    walls, ceilings = [], {"simulation_rtf_runs": [], "disk_mb_per_s_runs": [], "close_sync_s_runs": []}
    if mode == "direct":
        for i in range(repeats):
            if i:
                shutil.rmtree(path)         # the last run's bag is the one analysed below
            ceilings["simulation_rtf_runs"].append(measure_simulation(duration_s, 1)["rtf"])
            os.sync()
            t0, synced = time.perf_counter(), SYNCS["s"]
            res = run_direct(cfg, path)
            walls.append(time.perf_counter() - t0)
            ceilings["close_sync_s_runs"].append(SYNCS["s"] - synced)     # the bag's one fsync, at its close
            os.sync()                       # the bag's own writeback is not the probe's
            bag_mb = bag_megabytes(path)
            ceilings["disk_mb_per_s_runs"].append(measure_disk(out, bag_mb, 1))
        wall = statistics.median(walls)
    else:
        from hdd_bench.run.graph import GraphRunner
        with GraphRunner(mode, out / "logs") as graph:
            graph.run(full_run_config(0.005), out / "warm-up")     # starts the nodes, loads their compiled steps
            res = graph.run(cfg, path)
        # the lockstep's wall time and each process's CPU over it, as the floor's are measured
        status = read_run_bag(path, topics=set()).status
        wall, cpu = status["lockstep_wall_s"], status["lockstep_cpu_s"]
    run_rss = _peak_rss_mb()          # recording only; the analysis below adds the bag's signals
    if res.status != "ok":
        raise RuntimeError(f"{mode}: the benchmark run ended {res.status}")
    bag_bytes = bag_megabytes(path) * 1e6
    t1 = time.perf_counter()
    bag = read_run_bag(path)
    analyze_run(bag)
    analysis_s = time.perf_counter() - t1
    msgs = sum(s.size for s in bag.stamps_ns.values()) + bag.weights.shape[0]
    return {"mode": mode, "samples": res.samples, "sim_s": res.samples * cfg.ts, "wall_s": wall,
            "rtf": res.samples * cfg.ts / wall, "us_per_sample": wall / res.samples * 1e6,
            "peak_rss_mb": run_rss, "analysis_peak_rss_mb": _peak_rss_mb(), "bag_mb": bag_bytes / 1e6,
            "bag_write_mb_per_s": bag_bytes / 1e6 / wall, "bag_messages": msgs, "bag_write_msgs_per_s": msgs / wall,
            "analysis_msgs_per_s": msgs / analysis_s, "analysis_s": analysis_s,
            "bag_mb_per_sim_s": bag_bytes / 1e6 / (res.samples * cfg.ts),
            **({"cpu_s": cpu, "cpu_us_per_sample": sum(cpu.values()) / res.samples * 1e6} if mode != "direct" else {}),
            **(_direct_ceilings(cfg.ts, res.samples, walls, ceilings, bag_bytes / 1e6 / (res.samples * cfg.ts))
               if walls else {})}


def _direct_ceilings(ts: float, samples: int, walls: list[float], ceilings: dict, mb_per_sim_s: float) -> dict:
    """The direct row's ceilings from runs taken in turn with its own (``ceilings``: the fused
    loop's RTF and the disk's MB/s, per turn): each one's median, the lower of the two, and the
    ratio to it, also per turn to show the spread."""
    import statistics
    rtf = [samples * ts / w for w in walls]
    sim, disk = ceilings["simulation_rtf_runs"], ceilings["disk_mb_per_s_runs"]
    ceiling = min(statistics.median(disk) / mb_per_sim_s, statistics.median(sim))
    return {"rtf_runs": rtf, **ceilings,
            "simulation_rtf": statistics.median(sim), "simulation_us_per_sample": ts * 1e6 / statistics.median(sim),
            "disk_mb_per_s": statistics.median(disk), "disk_rtf": statistics.median(disk) / mb_per_sim_s,
            "ceiling_rtf": ceiling, "ratio_to_ceiling": statistics.median(rtf) / ceiling,
            "ratio_to_ceiling_runs": [r / min(d / mb_per_sim_s, c) for r, c, d in zip(rtf, sim, disk)],
            **({"close_sync_s": statistics.median(ceilings["close_sync_s_runs"])}
               if ceilings.get("close_sync_s_runs") else {})}


def write_bag(duration_s: float, path: Path) -> dict:
    """A direct run of the full node set to ``path`` (for :func:`measure_analysis`)."""
    from hdd_bench.bags import bag_megabytes
    from hdd_bench.run import run_direct
    res = run_direct(full_run_config(duration_s), Path(path))
    if res.status != "ok":
        raise RuntimeError(f"the analysis benchmark's bag ended {res.status}")
    return {"samples": res.samples, "bag_mb": bag_megabytes(path)}


def measure_analysis(path: Path) -> dict:
    """Read and analyse one bag as ``hdd-bench analyze`` does, in a process of its own (so the
    peak memory is the reading's and the analysis's, above the imports': ``import_rss_mb``)."""
    from hdd_bench.analysis import analyze_run
    from hdd_bench.bags import bag_megabytes, read_run_bag
    imports = _peak_rss_mb()
    t0 = time.perf_counter()
    bag = read_run_bag(path)
    analyze_run(bag)
    wall = time.perf_counter() - t0
    msgs = sum(s.size for s in bag.stamps_ns.values()) + bag.weights.shape[0]
    return {"sim_s": bag.status["samples"] * bag.ts, "bag_mb": bag_megabytes(path),
            "messages": msgs, "wall_s": wall, "msgs_per_s": msgs / wall, "peak_rss_mb": _peak_rss_mb(),
            "import_rss_mb": imports}


PLUGIN = "comp_ff"       # the example controller plugin (examples/compensated_ff)


def measure_plugin(mode: str, duration_s: float, python_step: bool) -> dict:
    """servo + the example plugin on sine100, every topic recorded: the speed a user's controller
    gets in ``mode``, with its compiled step or (``python_step``) as a Python step only."""
    import dataclasses

    from hdd_bench.bags import read_run_bag
    from hdd_bench.run import Bench
    from hdd_common.registry import registered
    spec = registered()[PLUGIN]
    if python_step:
        spec = dataclasses.replace(spec, kernel_step=None)
    with tempfile.TemporaryDirectory() as tmp, Bench(mode, Path(tmp), controllers={PLUGIN: spec}) as bench:
        # the design (a fit) and the compiler run before the clock starts
        bench.run_config(bench.configure("sine100", ["servo", PLUGIN], duration_s=0.005, run_id="warm-up",
                                         bench={"settle_s": 0.0}))
        cfg = bench.configure("sine100", ["servo", PLUGIN], duration_s=duration_s, bench={"settle_s": 0.0})
        os.sync()
        t0 = time.perf_counter()
        res = bench.run_config(cfg)
        wall = time.perf_counter() - t0
        if mode != "direct":
            wall = read_run_bag(res.bag, topics=set()).status["lockstep_wall_s"]
    if res.status != "ok":
        raise RuntimeError(f"plugin benchmark {mode}: {res.status}")
    # a node calls the core's step per message (the compiled function through Python)
    step = "node" if mode != "direct" else "Python" if python_step else "compiled"
    return {"mode": mode, "step": step,
            "samples": res.samples, "rtf": res.samples * cfg.ts / wall, "us_per_sample": wall / res.samples * 1e6}


def measure_compressed(compression: str, duration_s: float) -> dict:
    """A direct run of the full node set with ``bench.bag_compression = compression``: its speed,
    its bag per simulated second and the process's CPU per simulated second (the simulation, the
    recording and the compression together)."""
    from hdd_bench.bags import bag_megabytes
    from hdd_bench.run import run_direct
    cfg = full_run_config(duration_s)
    cfg.params["bench"]["bag_compression"] = compression
    with tempfile.TemporaryDirectory() as tmp:
        run_direct(full_run_config(0.01), Path(tmp) / "warm-up")     # the compiled cores, from the cache
        os.sync()
        cpu0, t0 = time.process_time(), time.perf_counter()
        res = run_direct(cfg, Path(tmp) / "bag")
        wall, cpu = time.perf_counter() - t0, time.process_time() - cpu0
        mb = bag_megabytes(Path(tmp) / "bag")
    if res.status != "ok":
        raise RuntimeError(f"compressed benchmark {compression}: {res.status}")
    sim_s = res.samples * cfg.ts
    return {"compression": compression, "sim_s": sim_s, "rtf": sim_s / wall, "bag_mb_per_sim_s": mb / sim_s,
            "cpu_ms_per_sim_s": cpu / sim_s * 1e3}


# ---- --live (issue 38, F1): the direct mode with and without a viewer on the live server ----

_LIVE_VIEWER = """
import json, sys
from websockets.sync.client import connect
frames = 0
with connect(sys.argv[1], subprotocols=["foxglove.websocket.v1"], max_size=None) as ws:
    try:
        for frame in ws:
            if isinstance(frame, str) and json.loads(frame).get("op") == "advertise":
                ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                    {"id": c["id"], "channelId": c["id"]} for c in json.loads(frame)["channels"]]}))
            elif not isinstance(frame, str):
                frames += 1
    except Exception:
        pass
print(frames)
"""


def measure_live(duration_s: float, pairs: int = 2) -> dict:
    """The direct mode's speed without and with ``--live`` (a :class:`hdd_bench.run.LiveServer` on
    a free loopback port, one viewer in another process subscribed to every channel and reading),
    in turn ``pairs`` times; the median of each, their ratio, and what was sent, received and
    dropped."""
    import statistics

    from hdd_bench.run import LiveServer, run_direct
    walls = {"off": [], "on": []}
    with tempfile.TemporaryDirectory() as tmp, LiveServer(port=0) as live:
        viewer = subprocess.Popen([sys.executable, "-c", _LIVE_VIEWER, live.url], stdout=subprocess.PIPE, text=True)
        with live._subscribed:
            live._subscribed.wait_for(lambda: live.subscriptions["/drive/pes"] > 0, 30)
        run_direct(full_run_config(0.01), Path(tmp) / "warm-up")
        for i in range(pairs):
            for key in ("off", "on"):
                cfg = full_run_config(duration_s)
                t0 = time.perf_counter()
                res = run_direct(cfg, Path(tmp) / f"{key}{i}", live=live if key == "on" else None)
                walls[key].append(time.perf_counter() - t0)
                if res.status != "ok":
                    raise RuntimeError(f"live benchmark: {res.status}")
        live.flush()
        sent, dropped = live.sent, live.dropped_blocks
        dropped_frames = sum(c.dropped for c in list(live._server.clients))
        live.close()           # the viewer's connection closes with it
        received = int((viewer.communicate(timeout=30)[0].strip() or "0"))
    off, on = statistics.median(walls["off"]), statistics.median(walls["on"])
    sim_s = res.samples * cfg.ts
    return {"sim_s": sim_s, "rate_hz": live.rate_hz, "rtf_off": sim_s / off, "rtf_on": sim_s / on,
            "slowdown": on / off, "messages_sent": sent, "frames_received": received,
            "frames_dropped": dropped_frames, "blocks_dropped": dropped}


# ---- the floor: a ring of forwarding nodes with no work in the callbacks ----

def _ring_node(i: int, path: list[tuple[str, str]], context=None):
    """Node ``i`` of the ring: on hop i's message it sends hop i+1's, a CDR made once (no work in
    the callback; raw subscriptions, as the bench's nodes have)."""
    from rclpy.node import Node
    from rclpy.serialization import serialize_message

    from hdd_common.ros_node import sample_qos
    node = Node(f"ring_{i}", context=context, start_parameter_services=False, enable_rosout=False)
    out_type = msgtype_class(path[(i + 1) % len(path)][1])
    pub = node.create_publisher(out_type, f"/floor/hop{(i + 1) % len(path)}", sample_qos(1))
    data = bytes(serialize_message(out_type()))
    node.create_subscription(msgtype_class(path[i][1]), f"/floor/hop{i}", lambda _m: pub.publish(data), sample_qos(1),
                             raw=True)
    return node


def ring_node_main(i: int, mode: str) -> int:
    """A ring node in its own process (``processes`` floor)."""
    import rclpy

    from hdd_common.ros_node import localhost_env, make_executor, spin_until_shutdown
    localhost_env()
    rclpy.init()
    node = _ring_node(i, floor_path(mode))
    ex = make_executor()
    ex.add_node(node)
    try:
        spin_until_shutdown(ex)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def measure_floor(mode: str, samples: int) -> dict:
    """The middleware floor of ``mode``: a ring of :func:`floor_path` messages closed once per
    sample.  The bench is hop 0 (it takes the last message and sends the first); ring nodes 1 ..
    N-1 forward, all in this process and executor (``single``) or one process each (``processes``)."""
    import rclpy
    from rclpy.node import Node
    from rclpy.serialization import serialize_message
    from rclpy.task import Future

    from hdd_bench.run.graph import (
        claim_domain,
        die_with_parent,  # the launcher's own: children end with their parent
        release_domain,
    )
    from hdd_common.ros_node import close_context, localhost_env, make_executor, sample_qos, spin_for
    localhost_env()
    path = floor_path(mode)
    hops = len(path)
    domain = claim_domain()
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    procs, ring = [], []
    try:
        if mode == "processes":
            env = {**os.environ, "ROS_DOMAIN_ID": str(domain)}
            procs = [subprocess.Popen(child_command("ring-node", i, mode), env=env, preexec_fn=die_with_parent)
                     for i in range(1, hops)]
        else:
            ring = [_ring_node(i, path, ctx) for i in range(1, hops)]
        bench = Node("ring_bench", context=ctx, start_parameter_services=False, enable_rosout=False)
        out_type = msgtype_class(path[1][1])
        pub = bench.create_publisher(out_type, "/floor/hop1", sample_qos(1))
        data = bytes(serialize_message(out_type()))
        done = Future()                # the last sample closed; a future, so the executor's spin ends at it
        state = {"k": 0}

        def closed(_data):
            state["k"] += 1
            if state["k"] >= samples:
                done.set_result(state["k"])
            else:
                pub.publish(data)
        bench.create_subscription(msgtype_class(path[0][1]), "/floor/hop0", closed, sample_qos(1), raw=True)
        ex = make_executor(ctx)
        for n in ring + [bench]:
            ex.add_node(n)
        start = {}

        def kick_off():
            connected = bench.count_subscribers("/floor/hop1") >= 1 and bench.count_publishers("/floor/hop0") >= 1
            if connected and "t0" not in start:
                start.setdefault("seen", time.monotonic())
                if time.monotonic() - start["seen"] > 0.5:      # every hop matched, not only the ends
                    start["t0"] = time.perf_counter()
                    pub.publish(data)
        bench.create_timer(0.1, kick_off)
        deadline = time.monotonic() + 600
        while not done.done():
            if time.monotonic() > deadline or ("t0" not in start and time.monotonic() > deadline - 540):
                raise RuntimeError("the floor ring did not connect or stalled")
            spin_for(ex, 0.05, until=done)
        wall = time.perf_counter() - start["t0"]
    finally:
        from hdd_bench.perf.floor import stop_processes
        stop_processes(procs)
        close_context(ctx, ring + ([bench] if "bench" in locals() else []))
        release_domain(domain)
    return {"mode": mode, "layout": "ring", "samples": samples, "messages_per_sample": hops,
            "path": [t for t, _ in path], "wall_s": wall, "us_per_sample": wall / samples * 1e6}


POPULATION = """campaign: benchmark_population
defaults: {{drive: rigid_once, bench: {{duration_s: {duration}, settle_s: 0.05, seed: 1, bag_compression: {compression}}}}}
population:
  drives: {drives}
  seed: 1
  vary:
    drive_plant.actuator.l_gy: {{normal: [0.096e-3, 0.05e-3]}}
    drive_plant.actuator.k_h: {{relative: 0.1}}
  profiles: [random]
  controllers: [fb, iir, fxlms]
"""


# of a population task (population.tasks.run_task; a planned run's build, design and stability checks first)
PHASES = ("build", "design", "stability", "config", "simulate", "write", "summarize", "other")
# drives of the benchmark's population, 4 runs each (192 runs of 1 s): enough that a stall of the
# disk or a worker's idle start and end moves a measurement by a few per cent, where a third of
# them left it moved by much more (docs/performance.md)
POPULATION_DRIVES = 48
# the compressed population: its bench.bag_compression, and its pairs after the five uncompressed ones
COMPRESSED_POPULATION = "lz4"
COMPRESSED_POPULATION_PAIRS = 3


# the population at scale: no bags (keep_bags: none, the metrics computed as the runs run), the
# sets of config/campaigns/population_10k.yaml, its drives' spreads; drives per measurement
BAGLESS_POPULATION = """campaign: benchmark_population_bagless
defaults: {{drive: rigid_once, bench: {{duration_s: {duration}, settle_s: 0.2, seed: 1}}}}
population:
  drives: {drives}
  seed: 1
  vary:
    drive_plant.actuator.l_gy: {{normal: [0.096e-3, 0.05e-3]}}
    drive_plant.actuator.k_h: {{relative: 0.1}}
    drive_plant.actuator.k_s: {{relative: 0.1}}
  profiles: [random]
  controllers: [fb, dobrobust]
  keep_bags: none
"""
BAGLESS_DRIVES = 1500
BAGLESS_PAIRS = 3
# the loop alone's runs of each set (measure_loop_alone): ten 1 s runs a set, 40 ms of loop, where
# three (12 ms) moved the reference by 15 % between measurements
LOOP_REPEATS = 10


def measure_loop_alone(cfgs: list, repeats: int = 3, observed: frozenset[str] | None = None) -> dict:
    """The fused loop alone (no bag, no metrics) of each run configuration in ``cfgs``, each run
    ``repeats`` times on fresh cores, compiled before timing: simulated seconds per wall second
    over all of them (``sim_s_per_s``).  ``observed``: the signals the runs it stands for read
    (:class:`hdd_bench.run.Cores`; None, every one), so that it does the work they do, no more."""
    from hdd_bench.run import DIRECT_BLOCK, Cores, next_block
    sim, wall = 0.0, 0.0
    for cfg in cfgs:
        target = cfg.params["shaker"]["profile.target"]
        for _ in range(repeats):
            cores = Cores(cfg, observed)
            next_block(cores, 10, target, 0, cfg.samples)
            t0 = time.perf_counter()
            done = 10
            while done < cfg.samples:
                done += next_block(cores, min(DIRECT_BLOCK, cfg.samples - done), target, done, cfg.samples, {})[1]
            wall += time.perf_counter() - t0
            sim += (done - 10) * cfg.ts
    return {"sim_s": sim, "wall_s": wall, "sim_s_per_s": sim / wall}


def measure_bagless_population(workers: int, drives: int = BAGLESS_DRIVES, duration_s: float = 1.0) -> dict:
    """Runs per minute of a population that writes no bags (fb and dobrobust on random), on
    ``workers`` local workers, run as :func:`hdd_bench.campaigns.run_population` runs it: planned
    in the main process (``plan_s``), each run built where it runs (its designs and stability
    checks included), beside the fused loop alone of its runs measured in the same process just
    before and just after (:func:`measure_loop_alone`, their mean): ``per_worker_of_loop`` is each
    worker's simulated seconds per second over the loop's.  The host's speed drifts by up to 2x
    within seconds, so that ratio compares moments; each worker's ``loop_share`` (in
    ``loop_share_per_worker``) is the same ratio measured in the same moments: the share of its
    wall time spent in the fused loop (``loop_s`` of each run), the loop's speed there
    (``loop_in_runs_sim_s_per_s``) beside the loop alone's.

    The throughput is from the first run submitted to the last result, the workers' builds within
    it; apart, their share (``build_ms_per_run``: ``design_ms_per_run``, the observer's design,
    ``stability_ms_per_run``, the checks), the designs reused (``designs_reused`` of
    ``designs_asked``: drives that share a design's inputs), what the runs took besides
    (``run_ms_per_run``), the main process's CPU meanwhile (``main_cpu_s``: with 2 workers, Dask's
    scheduler and client), the cluster's start and the workers' warm-up.  What limits it: each
    worker's CPU time over the wall time (``cpu_per_wall_per_worker``), against what the runs
    wrote (``written_mb``, ``written_kb_per_sim_s``) and the disk's traffic meanwhile
    (:func:`hdd_bench.perf.probes.disk_traffic`: ``disk_busy_fraction`` among them)."""
    from hdd_bench.analysis import METRIC_SIGNALS
    from hdd_bench.campaigns import execute, summarize_population
    from hdd_bench.plans import plan_population
    with tempfile.TemporaryDirectory() as tmp:
        f = Path(tmp) / "population.yaml"
        f.write_text(BAGLESS_POPULATION.format(drives=drives, duration=duration_s))
        t0 = time.perf_counter()
        pop = plan_population(f)
        plan_s = time.perf_counter() - t0
        # a run of each set, built here (on a plan of their own: the population's design cache in
        # this process stays empty): the loop alone's runs and the workers' warm-up
        import dataclasses
        apart = dataclasses.replace(pop.plan, token="benchmark: the loop alone's runs")
        one_per_set = [dataclasses.replace(r, plan=apart).build() for r in {r.controller_set: r for r in pop.runs}.values()]
        loop = measure_loop_alone(one_per_set, repeats=LOOP_REPEATS, observed=METRIC_SIGNALS)
        cluster, client, startup = None, None, 0.0
        try:
            if workers > 1:
                from dask.distributed import Client

                from hdd_bench.campaigns import local_cluster
                t0 = time.perf_counter()
                cluster = local_cluster(workers)
                client = Client(cluster)
                startup = time.perf_counter() - t0
                client.gather([client.submit(warm_worker, one_per_set, workers=[w], pure=False)
                               for w in client.scheduler_info()["workers"]])
            else:
                warm_worker(one_per_set)
            steal0, disk0 = cpu_steal(), disk_counters(Path(tmp))
            cpu0 = time.process_time()
            last = [0.0]         # when the last result came (execute's own clean-up after it is not the runs')
            t0 = time.perf_counter()
            results = execute(pop.runs, Path(tmp) / "out", "direct", workers, client=client,
                              summary_threshold_m=pop.spec.threshold_m, bags=set(),
                              progress=lambda _result: last.__setitem__(0, time.perf_counter()))
            wall = (last[0] or time.perf_counter()) - t0       # no result at all: the whole call
            main_cpu = time.process_time() - cpu0
            steal, disk = steal_fraction(steal0, cpu_steal()), disk_traffic(disk0, disk_counters(Path(tmp)), wall)
        finally:
            if client is not None:
                client.close()
            if cluster is not None:
                cluster.close()
        # the loop alone again, the workers gone: the host's speed drifts over seconds, and the
        # reference is the mean of before and after (each worker's loop_share needs neither)
        after = measure_loop_alone(one_per_set, repeats=LOOP_REPEATS, observed=METRIC_SIGNALS)
        loop = {"sim_s": loop["sim_s"] + after["sim_s"], "wall_s": loop["wall_s"] + after["wall_s"],
                "sim_s_per_s": (loop["sim_s"] + after["sim_s"]) / (loop["wall_s"] + after["wall_s"]),
                "before_sim_s_per_s": loop["sim_s_per_s"], "after_sim_s_per_s": after["sim_s_per_s"]}
        written_mb = folder_megabytes(Path(tmp) / "out")        # the runs' records, before the summary's files
        t0 = time.perf_counter()
        summarize_population(Path(tmp) / "out", pop.header, pop.spec, results)
        summary_s = time.perf_counter() - t0
    per_worker = len(results) * duration_s / wall / workers
    n = len(results)
    in_loop = sum(r.get("loop_s") or 0.0 for r in results)
    breakdown = worker_breakdown(results, wall)

    def ms(phases) -> float:
        return 1e3 * sum(r.get("timings", {}).get(k, 0.0) for r in results for k in phases) / n
    observers = [r["designs"]["observer"] for r in results if (r.get("designs") or {}).get("observer") is not None]
    impulses = [r["designs"]["impulses"] for r in results if r.get("designs")]
    return {"workers": workers, "runs": n, "failed": sum(r["status"] != "ok" for r in results),
            "sim_s_per_run": duration_s, "wall_s": wall, "runs_per_min": 60 * n / wall,
            "sim_s_per_s_per_worker": per_worker, "loop_alone": loop, "per_worker_of_loop": per_worker / loop["sim_s_per_s"],
            "plan_s": plan_s, "build_ms_per_run": ms(("build", "design", "stability")),
            "design_ms_per_run": ms(("design",)), "stability_ms_per_run": ms(("stability",)),
            "run_ms_per_run": ms(("config", "simulate", "write", "summarize", "other")),
            # the per-drive designs the runs asked for, and those reused (made before from the same inputs)
            "designs_asked": len(observers) + sum(a for a, _ in impulses),
            "designs_reused": sum(observers) + sum(u for _, u in impulses),
            "cluster_start_s": startup, "main_cpu_s": main_cpu,
            "summary_s": summary_s, "steal_fraction": steal, "loadavg": load_average(),
            # the fused loop within the runs: its speed there, and each worker's share of the wall
            # time in it (its throughput over the loop's speed, measured in the same moments)
            "loop_in_runs_sim_s_per_s": sum(r.get("samples", 0) for r in results) * one_per_set[0].ts / in_loop
            if in_loop else None,
            "loop_share_per_worker": [w["loop_share"] for w in breakdown],
            # what limits the population: each worker's CPU time over the wall time (1: a core all
            # along), against what the runs wrote and the disk's share of the wall time busy
            "cpu_per_wall_per_worker": [w["cpu_s"] / wall if wall > 0 else None for w in breakdown],
            "written_mb": written_mb, "written_kb_per_sim_s": 1e3 * written_mb / (n * duration_s) if n else None,
            **disk, "per_worker": breakdown}


def load_average() -> list[float] | None:
    """The machine's load average over 1, 5 and 15 minutes (``/proc/loadavg``), None where there is none."""
    try:
        return [float(v) for v in Path("/proc/loadavg").read_text().split()[:3]]
    except (OSError, ValueError):
        return None


# the fused loop alone of the bagless population's observer runs, 1 s each, over and over in a
# process of its own: what two of them at once get on this machine against one
# (measure_parallel_cpu), the most two workers can get past one whatever the code around the loop
LOOP_PAIR = """import time
from hdd_bench.analysis import METRIC_SIGNALS
from hdd_bench.run import DIRECT_BLOCK, Cores, build_run, next_block
cfg = build_run("random", "dobrobust", bench={"duration_s": 1.0, "settle_s": 0.2})
target = cfg.params["shaker"]["profile.target"]
cores = Cores(cfg, METRIC_SIGNALS)
next_block(cores, 10, target, 0, cfg.samples)
t = time.perf_counter()
for _ in range(%d):
    cores, done = Cores(cfg, METRIC_SIGNALS), 0
    while done < cfg.samples:
        done += next_block(cores, min(DIRECT_BLOCK, cfg.samples - done), target, done, cfg.samples, {})[1]
print(time.perf_counter() - t)
"""
LOOP_PAIR_RUNS = 1000


def measure_bagless_scaling(pairs: int = BAGLESS_PAIRS) -> dict:
    """:func:`measure_bagless_population` on 1 and 2 workers, ``pairs`` pairs back to back in
    alternating order, each in a fresh process (``pairs``: [1 worker, 2 workers] each); the
    speed-up is the median pair's.  After each pair, what this machine gives two fused loops at
    once against one (``machine_pairs``: :data:`LOOP_PAIR` in :func:`measure_parallel_cpu`): where
    it is below 2, something else has a core, and two workers can go no further past one."""
    import statistics
    done, machine = [], []
    for i in range(pairs):
        order = (1, 2) if i % 2 == 0 else (2, 1)
        pair = {w: run_child("bagless", "direct", w) for w in order}
        done.append([pair[1], pair[2]])
        machine.append(measure_parallel_cpu(code=LOOP_PAIR % LOOP_PAIR_RUNS))
    ratios = [two["runs_per_min"] / one["runs_per_min"] for one, two in done]
    out = {"pairs": done, "speedup_pairs": ratios, "speedup": statistics.median(ratios),
           "machine_pairs": [m["speedup"] for m in machine], "machine": machine,
           "per_worker_of_loop": {str(w): [p[w - 1]["per_worker_of_loop"] for p in done] for w in (1, 2)},
           "loop_share_per_worker": {str(w): [p[w - 1]["loop_share_per_worker"] for p in done] for w in (1, 2)}}
    return {**out, "targets": bagless_targets(out)}


# what a population that keeps no bags should reach on two cores, so that the cores, not the disk,
# are its limit: each worker at least half the fused loop's simulated seconds per second (the loop
# alone's, measured in the same invocation), and two workers at least 1.8 times one
TARGET_PER_WORKER_OF_LOOP = 0.5
TARGET_SPEEDUP = 1.8


def bagless_targets(b: dict) -> dict:
    """Where :func:`measure_bagless_scaling`'s figures ``b`` stand against the targets: for 1 and
    2 workers, in how many of the pairs a worker's simulated seconds per second (the population's
    over its workers) reached :data:`TARGET_PER_WORKER_OF_LOOP` of the loop alone's
    (``per_worker_met``, of ``pairs``), and whether the median speed-up reached
    :data:`TARGET_SPEEDUP` (``speedup_met``)."""
    met = {w: sum(v >= TARGET_PER_WORKER_OF_LOOP for v in b["per_worker_of_loop"][w]) for w in ("1", "2")}
    return {"per_worker_of_loop": TARGET_PER_WORKER_OF_LOOP, "speedup": TARGET_SPEEDUP, "pairs": len(b["speedup_pairs"]),
            "per_worker_met": met, "speedup_met": b["speedup"] >= TARGET_SPEEDUP}


def _print_bagless_targets(b: dict) -> None:
    """The line of :func:`_print_bagless` that sets its figures against :func:`bagless_targets`."""
    def span(v):
        return f"{min(v):.2f}-{max(v):.2f}" if len(v) > 1 else f"{v[0]:.2f}"
    t, pw = b["targets"], b["per_worker_of_loop"]
    print(f"  population, no bags, against its targets (each worker >= {t['per_worker_of_loop']:g} of the loop alone, "
          f"2 workers >= {t['speedup']:g}x of 1): each worker {span(pw['1'])} with 1 worker (met in "
          f"{t['per_worker_met']['1']} of {t['pairs']} pairs), {span(pw['2'])} with 2 (met in "
          f"{t['per_worker_met']['2']} of {t['pairs']}); 2 / 1 = {b['speedup']:.2f}x, the median: "
          f"{'met' if t['speedup_met'] else 'not met'}")


def _print_bagless(b: dict) -> None:
    """The bagless population's lines of :func:`print_table`."""
    for p in b["pairs"]:          # [1 worker, 2 workers]
        load = p[0].get("loadavg")
        print("  population, no bags: " + "; ".join(
            f"{r['workers']} worker(s) {r['runs_per_min']:.0f} runs/min, {r['sim_s_per_s_per_worker']:.0f} "
            f"simulated s/s each = {r['per_worker_of_loop']:.2f} of the loop alone "
            f"({r['loop_alone']['sim_s_per_s']:.0f} s/s)" for r in p)
            + f"; 2 / 1 = {p[1]['runs_per_min'] / p[0]['runs_per_min']:.2f}x"
            + (f" (load average {load[0]:.2f})" if load else ""))
    one = b["pairs"][0][0]
    print(f"  population, no bags: 2 workers / 1 = {b['speedup']:.2f}x (median of "
          f"{', '.join(f'{v:.2f}' for v in b['speedup_pairs'])}); {one['runs']} runs of {one['sim_s_per_run']:g} s, "
          f"planned in the main process in {one['plan_s']:.1f} s, each built where it runs")
    for p in b["pairs"]:
        print("  population, no bags, each worker's wall time in the fused loop (its throughput over the loop's "
              "in the same moments): " + "; ".join(
                  f"{r['workers']} worker(s) {', '.join(f'{v:.2f}' for v in r['loop_share_per_worker'])} "
                  f"(the loop at {r['loop_in_runs_sim_s_per_s']:.0f} s/s in the runs, {r['loop_alone']['before_sim_s_per_s']:.0f}"
                  f" and {r['loop_alone']['after_sim_s_per_s']:.0f} s/s alone before and after)" for r in p))
    if b.get("targets"):
        _print_bagless_targets(b)
    if b.get("machine_pairs"):
        print("  population, no bags: this machine gave two fused loops at once "
              f"{', '.join(f'{v:.2f}' for v in b['machine_pairs'])}x of one, after each pair (2: two free cores)")
    for p in b["pairs"]:
        if all("cpu_per_wall_per_worker" in r for r in p):     # a result saved before these figures has none
            _print_bagless_limit(p)
    for p in b["pairs"]:
        print("  population, no bags, a run's time a worker: " + "; ".join(
            f"{r['workers']} worker(s): build {r['build_ms_per_run']:.2f} ms (designs {r['design_ms_per_run']:.2f}, "
            f"stability checks {r['stability_ms_per_run']:.2f}), the run {r['run_ms_per_run']:.2f} ms; "
            f"{r['designs_reused']} of {r['designs_asked']} per-drive designs reused; main process CPU "
            f"{r['main_cpu_s']:.1f} s of {r['wall_s']:.1f}" for r in p))


def _print_bagless_limit(pair: list[dict]) -> None:
    """The line of :func:`_print_bagless` that says what limits one pair's populations: the
    cores (each worker's CPU time over the wall time) or the disk (what the runs wrote, and the
    share of the wall time the device was busy, every process's I/O included)."""
    def one(r):
        cpu = ", ".join(f"{v:.2f}" for v in r["cpu_per_wall_per_worker"] if v is not None)
        busy = r.get("disk_busy_fraction")
        return (f"{r['workers']} worker(s) on a core {cpu} of the wall time, {r['written_mb']:.2f} MB written "
                f"({r['written_kb_per_sim_s']:.1f} kB per simulated second)"
                + (f", the disk busy {busy:.3f} of it" if busy is not None else ""))
    print("  population, no bags, its limit: " + "; ".join(one(r) for r in pair))


def warm_worker(cfgs: list) -> dict:
    """In a population worker: import what a run needs and load the compiled cores of each run
    configuration in ``cfgs`` (one per controller set) from numba's cache, so the first run on
    the worker costs what the others do; returns the worker's pid and the wall time it took [s].

    The population task's module is among them: a worker's first task would otherwise pay for its
    imports inside the measurement, with 2 workers only (1 runs in the main process, which has
    them).  They were 0.45-0.66 s while they brought the report modules, 0.04-0.05 s since."""
    t0 = time.perf_counter()
    from hdd_bench.analysis import metrics as analysis  # noqa: F401 - the task's module, the recording's and the summary's
    from hdd_bench.bags import RunBagWriter, read_run_bag  # noqa: F401 - the bag writer's and reader's modules
    from hdd_bench.campaigns.population import store_tasks  # noqa: F401 - the task's
    from hdd_bench.run import Cores, simulate_block
    for cfg in cfgs:
        try:
            cores = Cores(cfg)
        except ValueError:
            continue          # a frozen FxLMS needs its training run's weights; it shares the training set's steps
        simulate_block(cores, cores.shaker.block(10), cfg.params["shaker"]["profile.target"], {}, 0, cfg.samples)
    return {"pid": os.getpid(), "s": time.perf_counter() - t0}


def worker_breakdown(results: list[dict], wall_s: float, started: dict | None = None) -> list[dict]:
    """Where each worker's time went while the runs ran (``wall_s``, first submit to last result):
    per worker process, its tasks' phases (population.tasks.run_task's ``timings``), their CPU time, and
    what is left (``idle_s``: waiting for a task, or for its result to be taken); ``started`` gives
    each worker's warm-up by pid (``process_start_s``: its imports and compiled cores, before)."""
    out: dict[int, dict] = {}
    for r in results:
        w = out.setdefault(r.get("pid"), {"pid": r.get("pid"), "worker": r.get("worker"), "tasks": 0, "busy_s": 0.0,
                                          "cpu_s": 0.0, **{f"{k}_s": 0.0 for k in PHASES + ("run",)}})
        w["tasks"] += 1
        w["busy_s"] += r.get("wall_s", 0.0)
        w["loop_s"] = w.get("loop_s", 0.0) + (r.get("loop_s") or 0.0)
        w["cpu_s"] += r.get("cpu_s", 0.0)
        for k, v in r.get("timings", {}).items():
            w[f"{k}_s"] = w.get(f"{k}_s", 0.0) + v
    rows = []
    for pid, w in sorted(out.items(), key=lambda kv: str(kv[0])):
        w["idle_s"] = wall_s - w["busy_s"]
        # the share of the wall time the worker spent in the fused loop itself: its throughput over
        # the loop's speed, both measured in the same moments (the host's speed comes and goes)
        w["loop_share"] = w["loop_s"] / wall_s if wall_s > 0 else None
        # the share of its busy time the worker had a core for (the rest, another process had it)
        w["cpu_per_busy"] = w["cpu_s"] / w["busy_s"] if w["busy_s"] > 0 else None
        w["process_start_s"] = (started or {}).get(pid)
        for k in ("run", "build", "design", "stability"):
            if not w[f"{k}_s"]:
                del w[f"{k}_s"]   # direct runs have simulate and write instead; runs built here, no build
        rows.append(w)
    return rows


def measure_population(workers: int, drives: int = POPULATION_DRIVES, duration_s: float = 1.0,
                       compression: str = "none") -> dict:
    """Runs per minute of a small population (each drive: a training run, fb, iir, frozen fxlms),
    each run summarized by the worker that ran it, and where the time goes; its bags written with
    ``bench.bag_compression = compression``.

    Apart from the throughput, each timed on its own: the design of every run in the main
    process (``design_s``: the nominal designs, each drive's FxLMS pilot, the stability checks),
    the Dask ``LocalCluster``'s start and the client's connection (``cluster_start_s``, with more
    than one worker) and each
    worker's warm-up (``worker_start_s``: imports and the compiled cores' cache); these are paid
    once per population, however large.  The throughput (``runs_per_min``) is from the first run
    submitted to the last result; the summary in the main process after it (``summary_s``) reads
    no bag the workers read already.  ``end_to_end_runs_per_min`` counts design, runs and summary."""
    from hdd_bench.bags import bag_megabytes
    from hdd_bench.campaigns import execute, summarize_population
    from hdd_bench.plans import load_population
    with tempfile.TemporaryDirectory() as tmp:
        f = Path(tmp) / "population.yaml"
        f.write_text(POPULATION.format(drives=drives, duration=duration_s, compression=compression))
        t0 = time.perf_counter()
        pop = load_population(f)
        design = time.perf_counter() - t0
        one_per_set = list({cfg.controller_set: cfg for cfg in pop.runs}.values())
        cluster, client, startup = None, None, 0.0
        try:
            if workers > 1:
                from dask.distributed import Client

                from hdd_bench.campaigns import local_cluster
                t0 = time.perf_counter()
                cluster = local_cluster(workers)
                client = Client(cluster)          # connected once, as execute() would
                startup = time.perf_counter() - t0
            t0 = time.perf_counter()
            if client is not None:
                # on each worker's task thread, where its runs will run (client.run would use its event loop)
                warm = client.gather([client.submit(warm_worker, one_per_set, workers=[w], pure=False)
                                      for w in client.scheduler_info()["workers"]])
            else:
                warm = [warm_worker(one_per_set)]
            warm_s = time.perf_counter() - t0
            os.sync()
            cpu0 = time.process_time()
            steal0, disk0 = cpu_steal(), disk_counters(Path(tmp))
            t0 = time.perf_counter()
            results = execute(pop.runs, Path(tmp) / "out", "direct", workers, client=client,
                              summary_threshold_m=pop.spec.threshold_m)
            wall = time.perf_counter() - t0
            steal, disk = steal_fraction(steal0, cpu_steal()), disk_traffic(disk0, disk_counters(Path(tmp)), wall)
            main_cpu = time.process_time() - cpu0
        finally:
            if client is not None:
                client.close()
            if cluster is not None:
                cluster.close()
        bags_mb = sum(bag_megabytes(d) for d in (Path(tmp) / "out").iterdir() if d.is_dir())
        t0 = time.perf_counter()
        summary, _ = summarize_population(Path(tmp) / "out", pop.header, pop.spec, results)
        summary_s = time.perf_counter() - t0
    failed = sum(r["status"] != "ok" for r in results)
    per_worker = worker_breakdown(results, wall, {w["pid"]: w["s"] for w in warm})
    return {"workers": workers, "runs": len(results), "failed": failed, "sim_s_per_run": duration_s,
            "bag_compression": compression,
            "wall_s": wall, "runs_per_min": 60 * len(results) / wall, "cluster_start_s": startup,
            "design_s": design, "worker_start_s": warm_s, "summary_s": summary_s,
            "summarized_runs": len(summary["runs"]), "bags_mb": bags_mb, "bags_mb_per_s": bags_mb / wall,
            "end_to_end_runs_per_min": 60 * len(results) / (design + wall + summary_s),
            # the main process's CPU meanwhile: the runs themselves with one worker, else Dask's scheduler
            # and client (a LocalCluster's scheduler runs in this process)
            "main_cpu_s": main_cpu,
            # the machine's CPU time the hypervisor took meanwhile (a worker waiting for a core it has not got)
            "steal_fraction": steal,
            # the disk meanwhile: the bags written, the journal
            **disk,
            "per_worker": per_worker}


def population_ceiling(one: dict, machine_speedup: float, disk_mb_per_s: float, cpus: int,
                       memory_speedup: float | None = None) -> dict:
    """How far two workers can go past the 1-worker population ``one`` on this machine, by what
    would stop them first: the machine's two-process figure (``machine``), the cores, since one
    worker already keeps ``one``'s CPU time over its wall time busy (its recorder writes beside
    its simulation: ``cores`` = cpus / that), and the disk, which takes ``disk_mb_per_s`` of bag
    against the 1-worker population's own rate (``disk``); ``ceiling`` is the lowest, ``limit``
    its name.

    ``memory``, the same figure for two processes that only stream memory
    (:func:`measure_parallel_memory`), is given beside them and is not a ceiling: two processes
    running the population's runs on the disk took the CPU per run that one took alone, and
    pairs went past the copies' figure (docs/performance.md)."""
    with_one = {"machine": machine_speedup}
    if one.get("main_cpu_s") and one.get("wall_s"):
        # with one worker the runs run in the main process, so its CPU time is all of theirs
        with_one["cores"] = cpus / (one["main_cpu_s"] / one["wall_s"])
    if one.get("bags_mb") and one.get("wall_s") and disk_mb_per_s:
        with_one["disk"] = disk_mb_per_s / (one["bags_mb"] / one["wall_s"])
    limit = min(with_one, key=with_one.get)
    return {**with_one, **({"memory": memory_speedup} if memory_speedup else {}),
            "ceiling": with_one[limit], "limit": limit}


def measure_population_scaling(repeats: int = 5, compression: str = "none") -> tuple[list[dict], dict]:
    """The population (its bags written with ``bench.bag_compression = compression``) on 1 and on
    2 workers, ``repeats`` pairs, each in a fresh process; returns each worker count's fastest
    measurement (its row: where each worker's time went) and the speed-up of 2 workers over 1.

    The machine's speed drifts within minutes, so the two of a pair run back to back, in
    alternating order (1 then 2 workers, then 2 then 1: a steady drift falls on both sides),
    and the speed-up is the median of the pairs' ratios, as each graph mode's ratio is the
    median of its turns: runs per minute (the runs, warm workers) and end to end (design, runs
    and summary).  ``best_of_runs_per_min`` is the ratio of the two fastest measurements, paired
    or not (the figure given before the pairs)."""
    import statistics
    trials = {1: [], 2: []}
    pairs, machine, memory, disk, as_bags = [], [], [], [], []
    for i in range(repeats):
        order = (1, 2) if i % 2 == 0 else (2, 1)
        pair = {w: run_child("population", "direct", w, *(("--bag-compression", compression) if compression != "none" else ()))
                for w in order}
        for w in order:
            trials[w].append(pair[w])
        pairs.append(pair)
        machine.append(measure_parallel_cpu())
        memory.append(measure_parallel_memory())
        # the disk the bags went to, by one writer and by two at once, synced (the most it took);
        # and as the two workers write their bags: the population's volume, not synced, which a
        # host's write cache may take faster than it drains
        with tempfile.TemporaryDirectory() as tmp:
            os.sync()
            disk.append(max(measure_disk(Path(tmp), 400.0), measure_disk_writers(Path(tmp), 200.0, 2)))
            as_bags.append(measure_disk_writers(Path(tmp), pair[1]["bags_mb"] / 2, 2, synced=False))
            os.sync()
    best = {w: max(t, key=lambda r: r["runs_per_min"]) for w, t in trials.items()}
    for w, t in trials.items():
        best[w]["repeats_runs_per_min"] = [r["runs_per_min"] for r in t]
    ratios = [p[2]["runs_per_min"] / p[1]["runs_per_min"] for p in pairs]
    speedup = {"workers": [1, 2], "bag_compression": compression,
               "runs_per_min": statistics.median(ratios), "runs_per_min_pairs": ratios,
               "end_to_end_runs_per_min": statistics.median(
                   p[2]["end_to_end_runs_per_min"] / p[1]["end_to_end_runs_per_min"] for p in pairs),
               "best_of_runs_per_min": best[2]["runs_per_min"] / best[1]["runs_per_min"]}
    # the machine's own ceiling, taken in turn with the pairs: two CPU-bound processes against one
    ceiling = max(m["speedup"] for m in machine)
    # and each pair over the machine's figure taken right after it: the machine's two-process
    # speed-up itself moves between pairs of one invocation (docs/performance.md)
    by_pair = [r / m["speedup"] for r, m in zip(ratios, machine)]
    speedup.update({"machine_speedup": ceiling, "machine_speedup_runs": [m["speedup"] for m in machine],
                    "machine_steal_fraction": [m["steal_fraction"] for m in machine],
                    "ratio_to_machine": speedup["runs_per_min"] / ceiling,
                    "ratio_to_machine_pairs": by_pair, "ratio_to_machine_by_pair": statistics.median(by_pair)})
    # each pair against the lowest of its ceilings: the machine's figure, the cores the 1-worker
    # run left, the disk over the 1-worker run's own writing (all measured with that pair)
    ceilings = [population_ceiling(p[1], m["speedup"], max(d, b), os.cpu_count() or 1, mem["speedup"])
                for p, m, mem, d, b in zip(pairs, machine, memory, disk, as_bags)]
    to_ceiling = [r / c["ceiling"] for r, c in zip(ratios, ceilings)]
    speedup.update({"memory_speedup_runs": [m["speedup"] for m in memory],
                    "disk_mb_per_s_runs": disk, "disk_as_bags_mb_per_s_runs": as_bags, "ceiling_pairs": ceilings,
                    "ratio_to_ceiling_pairs": to_ceiling, "ratio_to_ceiling": statistics.median(to_ceiling)})
    return [best[1], best[2]], speedup


def graph_turns(mode: str, graph_s: float, floor_samples: int, turns: int = GRAPH_TURNS) -> tuple[dict, dict]:
    """``mode``'s row and its floor, measured in turn ``turns`` times (each in a fresh process, the
    floor just before its run, so both see the same load): the row and floor of the turn whose
    ratio is the median, with every turn's figures beside them (``*_runs``)."""
    pairs = []
    for _ in range(turns):
        floor = run_child("floor", mode, floor_samples)
        pairs.append((run_child("mode", mode, graph_s), floor))
    ratios = [r["us_per_sample"] / f["us_per_sample"] for r, f in pairs]
    row, floor = pairs[sorted(range(turns), key=ratios.__getitem__)[turns // 2]]
    row.update({"floor_us_per_sample": floor["us_per_sample"], "floor_messages_per_sample": floor["messages_per_sample"],
                "floor_layout": floor["layout"], "ratio_to_floor": row["us_per_sample"] / floor["us_per_sample"],
                "us_per_sample_runs": [r["us_per_sample"] for r, _ in pairs],
                "floor_us_per_sample_runs": [f["us_per_sample"] for _, f in pairs], "ratio_to_floor_runs": ratios})
    # the fastest run over the fastest floor: each the least disturbed of its kind, so a burst of
    # the machine's load in one turn moves it less than it moves that turn's ratio
    row["ratio_of_fastest"] = min(row["us_per_sample_runs"]) / min(row["floor_us_per_sample_runs"])
    return row, floor


def run_benchmark(direct_s: float = 10.0, graph_s: float = 0.2, floor_samples: int = 4000,
                  analysis_s: float = 60.0) -> dict:
    # the direct row carries its two ceilings, measured in turn with its runs (measure_mode): the
    # compiled loop without a bag, and the disk the bag goes to
    rows = {"direct": run_child("mode", "direct", direct_s)}
    floors = {}
    for m in ("single", "processes"):
        rows[m], floors[m] = graph_turns(m, graph_s, floor_samples)
    d = rows["direct"]
    # the analysis of a long bag (about 1 GB a minute): written by one child, read by another
    with tempfile.TemporaryDirectory() as tmp:
        long_bag = Path(tmp) / "analysis"
        run_child("write-bag", str(long_bag), analysis_s)
        os.sync()
        d["analysis_60s"] = run_child("analyse-bag", str(long_bag), analysis_s)
    population, speedup = measure_population_scaling()
    bagless = measure_bagless_scaling()
    # the same population with its bags compressed: less disk for more CPU, so where the
    # disk holds two workers back, this shows how far they go when it does not
    compressed_population, compressed_speedup = measure_population_scaling(COMPRESSED_POPULATION_PAIRS,
                                                                            COMPRESSED_POPULATION)
    plugin = [run_child("plugin", m, secs, *(["--python-step"] if py else []))
              for m, secs, py in (("direct", direct_s / 2, False), ("direct", graph_s * 5, True),
                                  ("single", graph_s, False), ("processes", graph_s, False))]
    # the bag compressed as bench.bag_compression offers, each in turn with an uncompressed run
    compressed = [run_child("compressed", c, direct_s) for c in ("none", "lz4", "zstd")]
    live = measure_live(min(direct_s, 5.0))        # --live (issue 38, F1)
    # the loop's two messages alone across processes: what the critical path's latency costs
    ring = run_child("floor", "processes", floor_samples, "--layout", "ring")
    rows["processes"]["loop_ring_us_per_sample"] = ring["us_per_sample"]
    floors["processes_loop_ring"] = ring
    return {"full_set": FULL_SET, "loop_path": [t for t, _ in loop_path()],
            "deliveries_per_sample": len(deliveries_per_sample()),
            "rows": list(rows.values()), "floors": list(floors.values()), "population": population,
            "population_speedup": speedup, "population_bagless": bagless,
            "population_compressed": {"bag_compression": COMPRESSED_POPULATION, "population": compressed_population,
                                      "population_speedup": compressed_speedup},
            "plugin": {"controller": PLUGIN, "set": ["servo", PLUGIN], "rows": plugin},
            "bag_compression": compressed,
            "live": live,
            "machine": {"cpus": os.cpu_count(), "python": sys.version.split()[0]}}


def _print_population(rows: list[dict], sp: dict | None, cpus: int) -> None:
    """The population's lines of :func:`print_table`: each worker count's fastest row, where each
    worker's time went, and the pairs' speed-up beside its ceilings."""
    for p in rows:
        start = f", after {p['cluster_start_s']:.1f} s starting the cluster" if p["workers"] > 1 else ""
        print(f"  population: {p['runs']} runs of {p['sim_s_per_run']:g} s on {p['workers']} worker(s): "
              f"{p['runs_per_min']:.0f} runs per minute ({p['wall_s']:.1f} s{start}; {p['failed']} failed"
              + (f"; bags written at {p['bags_mb_per_s']:.0f} MB/s" if "bags_mb_per_s" in p else "") + "); "
              f"end to end {p.get('end_to_end_runs_per_min', 0):.0f} per minute with the design "
              f"({p.get('design_s', 0):.1f} s) and the summary ({p.get('summary_s', 0):.1f} s) in the main process")
        for w in p.get("per_worker", []):
            parts = ", ".join(f"{k} {w[f'{k}_s']:.2f}" for k in PHASES + ("run",) if f"{k}_s" in w)
            start = f"warm-up {w['process_start_s']:.2f} s before; " if w.get("process_start_s") is not None else ""
            print(f"    worker {w['pid']}: {w['tasks']} runs, {start}busy {w['busy_s']:.2f} s ({parts}), idle "
                  f"{w['idle_s']:.2f} s; CPU {w['cpu_s']:.2f} s = {w['cpu_per_busy'] or 0:.2f} of its busy time")
        if p.get("steal_fraction") is not None:
            print(f"    the hypervisor took {100 * p['steal_fraction']:.0f} % of the machine's CPU time meanwhile")
        if "disk_busy_fraction" in p:
            print(f"    the disk read {p['disk_read_mb']:.0f} MB and wrote {p['disk_written_mb']:.0f} MB "
                  f"({(p['disk_read_mb'] + p['disk_written_mb']) / p['wall_s']:.0f} MB/s), with I/O in flight "
                  f"{100 * p['disk_busy_fraction']:.0f} % of the time")
    if sp:
        pairs = ", ".join(f"{v:.2f}" for v in sp.get("runs_per_min_pairs", []))
        print(f"  population: 2 workers / 1 worker = {sp['runs_per_min']:.2f}x runs per minute, the median of "
              f"pairs {pairs} ({sp['end_to_end_runs_per_min']:.2f}x end to end) on {cpus} cores")
        if "machine_speedup" in sp:
            steal = [f"{100 * f:.0f} %" for f in sp["machine_steal_fraction"] if f is not None]
            print(f"  population: this machine gives two CPU-bound processes {sp['machine_speedup']:.2f}x of one "
                  f"(measured {', '.join(f'{v:.2f}' for v in sp['machine_speedup_runs'])}; the hypervisor took "
                  f"{', '.join(steal) or 'n/a'} of its CPU meanwhile): the population reached "
                  f"{sp['ratio_to_machine']:.2f} of that")
        if "ratio_to_machine_pairs" in sp:
            print(f"  population: each pair over the machine's figure taken after it: "
                  f"{', '.join(f'{v:.2f}' for v in sp['ratio_to_machine_pairs'])} "
                  f"(median {sp['ratio_to_machine_by_pair']:.2f})")
        if "ceiling_pairs" in sp:
            each = "; ".join(
                f"{c['ceiling']:.2f} ({', '.join(f'{k} {c[k]:.2f}' for k in ('machine', 'cores', 'disk') if k in c)})"
                for c in sp["ceiling_pairs"])
            bags = sp.get("disk_as_bags_mb_per_s_runs")
            print(f"  population: how far 2 workers could go past 1, pair by pair, the lowest of what stops them: {each}; "
                  f"the disk took {', '.join(f'{v:.0f}' for v in sp['disk_mb_per_s_runs'])} MB/s synced"
                  + (f", {', '.join(f'{v:.0f}' for v in bags)} MB/s as two workers write their bags (not synced)"
                     if bags else ""))
            print(f"  population: each pair over its ceiling: {', '.join(f'{v:.2f}' for v in sp['ratio_to_ceiling_pairs'])} "
                  f"(median {sp['ratio_to_ceiling']:.2f})")
        if sp.get("memory_speedup_runs"):
            print(f"  population: two processes that only copy memory got "
                  f"{', '.join(f'{v:.2f}' for v in sp['memory_speedup_runs'])}x of one (not a ceiling: a run is "
                  "not memory-bound; shown for a machine where the runs slow each other down)")


def print_table(result: dict) -> None:
    print(f"full node set ({result['full_set']}, FxLMS adapting), 20 kHz, bench recording every topic")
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
    if "ratio_to_ceiling" in d:
        spread = d.get("ratio_to_ceiling_runs", [])
        print(f"  direct: {d['rtf']:.0f}x real time is {d['ratio_to_ceiling']:.2f} of its ceiling "
              f"(min(disk, fused loop) = {d['ceiling_rtf']:.0f}x); each the median of {len(d.get('rtf_runs', [1]))} "
              f"runs taken in turn" + (f" (per turn {min(spread):.2f}-{max(spread):.2f})" if spread else ""))
    if "close_sync_s" in d:
        print(f"  direct: the bag's fsync at its close (once per run, in the wall time) took "
              f"{d['close_sync_s'] * 1e3:.1f} ms")
    a = d.get("analysis_60s")
    if a:
        print(f"  analysis of a {a['sim_s']:.0f} s bag ({a['bag_mb']:.0f} MB, {a['messages'] / 1e6:.1f} M messages): "
              f"{a['msgs_per_s'] / 1e6:.1f} M messages/s, peak {a['peak_rss_mb']:.0f} MB "
              f"({a['import_rss_mb']:.0f} MB of it the imports)")
    for r in result["rows"]:
        if r.get("ratio_to_floor_runs"):
            spread = r["ratio_to_floor_runs"]
            fastest = (f"; the fastest run over the fastest floor {r['ratio_of_fastest']:.2f}"
                       if "ratio_of_fastest" in r else "")
            print(f"  {r['mode']}: the median of {len(spread)} turns, each its floor then its run, is shown "
                  f"(x floor per turn {min(spread):.2f}-{max(spread):.2f}{fastest})")
    print(f"  single: floor = a ring of {result['deliveries_per_sample']} messages in one executor (every delivery "
          "of a sample, to every reader and the bench: one thread makes them one after another)")
    pf = next((f for f in result.get("floors", []) if f.get("mode") == "processes" and f.get("layout") == "graph"), None)
    if pf is not None:
        print(f"  processes: floor = the run's layout with no work: {len(pf['nodes'])} processes "
              f"({', '.join(pf['nodes'])}), the run's topics and QoS, {pf['messages_per_sample']} deliveries per "
              f"sample, gated by /clock and a window of {pf['window']}; it spent "
              f"{pf['cpu_us_per_sample']:.0f} us of CPU per sample across them")
    p = next((r for r in result["rows"] if r["mode"] == "processes"), {})
    if "cpu_s" in p:
        n = p["samples"]
        top = ", ".join(f"{name} {v / n * 1e6:.0f}" for name, v in sorted(p["cpu_s"].items(), key=lambda kv: -kv[1])[:3])
        print(f"  processes: over its lockstep the run spent {p['cpu_us_per_sample']:.0f} us of CPU per sample across its "
              f"processes (most: {top})")
    if "loop_ring_us_per_sample" in p:
        print(f"  processes: the loop's messages alone ({' -> '.join(result['loop_path'])}, a ring across processes): "
              f"{p['loop_ring_us_per_sample']:.0f} us per sample (the critical path's latency)")
    cpus = result.get("machine", {}).get("cpus")
    _print_population(result.get("population", []), result.get("population_speedup"), cpus)
    if result.get("population_bagless"):
        _print_bagless(result["population_bagless"])
    pc = result.get("population_compressed")
    if pc:
        print(f"  the same population, its bags compressed (bench.bag_compression {pc['bag_compression']}):")
        _print_population(pc["population"], pc["population_speedup"], cpus)
    print("  graph modes: us/sample from the first /clock to the last recorded sample (lockstep_wall_s), "
          "without process start, discovery and lifecycle transitions")
    for c in result.get("bag_compression", []):
        print(f"  direct, bench.bag_compression {c['compression']:<4}: {c['rtf']:5.1f}x real time, "
              f"{c['bag_mb_per_sim_s']:5.2f} MB of bag and {c['cpu_ms_per_sim_s']:3.0f} ms of CPU per simulated second")
    lv = result.get("live")        # --live (issue 38, F1)
    if lv:
        print(f"  direct, --live (one viewer reading, {lv['rate_hz']:g} Hz per topic): {lv['rtf_on']:5.1f}x real time "
              f"against {lv['rtf_off']:5.1f}x without, {lv['slowdown']:.2f}x the wall time; {lv['messages_sent']} messages "
              f"sent, {lv['frames_received']} received by the viewer (another process)")
    plug = result.get("plugin")
    if plug:
        print(f"the example plugin: {' + '.join(plug['set'])}, sine100, every topic recorded")
        for r in plug["rows"]:
            print(f"  {r['mode']:<10} {r['step']:<9} step: {r['rtf']:9.3f}x real time, {r['us_per_sample']:9.1f} us per sample")


def main(argv: list[str] | None = None) -> int:
    """``hdd-bench benchmark [--json]``: measure, then print the table (or the JSON)."""
    import argparse
    ap = argparse.ArgumentParser(prog="hdd-bench benchmark", description=__doc__.split("\n\n")[0])
    ap.add_argument("--direct-s", type=float, default=10.0, help="simulated seconds in direct mode (default 10)")
    ap.add_argument("--graph-s", type=float, default=0.2, help="simulated seconds in the graph modes (default 0.2)")
    ap.add_argument("--floor-samples", type=int, default=4000, help="ring round trips per floor measurement")
    ap.add_argument("--analysis-s", type=float, default=60.0,
                    help="simulated seconds of the bag whose analysis is measured (default 60: about 1 GB, deleted after)")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--population-only", action="store_true",
                    help="only the population without bags on 1 and 2 workers, beside the fused loop alone")
    # the time to score one set (issue 36): perf/score_time.py
    ap.add_argument("--score-only", action="store_true",
                    help="only the time to score controller sets on the shipped suite (hdd-bench score, cold)")
    ap.add_argument("--score-sets", default="fxlms", metavar="SET[,SET...]",
                    help="with --score-only: the sets scored (default fxlms: training, frozen runs, the largest loop)")
    ap.add_argument("--score-workers", type=int, default=1, metavar="N", help="with --score-only: --workers")
    args = ap.parse_args(argv)
    if args.score_only:
        from hdd_bench.perf.score_time import measure_score_time, print_score_time
        result = {"score_time": measure_score_time(tuple(args.score_sets.split(",")), args.score_workers)}
        if args.json:
            print(json.dumps(result, indent=1))
        else:
            print_score_time(result["score_time"])
        return 0
    if args.population_only:
        result = {"population_bagless": measure_bagless_scaling()}
        if args.json:
            print(json.dumps(result, indent=1))
        else:
            _print_bagless(result["population_bagless"])
        return 0
    result = run_benchmark(args.direct_s, args.graph_s, args.floor_samples, args.analysis_s)
    if args.json:
        print(json.dumps(result, indent=1))
    else:
        print_table(result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
