"""``hdd-bench``: the bench's command line.

Subcommands: ``loop`` (open loop and margins), ``iir-design`` and ``dob-design`` (the
controllers the bench designs, with their plots), ``run`` (one run to a bag),
``campaign`` (a YAML list of runs, summary.json and a report), ``analyze``
(metrics of bags), ``report`` (the report of any folder of run bags), ``replay`` (a bag back onto the
ROS graph), ``config`` (which config folder is read, and why), ``params``
(default parameter files and the tables of docs/ from the schemas).  The results they print as
text are :mod:`hdd_bench.reports.tables`'s.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from hdd_common.env import localhost_env
from hdd_common.lockstep import DEFAULT_WINDOW

# The graph stays on loopback unless the user asks otherwise (before any rclpy context); BLAS is
# on one thread from the package's import (hdd_bench/__init__.py).
localhost_env()

from hdd_bench.bags import BagError
from hdd_bench.cli.errors import user_errors
from hdd_bench.core import MODES
from hdd_bench.reports import generated_blocks, write_docs
from hdd_common.params import ConfigError, render_yaml


def _parse_set(items: list[str]) -> dict[str, dict]:
    """``node.key=value`` (value parsed as YAML) -> {node: {key: value}}."""
    import yaml

    from hdd_bench.core import YamlLoader
    out: dict[str, dict] = {}
    for item in items or []:
        if "=" not in item or "." not in item.split("=", 1)[0]:
            raise ConfigError(f"--set {item!r}: expected node.parameter=value, e.g. drive_plant.pes.noise_rms_m=5e-8")
        key, value = item.split("=", 1)
        node, param = key.split(".", 1)
        try:
            # the campaign files' loader, so 1e-6 is a number here as well
            out.setdefault(node, {})[param] = yaml.load(value, Loader=YamlLoader)
        except yaml.YAMLError:
            raise ConfigError(f"--set {item!r}: the value is not valid YAML") from None
    return out


def _layers(args) -> list:
    from hdd_bench.run import load_param_file
    layers = [(str(f), load_param_file(Path(f))) for f in (args.params or [])]
    if getattr(args, "set", None):
        layers.append(("--set", _parse_set(args.set)))
    return layers


def cmd_loop(args) -> int:
    if args.controllers or args.export or args.campaign:
        return cmd_set_loop(args)
    from hdd_bench.analysis import OpenLoop
    from hdd_bench.reports import bode_open_loop
    from hdd_bench.run import build_run
    cfg = build_run("sine100", "fb", drive=args.drive, layers=_layers(args))
    ol = OpenLoop(cfg.params["drive_plant"], cfg.params["servo"])
    rep = ol.report()
    drive = cfg.bench["drive"]
    png = Path(args.plot or f"bags/loop/open_loop_{Path(drive).stem}.png")
    bode_open_loop({Path(drive).stem: (ol, rep)}, png)
    rep["bode_png"] = str(png)
    if args.json:
        print(json.dumps(rep, indent=1))
    else:
        from hdd_bench.reports import open_loop_lines
        _print_lines(open_loop_lines(rep, drive, png))
    return 0


def cmd_set_loop(args) -> int:
    """``loop --controllers SET``: the linear loop of any set, from the controllers' declared models."""
    from hdd_bench.analysis import LinearLoop, loop_report
    from hdd_bench.core import Catalogue, campaign_file, load_yaml
    from hdd_bench.reports import loop_figure, set_loop_lines
    from hdd_bench.run import build_run
    where = campaign_file(args.campaign) if args.campaign else None
    catalogue = Catalogue.load(load_yaml(where) if where else None, str(where or ""))
    label = args.controllers or "fb"
    cfg = build_run(args.profile, label, drive=args.drive, layers=_layers(args), catalogue=catalogue,
                    weights_loader=lambda ref: None)
    notes = [f"{n} is left out: its parameters are completed just before a campaign's run ({what})"
             for n, what in cfg.pending.items()]
    specs = {n: s for n, s in cfg.specs.items() if n not in cfg.pending}
    loop = LinearLoop(cfg.params, specs)
    fb = build_run(args.profile, "fb", drive=args.drive, layers=_layers(args), catalogue=catalogue)
    baseline = LinearLoop(fb.params, fb.specs)
    rep = loop_report(loop, baseline, _report_frequencies(cfg.params["shaker"]))
    drive = Path(cfg.bench["drive"]).stem
    safe = label.replace("+", "_")
    png = Path(args.plot or f"bags/loop/loop_{safe}_{drive}.png")
    loops = {label: loop} if label == "fb" else {label: loop, "fb": baseline}
    loop_figure(loops, png, f"linear loop of {label} ({', '.join(specs)}), drive {drive}, profile {args.profile}")
    exported = [str(loop.export(Path(e))) for e in (args.export or [])]
    rep.update({"set": label, "drive": cfg.bench["drive"], "profile": args.profile, "figure": str(png),
                "exported": exported, "notes": notes})
    if args.json:
        print(json.dumps(rep, indent=1))
    else:
        _print_lines(set_loop_lines(rep, label, cfg.bench["drive"], png, notes, exported))
    return 0 if rep["stable"] else 1


def _report_frequencies(shaker: dict) -> tuple[float, ...]:
    """Where ``loop --controllers`` quotes the closed-form reduction: the runout's harmonics for a
    runout profile, else 40, 60, 100 and 200 Hz and a sine profile's own frequency."""
    if shaker["profile.kind"] == "runout":
        return tuple(n * shaker["profile.spindle_hz"] for n in range(1, len(shaker["profile.runout_amplitudes_m"]) + 1))
    extra = {shaker["profile.freq_hz"]} if shaker["profile.kind"] in ("sine", "quiet_then_sine") else set()
    return tuple(sorted({40.0, 60.0, 100.0, 200.0} | extra))


def _print_lines(lines: list[str]) -> None:
    """Print a result's lines (:mod:`hdd_bench.reports.tables` makes them)."""
    for line in lines:
        print(line)


def cmd_iir_design(args) -> int:
    import numpy as np

    from hdd_bench.reports import frequency_response_with_phase
    from hdd_bench.run import build_run
    from hdd_controllers.feedforward import design_iir, g_ref
    cfg = build_run("sine100", "iir", drive=args.drive, layers=_layers(args))
    ff, drive = cfg.params["iir_ff"], cfg.params["drive_plant"]
    d = design_iir(drive, ff["sample_time_s"], ff["fit_low_hz"], ff["fit_high_hz"])
    f = np.geomspace(5.0, 0.45 / ff["sample_time_s"], 400)
    zinv = np.exp(-2j * np.pi * f * ff["sample_time_s"])
    disc = np.polyval(d.b[::-1], zinv) / np.polyval(d.a[::-1], zinv)
    png = Path(args.plot or f"bags/loop/iir_design_{Path(cfg.bench['drive']).stem}.png")
    frequency_response_with_phase({"G_ref (eq. 3.1)": (f, g_ref(drive, f)), "3rd-order IIR, bilinear": (f, disc)},
                                  "feedforward [V/(rad/s^2)]",
                                  f"G_ref and its IIR fit, {d.f_lo:g}-{d.f_hi:g} Hz ({cfg.bench['drive']})", png,
                                  band=(d.f_lo, d.f_hi))
    out = {"drive": cfg.bench["drive"], "band_hz": [d.f_lo, d.f_hi], "num_s": d.num.tolist(), "den_s": d.den.tolist(),
           "b_z": d.b.tolist(), "a_z": d.a.tolist(), "poles_hz": (np.roots(d.den) / (2 * np.pi)).tolist(),
           "max_mag_err_db": d.max_mag_err_db, "rms_mag_err_db": d.rms_mag_err_db,
           "max_phase_err_deg": d.max_phase_err_deg, "plot": str(png)}
    if args.json:
        print(json.dumps(out, indent=1, default=str))
    else:
        from hdd_bench.reports import iir_design_lines
        _print_lines(iir_design_lines(d, out["drive"], png))
    return 0


def _q_list(text: str) -> list[float]:
    try:
        return [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise ConfigError(f"--q-hz {text!r}: give cut-offs in Hz separated by commas, e.g. 5000,2500,1000") from None


def cmd_dob_robust(args) -> int:
    """``dob-design --population FILE``: the Q cut-off that keeps every drawn drive stable."""
    from hdd_bench.reports import observer_tradeoff, robust_observer_lines
    from hdd_bench.studies import DEFAULT_Q_HZ, robust_design
    if args.drive or args.params or args.set:
        raise ConfigError("dob-design --population: the drives come from the population file; "
                          "drop --drive/--params/--set (put values in the file's defaults or population.fixed)")
    qs = _q_list(args.q_hz) if args.q_hz else list(DEFAULT_Q_HZ)
    progress = None if args.json else (lambda i, n: print(f"\r  drive {i}/{n}", end="" if i < n else "\n",
                                                          file=sys.stderr, flush=True))
    r = robust_design(Path(args.population), qs, args.min_stability_margin, args.min_phase_margin_deg,
                      progress=progress)
    png = Path(args.plot or f"bags/loop/dob_robust_{Path(args.population).stem}.png")
    observer_tradeoff(r, png)
    out = {**r.to_dict(), "plot": str(png)}
    if args.json:
        print(json.dumps(out, indent=1))
        return 0
    _print_lines(robust_observer_lines(r, args.population, png))
    return 0


def cmd_dob_design(args) -> int:
    if args.population:
        return cmd_dob_robust(args)
    for flag, value in (("--q-hz", args.q_hz), ("--plot", args.plot)):
        if value:
            raise ConfigError(f"dob-design {flag} is for the population design: add --population FILE")
    from hdd_bench.analysis import open_loop_reports
    from hdd_bench.reports import draw_observer_figures, observer_design_lines
    from hdd_bench.run import build_run, loop_verdict
    from hdd_controllers.designs import observer_design
    cfg = build_run("sine100", args.set_name, drive=args.drive, layers=_layers(args))
    obs = cfg.params["disturbance_observer"]
    d = observer_design(cfg.params)
    figs = draw_observer_figures({f"Q {obs['q_cutoff_hz']:g} Hz": cfg.params}, Path(args.plot_dir),
                                 Path(cfg.bench["drive"]).stem)
    reports = {label: rep for label, (_, rep) in open_loop_reports(cfg.params).items()}
    verdict = loop_verdict(cfg)
    out = {"drive": cfg.bench["drive"], **d.summary(), "q_cutoff_hz": obs["q_cutoff_hz"],
           "extra_delay_s": obs["extra_delay_s"], "delay_includes_hold": obs["delay_includes_hold"],
           "inverse_b": d.inv_b.tolist(), "inverse_a": d.inv_a.tolist(),
           "open_loop": reports,
           "linear_loop_stable": verdict.stable, "closed_loop_max_pole_radius": verdict.radius,
           "closed_loop_max_pole_hz": verdict.freq_hz,
           "plots": [str(p) for p in figs.values()]}
    if args.json:
        print(json.dumps(out, indent=1))
        return 0
    _print_lines(observer_design_lines(out["drive"], obs, d, reports, verdict.stable,
                                       f"the declared models' {verdict.words()}", list(figs.values())))
    return 0


class _NoLive:
    """No live server (no --live): what :func:`_live` gives then."""

    def __enter__(self):
        return None

    def __exit__(self, *exc):
        return False


def _live(args):
    """``--live [PORT]``: a :class:`hdd_bench.run.LiveServer` as a context manager (served until
    the command ends); without it, None.  ``--live-wait``: the runs start once a viewer subscribed
    to /drive/pes."""
    if getattr(args, "live", None) is None:
        return _NoLive()
    from hdd_bench.run import LiveServer
    try:
        live = LiveServer(port=args.live, host=args.live_host, rate_hz=args.live_rate)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    print(f"hdd-bench: live on {live.url} (Foxglove or Lichtblick: Open connection, Foxglove WebSocket; "
          "layout config/foxglove/hdd_bench_layout.json)", file=sys.stderr)
    if args.live_wait:
        print("hdd-bench: waiting for a viewer to subscribe to /drive/pes (Ctrl-C to stop)", file=sys.stderr)
        live.wait_for_subscriber("/drive/pes")
    return live


def cmd_run(args) -> int:
    with _live(args) as live:
        return _run(args, live)


def _run(args, live) -> int:
    from hdd_bench.analysis import analyze_run
    from hdd_bench.bags import is_store_url, read_run_bag
    from hdd_bench.run import Bench, build_run
    from hdd_common.params import ConfigError
    if is_store_url(args.out):        # not a local folder named "s3:"
        raise ConfigError(f"--out {args.out}: `hdd-bench run` writes its bag to a local folder; give one, or run it "
                          "as a campaign (`hdd-bench campaign FILE --out URL`), which writes to an object store")
    bench = {"seed": args.seed} if args.seed is not None else {}
    if args.duration is not None:
        bench["duration_s"] = args.duration
    session = Bench(args.mode, Path(args.out), window=args.window, live=live)
    from hdd_bench.core import resolve_controllers
    controllers = resolve_controllers(args.controllers, session.catalogue, "--controllers")
    cfg = build_run(args.profile, controllers, drive=args.drive, layers=_layers(args), bench=bench,
                    catalogue=session.catalogue)
    session.refuse_mode(cfg)
    from hdd_bench.bags import OutputLock, check_disk, check_output_folder, taken_back_if_refused
    from hdd_bench.campaigns import Progress
    with taken_back_if_refused(Path(args.out)):
        path = check_output_folder(Path(args.out)) / cfg.run_id
        if path.exists():
            raise ConfigError(f"{path} exists already; choose another --out or remove it")
        bar = Progress(1, cfg.samples * cfg.ts)

        def progress(done, n, wall):
            bar(1, cfg.run_id, done * cfg.ts, n * cfg.ts, wall, bag=path)
        with OutputLock(Path(args.out)):
            check_disk(Path(args.out), [cfg])
            with session:
                res = session.run_config(cfg, progress=progress)
    bar(1, cfg.run_id, res.samples * cfg.ts, cfg.samples * cfg.ts, res.wall_s, final=True)
    m = analyze_run(read_run_bag(path))        # its wall_s is the one the bag records
    m["bag"] = str(path)
    if args.json:
        print(json.dumps(m, indent=1))
    else:
        from hdd_bench.reports import run_lines
        _print_lines(run_lines(cfg, path, m.get("wall_s") or res.wall_s, res.samples, m))
    return 0 if m["status"] == "ok" else 1


def controllers_listing(campaign: Path | None = None) -> dict:
    """What ``hdd-bench controllers --json`` prints: every controller and every set, with where
    each was declared."""
    from hdd_bench.core import Catalogue, load_yaml
    data = load_yaml(campaign) if campaign else None
    cat = Catalogue.load(data, str(campaign) if campaign else "")
    ctrl = {}
    for name, s in cat.specs.items():
        ctrl[name] = {"description": s.description, "source": s.source,
                      "inputs": [{"signal": i.signal, "lag": i.lag} for i in s.inputs],
                      "command": s.command, "command_topic": s.command_topic,
                      "update_period_s": s.schema["update_period_s"].default
                      if any(p.name == "update_period_s" for p in s.schema.params) else "every sample",
                      "compiled": s.compiled, "external": s.external, "in_loop": s.in_loop, "required": s.required,
                      "designed_by_bench": s.design is not None, "linear_model": s.linear_model is not None,
                      "parameters": [p.name for p in s.schema.params]}
    sets = {name: {"controllers": list(c.controllers), "params": c.params, "description": c.description,
                   "weights_from_run": c.weights_from_run, "source": c.source} for name, c in cat.sets.items()}
    from hdd_common.wiring import readable_signals
    return {"controllers": ctrl, "controller_sets": sets,
            "readable_signals": readable_signals({s.command for s in cat.specs.values()})}


def cmd_controllers(args) -> int:
    from hdd_bench.core import campaign_file
    listing = controllers_listing(campaign_file(args.campaign) if args.campaign else None)
    if args.json:
        print(json.dumps(listing, indent=1, default=str))
        return 0
    from hdd_bench.reports import controllers_lines
    _print_lines(controllers_lines(listing, args.campaign))
    return 0


def cmd_campaign(args) -> int:
    import contextlib

    from hdd_bench.bags import output_path, taken_back_if_refused
    from hdd_bench.campaigns import run_campaign
    from hdd_bench.core import campaign_file
    out = output_path(args.out)           # a local folder, or an object store's URL
    with taken_back_if_refused(out) if isinstance(out, Path) else contextlib.nullcontext(), _live(args) as live:
        summary = run_campaign(campaign_file(args.file), out, quiet=args.quiet, resume=args.resume,
                               mode=args.mode, window=args.window, live=live)
    from hdd_bench.reports import campaign_lines, failed_runs
    _print_lines(campaign_lines(summary, out))      # run_campaign wrote its summary and report
    return 0 if not failed_runs(summary) else 1


def cmd_population(args) -> int:
    from hdd_bench.bags import output_path
    from hdd_bench.campaigns import run_population
    from hdd_bench.core import campaign_file
    workers = args.workers or os.cpu_count() or 1
    out = output_path(args.out)           # a local folder, or an object store's URL
    summary = run_population(campaign_file(args.file), out, mode=args.mode, workers=workers,
                             scheduler=args.scheduler, quiet=args.quiet, resume=args.resume,
                             runs_per_task=args.runs_per_task)
    from hdd_bench.reports import population_lines
    _print_lines(population_lines(summary, out))
    return 0


# ---- hdd-bench score, hdd-bench leaderboard (issue 36; docs/scoring.md) ----------------------
def cmd_score(args) -> int:
    """``score SET [SET ...] --out DIR``: each set's scorecard on the scoring suite, and their page."""
    from hdd_bench.campaigns import score_sets
    from hdd_bench.core import MODES, config_dir
    from hdd_bench.reports import leaderboard_lines
    if args.mode not in MODES or args.mode == "external":
        raise ConfigError(f"--mode {args.mode}: score runs direct, or the nominal drive on the node graph "
                          "(single, processes)")
    graph = () if args.graph_check == "none" else tuple(m.strip() for m in args.graph_check.split(",") if m.strip())
    bad = [m for m in graph if m not in ("single", "processes")]
    if bad:
        raise ConfigError(f"--graph-check {args.graph_check}: {', '.join(bad)} is no graph mode; give single, "
                          "processes, single,processes or none")
    suite = Path(args.suite) if args.suite else config_dir() / "score" / "suite-v1.yaml"
    from hdd_bench.core import campaign_file
    cards = score_sets(suite, args.sets, Path(args.out), layers=_layers(args), mode=args.mode,
                       workers=args.workers, scheduler=args.scheduler, quiet=args.quiet, graph_modes=graph,
                       measure_cost=not args.no_cost, campaign=campaign_file(args.campaign) if args.campaign else None)
    from hdd_bench.campaigns import merge_scorecards
    board = merge_scorecards([(f"{c['set']['name']}.scorecard.json", c) for c in cards])
    _print_lines(leaderboard_lines(board, Path(args.out) / "scorecard.md"))
    return 0


def cmd_leaderboard(args) -> int:
    """``leaderboard DIR [DIR ...]``: scorecards made anywhere, merged into one ranked table."""
    from hdd_bench.campaigns import merge_scorecards, read_scorecards
    from hdd_bench.reports import leaderboard_lines, write_scorecard_report
    board = merge_scorecards(read_scorecards([Path(d) for d in args.dirs]))
    page = None
    if args.out:
        from hdd_bench.bags import check_output_folder
        out = check_output_folder(Path(args.out))
        out.mkdir(parents=True, exist_ok=True)
        page = write_scorecard_report(out, board, name="leaderboard",
                                      title=f"Leaderboard on {board['suite']['name']} v{board['suite']['version']}",
                                      note=f"Merged by `hdd-bench leaderboard` from {', '.join(args.dirs)}.")
        (out / "leaderboard.json").write_text(json.dumps({k: v for k, v in board.items() if k != "cards"},
                                                         indent=1, sort_keys=True) + "\n")
    if args.json:
        print(json.dumps({k: v for k, v in board.items() if k != "cards"}, indent=1, sort_keys=True))
    else:
        _print_lines(leaderboard_lines(board, page))
    return 0
# ---- end of score, leaderboard ----------------------------------------------------------------


# ---- hdd-bench consistency (issue 39; docs/model.md, section 9) ------------------------------
def cmd_consistency(args) -> int:
    """The joint search of the interpretation keys: the best readings, the Pareto front, each key's
    contribution and the margins; ``consistency.json`` and the Pareto figure in ``--out``."""
    from hdd_bench.reports import consistency_lines, pareto_figure
    from hdd_bench.studies import consistency_study, drive_yaml
    if args.workers < 1:
        raise ConfigError(f"--workers {args.workers}: give 1 or more processes")
    log = None if args.json else (lambda m: print(m, file=sys.stderr, flush=True))
    result = consistency_study(quick=args.quick, seed=args.seed, workers=args.workers, log=log)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "consistency.json").write_text(json.dumps(result, indent=1, default=float) + "\n")
    png = pareto_figure(result, out / "figures" / "consistency_pareto.png")
    drive = None
    if args.write_drive:
        drive = Path(args.write_drive)
        drive.parent.mkdir(parents=True, exist_ok=True)
        drive.write_text(drive_yaml(result["overall"], drive.stem, result["named"]["rigid_once"]["groups"]["all"]))
    if args.json:
        print(json.dumps(result, indent=1, default=float))
        return 0
    _print_lines(consistency_lines(result, png, drive))
    print(f"study: {out / 'consistency.json'}")
    return 0
# ---- end of consistency -----------------------------------------------------------------------


def cmd_report(args) -> int:
    from hdd_bench.bags import output_path
    from hdd_bench.campaigns import report_folder
    # the bags are the record: summary.json is rebuilt from them (a campaign's header kept)
    done = report_folder(output_path(args.dir))
    for name, why in done.refused.items():
        print(f"hdd-bench: refused {name}: {why}", file=sys.stderr)
    print(done.report)
    return 0


def cmd_benchmark(args) -> int:
    from hdd_bench.perf import main as benchmark_main
    return benchmark_main(args.rest)


def cmd_recover(args) -> int:
    from hdd_bench.bags import recover_run_bag
    status = recover_run_bag(Path(args.bag))
    print(f"{args.bag}: {status['status']}")
    return 0


def cmd_replay(args) -> int:
    if args.live is not None:
        # to Foxglove's viewers, not onto the ROS graph: no rclpy
        from hdd_bench.run import serve_bag
        try:
            with _live(args) as live:
                serve_bag(Path(args.bag), live, rate=args.rate, loop=args.loop,
                          log=lambda text: print(text, file=sys.stderr))
                live.flush()
        except KeyboardInterrupt:
            return 130
        return 0
    from hdd_bench.run import ReplayIncomplete, ReplayRefused, replay_bag
    try:
        summary = replay_bag(Path(args.bag), rate=args.rate, loop=args.loop, wait_subscribers=args.wait_subscribers,
                             lossless=args.lossless, window=args.window, decimate=args.decimate, max_rate=args.max_rate,
                             reader_depth=args.reader_depth, allow_lossy_readers=args.allow_lossy_readers,
                             log=lambda text: print(text, file=sys.stderr))
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    except ReplayRefused as exc:
        print(f"hdd-bench: {exc}", file=sys.stderr)
        return 2
    except ReplayIncomplete as exc:
        print(f"hdd-bench: {exc}", file=sys.stderr)
        sent = exc.summary.lines(verb="sent")[0] if exc.summary else f"sent {exc.published} messages from {args.bag}"
        print(f"{sent}; not every reader received them", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130
    print(summary, file=sys.stderr)
    return 0


def _reader_depth(text: str):
    """``--reader-depth``: a whole number of messages, or ``all``."""
    if text == "all":
        return text
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: give a whole number of messages or 'all'") from None


def cmd_analyze(args) -> int:
    from hdd_bench.analysis import analyze_run
    from hdd_bench.bags import read_run_bag, unfinished_mcap
    path = Path(args.path)
    if path.is_dir() and not (path / "metadata.yaml").exists() and unfinished_mcap(path) is None:
        bags = sorted(p for p in path.iterdir() if (p / "metadata.yaml").exists())
        if not bags:
            raise BagError(f"{path}: neither a bag (no metadata.yaml) nor a folder of bags")
    else:
        bags = [path]
    from hdd_bench.analysis import pair_reductions, psd_summary
    results = {}
    for b in bags:
        bag = read_run_bag(b)
        results[b.name] = m = analyze_run(bag)
        if args.psd and m.get("samples"):
            m["psd"] = psd_summary(bag)
    pair_reductions(results)
    if args.json:
        print(json.dumps(results, indent=1))
    else:
        from hdd_bench.reports import analysis_lines
        _print_lines(analysis_lines(results))
    return 0


def cmd_params(args) -> int:
    from hdd_bench.core import all_schemas
    schemas = all_schemas()
    if args.write:
        d = Path(args.write)
        d.mkdir(parents=True, exist_ok=True)
        for name, schema in schemas.items():
            (d / f"{name}.yaml").write_text(
                "# Generated from the declared schema by `hdd-bench params --write`; do not edit, copy.\n"
                + render_yaml(schema))
        print(f"wrote {len(schemas)} parameter files to {d}")
    if args.markdown:
        print(generated_blocks()["params"])
    if args.docs:
        root = Path(args.docs)
        changed = write_docs(root)
        print(f"updated the generated blocks of {', '.join(str(p) for p in changed) or 'no file (all up to date)'}")
    return 0


CAMPAIGN_HELP = ("campaign file (e.g. config/campaigns/paper.yaml), or a bare name that is no file here, "
                 "e.g. 'paper': <config folder>/campaigns/paper.yaml (hdd-bench config shows the folder)")


def cmd_config(args) -> int:
    from hdd_bench.core import locate_config
    where = locate_config()
    if args.json:
        print(json.dumps({"config": str(where.path), "found_by": where.found_by,
                          "looked_at": list(where.looked_at), "hdd_bench": str(Path(__file__).resolve().parent)},
                         indent=1))
        return 0
    print(f"config folder: {where.path} (found by: {where.found_by})")
    for place in where.looked_at:
        print(f"  looked at {place}")
    print(f"hdd_bench package: {Path(__file__).resolve().parent}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="hdd-bench", description="Virtual HDD servo test bench")
    sub = ap.add_subparsers(dest="command", required=True)

    def mode_args(p):
        p.add_argument("--mode", choices=MODES, default="direct",
                       help="direct: the cores in one loop (fastest); single: every node in this process over "
                            "rclpy; processes: one process per node over Fast DDS; external: on nodes started elsewhere in "
                            "$ROS_DOMAIN_ID. Same samples in all.")
        p.add_argument("--window", type=int, default=DEFAULT_WINDOW,
                       help="graph modes: samples a node may run ahead of the bench's /clock (default 16; the "
                            "samples are the same for any window, 1 puts the clock on every sample's critical path)")

    def live_args(p, what="the run's recording"):
        from hdd_bench.run.live import LIVE_HOST, LIVE_PORT, LIVE_RATE_HZ
        p.add_argument("--live", type=int, nargs="?", const=LIVE_PORT, default=None, metavar="PORT",
                       help=f"serve {what} to Foxglove or Lichtblick on the Foxglove WebSocket protocol, "
                            f"ws://{LIVE_HOST}:PORT (default port {LIVE_PORT}; docs/live.md)")
        p.add_argument("--live-rate", type=float, default=LIVE_RATE_HZ, metavar="HZ",
                       help=f"with --live: samples per simulated second on each sample topic (default {LIVE_RATE_HZ:g}; "
                            "the bag keeps every sample)")
        p.add_argument("--live-host", default=LIVE_HOST, metavar="HOST",
                       help=f"with --live: the address to listen on (default {LIVE_HOST}, this machine only)")
        p.add_argument("--live-wait", action="store_true",
                       help="with --live: start once a viewer has subscribed to /drive/pes")

    def config_args(p):
        p.add_argument("--drive", help="named drive configuration (config/drives/<name>.yaml) or a YAML path")
        p.add_argument("--params", action="append", metavar="FILE", help="ROS 2 parameter file (repeatable)")
        p.add_argument("--set", action="append", metavar="NODE.KEY=VALUE", help="override one parameter")

    p = sub.add_parser("loop", help="the linear loop: margins at every crossing, |S|, |T|, closed-loop poles; "
                                    "the nominal feedback loop beside the paper's, or any controller set's")
    config_args(p)
    p.add_argument("--controllers", metavar="SET",
                   help="a controller set: a named one (fb, dob, ...), one the --campaign declares, or an ad-hoc "
                        "one (servo+peak_filter); every controller needs a declared linear model")
    p.add_argument("--profile", default="sine100",
                   help="the run's profile, which design hooks may read (default sine100)")
    p.add_argument("--campaign", metavar="FILE", help="a campaign file whose controller_sets to know")
    p.add_argument("--export", action="append", metavar="FILE",
                   help="write L, S, T to FILE.npz (state spaces and responses) or FILE.csv (responses); "
                        "repeatable")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.add_argument("--plot", help="PNG path (default bags/loop/open_loop_<drive>.png, or "
                                  "bags/loop/loop_<set>_<drive>.png with --controllers)")
    p.set_defaults(func=cmd_loop)

    p = sub.add_parser("iir-design", help="fit the fixed IIR feedforward to G_ref (eq. 3.1) and plot it")
    config_args(p)
    p.add_argument("--json", action="store_true")
    p.add_argument("--plot", help="PNG path (default bags/loop/iir_design_<drive>.png)")
    p.set_defaults(func=cmd_iir_design)

    p = sub.add_parser("dob-design", help="design the disturbance observer: rho, sigma, d, zeros, Figs. 5.6 and 5.11")
    config_args(p)
    p.add_argument("--set-name", default="dob", choices=("dob", "dobq400"), help="controller set whose Q is used")
    p.add_argument("--json", action="store_true")
    p.add_argument("--plot-dir", default="bags/loop", help="folder for the two PNGs")
    p.add_argument("--population", metavar="FILE",
                   help="a population file: the highest Q cut-off that keeps every drawn drive stable with margin "
                        "(linearized loops; one short quiet run per cut-off), the trade-off table and plot")
    p.add_argument("--q-hz", metavar="LIST", help="with --population: candidate cut-offs [Hz], comma-separated "
                                                   "(default 5000,4000,3000,2500,2000,1500,1000,700,400)")
    from hdd_bench.studies import MIN_PHASE_MARGIN_DEG, MIN_STABILITY_MARGIN
    p.add_argument("--min-stability-margin", type=float, default=MIN_STABILITY_MARGIN,
                   help=f"with --population: the worst min |1 + L| required over the drives "
                        f"(default {MIN_STABILITY_MARGIN:g}: a sensitivity peak below 20 dB)")
    p.add_argument("--min-phase-margin-deg", type=float, default=MIN_PHASE_MARGIN_DEG,
                   help=f"with --population: the worst phase margin required over the drives [deg] "
                        f"(default {MIN_PHASE_MARGIN_DEG:g})")
    p.add_argument("--plot", help="with --population: trade-off PNG (default bags/loop/dob_robust_<file>.png)")
    p.set_defaults(func=cmd_dob_design)

    p = sub.add_parser("run", help="one run to a bag, then its PES metrics")
    config_args(p)
    p.add_argument("--profile", required=True, help="named profile: sine40, random, shock, stepped, ...")
    p.add_argument("--controllers", default="fb", metavar="SET|A+B+...",
                   help="a controller set (fb, iir, fxlms, dob, ...) or controllers joined by '+', the servo among "
                        "them (servo+peak_filter: run id <profile>_servo+peak_filter); hdd-bench controllers lists both")
    p.add_argument("--duration", type=float, help="simulated seconds (default: the profile's)")
    p.add_argument("--seed", type=int)
    mode_args(p)
    p.add_argument("--out", default="bags", help="folder; the bag is OUT/<run id>")
    p.add_argument("--json", action="store_true")
    live_args(p)
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("campaign", help="run a campaign file: bags, summary.json, report")
    p.add_argument("file", help=CAMPAIGN_HELP)
    p.add_argument("--out", required=True)
    p.add_argument("--quiet", action="store_true")
    mode_args(p)
    p.add_argument("--resume", action="store_true",
                   help="keep finished runs already in --out, redo unfinished ones (moved aside), then report")
    live_args(p, "each run's recording")
    p.set_defaults(func=cmd_campaign)

    p = sub.add_parser("population", help="run a population campaign (drives drawn from distributions) on "
                                          "parallel workers: bags, summary.json, population.md")
    p.add_argument("file", help=CAMPAIGN_HELP)
    p.add_argument("--out", required=True)
    p.add_argument("--workers", type=int, default=0,
                   help="local worker processes (default: one per CPU; 1 runs them here, one after another)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="a Dask scheduler (tcp://host:8786) whose workers run the runs; --out must be visible "
                        "to them at the same path")
    p.add_argument("--quiet", action="store_true")
    mode_args(p)
    p.add_argument("--resume", action="store_true",
                   help="keep finished ok runs already in --out (same configuration), run only the rest")
    p.add_argument("--runs-per-task", type=int, metavar="N",
                   help="on Dask, how many of a drive's runs one task runs in turn (default: up to 8, fewer "
                        "where that leaves under 8 tasks per worker; 1: a task per run)")
    p.set_defaults(func=cmd_population)

    # ---- score, leaderboard (issue 36) ----
    p = sub.add_parser("score", help="score controller sets on the versioned scoring suite beside White's methods: "
                                     "a scorecard each (JSON), and one page comparing them (Markdown, HTML, figures)")
    p.add_argument("sets", nargs="+", metavar="SET",
                   help="controller sets: a named one (fb, dob, ...) or controllers joined by '+' (servo+peak_filter)")
    p.add_argument("--out", required=True, help="folder for <set>.scorecard.json, scorecard.md/.html, figures/")
    p.add_argument("--suite", metavar="FILE", help="the scoring suite (default <config folder>/score/suite-v1.yaml)")
    p.add_argument("--campaign", metavar="FILE", help="a campaign file whose controller_sets the SETs may name")
    p.add_argument("--params", action="append", metavar="FILE",
                   help="ROS 2 parameter file for the scored sets (repeatable); a plant, profile or bench value makes "
                        "the scorecard open")
    p.add_argument("--set", action="append", metavar="NODE.KEY=VALUE",
                   help="one parameter of the scored sets (recorded on the scorecard); a plant, profile or bench value "
                        "makes it open")
    p.add_argument("--mode", default="direct", help="direct (default), or single/processes: the nominal drive's runs "
                                                   "on the node graph (slow; the same scorecard)")
    p.add_argument("--workers", type=int, default=1,
                   help="local Dask worker processes for the runs (default 1: one after another, here)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="a Dask scheduler (tcp://host:8786) whose workers run the runs")
    p.add_argument("--graph-check", default="single", metavar="MODES",
                   help="graph modes the cost section checks each set in with a short run: single (default), "
                        "processes, single,processes, or none")
    p.add_argument("--no-cost", action="store_true", help="leave out the time per sample (the cost section's timing)")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_score)

    p = sub.add_parser("leaderboard", help="merge scorecards (hdd-bench score's --out folders, from any machine) into "
                                           "one ranked table; refuses scorecards of different suite versions")
    p.add_argument("dirs", nargs="+", metavar="DIR", help="folders of *.scorecard.json (or the files)")
    p.add_argument("--out", metavar="DIR", help="also write leaderboard.md/.html/.json and the figures there")
    p.add_argument("--json", action="store_true", help="print the ranked table as JSON")
    p.set_defaults(func=cmd_leaderboard)
    # ---- end of score, leaderboard ----

    # ---- consistency (issue 39) ----
    p = sub.add_parser("consistency", help="search the interpretation keys jointly against every published simulation "
                                           "figure: the best readings, the Pareto front between the open loop and the "
                                           "observer, each key's contribution, the margins")
    p.add_argument("--quick", action="store_true", help="coarse grids and one refinement (about 20 s on two idle "
                                                        "cores; the full study about 30 s)")
    p.add_argument("--out", default="bags/consistency",
                   help="folder for consistency.json and figures/consistency_pareto.png (default bags/consistency; "
                        "a campaign's folder, and its report shows the Pareto front)")
    p.add_argument("--write-drive", metavar="FILE",
                   help="write the proposed reading as a named drive configuration, e.g. config/drives/joint_fit.yaml")
    p.add_argument("--workers", type=int, default=2, help="processes evaluating readings (default 2)")
    p.add_argument("--seed", type=int, default=1, help="bench seed of every run (default 1, the paper campaign's)")
    p.add_argument("--json", action="store_true", help="print the study as JSON")
    p.set_defaults(func=cmd_consistency)
    # ---- end of consistency ----

    p = sub.add_parser("report", help="summary.json and report.md/.html of any folder of run bags (a campaign's, "
                                      "hdd-bench run --out's, a script's), rebuilt from the bags")
    p.add_argument("dir", help="the folder holding the run bags (one sub-folder per run)")
    p.set_defaults(func=cmd_report)

    p = sub.add_parser("replay", help="publish a run bag back onto the ROS graph with /clock from its stamps")
    p.add_argument("bag")
    p.add_argument("--rate", type=float, default=1.0, help="times real time in simulated seconds (default 1)")
    p.add_argument("--loop", action="store_true", help="start again at the end until Ctrl-C")
    p.add_argument("--wait-subscribers", type=int, default=0, metavar="N",
                   help="start once N subscribers have matched every sample topic")
    p.add_argument("--lossless", action=argparse.BooleanOptionalAction, default=None,
                   help="slow the pace to what the slowest reliable reader acknowledges, so every matched "
                        "reader gets every message (default: on with --wait-subscribers, off without); refused "
                        "(exit 2, nothing sent) while a reader cannot be vouched for; a reader that fell behind "
                        "is named and the exit status is 1")
    p.add_argument("--window", type=int, default=None, metavar="N",
                   help="messages each topic's publisher keeps for readers that lag (default: a whole pass "
                        "of the topic, 5000 to 20000); lossless mode waits for acknowledgements before "
                        "overwriting any of them")
    p.add_argument("--decimate", type=int, default=1, metavar="N",
                   help="send every N-th message of each sample topic, /clock following (default 1: all)")
    p.add_argument("--max-rate", type=float, default=None, metavar="HZ",
                   help="at most HZ messages per wall second on each sample topic at the asked --rate, as a "
                        "decimation (with --decimate, the larger wins): what a live plot needs")
    p.add_argument("--reader-depth", type=_reader_depth, default=None, metavar="N|all",
                   help="the queue depth of the readers, which Fast DDS does not report (KEEP_ALL: all); "
                        "a reader counts as getting every message only if it keeps all the replay sends it")
    p.add_argument("--allow-lossy-readers", action="store_true",
                   help="with --lossless, replay even to readers it cannot vouch for (named; it is then "
                        "lossless for the others only)")
    live_args(p, "the bag (instead of the ROS graph; --rate and --loop apply)")
    p.set_defaults(func=cmd_replay)

    p = sub.add_parser("benchmark", help="every execution mode with the full node set, beside the middleware "
                                         "floor; prints ratios measured in this one run (--json, --help)",
                       add_help=False)
    p.add_argument("rest", nargs=argparse.REMAINDER)
    p.set_defaults(func=cmd_benchmark)

    p = sub.add_parser("recover", help="rebuild a bag whose writer was killed (no metadata.yaml) from its MCAP")
    p.add_argument("bag")
    p.set_defaults(func=cmd_recover)

    p = sub.add_parser("analyze", help="PES metrics of a bag or a folder of bags")
    p.add_argument("path")
    p.add_argument("--json", action="store_true")
    p.add_argument("--psd", action="store_true", help="add Welch PSDs of PES and base acceleration")
    p.set_defaults(func=cmd_analyze)

    p = sub.add_parser("controllers", help="every registered controller (inputs, command, update period, "
                                           "compiled or not) and every controller set, with where each is declared")
    p.add_argument("--campaign", metavar="FILE", help="also the sets and external controllers this campaign "
                                                      "declares (a path, or a bare name as for 'campaign')")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_controllers)

    p = sub.add_parser("config", help="which config folder the bench reads (HDD_BENCH_CONFIG, else the checkout "
                                      "this code runs from, else the installed share/hdd_bench/config) and "
                                      "where the hdd_bench package is")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_config)

    p = sub.add_parser("params", help="parameter files and tables from the declared schemas")
    p.add_argument("--write", metavar="DIR", help="write <node>.yaml default parameter files")
    p.add_argument("--markdown", action="store_true", help="print the parameter tables (Markdown)")
    p.add_argument("--docs", metavar="ROOT", nargs="?", const=".",
                   help="rewrite the generated blocks (parameter, topic and node tables, the node graph) of "
                        "ROOT/README.md and ROOT/docs/*.md (default ROOT: the current folder)")
    p.set_defaults(func=cmd_params)
    return ap


def main(argv: list[str] | None = None) -> int:
    from hdd_bench.run.graph import install_stop_signals
    install_stop_signals()
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    if args.command == "benchmark":
        args.rest = extra + args.rest       # its own options (argparse's REMAINDER skips a leading --flag)
    elif extra:
        parser.error(f"unrecognized arguments: {' '.join(extra)}")
    try:
        code = args.func(args)
        sys.stdout.flush()        # a closed pipe shows here, not in the interpreter's exit
        return code
    except user_errors() as exc:
        print(f"hdd-bench: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("hdd-bench: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # the reader went away (``hdd-bench controllers | head``): stop quietly, as a Unix tool does;
        # stdout goes to devnull so the interpreter's own flush at exit does not raise again
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141


if __name__ == "__main__":
    sys.exit(main())
