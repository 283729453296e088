"""Campaigns: a YAML list of runs, every run validated before the first starts.

::

    campaign: default
    defaults:                 # every run inherits these
      drive: rigid_once
      bench: {seed: 1}
      params: {shaker: {washout_hz: 1.0}}
    runs:
      - profiles: [sine40, sine60]
        controllers: [fb]
      - profiles: [sine40]
        controllers: [fb]
        drive: literal
        tag: literal          # run id sine40_fb@literal

Run ids are ``<profile>_<controller set>`` , with ``@<tag>``
when a run entry carries a tag.

Frozen FxLMS runs (``fxlms``, ``fxlmsdob``) start from the final weights of the campaign's
``train_fxlmsad`` run with the same tag unless ``fxlms_ff.weights_from`` names another run or
a bag; runs are reordered so that every training run comes before the runs that load it.
"""
from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

from hdd_common.params import ConfigError

from hdd_bench import __version__
from hdd_bench.analysis import analyze_run, pair_reductions
from hdd_bench.bags import BagError, RunBagWriter, RunStatus, bag_megabytes, read_run_bag, recover_run_bag, unfinished_mcap
from hdd_bench.run import build_run, check_controller_cores, load_weights_from_bag
from hdd_bench.core import Catalogue, builtin_sets
from hdd_bench.reports import write_report
from hdd_bench.run import Bench
from hdd_bench.core import load_yaml
from hdd_bench.bags import OutputLock, check_disk, check_output_folder
from hdd_bench.core import run_id_of
from hdd_bench.core import config_hash

TOP_KEYS = {"campaign", "description", "defaults", "runs", "controller_sets", "external_controllers"}
DEFAULT_KEYS = {"drive", "bench", "params"}
RUN_KEYS = {"profiles", "controllers", "drive", "tag", "bench", "params"}


def check_keys(d: dict, allowed: set, where: str) -> None:
    if not isinstance(d, dict):
        raise ConfigError(f"{where}: expected a mapping, got {type(d).__name__}")
    extra = set(d) - allowed
    if extra:
        raise ConfigError(f"{where}: unknown key(s) {', '.join(sorted(extra))}; allowed: {', '.join(sorted(allowed))}")


def name_list(value, where: str) -> list[str]:
    if isinstance(value, str):
        return [value]
    if not isinstance(value, list) or not value or not all(isinstance(v, str) for v in value):
        raise ConfigError(f"{where}: expected a non-empty list of names, got {value!r}")
    return value


def load_campaign(path: Path, controllers: dict | None = None) -> tuple[dict, list]:
    """Parse and validate a campaign file; returns (header, [RunConfig]).  ``controllers``:
    declarations to use besides the registered ones (a launcher script's, as :class:`Bench` takes)."""
    path = Path(path)
    data = load_yaml(path)
    if isinstance(data, dict) and "population" in data:
        raise ConfigError(f"{path}: a population campaign (it has 'population:'); run it with "
                          f"hdd-bench population {path} --out DIR")
    check_keys(data, TOP_KEYS, str(path))
    if "runs" not in data:
        raise ConfigError(f"{path}: no 'runs' list; a campaign lists its runs under 'runs:'")
    defaults = data.get("defaults") or {}
    check_keys(defaults, DEFAULT_KEYS, f"{path}: defaults")
    if not isinstance(data["runs"], list) or not data["runs"]:
        raise ConfigError(f"{path}: 'runs' must be a non-empty list of run entries")
    catalogue = Catalogue.load(data, str(path), controllers)
    runs, seen = [], set()
    for i, entry in enumerate(data["runs"]):
        where = f"{path}: runs[{i}]"
        check_keys(entry, RUN_KEYS, where)
        for key in ("profiles", "controllers"):
            if key not in entry:
                raise ConfigError(f"{where}: missing '{key}'")
        tag = entry.get("tag")
        if tag is not None and (not isinstance(tag, str) or not tag.isidentifier()):
            raise ConfigError(f"{where}: tag {tag!r} must be a short identifier (letters, digits, _)")
        layers = []
        for src, label in ((defaults, "defaults"), (entry, f"runs[{i}]")):
            params = src.get("params") or {}
            if not isinstance(params, dict):
                raise ConfigError(f"{path}: {label}: params must map node names to parameters")
            layers.append((f"{path}: {label}: params", params))
        bench = {**(defaults.get("bench") or {}), **(entry.get("bench") or {})}
        drive = entry.get("drive", defaults.get("drive"))
        for profile in name_list(entry["profiles"], f"{where}: profiles"):
            for name in name_list(entry["controllers"], f"{where}: controllers"):
                cset = catalogue.get(name, f"{where}: controllers")
                rid = run_id_of(profile, name, tag)
                if rid in seen:
                    raise ConfigError(f"{where}: run {rid} appears twice; give one of them a tag")
                seen.add(rid)
                run_layers = layers
                if cset.weights_from_run:
                    train = cset.weights_from_run + (f"@{tag}" if tag else "")
                    run_layers = [(f"controller set {name}: loads the weights of {train}",
                                   {"fxlms_ff": {"weights_from": train}})] + layers
                try:
                    runs.append(build_run(profile, cset, drive=drive, layers=run_layers, bench=bench, run_id=rid,
                                          weights_loader=_defer_run_ids, catalogue=catalogue))
                except ConfigError as exc:
                    raise ConfigError(f"{where} ({rid}): {exc}") from None
    runs = order_by_weights(runs, path)
    header = {"campaign": data.get("campaign", path.stem), "description": data.get("description", ""),
              "config_hash": config_hash([r.to_json() for r in runs]), "version": __version__}
    return header, runs


def frozen_sets() -> set[str]:
    """The shipped sets whose runs load a campaign run's trained weights."""
    return {n for n, s in builtin_sets().items() if s.weights_from_run}


def _weights_ref(cfg) -> str:
    return cfg.params["fxlms_ff"]["weights_from"] if "fxlms_ff" in cfg.controllers else ""


def _defer_run_ids(ref: str):
    """At validation, a run id is resolved later (its bag does not exist yet); a bag path now."""
    return load_weights_from_bag(ref) if "/" in ref else None


def order_by_weights(runs: list, path: Path) -> list:
    """Every run whose weights another run loads goes first (stable otherwise)."""
    ids = {r.run_id for r in runs}
    needed = set()
    for r in runs:
        ref = _weights_ref(r)
        if ref and "/" not in ref:
            if ref not in ids:
                raise ConfigError(f"{path}: run {r.run_id} loads its FxLMS weights from run {ref!r}, which this "
                                  f"campaign does not have; add 'profiles: [train], controllers: [fxlmsad]' with "
                                  f"the same tag, or set fxlms_ff.weights_from to a bag directory")
            if _weights_ref(next(x for x in runs if x.run_id == ref)):
                raise ConfigError(f"{path}: run {ref} (the weights of {r.run_id}) itself loads weights; "
                                  f"train from zero weights (controllers: fxlmsad)")
            needed.add(ref)
    return [r for r in runs if r.run_id in needed] + [r for r in runs if r.run_id not in needed]


def resolve_weights(cfg, out: Path) -> None:
    """Load the final weights of the campaign run a frozen run names (just before it runs)."""
    ref = _weights_ref(cfg)
    if not ref or "/" in ref or cfg.params["fxlms_ff"]["weights"]:
        return
    w = load_weights_from_bag(str(out / ref))
    if len(w) != cfg.params["fxlms_ff"]["taps"]:
        raise ConfigError(f"{cfg.run_id}: {len(w)} weights from {ref}, but taps = {cfg.params['fxlms_ff']['taps']}")
    cfg.params["fxlms_ff"]["weights"] = [float(v) for v in w]
    cfg.pending.pop("fxlms_ff", None)
    check_controller_cores(cfg)


class Progress:
    """One status line per run on stderr: run i of n, simulated time, real-time factor, ETA."""

    def __init__(self, n_runs: int, total_sim_s: float, stream=sys.stderr):
        self.n, self.total = n_runs, total_sim_s
        self.done_sim = 0.0
        self.done_wall = 0.0          # wall time of the runs finished
        self.t0 = time.perf_counter()
        self.stream = stream
        self.tty = stream.isatty()
        self.last_line = 0.0

    def __call__(self, i: int, run_id: str, sim_s: float, run_sim_s: float, wall_s: float, final=False,
                 bag: Path | None = None):
        rtf = sim_s / wall_s if wall_s > 0 else 0.0
        # the campaign's pace so far, this run's wall time included
        elapsed = max(time.perf_counter() - self.t0, self.done_wall + wall_s)
        done = self.done_sim + sim_s
        eta = elapsed / done * (self.total - done) if done > 0 else 0.0
        size = f", bag {bag_megabytes(bag):,.0f} MB" if bag is not None else ""
        line = (f"[{i}/{self.n}] {run_id}: {sim_s:.2f}/{run_sim_s:.2f} s simulated, {rtf:.2f}x real time{size}, "
                f"campaign ETA {duration_text(eta)}")
        if self.tty and not final:
            self.stream.write("\r" + line.ljust(100))
        elif not final and time.perf_counter() - self.last_line > 2.0:   # a log, not a terminal: a line now and then
            self.last_line = time.perf_counter()
            self.stream.write(line + "\n")
        elif final:
            self.stream.write(("\r" if self.tty else "") + line.ljust(100) + "\n")
        self.stream.flush()


def duration_text(seconds: float) -> str:
    """``42 s``, ``3 min 20 s``, ``5 h 07 min``, ``12 d 3 h``: a long run's ETA as a person reads it."""
    s = int(round(max(0.0, seconds)))
    if s < 60:
        return f"{s} s"
    if s < 3600:
        return f"{s // 60} min {s % 60:02d} s"
    if s < 86400:
        return f"{s // 3600} h {s % 3600 // 60:02d} min"
    return f"{s // 86400} d {s % 86400 // 3600} h"


def _finished(path: Path, cfg) -> bool | None:
    """True: a finished, ok bag of this very configuration; False: unfinished or failed; None: another config."""
    try:
        bag = read_run_bag(path)
    except BagError:
        return False
    if bag.config.get("config_hash") != cfg.to_json()["config_hash"]:
        return None
    return bag.status.get("status") == "ok"


def plan_resume(runs: list, out: Path) -> tuple[list, list]:
    """Split runs into (to run, already done); unfinished bags are moved aside, never deleted."""
    todo, done = [], []
    for cfg in runs:
        path = out / cfg.run_id
        if not path.exists():
            todo.append(cfg)
            continue
        if unfinished_mcap(path) is not None:
            # the bench was killed while writing it: rebuild what its complete chunks hold, then move it aside
            try:
                recover_run_bag(path)
            except BagError as exc:
                print(f"resume: {exc}", file=sys.stderr)
        state = _finished(path, cfg)
        if state is None:
            raise ConfigError(f"{path}: exists with another configuration than the campaign's run {cfg.run_id}; "
                              f"resume only continues the same campaign (choose another --out)")
        if state:
            done.append(cfg)
        else:
            n = 1
            while path.with_name(f"{path.name}.failed-{n}").exists():
                n += 1
            path.rename(path.with_name(f"{path.name}.failed-{n}"))
            todo.append(cfg)
    return todo, done


def run_campaign(path: Path, out: Path, quiet: bool = False, resume: bool = False, mode: str = "direct",
                 window: int = 16, controller_processes: str = "campaign", bench=None,
                 controllers: dict | None = None) -> dict:
    """Validate, run every run into ``out/<run id>``, write ``out/summary.json`` and the report.

    The runs go through a :class:`hdd_bench.run.session.Bench` in ``mode`` (or ``bench``, one of the
    caller's, whose graph is then reused, and whose ``controllers`` the campaign knows too).
    ``controllers``: declarations to use besides the registered ones, as :class:`Bench` takes.
    With ``resume``, runs whose bag is finished and ok with the same configuration are kept and
    skipped; an unfinished or failed bag is moved to ``<run id>.failed-N``.

    Every run is validated first (a refusal raises ConfigError and nothing runs); a run that fails
    is recorded with its status, and the campaign goes on (``bench.on_failure``).  Returns the
    summary (``summary.json``).
    """
    t0 = time.perf_counter()
    path = Path(path)
    extra = {**getattr(bench, "extra_controllers", {}), **(controllers or {})}
    header, runs = load_campaign(path, extra)
    out = Path(out)
    session = bench or Bench(mode, out, window, campaign=load_yaml(path), controller_processes=controller_processes,
                             where=str(path), controllers=extra)
    for cfg in runs:
        session.refuse_mode(cfg)         # before anything runs
    check_output_folder(out)
    with OutputLock(out):
        if resume:
            runs, done = plan_resume(runs, out) if out.exists() else (runs, [])
            if done and not quiet:
                print(f"resume: {len(done)} finished run(s) kept, {len(runs)} to run", file=sys.stderr)
        else:
            clash = [r.run_id for r in runs if (out / r.run_id).exists()]
            if clash:
                raise ConfigError(f"{out}: bags {', '.join(clash[:3])}{' ...' if len(clash) > 3 else ''} exist "
                                  "already; choose another --out, remove them, or add --resume to keep finished runs")
        if runs:
            check_disk(out, runs)
        session.out = out
        if bench is None:
            with session:
                execute(runs, session.run_config, out, quiet)
        else:
            execute(runs, session.run_config, out, quiet)
        bags: dict = {}
        # this invocation only: with --resume, the kept runs' own wall times are in their bags
        header = {**header, "wall_s": {"campaign_runs": round(time.perf_counter() - t0, 1), "mode": session.mode}}
        summary = summarize(out, header, bags)
        write_atomically(out / "summary.json", json.dumps(summary, indent=1))
        try:
            write_report(out, bags, log=None if quiet else print)
        except OSError as exc:        # a full disk: the bags and summary.json are the record
            print(f"report not written: {exc.strerror}; rerun `hdd-bench report {out}` once there is room",
                  file=sys.stderr)
    return summary


def write_atomically(path: Path, text: str) -> None:
    """Write a whole file or leave the old one: a full disk never leaves half a summary, and a
    power cut after it returns leaves the new one (its contents synced before the rename, the
    folder's entry after)."""
    from hdd_bench.bags import fsync_path
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        tmp.write_text(text)
        fsync_path(tmp)
        os.replace(tmp, path)
        fsync_path(path.parent, directory=True)
    finally:
        tmp.unlink(missing_ok=True)


def execute(runs: list, runner, out: Path, quiet: bool) -> dict:
    """Run each run with ``runner(cfg, progress)`` (into ``out/<run id>``), reporting progress."""
    progress = Progress(len(runs), sum(r.bench["duration_s"] for r in runs))
    results = {}
    stopped_by = None
    for i, cfg in enumerate(runs, 1):
        sim_total = cfg.samples * cfg.ts
        if stopped_by is not None:
            not_run_bag(cfg, out, f"failed: not run: {stopped_by}")
            continue

        def cb(done, n, wall, i=i, cfg=cfg):
            if not quiet:
                progress(i, cfg.run_id, done * cfg.ts, sim_total, wall, bag=out / cfg.run_id)
        try:
            resolve_weights(cfg, out)
        except ConfigError as exc:
            # the training run failed: this run cannot start; its bag records why, and the campaign goes on
            print(f"  {cfg.run_id}: {not_run_bag(cfg, out, f'failed: not run: {exc}')}", file=sys.stderr)
            progress.done_sim += sim_total
            continue
        res = runner(cfg, progress=cb)
        if not quiet:
            progress(i, cfg.run_id, res.samples * cfg.ts, sim_total, res.wall_s, final=True)
            if res.status != "ok":
                print(f"  {cfg.run_id}: {res.status}", file=sys.stderr)
        progress.done_sim += sim_total
        progress.done_wall += res.wall_s
        results[cfg.run_id] = res
        if res.status.startswith("failed: disk full"):
            # every later bag would fail the same way: record them as not run, while there is room
            stopped_by = f"the disk filled during {cfg.run_id}"
        elif res.status != "ok" and cfg.bench["on_failure"] == "stop":
            stopped_by = f"the campaign stopped after {cfg.run_id} failed (bench.on_failure: stop)"
    return results


def not_run_bag(cfg, out: Path, status: str) -> str:
    """A bag for a run that could not start, so the campaign folder records why; returns ``status``.

    ``cfg`` is the run's RunConfig, or (a run refused before one could be built) a dict with at
    least its run_id, profile and controller_set."""
    config = cfg.to_json() if hasattr(cfg, "to_json") else {"controllers": [], "params": {}, **cfg}
    RunBagWriter(out / config["run_id"], [], {**config, "topics": [], "samples": 0}).close(
        {"status": status, "samples": 0, "sim_time_s": 0.0})
    return status


def summarize(out: Path, header: dict, bags_read: dict | None = None, metrics: dict | None = None) -> dict:
    """summary.json of the bags under ``out`` (read back from disk, not from memory).

    ``bags_read``, if given, receives the bags read, so the report need not read them again.
    ``metrics``, if given, holds :func:`hdd_bench.analysis.metrics.analyze_run` of some of those bags by run
    id, already read back from disk elsewhere (a population's workers): those are not read again.
    """
    from hdd_bench.analysis import OpenLoop
    metrics = metrics or {}
    runs = {}
    meta = {}          # run id -> (controller set, parameters, status): what is kept of each bag
    for d in sorted(p for p in Path(out).iterdir() if (p / "metadata.yaml").exists() and ".failed-" not in p.name
                    and p.name != "logs"):
        if d.name in metrics:
            m = dict(metrics[d.name])
            meta[d.name] = (None, None, m.get("status"))     # the parameters are read below if needed
        else:
            try:
                bag = read_run_bag(d)
            except BagError as exc:
                text = f"failed: unreadable bag: {exc}"
                runs[d.name] = {"bag": d.name, "status": text,
                                "run_status": RunStatus.of_record({"status": text}).to_json()}
                continue
            if bags_read is not None:      # the report reads them again otherwise; a population need not hold them
                bags_read[d.name] = bag
            meta[d.name] = (bag.config["controller_set"], bag.config.get("params"), bag.status.get("status"))
            m = analyze_run(bag)
        m["bag"] = d.name
        runs[d.name] = m
    pair_reductions(runs)
    # the open loop of the campaign's first drive, from the parameters its bag recorded
    first_id = next((k for k, v in meta.items() if v[2] == "ok"), next(iter(meta), None))
    first = meta.get(first_id)
    if first is not None and first[1] is None and first_id in metrics:
        try:
            first = (None, read_run_bag(Path(out) / first_id, topics=set()).config.get("params"), first[2])
        except BagError:
            first = None
    open_loop = None
    if first is not None and first[1]:
        p = first[1]
        try:
            rep = OpenLoop(p["drive_plant"], p["servo"]).report()
            open_loop = {k: rep[k] for k in ("crossover_hz", "gain_margin_db", "phase_margin_deg", "stability_margin",
                                             "sensitivity_peak_db")}
        except (KeyError, ValueError):
            open_loop = None
    return {**header, "open_loop": open_loop, "runs": runs}
