"""Campaign files: a YAML list of runs, every run validated before the first starts.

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
      - profiles: [sine100]
        controllers: [dob]
        sweep: {disturbance_observer.q_cutoff_hz: [1500, 3000]}   # sine100_dob~q_cutoff_hz=1500, ...

Run ids are ``<profile>_<controller set>`` , with ``@<tag>``
when a run entry carries a tag and ``~<key>=<value>,...`` for a point of its sweep
(:mod:`hdd_bench.plans.sweeps`).

Frozen FxLMS runs (``fxlms``, ``fxlmsdob``) start from the final weights of the campaign's
``train_fxlmsad`` run with the same tag unless ``fxlms_ff.weights_from`` names another run or
a bag; runs are reordered so that every training run comes before the runs that load it.
"""
from __future__ import annotations

from pathlib import Path

from hdd_bench import __version__
from hdd_bench.core import Catalogue, builtin_sets, config_hash, load_yaml, parse_run_id, run_id_of
from hdd_bench.plans.sweeps import SWEEP_KEYS, parse_sweep
from hdd_bench.run import build_run, load_weights_from_bag
from hdd_common.params import ConfigError

TOP_KEYS = {"campaign", "description", "defaults", "runs", "controller_sets", "external_controllers"}
DEFAULT_KEYS = {"drive", "bench", "params"}
RUN_KEYS = {"profiles", "controllers", "drive", "tag", "bench", "params"} | SWEEP_KEYS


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
        profiles = name_list(entry["profiles"], f"{where}: profiles")
        names = name_list(entry["controllers"], f"{where}: controllers")
        sets = [catalogue.get(name, f"{where}: controllers") for name in names]
        sweep = parse_sweep(entry, where, catalogue, sets)
        for profile in profiles:
            for cset in sets:
                for point in (sweep.points if sweep else [None]):
                    ids = sweep.id_point(point) if sweep else ()
                    try:
                        rid = run_id_of(profile, cset.name, tag, ids)
                    except ConfigError as exc:
                        raise ConfigError(f"{where}: {exc}") from None
                    if rid in seen:
                        raise ConfigError(f"{where}: run {rid} appears twice; give one of them a tag")
                    seen.add(rid)
                    run_layers, run_bench, run_drive = layers, bench, drive
                    if sweep:
                        # the point's values go on top of everything else the run is given
                        run_layers = layers + [(f"{where}: sweep point {sweep.text(point)}", sweep.layer(point))]
                        run_bench = {**bench, **sweep.bench(point)}
                        run_drive = run_bench.get("drive", drive)
                    if cset.weights_from_run:
                        train = training_run(cset.weights_from_run, tag, ids, profiles, names)
                        run_layers = [(f"controller set {cset.name}: loads the weights of {train}",
                                       {"fxlms_ff": {"weights_from": train}})] + run_layers
                    try:
                        runs.append(build_run(profile, cset, drive=run_drive, layers=run_layers, bench=run_bench,
                                              run_id=rid, weights_loader=_defer_run_ids, catalogue=catalogue))
                    except ConfigError as exc:
                        # a value's origin may be this entry already: say the place once
                        text = str(exc).removeprefix(f"{where}: ")
                        raise ConfigError(f"{where} ({rid}): {text}") from None
    runs = order_by_weights(runs, path)
    header = {"campaign": data.get("campaign", path.stem), "description": data.get("description", ""),
              "config_hash": config_hash([r.to_json() for r in runs]), "version": __version__}
    return header, runs


def training_run(ref: str, tag: str | None, point: tuple, profiles: list[str], names: list[str]) -> str:
    """The run a frozen set's runs load their weights from: ``ref`` (``train_fxlmsad``) with the
    entry's tag, and at the same sweep point when the entry runs that training itself."""
    try:
        train = parse_run_id(ref)
    except ValueError:
        train = None
    if point and train is not None and train.profile in profiles and train.controller_set in names:
        return run_id_of(train.profile, train.controller_set, tag, point)
    return ref + (f"@{tag}" if tag else "")


def frozen_sets() -> set[str]:
    """The shipped sets whose runs load a campaign run's trained weights."""
    return {n for n, s in builtin_sets().items() if s.weights_from_run}


def weights_ref(cfg) -> str:
    """The run id or bag a run's FxLMS loads its weights from (``fxlms_ff.weights_from``), or ``""``."""
    return cfg.params["fxlms_ff"]["weights_from"] if "fxlms_ff" in cfg.controllers else ""


def _defer_run_ids(ref: str):
    """At validation, a run id is resolved later (its bag does not exist yet); a bag path now."""
    return load_weights_from_bag(ref) if "/" in ref else None


def order_by_weights(runs: list, path: Path) -> list:
    """Every run whose weights another run loads goes first (stable otherwise)."""
    ids = {r.run_id for r in runs}
    needed = set()
    for r in runs:
        ref = weights_ref(r)
        if ref and "/" not in ref:
            if ref not in ids:
                raise ConfigError(f"{path}: run {r.run_id} loads its FxLMS weights from run {ref!r}, which this "
                                  f"campaign does not have; add 'profiles: [train], controllers: [fxlmsad]' with "
                                  f"the same tag, or set fxlms_ff.weights_from to a bag directory")
            if weights_ref(next(x for x in runs if x.run_id == ref)):
                raise ConfigError(f"{path}: run {ref} (the weights of {r.run_id}) itself loads weights; "
                                  f"train from zero weights (controllers: fxlmsad)")
            needed.add(ref)
    return [r for r in runs if r.run_id in needed] + [r for r in runs if r.run_id not in needed]
