"""Every interpretation key at once: which reading of the printed text fits all the published
simulation figures together.

The report judges the readings one key at a time; this study searches them jointly.

- **The keys** (:data:`INTERPRETATION_KEYS`): each a parameter the dissertation misprints or leaves silent, with the
  bounds its text allows and why (docs/model.md, section 9): the arm-bending mode's scale, the split
  of the 40 us between the DAC's hold and its delay, the VCM low-pass damping, the shock-mount
  damping, the random profile's hold; and the actuator reading itself (``rigid_once`` or ``literal``,
  each with its servo gain), searched one at a time.
- **The figures** (:data:`PUBLISHED_FIGURES`): every published simulation value the report sets beside the
  bench's (the open loop's fc, PM and GM; feedback-only sines, random and shock; the frozen FxLMS; the
  observer's sines, random, shock and stepped bands), the paper's numbers taken from
  :mod:`hdd_bench.studies.paper`.
- **The residual** of a figure is its deviation over the report's own tolerance for the verdict
  "reproduces": ``(bench / paper - 1) / 0.15`` for a value, ``(bench - paper) / 5`` for a reduction in
  points, ``(bench - paper) / 3`` for a stepped band's end in dB; so ``|r| <= 1`` is that verdict. A
  reading's residual is the RMS over the figures (each weighs the same).
- **The evaluation** (:func:`evaluate_reading`): the reading's open loop from the simulated matrices
  (:class:`~hdd_bench.analysis.loop.OpenLoop`, as the report computes it), and every other figure from the
  runs the paper campaign has, simulated in memory with the campaign's seed and analysed as the
  campaign analyses its bags (:func:`figures_from_runs` reads both), so a campaign reading's residual
  is the report's, figure by figure.  A run costs 2-150 ms here, so even the sines are the runs
  themselves; the closed forms judge what needs no run: the loops' margins and their closed-loop
  poles, which refuse a reading before anything is simulated.
- **The search** (:func:`coordinate_search`): over each key's grid one key at a time, moving to the best,
  until a pass moves nothing; then each continuous key's step halved around the best, a few times.
- **The proposal**: the lowest residual whose margins a servo engineer keeps (:func:`margins_of`,
  :data:`MARGIN_CRITERIA`), each key it does not need put back to its default (:func:`prune`); offered as a
  named drive configuration (:func:`drive_yaml`).
- **The report**: the best reading of each actuator reading with its residual per figure, the Pareto
  front between the open-loop figures and the observer results over every reading evaluated
  (:func:`pareto_front`), what each key contributes (:func:`key_contributions`: the residual with that
  key put back to its default, and the default with that key alone moved), and the margins of every
  reading proposed.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from hdd_bench.analysis import ObserverOpenLoop, OpenLoop, analyze_run, pair_reductions
from hdd_bench.core import run_id_of
from hdd_bench.run import build_run, simulate
from hdd_bench.studies.paper import (
    PAPER_DOB_RANDOM,
    PAPER_DOB_SHOCK,
    PAPER_DOB_STEPPED,
    PAPER_FXLMS_FROZEN,
    PAPER_RANDOM_FB,
    PAPER_SHOCK_FB_UM,
    PAPER_SINE_DOB_UM,
    PAPER_SINE_FB_UM,
    REPRODUCED_DB,
    REPRODUCED_POINTS,
    REPRODUCED_REL,
    SINES,
    stepped_band,
)
from hdd_bench.studies.robust_observer import MIN_PHASE_MARGIN_DEG, MIN_STABILITY_MARGIN, spectral_radius
from hdd_common.params import ConfigError, nest
from hdd_plant.schema import DRIVE_PLANT

TS = DRIVE_PLANT["sample_time_s"].default    # the servo's sample period [s] (the hold is a multiple of it)
SEED = 1                    # the paper campaign's bench seed
READINGS = ("rigid_once", "literal")
# The feedback loop's margins a proposed reading must keep: the default drive's own, rounded down
# (21 deg and 3.5 dB; the paper's loop has 25 deg and 5 dB).  With the observer on, the margins
# :mod:`hdd_bench.studies.robust_observer` asks of every drive of a population.
MIN_FB_PHASE_MARGIN_DEG = 20.0
MIN_FB_GAIN_MARGIN_DB = 3.0
MARGIN_CRITERIA = {"fb_phase_margin_deg": MIN_FB_PHASE_MARGIN_DEG, "fb_gain_margin_db": MIN_FB_GAIN_MARGIN_DB,
            "dob_stability_margin": MIN_STABILITY_MARGIN, "dob_phase_margin_deg": MIN_PHASE_MARGIN_DEG}
# Points of the open loop's log grid: the crossings are refined on the exact response, so the grid only
# has to catch each one; 4000 (the alignment study's) gives the report's 20 000-point fc, PM and GM to
# 1e-12.  The margins of a proposed reading are on the report's grid.
FIGURE_MARGIN_POINTS = 4000
MARGIN_POINTS = 20000
# A key whose move buys less residual than this goes back to its default in the proposal: the reading
# offered changes only what the fit needs (within this of the best found, per key put back).
PRUNE_RESIDUAL = 0.02


# ---- the keys ---------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Key:
    """One interpretation key: a parameter of the runs, its default, the bounds the text allows.

    ``grid`` is the full study's coarse grid, ``quick`` the ``--quick`` one; ``log`` says the step is
    a ratio; ``quantum`` rounds a value (the hold is a whole number of samples); ``show`` scales it for
    the tables (s to us or ms).  :meth:`layer` turns a value into the parameter layer a run gets
    (``{node: {param: value}}``).
    """

    name: str
    label: str
    unit: str
    default: float
    lo: float
    hi: float
    grid: tuple[float, ...]
    quick: tuple[float, ...]
    why: str
    log: bool = True
    quantum: float = 0.0
    node: str = "drive_plant"
    param: str = ""
    show: float = 1.0

    @property
    def where(self) -> str:
        """The parameter key(s) the value is written to."""
        if self.name == "dac_update_delay_s":
            return "drive_plant.loop.delay_s, loop.delay_includes_hold"
        return f"{self.node}.{self.param or self.name}"

    def clip(self, value: float) -> float:
        """``value`` within the bounds, on the quantum, a ratio key's to 3 significant digits (a
        configuration file reads 2280, not 2279.507)."""
        v = min(max(float(value), self.lo), self.hi)
        if self.log and not self.quantum and v not in (self.lo, self.hi):
            v = min(max(float(f"{v:.3g}"), self.lo), self.hi)
        if self.quantum:
            v = min(max(round(v / self.quantum), math.ceil(self.lo / self.quantum - 1e-9)),
                    math.floor(self.hi / self.quantum + 1e-9)) * self.quantum
        return v

    def layer(self, value: float) -> dict[str, dict]:
        if self.name == "dac_update_delay_s":
            # the DAC updates ``value`` after the sample, the hold's Ts/2 on top
            return {"drive_plant": {"loop.delay_s": float(value), "loop.delay_includes_hold": False}}
        return {self.node: {self.param or self.name: float(value)}}

    def text(self, value: float, unit: bool = True) -> str:
        """The value as the tables print it, in the key's unit (``1`` is none)."""
        return f"{value * self.show:.4g}" + (f" {self.unit}" if unit and self.unit != "1" else "")


def _zeta_to_b_sm(zeta: float) -> float:
    """The shock-mount damping [N m s/rad] of damping ratio ``zeta`` with the printed k_sm and J_d."""
    return 2.0 * zeta * math.sqrt(DRIVE_PLANT["base.k_sm"].default * DRIVE_PLANT["base.J_d"].default)


INTERPRETATION_KEYS: tuple[Key, ...] = (
    Key("arm_mode_scale", "arm-bending mode scale (m_s, b_s, k_s each x)", "1", 1000.0, 100.0, 1e5,
        (100.0, 300.0, 1000.0, 3000.0, 1e4, 1e5), (300.0, 1000.0, 1e4),
        "the printed m_s, b_s, k_s give the 4.15 kHz, zeta 0.0054 mode 87 dB too much gain; scaling all three "
        "together keeps the printed frequency and damping, and the text fixes nothing else: from x100 (at x30 the "
        "feedback loop alone is unstable on rigid_once; the paper's was stable) to x1e5 (beyond it the mode moves "
        "no value by 0.1 % nor any reduction by half a point)",
        param="actuator.arm_mode_scale"),
    Key("dac_update_delay_s", "DAC update after the sample (the 40 us split)", "us", 15e-6, 15e-6, 40e-6,
        (15e-6, 25e-6, 32.5e-6, 40e-6), (15e-6, 40e-6),
        "'about 40 us' of conversions and computation: 15 us when the hold's Ts/2 is inside the 40 us, 40 us "
        "when it comes on top; any split between", log=False, show=1e6),
    Key("vcm_lpf.zeta", "VCM low-pass damping", "1", 0.7071, 0.5, 1.0,
        (0.5, 0.6, 0.7071, 0.85, 1.0), (0.5, 0.7071, 1.0),
        "a 2nd-order low-pass at 2.8 kHz, its damping not printed: from 0.5 (1.2 dB of peaking) to 1 "
        "(critically damped), the range a designer calls a low-pass", log=False, param="vcm_lpf.zeta"),
    Key("base.b_sm", "shock-mount damping b_sm", "N m s/rad", 500.0, _zeta_to_b_sm(0.05), 500.0,
        tuple(_zeta_to_b_sm(z) for z in (0.05, 0.15, 0.5, 1.0, 3.0, 10.0)) + (500.0,),
        (_zeta_to_b_sm(0.15), _zeta_to_b_sm(1.0), 500.0),
        "printed 500 (zeta 29.6, overdamped), yet the text quotes the mount's 127 Hz as a resonance would have "
        "it: from zeta 0.05 (a lightly damped rubber mount) up to the printed value", param="base.b_sm"),
    Key("profile.hold_s", "random profile's hold", "ms", 1e-3, TS, 5e-3,
        (TS, 0.5e-3, 1e-3, 1.5e-3, 2e-3, 2.5e-3, 3e-3, 4e-3, 5e-3), (TS, 1e-3, 2.5e-3, 5e-3),
        "the update rate of the uniform random is not printed: from every sample (50 us, white) to 5 ms, whose "
        "sinc^2 first null at 200 Hz still covers the paper's sine tests", quantum=TS, node="shaker",
        param="profile.hold_s", show=1e3),
)
INTERPRETATION_KEY = {k.name: k for k in INTERPRETATION_KEYS}
# the keys the random runs alone depend on; the rest shape every run
RANDOM_ONLY = ("profile.hold_s",)


@dataclass(frozen=True)
class Reading:
    """One reading: the actuator reading (a named drive) and a value for every key."""

    drive: str
    values: tuple[tuple[str, float], ...]

    @classmethod
    def of(cls, drive: str, values: dict[str, float] | None = None) -> Reading:
        full = {k.name: k.default for k in INTERPRETATION_KEYS}
        full.update({n: INTERPRETATION_KEY[n].clip(v) for n, v in (values or {}).items()})
        return cls(drive, tuple((k.name, float(full[k.name])) for k in INTERPRETATION_KEYS))

    @property
    def value(self) -> dict[str, float]:
        return dict(self.values)

    def with_value(self, name: str, value: float) -> Reading:
        return Reading.of(self.drive, {**self.value, name: value})

    def layers(self) -> list[tuple[str, dict[str, dict]]]:
        """The parameter layers of this reading: only the keys away from their defaults, so a reading
        at every default is its named drive exactly."""
        layer: dict[str, dict] = {}
        for k in INTERPRETATION_KEYS:
            v = self.value[k.name]
            if v != k.default:
                for node, params in k.layer(v).items():
                    layer.setdefault(node, {}).update(params)
        return [("consistency: reading", layer)] if layer else []

    def label(self) -> str:
        changed = [f"{INTERPRETATION_KEY[n].name} {INTERPRETATION_KEY[n].text(v)}" for n, v in self.values
                   if v != INTERPRETATION_KEY[n].default]
        return self.drive + (" + " + ", ".join(changed) if changed else "")

    def to_dict(self) -> dict:
        return {"drive": self.drive, "values": self.value}


# ---- the figures ------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Figure:
    """One published simulation figure: what it is, the paper's value, how its deviation is scaled."""

    id: str
    group: str          # "open loop", "feedback only", "FxLMS", "observer"
    label: str
    paper: float
    kind: str           # "relative" | "points" | "dB"

    @property
    def tolerance(self) -> float:
        return {"relative": REPRODUCED_REL, "points": REPRODUCED_POINTS, "dB": REPRODUCED_DB}[self.kind]

    def deviation(self, bench: float) -> float:
        """What the report prints as the difference: [%] of the paper's value, [points] or [dB]."""
        return 100 * (bench / self.paper - 1) if self.kind == "relative" else bench - self.paper

    def residual(self, bench: float | None) -> float | None:
        """The deviation over the report's tolerance for 'reproduces' (|r| <= 1 is that verdict)."""
        if bench is None or not math.isfinite(bench):
            return None
        return (bench / self.paper - 1) / self.tolerance if self.kind == "relative" else \
            (bench - self.paper) / self.tolerance

    def difference_text(self, bench: float | None) -> str:
        """The difference as the report's tables print it."""
        if bench is None:
            return "-"
        return {"relative": f"{self.deviation(bench):+.0f} %", "points": f"{self.deviation(bench):+.0f} points",
                "dB": f"{self.deviation(bench):+.0f} dB"}[self.kind]


def _figures() -> tuple[Figure, ...]:
    from hdd_bench.analysis import PAPER
    out = [Figure("open_loop.crossover_hz", "open loop", "crossover [Hz]", PAPER["crossover_hz"], "relative"),
           Figure("open_loop.gain_margin_db", "open loop", "gain margin [dB]", PAPER["gain_margin_db"], "relative"),
           Figure("open_loop.phase_margin_deg", "open loop", "phase margin [deg]", PAPER["phase_margin_deg"],
                  "relative")]
    out += [Figure(f"fb.{p}", "feedback only", f"PES, {p} at 1 G [um]", PAPER_SINE_FB_UM[p], "relative") for p in SINES]
    out += [Figure("fb.random_ch4", "feedback only",
                   f"PES RMS, random, at {PAPER_RANDOM_FB['base_accel_rms_g']:g} G RMS [um] (Ch. 4)",
                   PAPER_RANDOM_FB["pes_rms_um"], "relative"),
            Figure("fb.random_ch6", "feedback only", f"PES RMS, random, at {PAPER_DOB_RANDOM['fb_g']:g} G RMS [um] "
                   "(Ch. 6.1)", PAPER_DOB_RANDOM["fb_um"], "relative"),
            Figure("fb.shock", "feedback only", "PES peak, 2 G shock [um]", PAPER_SHOCK_FB_UM, "relative")]
    out += [Figure(f"fxlms.{p}", "FxLMS", f"frozen FxLMS, {p}: reduction [%]", float(v[2]), "points")
            for p, v in PAPER_FXLMS_FROZEN.items()]
    out += [Figure(f"dob.{p}", "observer", f"observer, {p}: reduction [%]",
                   100 * (1 - PAPER_SINE_DOB_UM[p] / PAPER_SINE_FB_UM[p]), "points") for p in SINES]
    out += [Figure("dob.random", "observer", "observer, random: reduction [%]", float(PAPER_DOB_RANDOM["reduction_pct"]),
                   "points"),
            Figure("dob.shock", "observer", "observer, shock: reduction [%]", float(PAPER_DOB_SHOCK[2]), "points")]
    for f_hz, db in stepped_ends().items():
        out.append(Figure(f"dob.stepped_{f_hz:g}hz", "observer", f"observer, stepped sines at {f_hz:g} Hz: reduction [dB]",
                          db, "dB"))
    return tuple(out)


def stepped_ends() -> dict[float, float]:
    """Fig. 6.1's band ends [Hz] -> the reduction there [dB]; the bands share their 50 Hz end (25 dB in
    both), which counts once."""
    out: dict[float, float] = {}
    for band, dbs in PAPER_DOB_STEPPED:
        for f_hz, db in zip(band, dbs):
            if out.setdefault(float(f_hz), float(db)) != float(db):
                raise ValueError(f"Fig. 6.1's bands give {f_hz:g} Hz two values")
    return out


PUBLISHED_FIGURES = _figures()
FIGURE_GROUPS = ("open loop", "feedback only", "FxLMS", "observer")
# The Pareto front's two objectives: the loop the paper drew against what its observer did
PARETO_GROUPS = ("open loop", "observer")


def figures_from_runs(ok: dict[str, dict], tag: str, open_loop: dict | None) -> dict[str, float | None]:
    """Every figure of one drive tag from a collection of finished runs' metrics (``{run id: metrics}``,
    ``reduction_pct`` paired as the campaign's summary pairs it) and the drive's open-loop report
    (:meth:`OpenLoop.report`); None where the run is missing.  The report's consistency section reads
    a campaign's runs with it, and :func:`evaluate_reading` its own."""
    def m(profile, cset):
        return ok.get(run_id_of(profile, cset, tag))

    def get(profile, cset, key):
        r = m(profile, cset)
        return None if r is None else r.get(key)

    out: dict[str, float | None] = {}
    for key in ("crossover_hz", "gain_margin_db", "phase_margin_deg"):
        out[f"open_loop.{key}"] = None if open_loop is None else float(open_loop[key])
    for p in SINES:
        out[f"fb.{p}"] = get(p, "fb", "pes_amp_um")
        out[f"dob.{p}"] = get(p, "dob", "reduction_pct")
    r = m("random", "fb")
    for fid, g in (("fb.random_ch4", PAPER_RANDOM_FB["base_accel_rms_g"]), ("fb.random_ch6", PAPER_DOB_RANDOM["fb_g"])):
        # scaled to the paper's base level, as the report's table scales it
        out[fid] = None if r is None else r["pes_rms_um"] * g / r["base_accel_rms_g"]
    out["fb.shock"] = get("shock", "fb", "pes_peak_um")
    for p in PAPER_FXLMS_FROZEN:
        out[f"fxlms.{p}"] = get(p, "fxlms", "reduction_pct")
    out["dob.random"] = get("random", "dob", "reduction_pct")
    out["dob.shock"] = get("shock", "dob", "reduction_pct")
    for band, _ in PAPER_DOB_STEPPED:
        got = stepped_band(ok, tag, band)
        for f_hz, i in zip(band, (0, 1)):
            out[f"dob.stepped_{f_hz:g}hz"] = None if got is None else got[i]
    return out


def figure_residuals(figures: dict[str, float | None]) -> dict[str, float | None]:
    """Figure id -> its residual (None where the figure is missing)."""
    return {f.id: f.residual(figures.get(f.id)) for f in PUBLISHED_FIGURES}


def rms(values) -> float:
    """RMS of the residuals given; a missing one makes it infinite (a reading must give every figure)."""
    v = list(values)
    if not v or any(x is None for x in v):
        return math.inf
    return float(np.sqrt(np.mean(np.square(v))))


def group_residuals(res: dict[str, float | None]) -> dict[str, float]:
    """RMS residual of each figure group and of all (``"all"``)."""
    out = {g: rms(res[f.id] for f in PUBLISHED_FIGURES if f.group == g) for g in FIGURE_GROUPS}
    out["all"] = rms(res[f.id] for f in PUBLISHED_FIGURES)
    return out


# ---- one reading --------------------------------------------------------------------------------------

# The paper campaign's runs the figures read, in two parts: the runs no random signal drives (feedback
# only and the observer on the sines, the shock and the stepped sines, and the open loop), which the
# hold cannot change, and the runs it drives (random with each, and the FxLMS trained 20 s on random and
# run frozen on the profiles the paper gives).
PLAIN_PROFILES = SINES + ("shock", "stepped")
RANDOM_PROFILE = "random"


@dataclass
class ReadingEvaluation:
    """One reading's figures, residuals and margins (``error``: why it could not be run)."""

    reading: Reading
    figures: dict[str, float | None] = field(default_factory=dict)
    residuals: dict[str, float | None] = field(default_factory=dict)
    margins: dict = field(default_factory=dict)
    error: str | None = None

    @property
    def groups(self) -> dict[str, float]:
        return group_residuals(self.residuals) if not self.error else {g: math.inf for g in (*FIGURE_GROUPS, "all")}

    @property
    def total(self) -> float:
        return self.groups["all"]

    @property
    def reproduced(self) -> int:
        """Figures within the report's tolerance (|r| <= 1)."""
        return sum(1 for r in self.residuals.values() if r is not None and abs(r) <= 1.0)

    def to_dict(self) -> dict:
        return {"reading": self.reading.to_dict(), "label": self.reading.label(), "error": self.error,
                "figures": self.figures, "residuals": self.residuals, "groups": self.groups,
                "reproduced": self.reproduced, "figures_count": len(PUBLISHED_FIGURES), "margins": self.margins}


def _run(cfg, keep=None) -> dict:
    """One run in memory, analysed as a bag is; a PES that runs away fails it, as the campaign's would."""
    bag = simulate(cfg) if keep is None else simulate(cfg, keep)
    pes = bag.signal("pes")
    if not np.all(np.isfinite(pes)) or np.max(np.abs(pes)) > cfg.bench["pes_limit_m"]:
        raise ConfigError(f"run {cfg.run_id}: diverged (|PES| beyond bench.pes_limit_m)")
    return {**analyze_run(bag), "status": "ok"}


def plain_runs(reading: Reading, seed: int = SEED) -> dict:
    """The runs of ``reading`` no random signal drives, by run id, and its open loop (``"open_loop"``:
    :meth:`OpenLoop.margins` as a dict, on the report's grid)."""
    runs, params = {}, None
    for prof in PLAIN_PROFILES:
        for cset in ("fb", "dob"):
            cfg = build_run(prof, cset, drive=reading.drive, layers=reading.layers(), bench={"seed": seed})
            runs[cfg.run_id] = _run(cfg)
            params = params or cfg.params
    loop = OpenLoop(params["drive_plant"], params["servo"]).margins(FIGURE_MARGIN_POINTS)
    return {"runs": runs, "open_loop": loop.to_dict()}


def random_runs(reading: Reading, seed: int = SEED) -> dict:
    """The runs of ``reading`` the random profile drives, by run id: random with feedback only and the
    observer, and the FxLMS trained on random (``train_fxlmsad``, 20 s) and run frozen with its final
    weights on the profiles the paper gives."""
    layers, bench = reading.layers(), {"seed": seed}
    runs = {}
    for cset in ("fb", "dob"):
        cfg = build_run(RANDOM_PROFILE, cset, drive=reading.drive, layers=layers, bench=bench)
        runs[cfg.run_id] = _run(cfg)
    train = build_run("train", "fxlmsad", drive=reading.drive, layers=layers, bench=bench)
    weights = simulate(train, keep=()).weights[-1]
    frozen = [("consistency: the trained weights, frozen",
               {"fxlms_ff": {"weights": [float(w) for w in weights], "weights_from": ""}})]
    for prof in PAPER_FXLMS_FROZEN:
        cfg = build_run(prof, "fxlms", drive=reading.drive, layers=layers + frozen, bench=bench)
        runs[cfg.run_id] = _run(cfg)
    return {"runs": runs}


def combine(reading: Reading, plain: dict, random: dict) -> ReadingEvaluation:
    """The evaluation of ``reading`` from its two parts (each a dict of runs, or ``{"error": ...}``):
    the reductions paired as the campaign's summary pairs them, then the figures and residuals."""
    ev = ReadingEvaluation(reading)
    error = plain.get("error") or random.get("error")
    if error:
        ev.error = error
        ev.residuals = {f.id: None for f in PUBLISHED_FIGURES}
        return ev
    runs = {**plain["runs"], **random["runs"]}
    runs = {rid: dict(m) for rid, m in runs.items()}       # pair_reductions writes into them
    pair_reductions(runs)
    ev.figures = figures_from_runs(runs, "", plain["open_loop"])
    ev.residuals = figure_residuals(ev.figures)
    return ev


def _part(kind: str, reading: Reading, seed: int) -> dict:
    try:
        return (plain_runs if kind == "plain" else random_runs)(reading, seed)
    except ConfigError as exc:          # the bench refuses it: an unstable loop, a run that diverged
        return {"error": str(exc).splitlines()[0]}


def reading_margins(reading: Reading, seed: int = SEED) -> dict:
    """:func:`margins_of` the reading's loop (its observer designed as a run designs it)."""
    return margins_of(build_run("sine100", "dob", drive=reading.drive, layers=reading.layers(),
                                bench={"seed": seed, "allow_unstable": True}).params)


def margins_of(params: dict) -> dict:
    """The margins a servo engineer asks of a reading, from a run's parameters with the observer
    designed: the feedback loop's (the smallest phase and gain margins over every crossing, min |1+L|)
    and with the observer (the same, and the closed loop's largest pole), and whether they meet
    :data:`MIN_FB_PHASE_MARGIN_DEG`, :data:`MIN_FB_GAIN_MARGIN_DB` and the population's observer
    margins (:data:`MIN_STABILITY_MARGIN`, :data:`MIN_PHASE_MARGIN_DEG`): ``accepted``."""
    fb = OpenLoop(params["drive_plant"], params["servo"]).margins(MARGIN_POINTS)
    obs = ObserverOpenLoop(params["drive_plant"], params["servo"], params["disturbance_observer"]).margins(MARGIN_POINTS)
    radius = spectral_radius(params)
    out = {"fb": {"crossover_hz": fb.crossover_hz, "phase_margin_deg": fb.phase_margin_deg,
                  "gain_margin_db": fb.gain_margin_db, "stability_margin": fb.stability_margin},
           "dob": {"crossover_hz": obs.crossover_hz, "phase_margin_deg": obs.phase_margin_deg,
                   "gain_margin_db": obs.gain_margin_db, "stability_margin": obs.stability_margin,
                   "spectral_radius": radius, "stable": bool(radius < 1.0)}}
    out["accepted"] = bool(fb.phase_margin_deg >= MIN_FB_PHASE_MARGIN_DEG and fb.gain_margin_db >= MIN_FB_GAIN_MARGIN_DB
                           and radius < 1.0 and obs.stability_margin >= MIN_STABILITY_MARGIN
                           and abs(obs.phase_margin_deg) >= MIN_PHASE_MARGIN_DEG)
    return out


def key_values(params: dict) -> dict[str, float]:
    """Every key's value in a run's parameters (a value within 1e-9 of the key's default is the
    default: the DAC update delay is a difference of two decimal numbers)."""
    from hdd_plant.drive import dac_update_delay_s
    plant, shaker = params["drive_plant"], params["shaker"]
    raw = {"arm_mode_scale": plant["actuator.arm_mode_scale"], "dac_update_delay_s": dac_update_delay_s(plant),
           "vcm_lpf.zeta": plant["vcm_lpf.zeta"], "base.b_sm": plant["base.b_sm"],
           "profile.hold_s": shaker["profile.hold_s"]}
    defaults = {n: INTERPRETATION_KEY[n].default for n in raw}
    return {n: (defaults[n] if math.isclose(v, defaults[n], rel_tol=1e-9) else float(v)) for n, v in raw.items()}


def reading_of(params: dict) -> Reading:
    """The reading a run's parameters hold: the named drive of its actuator reading and every key's
    value (a drive file written by :func:`drive_yaml` gives its reading back)."""
    return Reading.of(params["drive_plant"]["actuator.reading"], key_values(params))


def evaluate_reading(reading: Reading, seed: int = SEED, margins: bool = True) -> ReadingEvaluation:
    """Every figure of ``reading``: the open loop from its matrices (on the report's grid), the rest
    from in-memory runs of the paper campaign's profiles and sets, analysed as the campaign analyses
    its bags; with ``margins``, :func:`reading_margins` too.

    A reading the bench refuses (an unstable loop, with or without the observer, a run that diverges)
    gets ``error`` and infinite residuals."""
    ev = combine(reading, _part("plain", reading, seed), _part("random", reading, seed))
    if margins and not ev.error:
        ev.margins = reading_margins(reading, seed)
    return ev


# ---- the search ------------------------------------------------------------------------------------

def _midpoints(key: Key, value: float, grid: list[float]) -> list[float]:
    """The points halfway (in the key's scale) between ``value`` and its neighbours on ``grid``."""
    g = sorted(set(grid))
    i = g.index(value)
    out = []
    for j in (i - 1, i + 1):
        if 0 <= j < len(g):
            a, b = g[i], g[j]
            mid = math.sqrt(a * b) if key.log and a > 0 and b > 0 else 0.5 * (a + b)
            mid = key.clip(mid)
            if mid not in g:
                out.append(mid)
    return out


@dataclass
class SearchResult:
    best: dict[str, float]
    best_value: float
    evaluated: dict[tuple, float]          # every point evaluated (values in key order) -> objective
    passes: int


def coordinate_search(keys: tuple[Key, ...], objective, start: dict[str, float] | None = None, grids=None,
                      refine: int = 3, max_passes: int = 6, evaluate_many=None) -> SearchResult:
    """Minimise ``objective(values)`` over ``keys``, each on its grid, one key at a time.

    Parameters
    ----------
    keys : tuple of Key
        The keys searched; each value is kept within ``[key.lo, key.hi]`` (and on its quantum).
    objective : callable
        ``{key name: value} -> float`` (``inf`` for a point that cannot be had).
    start : dict, optional
        Where the search starts (default: every key's default).
    grids : dict, optional
        Key name -> the values tried (default: ``key.grid``).
    refine : int
        Rounds of halving each key's step around the best point after the grid search.
    max_passes : int
        Passes over the keys per stage, at most.
    evaluate_many : callable, optional
        ``list of value dicts -> list of objectives`` (e.g. over processes); default one by one.

    Returns
    -------
    SearchResult
        The best point, its objective, every point evaluated and the passes made.
    """
    grids = {k.name: sorted({k.clip(v) for v in (grids or {}).get(k.name, k.grid)}) for k in keys}
    point = {k.name: k.clip((start or {}).get(k.name, k.default)) for k in keys}
    for k in keys:
        if point[k.name] not in grids[k.name]:
            grids[k.name] = sorted(grids[k.name] + [point[k.name]])
    seen: dict[tuple, float] = {}

    def as_key(values: dict) -> tuple:
        return tuple(values[k.name] for k in keys)

    def values_of(points: list[dict]) -> list[float]:
        todo = [p for p in points if as_key(p) not in seen]
        unique = list({as_key(p): p for p in todo}.values())
        got = evaluate_many(unique) if evaluate_many else [objective(p) for p in unique]
        for p, v in zip(unique, got):
            seen[as_key(p)] = float(v)
        return [seen[as_key(p)] for p in points]

    best = values_of([point])[0]
    passes = 0
    for stage in range(refine + 1):
        for _ in range(max_passes):
            passes += 1
            moved = False
            for k in keys:
                tried = [{**point, k.name: v} for v in grids[k.name]]
                vals = values_of(tried)
                i = int(np.argmin(vals))
                if vals[i] < best - 1e-12:
                    best, point, moved = vals[i], tried[i], True
            if not moved:
                break
        if stage == refine:
            break
        refined = False
        for k in keys:          # halve the step of each key around the best point
            mids = _midpoints(k, point[k.name], grids[k.name])
            if mids:
                grids[k.name] = sorted(set(grids[k.name]) | set(mids))
                refined = True
        if not refined:
            break
    return SearchResult(point, best, seen, passes)


def pareto_front(points: list[tuple[float, float, object]]) -> list[tuple[float, float, object]]:
    """The points no other point beats on both objectives (``(a, b, payload)``, lower is better), by a."""
    finite = sorted((p for p in points if math.isfinite(p[0]) and math.isfinite(p[1])), key=lambda p: (p[0], p[1]))
    front, best_b = [], math.inf
    for p in finite:
        if p[1] < best_b - 1e-12:
            front.append(p)
            best_b = p[1]
    return front


def prune(best: ReadingEvaluation, evaluate_many, accepted=lambda e: True) -> ReadingEvaluation:
    """``best`` with every key the fit does not need back at its default: the cheapest key is put back
    while the residual stays within :data:`PRUNE_RESIDUAL` of ``best``'s (and ``accepted(evaluation)`` holds:
    the margins), one key at a time."""
    current = best
    while True:
        moved = [k for k in INTERPRETATION_KEYS if current.reading.value[k.name] != k.default]
        if not moved:
            return current
        trials = sorted(evaluate_many([current.reading.with_value(k.name, k.default) for k in moved]),
                        key=lambda e: e.total)
        cheapest = next((e for e in trials if e.total <= best.total + PRUNE_RESIDUAL and accepted(e)), None)
        if cheapest is None:
            return current
        current = cheapest


def best_accepted(evaluations: list[ReadingEvaluation], accepted, limit: int = 30) -> ReadingEvaluation | None:
    """The lowest residual among ``evaluations`` whose margins ``accepted`` keeps (of the ``limit``
    lowest; None if none of them)."""
    ranked = sorted((e for e in evaluations if not e.error), key=lambda e: e.total)[:limit]
    return next((e for e in ranked if accepted(e)), None)


def key_contributions(best: ReadingEvaluation, seed: int = SEED, evaluate_many=None) -> list[dict]:
    """What each key contributes to ``best``: its residuals with that key put back to its default
    (the key's share of the fit), and the default reading with that key alone set as in ``best``."""
    default = Reading.of(best.reading.drive)
    moved = [k for k in INTERPRETATION_KEYS if best.reading.value[k.name] != k.default]
    readings = [best.reading.with_value(k.name, k.default) for k in moved] + \
               [default.with_value(k.name, best.reading.value[k.name]) for k in moved] + [default]
    evs = (evaluate_many or (lambda rs: [evaluate_reading(r, seed, margins=False) for r in rs]))(readings)
    reset, alone, base = evs[:len(moved)], evs[len(moved):2 * len(moved)], evs[-1]
    out = []
    for k, r, a in zip(moved, reset, alone):
        out.append({"key": k.name, "label": k.label, "default": k.default, "value": best.reading.value[k.name],
                    "reset": r.groups, "alone": a.groups, "best": best.groups, "default_reading": base.groups,
                    "reset_error": r.error, "alone_error": a.error})
    return out


# ---- the whole study ---------------------------------------------------------------------------------

def _part_task(args) -> dict:
    return _part(*args)


def _margins_task(args) -> dict:
    return reading_margins(*args)


class Evaluator:
    """Evaluations of readings on ``workers`` processes (spawned: the caller may hold a ROS context).
    Each part of a reading is run once: the runs no random signal drives are shared by every reading
    that differs from it in the hold only."""

    def __init__(self, seed: int = SEED, workers: int = 1):
        self.seed, self.workers = seed, workers
        self.plain: dict[Reading, dict] = {}
        self.random: dict[Reading, dict] = {}
        self.margins: dict[Reading, dict] = {}
        self._pool = None

    def __enter__(self):
        if self.workers > 1:
            import concurrent.futures
            import multiprocessing
            self._pool = concurrent.futures.ProcessPoolExecutor(max_workers=self.workers,
                                                                mp_context=multiprocessing.get_context("spawn"))
        return self

    def __exit__(self, *exc):
        if self._pool is not None:
            self._pool.shutdown(cancel_futures=True)

    def _map(self, fn, tasks: list) -> list:
        if self._pool is not None and len(tasks) > 1:
            return list(self._pool.map(fn, tasks))
        return [fn(t) for t in tasks]

    @staticmethod
    def plain_key(reading: Reading) -> Reading:
        """The reading with the random-only keys at their defaults: what its plain runs depend on."""
        r = reading
        for name in RANDOM_ONLY:
            r = r.with_value(name, INTERPRETATION_KEY[name].default)
        return r

    def many(self, readings: list[Reading], margins: bool = False) -> list[ReadingEvaluation]:
        readings = list(readings)
        plain = list(dict.fromkeys(self.plain_key(r) for r in readings if self.plain_key(r) not in self.plain))
        random = list(dict.fromkeys(r for r in readings if r not in self.random))
        tasks = [("plain", r, self.seed) for r in plain] + [("random", r, self.seed) for r in random]
        for (kind, r, _), got in zip(tasks, self._map(_part_task, tasks)):
            (self.plain if kind == "plain" else self.random)[r] = got
        out = [combine(r, self.plain[self.plain_key(r)], self.random[r]) for r in readings]
        if margins:
            todo = list(dict.fromkeys(e.reading for e in out if not e.error and e.reading not in self.margins))
            for r, m in zip(todo, self._map(_margins_task, [(r, self.seed) for r in todo])):
                self.margins[r] = m
        for e in out:
            e.margins = self.margins.get(e.reading, {})
        return out

    def one(self, reading: Reading, margins: bool = False) -> ReadingEvaluation:
        return self.many([reading], margins)[0]

    def evaluated(self) -> list[ReadingEvaluation]:
        """Every reading evaluated so far."""
        return self.many(list(self.random))


def consistency_study(quick: bool = False, seed: int = SEED, workers: int = 2, log=None) -> dict:
    """The joint search on both actuator readings, as JSON: the best reading of each, the named
    readings (``rigid_once``, ``literal``) beside them, the Pareto front, each key's contribution and
    the margins of every reading proposed.

    Parameters
    ----------
    quick : bool
        The coarse grids (``Key.quick``) and one refinement round instead of two.
    seed : int
        The bench seed of every run (the paper campaign's).
    workers : int
        Processes evaluating readings in parallel.
    log : callable, optional
        ``log(message)`` as the study goes.
    """
    log = log or (lambda _m: None)
    t0 = time.perf_counter()
    out: dict = {"quick": quick, "seed": seed, "keys": [key_dict(k) for k in INTERPRETATION_KEYS],
                 "figures": [{"id": f.id, "group": f.group, "label": f.label, "paper": f.paper, "kind": f.kind,
                              "tolerance": f.tolerance} for f in PUBLISHED_FIGURES],
                 "criteria": dict(MARGIN_CRITERIA),
                 "search": {}}
    with Evaluator(seed, workers) as ev:
        named = dict(zip(READINGS, ev.many([Reading.of(d) for d in READINGS], margins=True)))
        best: dict[str, ReadingEvaluation] = {}
        for drive in READINGS:
            log(f"consistency: searching the keys on the {drive} reading")
            t = time.perf_counter()

            def many(points, drive=drive):
                return [e.total for e in ev.many([Reading.of(drive, p) for p in points])]
            grids = {k.name: (k.quick if quick else k.grid) for k in INTERPRETATION_KEYS}
            res = coordinate_search(INTERPRETATION_KEYS, None, grids=grids, refine=1 if quick else 2, evaluate_many=many)
            best[drive] = ev.one(Reading.of(drive, res.best), margins=True)
            out["search"][drive] = {"evaluated": len(res.evaluated), "passes": res.passes,
                                    "wall_s": round(time.perf_counter() - t, 1)}
        # the proposal: the lowest residual whose margins a servo engineer keeps, the keys it does not need
        # put back
        def accepted(e: ReadingEvaluation) -> bool:
            return bool(ev.one(e.reading, margins=True).margins.get("accepted"))
        found = best_accepted(ev.evaluated(), accepted) or min(best.values(), key=lambda e: e.total)
        log("consistency: the keys the fit does not need put back, what each key contributes, the Pareto front")
        overall = ev.one(prune(found, ev.many, accepted).reading, margins=True)
        contrib = key_contributions(overall, seed, evaluate_many=ev.many)
        everything = [e for e in ev.evaluated() if not e.error]
        front = pareto_front([(e.groups[PARETO_GROUPS[0]], e.groups[PARETO_GROUPS[1]], e) for e in everything])
        front_evs = ev.many([e.reading for _, _, e in front], margins=True)
        out.update({
            "named": {d: e.to_dict() for d, e in named.items()},
            "best": {d: e.to_dict() for d, e in best.items()},
            "found": found.to_dict(),
            "overall": overall.to_dict(),
            "contributions": contrib,
            "pareto": [e.to_dict() for e in front_evs],
            "cloud": [{"drive": e.reading.drive, **{g: e.groups[g] for g in (*FIGURE_GROUPS, "all")}} for e in everything],
            "refused": sum(1 for e in ev.evaluated() if e.error),
            "evaluations": len(ev.random)})
    out["verdict"] = verdict(out)
    out["wall_s"] = round(time.perf_counter() - t0, 1)
    return out


def key_dict(k: Key) -> dict:
    return {"name": k.name, "label": k.label, "unit": k.unit, "default": k.default, "lo": k.lo, "hi": k.hi,
            "grid": list(k.grid), "quick": list(k.quick), "why": k.why, "log": k.log, "quantum": k.quantum,
            "show": k.show}


def verdict(result: dict) -> dict:
    """Whether the best reading should replace the default: it must fit every group better (lower RMS
    residual overall and in no group worse by more than 10 %) and keep the margins
    (:func:`reading_margins`' ``accepted``)."""
    default, best = result["named"]["rigid_once"], result["overall"]
    better = best["groups"]["all"] < default["groups"]["all"]
    worse = [g for g in FIGURE_GROUPS if best["groups"][g] > 1.1 * default["groups"][g] + 1e-9]
    accepted = bool(best["margins"].get("accepted"))
    return {"default": "rigid_once", "best": best["label"], "better_overall": bool(better), "worse_groups": worse,
            "margins_accepted": accepted, "replace_default": bool(better and not worse and accepted)}


# ---- the named drive configuration ------------------------------------------------------------------

def drive_yaml(e: dict, name: str, default_total: float | None = None) -> str:
    """A reading of the study (``result["overall"]``: :meth:`ReadingEvaluation.to_dict`) as a named drive
    configuration (``config/drives/<name>.yaml``), with a comment saying what it fits and its margins."""
    r = Reading.of(e["reading"]["drive"], e["reading"]["values"])
    g, m = e["groups"], e["margins"]
    lines = [f"# Drive configuration \"{name}\": the reading a joint search of the interpretation keys fits best",
             "# (hdd-bench consistency --write-drive; docs/model.md, section 9), on the actuator reading",
             f"# {r.drive}, every other parameter {r.drive}'s. Moved, each within the bounds the text allows:"]
    lines += [f"#   {k.label}: {k.text(r.value[k.name])} ({r.drive}: {k.text(k.default)})" for k in INTERPRETATION_KEYS
              if r.value[k.name] != k.default]
    lines += [f"# Its residual over the {len(PUBLISHED_FIGURES)} published simulation figures (each one's deviation over the",
              "# report's tolerance for 'reproduces', RMS): " + f"{g['all']:.2f}"
              + (f" (rigid_once: {default_total:.2f})" if default_total is not None else "")
              + f"; {e['reproduced']} of {len(PUBLISHED_FIGURES)} figures within the tolerance.",
              "# By group: " + ", ".join(f"{k} {g[k]:.2f}" for k in FIGURE_GROUPS) + "."]
    if m:
        fb, ob = m["fb"], m["dob"]
        lines += [f"# Margins: feedback only {fb['crossover_hz']:.0f} Hz, PM {fb['phase_margin_deg']:.1f} deg, "
                  f"GM {fb['gain_margin_db']:.2f} dB, min |1+L| {fb['stability_margin']:.3f};",
                  f"# with the observer (Q 5 kHz) PM {ob['phase_margin_deg']:.1f} deg, GM {ob['gain_margin_db']:.2f} dB, "
                  f"min |1+L| {ob['stability_margin']:.3f}, largest closed-loop pole |z| {ob['spectral_radius']:.4f}."]
    from hdd_bench.core import config_dir
    from hdd_bench.run import load_param_file
    # the named drive's own parameters (its reading and servo gain), then the keys moved
    flat = load_param_file(config_dir() / "drives" / f"{r.drive}.yaml")
    for node, params in (reading_layer(r) or {}).items():
        flat.setdefault(node, {}).update(params)
    import yaml
    body = {node: {"ros__parameters": nest(params)} for node, params in flat.items()}
    return "\n".join(lines) + "\n" + yaml.safe_dump(body, sort_keys=False, default_flow_style=False)


def reading_layer(reading: Reading) -> dict[str, dict] | None:
    """The one parameter layer of ``reading`` beside its named drive (None: the drive as it is)."""
    layers = reading.layers()
    return layers[0][1] if layers else None
