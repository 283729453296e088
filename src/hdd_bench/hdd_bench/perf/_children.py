"""The benchmark's child process: ``python -m hdd_bench.perf._children --KIND ARG ARG [options]``
parses the options a child is started with and runs the one measurement of
:mod:`hdd_bench.perf.benchmark` they name, printing its result as one JSON line
(:func:`hdd_bench.perf.benchmark.run_child` starts it and reads that line).  Each measurement
runs in a fresh process, so its peak memory and its compiled state are its own.  Not a user's
command: ``hdd-bench benchmark`` is.
"""
from __future__ import annotations

import argparse
import json
import sys


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m hdd_bench.perf._children", description="one measurement of the "
                                 "benchmark, its result as a JSON line (hdd-bench benchmark starts these)")
    kind = ap.add_mutually_exclusive_group(required=True)
    kind.add_argument("--mode", nargs=2, metavar=("MODE", "SECONDS"), help="a run of the full node set in MODE")
    kind.add_argument("--floor", nargs=2, metavar=("MODE", "SAMPLES"), help="MODE's middleware floor")
    kind.add_argument("--simulation", nargs=2, metavar=("MODE", "SECONDS"), help="the fused loop alone, no bag")
    kind.add_argument("--population", nargs=2, metavar=("MODE", "WORKERS"),
                      help="the benchmark's population on WORKERS local workers")
    kind.add_argument("--bagless", nargs=2, metavar=("MODE", "WORKERS"),
                      help="the population without bags on WORKERS local workers")
    kind.add_argument("--plugin", nargs=2, metavar=("MODE", "SECONDS"), help="servo and the example plugin in MODE")
    kind.add_argument("--compressed", nargs=2, metavar=("COMPRESSION", "SECONDS"),
                      help="a direct run with bench.bag_compression COMPRESSION")
    kind.add_argument("--write-bag", nargs=2, metavar=("PATH", "SECONDS"), help="a direct run's bag to PATH")
    kind.add_argument("--analyse-bag", nargs=2, metavar=("PATH", "SECONDS"), help="read and analyse the bag at PATH")
    kind.add_argument("--ring-node", nargs=2, metavar=("INDEX", "MODE"),
                      help="node INDEX of MODE's floor ring, until terminated (prints nothing)")
    ap.add_argument("--layout", choices=("ring", "graph"), help="with --floor: the ring, or the run's layout "
                                                                 "(default: the mode's)")
    ap.add_argument("--bag-compression", default="none", help="with --population: its bags' compression")
    ap.add_argument("--python-step", action="store_true", help="with --plugin: the plugin's Python step only")
    return ap


def measure(args: argparse.Namespace):
    """The measurement ``args`` name, run here: its result (None for a ring node, which only
    spins)."""
    import tempfile
    from pathlib import Path

    from hdd_bench.perf import benchmark as bm
    if args.ring_node:
        bm.ring_node_main(int(args.ring_node[0]), args.ring_node[1])
        return None
    if args.mode:
        with tempfile.TemporaryDirectory() as tmp:
            repeats = bm.DIRECT_REPEATS if args.mode[0] == "direct" else 1
            return bm.measure_mode(args.mode[0], float(args.mode[1]), Path(tmp), repeats)
    if args.write_bag:
        return bm.write_bag(float(args.write_bag[1]), Path(args.write_bag[0]))
    if args.analyse_bag:
        return bm.measure_analysis(Path(args.analyse_bag[0]))
    if args.plugin:
        return bm.measure_plugin(args.plugin[0], float(args.plugin[1]), args.python_step)
    if args.compressed:
        return bm.measure_compressed(args.compressed[0], float(args.compressed[1]))
    if args.bagless:
        return bm.measure_bagless_population(int(float(args.bagless[1])))
    if args.population:
        return bm.measure_population(int(float(args.population[1])), compression=args.bag_compression)
    if args.simulation:
        return bm.measure_simulation(float(args.simulation[1]))
    mode, samples = args.floor[0], int(float(args.floor[1]))
    layout = args.layout or bm.FLOOR_LAYOUT[mode]
    return bm.measure_graph_floor(mode, samples) if layout == "graph" else bm.measure_floor(mode, samples)


def main(argv: list[str] | None = None) -> int:
    """A child: run the measurement the options name and print its result as one JSON line."""
    result = measure(parser().parse_args(argv))
    if result is not None:
        print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
