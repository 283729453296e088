"""``hdd-bench score``: controller sets run on a scoring suite, each given its scorecard.

Every run goes through the population's executor (:func:`hdd_bench.campaigns.population.cluster.execute`)
without a bag: its metrics are computed in the loop (``run_direct(..., write_bag=False)``), the
same numbers its bag would give, and only its record (1 kB) is written, in a working folder
removed at the end.  The FxLMS training runs keep no bag either: their final weights come back
from the run itself.  With ``workers`` > 1 (or a ``scheduler``) the runs go to Dask; each run is
deterministic (its seeds are in its configuration) and the results are put in order before
anything is computed from them, so the scorecard does not depend on the workers.  With a graph
``mode`` the nominal drive's runs run on the node graph (their bags written, read in the loop and
removed); the training and the drawn drives run direct, which gives the same samples.
"""
from __future__ import annotations

import contextlib
import importlib.metadata
import json
import platform
import re
import shutil
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from hdd_bench.campaigns.score.card import canonical, compact, plain, scorecard
from hdd_bench.campaigns.score.cost import graph_check, step_cost
from hdd_bench.campaigns.score.leaderboard import merge_scorecards
from hdd_bench.campaigns.score.margins import set_margins
from hdd_bench.campaigns.score.plan import NOMINAL, Planner, ScoredSet, drive_tags, refused, try_build
from hdd_bench.core import Catalogue, config_hash, load_yaml
from hdd_bench.plans import BASE_PARAM_NODES, load_suite
from hdd_common.params import ConfigError

WORK = ".score-work"         # the runs' records, under --out while the command runs
PACKAGES = ("hdd_bench", "hdd_common", "hdd_plant", "hdd_controllers", "hdd_shaker", "numpy", "scipy", "numba",
            "control", "dask", "distributed")
SOURCE_DIST = re.compile(r"\(([^()\s]+) ([^()\s]+)\)\s*$")     # "... (hdd-peak-filter 0.1.0)"


def train_weights(cfg) -> dict:
    """Run a training run without a bag; its status and, if it ended ok, its final FxLMS weights
    (the last snapshot, at the run's last sample: what a frozen run loads from a bag).  A Dask
    task: workers import this module to run it."""
    from hdd_bench.run import run_direct
    res = run_direct(cfg, Path(cfg.run_id), keep=frozenset({"pes"}), write_bag=False)
    weights = res.kept.weights if res.kept is not None else None
    if res.status != "ok" or weights is None or weights.size == 0:
        return {"status": res.status if res.status != "ok" else "failed: the training run recorded no weights"}
    return {"status": "ok", "weights": [float(v) for v in weights[-1]]}


@dataclass
class SetRuns:
    """What one set's runs on the suite gave: the built runs and each run's result."""

    sset: ScoredSet
    cfgs: dict = field(default_factory=dict)        # (suite profile, drive tag) -> RunConfig
    results: dict = field(default_factory=dict)     # suite profile -> drive tag -> result
    training: dict = field(default_factory=dict)    # drive tag -> the training run's status
    wall_s: float = 0.0                             # the time its training, builds and runs took [s]
    threshold_m: float | None = None                # |PES| beyond which writing is inhibited [m]


class _Progress:
    """A line on stderr now and then: a set's runs done, failed, and the time so far."""

    def __init__(self, label: str, total: int, quiet: bool):
        self.label, self.total, self.quiet = label, total, quiet
        self.done = self.failed = 0
        self.t0 = self.last = time.perf_counter()

    def __call__(self, result: dict) -> None:
        self.done += 1
        self.failed += result["status"] != "ok"
        now = time.perf_counter()
        if not self.quiet and (now - self.last > 5.0 or self.done == self.total):
            self.last = now
            print(f"score {self.label}: {self.done}/{self.total} runs, {self.failed} failed, {now - self.t0:.0f} s",
                  file=sys.stderr, flush=True)


@contextlib.contextmanager
def _dask(workers: int, scheduler: str | None):
    """A Dask client (a ``LocalCluster`` of ``workers`` processes, or ``scheduler``'s), or None
    to run everything here, one run after another."""
    if scheduler is None and workers <= 1:
        yield None
        return
    from dask.distributed import Client

    from hdd_bench.campaigns.population.cluster import local_cluster
    cluster = local_cluster(workers) if scheduler is None else None
    client = Client(scheduler or cluster)
    try:
        yield client
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _map(client, fn, items: list) -> list:
    if client is None:
        return [fn(x) for x in items]
    return client.gather(client.map(fn, items, pure=False))


def plan_set(planner: Planner, sset: ScoredSet, client=None) -> SetRuns:
    """Build every run of ``sset`` on the suite: the FxLMS training on each drive first (run here
    or on ``client``'s workers: the frozen runs are built with its weights), then the nominal
    drive's runs, whose designs the drawn drives' runs are given."""
    t0 = time.perf_counter()
    suite = planner.suite
    tags = drive_tags(suite)
    out = SetRuns(sset, results={p: {} for p in suite.profiles}, threshold_m=suite.threshold_m)
    weights: dict[str, list] = {}
    if sset.training_set:
        built = {}
        for tag in tags:
            cfg, why = try_build(planner.training_run, sset, tag)
            if cfg is None:
                out.training[tag] = f"failed: not run: {why}"
            else:
                built[tag] = cfg
        for tag, r in zip(built, _map(client, train_weights, list(built.values()))):
            out.training[tag] = r["status"]
            if r["status"] == "ok":
                weights[built[tag].run_id] = r["weights"]
    designs: dict[str, dict] = {}
    for tag in tags:
        for p in suite.profiles:
            if sset.training_set and out.training.get(tag) != "ok":
                out.results[p][tag] = refused(f"its FxLMS training run on drive {tag} ended "
                                              f"'{out.training.get(tag)}'")
                continue
            if tag != NOMINAL and p not in designs:
                out.results[p][tag] = refused(f"the nominal drive's {p} run was refused, so there is no design "
                                              "to give this drive")
                continue
            cfg, why = try_build(planner.run, sset, p, tag, designs=designs.get(p), weights=weights)
            if cfg is None:
                out.results[p][tag] = refused(why)
                continue
            out.cfgs[(p, tag)] = cfg
            if tag == NOMINAL:
                designs[p] = planner.designs_of(sset, cfg)
    out.wall_s += time.perf_counter() - t0
    return out


def execute_set(runs: SetRuns, work: Path, mode: str = "direct", client=None, workers: int = 1,
                quiet: bool = True, part: str = "all") -> SetRuns:
    """Run the built runs of ``runs`` into ``work`` and keep each one's result.

    ``mode`` a graph mode: the nominal drive's runs run on the node graph (``part`` ``graph``),
    the rest direct (``part`` ``direct``); ``all`` both, one after the other."""
    from hdd_bench.campaigns.population.cluster import execute
    t0 = time.perf_counter()
    keys = {cfg.run_id: key for key, cfg in runs.cfgs.items()}
    nominal = [cfg for (p, tag), cfg in runs.cfgs.items() if tag == NOMINAL] if mode != "direct" else []
    direct = [cfg for cfg in runs.cfgs.values() if cfg not in nominal]
    progress = _Progress(runs.sset.label, len(runs.cfgs), quiet)
    results = []
    if part in ("all", "graph") and nominal:
        # the node graph writes every bag: the run's metrics are read from what its recorder kept
        graph = work / "graph"
        results += execute(nominal, graph, mode, 1, progress=progress, summary_threshold_m=runs.threshold_m)
        shutil.rmtree(graph, ignore_errors=True)
    if part in ("all", "direct") and direct:
        results += execute(direct, work, "direct", workers, progress=progress, summary_threshold_m=runs.threshold_m,
                           client=client, bags=set())
    for r in sorted(results, key=lambda r: r["run_id"]):
        p, tag = keys[r["run_id"]]
        summary = r.get("summary") or {}
        runs.results[p][tag] = {"status": r["status"], "metrics": summary.get("metrics"),
                                "off_track": summary.get("off_track")}
    runs.wall_s += time.perf_counter() - t0
    return runs


def run_set(planner: Planner, sset: ScoredSet, work: Path, mode: str = "direct", client=None, workers: int = 1,
            quiet: bool = True) -> SetRuns:
    """Build and run every run of ``sset`` on the suite (training first), into ``work``."""
    return execute_set(plan_set(planner, sset, client), work, mode, client, workers, quiet)


def open_changes(runs: SetRuns, baseline: SetRuns) -> dict:
    """Whether the set's runs change a plant, profile or bench value of the suite: every key of
    ``bench``, ``shaker``, ``drive_plant`` and ``accel_pair`` in which a nominal run of the set
    differs from the suite's feedback-only run of the same profile."""
    changes, compared = {}, 0
    for (p, tag), cfg in sorted(runs.cfgs.items()):
        base = baseline.cfgs.get((p, tag))
        if tag != NOMINAL or base is None:
            continue
        compared += 1
        for node in BASE_PARAM_NODES:
            mine, theirs = cfg.params[node], base.params[node]
            for k in sorted(set(mine) | set(theirs)):
                if mine.get(k) != theirs.get(k):
                    changes.setdefault(f"{node}.{k}", {"value": mine.get(k), "suite": theirs.get(k), "profiles": []})
                    changes[f"{node}.{k}"]["profiles"].append(p)
    if not compared:        # nothing built to compare: what the set and the command line give
        given = [(w, v) for w, v in [("set", runs.sset.cset.params)] + runs.sset.layers]
        for where, values in given:
            for node in BASE_PARAM_NODES:
                for k, v in (values.get(node) or {}).items():
                    changes.setdefault(f"{node}.{k}", {"value": v, "suite": None, "profiles": [], "from": where})
    return {"open": bool(changes), "changes": [{"key": k, **v} for k, v in changes.items()]}


def _where(where: str) -> str:
    """A layer's origin as the scorecard records it: a file by its name (a path is the machine's)."""
    return where if where.startswith("--") else Path(where).name


def set_info(sset: ScoredSet) -> dict:
    c = sset.cset
    source = Path(c.source).name if c.source and Path(c.source).suffix in (".yaml", ".yml") else c.source
    return {"name": sset.label, "controllers": list(c.controllers), "description": c.description,
            "declared_in": source, "params": c.params, "weights_from_run": c.weights_from_run,
            "command_line": [{"from": _where(w), "values": v} for w, v in sset.layers]}


def controllers_info(runs: SetRuns, profile: str) -> dict:
    """Each controller's declaration and its values on the nominal drive as run on ``profile``."""
    cfg = runs.cfgs.get((profile, NOMINAL)) or next((c for (p, t), c in sorted(runs.cfgs.items()) if t == NOMINAL), None)
    if cfg is None:
        return {}
    return {n: {"source": s.source, "compiled": s.compiled, "in_loop": s.in_loop, "designed": s.design is not None,
                "linear_model": s.linear_model is not None, "profile": cfg.profile,
                "parameters": {k: compact(v) for k, v in cfg.params[n].items()}} for n, s in cfg.specs.items()}


def provenance(suite, runs: SetRuns, mode: str, workers: int, scheduler: str | None, command: str = "") -> dict:
    """The package versions, Python and the machine: recorded, outside the compared part."""
    versions = {}
    for dist in PACKAGES:
        try:
            versions[dist] = importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            versions[dist] = None
    plugins = {}
    for cfg in list(runs.cfgs.values())[:1]:
        for s in cfg.specs.values():
            m = SOURCE_DIST.search(s.source or "")
            if m and m.group(1) not in versions:
                plugins[m.group(1)] = m.group(2)
    return {"packages": versions, "plugins": plugins, "python": platform.python_version(), "platform": platform.platform(),
            "machine": platform.machine(), "suite_file": str(suite.path), "mode": mode,
            "workers": scheduler or workers, "command": command, "created": time.strftime("%Y-%m-%dT%H:%M:%S%z")}


def card_of(suite, runs: SetRuns, baseline: SetRuns, baseline_hash: str) -> dict:
    """The scorecard's compared part (:func:`hdd_bench.campaigns.score.card.scorecard`) of ``runs``."""
    tags = drive_tags(suite)
    mp = suite.margins_profile
    drawn_cfgs = {t: c for (p, t), c in runs.cfgs.items() if p == mp and t != NOMINAL
                  and (runs.results[p].get(t) or {}).get("status") == "ok"}
    margins = set_margins(mp, runs.cfgs.get((mp, NOMINAL)), drawn_cfgs)
    profiles_def = [{"name": p.name, "profile": p.profile, "measure": p.measure, "weight": p.weight}
                    for p in suite.profiles.values()]
    return scorecard({**suite.header(), "baseline_hash": baseline_hash}, set_info(runs.sset),
                     open_changes(runs, baseline), profiles_def, runs.results, baseline.results, tags[1:], NOMINAL,
                     margins, controllers_info(runs, mp), suite.min_yield)


def score_sets(suite_path: Path, labels: list[str], out: Path, *, layers=(), mode: str = "direct", workers: int = 1,
               scheduler: str | None = None, quiet: bool = False, graph_modes: tuple[str, ...] = ("single",),
               measure_cost: bool = True, campaign: Path | None = None) -> list[dict]:
    """Score each controller set of ``labels`` on the suite at ``suite_path``; write
    ``out/<set>.scorecard.json`` for each and the page comparing them (``out/scorecard.md``,
    ``.html``, ``figures/``); return the scorecards.

    Parameters
    ----------
    labels : list of str
        Set names or controllers joined by ``+`` (``servo+peak_filter``).
    layers : list of (where, {node: values})
        The command line's ``--params`` and ``--set``, applied to every scored set (not to the
        suite's feedback-only baseline); a plant, profile or bench value among them makes the
        scorecards open.
    mode : str
        ``direct``, or a graph mode for the nominal drive's runs.
    graph_modes : tuple of str
        The graph modes the cost section checks the set in (``()``: none).
    measure_cost : bool
        Time the direct mode's loop per sample (the cost section).
    campaign : path, optional
        A campaign file whose ``controller_sets:`` the labels may name.
    """
    from hdd_bench.bags import OutputLock, check_output_folder, is_store_url
    if is_store_url(out):
        raise ConfigError(f"--out {out}: `hdd-bench score` writes its scorecards to a local folder; give one")
    if not labels:
        raise ConfigError("score: name at least one controller set, e.g. hdd-bench score fb dob --out bags/score")
    t0 = time.perf_counter()
    command = " ".join(["hdd-bench score", *labels, "--suite", Path(suite_path).name, "--out", str(out)]
                       + [f"{'--set' if w == '--set' else '--params ' + Path(w).name} {json.dumps(v, sort_keys=True)}"
                          for w, v in layers])
    suite = load_suite(suite_path)
    catalogue = Catalogue.load(load_yaml(campaign), str(campaign)) if campaign else Catalogue.load()
    sets = [ScoredSet.resolve(label, catalogue, layers) for label in labels]
    twice = sorted({s.label for s in sets if labels.count(s.label) > 1})
    if twice:
        raise ConfigError(f"score: {', '.join(twice)} named twice; name each set once")
    planner = Planner(suite, catalogue)
    out = check_output_folder(Path(out))
    out.mkdir(parents=True, exist_ok=True)
    cards = []
    with OutputLock(out):
        work = out / WORK
        shutil.rmtree(work, ignore_errors=True)      # what a killed score left: this command's own folder
        work.mkdir()
        fb = ScoredSet.resolve("fb", catalogue)

        def plan_all(client):
            base = plan_set(planner, fb, client)
            sets_runs = [base if s.label == "fb" and not s.layers else plan_set(planner, s, client) for s in sets]
            return base, sets_runs, [(f"set{i}", r) for i, r in enumerate(sets_runs) if r is not base] + [("baseline", base)]
        with _dask(workers, scheduler) as client:
            baseline, done, todo = plan_all(client)
            if mode == "direct":
                for name, runs in todo:
                    execute_set(runs, work / name, mode, client, workers, quiet)
        if mode != "direct":
            # the graph runs with no Dask worker beside the nodes (a loaded machine slows their services)
            for name, runs in todo:
                execute_set(runs, work / name, mode, quiet=quiet, part="graph")
            with _dask(workers, scheduler) as client:
                for name, runs in todo:
                    execute_set(runs, work / name, mode, client, workers, quiet, part="direct")
        baseline_hash = config_hash(sorted(c.to_json()["config_hash"] for c in baseline.cfgs.values()))
        for runs in done:
            card = card_of(suite, runs, baseline, baseline_hash)
            card["provenance"] = plain(provenance(suite, runs, mode, workers, scheduler, command))
            card["cost"] = plain(_cost(suite, runs, baseline, work, graph_modes, measure_cost, planner))
            cards.append(card)
            (out / f"{runs.sset.label}.scorecard.json").write_text(canonical(card) + "\n")
            if not quiet:
                s = card["score"]
                value = "-" if s["value"] is None else f"{s['value']:.3f}"
                print(f"score {runs.sset.label}: {value}{'' if s['ranked'] else ' (' + s['reason'] + ')'}"
                      f"{' [open]' if card['open']['open'] else ''}; {out / (runs.sset.label + '.scorecard.json')}",
                      file=sys.stderr)
        shutil.rmtree(work, ignore_errors=True)
        from hdd_bench.reports import write_scorecard_report
        board = merge_scorecards([(f"{c['set']['name']}.scorecard.json", c) for c in cards])
        write_scorecard_report(out, board, name="scorecard", title=f"Scorecards on {suite.name} v{suite.version}",
                               note=f"Scored by `hdd-bench score {' '.join(labels)}` in {time.perf_counter() - t0:.0f} s "
                                    f"({mode} mode, {scheduler or workers} worker(s)).")
    return cards


def _cost(suite, runs: SetRuns, baseline: SetRuns, work: Path, graph_modes, measure_cost: bool, planner) -> dict:
    """The cost section: the time per sample, the graph modes, this set's time to score."""
    out = {"score_wall_s": round(runs.wall_s, 3)}
    profile = suite.cost["profile"]
    where = work / "cost"
    where.mkdir(parents=True, exist_ok=True)
    weights = _nominal_weights(runs)
    if measure_cost:
        longer = {"duration_s": suite.cost["duration_s"]}
        cfg, why = try_build(planner.run, runs.sset, profile, NOMINAL, weights=weights, bench=longer,
                             run_id=f"cost_{runs.sset.label}")
        fb, _ = try_build(planner.run, baseline.sset, profile, NOMINAL, bench=longer, run_id="cost_fb")
        out["step"] = step_cost(cfg, fb, suite.cost["repeats"], where) if cfg is not None and fb is not None else \
            {"measured": False, "why": why or "the feedback-only run was refused"}
    if graph_modes:
        g = suite.cost["graph_check"]
        check, why = try_build(planner.run, runs.sset, g["profile"], NOMINAL, weights=weights,
                               bench={"duration_s": g["duration_s"], "settle_s": 0.0},
                               run_id=f"graphcheck_{runs.sset.label}")
        out["graph_modes"] = graph_check(check, tuple(graph_modes), where, suite.threshold_m) if check is not None \
            else {"run": None, "why": why}
    return out


def _nominal_weights(runs: SetRuns) -> dict:
    """The nominal drive's trained weights, by the run id its frozen runs load them by."""
    out = {}
    for (p, tag), cfg in runs.cfgs.items():
        ff = cfg.params.get("fxlms_ff")
        if tag == NOMINAL and ff and ff.get("weights_from"):
            out[ff["weights_from"]] = ff["weights"]
    return out
