"""The time to score a controller set (``hdd-bench benchmark --score-only``): ``hdd-bench score SET``
on the shipped suite, run as a user runs it, in a fresh process (its start-up, imports and the
loop's compilation included), timed from outside, beside the machine's load and steal time over
the same interval.  The target (docs/scoring.md) is under 5 minutes on a two-core machine.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from hdd_bench.perf.probes import cpu_steal, steal_fraction

TARGET_S = 300.0            # the target for one set: five minutes on two cores


def measure_score_time(sets: tuple[str, ...] = ("fxlms",), workers: int = 1, suite: Path | None = None) -> dict:
    """Wall time [s] of ``hdd-bench score SETS --out TMP --quiet`` in a child process, with what
    each scorecard says its own runs took (``cost.score_wall_s``: the set's training and runs,
    the feedback-only baseline's apart), the machine's load average before and after, and the
    hypervisor's share of the CPU meanwhile; the scorecards are removed after."""
    with tempfile.TemporaryDirectory(prefix="hdd-score-bench-") as tmp:
        cmd = [sys.executable, "-m", "hdd_bench.cli", "score", *sets, "--out", tmp, "--quiet",
               "--workers", str(workers)] + (["--suite", str(suite)] if suite else [])
        load0, steal0 = os.getloadavg(), cpu_steal()
        t0 = time.perf_counter()
        done = subprocess.run(cmd, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        steal = steal_fraction(steal0, cpu_steal())
        if done.returncode != 0:
            return {"sets": list(sets), "failed": done.stderr.strip().splitlines()[-1:] or [f"exit {done.returncode}"]}
        cards = {p.name.removesuffix(".scorecard.json"): json.loads(p.read_text())
                 for p in sorted(Path(tmp).glob("*.scorecard.json"))}
    return {"sets": list(sets), "workers": workers, "wall_s": wall, "per_set_s": wall / len(sets), "target_s": TARGET_S,
            "within_target": wall / len(sets) < TARGET_S,
            "runs_wall_s": {name: c["cost"]["score_wall_s"] for name, c in cards.items()},
            "scores": {name: c["score"]["value"] for name, c in cards.items()},
            "cpus": os.cpu_count(), "load_avg_before": load0[0], "load_avg_after": os.getloadavg()[0],
            "steal_fraction": steal}


def print_score_time(r: dict) -> None:
    if "failed" in r:
        print(f"score {' '.join(r['sets'])}: failed: {' '.join(r['failed'])}")
        return
    runs = ", ".join(f"{k} {v:.1f} s" for k, v in r["runs_wall_s"].items())
    print(f"score {' '.join(r['sets'])} ({r['workers']} worker(s)): {r['wall_s']:.1f} s wall, "
          f"{r['per_set_s']:.1f} s a set (target < {r['target_s']:.0f} s: {'met' if r['within_target'] else 'missed'}); "
          f"the runs: {runs}")
    steal = "-" if r["steal_fraction"] is None else f"{100 * r['steal_fraction']:.0f} %"
    print(f"  machine: {r['cpus']} CPUs, load average {r['load_avg_before']:.1f} -> {r['load_avg_after']:.1f}, "
          f"steal {steal}")
