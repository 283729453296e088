"""The performance benchmark: ``hdd-bench benchmark`` (see :mod:`hdd_bench.perf.benchmark`).

    .venv/bin/python benchmarks/modes.py [--direct-s 1] [--graph-s 0.05] [--json]
"""
import os
import sys

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

from hdd_bench.perf.benchmark import main

if __name__ == "__main__":
    sys.exit(main())
