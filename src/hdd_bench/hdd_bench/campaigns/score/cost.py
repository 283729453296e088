"""A controller set's cost, measured where the score is made and kept apart from it: the direct
mode's time per sample beside feedback only's, and whether the set runs in the graph modes.

These are wall-clock figures (or depend on the machine's ROS installation), so they sit in the
scorecard's ``cost`` section, outside the part compared bit for bit (:data:`hdd_bench.campaigns.score.card.UNCOMPARED`).
"""
from __future__ import annotations

import shutil
import time
from pathlib import Path

from hdd_bench.core import RunConfig
from hdd_bench.run import run_direct


def _loop_us_per_sample(cfg: RunConfig, path: Path) -> float:
    """The fused loop's wall time per sample [us] in one direct run of ``cfg`` that records
    nothing, over its blocks after the first (the cores' setup and the first block, which may
    wait for the compiler, left out)."""
    marks = []
    res = run_direct(cfg, path, progress=lambda done, total, wall: marks.append((done, wall)), write_bag=False)
    if res.status != "ok":
        raise RuntimeError(res.status)
    if len(marks) < 2:
        raise RuntimeError(f"{cfg.run_id}: one block only; give the cost run more samples (cost.duration_s)")
    (n0, w0), (n1, w1) = marks[0], marks[-1]
    return 1e6 * (w1 - w0) / (n1 - n0)


def step_cost(cfg: RunConfig, fb: RunConfig, repeats: int, work: Path) -> dict:
    """The direct mode's time per sample [us] of ``cfg`` and of the same run with feedback only
    (``fb``), each the fastest of ``repeats`` runs taken in turn after one warm-up run (the
    compilation); their difference is what the set's controllers add to the loop."""
    try:
        for c in (fb, cfg):
            _loop_us_per_sample(c, work / c.run_id)
        us = {"set": [], "fb": []}
        for _ in range(repeats):
            us["fb"].append(_loop_us_per_sample(fb, work / fb.run_id))
            us["set"].append(_loop_us_per_sample(cfg, work / cfg.run_id))
    except RuntimeError as exc:
        return {"run": cfg.run_id, "measured": False, "why": str(exc)}
    best = {k: min(v) for k, v in us.items()}
    return {"run": cfg.run_id, "samples": cfg.samples, "repeats": repeats, "measured": True,
            "us_per_sample": best["set"], "fb_us_per_sample": best["fb"],
            "controllers_us_per_sample": best["set"] - best["fb"],
            "compiled": all(s.kernel_step is not None for s in cfg.specs.values())}


def graph_check(cfg: RunConfig, modes: tuple[str, ...], work: Path, threshold_m: float) -> dict:
    """Run ``cfg`` (a short run) in each graph mode of ``modes`` and directly: whether it ends ok
    there, and whether its metrics equal the direct mode's to the last bit (they should: the
    samples are the same in every mode)."""
    from hdd_bench.analysis import METRIC_SIGNALS
    from hdd_bench.campaigns.population.cluster import execute
    from hdd_bench.campaigns.population.tasks import run_summary
    res = run_direct(cfg, work / cfg.run_id, keep=METRIC_SIGNALS, write_bag=False)
    direct = run_summary(res.kept, threshold_m)
    direct["metrics"].pop("wall_s", None)
    out = {"run": cfg.run_id, "samples": cfg.samples}
    for mode in modes:
        where = work / mode
        t0 = time.perf_counter()
        try:
            (r,) = execute([cfg], where, mode, 1, summary_threshold_m=threshold_m)
        except Exception as exc:       # no ROS here, a node that would not start: said, not raised
            out[mode] = {"runs": False, "why": f"{type(exc).__name__}: {exc}"}
            continue
        finally:
            shutil.rmtree(where, ignore_errors=True)
        summary = r.get("summary") or {}
        metrics = dict(summary.get("metrics") or {})
        metrics.pop("wall_s", None)
        out[mode] = {"runs": r["status"] == "ok", "status": r["status"], "wall_s": time.perf_counter() - t0,
                     "same_as_direct": r["status"] == res.status and metrics == direct["metrics"]
                     and summary.get("off_track") == direct.get("off_track")}
    return out
