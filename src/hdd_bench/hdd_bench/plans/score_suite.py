"""Scoring suites: the versioned file ``hdd-bench score`` runs (``config/score/suite-v1.yaml``),
read and checked before anything runs.

::

    suite: hdd-servo-score
    version: 1
    drive: rigid_once
    bench: {seed: 1, settle_s: 0.2}
    profiles:                                  # suite profile name: a named profile and what the suite fixes
      sine40: {profile: sine40, bench: {duration_s: 1.0}, measure: amplitude, weight: 0.5}
      quiet:
        profile: quiet
        bench: {duration_s: 0.5}
        params: {drive_plant: {pes.noise_rms_m: 0.05e-6}}
        measure: three_sigma
        weight: 1.0
    training: {profile: train, duration_s: 20.0}
    population: {drives: 24, seed: 2026, vary: {drive_plant.actuator.k_h: {relative: 0.10}}}
    off_track: {track_pitch_m: 12.7e-6, write_inhibit_fraction: 0.15}
    margins_profile: sine40
    headline: {min_yield: 0.95}
    cost: {profile: sine40, duration_s: 5.0, repeats: 3, graph_check: {profile: sine40, duration_s: 0.02}}

The suite's **content hash** is the SHA-256 of its parsed content (``json.dumps(..., sort_keys=True)``):
comments and layout do not change it, a value does.  The population section is a population file's
(:func:`hdd_bench.plans.population_spec.parse_spec` checks it): drive ``i`` draws from
``default_rng([seed, i])``.  Every message names the file, the field and the fix.
"""
from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

from hdd_bench.core import load_yaml
from hdd_bench.plans.campaign_file import check_keys
from hdd_bench.plans.population_spec import PopulationSpec, parse_spec
from hdd_bench.run import build_run
from hdd_common.params import ConfigError
from hdd_shaker.schema import PROFILES

TOP_KEYS = {"suite", "version", "description", "drive", "bench", "profiles", "training", "population", "off_track",
            "margins_profile", "headline", "cost"}
REQUIRED = ("suite", "version", "profiles", "population", "margins_profile")
PROFILE_KEYS = {"profile", "bench", "shaker", "params", "measure", "weight"}
POPULATION_KEYS = {"drives", "seed", "vary"}
# the PES figure a profile's ratio to feedback only is taken on, and the profile kinds it fits
MEASURES = {
    "amplitude": (("sine", "quiet_then_sine"), "0-to-peak PES at the drive frequency, pes_amp_um [um]"),
    "rms_per_g": (("random_uniform", "random_band", "multisine"), "PES RMS per base RMS, pes_rms_um / base_accel_rms_g [um/G]"),
    "peak": (("shock",), "largest |PES|, pes_peak_um [um]"),
    "rro": (("runout",), "RMS of the PES's repeatable part at the spindle harmonics, pes_rro_um [um]"),
    "response": (("stepped",), "PES per G at each stepped frequency, pes_per_g_um [um/G]: the ratio is the geometric "
                               "mean of the per-frequency ratios"),
    "three_sigma": (None, "3 standard deviations of the PES, pes_3sigma_um [um]"),
}
BASE_PARAM_NODES = ("bench", "shaker", "drive_plant", "accel_pair")   # what a scored run may not change


@dataclass(frozen=True)
class SuiteProfile:
    """One profile of the suite: a named profile of the bench with the suite's values.

    ``bench`` [s, seed] goes over the suite's own bench values; ``shaker`` and ``params``
    (``{node: {key: value}}``) are layers over the drive; ``measure`` is a key of :data:`MEASURES`;
    ``weight`` [1] its weight in the headline score."""

    name: str
    profile: str
    bench: dict
    shaker: dict
    params: dict
    measure: str
    weight: float

    def layers(self) -> list[tuple[str, dict]]:
        """The parameter layers a run of this profile starts from (after the drive file)."""
        values = {**self.params, **({"shaker": self.shaker} if self.shaker else {})}
        return [(f"suite profile {self.name}", values)] if values else []


@dataclass
class ScoreSuite:
    """A scoring suite read and checked: its name, version and content hash, the profiles, the
    drawn drives (``population``: a :class:`PopulationSpec` with its nominal values filled in),
    the FxLMS training, the off-track threshold, the margins' profile, the headline's gate and
    the cost measurement."""

    path: Path
    name: str
    version: str
    hash: str
    description: str
    drive: str
    bench: dict
    profiles: dict[str, SuiteProfile]
    training: dict
    population: PopulationSpec
    margins_profile: str
    min_yield: float
    cost: dict
    content: dict = field(repr=False, default_factory=dict)

    @property
    def threshold_m(self) -> float:
        """|PES| beyond which writing is inhibited [m]."""
        return self.population.threshold_m

    def bench_of(self, profile: SuiteProfile) -> dict:
        """The bench values of a run of ``profile``: the suite's, then the profile's own."""
        return {**self.bench, **profile.bench}

    def header(self) -> dict:
        """What every scorecard prints of the suite (``suite`` in its JSON)."""
        return {"name": self.name, "version": self.version, "hash": self.hash, "description": self.description}


def suite_hash(content: dict) -> str:
    """The content hash: SHA-256 of the parsed suite as sorted JSON, ``sha256:<64 hex>``."""
    return "sha256:" + hashlib.sha256(json.dumps(content, sort_keys=True).encode()).hexdigest()


def _number(value, where: str, what: str, low: float, high: float | None = None, low_open: bool = False) -> float:
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    ok = ok and (value > low if low_open else value >= low) and (high is None or value <= high)
    if not ok:
        bound = f"> {low:g}" if low_open else f">= {low:g}"
        bound += f" and <= {high:g}" if high is not None else ""
        raise ConfigError(f"{where} = {value!r}: give a number {bound} ({what})")
    return float(value)


def _node_values(value, where: str) -> dict:
    if not isinstance(value, dict) or not all(isinstance(v, dict) for v in value.values()):
        raise ConfigError(f"{where} = {value!r}: give {{node: {{key: value}}}}, e.g. "
                          "{drive_plant: {pes.noise_rms_m: 0.05e-6}}")
    return value


def _profile(name: str, body, where: str) -> SuiteProfile:
    here = f"{where}: profiles.{name}"
    if not isinstance(body, dict):
        raise ConfigError(f"{here}: give a mapping with profile, measure and weight, e.g. "
                          "{profile: sine40, bench: {duration_s: 1.0}, measure: amplitude, weight: 0.5}")
    check_keys(body, PROFILE_KEYS, here)
    for key in ("profile", "measure", "weight"):
        if key not in body:
            raise ConfigError(f"{here}: missing '{key}'; give profile (a named profile: {', '.join(PROFILES)}), "
                              f"measure (one of {', '.join(MEASURES)}) and weight (>= 0)")
    if body["profile"] not in PROFILES:
        raise ConfigError(f"{here}.profile = {body['profile']!r} is not a named profile; give one of "
                          f"{', '.join(PROFILES)}")
    if body["measure"] not in MEASURES:
        raise ConfigError(f"{here}.measure = {body['measure']!r}: give one of {', '.join(MEASURES)}")
    weight = _number(body["weight"], f"{here}.weight", "its weight in the headline score", 0.0)
    bench = body.get("bench") or {}
    if not isinstance(bench, dict):
        raise ConfigError(f"{here}.bench = {bench!r}: give bench values, e.g. {{duration_s: 1.0, settle_s: 0.2}}")
    shaker = body.get("shaker") or {}
    if not isinstance(shaker, dict):
        raise ConfigError(f"{here}.shaker = {shaker!r}: give shaker values, e.g. {{profile.rms_g: 0.48}}")
    params = _node_values(body.get("params") or {}, f"{here}.params")
    for node in ("bench", "shaker"):
        if node in params:
            raise ConfigError(f"{here}.params.{node}: give the {node} values under {here}.{node} instead")
    return SuiteProfile(name, body["profile"], dict(bench), dict(shaker), params, body["measure"], weight)


def load_suite(path: Path) -> ScoreSuite:
    """Read and check a scoring suite; build every profile's feedback-only run on the nominal
    drive (so every value is checked against the schemas, and each measure against its
    profile's kind) and fill in the nominal values the population's relative spreads scale.

    Raises
    ------
    ConfigError
        Naming the file, the field and the fix.
    """
    path = Path(path)
    data = load_yaml(path)
    where = str(path)
    check_keys(data, TOP_KEYS, where)
    for key in REQUIRED:
        if key not in data:
            raise ConfigError(f"{where}: missing '{key}'; a suite names itself (suite, version), its profiles, "
                              "its population of drawn drives and the profile of its margins (margins_profile)")
    name, version = data["suite"], data["version"]
    if not isinstance(name, str) or not name.strip():
        raise ConfigError(f"{where}: suite = {name!r}: give the suite a name, e.g. suite: hdd-servo-score")
    if isinstance(version, bool) or not (isinstance(version, int) and version >= 1 or
                                         isinstance(version, str) and version.strip()):
        raise ConfigError(f"{where}: version = {version!r}: give a whole number >= 1 or a version text, e.g. version: 1")
    drive = data.get("drive", "rigid_once")
    if not isinstance(drive, str):
        raise ConfigError(f"{where}: drive = {drive!r}: give a named drive configuration (config/drives/<name>.yaml)")
    bench = data.get("bench") or {}
    if not isinstance(bench, dict):
        raise ConfigError(f"{where}: bench = {bench!r}: give bench values, e.g. {{seed: 1, settle_s: 0.2}}")
    raw = data["profiles"]
    if not isinstance(raw, dict) or not raw:
        raise ConfigError(f"{where}: profiles: give a mapping of suite profile names, e.g. "
                          "profiles: {sine40: {profile: sine40, measure: amplitude, weight: 1.0}}")
    for pname in raw:
        if not isinstance(pname, str) or not pname.isidentifier():
            raise ConfigError(f"{where}: profiles: {pname!r}: a suite profile's name must be an identifier "
                              "(letters, digits, _): it is part of run ids")
    profiles = {pname: _profile(pname, body, where) for pname, body in raw.items()}
    if sum(p.weight for p in profiles.values()) <= 0:
        raise ConfigError(f"{where}: profiles: every weight is 0; give at least one profile a weight > 0")
    training = data.get("training") or {"profile": "train", "duration_s": 20.0}
    check_keys(training, {"profile", "duration_s"}, f"{where}: training")
    if training.get("profile", "train") not in PROFILES:
        raise ConfigError(f"{where}: training.profile = {training.get('profile')!r}: give a named profile, e.g. train")
    training = {"profile": training.get("profile", "train"),
                "duration_s": _number(training.get("duration_s", 20.0), f"{where}: training.duration_s",
                                      "how long a frozen FxLMS trains on each drive [s]", 0.0, low_open=True)}
    off = data.get("off_track") or {}
    check_keys(off, {"track_pitch_m", "write_inhibit_fraction"}, f"{where}: off_track")
    pop = data["population"]
    check_keys(pop, POPULATION_KEYS, f"{where}: population")
    first = next(iter(profiles.values()))
    spec = parse_spec({**pop, "profiles": [first.profile], "controllers": ["fb"], "off_track": off},
                      f"{where}: population")
    margins_profile = data["margins_profile"]
    if margins_profile not in profiles:
        raise ConfigError(f"{where}: margins_profile = {margins_profile!r}: give one of the suite's profiles "
                          f"({', '.join(profiles)})")
    headline = data.get("headline") or {}
    check_keys(headline, {"min_yield"}, f"{where}: headline")
    min_yield = _number(headline.get("min_yield", 0.95), f"{where}: headline.min_yield",
                        "the share of drawn drives a set must hold to be ranked by its score", 0.0, 1.0)
    cost = _cost(data.get("cost") or {}, profiles, where)
    suite = ScoreSuite(path, name, str(version), suite_hash(data), str(data.get("description", "")).strip(), drive,
                       dict(bench), profiles, training, spec, margins_profile, min_yield, cost, data)
    _check_runs(suite, where)
    return suite


def _cost(cost: dict, profiles: dict, where: str) -> dict:
    check_keys(cost, {"profile", "duration_s", "repeats", "graph_check"}, f"{where}: cost")
    first = next(iter(profiles))
    profile = cost.get("profile", first)
    if profile not in profiles:
        raise ConfigError(f"{where}: cost.profile = {profile!r}: give one of the suite's profiles ({', '.join(profiles)})")
    repeats = cost.get("repeats", 3)
    if not isinstance(repeats, int) or isinstance(repeats, bool) or repeats < 1:
        raise ConfigError(f"{where}: cost.repeats = {repeats!r}: give a whole number >= 1 (timed runs of each set)")
    duration = _number(cost.get("duration_s", 5.0), f"{where}: cost.duration_s",
                       "the timed runs' simulated seconds: several 0.5 s blocks", 0.0, low_open=True)
    graph = cost.get("graph_check") or {}
    check_keys(graph, {"profile", "duration_s"}, f"{where}: cost.graph_check")
    gp = graph.get("profile", profile)
    if gp not in profiles:
        raise ConfigError(f"{where}: cost.graph_check.profile = {gp!r}: give one of the suite's profiles "
                          f"({', '.join(profiles)})")
    gd = _number(graph.get("duration_s", 0.02), f"{where}: cost.graph_check.duration_s",
                 "the graph-mode check's simulated seconds", 0.0, low_open=True)
    return {"profile": profile, "duration_s": duration, "repeats": repeats,
            "graph_check": {"profile": gp, "duration_s": gd}}


def _check_runs(suite: ScoreSuite, where: str) -> None:
    """Build each profile's feedback-only run on the nominal drive: the values are checked, the
    measure must fit the profile's kind, and the varied keys must be parameters of the run."""
    nominal = None
    for p in suite.profiles.values():
        try:
            cfg = build_run(p.profile, "fb", drive=suite.drive, layers=p.layers(), bench=suite.bench_of(p),
                            run_id=f"{p.name}_fb")
        except ConfigError as exc:
            raise ConfigError(f"{where}: profiles.{p.name}: {exc}") from None
        kinds = MEASURES[p.measure][0]
        kind = cfg.params["shaker"]["profile.kind"]
        if kinds is not None and kind not in kinds:
            fits = [m for m, (k, _) in MEASURES.items() if k is None or kind in k]
            raise ConfigError(f"{where}: profiles.{p.name}.measure = {p.measure}: does not fit a {kind} profile; "
                              f"give one of {', '.join(fits)}")
        if p.measure == "response" and cfg.params["shaker"]["profile.target"] != "base":
            raise ConfigError(f"{where}: profiles.{p.name}.measure = response: the stepped sines must shake the base "
                              "(shaker.profile.target: base)")
        nominal = nominal or cfg
    spec = suite.population
    for key in spec.vary:
        node, _, name = key.partition(".")
        if node not in nominal.params or name not in nominal.params[node]:
            raise ConfigError(f"{where}: population: vary: {key} is not a parameter of the run (node {node!r}); "
                              "see `hdd-bench params`")
        if node not in BASE_PARAM_NODES[1:]:
            raise ConfigError(f"{where}: population: vary: {key}: a drawn drive varies the drive "
                              f"({', '.join(BASE_PARAM_NODES[1:])}), not {node}")
        spec.nominal.setdefault(node, {})[name] = nominal.params[node][name]
