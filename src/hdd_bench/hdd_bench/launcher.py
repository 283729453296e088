"""``hdd-launch``: the Python launcher (there is no ros2 launch here).

Starts a node set in a layout and either keeps it up for you (Ctrl-C stops it) or runs a
campaign on it::

    hdd-launch --mode processes                       # shaker, drive_plant, accel_pair, servo
    hdd-launch --mode processes --campaign config/campaigns/paper.yaml --out bags/graph
    hdd-launch --mode single --nodes shaker,drive_plant,accel_pair,servo
    hdd-launch --mode direct --campaign config/campaigns/paper.yaml --out bags/direct

``bench_node`` runs a campaign on nodes kept up by ``hdd-launch`` (it prints their
ROS_DOMAIN_ID) or started some other way (each node's own console script, e.g.
``drive_plant_node --ros-args -p use_sim_time:=true``, or a node of your own), in the same
ROS domain, one campaign at a time.  Both are built on :mod:`hdd_bench.api`.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from hdd_common.env import localhost_env  # noqa: E402

localhost_env()


def graph_errors() -> tuple:
    """GraphError, without importing rclpy for the direct mode."""
    graph = sys.modules.get("hdd_bench.graph")
    return (graph.GraphError,) if graph is not None else ()


def main(argv=None) -> int:
    from hdd_common.params import ConfigError

    from .bag import BagError
    from .domain import DomainError, install_stop_signals
    install_stop_signals()
    ap = argparse.ArgumentParser(prog="hdd-launch", description=__doc__.split("\n\n")[0])
    ap.add_argument("--mode", choices=("processes", "single", "direct"), default="processes")
    ap.add_argument("--nodes", default="shaker,drive_plant,accel_pair,servo",
                    help="comma-separated node set to start (without --campaign): the fixed blocks and any "
                         "registered controller (hdd-bench controllers)")
    ap.add_argument("--campaign", help="campaign file to run on the node set, or a bare name such as 'paper' "
                                       "for <config folder>/campaigns/paper.yaml")
    ap.add_argument("--out", help="output folder of the campaign")
    ap.add_argument("--window", type=int, default=16,
                    help="graph modes: samples a node may run ahead of /clock (never changes a sample)")
    ap.add_argument("--controller-processes", choices=("campaign", "run"), default="campaign",
                    help="processes mode: keep controller processes for the campaign, or start and stop "
                         "them around each run that uses them")
    args = ap.parse_args(argv)
    try:
        if args.campaign:
            if not args.out:
                raise ConfigError("--campaign needs --out DIR")
            from .campaign import run_campaign
            from .files import campaign_file
            summary = run_campaign(campaign_file(args.campaign), Path(args.out), mode=args.mode, window=args.window,
                                   controller_processes=args.controller_processes)
            failed = [k for k, v in summary["runs"].items() if v.get("status") != "ok"]
            print(f"campaign {summary['campaign']}: {len(summary['runs'])} runs, {len(failed)} failed; "
                  f"{Path(args.out) / 'summary.json'}")
            return 0 if not failed else 1
        if args.mode == "direct":
            raise ConfigError("--mode direct has no node set to keep up; give --campaign FILE --out DIR")
        return keep_up(args.mode, [n.strip() for n in args.nodes.split(",") if n.strip()])
    except (ConfigError, BagError, DomainError) + graph_errors() as exc:
        print(f"hdd-launch: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("hdd-launch: stopped", file=sys.stderr)
        return 130


def keep_up(mode: str, names: list[str]) -> int:
    """Start the nodes and wait for Ctrl-C; campaigns come from bench_node (or a script's
    ``Bench(mode="external")``) in the printed domain, one at a time."""
    from .session import NodeSet
    with NodeSet(mode, names, Path("bags") / "logs") as nodes:
        print(f"ROS_DOMAIN_ID={nodes.domain} ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST; nodes: "
              + ", ".join(f"{n} (pid {p})" for n, p in nodes.pids().items())
              + f"; run campaigns on them with: ROS_DOMAIN_ID={nodes.domain} bench_node --ros-args "
                "-p campaign:=FILE -p out:=DIR; Ctrl-C stops them", flush=True)
        while True:
            time.sleep(0.5)
            dead = nodes.dead()
            if dead:
                print(f"hdd-launch: {', '.join(dead)} stopped; stopping the rest", file=sys.stderr)
                return 1


def bench_main(args=None) -> int:
    """``bench_node --ros-args -p campaign:=FILE -p out:=DIR [-p window:=16]``: a campaign on nodes
    running in ``$ROS_DOMAIN_ID`` (kept up by hdd-launch, a script, or started one by one)."""
    from hdd_common.params import ConfigError

    from .bag import BagError
    from .domain import DomainError, domain_from_env, install_stop_signals
    try:
        domain_from_env()       # before rclpy, which would raise a bare RCLError on it
    except DomainError as exc:
        print(f"bench_node: error: {exc}", file=sys.stderr)
        return 2
    import rclpy
    from rclpy.node import Node
    context = rclpy.Context()
    rclpy.init(args=args, context=context, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    probe = Node("bench_args", context=context, start_parameter_services=False, enable_rosout=False)
    probe.declare_parameter("campaign", "")
    probe.declare_parameter("out", "")
    probe.declare_parameter("window", 16)
    campaign, out = probe.get_parameter("campaign").value, probe.get_parameter("out").value
    window = probe.get_parameter("window").value
    probe.destroy_node()
    rclpy.shutdown(context=context)
    install_stop_signals()      # SIGTERM and Ctrl-C finish the bag being written, as hdd-launch does
    if not campaign or not out:
        print("bench_node: give -p campaign:=FILE -p out:=DIR", file=sys.stderr)
        return 2
    from .campaign import run_campaign
    from .files import campaign_file
    try:
        summary = run_campaign(campaign_file(campaign), Path(out), mode="external", window=window)
    except (ConfigError, BagError, DomainError) as exc:
        print(f"bench_node: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("bench_node: stopped", file=sys.stderr)
        return 130
    failed = [k for k, v in summary["runs"].items() if v.get("status") != "ok"]
    print(f"campaign {summary['campaign']}: {len(summary['runs'])} runs, {len(failed)} failed; "
          f"{Path(out) / 'summary.json'}")
    return 0 if not failed else 1


if __name__ == "__main__":
    sys.exit(main())
