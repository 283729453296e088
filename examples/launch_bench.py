"""A launcher script written with the bench's Python API (hdd_bench.api).

Runs the 100 Hz base sine with the feedback servo alone (fb), then with the IIR feedforward (iir)
and the disturbance observer (dob), swapping the controllers between runs on one node graph, then
with an ad-hoc list of controllers (an unnamed set), and prints what each run left::

    python examples/launch_bench.py --mode processes --out bags/example --duration 0.1

Exits 1 if a run failed, 2 if a run was refused (the message names the field and the fix).
"""
import argparse
import sys

from hdd_bench.api import Bench, ConfigError

RUNS = ["fb", "iir", "dob", ["servo", "iir_ff", "disturbance_observer"]]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--mode", choices=("direct", "single", "processes"), default="processes")
    ap.add_argument("--out", default="bags/example", help="folder of the bags")
    ap.add_argument("--duration", type=float, default=0.1, help="simulated seconds per run")
    args = ap.parse_args()
    # analyse all but the first fifth of each run (the default settle time, 0.2 s, suits longer runs)
    bench_opts = {"settle_s": min(0.2, args.duration / 5)}
    try:
        with Bench(mode=args.mode, out=args.out) as bench:
            results = [bench.run("sine100", controllers, duration_s=args.duration, bench=bench_opts)
                       for controllers in RUNS]
    except ConfigError as exc:
        print(f"launch_bench: {exc}", file=sys.stderr)
        return 2
    print(f"{'run id':44} {'status':8} {'PES amp um':>10} {'reduction %':>11}  bag")
    for r in results:
        amp = r.metrics.get("pes_amp_um")
        red = "-" if r.reduction_pct is None else f"{r.reduction_pct:.2f}"
        print(f"{r.run_id:44} {r.status:8} {'-' if amp is None else f'{amp:.4f}':>10} {red:>11}  {r.bag}")
    failed = [r for r in results if not r.ok]
    for r in failed:
        print(f"launch_bench: {r.run_id}: {r.status}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
