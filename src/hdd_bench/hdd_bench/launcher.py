"""``hdd-launch``: the Python launcher (there is no ros2 launch here).

Starts a node set in a layout and either keeps it up for you (Ctrl-C stops it) or runs a
campaign on it::

    hdd-launch --mode processes                       # shaker, drive_plant, accel_pair, servo
    hdd-launch --mode processes --campaign config/campaigns/paper.yaml --out bags/graph
    hdd-launch --mode single --nodes shaker,drive_plant,accel_pair,servo
    hdd-launch --mode direct --campaign config/campaigns/paper.yaml --out bags/direct

``bench_node`` runs a campaign against nodes started some other way (each node's own
console script, e.g. ``drive_plant_node --ros-args -p use_sim_time:=true``), in the
same ROS domain.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")


def main(argv=None) -> int:
    from hdd_plant.params import ConfigError

    from .bag import BagError
    from .domain import DomainError, install_stop_signals
    install_stop_signals()
    ap = argparse.ArgumentParser(prog="hdd-launch", description=__doc__.split("\n\n")[0])
    ap.add_argument("--mode", choices=("processes", "single", "direct"), default="processes")
    ap.add_argument("--nodes", default="shaker,drive_plant,accel_pair,servo",
                    help="comma-separated node set to start (without --campaign)")
    ap.add_argument("--campaign", help="campaign file to run on the node set")
    ap.add_argument("--out", help="output folder of the campaign")
    ap.add_argument("--window", type=int, default=1)
    ap.add_argument("--controller-processes", choices=("campaign", "run"), default="campaign",
                    help="processes mode: keep controller processes for the campaign, or start and stop "
                         "them around each run that uses them")
    args = ap.parse_args(argv)
    try:
        if args.campaign:
            if not args.out:
                raise ConfigError("--campaign needs --out DIR")
            from .campaign import run_campaign
            summary = run_campaign(Path(args.campaign), Path(args.out), mode=args.mode, window=args.window,
                                   controller_processes=args.controller_processes)
            failed = [k for k, v in summary["runs"].items() if v.get("status") != "ok"]
            print(f"campaign {summary['campaign']}: {len(summary['runs'])} runs, {len(failed)} failed; "
                  f"{Path(args.out) / 'summary.json'}")
            return 0 if not failed else 1
        if args.mode == "direct":
            raise ConfigError("--mode direct has no node set to keep up; give --campaign FILE --out DIR")
        return keep_up(args.mode, [n.strip() for n in args.nodes.split(",") if n.strip()])
    except (ConfigError, BagError, DomainError) as exc:
        print(f"hdd-launch: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("hdd-launch: stopped", file=sys.stderr)
        return 130


def keep_up(mode: str, names: list[str]) -> int:
    """Start the nodes and wait for Ctrl-C; the bench node is not started (see bench_node)."""
    from hdd_plant.params import ConfigError

    from .graph import NODE_CLASSES, GraphRunner
    unknown = [n for n in names if n not in NODE_CLASSES]
    if unknown:
        raise ConfigError(f"--nodes: unknown {unknown}; known: {', '.join(NODE_CLASSES)}")
    with GraphRunner(mode, Path("bags") / "logs") as graph:
        graph.ensure_nodes(names)
        pids = graph.procs.pids() if graph.procs else {n: os.getpid() for n in names}
        print(f"ROS_DOMAIN_ID={graph.domain} ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST; nodes: "
              + ", ".join(f"{n} (pid {p})" for n, p in pids.items()) + "; Ctrl-C stops them", flush=True)
        while True:
            time.sleep(0.5)
            if graph.procs:
                dead = [n for n in names if not graph.procs.alive(n)]
                if dead:
                    print(f"hdd-launch: {', '.join(dead)} stopped; stopping the rest", file=sys.stderr)
                    return 1


def bench_main(args=None) -> int:
    """``bench_node --ros-args -p campaign:=FILE -p out:=DIR``: a campaign on running nodes."""
    import rclpy
    from rclpy.node import Node
    rclpy.init(args=args)
    probe = Node("bench_args")
    probe.declare_parameter("campaign", "")
    probe.declare_parameter("out", "")
    probe.declare_parameter("window", 1)
    campaign, out = probe.get_parameter("campaign").value, probe.get_parameter("out").value
    window = probe.get_parameter("window").value
    probe.destroy_node()
    rclpy.shutdown()
    if not campaign or not out:
        print("bench_node: give -p campaign:=FILE -p out:=DIR", file=sys.stderr)
        return 2
    from .campaign import run_campaign
    summary = run_campaign(Path(campaign), Path(out), mode="external", window=window)
    return 0 if all(v.get("status") == "ok" for v in summary["runs"].values()) else 1


if __name__ == "__main__":
    sys.exit(main())
