"""Bench sessions: :class:`Bench` (runs in one execution mode, controllers switched between runs)
and :class:`NodeSet` (a node set kept up for benches in other processes).  Documented for
launcher scripts in :mod:`hdd_bench.api`."""
from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path

from hdd_bench.analysis import analyze_run, pair_reductions
from hdd_bench.bags import OutputLock, RunStatus, check_disk, check_output_folder, read_run_bag
from hdd_bench.core import MODES, Catalogue, ControllerSet
from hdd_bench.run.build import build_run
from hdd_bench.run.direct import RunResult, run_direct
from hdd_common.env import localhost_env
from hdd_common.lockstep import DEFAULT_WINDOW
from hdd_common.params import ConfigError


@dataclass
class RunOutcome:
    """What one run left: its id, bag, status and PES metrics (``hdd-bench analyze``'s).

    ``status`` is the human string (``ok``, ``failed: servo: raised ValueError: ... (t=0.002000 s)``);
    ``run_status`` says the same as data (:class:`hdd_bench.bags.status.RunStatus`: state, reason, node,
    t_s, cause, restarts, DAC saturation), as the bag's status record holds it.
    """

    run_id: str
    bag: Path
    status: str
    samples: int
    wall_s: float
    metrics: dict = field(default_factory=dict)
    reduction_pct: float | None = None      # against this bench's feedback-only run of the profile
    reduction_against: str | None = None    # the run id of that run (pair_reductions' choice)
    run_status: RunStatus | None = None

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    def to_json(self) -> dict:
        """The outcome as JSON-ready data (the bag as a path string)."""
        return {"run_id": self.run_id, "bag": str(self.bag), "status": self.status,
                "run_status": self.run_status.to_json() if self.run_status is not None else None,
                "samples": self.samples, "wall_s": self.wall_s, "metrics": self.metrics,
                "reduction_pct": self.reduction_pct, "reduction_against": self.reduction_against}


def controller_set(controllers, catalogue: Catalogue, name: str | None = None) -> ControllerSet | str:
    """A set's name, a set, or a list of controller names (an unnamed set ``+``-joined)."""
    if isinstance(controllers, (str, ControllerSet)):
        return controllers          # a name (``fb``, ``servo+iir_ff``): build_run resolves it
    return catalogue.unnamed_set(controllers, "launcher script", name)


class Bench:
    """Runs in one execution mode, into ``out/<run id>``.

    Parameters
    ----------
    mode : {'direct', 'single', 'processes', 'external'}
        ``external`` drives nodes someone else started in ``$ROS_DOMAIN_ID``.
    out : path
        Folder of the bags.
    window : int
        Graph modes: samples the nodes may run ahead of ``/clock`` (never changes a sample).
    campaign : dict, optional
        A campaign file's ``controller_sets`` / ``external_controllers`` declarations to use.
    controllers : dict, optional
        Declarations (:class:`hdd_common.controller.ControllerSpec`) to use besides the registered
        ones, by name (a campaign run on this bench may name them too); in ``processes`` mode each
        needs a ``locator`` (``module:ATTR``).
    controller_processes : {'campaign', 'run'}
        ``processes`` mode: keep the controller processes up between runs, or start and stop them
        around each run.
    live : LiveServer, optional
        Serve every run's recording on the Foxglove WebSocket protocol as it is recorded
        (:class:`hdd_bench.run.live.LiveServer`).

    A run that fails returns its outcome (``ok`` False); a run refused before it starts raises
    :class:`ConfigError`, a run id whose bag exists already included (a bag is never overwritten).
    """

    def __init__(self, mode: str = "direct", out: Path | str = "bags", window: int = DEFAULT_WINDOW,
                 campaign: dict | None = None, controller_processes: str = "campaign", where: str = "",
                 controllers: dict | None = None, live=None):
        if mode not in MODES:
            raise ConfigError(f"mode {mode!r}: use one of {', '.join(MODES)}")
        localhost_env()
        self.mode, self.out, self.window = mode, Path(out), window
        self.catalogue = Catalogue.load(campaign, where or "launcher script", controllers)
        self.extra_controllers = dict(controllers or {})     # a campaign run on this bench knows them too
        self.controller_processes = controller_processes
        self.graph = None
        self.results: dict[str, RunOutcome] = {}
        self.live = live          # a LiveServer every run's recording is also served on (--live)

    def __enter__(self) -> "Bench":
        if self.mode != "direct":
            from hdd_bench.run.graph.runner import GraphRunner
            self.graph = GraphRunner(self.mode, self.out / "logs", window=self.window,
                                     controller_processes=self.controller_processes,
                                     specs=self.catalogue.specs).__enter__()
        return self

    def __exit__(self, *exc) -> bool:
        self.close()
        return False

    def close(self) -> None:
        if self.graph is not None:
            graph, self.graph = self.graph, None
            graph.__exit__(None, None, None)

    @property
    def domain(self) -> int | None:
        return self.graph.domain if self.graph is not None else None

    def configure(self, profile: str, controllers="fb", *, params: dict | None = None, drive: str | None = None,
                  duration_s: float | None = None, seed: int | None = None, run_id: str | None = None,
                  bench: dict | None = None):
        """The validated :class:`hdd_bench.core.runconfig.RunConfig` of a run (nothing runs)."""
        b = dict(bench or {})
        if duration_s is not None:
            b["duration_s"] = duration_s
        if seed is not None:
            b["seed"] = seed
        cset = controller_set(controllers, self.catalogue)
        return build_run(profile, cset, drive=drive, layers=[("launcher script: params", params)] if params else [],
                         bench=b, run_id=run_id, catalogue=self.catalogue)

    def refuse_mode(self, cfg) -> None:
        """An external controller is someone else's node: only a graph across processes reaches it."""
        ext = [n for n, s in cfg.specs.items() if s.external]
        if ext and self.mode not in ("processes", "external"):
            raise ConfigError(f"run {cfg.run_id}: {', '.join(ext)} is an external node (declared under "
                              f"external_controllers); run it with --mode processes, not {self.mode}")
        if ext and not os.environ.get("ROS_DOMAIN_ID", "").strip():
            raise ConfigError(f"run {cfg.run_id}: {', '.join(ext)} is an external node you start yourself: set "
                              "ROS_DOMAIN_ID to the domain you started it in (the bench then runs there)")

    def run_config(self, cfg, progress=None) -> RunResult:
        """Run a validated configuration into ``out/<run id>``; returns how it went (a run that
        failed too: its status says why).  A run id whose bag exists already is refused."""
        self.refuse_mode(cfg)
        if cfg.pending:
            raise ConfigError(f"run {cfg.run_id}: " + "; ".join(f"{n}: {w}" for n, w in cfg.pending.items())
                              + ", which only a campaign resolves; run it in a campaign, or name the bag directory")
        path = check_output_folder(self.out) / cfg.run_id
        if path.exists():
            raise ConfigError(f"run {cfg.run_id}: {path} exists already (a bag is never overwritten); give this run "
                              f"another id (run_id=...), remove that bag, or use another out folder")
        if self.graph is None and self.mode != "direct":
            raise ConfigError("Bench: use it as a context manager (with Bench(...) as bench:) in a graph mode")
        with OutputLock(self.out):
            check_disk(self.out, [cfg])
            if self.graph is None:
                return run_direct(cfg, path, progress=progress, live=self.live)
            return self.graph.run(cfg, path, progress=progress, live=self.live)

    def run(self, profile: str, controllers="fb", **options) -> RunOutcome:
        """Configure, run and analyse one run; options as :meth:`configure`.

        Returns the run's :class:`RunOutcome`, whether it ended ok or failed (``outcome.ok``,
        ``outcome.run_status``); raises :class:`ConfigError` when the run is refused before it starts.
        """
        cfg = self.configure(profile, controllers, **options)
        t0 = time.perf_counter()
        res = self.run_config(cfg)
        bag = read_run_bag(res.bag)
        m = analyze_run(bag)
        # the wall time the bag records, as the report reads it back (this one's own only for an older writer)
        wall_s = bag.status.get("wall_s", round(time.perf_counter() - t0, 3))
        out = RunOutcome(cfg.run_id, res.bag, res.status, res.samples, wall_s, m, run_status=bag.run_status)
        self.results[cfg.run_id] = out
        # the pairing the report makes: the fb run of the profile and tag, else the profile's only one
        metrics = {rid: o.metrics for rid, o in self.results.items() if o.samples}
        if res.samples:
            pair_reductions(metrics)
            out.reduction_pct, out.reduction_against = m.get("reduction_pct"), m.get("reduction_against")
        return out


class NodeSet:
    """A node set kept up for benches in other processes (``hdd-launch --mode processes``).

    ``with NodeSet("processes", ["shaker", "drive_plant", "accel_pair", "servo"]) as nodes:`` starts
    them in a ROS domain of their own (``nodes.domain``); a ``bench_node`` or a script with
    ``Bench(mode="external")`` in that domain then runs campaigns on them, one at a time.
    """

    def __init__(self, mode: str, names, log_dir: Path | str = "bags/logs"):
        from hdd_bench.run.graph.processes import node_names
        if mode not in ("processes", "single"):
            raise ConfigError(f"node set mode {mode!r}: processes or single")
        unknown = [n for n in names if n not in node_names()]
        if unknown:
            raise ConfigError(f"nodes {', '.join(unknown)} unknown; known: {', '.join(node_names())}")
        self.mode, self.names, self.log_dir = mode, list(names), Path(log_dir)
        self.graph = None

    def __enter__(self) -> "NodeSet":
        from hdd_bench.run.graph.runner import GraphRunner
        self.graph = GraphRunner(self.mode, self.log_dir, role="nodes").__enter__()
        self.graph.ensure_nodes(self.names)
        return self

    def __exit__(self, *exc) -> bool:
        if self.graph is not None:
            self.graph.__exit__(None, None, None)
            self.graph = None
        return False

    @property
    def domain(self) -> int:
        return self.graph.domain

    def pids(self) -> dict[str, int]:
        import os
        return self.graph.procs.pids() if self.graph.procs else {n: os.getpid() for n in self.names}

    def dead(self) -> list[str]:
        """Nodes whose process has ended (processes mode)."""
        return [n for n in self.names if self.graph.procs is not None and not self.graph.procs.alive(n)]
