"""Runs simulated in memory, without a bag, for the report's studies.

A study may need dozens of runs, or runs too long to record (two minutes of FxLMS training would be
2 GB of bag).  :func:`simulate` runs a validated :class:`RunConfig` on the same cores and the same
lockstep as the direct mode (so the samples are the ones a bag of that run would hold) and returns
a :class:`~hdd_bench.bags.reader.RunBag` held in memory, so :func:`hdd_bench.analysis.metrics.analyze_run` gives its
metrics exactly as it does for a recorded run.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from hdd_bench.bags import RunBag
from hdd_bench.core import RunConfig
from hdd_bench.run.build import build_run
from hdd_bench.run.direct import DIRECT_BLOCK, Cores, simulate_block

# what the analysis reads of a run (analyze_run: PES, the base acceleration, the DAC command)
ANALYSED = ("pes", "base_accel", "u_cmd")


def simulate(cfg: RunConfig, keep: tuple[str, ...] = ANALYSED) -> RunBag:
    """Run ``cfg`` in memory; keep the signals ``keep`` and every controller snapshot.

    Parameters
    ----------
    cfg : RunConfig
        A run from :func:`hdd_bench.run.build.build_run` (designed and validated).
    keep : tuple of str
        Signals to return (any of the loop's signals: ``pes``, ``pes_adc``, ``base_accel``,
        ``base_accel_meas``, ``u_cmd``, a controller's command, ...); ``()`` keeps only the snapshots
        (a long training run).

    Returns
    -------
    RunBag
        With ``path`` ``<memory>/<run id>``, the run's configuration, status ``ok``, the signals
        kept [SI units] and the FxLMS weight snapshots (stamps in ns of simulated time).
    """
    cores = Cores(cfg)
    n = cfg.samples
    target = cfg.params["shaker"]["profile.target"]
    signals = {s: np.empty(n) for s in keep}
    snapshots: dict[str, list] = {}
    done = 0
    while done < n:
        m = min(DIRECT_BLOCK, n - done)
        block = {s: a[done:done + m] for s, a in signals.items()}
        simulate_block(cores, cores.shaker.block(m), target, block, done, n, snapshots)
        done += m
    bag = RunBag(Path("<memory>") / cfg.run_id, cfg.to_json(), {"status": "ok", "sim_time_s": n * cfg.ts},
                 signals=signals)
    if "fxlms_ff" in snapshots and snapshots["fxlms_ff"]:
        ks, ws = zip(*snapshots["fxlms_ff"])
        # stamped as the direct mode stamps them in a bag: k Ts
        bag.weights_stamps_ns = np.asarray(ks, dtype=np.int64) * int(round(cfg.ts * 1e9))
        bag.weights = np.vstack(ws)
    return bag


def run(profile: str, controller_set: str, *, drive: str, seed: int, layers=(), bench: dict | None = None,
        keep: tuple[str, ...] = ANALYSED) -> RunBag:
    """:func:`build_run` then :func:`simulate`: one named run in memory (``seed`` is the bench's)."""
    cfg = build_run(profile, controller_set, drive=drive, layers=list(layers),
                    bench={"seed": seed, **(bench or {})})
    return simulate(cfg, keep)
