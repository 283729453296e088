"""What a bench is set with: the ``bench`` node's parameter schema, the schemas of every node a
run is validated against, and the execution modes a bench runs in.

``bench.bag_compression`` offers MCAP's chunk compressions (:data:`CHUNK_COMPRESSIONS`), which
the bag writer compresses with; the figures behind its description (bag size, CPU) are in
docs/performance.md.
"""
from __future__ import annotations

from hdd_common.controller import ControllerSpec
from hdd_common.params import Param, Schema
from hdd_common.registry import registered
from hdd_plant.schema import ACCEL_PAIR, DRIVE_PLANT
from hdd_shaker.schema import SHAKER

# direct: the cores in one loop; single: every node in one process over rclpy; processes: one
# process per node; external: nodes someone else started in $ROS_DOMAIN_ID
MODES = ("direct", "single", "processes", "external")

CHUNK_COMPRESSIONS = ("lz4", "zstd")      # what the bag writer compresses a block's chunks with ("" none)

BENCH = Schema("bench", "sequences runs, owns the simulated clock, records bags", (
    Param("sample_time_s", "float", 50e-6, "s", "base sample period Ts shared by every node (20 kHz)",
          min=1e-6, max=1e-3),
    Param("seed", "int", 1, "1", "run seed; every node's generator is seeded from it", min=0),
    Param("duration_s", "float", 0.0, "s", "run length in simulated time (0 = the profile's default)", min=0),
    Param("settle_s", "float", 0.2, "s", "start of the analysed window (transients excluded)", min=0),
    Param("drive", "str", "rigid_once", "", "named drive configuration: config/drives/<name>.yaml, or a path"),
    Param("pes_limit_m", "float", 100e-6, "m",
          "a |PES| beyond this stops the run as diverged (a track is 12.7 um at 2000 tpi; fb shock peaks ~10 um)",
          min=0, min_open=True),
    Param("stall_timeout_s", "float", 10.0, "s",
          "graph modes: a run with no new sample for this long (wall time) stops as stalled, naming the node",
          min=0.5),
    Param("on_failure", "str", "continue", "",
          "what a campaign does after a failed run: go on with the next run, or stop (the rest are recorded "
          "as not run)", choices=("continue", "stop")),
    Param("dac_saturation", "str", "warn", "",
          "a run whose DAC clipped: 'warn' names it in the status record, 'fail' fails the run",
          choices=("warn", "fail")),
    Param("check_disk", "bool", True, "",
          "refuse a run whose estimated bag (every topic, every sample, 5 % margin) exceeds the free space of "
          "the output folder's disk; false runs it anyway and a full disk stops it"),
    Param("bag_compression", "str", "none", "",
          "the bag's sample chunks as written (none: the largest bag, the fastest to write where the disk keeps "
          "up), or compressed with MCAP's own chunk compression, which rosbags, the mcap library and MCAP viewers "
          "read: lz4 (under half the bytes, for more CPU on the recorder) or zstd (smaller still, for more CPU "
          "still); sizes and costs in docs/performance.md",
          choices=("none", *CHUNK_COMPRESSIONS)),
    Param("allow_unstable", "bool", False, "",
          "run a configuration whose linearized closed loop is unstable (refused before the run otherwise); "
          "the PES limit then stops it", ),
    Param("stability_horizon_s", "float", 1.0, "s",
          "for a loop with an in-loop controller that declares no linear model: how long the pre-run "
          "check follows the linearized loop's impulse response (it must decay over the second half)",
          min=0.01, max=30.0),
))

BASE_SCHEMAS: dict[str, Schema] = {s.node: s for s in (SHAKER, DRIVE_PLANT, ACCEL_PAIR)}


def all_schemas(specs: dict[str, ControllerSpec] | None = None) -> dict[str, Schema]:
    """Every node's schema: the bench, the fixed blocks, and each controller (the registered ones,
    or ``specs``)."""
    specs = registered() if specs is None else specs
    return {"bench": BENCH, **BASE_SCHEMAS, **{n: s.schema for n, s in specs.items()}}
