"""``--help`` of every node executable (the nodes' console scripts and ``bench_node``): what the
node is, the ROS arguments it takes and its parameter file, printed before rclpy starts.

No rclpy here: ``shaker_node --help`` must answer on a machine whose middleware is broken or
whose domain is taken, and ``ros2 run`` users expect ``--help`` to leave the graph alone.
"""
from __future__ import annotations

import functools
import sys
import textwrap
from pathlib import Path

HELP_FLAGS = ("-h", "--help")

# the run parameters every sample node declares beside its schema's (ros_node.RUN_PARAMS names them)
RUN_PARAMETERS = "run.samples, run.window, run.controllers, run.excitation (the bench sets them)"


def wants_help(argv: list[str] | None = None) -> bool:
    """Whether ``argv`` (``sys.argv`` when None, its first item the program) asks for the help:
    ``-h`` or ``--help`` before ``--ros-args`` (after it, the arguments are rcl's)."""
    args = list(sys.argv if argv is None else argv)[1:]
    if "--ros-args" in args:
        args = args[:args.index("--ros-args")]
    return any(a in HELP_FLAGS for a in args)


def prog_name(argv: list[str] | None = None) -> str:
    """The executable's name as the user typed it (``shaker_node``), for the usage line."""
    args = sys.argv if argv is None else argv
    return Path(args[0]).name if args and args[0] else "node"


SAMPLE_NODE_ROS_ARGS = (
    ("-r __node:=NAME", "the node's name (default: the node's own; a bench finds it by that name)"),
    ("-p NAME:=VALUE", "one parameter, e.g. -p use_sim_time:=true (run on the bench's /clock)"),
    ("--params-file FILE", "parameters from a YAML file (its top key: the node's name)"),
    ("--log-level LEVEL", "debug, info, warn, error or fatal"))


def node_help(prog: str, node: str, about: str, *, usage: str = "", ros_args=SAMPLE_NODE_ROS_ARGS,
              params_file: bool = True, parameters: str = RUN_PARAMETERS, after: str = "") -> str:
    """The ``--help`` text of a node executable.

    Parameters
    ----------
    prog : str
        The executable (``shaker_node``).
    node : str
        Its default node name, which is also its parameter file's top key and name.
    about : str
        What the node is, one sentence (the schema's description).
    usage : str
        The usage line after ``prog [-h]``; by default the ROS arguments of a sample node.
    ros_args : tuple of (str, str)
        The ROS arguments it takes and what each does.
    params_file : bool
        Whether the node has a default parameter file ``config/params/<node>.yaml``.
    parameters : str
        The parameters it declares beyond its schema's, or all of them when it has no schema.
    after : str
        A closing paragraph (how the node is driven, its exit status).
    """
    fill = functools.partial(textwrap.fill, width=100, break_on_hyphens=False)
    usage = usage or "[--ros-args [-r __node:=NAME] [-p NAME:=VALUE ...] [--params-file FILE]]"
    lines = [f"usage: {prog} [-h] {usage}", "", fill(f"{node}: {about}."), "",
             "ROS arguments (after --ros-args, read by rcl):"]
    lines += [f"  {arg:<20}  {what}" for arg, what in ros_args]
    lines.append("")
    if params_file:
        lines.append(fill(f"Parameters: its schema's, with their defaults, units and ranges, in config/params/{node}.yaml "
                          f"(installed: share/hdd_bench/config/params/{node}.yaml; `hdd-bench params --write DIR` "
                          f"writes them all): copy it, edit it and pass --ros-args --params-file FILE. Besides: "
                          f"{parameters}."))
    else:
        lines.append(fill(f"Parameters: {parameters}."))
    if after:
        lines += ["", fill(after)]
    return "\n".join(lines) + "\n"


def print_help_if_asked(text, argv: list[str] | None = None) -> bool:
    """Print the help (``text()``, built only when asked) and return True when ``argv`` asks for it."""
    if not wants_help(argv):
        return False
    sys.stdout.write(text())
    sys.stdout.flush()
    return True


SAMPLE_NODE_AFTER = ("A managed (lifecycle) node: it waits, unconfigured, for a bench to configure and activate it "
                     "(hdd-bench run --mode external, bench_node, hdd-launch), then computes one sample per sample "
                     "of the bench's /clock. Exit status: 0 after SIGTERM, 130 after Ctrl-C, 2 for --ros-args it "
                     "cannot take.")
