"""Drive populations: N drives drawn (seeded) from distributions over named parameters, every
drive x profile x controller set a run, fanned out over workers, summarized across drives.

::

    campaign: population_demo
    defaults: {drive: rigid_once, bench: {duration_s: 1.0, settle_s: 0.2}}
    population:
      drives: 100
      seed: 2026
      vary:                                    # node.key: a distribution, drawn per drive
        drive_plant.actuator.l_gy: {normal: [0.096e-3, 0.05e-3]}     # mean, sd
        drive_plant.actuator.k_h: {relative: 0.10}                    # normal around the nominal, sd 10 %
        accel_pair.gain_error_a: {uniform: [-0.02, 0.02]}
      fixed: {drive_plant: {pes.noise_rms_m: 5.0e-9}}                 # every drive
      profiles: [random]
      controllers: [fb, iir, fxlms, dob]
      fxlms: train                             # train on each drive, then freeze (the paper) | adapt
      off_track: {track_pitch_m: 12.7e-6, write_inhibit_fraction: 0.15}
      sweep:                                   # the mass-centre sweep: one drive per value
        key: drive_plant.actuator.l_gy
        offsets: [-0.2e-3, -0.1e-3, 0.0, 0.1e-3, 0.2e-3]
        controllers: [fb, iir, fxlms]

Drive ``i`` draws from ``numpy.random.default_rng([seed, i])``, keys in sorted order, so a drive's
values depend on the seed and its index only (not on N, nor on which worker runs it).  Graph-mode
runs on parallel workers each claim a free ROS domain.  The fixed
IIR and the observer are designed once, on the nominal drive (the paper's practice); the FxLMS
estimates its secondary path and trains on each drive.  Run ids carry the drive as a tag:
``random_iir@d007``, ``random_fxlms@s002`` (sweep value 2).

A drive the bench refuses (an unstable loop) gets a bag per run that records why; failed runs are
left out of the statistics and counted.  Nothing about a population stops it.
"""
from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hdd_common.params import ConfigError

from .campaign import _check_keys, frozen_sets, _names, not_run_bag, resolve_weights, summarize
from .config import build_run
from .files import load_yaml
from .run_ids import parse_run_id, run_id_of
from .runconfig import config_hash

TOP_KEYS = {"campaign", "description", "defaults", "population"}
POPULATION_KEYS = {"drives", "seed", "vary", "fixed", "profiles", "controllers", "fxlms", "off_track", "sweep"}
SWEEP_KEYS = {"key", "offsets", "values", "controllers", "profiles"}
DISTRIBUTIONS = ("normal", "uniform", "relative")
TRACK_PITCH_M = 25.4e-3 / 2000        # 2000 tracks per inch


@dataclass
class PopulationSpec:
    drives: int
    seed: int
    vary: dict[str, dict]
    fixed: dict[str, dict]
    profiles: list[str]
    controllers: list[str]
    fxlms: str = "train"
    track_pitch_m: float = TRACK_PITCH_M
    write_inhibit_fraction: float = 0.15
    sweep: dict | None = None
    nominal: dict[str, dict] = field(default_factory=dict)    # node -> key -> nominal value of every varied key

    @property
    def threshold_m(self) -> float:
        """|PES| beyond which writing is inhibited [m]."""
        return self.write_inhibit_fraction * self.track_pitch_m


def _split(key: str, where: str) -> tuple[str, str]:
    node, _, name = key.partition(".")
    if not name:
        raise ConfigError(f"{where}: {key!r} must name a node and a key, e.g. drive_plant.actuator.l_gy")
    return node, name


def parse_spec(pop: dict, where: str) -> PopulationSpec:
    _check_keys(pop, POPULATION_KEYS, where)
    for key in ("drives", "profiles", "controllers"):
        if key not in pop:
            raise ConfigError(f"{where}: missing '{key}'")
    drives = pop["drives"]
    if not isinstance(drives, int) or drives < 1:
        raise ConfigError(f"{where}: drives = {drives!r}; give a whole number of drives >= 1")
    vary = pop.get("vary") or {}
    if not isinstance(vary, dict):
        raise ConfigError(f"{where}: vary must map node.key to a distribution")
    for key, dist in vary.items():
        _split(key, f"{where}: vary")
        if not isinstance(dist, dict) or len(dist) != 1 or next(iter(dist)) not in DISTRIBUTIONS:
            raise ConfigError(f"{where}: vary: {key}: {dist!r}; give one of {{normal: [mean, sd]}}, "
                              "{uniform: [low, high]}, {relative: sd_fraction}")
        (kind, arg), = dist.items()
        ok = (isinstance(arg, (int, float)) and arg >= 0) if kind == "relative" else \
            (isinstance(arg, list) and len(arg) == 2 and all(isinstance(a, (int, float)) for a in arg))
        if not ok or (kind == "uniform" and arg[0] > arg[1]) or (kind == "normal" and arg[1] < 0):
            raise ConfigError(f"{where}: vary: {key}: {kind} {arg!r} is not a valid argument "
                              "(normal: [mean, sd >= 0]; uniform: [low, high], low <= high; relative: a fraction >= 0)")
    fxlms = pop.get("fxlms", "train")
    if fxlms not in ("train", "adapt"):
        raise ConfigError(f"{where}: fxlms = {fxlms!r}; use train (train each drive, then freeze) or adapt")
    off = pop.get("off_track") or {}
    _check_keys(off, {"track_pitch_m", "write_inhibit_fraction"}, f"{where}: off_track")
    sweep = pop.get("sweep")
    if sweep is not None:
        _check_keys(sweep, SWEEP_KEYS, f"{where}: sweep")
        if "key" not in sweep or ("offsets" in sweep) == ("values" in sweep):
            raise ConfigError(f"{where}: sweep needs a key and either offsets (from the nominal) or values")
        _split(sweep["key"], f"{where}: sweep")
    spec = PopulationSpec(drives=drives, seed=int(pop.get("seed", 0)), vary=vary, fixed=pop.get("fixed") or {},
                          profiles=_names(pop["profiles"], f"{where}: profiles"),
                          controllers=_names(pop["controllers"], f"{where}: controllers"), fxlms=fxlms,
                          track_pitch_m=float(off.get("track_pitch_m", TRACK_PITCH_M)),
                          write_inhibit_fraction=float(off.get("write_inhibit_fraction", 0.15)), sweep=sweep)
    if not 0 < spec.write_inhibit_fraction < 1 or spec.track_pitch_m <= 0:
        raise ConfigError(f"{where}: off_track: write_inhibit_fraction must lie in (0, 1) and track_pitch_m be > 0")
    return spec


def draw_drive(spec: PopulationSpec, i: int) -> dict[str, dict]:
    """The varied values of drive ``i``: ``{node: {key: value}}``."""
    rng = np.random.default_rng([spec.seed, i])
    out: dict[str, dict] = {}
    for key in sorted(spec.vary):
        (kind, arg), = spec.vary[key].items()
        node, name = _split(key, "vary")
        if kind == "normal":
            value = rng.normal(arg[0], arg[1])
        elif kind == "uniform":
            value = rng.uniform(arg[0], arg[1])
        else:
            value = spec.nominal[node][name] * (1.0 + rng.normal(0.0, arg))
        out.setdefault(node, {})[name] = float(value)
    return out


def _merge(*layers: dict[str, dict]) -> dict[str, dict]:
    out: dict[str, dict] = {}
    for layer in layers:
        for node, values in layer.items():
            out.setdefault(node, {}).update(values)
    return out


@dataclass
class Population:
    header: dict
    spec: PopulationSpec
    runs: list                      # RunConfig, training runs first
    refused: list[tuple]            # (run id, profile, controller set, reason): runs the bench refused
    drives: dict[str, dict]         # tag -> varied values


def load_population(path: Path) -> Population:
    """Parse a population campaign and build (validate) every run before anything runs."""
    path = Path(path)
    data = load_yaml(path)
    _check_keys(data, TOP_KEYS, str(path))
    if "population" not in data:
        raise ConfigError(f"{path}: no 'population' section")
    defaults = data.get("defaults") or {}
    _check_keys(defaults, {"drive", "bench", "params"}, f"{path}: defaults")
    spec = parse_spec(data["population"], f"{path}: population")
    drive, bench = defaults.get("drive"), dict(defaults.get("bench") or {})
    base = _merge(defaults.get("params") or {}, spec.fixed)
    where = f"{path}: population"
    # the nominal drive: the values the relative spreads scale, and the fixed designs
    nominal = build_run(spec.profiles[0], "fb", drive=drive, layers=[(f"{where}: fixed", base)], bench=bench,
                        run_id="nominal")
    keys = list(spec.vary) + ([spec.sweep["key"]] if spec.sweep else [])
    for key in keys:
        node, name = _split(key, where)
        if node not in nominal.params or name not in nominal.params[node]:
            raise ConfigError(f"{where}: {key} is not a parameter of the run (node {node!r}); see `hdd-bench params`")
        spec.nominal.setdefault(node, {})[name] = nominal.params[node][name]
    designs = nominal_designs(spec, drive, base, bench, where)
    FROZEN_SETS = frozen_sets()
    sets = [("fxlmsad" if c in FROZEN_SETS and spec.fxlms == "adapt" else c) for c in spec.controllers]
    entries = [(f"d{i:03d}", draw_drive(spec, i), spec.profiles, sets) for i in range(spec.drives)]
    if spec.sweep:
        node, name = _split(spec.sweep["key"], where)
        values = spec.sweep.get("values") or [spec.nominal[node][name] + o for o in spec.sweep["offsets"]]
        sweep_sets = [("fxlmsad" if c in FROZEN_SETS and spec.fxlms == "adapt" else c)
                      for c in _names(spec.sweep.get("controllers", spec.controllers), f"{where}: sweep: controllers")]
        sweep_profiles = _names(spec.sweep.get("profiles", spec.profiles), f"{where}: sweep: profiles")
        entries += [(f"s{j:03d}", {node: {name: float(v)}}, sweep_profiles, sweep_sets) for j, v in enumerate(values)]
    runs, refused, drives = [], [], {}
    for tag, varied, profiles, csets in entries:
        drives[tag] = varied
        layers = [(f"{where}: fixed", base), (f"{where}: nominal designs", designs), (f"{where}: drive {tag}", varied)]
        wanted = [(p, c) for p in profiles for c in csets]
        if any(c in FROZEN_SETS for _, c in wanted):
            wanted = [("train", "fxlmsad")] + wanted
        for profile, cset in wanted:
            rid = run_id_of(profile, cset, tag)
            run_layers = layers
            if cset in FROZEN_SETS:
                run_layers = [("population: frozen runs load the drive's training run",
                               {"fxlms_ff": {"weights_from": f"train_fxlmsad@{tag}"}})] + layers
            try:
                runs.append(build_run(profile, cset, drive=drive, layers=run_layers, bench=bench, run_id=rid,
                                      weights_loader=lambda ref: None))
            except ConfigError as exc:
                refused.append((rid, profile, cset, str(exc)))
    train = [r for r in runs if r.controller_set == "fxlmsad" and r.profile == "train"]
    runs = train + [r for r in runs if r not in train]
    header = {"campaign": data.get("campaign", path.stem), "description": data.get("description", ""),
              "config_hash": config_hash([r.to_json() for r in runs] + [r[0] for r in refused]),
              "population": {"drives": spec.drives, "seed": spec.seed, "vary": spec.vary, "fixed": spec.fixed,
                             "fxlms": spec.fxlms, "track_pitch_m": spec.track_pitch_m,
                             "write_inhibit_fraction": spec.write_inhibit_fraction, "sweep": spec.sweep}}
    return Population(header, spec, runs, refused, drives)


def nominal_designs(spec: PopulationSpec, drive, base: dict, bench: dict, where: str) -> dict[str, dict]:
    """The fixed IIR and the observer designed on the nominal drive, as parameters every drive gets."""
    out: dict[str, dict] = {}
    sets = set(spec.controllers) | set((spec.sweep or {}).get("controllers", []))
    if {"iir"} & sets:
        cfg = build_run(spec.profiles[0], "iir", drive=drive, layers=[(f"{where}: fixed", base)], bench=bench,
                        run_id="nominal_iir")
        out["iir_ff"] = {"b": cfg.params["iir_ff"]["b"], "a": cfg.params["iir_ff"]["a"]}
    if {"dob", "dobq400", "fxlmsdob"} & sets:
        cfg = build_run(spec.profiles[0], "dob", drive=drive, layers=[(f"{where}: fixed", base)], bench=bench,
                        run_id="nominal_dob")
        p = cfg.params["disturbance_observer"]
        out["disturbance_observer"] = {k: p[k] for k in ("inverse.b", "inverse.a", "delay_samples")}
    return out


# ---- running: one task per run, on whichever worker ------------------------------------------

def run_task(cfg, out: str, mode: str = "direct", after=None, own_domain: bool = False) -> dict:
    """Run one run into ``out/<run id>`` (in a worker process); ``after`` only orders it after its
    training run.  Returns what the progress line needs; the bag is the record.

    ``own_domain``: runs on other workers run at the same time, so a graph run claims a free ROS
    domain even if ``ROS_DOMAIN_ID`` names one (they cannot all have it)."""
    out_path = Path(out)
    t0 = time.perf_counter()
    try:
        resolve_weights(cfg, out_path)
    except ConfigError as exc:
        status = not_run_bag(cfg, out_path, f"failed: not run: {exc}")
        return {"run_id": cfg.run_id, "status": status, "samples": 0, "wall_s": time.perf_counter() - t0}
    if mode == "direct":
        from .direct import run_direct
        res = run_direct(cfg, out_path / cfg.run_id)
    else:
        import os
        from .graph import GraphRunner
        if own_domain:
            os.environ.pop("ROS_DOMAIN_ID", None)
        with GraphRunner(mode, out_path / "logs" / cfg.run_id) as graph:
            res = graph.run(cfg, out_path / cfg.run_id)
    return {"run_id": cfg.run_id, "status": res.status, "samples": res.samples, "wall_s": res.wall_s}


class PopulationProgress:
    """Runs done and failed, and the ETA, one line at a time on stderr."""

    def __init__(self, total: int, stream=sys.stderr):
        self.total, self.done, self.failed = total, 0, 0
        self.t0 = time.perf_counter()
        self.stream = stream

    def __call__(self, result: dict) -> None:
        self.done += 1
        self.failed += result["status"] != "ok"
        elapsed = time.perf_counter() - self.t0
        eta = elapsed / self.done * (self.total - self.done)
        self.stream.write(f"[{self.done}/{self.total}] {self.failed} failed, {elapsed:.0f} s, ETA {eta:.0f} s: "
                          f"{result['run_id']} {result['status']}\n")
        self.stream.flush()


def execute(runs: list, out: Path, mode: str = "direct", workers: int = 1, scheduler: str | None = None,
            progress=None) -> list[dict]:
    """Run every run; training runs before the runs that load them.

    ``workers = 1`` and no scheduler: one after another in this process.  Otherwise on Dask: a
    ``LocalCluster`` of ``workers`` single-threaded worker processes, or the cluster at
    ``scheduler`` (its workers must see ``out`` at the same path).
    """
    progress = progress or (lambda result: None)
    results = []
    if scheduler is None and workers == 1:
        for cfg in runs:
            results.append(run_task(cfg, str(out), mode))
            progress(results[-1])
        return results
    from dask.distributed import Client, LocalCluster, as_completed
    cluster = None
    if scheduler is None:
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
                               silence_logs=40)
    client = Client(scheduler or cluster)
    try:
        futures, trained = [], {}
        for cfg in runs:
            ref = cfg.params["fxlms_ff"]["weights_from"] if "fxlms_ff" in cfg.controllers else ""
            fut = client.submit(run_task, cfg, str(out), mode, after=trained.get(ref), own_domain=True,
                                key=f"run-{cfg.run_id}", pure=False)
            if cfg.controller_set == "fxlmsad" and cfg.profile == "train":
                trained[cfg.run_id] = fut
            futures.append(fut)
        for fut in as_completed(futures):
            results.append(fut.result())
            progress(results[-1])
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    return results


def run_population(path: Path, out: Path, mode: str = "direct", workers: int = 1, scheduler: str | None = None,
                   quiet: bool = False) -> dict:
    """Validate, run, summarize (``summary.json`` with its ``population`` section) and report."""
    t0 = time.perf_counter()
    pop = load_population(path)
    out = Path(out)
    clash = [r.run_id for r in pop.runs if (out / r.run_id).exists()]
    if clash:
        raise ConfigError(f"{out}: bags {', '.join(clash[:3])}{' ...' if len(clash) > 3 else ''} exist already; "
                          "choose another --out or remove them")
    out.mkdir(parents=True, exist_ok=True)
    for rid, profile, cset, reason in pop.refused:
        not_run_bag({"run_id": rid, "profile": profile, "controller_set": cset}, out, f"failed: not run: {reason}")
    progress = None if quiet else PopulationProgress(len(pop.runs))
    results = execute(pop.runs, out, mode, workers, scheduler, progress)
    header = {**pop.header, "wall_s": {"population_runs": round(time.perf_counter() - t0, 1), "mode": mode,
                                        "workers": workers if scheduler is None else scheduler}}
    summary = summarize(out, header)
    summary["population"] = {**pop.header["population"],
                             "statistics": population_statistics(summary["runs"], out, pop.spec),
                             "drives_drawn": pop.drives}
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    from .population_report import write_population_report
    write_population_report(out, summary)
    if not quiet:
        failed = sum(r["status"] != "ok" for r in results) + len(pop.refused)
        print(f"population: {len(results) + len(pop.refused)} runs, {failed} failed; {out / 'population.md'}",
              file=sys.stderr)
    return summary


# ---- statistics across drives -------------------------------------------------------------------

def off_track(pes_m: np.ndarray, threshold_m: float) -> tuple[float, int]:
    """Fraction of samples with |PES| beyond ``threshold_m``, and the number of excursions (events:
    runs of consecutive samples beyond it)."""
    above = np.abs(np.asarray(pes_m)) > threshold_m
    if above.size == 0:
        return 0.0, 0
    starts = int(above[0]) + int(np.count_nonzero(above[1:] & ~above[:-1]))
    return float(np.mean(above)), starts


def _stats(values: list[float]) -> dict:
    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], dtype=float)
    if v.size == 0:
        return {"n": 0, "mean": None, "three_sigma": None, "worst": None}
    return {"n": int(v.size), "mean": float(np.mean(v)), "three_sigma": float(3 * np.std(v)), "worst": float(np.max(v)),
            "best": float(np.min(v))}


def population_statistics(runs: dict, out: Path, spec: PopulationSpec) -> dict:
    """Per profile and controller set, across the drawn drives (tags d###) and the sweep (s###).

    ``runs`` is summary.json's; the off-track figures read each run's PES from its bag in
    ``out``, one bag at a time."""
    from .analysis import window
    from .bag import read_run_bag
    groups: dict[tuple, dict] = {}
    for rid, m in sorted(runs.items()):
        if "@" not in rid:
            continue
        tag = parse_run_id(rid, m.get("profile")).tag
        kind = "drives" if tag.startswith("d") else "sweep" if tag.startswith("s") else None
        if kind is None or rid.startswith("train_"):
            continue
        parsed = parse_run_id(rid, m.get("profile"))
        profile, cset = parsed.profile, parsed.controller_set
        g = groups.setdefault((kind, profile, cset),
                              {"tags": [], "pes_rms_um": [], "reduction_pct": [], "off_track_fraction": [],
                               "off_track_events": [], "failed": []})
        if m.get("status") != "ok":
            g["failed"].append({"run": rid, "status": m.get("status")})
            continue
        bag = read_run_bag(Path(out) / rid, topics={"/drive/pes"})
        frac, events = off_track(bag.signal("pes")[window(bag)], spec.threshold_m)
        g["tags"].append(tag)
        g["pes_rms_um"].append(m.get("pes_rms_um"))
        g["reduction_pct"].append(m.get("reduction_pct"))
        g["off_track_fraction"].append(frac)
        g["off_track_events"].append(events)
    out = {"drives": {}, "sweep": {}, "threshold_um": spec.threshold_m * 1e6}
    for (kind, profile, cset), g in groups.items():
        ev = np.asarray(g["off_track_events"])
        out[kind][f"{profile}_{cset}"] = {
            "profile": profile, "controller_set": cset, "drives": len(g["tags"]), "failed": len(g["failed"]),
            "failed_runs": g["failed"], "pes_rms_um": _stats(g["pes_rms_um"]),
            "reduction_pct": _stats(g["reduction_pct"]), "off_track_fraction": _stats(g["off_track_fraction"]),
            "off_track_events": _stats([float(e) for e in ev]),
            "yield": float(np.mean(ev == 0)) if ev.size else None,
            "per_drive": {t: {"pes_rms_um": p, "reduction_pct": r, "off_track_fraction": f, "off_track_events": int(e)}
                          for t, p, r, f, e in zip(g["tags"], g["pes_rms_um"], g["reduction_pct"],
                                                   g["off_track_fraction"], g["off_track_events"])}}
    return out
