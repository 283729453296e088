"""Execution-mode benchmark: the same feedback-only 20 kHz run in direct, single and processes
modes, measured in one invocation; prints simulated seconds per wall second and the ratio to
the direct mode (speed targets live here, never in the tests).

    .venv/bin/python benchmarks/modes.py [--duration 0.2] [--json]
"""
import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

from hdd_bench.bag import read_run_bag  # noqa: E402
from hdd_bench.config import build_run  # noqa: E402
from hdd_bench.direct import run_direct  # noqa: E402

# messages in series per base sample with run.window = 1: /clock -> /drive/pes -> /servo/command
# -> /drive/actuation (-> the bench, which publishes the next /clock)
CRITICAL_PATH = ["/clock", "/drive/pes", "/servo/command", "/drive/actuation"]


def measure(mode: str, duration: float, out: Path) -> dict:
    cfg = build_run("sine100", "fb", bench={"duration_s": duration, "settle_s": 0.0})
    path = out / mode
    if mode == "direct":
        t0 = time.perf_counter()
        res = run_direct(cfg, path)
        wall = time.perf_counter() - t0
    else:
        from hdd_bench.graph import GraphRunner
        with GraphRunner(mode, out / "logs") as graph:
            # setup (process start, discovery, configuration) is timed apart from the run
            t0 = time.perf_counter()
            res = graph.run(cfg, path)
            wall = time.perf_counter() - t0
    bag = read_run_bag(path)
    n_msgs = sum(len(s) for t, s in bag.stamps_ns.items() if not t.startswith("/bench"))
    assert res.status == "ok", res.status
    return {"mode": mode, "samples": res.samples, "wall_s": wall, "rtf": res.samples * cfg.ts / wall,
            "us_per_sample": wall / res.samples * 1e6, "recorded_msgs_per_sample": n_msgs / res.samples}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=0.2, help="simulated seconds per mode")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        rows = [measure(m, args.duration, Path(tmp)) for m in ("direct", "single", "processes")]
    base = rows[0]["rtf"]
    for r in rows:
        r["ratio_to_direct"] = r["rtf"] / base
    result = {"rows": rows, "critical_path_messages_per_sample": len(CRITICAL_PATH), "critical_path": CRITICAL_PATH}
    if args.json:
        print(json.dumps(result, indent=1))
        return
    print(f"{'mode':<10} {'samples':>8} {'wall [s]':>9} {'sim s / wall s':>15} {'us/sample':>10} {'vs direct':>10}")
    for r in rows:
        print(f"{r['mode']:<10} {r['samples']:>8} {r['wall_s']:>9.2f} {r['rtf']:>15.4f} {r['us_per_sample']:>10.0f} "
              f"{r['ratio_to_direct']:>10.4f}")
    print(f"critical path per base sample: {len(CRITICAL_PATH)} messages ({' -> '.join(CRITICAL_PATH)}); "
          f"recorded per sample: {rows[1]['recorded_msgs_per_sample']:.0f}")


if __name__ == "__main__":
    sys.exit(main())
