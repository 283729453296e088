"""``hdd-launch``: the Python launcher (there is no ros2 launch here).

Starts a node set in a layout and either keeps it up for you (Ctrl-C stops it) or runs a
campaign on it::

    hdd-launch --mode processes                       # shaker, drive_plant, accel_pair, servo
    hdd-launch --mode processes --out bags/nodes      # the same, the nodes' logs in bags/nodes/logs
    hdd-launch --mode processes --campaign config/campaigns/paper.yaml --out bags/graph
    hdd-launch --mode single --nodes shaker,drive_plant,accel_pair,servo
    hdd-launch --mode direct --campaign config/campaigns/paper.yaml --out bags/direct

The node processes' logs go to ``<out>/logs``; a node set kept up without ``--out`` logs in a
folder of its own under ROS 2's log directory (``$ROS_LOG_DIR``, else ``$ROS_HOME/log``, else
``~/.ros/log``), ``hdd-launch-<date>-<time>-<pid>``, which it prints.

``bench_node`` runs a campaign on nodes kept up by ``hdd-launch`` (it prints their
ROS_DOMAIN_ID) or started some other way (each node's own console script, e.g.
``drive_plant_node --ros-args -p use_sim_time:=true``, or a node of your own), in the same
ROS domain, one campaign at a time.  Both are built on :mod:`hdd_bench.api`.

Both exit 0 when every run is ok, 1 when a run failed, 2 when they refuse their arguments, the
campaign or its configuration (a refused campaign leaves no folder it made behind), and 130 on
Ctrl-C, at any point of their start-up too.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from hdd_bench.cli.errors import user_errors
from hdd_common.env import hold_interrupt, localhost_env, quiet_interrupt
from hdd_common.lockstep import DEFAULT_WINDOW

localhost_env()
quiet_interrupt()       # a Ctrl-C before main runs ends the command without a traceback


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="hdd-launch", description=__doc__.split("\n\n")[0],
                                 epilog="The node processes log to OUT/logs; a node set kept up without --out logs "
                                        "to a folder of its own under ROS 2's log directory ($ROS_LOG_DIR, else "
                                        "$ROS_HOME/log, else ~/.ros/log), hdd-launch-<date>-<time>-<pid>, which it "
                                        "prints. Ctrl-C stops it (status 130).")
    ap.add_argument("--mode", choices=("processes", "single", "direct"), default="processes")
    ap.add_argument("--nodes", default="shaker,drive_plant,accel_pair,servo",
                    help="comma-separated node set to start (without --campaign): the fixed blocks and any "
                         "registered controller (hdd-bench controllers)")
    ap.add_argument("--campaign", help="campaign file to run on the node set, or a bare name such as 'paper' "
                                       "for <config folder>/campaigns/paper.yaml")
    ap.add_argument("--out", help="output folder: the campaign's bags, and the node processes' logs in OUT/logs "
                                  "(also without --campaign)")
    ap.add_argument("--window", type=int, default=DEFAULT_WINDOW,
                    help="graph modes: samples a node may run ahead of /clock (>= 1; never changes a sample)")
    ap.add_argument("--controller-processes", choices=("campaign", "run"), default="campaign",
                    help="processes mode: keep controller processes for the campaign, or start and stop "
                         "them around each run that uses them")
    return ap


def main(argv=None) -> int:
    """``hdd-launch``: see the module's docstring; returns the exit status."""
    try:
        return launch(argv)
    except KeyboardInterrupt:
        print("hdd-launch: stopped", file=sys.stderr)
        return 130


def launch(argv=None) -> int:
    from hdd_bench.run.graph import install_stop_signals
    install_stop_signals()
    held = hold_interrupt()
    from hdd_common.params import ConfigError
    errors = user_errors()
    args = parser().parse_args(argv)
    import_what_runs(args.mode)
    held.release()          # a Ctrl-C during the imports: raised here
    try:
        if args.window < 1:
            raise ConfigError(f"--window {args.window}: a node may run at least 1 sample ahead (default 16)")
        if args.campaign:
            if not args.out:
                raise ConfigError("--campaign needs --out DIR")
            return campaign(args)
        if args.mode == "direct":
            raise ConfigError("--mode direct has no node set to keep up; give --campaign FILE --out DIR")
        return keep_up(args.mode, [n.strip() for n in args.nodes.split(",") if n.strip()],
                       node_log_folder(args.out))
    except errors as exc:
        print(f"hdd-launch: error: {exc}", file=sys.stderr)
        return 2


def campaign(args) -> int:
    """Run ``args.campaign`` into ``args.out``; the exit status (0 every run ok, 1 one failed)."""
    from hdd_bench.bags import taken_back_if_refused
    from hdd_bench.campaigns import run_campaign
    from hdd_bench.core import campaign_file
    out = Path(args.out)
    with taken_back_if_refused(out):
        summary = run_campaign(campaign_file(args.campaign), out, mode=args.mode, window=args.window,
                               controller_processes=args.controller_processes)
    return campaign_status(summary, out)


def import_what_runs(mode: str) -> None:
    """Import the modules a campaign or a node set in ``mode`` needs (seconds of numpy, scipy, numba,
    rclpy) while the caller holds Ctrl-C (:func:`hdd_common.env.hold_interrupt`), not in the middle
    of the campaign."""
    from hdd_bench.campaigns import campaign  # noqa: F401 - imported to be loaded now
    if mode != "direct":
        from hdd_bench.run.graph import runner as graph  # noqa: F401 - imported to be loaded now


def campaign_status(summary: dict, out: Path) -> int:
    """Print the campaign's result (as ``hdd-bench campaign`` does); 0 when every run is ok, else 1."""
    from hdd_bench.reports import campaign_lines, failed_runs
    for line in campaign_lines(summary, out):
        print(line)
    return 0 if not failed_runs(summary) else 1


def node_log_folder(out: str | None) -> Path:
    """Where the node processes of a node set kept up write their logs: ``<out>/logs``, or
    without ``--out`` a folder of this launch's own under ROS 2's log directory (the one
    ``ros2 launch`` uses: ``$ROS_LOG_DIR``, else ``$ROS_HOME/log``, else ``~/.ros/log``), so
    that where the command was started from never decides it."""
    from hdd_bench.bags import check_output_folder
    if out:
        return check_output_folder(Path(out)) / "logs"
    from rclpy.logging import get_logging_directory
    folder = get_logging_directory() / f"hdd-launch-{time.strftime('%Y-%m-%d-%H-%M-%S')}-{os.getpid()}"
    return check_output_folder(folder)


def keep_up(mode: str, names: list[str], log_dir: Path) -> int:
    """Start the nodes and wait for Ctrl-C; campaigns come from bench_node (or a script's
    ``Bench(mode="external")``) in the printed domain, one at a time."""
    from hdd_bench.run import NodeSet
    with NodeSet(mode, names, log_dir) as nodes:
        logs = f"; logs in {log_dir}" if mode == "processes" else ""
        print(f"ROS_DOMAIN_ID={nodes.domain} ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST; nodes: "
              + ", ".join(f"{n} (pid {p})" for n, p in nodes.pids().items()) + logs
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
    from hdd_common.node_help import print_help_if_asked
    if print_help_if_asked(bench_node_help, sys.argv if args is None else args):     # args: rclpy's, argv[0] first
        return 0
    try:
        return bench(args)
    except KeyboardInterrupt:
        print("bench_node: stopped", file=sys.stderr)
        return 130


def bench_node_help() -> str:
    """``bench_node --help``: its three parameters, and the nodes it needs."""
    from hdd_common.node_help import node_help
    parameters = "; ".join(f"{name}, {what}" + (f" (default {default})" if default != "" else " (required)")
                           for name, default, what in BENCH_PARAMETERS)
    return node_help("bench_node", "bench_node", "runs a campaign on the nodes running in $ROS_DOMAIN_ID: sequences "
                     "its runs, owns the simulated /clock, records the bags",
                     usage="--ros-args -p campaign:=FILE -p out:=DIR [-p window:=16]",
                     ros_args=(("-p NAME:=VALUE", "one of the parameters below"),), params_file=False,
                     parameters=parameters,
                     after="The nodes come from hdd-launch (it prints their ROS_DOMAIN_ID), from their own console "
                           "scripts (shaker_node, drive_plant_node, accel_pair_node, servo_node, ...) or are nodes of "
                           "your own. Exit status: 0 when every run is ok, 1 when a run failed, 2 for arguments or a "
                           "campaign it refuses, 130 after Ctrl-C.")


def bench(args=None) -> int:
    held = hold_interrupt()
    from hdd_bench.run.graph import DomainError, domain_from_env, install_stop_signals
    from hdd_common.params import ConfigError
    errors = user_errors()
    try:
        domain_from_env()       # before rclpy, which would raise a bare RCLError on it
        settings = bench_arguments(args)
        if not settings["campaign"] or not settings["out"]:
            raise ConfigError("give -p campaign:=FILE -p out:=DIR")
        import_what_runs("external")
    except (ConfigError, DomainError) as exc:
        held.release()          # a Ctrl-C that came first wins over the refusal: raised here
        print(f"bench_node: error: {exc}", file=sys.stderr)
        return 2
    held.release()              # a Ctrl-C during the start-up: raised here
    install_stop_signals()      # SIGTERM and Ctrl-C finish the bag being written, as hdd-launch does
    from hdd_bench.bags import taken_back_if_refused
    from hdd_bench.campaigns import run_campaign
    from hdd_bench.core import campaign_file
    out = Path(settings["out"])
    try:
        with taken_back_if_refused(out):
            summary = run_campaign(campaign_file(settings["campaign"]), out, mode="external",
                                   window=settings["window"])
    except errors as exc:
        print(f"bench_node: error: {exc}", file=sys.stderr)
        return 2
    return campaign_status(summary, out)


# bench_node's parameters: name, default, what a value must be
BENCH_PARAMETERS = (("campaign", "", "a campaign file (a path, or a bare name such as paper)"),
                    ("out", "", "an output folder"),
                    ("window", 16, "an integer >= 1, the samples a node may run ahead of /clock"))


def bench_arguments(args=None) -> dict:
    """``campaign``, ``out`` and ``window`` from ``--ros-args -p NAME:=VALUE``, read with rclpy's own
    parser; :class:`ConfigError` naming a malformed argument or a value of the wrong type."""
    import rclpy
    from rclpy.exceptions import InvalidParameterTypeException
    from rclpy.node import Node

    from hdd_common.params import ConfigError
    from hdd_common.rclpy_compat import RCLError
    from hdd_common.ros_node import close_context
    context = rclpy.Context()
    try:
        rclpy.init(args=args, context=context, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    except RCLError as exc:
        raise ConfigError(f"--ros-args: {str(exc).split(', at ')[0]}") from None
    values = {}
    try:
        probe = Node("bench_args", context=context, start_parameter_services=False, enable_rosout=False)
        try:
            for name, default, what in BENCH_PARAMETERS:
                try:
                    values[name] = probe.declare_parameter(name, default).value
                except InvalidParameterTypeException as exc:
                    raise ConfigError(f"-p {name}: give {what} ({exc})") from None
        finally:
            probe.destroy_node()
    finally:
        close_context(context)
    if values["window"] < 1:
        raise ConfigError(f"-p window:={values['window']}: give {BENCH_PARAMETERS[2][2]} (default 16)")
    return values


if __name__ == "__main__":
    sys.exit(main())
