"""Run configuration: schema defaults, a named drive configuration, overrides.

Layers, each validated against the node schemas with the file it came from:

1. the schema defaults (``config/params/defaults.yaml`` is generated from them);
2. a drive configuration, ``config/drives/<name>.yaml`` (or a path);
3. campaign defaults, then the run's own overrides.

Nothing runs until every layer of every run has passed.
"""
from __future__ import annotations

import copy
import hashlib
import json
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from hdd_controllers.schema import DISTURBANCE_OBSERVER, FXLMS_FF, IIR_FF, SERVO
from hdd_plant.params import ConfigError, Param, Schema, flatten
from hdd_plant.schema import ACCEL_PAIR, DRIVE_PLANT
from hdd_shaker.schema import PROFILES, SHAKER

from . import __version__

BENCH = Schema("bench", "sequences runs, owns the simulated clock, records bags", (
    Param("sample_time_s", "float", 50e-6, "s", "base sample period Ts shared by every node (20 kHz)",
          min=1e-6, max=1e-3),
    Param("seed", "int", 1, "1", "run seed; every node's generator is seeded from it", min=0),
    Param("duration_s", "float", 0.0, "s", "run length in simulated time (0 = the profile's default)", min=0),
    Param("settle_s", "float", 0.2, "s", "start of the analysed window (transients excluded)", min=0),
    Param("drive", "str", "rigid_once", "", "named drive configuration: config/drives/<name>.yaml, or a path"),
    Param("pes_limit_m", "float", 100e-6, "m",
          "a |PES| beyond this stops the run as diverged (a track is 12.7 um at 2000 tpi; fb shock peaks ~10 um)",
          min=0, min_open=True),
    Param("stall_timeout_s", "float", 10.0, "s",
          "graph modes: a run with no new sample for this long (wall time) stops as stalled, naming the node",
          min=0.5),
    Param("on_failure", "str", "continue", "",
          "what a campaign does after a failed run: go on with the next run, or stop (the rest are recorded "
          "as not run)", choices=("continue", "stop")),
    Param("dac_saturation", "str", "warn", "",
          "a run whose DAC clipped: 'warn' names it in the status record, 'fail' fails the run",
          choices=("warn", "fail")),
    Param("allow_unstable", "bool", False, "",
          "run a configuration whose linearized closed loop is unstable (refused before the run otherwise); "
          "the PES limit then stops it", ),
))

NODE_SCHEMAS: dict[str, Schema] = {s.node: s for s in (SHAKER, DRIVE_PLANT, ACCEL_PAIR, SERVO, IIR_FF, FXLMS_FF,
                                                         DISTURBANCE_OBSERVER)}
ALL_SCHEMAS: dict[str, Schema] = {"bench": BENCH, **NODE_SCHEMAS}

# EXPERIMENTS.md controller sets -> active controller nodes
CONTROLLER_SETS: dict[str, tuple[str, ...]] = {
    "fb": ("servo",),
    "iir": ("servo", "iir_ff"),
    "fxlmsad": ("servo", "fxlms_ff"),
    "fxlms": ("servo", "fxlms_ff"),
    "dob": ("servo", "disturbance_observer"),
    "dobq400": ("servo", "disturbance_observer"),
    "fxlmsdob": ("servo", "fxlms_ff", "disturbance_observer"),
}
# what a controller set sets besides choosing nodes (EXPERIMENTS.md), applied after the drive
SET_PARAMS: dict[str, dict[str, dict]] = {
    "fxlmsad": {"fxlms_ff": {"mode": "adapt"}},
    "fxlms": {"fxlms_ff": {"mode": "frozen"}},
    "dob": {"disturbance_observer": {"q_cutoff_hz": 5000.0}},
    "dobq400": {"disturbance_observer": {"q_cutoff_hz": 400.0}, "drive_plant": {"pes.noise_rms_m": 0.05e-6}},
    "fxlmsdob": {"fxlms_ff": {"mode": "frozen"}, "disturbance_observer": {"q_cutoff_hz": 5000.0}},
}
IMPLEMENTED_CONTROLLERS = {"servo", "iir_ff", "fxlms_ff", "disturbance_observer"}
SEED_STREAMS = {"shaker": 1, "drive_plant": 2, "accel_pair": 3}


def config_dir() -> Path:
    """The repository's ``config`` folder (``HDD_BENCH_CONFIG`` overrides)."""
    env = os.environ.get("HDD_BENCH_CONFIG")
    if env:
        return Path(env)
    here = Path(__file__).resolve()
    for parent in here.parents:
        if (parent / "config" / "drives").is_dir():
            return parent / "config"
    return Path.cwd() / "config"


class _Loader(yaml.SafeLoader):
    """SafeLoader that also reads ``5e-05`` as a number (YAML 1.2), as people write it."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
    |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
    |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
    |[-+]?\.(?:inf|Inf|INF)
    |\.(?:nan|NaN|NAN))$""", re.X),
    list("-+0123456789."))


def load_yaml(path: Path) -> dict:
    """YAML mapping from ``path``; syntax errors and non-mappings become ConfigError."""
    try:
        text = Path(path).read_text()
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read ({exc.strerror})") from None
    try:
        data = yaml.load(text, Loader=_Loader)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        raise ConfigError(f"{path}:{where}: YAML syntax error: {getattr(exc, 'problem', exc)}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping at the top level, got {type(data).__name__}")
    return data


def load_param_file(path: Path) -> dict[str, dict]:
    """A ROS 2 parameter file -> ``{node: {flat params}}`` (not yet merged)."""
    data = load_yaml(path)
    out = {}
    for node, body in data.items():
        if node not in ALL_SCHEMAS:
            raise ConfigError(f"{path}: unknown node {node!r}; known: {', '.join(ALL_SCHEMAS)}")
        if not isinstance(body, dict) or set(body) != {"ros__parameters"}:
            raise ConfigError(f"{path}: {node}: expected exactly one key 'ros__parameters' under the node name")
        out[node] = flatten(body["ros__parameters"] or {})
    return out


def drive_file(name: str) -> Path:
    """The file of a named drive configuration (or ``name`` itself if it is a path)."""
    p = Path(name)
    if p.suffix in (".yaml", ".yml"):
        return p
    f = config_dir() / "drives" / f"{name}.yaml"
    if not f.exists():
        known = sorted(x.stem for x in (config_dir() / "drives").glob("*.yaml"))
        raise ConfigError(f"drive {name!r}: no {f}; named drive configurations: {', '.join(known)}")
    return f


def merge_layers(layers: list[tuple[str, dict[str, dict]]]) -> dict[str, dict]:
    """Validate every layer against the schemas and overlay them in order."""
    values: dict[str, dict] = {node: {} for node in ALL_SCHEMAS}
    for where, layer in layers:
        for node, flat in layer.items():
            if node not in ALL_SCHEMAS:
                raise ConfigError(f"{where}: unknown node {node!r}; known: {', '.join(ALL_SCHEMAS)}")
            ALL_SCHEMAS[node].validate(flat, where)   # checks keys and values of this layer alone
            values[node].update(flatten(flat))
    return {node: ALL_SCHEMAS[node].validate(v, "merged configuration") for node, v in values.items()}


def _origins(layers: list[tuple[str, dict[str, dict]]]) -> dict[tuple[str, str], str]:
    """(node, key) -> the last layer that set it, so an error found later can name the file."""
    out = {}
    for where, layer in layers:
        for node, flat in layer.items():
            for key in flatten(flat or {}):
                out[(node, key)] = where
    return out


def _name_origin(exc: ConfigError, origins: dict[tuple[str, str], str]) -> ConfigError:
    """Prefix a core's ``node: key = value ...`` message with where the value came from."""
    m = re.match(r"(\w+): ([\w.]+) = ", str(exc))
    where = origins.get((m.group(1), m.group(2))) if m else None
    return ConfigError(f"{where}: {exc}") if where else exc


def node_seed(run_seed: int, node: str) -> int:
    """A node's generator seed, derived from the run seed (independent streams)."""
    return int(np.random.SeedSequence([run_seed, SEED_STREAMS[node]]).generate_state(1)[0])


@dataclass
class RunConfig:
    """Everything a run needs, validated; ``to_json`` is what the bag stores."""

    run_id: str
    profile: str
    controller_set: str
    params: dict[str, dict]

    @property
    def bench(self) -> dict:
        return self.params["bench"]

    @property
    def controllers(self) -> tuple[str, ...]:
        return CONTROLLER_SETS[self.controller_set]

    @property
    def ts(self) -> float:
        return self.bench["sample_time_s"]

    @property
    def samples(self) -> int:
        return int(round(self.bench["duration_s"] / self.ts))

    def to_json(self) -> dict:
        body = {"run_id": self.run_id, "profile": self.profile, "controller_set": self.controller_set,
                "controllers": list(self.controllers), "version": __version__,
                "params": {n: self.params[n] for n in ("bench", "shaker", "drive_plant", "accel_pair")
                           + tuple(c for c in self.controllers if c in self.params)}}
        # weights loaded from another run are that run's result, not this run's configuration:
        # the hash names their source, so resuming a campaign recognises the run before it loads them
        view = copy.deepcopy(body)
        ff = view["params"].get("fxlms_ff")
        if ff and ff.get("weights_from"):
            ff["weights"] = f"from {ff['weights_from']}"
        body["config_hash"] = config_hash(view)
        return body


def config_hash(obj) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True).encode()).hexdigest()[:16]


def check_cores(params: dict[str, dict]) -> float | None:
    """Build every core once so a value the schemas cannot judge alone (a hold
    period that is not a whole number of samples, a delay shorter than the hold,
    a band above Nyquist) is refused before any run; returns the profile's own
    duration, if it has one."""
    from hdd_controllers.dob import DisturbanceObserver
    from hdd_controllers.feedforward import IirFeedforward
    from hdd_controllers.fxlms import FxlmsFeedforward
    from hdd_controllers.lead_lag import LeadLagServo
    from hdd_plant.accelerometer import AccelerometerPair
    from hdd_plant.drive import DrivePlant
    from hdd_shaker.shaker import Shaker
    try:
        shaker = Shaker(params["shaker"])
        DrivePlant(params["drive_plant"])
        AccelerometerPair(params["accel_pair"])
        LeadLagServo(params["servo"])
        # designed parts are checked once they are there (the second call, after design)
        if params["iir_ff"]["b"] and params["iir_ff"]["a"]:
            IirFeedforward(params["iir_ff"])
        obs = params["disturbance_observer"]
        if obs["inverse.b"] and obs["inverse.a"] and obs["delay_samples"]:
            DisturbanceObserver(obs)
        ff = params["fxlms_ff"]
        if ff["g_out_hat.impulse"]:
            # weights a campaign loads later are checked then; stand-ins let the rest be checked now
            FxlmsFeedforward({**ff, "weights": ff["weights"] or ([0.0] * ff["taps"] if ff["weights_from"] else []),
                              "mu": ff["mu"] or 1.0})
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    return shaker.natural_duration_s()


def build_run(profile: str, controller_set: str, *, drive: str | None = None,
              layers: list[tuple[str, dict[str, dict]]] = (), bench: dict | None = None,
              run_id: str | None = None, weights_loader=None) -> RunConfig:
    """Assemble and validate one run.

    Parameters
    ----------
    profile : str
        A named profile of EXPERIMENTS.md (``sine40``, ``random``, ...).
    controller_set : str
        ``fb``, ``iir``, ... (EXPERIMENTS.md).
    drive : str, optional
        Named drive configuration or file; default the bench parameter ``drive``.
    layers : list of (where, {node: params})
        Overrides after the drive configuration, in order.
    bench : dict, optional
        Bench parameters (seed, duration_s, ...), overriding the layers.
    weights_loader : callable, optional
        ``ref -> weights or None`` for ``fxlms_ff.weights_from``; default: a bag directory.
    """
    weights_loader = weights_loader or load_weights_from_bag
    if profile not in PROFILES:
        raise ConfigError(f"profile {profile!r} is not a named profile; known: {', '.join(PROFILES)}")
    if controller_set not in CONTROLLER_SETS:
        raise ConfigError(f"controller set {controller_set!r} unknown; known: {', '.join(CONTROLLER_SETS)}")
    missing = [c for c in CONTROLLER_SETS[controller_set] if c not in IMPLEMENTED_CONTROLLERS]
    if missing:
        raise ConfigError(f"controller set {controller_set!r} needs {', '.join(missing)}, which this version of "
                          f"the bench does not have yet; available sets: "
                          f"{', '.join(k for k, v in CONTROLLER_SETS.items() if set(v) <= IMPLEMENTED_CONTROLLERS)}")
    preset = PROFILES[profile]
    preset_bench = {k: v for k, v in preset["bench"].items() if v is not None}
    default_duration = preset["bench"]["duration_s"]
    bench_layer = dict(bench or {})
    layers = [("profile " + profile, {"shaker": preset["shaker"], "bench": preset_bench})] + list(layers)
    pre = merge_layers(layers + [("bench options", {"bench": bench_layer})])
    drive_name = drive or pre["bench"]["drive"]
    dfile = drive_file(drive_name)
    set_layer = [(f"controller set {controller_set}", SET_PARAMS[controller_set])] if controller_set in SET_PARAMS else []
    all_layers = [(str(dfile), load_param_file(dfile))] + set_layer + layers + [
        ("bench options", {"bench": {**bench_layer, "drive": drive_name}})]
    params = merge_layers(all_layers)
    b = params["bench"]
    ts = b["sample_time_s"]
    origins = _origins(all_layers)
    for node in ("shaker", "drive_plant", "accel_pair", "servo", "iir_ff", "fxlms_ff", "disturbance_observer"):
        where = origins.get((node, "sample_time_s"))
        if where is not None and abs(params[node]["sample_time_s"] - ts) > 1e-15:
            # every node runs at the base period; a node's own value would be silently replaced
            raise ConfigError(f"{where}: {node}: sample_time_s = {params[node]['sample_time_s']} s differs from "
                              f"bench.sample_time_s = {ts} s; every node runs at the base period: set "
                              f"bench.sample_time_s instead (or remove the key)")
        params[node]["sample_time_s"] = ts
    for node in SEED_STREAMS:
        params[node]["seed"] = node_seed(b["seed"], node)
    try:
        natural = check_cores(params)
    except ConfigError as exc:
        raise _name_origin(exc, origins) from None
    if b["duration_s"] == 0.0:
        b["duration_s"] = natural if natural is not None else default_duration
    if b["duration_s"] <= b["settle_s"]:
        raise ConfigError(f"run {profile}_{controller_set}: bench.duration_s = {b['duration_s']} s must exceed "
                          f"bench.settle_s = {b['settle_s']} s, or nothing is left to analyse")
    rid = run_id or f"{profile}_{controller_set}"
    run = RunConfig(rid, profile, controller_set, copy.deepcopy(params))
    check_feedback_stable(run, origins)
    try:
        design_controllers(run, weights_loader)
        check_cores(run.params)
    except ConfigError as exc:
        raise _name_origin(exc, origins) from None
    check_observer_loop_stable(run)
    return run


def _unstable(run: RunConfig, what: str, detail: str) -> ConfigError:
    return ConfigError(f"run {run.run_id}: {what} is unstable ({detail}); check the drive_plant and servo values "
                       "(e.g. servo.gain_scale, the drive file), or set bench.allow_unstable: true to run it anyway "
                       "and let bench.pes_limit_m stop it")


def check_feedback_stable(run: RunConfig, origins: dict | None = None) -> None:
    """Refuse a drive and servo whose feedback loop, linearized, has a pole on or outside |z| = 1."""
    from .loop import OpenLoop
    p = run.params
    if p["bench"]["allow_unstable"]:
        return
    try:
        ol = OpenLoop(p["drive_plant"], p["servo"])
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    poles = ol.closed_loop_poles()
    z = poles[np.argmax(np.abs(poles))]
    if abs(z) >= 1.0:
        f = abs(np.angle(z)) / (2 * np.pi * p["bench"]["sample_time_s"])
        wheres = sorted({w for (node, _), w in (origins or {}).items() if node in ("drive_plant", "servo")})
        raise _unstable(run, "the feedback loop of this drive and servo",
                        f"closed-loop pole at |z| = {abs(z):.4f}, {f:.0f} Hz; values from {', '.join(wheres)}")


_OBSERVER_LOOP: dict[str, tuple[bool, float]] = {}   # the linear loop depends on these keys only


def check_observer_loop_stable(run: RunConfig) -> None:
    """With the disturbance observer, the linearized loop's impulse response must die out."""
    from .design import linear_loop_decays
    p = run.params
    if p["bench"]["allow_unstable"] or "disturbance_observer" not in run.controllers:
        return
    key = json.dumps([p["bench"]["sample_time_s"], p["drive_plant"], p["servo"], p["disturbance_observer"]],
                     sort_keys=True)
    if key not in _OBSERVER_LOOP:
        _OBSERVER_LOOP[key] = linear_loop_decays(p, ("servo", "disturbance_observer"))
    stable, ratio = _OBSERVER_LOOP[key]
    if not stable:
        raise _unstable(run, "the loop with the disturbance observer", f"its impulse response does not die out: "
                        f"tail/peak {ratio:.2g} after 0.2 s; `hdd-bench dob-design` shows the margins")


def load_weights_from_bag(ref: str):
    """``weights_from`` as a bag directory: its final weights (None: not a path, a campaign run id)."""
    from .bag import BagError, final_weights
    if "/" not in ref and not Path(ref).exists():
        return None
    try:
        return final_weights(ref)
    except BagError as exc:
        raise ConfigError(f"fxlms_ff: weights_from = {ref}: {exc}") from None


def design_controllers(run: RunConfig, weights_loader=load_weights_from_bag) -> None:
    """Design whatever the run's controllers need from its drive (:mod:`hdd_bench.design`)."""
    from .design import design_disturbance_observer, design_feedforward, design_fxlms
    c = run.controllers
    if "iir_ff" in c:
        design_feedforward(run.params)
    if "disturbance_observer" in c:
        design_disturbance_observer(run.params)
    if "fxlms_ff" in c:
        design_fxlms(run, weights_loader)
