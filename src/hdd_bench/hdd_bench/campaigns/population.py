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

from hdd_bench.bags import RunBag
from hdd_bench.campaigns.campaign import (check_keys, name_list, frozen_sets, not_run_bag, plan_resume, resolve_weights, summarize,
                       write_atomically)
from hdd_bench.bags import OutputLock, check_disk, check_output_folder
from hdd_bench.run import build_run
from hdd_bench.core import load_yaml
from hdd_bench.core import parse_run_id, run_id_of, tag_of
from hdd_bench.core import config_hash

TOP_KEYS = {"campaign", "description", "defaults", "population"}
POPULATION_KEYS = {"drives", "seed", "vary", "fixed", "profiles", "controllers", "fxlms", "off_track", "sweep"}
SWEEP_KEYS = {"key", "offsets", "values", "controllers", "profiles"}
DISTRIBUTIONS = ("normal", "uniform", "relative")
TRACK_PITCH_M = 25.4e-3 / 2000        # 2000 tracks per inch
MAX_RUNS_PER_TASK = 8                 # a Dask task's runs, at most (task_groups)
TASKS_PER_SLOT = 8                    # Dask tasks per worker thread, at least, where runs allow (task_groups)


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
    check_keys(pop, POPULATION_KEYS, where)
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
    check_keys(off, {"track_pitch_m", "write_inhibit_fraction"}, f"{where}: off_track")
    sweep = pop.get("sweep")
    if sweep is not None:
        check_keys(sweep, SWEEP_KEYS, f"{where}: sweep")
        if "key" not in sweep or ("offsets" in sweep) == ("values" in sweep):
            raise ConfigError(f"{where}: sweep needs a key and either offsets (from the nominal) or values")
        _split(sweep["key"], f"{where}: sweep")
    spec = PopulationSpec(drives=drives, seed=int(pop.get("seed", 0)), vary=vary, fixed=pop.get("fixed") or {},
                          profiles=name_list(pop["profiles"], f"{where}: profiles"),
                          controllers=name_list(pop["controllers"], f"{where}: controllers"), fxlms=fxlms,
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


@dataclass
class PopulationFile:
    """A population file read and checked, with the nominal drive's values of the varied keys
    filled in (``spec.nominal``), before any drive's run is built."""

    path: Path
    data: dict
    spec: PopulationSpec
    drive: str | None               # the named drive configuration every drive starts from
    bench: dict                     # defaults.bench
    base: dict[str, dict]           # defaults.params and population.fixed: every drive's first layer
    where: str                      # how error messages name the population section
    nominal: dict[str, dict]        # the nominal drive's validated parameters (feedback only)

    def layers(self, designs: dict[str, dict], tag: str, varied: dict[str, dict]) -> list[tuple[str, dict]]:
        """The parameter layers of drive ``tag``: the fixed values, the nominal designs, its drawn values."""
        return [(f"{self.where}: fixed", self.base), (f"{self.where}: nominal designs", designs),
                (f"{self.where}: drive {tag}", varied)]


def read_population(path: Path) -> PopulationFile:
    """Parse a population file; build the nominal drive only (the values the relative spreads scale)."""
    path = Path(path)
    data = load_yaml(path)
    check_keys(data, TOP_KEYS, str(path))
    if "population" not in data:
        raise ConfigError(f"{path}: no 'population' section")
    defaults = data.get("defaults") or {}
    check_keys(defaults, {"drive", "bench", "params"}, f"{path}: defaults")
    spec = parse_spec(data["population"], f"{path}: population")
    drive, bench = defaults.get("drive"), dict(defaults.get("bench") or {})
    base = _merge(defaults.get("params") or {}, spec.fixed)
    where = f"{path}: population"
    nominal = build_run(spec.profiles[0], "fb", drive=drive, layers=[(f"{where}: fixed", base)], bench=bench,
                        run_id="nominal")
    keys = list(spec.vary) + ([spec.sweep["key"]] if spec.sweep else [])
    for key in keys:
        node, name = _split(key, where)
        if node not in nominal.params or name not in nominal.params[node]:
            raise ConfigError(f"{where}: {key} is not a parameter of the run (node {node!r}); see `hdd-bench params`")
        spec.nominal.setdefault(node, {})[name] = nominal.params[node][name]
    return PopulationFile(path, data, spec, drive, bench, base, where, nominal.params)


def load_population(path: Path) -> Population:
    """Parse a population campaign and build (validate) every run before anything runs."""
    pf = read_population(path)
    path, data, spec, drive, bench, base, where = pf.path, pf.data, pf.spec, pf.drive, pf.bench, pf.base, pf.where
    designs = nominal_designs(spec, drive, base, bench, where)
    FROZEN_SETS = frozen_sets()
    sets = [("fxlmsad" if c in FROZEN_SETS and spec.fxlms == "adapt" else c) for c in spec.controllers]
    entries = [(f"d{i:03d}", draw_drive(spec, i), spec.profiles, sets) for i in range(spec.drives)]
    if spec.sweep:
        node, name = _split(spec.sweep["key"], where)
        values = spec.sweep.get("values") or [spec.nominal[node][name] + o for o in spec.sweep["offsets"]]
        sweep_sets = [("fxlmsad" if c in FROZEN_SETS and spec.fxlms == "adapt" else c)
                      for c in name_list(spec.sweep.get("controllers", spec.controllers), f"{where}: sweep: controllers")]
        sweep_profiles = name_list(spec.sweep.get("profiles", spec.profiles), f"{where}: sweep: profiles")
        entries += [(f"s{j:03d}", {node: {name: float(v)}}, sweep_profiles, sweep_sets) for j, v in enumerate(values)]
    runs, refused, drives = [], [], {}
    for tag, varied, profiles, csets in entries:
        drives[tag] = varied
        layers = pf.layers(designs, tag, varied)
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
#
# A run writes its bag into an attempt folder, out/.attempts/<run id>.<pid>.<random>/<run id>
# (beside it attempt.json: the worker and process that runs it), and renames the finished bag to
# out/<run id> in one step: out/<run id> is always a whole, finalized bag or absent.  A worker
# that dies mid-run leaves its attempt folder behind; Dask reruns the task elsewhere (a fresh
# attempt folder, no collision), and after the population the leftover is recovered (its complete
# chunks) and moved to out/<run id>.failed-N, which summaries leave out.

ATTEMPTS = ".attempts"


def _aside(path: Path, place: Path | None = None) -> Path:
    """``path`` renamed to the first free ``<name>.failed-N`` beside ``place`` and named after it
    (default: ``path`` itself); returns the new path."""
    place = place or path
    n = 1
    while place.with_name(f"{place.name}.failed-{n}").exists():
        n += 1
    target = place.with_name(f"{place.name}.failed-{n}")
    path.rename(target)
    return target


def _worker_address() -> str | None:
    """The Dask worker this task runs on, or None (run in this process: Dask is not imported
    for it, which costs a serial population 0.5 s)."""
    if "distributed" not in sys.modules:
        return None
    from dask.distributed import get_worker
    try:
        return get_worker().address
    except ValueError:
        return None


def _result_of(path: Path, run_id: str, t0: float, **extra) -> dict:
    from hdd_bench.bags import read_run_bag
    bag = read_run_bag(path, topics=set())
    return {"run_id": run_id, "status": bag.status.get("status"), "samples": int(bag.status.get("samples", 0) or 0),
            "wall_s": time.perf_counter() - t0, **extra}


def run_summary(bag: RunBag | Path, threshold_m: float) -> dict:
    """What the population's summary needs of one finished bag: its metrics
    (:func:`hdd_bench.analysis.metrics.analyze_run`, as summary.json has them) and, for a run that ended ok,
    the time off track beyond ``threshold_m`` [m] in the analysis window (fraction, excursions).

    Run in the worker that wrote the bag, so the population's summary reads no bag of its own.
    ``bag``: what the writer kept of the metrics' signals (:meth:`RunBagWriter.kept`, the run this
    worker just wrote), or the bag's folder, read back for the topics the metrics need
    (:func:`hdd_bench.analysis.metrics.metric_topics`; a bag of an earlier invocation)."""
    from hdd_bench.analysis import analyze_run, metric_topics, window
    from hdd_bench.bags import read_run_bag
    if not isinstance(bag, RunBag):
        bag = read_run_bag(bag, topics=metric_topics())
    metrics = analyze_run(bag)
    out = {"metrics": metrics}
    if metrics.get("status") == "ok" and "pes" in bag.signals:
        frac, events = off_track(bag.signal("pes")[window(bag)], threshold_m)
        out["off_track"] = [frac, events]
    return out


def run_task(cfg, out: str, mode: str = "direct", after=None, own_domain: bool = False,
             summary_threshold_m: float | None = None) -> dict:
    """Run one run into ``out/<run id>`` (in a worker process); ``after`` only orders it after its
    training run.  Returns what the progress line needs, where the task's time went
    (``timings``, seconds of wall time: ``config`` before the run, ``simulate`` and ``write`` of a
    direct run, ``run`` of a graph run, ``summarize``, ``other``; their sum is ``wall_s``) and the
    CPU time of the worker process meanwhile (``cpu_s``, every thread's); the bag is the record.

    With ``summary_threshold_m`` [m] the worker also summarizes the run for the population's
    summary (:func:`run_summary`: ``summary`` in the result), so that runs in parallel on the
    workers instead of one bag after another in the main process.  A run it wrote is summarized
    from the metrics' signals its writer kept as the bag holds them; a bag it did not write
    (kept from an earlier attempt) is read back.

    The bag is written in an attempt folder under ``out/.attempts`` and renamed into place when
    finalized.  If ``out/<run id>`` is there already, finalized with this configuration, this is
    Dask rerunning a task whose result it lost with its worker: the bag is the result, it is kept.

    ``own_domain``: runs on other workers run at the same time, so a graph run claims a free ROS
    domain even if ``ROS_DOMAIN_ID`` names one (they cannot all have it)."""
    import os
    import tempfile

    from hdd_bench.analysis import METRIC_SIGNALS
    from hdd_bench.bags import BagError, read_run_bag
    out_path = Path(out)
    final = out_path / cfg.run_id
    t0 = time.perf_counter()
    cpu0 = time.process_time()
    timings: dict[str, float] = {}
    mark = [t0]

    def phase(name: str, until: float | None = None) -> None:
        """The wall time since the last mark goes to ``name``."""
        now = time.perf_counter() if until is None else until
        timings[name] = timings.get(name, 0.0) + now - mark[0]
        mark[0] = now

    def result(path: Path, status: str | None = None, samples: int | None = None, kept: RunBag | None = None,
               **extra) -> dict:
        if status is None:         # a bag this task did not write: its status is in the bag
            r = _result_of(path, cfg.run_id, t0, **extra)
        else:
            r = {"run_id": cfg.run_id, "status": status, "samples": int(samples), **extra}
        phase("other")
        if summary_threshold_m is not None:
            try:
                r["summary"] = run_summary(kept if kept is not None else path, summary_threshold_m)
            except BagError:
                pass               # the main process records it as unreadable, as for any bag
            phase("summarize")
        r["wall_s"] = time.perf_counter() - t0
        r["timings"] = timings
        r["cpu_s"] = time.process_time() - cpu0
        r["pid"] = os.getpid()
        r["worker"] = _worker_address()
        return r

    try:
        resolve_weights(cfg, out_path)
        weights_error = None
    except ConfigError as exc:
        weights_error = exc
    if final.exists():
        try:
            if read_run_bag(final, topics=set()).config.get("config_hash") == cfg.to_json()["config_hash"]:
                phase("config")
                return result(final, reused=True)
        except BagError:
            pass
        moved = _aside(final)
        print(f"{cfg.run_id}: {final} was not a finished bag of this run; moved to {moved.name}", file=sys.stderr)
    attempts = out_path / ATTEMPTS
    attempts.mkdir(parents=True, exist_ok=True)
    attempt = Path(tempfile.mkdtemp(prefix=f"{cfg.run_id}.{os.getpid()}.", dir=attempts))
    (attempt / "attempt.json").write_text(json.dumps(
        {"run_id": cfg.run_id, "pid": os.getpid(), "worker": _worker_address(), "started": time.time(),
         "samples_planned": cfg.samples}))
    bag_path = attempt / cfg.run_id
    keep = METRIC_SIGNALS if summary_threshold_m is not None else frozenset()
    phase("config")
    if weights_error is not None:
        not_run_bag(cfg, attempt, f"failed: not run: {weights_error}")
        res = None
        phase("write")
    elif mode == "direct":
        from hdd_bench.run import run_direct
        simulated = [None]

        def progress(_done, _total, _wall):
            simulated[0] = time.perf_counter()     # the last block is simulated; the rest is the recording's
        res = run_direct(cfg, bag_path, progress, keep=keep)
        if simulated[0] is not None:
            phase("simulate", simulated[0])
        phase("write")
    else:
        from hdd_bench.run.graph import GraphRunner
        if own_domain:
            os.environ.pop("ROS_DOMAIN_ID", None)
        with GraphRunner(mode, out_path / "logs" / cfg.run_id) as graph:
            res = graph.run(cfg, bag_path, keep=keep)
        phase("run")
    try:
        os.rename(bag_path, final)           # atomic: out/<run id> is whole or absent
    except OSError:                          # another attempt finished first (a duplicate): keep that one
        moved = _aside(bag_path, final)
        (attempt / "attempt.json").unlink()
        attempt.rmdir()
        print(f"{cfg.run_id}: another attempt finished first; this one is {moved}", file=sys.stderr)
        return result(final, reused=True)
    (attempt / "attempt.json").unlink()
    attempt.rmdir()
    if res is None:
        return result(final)
    # the run's own result: what its bag's status says, without reading the bag back
    return result(final, res.status, res.samples, res.kept)


def collect_attempts(out: Path) -> list[dict]:
    """The attempts under ``out/.attempts`` that never finished (their process died): each bag is
    recovered from its complete chunks where it can be and moved to ``out/<run id>.failed-N``."""
    from hdd_bench.bags import BagError, read_run_bag, recover_run_bag, unfinished_mcap
    attempts = Path(out) / ATTEMPTS
    found = []
    for d in sorted(attempts.iterdir()) if attempts.is_dir() else []:
        try:
            info = json.loads((d / "attempt.json").read_text())
        except (OSError, ValueError):
            info = {"run_id": d.name.split(".")[0]}
        rid = info["run_id"]
        entry = {"run_id": rid, "worker": info.get("worker"), "pid": info.get("pid"), "started": info.get("started"),
                 "samples_planned": info.get("samples_planned"), "samples_kept": 0, "moved_to": None}
        bag = d / rid
        if bag.exists():
            if unfinished_mcap(bag) is not None:
                try:
                    entry["samples_kept"] = recover_run_bag(bag)["samples"]
                except BagError as exc:
                    entry["recovery"] = str(exc)
            else:
                try:
                    entry["samples_kept"] = int(read_run_bag(bag, topics=set()).status.get("samples", 0) or 0)
                except BagError as exc:
                    entry["recovery"] = str(exc)
            n = 1
            while (Path(out) / f"{rid}.failed-{n}").exists():
                n += 1
            target = Path(out) / f"{rid}.failed-{n}"
            bag.rename(target)
            entry["moved_to"] = target.name
        for f in d.iterdir():
            f.unlink() if f.is_file() else None
        try:
            d.rmdir()
        except OSError:
            pass
        found.append(entry)
    try:
        attempts.rmdir()
    except OSError:
        pass
    return found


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


def run_tasks(cfgs: list, out: str, mode: str = "direct", after=None, own_domain: bool = False,
              summary_threshold_m: float | None = None) -> list[dict]:
    """Run ``cfgs`` one after another in this worker (one Dask task: :func:`run_task` for each);
    ``after`` only orders the task after the tasks of the training runs it loads.

    A run that raises does not stop the others: its entry is ``{"run_id": ..., "raised": "<type>: <why>"}``
    and the main process records it (:func:`failed_records`)."""
    results = []
    for cfg in cfgs:
        try:
            results.append(run_task(cfg, out, mode, own_domain=own_domain, summary_threshold_m=summary_threshold_m))
        except Exception as exc:  # noqa: BLE001 - one run's failure is its record, not its task's end
            results.append({"run_id": cfg.run_id, "raised": f"{type(exc).__name__}: {exc}"})
    return results


def failed_records(cfgs: list, out: Path, exc: BaseException, key: str) -> list[dict]:
    """The records of the runs of a Dask task that erred (its workers died, or the task of a
    training run it waits for did): a run whose bag is finished keeps that bag and its status (it
    ended before the worker died); every other run gets a bag saying why."""
    from dask.distributed import KilledWorker

    from hdd_bench.bags import BagError
    records = []
    for cfg in cfgs:
        final = out / cfg.run_id
        if (final / "metadata.yaml").exists():
            try:
                records.append(_result_of(final, cfg.run_id, time.perf_counter(), kept_after_death=True))
                continue
            except BagError:       # not a readable bag after all: recorded as failed below
                pass
        if isinstance(exc, KilledWorker) and getattr(exc, "task", key) == key:
            status = _death_status(cfg, out, exc)
        elif isinstance(exc, KilledWorker):
            status = f"failed: not run: the task it waits for, {exc.task}, killed its workers"
        else:
            status = f"failed: the run raised on its worker: {type(exc).__name__}: {exc}"
        records.append(_failed_record(cfg, out, status))
    return records


def _death_status(cfg, out: Path, exc) -> str:
    """Why a run of a task whose workers kept dying has no bag: it was running on the last worker
    that died, or it had not started there (queued on it, or after the run that was running)."""
    last = getattr(exc, "last_worker", None)
    who = getattr(last, "address", None) or "?"
    pid = getattr(last, "pid", None)
    who = f"{who}{f' (pid {pid})' if pid else ''}"
    started = False
    for a in (out / ATTEMPTS).glob(f"{cfg.run_id}.*/attempt.json"):
        try:
            started |= json.loads(a.read_text()).get("worker") == getattr(last, "address", None)
        except (OSError, ValueError):
            pass
    if started:
        return (f"failed: worker {who} died while running it "
                f"(Dask reran it {getattr(exc, 'allowed_failures', '?')} times)")
    # Dask fails every task queued on a dying worker as well as the one it ran
    return (f"failed: not run: worker {who} died with it in its queue, and Dask counts that as a "
            f"failure of its task (allowed-failures {getattr(exc, 'allowed_failures', '?')})")


def _failed_record(cfg, out: Path, status: str) -> dict:
    """A bag saying why (``status``) in the place of a run that has no finished bag (an unfinished
    folder there is moved aside; a finished bag is left alone); returns the run's record."""
    if not (out / cfg.run_id / "metadata.yaml").exists():
        if (out / cfg.run_id).exists():
            _aside(out / cfg.run_id)
        not_run_bag(cfg, out, status)
    return {"run_id": cfg.run_id, "status": status, "samples": 0, "wall_s": 0.0}


def task_groups(runs: list, slots: int, runs_per_task: int | None = None) -> list[list]:
    """The runs cut into Dask tasks: each drive's runs (one run-id tag) in their order, training
    run first, in tasks of at most ``runs_per_task`` consecutive runs.

    Each task costs Dask about 12 ms of CPU (scheduler and worker) whatever it runs, a fifth of a
    1 s run's own; a task of several runs shares it.  By default a task takes up to
    ``MAX_RUNS_PER_TASK`` runs, and fewer where the population would then have less than
    ``TASKS_PER_SLOT`` tasks per worker thread (``slots``), which keeps the last tasks short enough
    to balance the workers."""
    if runs_per_task is None:
        runs_per_task = min(MAX_RUNS_PER_TASK, -(-len(runs) // (TASKS_PER_SLOT * max(1, slots))))
    check_runs_per_task(runs_per_task)
    drives: dict[str, list] = {}
    for cfg in runs:
        drives.setdefault(tag_of(cfg.run_id), []).append(cfg)
    return [d[i:i + runs_per_task] for d in drives.values() for i in range(0, len(d), runs_per_task)]


def check_runs_per_task(runs_per_task: int | None) -> None:
    """Refuse a task size below one run (None: the default of :func:`task_groups`)."""
    if runs_per_task is not None and (not isinstance(runs_per_task, int) or runs_per_task < 1):
        raise ConfigError(f"runs_per_task (--runs-per-task) = {runs_per_task!r}: a task runs at least one run; "
                          "give a whole number, 1 or more")


def task_key(cfgs: list) -> str:
    """A task's Dask key: ``run-<run id>``, or ``runs-<first>..<last>`` for several runs."""
    return f"run-{cfgs[0].run_id}" if len(cfgs) == 1 else f"runs-{cfgs[0].run_id}..{cfgs[-1].run_id}"


def worker_deaths(events: list, attempts: list[dict], tasks: dict[str, list[str]] | None = None,
                  results: list[dict] = ()) -> list[dict]:
    """Unexpected worker removals from the scheduler's event log: for each, the run it was running
    (its interrupted attempt, with the pid that attempt recorded), the runs of its tasks it had
    finished (``finished``: bags kept, not rerun) and those it had not started (``queued``).

    ``tasks``: each Dask key's run ids (:func:`task_key`); without it a key ``run-<id>`` is one run.
    ``results``: the runs' results, whose ``reused`` or ``kept_after_death`` mark a finished bag kept."""
    tasks = tasks or {}
    kept = {r["run_id"] for r in results if r.get("reused") or r.get("kept_after_death")}
    out = []
    for stamp, msg in events:
        if not isinstance(msg, dict) or msg.get("action") != "remove-worker" or msg.get("expected"):
            continue
        addr = msg.get("worker")

        def runs_of(keys):
            ids = []
            for k in keys:
                k = str(k)
                ids += tasks.get(k) or ([k[len("run-"):]] if k.startswith("run-") else [])
            return sorted(ids)
        # Dask's processing tasks of a worker are the one it runs and those queued on it
        assigned = runs_of(msg.get("processing-tasks", ()))
        lost = runs_of(msg.get("lost-computed-tasks", ()))
        mine = [a for a in attempts if a.get("worker") == addr]
        pids = sorted({a["pid"] for a in mine if a.get("pid")})
        started = {a["run_id"] for a in mine}
        out.append({"worker": addr, "pid": pids[0] if len(pids) == 1 else (pids or None), "detected": stamp,
                    "running": [r for r in assigned if r in started],
                    "finished": [r for r in assigned if r not in started and r in kept],
                    "queued": [r for r in assigned if r not in started and r not in kept],
                    "results_lost_and_recomputed": lost})
    return out


def local_cluster(workers: int):
    """A Dask ``LocalCluster`` of ``workers`` single-threaded worker processes on 127.0.0.1 (the
    one :func:`execute` starts, and the benchmark's)."""
    from dask.distributed import LocalCluster
    return LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                        dashboard_address=None, silence_logs=40)


def execute(runs: list, out: Path, mode: str = "direct", workers: int = 1, scheduler: str | None = None,
            progress=None, deaths: list | None = None, summary_threshold_m: float | None = None,
            client=None, runs_per_task: int | None = None, tasks: dict | None = None) -> list[dict]:
    """Run every run; training runs before the runs that load them.

    ``workers = 1`` and no scheduler: one after another in this process.  Otherwise on Dask: a
    ``LocalCluster`` of ``workers`` single-threaded worker processes on 127.0.0.1, or the cluster
    at ``scheduler`` (its workers must see ``out`` at the same path).  A task runs several runs of
    one drive (:func:`task_groups`, ``runs_per_task``), and its runs' progress arrives together.
    A worker that dies while it runs a task: Dask reruns the task (up to
    ``distributed.scheduler.allowed-failures`` times), which keeps the bags its runs had finished;
    then the runs left are recorded as failed; either way the population goes on.  ``deaths``, if
    given, receives the scheduler's ``remove-worker`` events ``(time, message)``, and ``tasks``
    each task's key and run ids.  With ``summary_threshold_m``, each task also summarizes its runs
    for the summary (:func:`run_task`).  ``client``: a connected Dask client to submit to instead
    (left open).
    """
    progress = progress or (lambda result: None)
    results = []
    if scheduler is None and workers == 1 and client is None:
        for cfg in runs:
            results.append(run_task(cfg, str(out), mode, summary_threshold_m=summary_threshold_m))
            progress(results[-1])
        return results
    from dask.distributed import Client, as_completed
    cluster, own_client = None, client is None
    if client is None and scheduler is None:
        cluster = local_cluster(workers)
    if client is None:
        client = Client(scheduler or cluster)
    try:
        t_start = time.time()
        groups = task_groups(runs, sum(client.nthreads().values()) or workers, runs_per_task)
        futures, trainer, by_key = [], {}, {}
        for cfgs in groups:
            refs = {cfg.params["fxlms_ff"]["weights_from"] for cfg in cfgs if "fxlms_ff" in cfg.controllers}
            after = [trainer[r] for r in sorted(refs) if r in trainer]
            fut = client.submit(run_tasks, cfgs, str(out), mode, after=after, own_domain=True,
                                summary_threshold_m=summary_threshold_m, key=task_key(cfgs), pure=False)
            trainer.update({cfg.run_id: fut for cfg in cfgs if cfg.controller_set == "fxlmsad" and cfg.profile == "train"})
            futures.append(fut)
            by_key[fut.key] = cfgs
        if tasks is not None:
            tasks.update({k: [c.run_id for c in cfgs] for k, cfgs in by_key.items()})
        done = as_completed(futures)
        del futures, trainer           # a result gathered is released: a dying worker takes nothing done with it
        for fut in done:
            cfgs = by_key[fut.key]
            try:
                records = fut.result()
            except Exception as exc:   # noqa: BLE001 - one task's failure is its runs' records, not the population's end
                records = failed_records(cfgs, out, exc, fut.key)
            fut.release()
            del fut
            for cfg, r in zip(cfgs, records):
                if "raised" in r:
                    r = _failed_record(cfg, out, f"failed: the run raised on its worker: {r['raised']}")
                results.append(r)
                progress(r)
        if deaths is not None:
            try:
                deaths += [(t, m) for t, m in client.get_events("all") if t >= t_start - 1]
            except Exception as exc:  # noqa: BLE001 - the runs are recorded; the log is a bonus
                print(f"population: could not read the scheduler's events ({exc})", file=sys.stderr)
    finally:
        if own_client:
            client.close()
        if cluster is not None:
            cluster.close()
    return results


def run_population(path: Path, out: Path, mode: str = "direct", workers: int = 1, scheduler: str | None = None,
                   quiet: bool = False, resume: bool = False, runs_per_task: int | None = None) -> dict:
    """Validate, run, summarize (``summary.json`` with its ``population`` section) and report.

    With ``resume``, runs whose bag in ``out`` is finished and ok with the same configuration are
    kept; the rest (absent, unfinished, failed: moved to ``<run id>.failed-N``) run again.
    ``runs_per_task``: how many of a drive's runs a Dask task runs (default: :func:`task_groups`)."""
    t0 = time.perf_counter()
    check_runs_per_task(runs_per_task)
    pop = load_population(path)
    out = check_output_folder(Path(out))
    with OutputLock(out):
        return _run_population(pop, out, mode, workers, scheduler, quiet, resume, t0, runs_per_task)


def _run_population(pop, out: Path, mode: str, workers: int, scheduler: str | None, quiet: bool, resume: bool,
                    t0: float, runs_per_task: int | None = None) -> dict:
    earlier = collect_attempts(out) if out.exists() else []      # a population killed as a whole
    runs = pop.runs
    if resume:
        runs, kept = plan_resume(pop.runs, out) if out.exists() else (pop.runs, [])
        if not quiet:
            print(f"resume: {len(kept)} finished run(s) kept, {len(runs)} to run", file=sys.stderr)
    else:
        clash = [r.run_id for r in pop.runs if (out / r.run_id).exists()]
        if clash:
            raise ConfigError(f"{out}: bags {', '.join(clash[:3])}{' ...' if len(clash) > 3 else ''} exist already; "
                              "choose another --out, remove them, or add --resume to keep finished runs")
    if runs:
        check_disk(out, runs)
    out.mkdir(parents=True, exist_ok=True)
    for rid, profile, cset, reason in pop.refused:
        if resume and (out / rid / "metadata.yaml").exists():
            continue
        if (out / rid).exists():
            _aside(out / rid)
        not_run_bag({"run_id": rid, "profile": profile, "controller_set": cset}, out, f"failed: not run: {reason}")
    progress = None if quiet else PopulationProgress(len(runs))
    events: list = []
    tasks: dict = {}
    results = execute(runs, out, mode, workers, scheduler, progress, deaths=events,
                      summary_threshold_m=pop.spec.threshold_m, runs_per_task=runs_per_task, tasks=tasks)
    interrupted = collect_attempts(out)
    for cfg in runs:          # every run has its record, whatever happened to its task
        _failed_record(cfg, out, "failed: not run: its task ended without a bag")
    header = {**pop.header, "wall_s": {"population_runs": round(time.perf_counter() - t0, 1), "mode": mode,
                                        "workers": workers if scheduler is None else scheduler}}
    summary, statistics = summarize_population(out, header, pop.spec, results)
    reran = {}
    for a in interrupted:
        reran[a["run_id"]] = reran.get(a["run_id"], 0) + 1
    for rid, n in reran.items():
        if rid in summary["runs"]:
            summary["runs"][rid]["interrupted_attempts"] = n
    summary["population"] = {**pop.header["population"],
                             "statistics": statistics,
                             "drives_drawn": pop.drives,
                             "runs_this_invocation": sorted(r.run_id for r in runs),
                             "worker_deaths": worker_deaths(events, interrupted, tasks, results),
                             "interrupted_attempts": interrupted + [{**a, "earlier": True} for a in earlier]}
    write_atomically(out / "summary.json", json.dumps(summary, indent=1))
    from hdd_bench.reports import write_population_report
    write_population_report(out, summary)
    if not quiet:
        failed = sum(r["status"] != "ok" for r in results) + len(pop.refused)
        print(f"population: {len(results) + len(pop.refused)} runs, {failed} failed; {out / 'population.md'}",
              file=sys.stderr)
        for d in summary["population"]["worker_deaths"]:
            print(f"population: worker {d['worker']} (pid {d['pid']}) died running {', '.join(d['running']) or '-'}; "
                  "Dask reran them", file=sys.stderr)
    return summary


def summarize_population(out: Path, header: dict, spec: PopulationSpec, results: list[dict]) -> tuple[dict, dict]:
    """summary.json's runs (:func:`hdd_bench.campaigns.campaign.summarize`) and the statistics across drives
    (:func:`population_statistics`) of the bags in ``out``.  What the tasks of ``results`` summarized
    already (their ``summary``, :func:`run_summary`) is taken as it is: only the other bags (of
    earlier invocations, or unreadable in the worker) are read here."""
    read = {r["run_id"]: r["summary"] for r in results if "summary" in r and (Path(out) / r["run_id"]).is_dir()}
    summary = summarize(out, header, metrics={rid: v["metrics"] for rid, v in read.items()})
    statistics = population_statistics(summary["runs"], out, spec,
                                       off_track_of={rid: v["off_track"] for rid, v in read.items() if "off_track" in v})
    return summary, statistics


# ---- statistics across drives -------------------------------------------------------------------

def off_track(pes_m: np.ndarray, threshold_m: float) -> tuple[float, int]:
    """Fraction of samples with |PES| beyond ``threshold_m``, and the number of excursions (events:
    runs of consecutive samples beyond it)."""
    above = np.abs(np.asarray(pes_m)) > threshold_m
    if above.size == 0:
        return 0.0, 0
    starts = int(above[0]) + int(np.count_nonzero(above[1:] & ~above[:-1]))
    return float(np.mean(above)), starts


def _stats(values: list[float], worse: str = "higher") -> dict:
    """Mean, 3 sigma, worst and best of ``values`` across drives; ``worse`` says which way is worse
    (``higher`` for PES and time off track, ``lower`` for a reduction)."""
    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], dtype=float)
    if v.size == 0:
        return {"n": 0, "mean": None, "three_sigma": None, "worst": None, "best": None}
    hi, lo = float(np.max(v)), float(np.min(v))
    worst, best = (hi, lo) if worse == "higher" else (lo, hi)
    return {"n": int(v.size), "mean": float(np.mean(v)), "three_sigma": float(3 * np.std(v)), "worst": worst,
            "best": best}


def population_statistics(runs: dict, out: Path, spec: PopulationSpec, off_track_of: dict | None = None) -> dict:
    """Per profile and controller set, across the drawn drives (tags d###) and the sweep (s###).

    ``runs`` is summary.json's; the off-track figures are ``off_track_of[run id]`` (fraction,
    excursions) where given (the workers' :func:`run_summary`), else read from each run's PES in its
    bag in ``out``, one bag at a time."""
    given = off_track_of or {}
    from hdd_bench.analysis import window
    from hdd_bench.bags import read_run_bag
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
        if rid in given:
            frac, events = given[rid]
        else:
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
            "reduction_pct": _stats(g["reduction_pct"], worse="lower"),
            "off_track_fraction": _stats(g["off_track_fraction"]),
            "off_track_events": _stats([float(e) for e in ev]),
            # a drive whose controller could not run (refused as unstable, or failed) is a lost
            # drive: the yield counts every drawn drive
            "yield": float(np.sum(ev == 0) / (ev.size + len(g["failed"]))) if ev.size + len(g["failed"]) else None,
            "per_drive": {t: {"pes_rms_um": p, "reduction_pct": r, "off_track_fraction": f, "off_track_events": int(e)}
                          for t, p, r, f, e in zip(g["tags"], g["pes_rms_um"], g["reduction_pct"],
                                                   g["off_track_fraction"], g["off_track_events"])}}
    return out
