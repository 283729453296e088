"""Run configuration: schema defaults, a named drive configuration, overrides.

Layers, each validated against the node schemas (:mod:`hdd_bench.core.bench_schema`) with the file
it came from:

1. the schema defaults (``hdd-bench params --write DIR`` writes them as parameter files);
2. a drive configuration, ``config/drives/<name>.yaml`` (or a path);
3. the controller set's parameters (``config/controller_sets.yaml`` or the campaign's own sets);
4. campaign defaults, then the run's own overrides.

Nothing runs until every layer of every run has passed.
"""
from __future__ import annotations

import functools
import re
from pathlib import Path

import numpy as np

from hdd_bench.core import BASE_NODES, Catalogue, ControllerSet, RunConfig, all_schemas, config_dir, load_yaml, run_id_of
from hdd_bench.run.design import BenchDesignContext, design_order
from hdd_bench.run.direct import ControllerFailed, FixedBlocks, copy_params, params_key
from hdd_bench.run.stability import PoleCheck, impulse_check, modelled_controllers, pole_check
from hdd_bench.run.stages import run_stages
from hdd_common.params import ConfigError, Schema, flatten
from hdd_plant.accelerometer import AccelerometerPair
from hdd_plant.drive import DrivePlant
from hdd_shaker.schema import PROFILES
from hdd_shaker.shaker import Shaker

SEED_STREAMS = {"shaker": 1, "drive_plant": 2, "accel_pair": 3}


_PARSED: dict[tuple, dict] = {}      # (path, mtime, size) -> a parameter file's text parsed, for load_param_file


def load_param_file(path: Path, schemas: dict[str, Schema] | None = None) -> dict[str, dict]:
    """A ROS 2 parameter file -> ``{node: {flat params}}`` (not yet merged).

    A file is parsed once per process while it is unchanged (its path, modification time and
    size): a population builds every run on the same drive file, and parsing its YAML took a
    third of a run's build (docs/performance.md); each call gets its own copy."""
    try:
        st = Path(path).stat()
        key = (str(path), st.st_mtime_ns, st.st_size)
    except OSError:
        key = None            # load_yaml says what is wrong with it
    if key is None or key not in _PARSED:
        data = load_yaml(path)
        if key is not None:
            if len(_PARSED) > 16:
                _PARSED.clear()
            _PARSED[key] = data
    else:
        data = _PARSED[key]
    data = copy_params(data)
    schemas = schemas or all_schemas()
    out = {}
    for node, body in data.items():
        if node not in schemas:
            raise ConfigError(f"{path}: unknown node {node!r}; known: {', '.join(schemas)}")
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


def merge_layers(layers: list[tuple[str, dict[str, dict]]], schemas: dict[str, Schema]) -> dict[str, dict]:
    """Validate every layer against the schemas and overlay them in order."""
    values: dict[str, dict] = {node: {} for node in schemas}
    for where, layer in layers:
        for node, flat in layer.items():
            if node not in schemas:
                raise ConfigError(f"{where}: unknown node {node!r}; known: {', '.join(schemas)}")
            schemas[node].check_values(flat, where)   # keys and values of this layer alone, no defaults
            values[node].update(flatten(flat))
    return {node: schemas[node].validate(v, "merged configuration") for node, v in values.items()}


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


@functools.lru_cache(maxsize=256)
def node_seed(run_seed: int, node: str) -> int:
    """A node's generator seed, derived from the run seed (independent streams); a population's
    runs mostly share their run seed, so it is derived once per process."""
    return int(np.random.SeedSequence([run_seed, SEED_STREAMS[node]]).generate_state(1)[0])


def check_cores(params: dict[str, dict]) -> float | None:
    """Build the fixed blocks' cores once, so a value the schemas cannot judge alone (a hold period
    that is not a whole number of samples, a band above Nyquist) is refused before any run; returns
    the profile's own duration, if it has one."""
    try:       # the designs the run's cores take again (FixedBlocks: made once per parameter values)
        shaker = FixedBlocks.template(Shaker, params["shaker"])
        FixedBlocks.template(DrivePlant, params["drive_plant"])
        FixedBlocks.template(AccelerometerPair, params["accel_pair"])
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    return shaker.natural_duration_s()


def check_controller_cores(run: RunConfig) -> None:
    """Build each active controller's core from its (designed) parameters: a refusal names it."""
    for name, spec in run.specs.items():
        if spec.external or name in run.pending:
            continue
        try:
            spec.make_core(run.params[name])
        except ConfigError:
            raise
        except ValueError as exc:
            raise ConfigError(str(exc) if str(exc).startswith(name) else f"{name}: {exc}") from None
        except Exception as exc:     # a plugin's bug: named, not a traceback
            raise ConfigError(f"{name} ({spec.source}): its core could not be built: "
                              f"{type(exc).__name__}: {exc}") from None


def build_run(profile: str, controller_set, *, drive: str | None = None,
              layers: list[tuple[str, dict[str, dict]]] = (), bench: dict | None = None,
              run_id: str | None = None, weights_loader=None, catalogue: Catalogue | None = None,
              drive_layer: tuple[str, dict[str, dict]] | None = None) -> RunConfig:
    """Assemble, design and validate one run (:func:`build_stages`, taken to its end).

    Parameters
    ----------
    profile : str
        A named profile (``sine40``, ``random``, ...).
    controller_set : str, list of str or ControllerSet
        A set's name (``fb``, ``iir``, ..., or one the catalogue knows), the controllers of an
        ad-hoc set (``servo+iir_ff`` or ``["servo", "iir_ff"]``: :func:`hdd_bench.core.resolve_controllers`),
        or a set itself.
    drive : str, optional
        Named drive configuration or file; default the bench parameter ``drive``.
    layers : list of (where, {node: params})
        Overrides after the drive configuration and the set's parameters, in order.
    bench : dict, optional
        Bench parameters (seed, duration_s, ...), overriding the layers.
    weights_loader : callable, optional
        ``ref -> weights or None`` for ``fxlms_ff.weights_from``; default: a bag directory.
    catalogue : Catalogue, optional
        The controllers and sets to resolve names in (default: the registered controllers and
        ``config/controller_sets.yaml``).
    drive_layer : (str, {node: params}), optional
        The drive configuration's file and its parameters (:func:`load_param_file`), read already
        by the caller (a population's runs, built where they run, all take the one its main
        process read); default: read from ``drive``'s file.
    """
    return run_stages(build_stages(profile, controller_set, drive=drive, layers=layers, bench=bench, run_id=run_id,
                                   weights_loader=weights_loader, catalogue=catalogue, drive_layer=drive_layer))


def build_stages(profile: str, controller_set, *, drive: str | None = None,
                 layers: list[tuple[str, dict[str, dict]]] = (), bench: dict | None = None,
                 run_id: str | None = None, weights_loader=None, catalogue: Catalogue | None = None,
                 drive_layer: tuple[str, dict[str, dict]] | None = None):
    """:func:`build_run` as a generator of its stages (:mod:`hdd_bench.run.stages`): it yields the
    name of each stage before it starts it and returns the :class:`RunConfig`.  The layers are
    merged and validated, then the fixed blocks' cores built (``build``), the feedback loop
    checked (``stability``), the controllers designed (``design``) and the loop with them
    checked (``stability``); the parameters are :func:`build_run`'s."""
    weights_loader = weights_loader or load_weights_from_bag
    catalogue = catalogue or Catalogue.load()
    if profile not in PROFILES:
        raise ConfigError(f"profile {profile!r} is not a named profile; known: {', '.join(PROFILES)}")
    if isinstance(controller_set, ControllerSet):
        cset = controller_set
    else:               # a set's name, controllers joined by '+', or a list of them
        from hdd_bench.core import resolve_controllers
        named = resolve_controllers(controller_set, catalogue)
        cset = catalogue.get(named) if isinstance(named, str) else catalogue.unnamed_set(named)
    specs = catalogue.specs_of(cset)
    schemas = all_schemas(catalogue.specs)
    preset = PROFILES[profile]
    preset_bench = {k: v for k, v in preset["bench"].items() if v is not None}
    default_duration = preset["bench"]["duration_s"]
    bench_layer = dict(bench or {})
    layers = [("profile " + profile, {"shaker": preset["shaker"], "bench": preset_bench})] + list(layers)
    if not drive:         # the layers name it (each is validated again below, with the drive's own)
        drive = merge_layers(layers + [("bench options", {"bench": bench_layer})], schemas)["bench"]["drive"]
    drive_name = drive
    if drive_layer is None:
        dfile = drive_file(drive_name)
        drive_layer = (str(dfile), load_param_file(dfile, schemas))
    set_layer = [(f"controller set {cset.name} ({cset.source})", cset.params)] if cset.params else []
    all_layers = [drive_layer] + set_layer + layers + [
        ("bench options", {"bench": {**bench_layer, "drive": drive_name}})]
    params = merge_layers(all_layers, schemas)
    b = params["bench"]
    ts = b["sample_time_s"]
    origins = _origins(all_layers)
    for node in BASE_NODES + tuple(specs):
        if "sample_time_s" not in params[node]:
            continue
        where = origins.get((node, "sample_time_s"))
        if where is not None and abs(params[node]["sample_time_s"] - ts) > 1e-15:
            # every node runs at the base period; a node's own value would be silently replaced
            raise ConfigError(f"{where}: {node}: sample_time_s = {params[node]['sample_time_s']} s differs from "
                              f"bench.sample_time_s = {ts} s; every node runs at the base period: set "
                              f"bench.sample_time_s instead (or remove the key)")
        params[node]["sample_time_s"] = ts
    for node in SEED_STREAMS:
        params[node]["seed"] = node_seed(b["seed"], node)
    yield "build"
    try:
        natural = check_cores(params)
    except ConfigError as exc:
        raise _name_origin(exc, origins) from None
    if b["duration_s"] == 0.0:
        b["duration_s"] = natural if natural is not None else default_duration
    if b["duration_s"] <= b["settle_s"]:
        raise ConfigError(f"run {profile}_{cset.name}: bench.duration_s = {b['duration_s']} s must exceed "
                          f"bench.settle_s = {b['settle_s']} s, or nothing is left to analyse; lower it, e.g. "
                          "--set bench.settle_s=0.01 (bench: {settle_s: 0.01} in a campaign file)")
    rid = run_id or run_id_of(profile, cset.name)
    run = RunConfig(rid, profile, cset.name, copy_params(params), specs, cset.source)
    yield "stability"
    check_feedback_stable(run, origins)
    yield "design"
    try:
        design_controllers(run, weights_loader)
        check_controller_cores(run)
    except ConfigError as exc:
        raise _name_origin(exc, origins) from None
    yield "stability"
    check_loop_stable(run)
    return run


def _unstable(run: RunConfig, what: str, detail: str) -> ConfigError:
    return ConfigError(f"run {run.run_id}: {what} is unstable ({detail}); check the drive_plant and servo values "
                       "(e.g. servo.gain_scale, the drive file), or set bench.allow_unstable: true to run it anyway "
                       "and let bench.pes_limit_m stop it")


_FEEDBACK_POLE: dict[tuple, complex] = {}    # the feedback loop's largest pole, by its plant and servo values


def check_feedback_stable(run: RunConfig, origins: dict | None = None) -> None:
    """Refuse a drive and servo whose feedback loop, linearized, has a pole on or outside |z| = 1
    (found once per process for the same drive_plant and servo values)."""
    from hdd_bench.analysis import OpenLoop
    p = run.params
    if p["bench"]["allow_unstable"]:
        return
    key = (params_key(p["drive_plant"]), params_key(p["servo"]))
    if key not in _FEEDBACK_POLE:          # a drive's runs share its plant and servo
        try:
            ol = OpenLoop(p["drive_plant"], p["servo"], plant=FixedBlocks.template(DrivePlant, p["drive_plant"]))
        except ValueError as exc:
            raise ConfigError(str(exc)) from None
        poles = ol.closed_loop_poles()
        if len(_FEEDBACK_POLE) > 256:
            _FEEDBACK_POLE.clear()
        _FEEDBACK_POLE[key] = poles[np.argmax(np.abs(poles))]
    z = _FEEDBACK_POLE[key]
    if abs(z) >= 1.0:
        f = abs(np.angle(z)) / (2 * np.pi * p["bench"]["sample_time_s"])
        wheres = sorted({w for (node, _), w in (origins or {}).items() if node in ("drive_plant", "servo")})
        raise _unstable(run, "the feedback loop of this drive and servo",
                        f"closed-loop pole at |z| = {abs(z):.4f}, {f:.0f} Hz; values from {', '.join(wheres)}")


_LOOP_CHECKED: dict[tuple, object] = {}   # the verdicts, by the keys the linear loop depends on


def loop_verdict(run: RunConfig):
    """The stability check the bench makes before ``run``: a :class:`PoleCheck` of the modelled
    controllers when every in-loop one declares a model, an :class:`ImpulseCheck` of the in-loop
    ones when one does not, None when only the servo is left (:func:`check_feedback_stable`'s)."""
    p = run.params
    loop = [n for n, s in run.specs.items() if s.in_loop and not s.external]
    modelled = modelled_controllers(run)
    unmodelled = [n for n in loop if n not in modelled]
    if unmodelled:
        names, method = loop, "impulse"
    elif modelled != ["servo"] and "servo" in modelled:
        names, method = modelled, "poles"
    else:
        return None
    horizon = p["bench"]["stability_horizon_s"]
    key = (method, horizon, p["bench"]["sample_time_s"], params_key(p["drive_plant"]), params_key(p["accel_pair"]),
           *[(n, params_key(p[n])) for n in names])
    if key not in _LOOP_CHECKED:
        _LOOP_CHECKED[key] = pole_check(run, names) if method == "poles" else impulse_check(run, names, horizon)
    return _LOOP_CHECKED[key]


def check_loop_stable(run: RunConfig) -> None:
    """With a controller besides the servo, the linearized loop must be stable (:func:`loop_verdict`);
    a controller that fails in the impulse check refuses the run, named."""
    if run.params["bench"]["allow_unstable"]:
        return
    try:
        verdict = loop_verdict(run)
    except ControllerFailed as exc:
        loop = [n for n, s in run.specs.items() if s.in_loop and not s.external]
        raise ConfigError(f"run {run.run_id}: the stability check before the run (the linearized loop's impulse "
                          f"response with {', '.join(loop)}) failed: {exc}; fix the controller, or set "
                          "bench.allow_unstable: true to skip the check and let the run show it") from None
    if verdict is None or verdict.stable:
        return
    if isinstance(verdict, PoleCheck):
        others = [n for n in verdict.controllers if n != "servo"]
        if verdict.culprit:
            blame = (f"without {verdict.culprit} it is stable, so {verdict.culprit}'s values allow it "
                     f"({verdict.culprit}: {_short_params(run.params[verdict.culprit])})")
        else:
            blame = f"no one of {', '.join(others)} alone makes it so: their combination does"
        raise ConfigError(f"run {run.run_id}: the loop with {', '.join(others)} is unstable ({verdict.words()}, "
                          f"z = {verdict.pole.real:.6f}{verdict.pole.imag:+.6f}j, from the declared linear models); "
                          f"{blame}; change them (`hdd-bench loop --controllers {'+'.join(verdict.controllers)}` "
                          "shows the loop), or set bench.allow_unstable: true to run it anyway")
    loop = [n for n, s in run.specs.items() if s.in_loop and not s.external]
    unmodelled = [n for n in loop if n not in modelled_controllers(run)]
    raise _unstable(run, f"the loop with {', '.join(n for n in loop if n != 'servo')}",
                    f"its {verdict.words()}: it does not decay; {', '.join(unmodelled)} declares no linear model, "
                    "so the check simulated the loop; declare one for the exact check from the poles, or raise "
                    "bench.stability_horizon_s for a slowly ringing but stable loop")


def _short_params(values: dict) -> str:
    """A controller's scalar parameters, for a message (lists and designed arrays left out)."""
    return ", ".join(f"{k} = {v:g}" if isinstance(v, float) else f"{k} = {v}"
                     for k, v in values.items() if isinstance(v, (int, float, str)) and not isinstance(v, bool)
                     and k != "sample_time_s")


def load_weights_from_bag(ref: str):
    """``weights_from`` as a bag directory: its final weights (None: not a path, a campaign run id)."""
    from hdd_bench.bags import BagError, final_weights
    if "/" not in ref and not Path(ref).exists():
        return None
    try:
        return final_weights(ref)
    except BagError as exc:
        raise ConfigError(f"fxlms_ff: weights_from = {ref}: {exc}") from None


def design_controllers(run: RunConfig, weights_loader=load_weights_from_bag) -> None:
    """Run each active controller's design hook, the loop's controllers first."""
    ctx = BenchDesignContext(run, weights_loader)
    for name in design_order(run):
        spec = run.specs[name]
        if spec.design is None:
            continue
        try:
            spec.design(ctx)
        except ConfigError:
            raise
        except ControllerFailed as exc:     # a controller failed in the loop the design simulated
            raise ConfigError(f"{name} ({spec.source}): its design ran the loop (a pilot run or an impulse "
                              f"response), which failed: {exc}") from None
        except Exception as exc:       # a plugin's design bug: named, not a traceback
            raise ConfigError(f"{name} ({spec.source}): its design failed: {type(exc).__name__}: {exc}") from None
