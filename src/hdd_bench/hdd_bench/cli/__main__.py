"""``python -m hdd_bench.cli``: the same as ``hdd-bench``."""
import sys

from hdd_bench.cli.commands import main

sys.exit(main())
