"""The command line: ``hdd-bench`` (:mod:`hdd_bench.cli.commands`), ``hdd-launch`` and ``bench_node``
(:mod:`hdd_bench.cli.launch`)."""
from hdd_bench.cli.commands import main

__all__ = ["main"]
