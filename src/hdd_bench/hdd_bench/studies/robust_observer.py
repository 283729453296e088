"""A disturbance observer robust over a drive population: which Q cut-off keeps every drawn drive
stable, and what it costs in PES reduction.

The observer is designed once, on the nominal drive (the population's practice,
:func:`hdd_bench.plans.population_spec.nominal_designs`), and given to every drawn drive.  For each candidate
``q_cutoff_hz`` and each drive the linearized loops alone are assessed (seconds, no campaign):

* stability: the eigenvalues of the closed loop composed from the plant's own sampled model
  (:meth:`hdd_plant.drive.DrivePlant.loop_model`), the servo, the observer's inverse, Q and the
  ``z^-d`` delay -- the loop :func:`hdd_bench.run.build.loop_verdict` checks from its poles when the bench
  decides whether to refuse a run.  That check (a few milliseconds) is run too: it also refuses a loop that is
  stable but rings too long (an arm-mode pole at |z| = 0.9999 has not decayed by 1e-3 after its
  0.2 s), and a drive the bench refuses is lost whatever its eigenvalues say;
* the observer loop's margins (:meth:`hdd_bench.analysis.loop.ObserverOpenLoop.margins`): min |1 + L| and
  the phase margin;
* the PES reduction the closed form predicts, ``1 - |1 + L_fb| / |1 + L_dob|`` at sine
  frequencies (:func:`hdd_bench.studies.paper.observer_ratio`), and its RMS counterpart under the random
  profile (:func:`random_rms_ratio`).

The proposal is the highest cut-off whose every drive is stable with the stated margins and whose
quiet run on the nominal drive (no excitation: PES quantization and sensor noise only) never
drives the DAC into saturation.  Only that quiet run simulates; it is short (0.3 s by default).
"""
from __future__ import annotations

import math
import tempfile
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from hdd_bench.analysis import Margins, ObserverOpenLoop, OpenLoop, exact_stability_margin, margins, sensitivity_ratio
from hdd_bench.plans import PopulationFile, draw_drive, nominal_designs, read_population
from hdd_bench.run import build_run
from hdd_common.params import ConfigError

DEFAULT_Q_HZ = (5000.0, 4000.0, 3000.0, 2500.0, 2000.0, 1500.0, 1000.0, 700.0, 400.0)
SINE_HZ = (40.0, 100.0, 200.0)
# The margins every drawn drive must keep with the observer on: a sensitivity peak below 20 dB
# and at least 5 deg of phase. The feedback loop alone reaches 0.22 and 18 deg on the worst drive
# of the shipped population, and no observer design keeps 0.2 and 10 deg on all of them.
MIN_STABILITY_MARGIN = 0.1
MIN_PHASE_MARGIN_DEG = 5.0
QUIET_S = 0.3
# PES noise of the quiet run when the population sets none: the bench's 'PES noise on' (dobq400's)
QUIET_PES_NOISE_RMS_M = 0.05e-6
# Points of the margins' log grid, 1 Hz to Nyquist.  The bench's default (20000) makes
# python-control's crossing search slow over a population (it evaluates its spline point by point);
# 2000 gives the phase margin to ~0.005 deg (tested against 20000), and min |1 + L| is polished on
# the exact response anyway (loop.exact_stability_margin).
GRID_POINTS = 2000
NOMINAL_Q_HZ = 5000.0      # the paper's design, what the cost is quoted against


# ---- one drive, one observer --------------------------------------------------------------------

def _z_tf(b, a, ts: float):
    """python-control transfer function of ``b(z^-1) / a(z^-1)`` (coefficients ascending in z^-1)."""
    import control
    n = max(len(b), len(a))
    # padded to equal length, ascending powers of z^-1 are descending powers of z
    return control.tf(np.pad(np.asarray(b, float), (0, n - len(b))),
                      np.pad(np.asarray(a, float), (0, n - len(a))), ts)


def closed_loop(params: dict[str, dict], plant_model=None):
    """The linearized closed loop of plant, servo and observer as one python-control state space.

    Parameters
    ----------
    params : dict
        A run's validated parameters with ``drive_plant``, ``servo`` and a designed
        ``disturbance_observer`` (``inverse.b``, ``inverse.a``, ``delay_samples``, ``q_cutoff_hz``).
    plant_model : hdd_plant.lti.StateSpace, optional
        ``DrivePlant(params["drive_plant"]).loop_model()``, if at hand.

    Returns
    -------
    control.StateSpace
        From an input added at the DAC output [V] to the true PES [m].  The blocks are composed as
        state spaces (no minimal realization across them), so every mode the simulation carries is
        a pole here: the converters at unit gain, the PES noise off, as in
        :func:`hdd_bench.run.design.linearized`.
    """
    import control

    from hdd_controllers.dob import q_filter
    from hdd_controllers.lead_lag import LeadLagServo
    from hdd_plant.drive import DrivePlant
    pm = plant_model if plant_model is not None else DrivePlant(params["drive_plant"]).loop_model()
    ts = pm.dt
    obs = params["disturbance_observer"]
    servo = LeadLagServo(params["servo"])
    plant = control.ss(pm.A, pm.B, pm.C, pm.D, ts)
    c = control.ss(_z_tf(servo.input_gain * np.asarray(servo.filter.b), servo.filter.a, ts))
    q = control.ss(_z_tf(*q_filter(obs["q_cutoff_hz"], obs["sample_time_s"]), ts))
    inverse = control.ss(_z_tf(obs["inverse.b"], obs["inverse.a"], ts))
    delay = control.ss(control.tf([1.0], [1.0] + [0.0] * int(obs["delay_samples"]), ts))
    # u = C y - Q (G_inv y - z^-d u): the feedback the plant sees is (C - Q G_inv) / (1 - Q z^-d),
    # realized with the Q z^-d loop closed inside (its integrator is a state, not a cancellation)
    controller = (c - q * inverse) * control.feedback(control.ss([], [], [], [[1.0]], ts), q * delay, sign=1)
    # the servo's sign (LOOPGAIN) is inside C: the plant's loop is closed positively
    return control.feedback(plant, controller, sign=1)


def spectral_radius(params: dict[str, dict], plant_model=None) -> float:
    """Largest |z| of the closed loop's poles (:func:`closed_loop`); the loop is stable below 1."""
    return float(np.max(np.abs(np.linalg.eigvals(closed_loop(params, plant_model).A))))


def margin_grid(ts: float, n: int = GRID_POINTS) -> np.ndarray:
    """The grid [Hz] :meth:`hdd_bench.analysis.loop.OpenLoop.margins` samples: 1 Hz to 0.999 Nyquist, log-spaced."""
    return np.geomspace(1.0, 0.999 * 0.5 / ts, n)


def random_pes_weight(f_hz: np.ndarray, shaker: dict) -> np.ndarray:
    """Relative power spectrum [1/Hz, arbitrary scale] of the track's motion under the ``random``
    profile, the weight of ``|S|^2`` in the PES spectrum.

    Assumed: the base acceleration is white uniform values held ``profile.hold_s`` (a zero-order
    hold: ``sinc^2(f hold)``), through the table's washout (2nd-order Butterworth high-pass at
    ``washout_hz``: ``f^4 / (f^4 + f_w^4)``); the track moves ``l_h theta_b``, i.e. acceleration
    over ``w^2`` (paper.py's ``fb_pes_model_um``).  Aliasing of the hold's spectrum above Nyquist
    is left out (the ``1/w^4`` makes it negligible), as is the PES noise (5 nm against ~1 um).
    """
    f = np.asarray(f_hz, dtype=float)
    hold = np.sinc(f * shaker["profile.hold_s"]) ** 2
    fw = shaker["washout_hz"]
    washout = f ** 4 / (f ** 4 + fw ** 4) if fw > 0 else np.ones_like(f)
    return hold * washout / (2 * np.pi * f) ** 4


def random_rms_ratio(f_hz: np.ndarray, l_fb: np.ndarray, l_dob: np.ndarray, shaker: dict) -> float:
    """PES RMS with the observer over PES RMS without, under the ``random`` profile [1].

    ``sqrt( int |S_dob|^2 W df / int |S_fb|^2 W df )`` over ``f_hz`` (1 Hz to Nyquist: below 1 Hz
    the washout leaves nothing), ``W`` = :func:`random_pes_weight`, ``S = 1 / (1 + L)``.
    """
    w = random_pes_weight(f_hz, shaker)
    fb = np.trapezoid(w / np.abs(1.0 + l_fb) ** 2, f_hz)
    dob = np.trapezoid(w / np.abs(1.0 + l_dob) ** 2, f_hz)
    return float(np.sqrt(dob / fb))


@dataclass
class DriveAssessment:
    """One drive with one observer, from its linearized loops."""

    tag: str
    q_cutoff_hz: float
    spectral_radius: float               # largest |z| of the closed loop's poles
    accepted: bool                       # the bench would run it: hdd_bench.run.loop_verdict
    stability_margin: float              # min |1 + L_dob| (of an unstable loop too: then it is no margin)
    stability_margin_hz: float
    phase_margin_deg: float | None       # the smallest in magnitude over the gain crossings; None: no crossing
    crossover_hz: float | None
    reduction: dict[float, float]        # sine frequency [Hz] -> 1 - |S_dob / S_fb| (a fraction)
    reduction_random: float              # 1 - RMS ratio under the random profile

    @property
    def stable(self) -> bool:
        return self.spectral_radius < 1.0

    @property
    def works(self) -> bool:
        """Stable, and not refused by the bench: the drive runs with this observer."""
        return self.stable and self.accepted

    def to_dict(self) -> dict:
        return {"tag": self.tag, "q_cutoff_hz": self.q_cutoff_hz, "stable": self.stable,
                "spectral_radius": self.spectral_radius, "accepted_by_the_bench": self.accepted,
                "stability_margin": self.stability_margin,
                "stability_margin_hz": self.stability_margin_hz, "phase_margin_deg": self.phase_margin_deg,
                "crossover_hz": self.crossover_hz,
                "reduction": {f"{f:g}": r for f, r in self.reduction.items()},
                "reduction_random": self.reduction_random}


def assess_drive(tag: str, run, q_list, sine_hz=SINE_HZ,
                 grid_points: int = GRID_POINTS) -> tuple[dict, list[DriveAssessment]]:
    """One drive (its validated run with the nominal observer, :func:`drive_run`) under every Q in
    ``q_list`` [Hz].

    Returns the feedback loop's own margins (``{"stability_margin", "phase_margin_deg"}``: what
    the observer starts from) and one :class:`DriveAssessment` per cut-off.

    The drive is discretized once and its response on the margins' grid computed once: neither
    depends on Q, and every candidate's ``L_dob = -C_eq P`` reuses them.  The margins are
    :func:`hdd_bench.analysis.loop.margins` (python-control: every crossing) on that grid, min |1 + L|
    polished on the exact response (:func:`hdd_bench.analysis.loop.exact_stability_margin`).
    """
    from hdd_bench.run import loop_verdict
    from hdd_plant.drive import DrivePlant
    params = run.params
    plant = DrivePlant(params["drive_plant"])
    fb = OpenLoop(params["drive_plant"], params["servo"], plant)
    f = margin_grid(fb.plant.ts, grid_points)
    p_grid = fb.plant_response(f)
    fs = np.asarray(sine_hz, dtype=float)
    p_sine = fb.plant_response(fs)
    l_fb_grid = -fb.controller_response(f) * p_grid
    l_fb_sine = -fb.controller_response(fs) * p_sine
    m_fb = _margins_or_none(lambda ff: l_fb_grid if np.array_equal(ff, f) else fb.response(ff), f, grid_points)
    feedback = {"stability_margin": m_fb.stability_margin if m_fb else exact_stability_margin(fb.response, f, l_fb_grid)[0],
                "phase_margin_deg": m_fb.phase_margin_deg if m_fb else None}
    out = []
    for q in q_list:
        p = {**params, "disturbance_observer": {**params["disturbance_observer"], "q_cutoff_hz": float(q)}}
        ol = ObserverOpenLoop(p["drive_plant"], p["servo"], p["disturbance_observer"], plant)
        l_grid = -ol.controller_response(f) * p_grid
        m = _margins_or_none(lambda ff: l_grid if np.array_equal(ff, f) else ol.response(ff), f, grid_points)
        sm, sm_hz = (m.stability_margin, m.stability_margin_hz) if m else exact_stability_margin(ol.response, f, l_grid)
        verdict = loop_verdict(run.with_controllers(run.controllers, run.run_id, p))
        accepted = verdict is None or verdict.stable
        ratio = sensitivity_ratio(l_fb_sine, -ol.controller_response(fs) * p_sine)
        out.append(DriveAssessment(
            tag=tag, q_cutoff_hz=float(q), spectral_radius=spectral_radius(p, fb.plant_model),
            accepted=accepted,
            stability_margin=sm, stability_margin_hz=sm_hz,
            phase_margin_deg=m.phase_margin_deg if m else None, crossover_hz=m.crossover_hz if m else None,
            reduction={float(fr): float(1.0 - r) for fr, r in zip(fs, ratio)},
            reduction_random=1.0 - random_rms_ratio(f, l_fb_grid, l_grid, p["shaker"])))
    return feedback, out


def _margins_or_none(freq_fn, f: np.ndarray, n: int) -> Margins | None:
    try:
        return margins(freq_fn, float(f[0]), float(f[-1]), n)
    except ValueError:          # |L| never crosses 1: no phase margin to quote
        return None


# ---- the population -----------------------------------------------------------------------------

def observer_designs(pf: PopulationFile, q_list) -> dict[float, dict[str, dict]]:
    """The observer designed on the nominal drive for each cut-off [Hz], as the parameter layer
    every drawn drive gets (:func:`hdd_bench.plans.population_spec.nominal_designs`)."""
    spec = replace(pf.spec, controllers=["dob"], sweep=None)
    # the nominal drive itself may be unstable with some Q: the design is still what is assessed
    bench = {**pf.bench, "allow_unstable": True}
    out = {}
    for q in q_list:
        base = {**pf.base, "disturbance_observer": {**pf.base.get("disturbance_observer", {}), "q_cutoff_hz": float(q)}}
        d = nominal_designs(spec, pf.drive, base, bench, pf.where)
        d["disturbance_observer"]["q_cutoff_hz"] = float(q)
        out[float(q)] = d
    return out


def drive_run(pf: PopulationFile, designs: dict[str, dict], tag: str, varied: dict[str, dict]):
    """The validated run of drive ``tag`` with the observer set (``dob``), built whether its loop is
    stable or not (that is what is being asked: ``bench.allow_unstable``)."""
    return build_run(pf.spec.profiles[0], "dob", drive=pf.drive, layers=pf.layers(designs, tag, varied),
                     bench={**pf.bench, "allow_unstable": True}, run_id=f"{pf.spec.profiles[0]}_dob@{tag}")


def drawn_drives(pf: PopulationFile) -> dict[str, dict]:
    """Tag -> varied values of every drawn drive (``d000`` ...; the sweep is not part of the yield)."""
    return {f"d{i:03d}": draw_drive(pf.spec, i) for i in range(pf.spec.drives)}


def quiet_noise_rms_m(pf: PopulationFile) -> float:
    """PES noise [m] of the quiet run: the population's own, or :data:`QUIET_PES_NOISE_RMS_M` when it
    has none (without noise a still head reads 0 and the quantizer never moves: nothing is tested)."""
    own = pf.nominal["drive_plant"]["pes.noise_rms_m"]
    return float(own) if own > 0 else QUIET_PES_NOISE_RMS_M


def quiet_dac_saturations(pf: PopulationFile, designs: dict[str, dict], seconds: float = QUIET_S,
                          noise_rms_m: float | None = None) -> dict:
    """DAC saturations of a run with no excitation on the nominal drive with this observer.

    A ``sine`` profile at 0 G in direct mode, PES noise ``noise_rms_m`` [m] (default
    :func:`quiet_noise_rms_m`) and the drive's converters (the PES quantization): what the
    observer's inverse, which amplifies the high frequencies, makes of noise alone.  The bag goes
    to a temporary folder that is removed.  Returns ``{"status", "dac_saturations", "u_cmd_peak_v",
    "u_cmd_rms_v", "refused"}``.
    """
    from hdd_bench.analysis import analyze_run
    from hdd_bench.bags import read_run_bag
    from hdd_bench.run import run_direct
    noise = quiet_noise_rms_m(pf) if noise_rms_m is None else float(noise_rms_m)
    quiet = {"shaker": {"profile.amplitude_g": 0.0}, "drive_plant": {"pes.noise_rms_m": noise}}
    try:
        cfg = build_run("sine100", "dob", drive=pf.drive, layers=pf.layers(designs, "nominal", quiet),
                        bench={**pf.bench, "duration_s": seconds, "settle_s": 0.0}, run_id="quiet_dob")
    except ConfigError as exc:
        return {"status": f"refused: {exc}", "dac_saturations": None, "u_cmd_peak_v": None, "u_cmd_rms_v": None,
                "refused": True}
    with tempfile.TemporaryDirectory(prefix="hdd_dob_quiet_") as tmp:
        res = run_direct(cfg, Path(tmp) / cfg.run_id)
        bag = read_run_bag(Path(tmp) / cfg.run_id)
        m = analyze_run(bag) if res.status == "ok" else {}
        u = bag.signal("u_cmd")
    return {"status": res.status, "dac_saturations": m.get("dac_saturations"),
            "u_cmd_peak_v": float(np.max(np.abs(u))) if u.size else None,
            "u_cmd_rms_v": float(np.sqrt(np.mean(u ** 2))) if u.size else None, "refused": False}


@dataclass
class Candidate:
    """One cut-off over every drawn drive."""

    q_cutoff_hz: float
    drives: list[DriveAssessment]
    quiet: dict | None = None            # :func:`quiet_dac_saturations`, when it was run

    @property
    def stable(self) -> list[DriveAssessment]:
        """The drives whose closed loop is stable (eigenvalues)."""
        return [d for d in self.drives if d.stable]

    @property
    def working(self) -> list[DriveAssessment]:
        """The drives that run: stable and not refused by the bench."""
        return [d for d in self.drives if d.works]

    @property
    def fraction_working(self) -> float:
        """The yield: drives that run over drives drawn."""
        return len(self.working) / len(self.drives)

    def worst(self, key: str) -> tuple[float | None, str | None]:
        """Lowest ``key`` over ALL drives, unstable ones included, and the drive it is on.  A drive
        without a gain crossing has no margin: it counts as 0."""
        vals = [(getattr(d, key) if getattr(d, key) is not None else 0.0, d.tag) for d in self.drives]
        return min(vals) if vals else (None, None)

    def mean_reduction(self, f_hz: float | None = None) -> float | None:
        """Mean predicted reduction over the working drives (a refused drive has no PES to reduce)."""
        vals = [d.reduction_random if f_hz is None else d.reduction[f_hz] for d in self.working]
        return float(np.mean(vals)) if vals else None

    def meets(self, min_stability_margin: float, min_phase_margin_deg: float) -> bool:
        """Every drive stable and run, and the worst margins at or above the thresholds."""
        return (self.fraction_working == 1.0 and self.worst("stability_margin")[0] >= min_stability_margin
                and self.worst("phase_margin_deg")[0] >= min_phase_margin_deg)

    def quiet_ok(self) -> bool:
        return bool(self.quiet) and self.quiet["status"] == "ok" and self.quiet["dac_saturations"] == 0

    def to_dict(self, sine_hz) -> dict:
        (sm, sm_tag), (pm, pm_tag) = self.worst("stability_margin"), self.worst("phase_margin_deg")
        return {"q_cutoff_hz": self.q_cutoff_hz, "drives": len(self.drives), "stable": len(self.stable),
                "working": len(self.working), "fraction_working": self.fraction_working,
                "unstable_drives": [d.tag for d in self.drives if not d.stable],
                "refused_by_the_bench": [d.tag for d in self.drives if not d.accepted],
                "worst_stability_margin": sm, "worst_stability_margin_drive": sm_tag,
                "worst_phase_margin_deg": pm, "worst_phase_margin_drive": pm_tag,
                "mean_reduction": {f"{f:g}": self.mean_reduction(f) for f in sine_hz},
                "mean_reduction_random": self.mean_reduction(), "quiet_run": self.quiet,
                "per_drive": [d.to_dict() for d in self.drives]}


@dataclass
class RobustDesign:
    population: str
    candidates: list[Candidate]          # highest cut-off first
    min_stability_margin: float
    min_phase_margin_deg: float
    sine_hz: tuple
    nominal: dict[float, DriveAssessment]   # the nominal drive under each candidate
    proposed: Candidate | None
    feedback: dict[str, dict]            # tag -> the feedback loop's own margins, without the observer
    quiet: dict                          # the quiet runs' length [s] and PES noise [m]
    wall_s: dict = field(default_factory=dict)

    def feedback_worst(self, key: str) -> tuple[float | None, str | None]:
        """Lowest feedback-only ``key`` over the drives: the floor no observer raises."""
        vals = [(m[key] if m[key] is not None else 0.0, tag) for tag, m in self.feedback.items()]
        return min(vals) if vals else (None, None)

    @property
    def highest_all_stable(self) -> Candidate | None:
        """The highest cut-off with every drive stable and run, whatever its margins."""
        return next((c for c in self.candidates if c.fraction_working == 1.0), None)

    def candidate(self, q_cutoff_hz: float) -> Candidate | None:
        return next((c for c in self.candidates if c.q_cutoff_hz == q_cutoff_hz), None)

    def to_dict(self) -> dict:
        return {"population": self.population, "drives": len(self.candidates[0].drives),
                "criteria": {"min_stability_margin": self.min_stability_margin,
                             "min_phase_margin_deg": self.min_phase_margin_deg,
                             "quiet_run": {"what": "no DAC saturation on the nominal drive with noise alone",
                                           **self.quiet}},
                "proposed_q_cutoff_hz": self.proposed.q_cutoff_hz if self.proposed else None,
                "highest_all_stable_q_cutoff_hz": self.highest_all_stable.q_cutoff_hz if self.highest_all_stable else None,
                "candidates": [c.to_dict(self.sine_hz) for c in self.candidates],
                "nominal_drive": {f"{q:g}": a.to_dict() for q, a in self.nominal.items()},
                "feedback_only": {"worst_stability_margin": self.feedback_worst("stability_margin"),
                                  "worst_phase_margin_deg": self.feedback_worst("phase_margin_deg"),
                                  "per_drive": self.feedback},
                "wall_s": self.wall_s}


def check_candidates(q_list, ts: float) -> list[float]:
    """The cut-offs [Hz], highest first; each must lie strictly between 0 and Nyquist."""
    try:
        qs = sorted({float(q) for q in q_list}, reverse=True)
    except (TypeError, ValueError):
        raise ConfigError(f"q_cutoff_hz candidates {list(q_list)!r}: give numbers in Hz, e.g. 5000,2500,1000") from None
    nyq = 0.5 / ts
    bad = [q for q in qs if not 0 < q < nyq]
    if not qs or bad:
        raise ConfigError(f"q_cutoff_hz candidates {bad or '(none)'}: each must lie between 0 and Nyquist "
                          f"({nyq:g} Hz), e.g. --q-hz 5000,2500,1000")
    return qs


def robust_design(path: Path, q_list=DEFAULT_Q_HZ, min_stability_margin: float = MIN_STABILITY_MARGIN,
                  min_phase_margin_deg: float = MIN_PHASE_MARGIN_DEG, sine_hz=SINE_HZ, quiet_s: float = QUIET_S,
                  quiet_pes_noise_rms_m: float | None = None, grid_points: int = GRID_POINTS,
                  progress=None) -> RobustDesign:
    """Assess every candidate cut-off on every drawn drive of the population file at ``path`` and
    propose the highest that meets the criteria.

    Parameters
    ----------
    path : Path
        A population campaign file (``config/campaigns/population.yaml``).
    q_list : iterable of float
        Candidate ``q_cutoff_hz`` [Hz].
    min_stability_margin : float
        Lowest acceptable min |1 + L_dob| over the drives [1].
    min_phase_margin_deg : float
        Lowest acceptable phase margin over the drives [deg].
    sine_hz : tuple of float
        Frequencies [Hz] of the predicted sine reductions.
    quiet_s : float
        Length [s] of the quiet run on the nominal drive, one per candidate whose nominal loop is
        stable (a candidate the nominal drive refuses cannot be run at all).
    quiet_pes_noise_rms_m : float, optional
        PES noise [m] of the quiet run; default :func:`quiet_noise_rms_m`.
    grid_points : int
        Points of the margins' frequency grid (:data:`GRID_POINTS`).
    progress : callable, optional
        ``progress(done, total)`` after each drive.
    """
    t0 = time.perf_counter()
    if not min_stability_margin >= 0 or not math.isfinite(min_stability_margin):
        raise ConfigError(f"min_stability_margin = {min_stability_margin}: give min |1 + L| >= 0, e.g. 0.2")
    if not math.isfinite(min_phase_margin_deg):
        raise ConfigError(f"min_phase_margin_deg = {min_phase_margin_deg}: give degrees, e.g. 10")
    if not quiet_s > 0:
        raise ConfigError(f"quiet_s = {quiet_s} s: the quiet run needs a length > 0, e.g. 0.3")
    if quiet_pes_noise_rms_m is not None and not quiet_pes_noise_rms_m >= 0:
        raise ConfigError(f"quiet_pes_noise_rms_m = {quiet_pes_noise_rms_m} m: give a noise RMS >= 0, e.g. 5e-8")
    pf = read_population(path)
    noise = quiet_noise_rms_m(pf) if quiet_pes_noise_rms_m is None else float(quiet_pes_noise_rms_m)
    qs = check_candidates(q_list, pf.nominal["bench"]["sample_time_s"])
    designs = observer_designs(pf, qs)
    t_design = time.perf_counter()
    drives = drawn_drives(pf)
    per_q: dict[float, list[DriveAssessment]] = {q: [] for q in qs}
    # the drives get the highest candidate's design; assess_drive swaps in each cut-off (the
    # inverse and its delay do not depend on Q -- checked below, so a future design that does
    # is not silently assessed with the wrong inverse)
    inverse = {k: v for k, v in designs[qs[0]]["disturbance_observer"].items() if k != "q_cutoff_hz"}
    for q in qs:
        other = {k: v for k, v in designs[q]["disturbance_observer"].items() if k != "q_cutoff_hz"}
        if other != inverse:
            raise RuntimeError(f"the observer's inverse designed for Q {q:g} Hz differs from Q {qs[0]:g} Hz's; "
                               "assess_drive assumes it does not depend on Q")
    feedback: dict[str, dict] = {}
    for i, (tag, varied) in enumerate(drives.items()):
        feedback[tag], assessed = assess_drive(tag, drive_run(pf, designs[qs[0]], tag, varied), qs, sine_hz,
                                               grid_points)
        for a in assessed:
            per_q[a.q_cutoff_hz].append(a)
        if progress:
            progress(i + 1, len(drives))
    t_linear = time.perf_counter()
    nominal = {a.q_cutoff_hz: a for a in
               assess_drive("nominal", drive_run(pf, designs[qs[0]], "nominal", {}), qs, sine_hz, grid_points)[1]}
    candidates = [Candidate(q, per_q[q]) for q in qs]
    for c in candidates:
        if nominal[c.q_cutoff_hz].works:
            c.quiet = quiet_dac_saturations(pf, designs[c.q_cutoff_hz], quiet_s, noise)
    proposed = next((c for c in candidates if c.meets(min_stability_margin, min_phase_margin_deg) and c.quiet_ok()),
                    None)
    t_end = time.perf_counter()
    return RobustDesign(str(path), candidates, min_stability_margin, min_phase_margin_deg, tuple(sine_hz), nominal,
                        proposed, feedback, {"seconds": quiet_s, "pes_noise_rms_m": noise},
                        wall_s={"designs": round(t_design - t0, 2), "linear": round(t_linear - t_design, 2),
                                "quiet_runs": round(t_end - t_linear, 2), "total": round(t_end - t0, 2)})
