"""Population files: N drives drawn (seeded) from distributions over named parameters, every
drive x profile x controller set a run, planned before anything runs and built (designed,
validated) where it runs (:func:`plan_population`, :class:`PlannedRun`), or every run built here
(:func:`load_population`).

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
      keep_bags: [failed, {worst: 3, best: 1, metric: pes_3sigma_um}]    # default: all

Drive ``i`` draws from ``numpy.random.default_rng([seed, i])``, keys in sorted order, so a drive's
values depend on the seed and its index only (not on N, nor on which worker runs it).  The fixed
IIR and the observer are designed once, on the nominal drive (the paper's practice); the FxLMS
estimates its secondary path and trains on each drive.  Run ids carry the drive as a tag:
``random_iir@d007``, ``random_fxlms@s002`` (sweep value 2).  A run the bench refuses (an unstable
loop) is kept with its reason (:attr:`Population.refused` once built here; a planned run's
refusal is its worker's), not raised.
"""
from __future__ import annotations

import json
import uuid
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hdd_bench import __version__
from hdd_bench.core import Catalogue, all_schemas, config_hash, load_yaml, run_id_of
from hdd_bench.plans.campaign_file import check_keys, frozen_sets, name_list
from hdd_bench.run import build_run, build_stages, drive_file, load_param_file, run_stages
from hdd_common.params import ConfigError

TOP_KEYS = {"campaign", "description", "defaults", "population"}
POPULATION_KEYS = {"drives", "seed", "vary", "fixed", "profiles", "controllers", "fxlms", "off_track", "sweep",
                   "keep_bags"}
# the metrics keep_bags' worst and best rank by: summary.json's, and the time off track; True: higher is worse
RANKED_METRICS = {"pes_rms_um": True, "pes_3sigma_um": True, "pes_peak_um": True, "pes_amp_um": True,
                  "pes_rro_um": True, "dac_saturations": True, "off_track_fraction": True, "off_track_events": True,
                  "reduction_pct": False}
SWEEP_KEYS = {"key", "offsets", "values", "controllers", "profiles"}
DISTRIBUTIONS = ("normal", "uniform", "relative")
TRACK_PITCH_M = 25.4e-3 / 2000        # 2000 tracks per inch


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
    # which runs keep their bag (parse_keep_bags): [] none, [{"all": True}] every run's
    keep_bags: list[dict] = field(default_factory=lambda: [{"all": True}])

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
    keep_bags = parse_keep_bags(pop.get("keep_bags", "all"), f"{where}: keep_bags")
    spec = PopulationSpec(drives=drives, seed=int(pop.get("seed", 0)), vary=vary, fixed=pop.get("fixed") or {},
                          profiles=name_list(pop["profiles"], f"{where}: profiles"),
                          controllers=name_list(pop["controllers"], f"{where}: controllers"), fxlms=fxlms,
                          track_pitch_m=float(off.get("track_pitch_m", TRACK_PITCH_M)),
                          write_inhibit_fraction=float(off.get("write_inhibit_fraction", 0.15)), sweep=sweep,
                          keep_bags=keep_bags)
    if not 0 < spec.write_inhibit_fraction < 1 or spec.track_pitch_m <= 0:
        raise ConfigError(f"{where}: off_track: write_inhibit_fraction must lie in (0, 1) and track_pitch_m be > 0")
    return spec


KEEP_BAGS_HELP = ("all (every run's bag), none, failed, {worst: k, best: k, metric: NAME} (per profile and "
                  "controller set), {sample: n, seed: s}, or a list of these")


def parse_keep_bags(value, where: str) -> list[dict]:
    """``keep_bags`` as a list of rules: ``[]`` (none), ``[{"all": True}]``, or any of
    ``{"failed": True}``, ``{"worst": k, "best": k, "metric": name}``, ``{"sample": n, "seed": s}``."""
    items = value if isinstance(value, list) else [value]
    rules: list[dict] = []
    for item in items:
        if item == "none":
            continue
        if item in ("all", "failed"):
            rules.append({item: True})
            continue
        if not isinstance(item, dict):
            raise ConfigError(f"{where} = {item!r}; give {KEEP_BAGS_HELP}")
        if "sample" in item:
            check_keys(item, {"sample", "seed"}, where)
            n, seed = item["sample"], item.get("seed", 0)
            if not isinstance(n, int) or n < 0 or not isinstance(seed, int) or seed < 0:
                raise ConfigError(f"{where}: sample = {n!r}, seed = {seed!r}; give whole numbers >= 0")
            rules.append({"sample": n, "seed": seed})
            continue
        check_keys(item, {"worst", "best", "metric"}, where)
        metric = item.get("metric")
        if metric not in RANKED_METRICS:
            raise ConfigError(f"{where}: metric = {metric!r}; give one of {', '.join(RANKED_METRICS)}")
        k = {side: item.get(side, 0) for side in ("worst", "best")}
        if any(not isinstance(v, int) or v < 0 for v in k.values()) or not any(k.values()):
            raise ConfigError(f"{where}: worst = {k['worst']!r}, best = {k['best']!r}; give whole numbers >= 0, "
                              "at least one of them above 0")
        rules.append({**k, "metric": metric})
    if any("all" in r for r in rules):
        return [{"all": True}]
    return rules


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
    runs: list                      # RunConfig (or PlannedRun, not built yet), training runs first
    refused: list[tuple]            # (run id, profile, controller set, reason): runs the bench refused
    drives: dict[str, dict]         # tag -> varied values
    plan: "PopulationPlan | None" = None     # what its runs are built from

    def built(self) -> "Population":
        """This population with every planned run built here (:meth:`PlannedRun.build`) and the
        runs the bench refuses in :attr:`refused`, not raised."""
        runs, refused = [], list(self.refused)
        for r in self.runs:
            if not isinstance(r, PlannedRun):
                runs.append(r)
                continue
            try:
                runs.append(r.build())
            except ConfigError as exc:
                refused.append((r.run_id, r.profile, r.controller_set, str(exc)))
        return Population(self.header, self.spec, runs, refused, self.drives, self.plan)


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
    return plan_population(path).built()


def plan_population(path: Path) -> Population:
    """Parse a population campaign and plan its runs (:class:`PlannedRun`), building none but the
    nominal drive's: each run is built where it runs (:meth:`PlannedRun.build`, on a worker), from
    the inputs its plan carries (:class:`PopulationPlan`).  A run the bench refuses is found then,
    so :attr:`Population.refused` is empty until :meth:`Population.built` builds every run here."""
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
    catalogue = Catalogue.load()
    dfile = drive_file(pf.nominal["bench"]["drive"])
    plan = PopulationPlan(pf.nominal["bench"]["drive"], (str(dfile), load_param_file(dfile, all_schemas(catalogue.specs))),
                          bench, base, where, designs, frozenset(FROZEN_SETS), catalogue, uuid.uuid4().hex)
    runs, drives = [], {}
    for tag, varied, profiles, csets in entries:
        drives[tag] = varied
        wanted = [(p, c) for p in profiles for c in csets]
        if any(c in FROZEN_SETS for _, c in wanted):
            wanted = [("train", "fxlmsad")] + wanted
        runs += [PlannedRun(run_id_of(profile, cset, tag), profile, cset, tag, varied, plan) for profile, cset in wanted]
    train = [r for r in runs if r.controller_set == "fxlmsad" and r.profile == "train"]
    trained = {r.run_id for r in train}
    runs = train + [r for r in runs if r.run_id not in trained]
    catalogue_sets = sorted({r.controller_set for r in runs})
    # the population's configuration: what its runs are built from (the runs themselves are
    # built where they run); a drive file, set or design edited changes it
    inputs = {"file": data, "drive": plan.drive_layer, "designs": designs, "bench": bench,
              "sets": {c: [list(catalogue.get(c).controllers), catalogue.get(c).params] for c in catalogue_sets},
              "runs": [r.run_id for r in runs], "version": __version__}
    header = {"campaign": data.get("campaign", path.stem), "description": data.get("description", ""),
              "config_hash": config_hash(json.loads(json.dumps(inputs, default=repr))),
              "population": {"drives": spec.drives, "seed": spec.seed, "vary": spec.vary, "fixed": spec.fixed,
                             "fxlms": spec.fxlms, "track_pitch_m": spec.track_pitch_m,
                             "write_inhibit_fraction": spec.write_inhibit_fraction, "sweep": spec.sweep,
                             "keep_bags": spec.keep_bags}}
    return Population(header, spec, runs, [], drives, plan)


@dataclass
class PopulationPlan:
    """What every run of a population is built from, whichever process builds it: the drive
    configuration's name (``drive_name``: the file's, or the bench's default, as the nominal drive
    found it) and its file read once (``drive_layer``), the bench options, the fixed
    values, the nominal designs, the sets whose runs load a training run, and the controllers and
    sets (``catalogue``) of the process that planned it.  ``token`` names the plan, so a worker
    keeps one design cache (:class:`DesignCache`) per plan however many tasks bring it."""

    drive_name: str                 # the drive configuration every run starts from (the nominal's)
    drive_layer: tuple[str, dict]
    bench: dict
    base: dict[str, dict]
    where: str
    designs: dict[str, dict]
    frozen: frozenset
    catalogue: object
    token: str

    def layers(self, tag: str, varied: dict[str, dict]) -> list[tuple[str, dict]]:
        """The parameter layers of drive ``tag`` (:meth:`PopulationFile.layers`)."""
        return [(f"{self.where}: fixed", self.base), (f"{self.where}: nominal designs", self.designs),
                (f"{self.where}: drive {tag}", varied)]

    def design_cache(self) -> "DesignCache":
        """This process's design cache of this plan (the last few plans' are kept)."""
        cache = _DESIGN_CACHES.pop(self.token, None) or DesignCache()
        _DESIGN_CACHES[self.token] = cache
        while len(_DESIGN_CACHES) > 4:
            del _DESIGN_CACHES[next(iter(_DESIGN_CACHES))]
        return cache


_DESIGN_CACHES: dict[str, "DesignCache"] = {}       # plan token -> its design cache, in this process


@dataclass
class PlannedRun:
    """One run of a population before it is built: its id, profile, set, drive (``tag``, the
    drive's drawn ``varied`` values) and its population's :class:`PopulationPlan`.  Small to send
    to a worker (the plan is shared by the runs of a task), which builds it (:meth:`build`)."""

    run_id: str
    profile: str
    controller_set: str
    tag: str
    varied: dict[str, dict]
    plan: PopulationPlan

    @property
    def weights_from(self) -> str:
        """The training run whose weights this run loads (a frozen FxLMS set), or ``""``."""
        return run_id_of("train", "fxlmsad", self.tag) if self.controller_set in self.plan.frozen else ""

    def stub(self) -> dict:
        """What a record of the run needs before it is built (:func:`hdd_bench.campaigns.campaign.not_run_bag`)."""
        return {"run_id": self.run_id, "profile": self.profile, "controller_set": self.controller_set}

    def build(self, reused: list | None = None):
        """Build the run (:func:`hdd_bench.run.build_run`): its :class:`RunConfig`, the same wherever
        it is built; a design an earlier drive of this plan made from the same inputs is given
        instead of made again (:class:`DesignCache`; ``reused``, if given, receives whether it was).
        Raises ConfigError for a run the bench refuses."""
        return run_stages(self.build_stages(reused))

    def design_key(self) -> tuple:
        """The key of this run's per-drive designs in its plan's :class:`DesignCache`: runs of equal
        keys share them."""
        return self.plan.design_cache().key(self.controller_set, self.varied)

    def build_stages(self, reused: list | None = None):
        """:meth:`build` as a generator of its stages (:func:`hdd_bench.run.build_stages`), for
        :func:`hdd_bench.run.run_together`; the design cache is read as it starts."""
        plan = self.plan
        cache = plan.design_cache()
        layers = plan.layers(self.tag, self.varied)
        if self.weights_from:
            layers = [("population: frozen runs load the drive's training run",
                       {"fxlms_ff": {"weights_from": self.weights_from}})] + layers
        key = cache.key(self.controller_set, self.varied)
        given = bool(cache.designs.get(key))
        if reused is not None:
            reused.append(given)
        if given:
            cache.hits += 1
            layers = layers + [("population: the design of an earlier drive with the same inputs", cache.designs[key])]
        cfg = yield from build_stages(self.profile, self.controller_set, drive=plan.drive_name, layers=layers,
                                      bench=plan.bench, run_id=self.run_id, weights_loader=lambda ref: None,
                                      catalogue=plan.catalogue, drive_layer=plan.drive_layer)
        cache.keep(key, cfg, plan.designs)
        return cfg


class DesignCache:
    """Per-drive designs reused where drives share their inputs: the disturbance observer's inverse
    and delay (:func:`hdd_controllers.designs.design_disturbance_observer`, about 2 ms a run) depend
    on the run's ``drive_plant`` and ``disturbance_observer`` parameters and the sample time only.
    Within a population every layer but the drive's drawn values is the same for a controller set,
    so the key is the set and the drive's drawn values of those nodes: two drives that differ in
    their accelerometers only share the design.  A design given as a layer is the design the hook
    would have made (the same inputs, the same floats), so the run's parameters and its
    configuration hash are the same either way."""

    NODES = ("drive_plant", "disturbance_observer", "bench")
    DESIGNED = {"disturbance_observer": ("inverse.b", "inverse.a", "delay_samples", "rho", "sigma")}   # ObserverDesign.to_params

    def __init__(self):
        self.designs: dict[tuple, dict] = {}
        self.hits = 0           # runs given an earlier drive's design

    def key(self, cset: str, varied: dict[str, dict]) -> tuple:
        import json
        return (cset, json.dumps({n: varied.get(n) for n in self.NODES}, sort_keys=True))

    def keep(self, key: tuple, cfg, designs: dict[str, dict]) -> None:
        """Keep the designs ``cfg``'s hooks made (not those the population gave: ``designs``)."""
        if key in self.designs:
            return
        self.designs[key] = {node: {k: cfg.params[node][k] for k in keys}
                             for node, keys in self.DESIGNED.items() if node in cfg.params and node not in designs}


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

