"""Campaigns run: every run of a campaign file (:mod:`hdd_bench.plans.campaign_file`) into its
bag under the output folder, training runs first, then ``summary.json`` and the report.

A frozen FxLMS run loads its training run's final weights just before it runs; a run that
fails is recorded with its status, and the campaign goes on (``bench.on_failure``).  With
resume, a finished bag of the same configuration is kept and an unfinished or failed one moved
aside.
"""
from __future__ import annotations

import json
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from hdd_bench.analysis import analyze_run, pair_reductions
from hdd_bench.bags import (
    BagError,
    OutputLock,
    RunBagWriter,
    RunStatus,
    bag_megabytes,
    check_disk,
    check_output_folder,
    output_store,
    read_run_bag,
    recover_run_bag,
    run_bag_folders,
    staged_store,
    unfinished_mcap,
)
from hdd_bench.core import load_yaml, sweep_values
from hdd_bench.plans import load_campaign, weights_ref
from hdd_bench.run import Bench, check_controller_cores, load_weights_from_bag
from hdd_common.lockstep import DEFAULT_WINDOW
from hdd_common.params import ConfigError


def resolve_weights(cfg, out: Path) -> None:
    """Load the final weights of the campaign run a frozen run names (just before it runs)."""
    ref = weights_ref(cfg)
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


def runs_to_run(runs: list, out: Path, resume: bool, quiet: bool = False) -> list:
    """The runs of ``runs`` to run into ``out``, before any runs.

    With ``resume``, those without a finished, ok bag of their configuration there
    (:func:`plan_resume`, which moves unfinished or failed bags aside; said on stderr unless
    ``quiet``); without, all of them, and a bag of any of them there already is refused.  Either
    way the disk must have room for the bags of those to run (:func:`hdd_bench.bags.check_disk`).
    """
    if resume:
        runs, kept = plan_resume(runs, out) if out.exists() else (runs, [])
        if not quiet:
            print(f"resume: {len(kept)} finished run(s) kept, {len(runs)} to run", file=sys.stderr)
    else:
        clash = [r.run_id for r in runs if (out / r.run_id).exists()]
        if clash:
            raise ConfigError(f"{out}: bags {', '.join(clash[:3])}{' ...' if len(clash) > 3 else ''} exist already; "
                              "choose another --out, remove them, or add --resume to keep finished runs")
    if runs:
        check_disk(out, runs)
    return runs


def run_campaign(path: Path, out: Path, quiet: bool = False, resume: bool = False, mode: str = "direct",
                 window: int = DEFAULT_WINDOW, controller_processes: str = "campaign", bench=None,
                 controllers: dict | None = None, live=None) -> dict:
    """Validate, run every run into ``out/<run id>``, write ``out/summary.json`` and the report.

    The runs go through a :class:`hdd_bench.run.session.Bench` in ``mode`` (or ``bench``, one of the
    caller's, whose graph is then reused, and whose ``controllers`` the campaign knows too).
    ``controllers``: declarations to use besides the registered ones, as :class:`Bench` takes.
    ``live``: a :class:`hdd_bench.run.LiveServer` every run is served on as it is recorded (not with ``bench``: its own).
    With ``resume``, runs whose bag is finished and ok with the same configuration are kept and
    skipped; an unfinished or failed bag is moved to ``<run id>.failed-N``.  ``out`` may be an
    object store's URL (``s3://bucket/prefix``, :class:`hdd_bench.bags.OutputStore`): the campaign
    runs in a local staging folder mirroring it, each bag uploaded whole as its run ends, the summary
    and report after them.

    Every run is validated first (a refusal raises ConfigError and nothing runs); a run that fails
    is recorded with its status, and the campaign goes on (``bench.on_failure``).  Returns the
    summary (``summary.json``).
    """
    store = output_store(out)
    if store is not None:         # an object store's URL: the campaign runs in a staging folder that mirrors it
        with store.staged() as local:
            return run_campaign(path, local, quiet, resume, mode, window, controller_processes, bench, controllers,
                                live)
    t0 = time.perf_counter()
    path = Path(path)
    extra = {**getattr(bench, "extra_controllers", {}), **(controllers or {})}
    header, runs = load_campaign(path, extra)
    out = Path(out)
    session = bench or Bench(mode, out, window, campaign=load_yaml(path), controller_processes=controller_processes,
                             where=str(path), controllers=extra, live=live)
    for cfg in runs:
        session.refuse_mode(cfg)         # before anything runs
    check_output_folder(out)
    with OutputLock(out):
        runs = runs_to_run(runs, out, resume, quiet)
        session.out = out
        runner = session.run_config
        store = staged_store(out)
        if store is not None:
            store.push(out)           # bags moved aside by resume

            def runner(cfg, progress, run=session.run_config):
                """A run, then its bag uploaded whole to the store."""
                res = run(cfg, progress=progress)
                store.push(out)
                return res
        if bench is None:
            with session:
                execute(runs, runner, out, quiet)
        else:
            execute(runs, runner, out, quiet)
        bags: dict = {}
        # this invocation only: with --resume, the kept runs' own wall times are in their bags
        header = {**header, "wall_s": {"campaign_runs": round(time.perf_counter() - t0, 1), "mode": session.mode}}
        summary = summarize(out, header, bags)
        write_atomically(out / "summary.json", json.dumps(summary, indent=1))
        # imported here: the report's figures bring matplotlib (0.6 s), and a population's worker,
        # which takes this module's run helpers, never writes a report
        from hdd_bench.reports import write_report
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


@dataclass
class _Kept:
    """What :func:`summarize` keeps of a bag for the campaign's open loop."""

    params: dict | None     # the parameters the bag recorded (None: not read, its metrics came from elsewhere)
    status: str | None      # the run's status


def _swept_values(out: Path, run_id: str, params: dict | None) -> dict:
    """A sweep point's values under their full keys, from its run id and the parameters its bag
    recorded (read here when its metrics came from elsewhere), so that the bags alone give them."""
    if params is None:
        try:
            params = read_run_bag(Path(out) / run_id, topics=set()).config.get("params") or {}
        except BagError:
            params = {}
    try:
        return sweep_values(run_id, params)
    except ValueError:        # a folder renamed by hand, not a sweep point's
        return {}


def summarize(out: Path, header: dict, bags_read: dict | None = None, metrics: dict | None = None) -> dict:
    """summary.json of the bags under ``out`` (read back from disk, not from memory).

    ``bags_read``, if given, receives the bags read, so the report need not read them again.
    ``metrics``, if given, holds :func:`hdd_bench.analysis.metrics.analyze_run` of some of those bags by run
    id, already read back from disk elsewhere (a population's workers): those are not read again.
    """
    from hdd_bench.analysis import OpenLoop
    metrics = metrics or {}
    runs = {}
    kept: dict[str, _Kept] = {}      # run id -> what is kept of its bag
    for d in run_bag_folders(out):
        if d.name in metrics:
            m = dict(metrics[d.name])
            kept[d.name] = _Kept(params=None, status=m.get("status"))     # the parameters are read below if needed
        else:
            try:
                bag = read_run_bag(d)
                m = analyze_run(bag)
            except (BagError, KeyError, TypeError) as exc:
                # a corrupt or foreign bag is listed with its reason, and the rest summarized
                text = (f"failed: unreadable bag: {exc}" if isinstance(exc, BagError) else
                        f"failed: unreadable bag: {d}: its record lacks what a run's has ({type(exc).__name__}: {exc})")
                runs[d.name] = {"bag": d.name, "status": text,
                                "run_status": RunStatus.of_record({"status": text}).to_json()}
                continue
            if bags_read is not None:      # the report reads them again otherwise; a population need not hold them
                bags_read[d.name] = bag
            kept[d.name] = _Kept(params=bag.config.get("params"), status=bag.status.get("status"))
        m["bag"] = d.name
        if "~" in d.name:
            m["sweep"] = _swept_values(out, d.name, kept[d.name].params)
        runs[d.name] = m
    pair_reductions(runs)
    # the open loop of the campaign's first drive, from the parameters its bag recorded
    first_id = next((k for k, v in kept.items() if v.status == "ok"), next(iter(kept), None))
    first = kept.get(first_id)
    if first is not None and first.params is None and first_id in metrics:
        try:
            first = _Kept(params=read_run_bag(Path(out) / first_id, topics=set()).config.get("params"),
                          status=first.status)
        except BagError:
            first = None
    open_loop = None
    if first is not None and first.params:
        p = first.params
        try:
            rep = OpenLoop(p["drive_plant"], p["servo"]).report()
            open_loop = {k: rep[k] for k in ("crossover_hz", "gain_margin_db", "phase_margin_deg", "stability_margin",
                                             "sensitivity_peak_db")}
        except (KeyError, ValueError):
            open_loop = None
    return {**header, "open_loop": open_loop, "runs": runs}
