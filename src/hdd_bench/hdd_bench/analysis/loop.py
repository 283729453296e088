"""Open loop of the nominal feedback loop, from the simulated cores themselves.

``L(z) = -C(z) P(z)``: P from the DAC output to the true PES (the plant's own
discretized matrices, delay line included), C from the PES reading to the DAC
command (the servo's own coefficients), the converters at their unit gains.
With the sign of LOOPGAIN inside C, L is positive at low frequency and the
loop is stable when ``1 + L`` keeps its zeros inside the unit circle.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hdd_common.memo import DesignMemo, params_key
from hdd_controllers.lead_lag import LeadLagServo
from hdd_plant.drive import DrivePlant, dac_update_delay_s

PAPER = {"crossover_hz": 635.0, "gain_margin_db": 5.0, "phase_margin_deg": 25.0}


@dataclass
class Margins:
    """Every crossing of an open loop ``L`` and the margins an engineer quotes from them.

    A gain crossing is where ``|L| = 1`` (its phase margin: how far ``angle L`` is from -180 deg
    there); a phase crossing is where ``angle L = -180 deg`` (its gain margin ``-20 log10 |L|``:
    negative where ``|L| > 1``, i.e. a gain *decrease* by that much destabilizes).  The quoted
    margins are the smallest over the crossings (python-control's choice): the phase margin of
    smallest magnitude, the gain margin nearest 0 dB.
    """

    gain_crossings_hz: list[float]
    phase_margins_deg: list[float]        # one per gain crossing
    phase_crossings_hz: list[float]
    gain_margins_db: list[float]          # one per phase crossing
    crossover_hz: float                   # the gain crossing of the quoted phase margin
    phase_margin_deg: float
    phase_crossover_hz: float             # the phase crossing of the quoted gain margin
    gain_margin_db: float
    upper_gain_margin_db: float | None    # smallest gain increase to instability
    lower_gain_margin_db: float | None    # smallest gain decrease to instability (negative dB)
    stability_margin: float               # min |1 + L|: the distance of the Nyquist curve from -1
    stability_margin_hz: float
    sensitivity_peak_db: float            # max |1 / (1 + L)| = 1 / stability margin, in dB

    def to_dict(self) -> dict:
        return {
            "crossover_hz": self.crossover_hz, "phase_margin_deg": self.phase_margin_deg,
            "phase_crossover_hz": self.phase_crossover_hz, "gain_margin_db": self.gain_margin_db,
            "upper_gain_margin_db": self.upper_gain_margin_db, "lower_gain_margin_db": self.lower_gain_margin_db,
            "stability_margin": self.stability_margin, "stability_margin_hz": self.stability_margin_hz,
            "sensitivity_peak_db": self.sensitivity_peak_db,
            "gain_crossings": [{"freq_hz": f, "phase_margin_deg": m}
                               for f, m in zip(self.gain_crossings_hz, self.phase_margins_deg)],
            "phase_crossings": [{"freq_hz": f, "gain_margin_db": m}
                                for f, m in zip(self.phase_crossings_hz, self.gain_margins_db)],
        }


def _at(freq_fn, f_hz: float) -> complex:
    """``L`` at one frequency [Hz], from a response function over arrays (the root finders' probe)."""
    return complex(freq_fn(np.array([f_hz]))[0])


def exact_stability_margin(freq_fn, f_hz: np.ndarray, loop: np.ndarray) -> tuple[float, float]:
    """min |1 + L| [1] and where [Hz], refined on the exact response around every local minimum of
    the grid.

    python-control refines on a spline through the grid, which at the lightly damped flexible
    modes (the ~4.3 kHz arm mode) misses the bottom of the dip by up to 0.015 on a 3000-point grid;
    ``freq_fn`` (``f [Hz] array -> L``) is exact at any frequency, so each grid minimum is polished
    between its two neighbours.
    """
    from scipy.optimize import minimize_scalar
    d = np.abs(1.0 + loop)
    i_min = [i for i in range(1, d.size - 1) if d[i] <= d[i - 1] and d[i] <= d[i + 1]]
    best = (float(d[int(np.argmin(d))]), float(f_hz[int(np.argmin(d))]))
    for i in i_min:
        r = minimize_scalar(lambda x: float(np.abs(1.0 + _at(freq_fn, x))),
                            bounds=(f_hz[i - 1], f_hz[i + 1]), method="bounded", options={"xatol": 1e-6 * f_hz[i]})
        if r.fun < best[0]:
            best = (float(r.fun), float(r.x))
    return best


def sensitivity_ratio(l_fb: np.ndarray, l_dob: np.ndarray) -> np.ndarray:
    """``|S_dob / S_fb| = |1 + L_fb| / |1 + L_dob|``: PES with the observer over PES without, for a
    disturbance entering where the track's motion does (the closed form the report quotes)."""
    return np.abs(1.0 + l_fb) / np.abs(1.0 + l_dob)


def crossings(freq_fn, f_hz: np.ndarray, loop: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The gain crossings (``|L| = 1``) and phase crossings (``angle L = -180 deg``) of a loop [Hz].

    python-control's rules for frequency data (``stability_margins`` of an FRD): a crossing lies
    between two grid points where ``|L| - 1``, or ``angle(-L)`` with ``Re L <= 0``, changes sign,
    and is found there by Brent's method.  Here it is found on the exact response ``freq_fn``
    rather than on python-control's spline through the grid, which is slow (the spline is
    evaluated over the whole grid at every step) and only as exact as the grid.
    """
    from scipy.optimize import brentq

    def gain(x: float) -> float:
        return abs(_at(freq_fn, x)) - 1.0

    def phase(x: float) -> float:
        return float(np.angle(-_at(freq_fn, x)))

    i_gc = np.flatnonzero(np.diff(np.sign(np.abs(loop) - 1.0)))
    i_pc = np.flatnonzero(np.diff(np.sign(np.angle(-loop))))
    i_pc = i_pc[np.real(loop[i_pc]) <= 0]      # angle(-L) also jumps where L crosses the positive real axis
    f_gc = np.array([brentq(gain, f_hz[i], f_hz[i + 1], xtol=1e-12 * f_hz[i]) for i in i_gc])
    f_pc = np.array([brentq(phase, f_hz[i], f_hz[i + 1], xtol=1e-12 * f_hz[i]) for i in i_pc])
    return f_gc, f_pc


def margins(freq_fn, f_lo: float, f_hi: float, n: int = 20000) -> Margins:
    """Every crossing and the margins of a loop ``L(f)``, found as python-control's
    ``stability_margins`` finds them in frequency data (:func:`crossings`), on the exact response.

    Parameters
    ----------
    freq_fn : callable
        ``f [Hz] (array) -> L(j 2 pi f)`` (complex array).
    f_lo, f_hi : float
        The band searched [Hz]; for a sampled loop keep ``f_hi`` just below Nyquist.
    n : int
        Points of the logarithmic grid the response is sampled on; each crossing is refined
        between grid points on the exact response.
    """
    f = np.geomspace(f_lo, f_hi, n)
    resp = freq_fn(f)
    f_gc, f_pc = crossings(freq_fn, f, resp)
    if not len(f_gc):
        raise ValueError(f"the loop gain never crosses 1 between {f_lo:g} and {f_hi:g} Hz")
    at_gc, at_pc = freq_fn(f_gc), freq_fn(f_pc)
    # python-control's definitions: the phase margin in [-180, 180), the gain margin 1 / |L|
    pm = np.remainder(np.angle(at_gc, deg=True), 360.0) - 180.0
    with np.errstate(divide="ignore"):      # |L| = 0 at a phase crossing: an infinite margin
        gm_db = [float(20 * np.log10(g)) for g in 1.0 / np.abs(at_pc)]
    pm = [float(x) for x in pm]
    ipm = int(np.argmin(np.abs(pm)))
    igm = int(np.argmin(np.abs(gm_db))) if gm_db else None
    upper = [g for g in gm_db if g > 0]
    lower = [g for g in gm_db if g < 0]
    smin, f_sm = exact_stability_margin(freq_fn, f, resp)
    return Margins(
        gain_crossings_hz=[float(x) for x in f_gc], phase_margins_deg=pm,
        phase_crossings_hz=[float(x) for x in f_pc], gain_margins_db=gm_db,
        crossover_hz=float(f_gc[ipm]), phase_margin_deg=pm[ipm],
        phase_crossover_hz=float(f_pc[igm]) if igm is not None else float("nan"),
        gain_margin_db=gm_db[igm] if igm is not None else float("inf"),
        upper_gain_margin_db=min(upper) if upper else None, lower_gain_margin_db=max(lower) if lower else None,
        stability_margin=smin, stability_margin_hz=f_sm, sensitivity_peak_db=float(-20 * np.log10(smin)))


# the servo's realization by its parameters: a population's drives share it
SERVO_REALIZATIONS = DesignMemo("servo realization")


class OpenLoop:
    """Open loop of one configured drive (validated ``drive_plant`` and ``servo`` params).

    ``plant``: the :class:`DrivePlant` of ``plant_params`` if one is at hand (discretizing the
    drive is what costs here; loops that differ in their controllers only can share it).
    """

    def __init__(self, plant_params: dict, servo_params: dict, plant: DrivePlant | None = None):
        self.plant_params, self.servo_params = plant_params, servo_params
        self.plant = plant if plant is not None else DrivePlant(plant_params)
        self.servo = LeadLagServo(servo_params)
        self.plant_model = self.plant.loop_model()

    def plant_response(self, f_hz) -> np.ndarray:
        """DAC output [V] to PES [m]."""
        return self.plant_model.freqresp(f_hz)[:, 0, 0]

    def controller_response(self, f_hz) -> np.ndarray:
        """The feedback the plant sees, PES [m] to DAC command [V]: here the servo alone."""
        return self.servo.freqresp(f_hz)

    def response(self, f_hz) -> np.ndarray:
        return -self.controller_response(f_hz) * self.plant_response(f_hz)

    def closed_loop_poles(self) -> np.ndarray:
        """Poles (z-plane) of the loop closed through the servo: plant ``y = P u``, servo ``u = C y``."""
        from scipy import signal
        pm = self.plant_model
        sa, sb, sc, sd = SERVO_REALIZATIONS.get(params_key(self.servo_params), lambda: signal.tf2ss(
            self.servo.input_gain * self.servo.filter.b, self.servo.filter.a))
        A = np.block([[pm.A + pm.B @ (sd * pm.C), pm.B @ sc], [sb @ pm.C, sa]])
        return np.linalg.eigvals(A)

    def margins(self, n: int = 20000) -> Margins:
        """Every crossing between 1 Hz and just below Nyquist, on a grid of ``n`` points."""
        nyq = 0.5 / self.plant.ts
        return margins(self.response, 1.0, 0.999 * nyq, n)

    def report(self) -> dict:
        m = self.margins()
        p, s = self.plant_params, self.servo_params
        return {
            **m.to_dict(), "paper": PAPER,
            "interpretation": {
                "actuator.reading": p["actuator.reading"],
                "actuator.arm_mode_scale": p["actuator.arm_mode_scale"],
                "servo.gain_scale": s["gain_scale"],
                "loop.delay_s": p["loop.delay_s"],
                "loop.delay_includes_hold": p["loop.delay_includes_hold"],
                "dac_update_delay_s": dac_update_delay_s(p),
                "vcm_lpf": {"freq_hz": p["vcm_lpf.freq_hz"], "zeta": p["vcm_lpf.zeta"], "order": p["vcm_lpf.order"]},
                "notches_hz": p["notch.freqs_hz"], "notch_zeta": p["notch.zeta"],
                "loop_gain_n_per_m": abs(s["gain_scale"] * s["k_1"] * s["loopgain"] * s["pes_gain_v_per_m"]
                                         * p["amp.k_2"] * p["amp.k_3"] * p["amp.k_a"] * p["amp.k_f"]),
                "sample_time_s": p["sample_time_s"],
                "model": "exact ZOH discretization of the analog chain at Ts with the fractional DAC delay; "
                         "converters at unit gain",
            },
        }


class ObserverOpenLoop(OpenLoop):
    """The open loop at the plant with the disturbance observer on (the paper's Fig. 5.11).

    With ``u = C y + u_dob`` and ``u_dob = -Q (G_inv y - z^-d u_fb)`` the feedback the plant sees is
    ``u = (C - Q G_inv) / (1 - Q z^-d) y``, so ``L = -P (C - Q G_inv) / (1 - Q z^-d)``; ``G_inv`` is
    the causal inverse ``z^-d G_pn^-1``.  ``1 - Q z^-d`` vanishes at DC: the observer adds an
    integrator, which is why it removes a constant disturbance.
    """

    def __init__(self, plant_params: dict, servo_params: dict, observer_params: dict, plant: DrivePlant | None = None):
        from hdd_controllers.dob import q_filter
        from hdd_controllers.iir import DiscreteFilter
        super().__init__(plant_params, servo_params, plant)
        self.inverse = DiscreteFilter(observer_params["inverse.b"], observer_params["inverse.a"])
        self.q = DiscreteFilter(*q_filter(observer_params["q_cutoff_hz"], observer_params["sample_time_s"]))
        self.d = int(observer_params["delay_samples"])

    def controller_response(self, f_hz) -> np.ndarray:
        """``(C - Q G_inv) / (1 - Q z^-d)``, PES [m] to DAC command [V]."""
        ts = self.plant.ts
        zinv = np.exp(-2j * np.pi * np.asarray(f_hz, dtype=float) * ts)
        q = self.q.freqresp(f_hz, ts)
        return (self.servo.freqresp(f_hz) - q * self.inverse.freqresp(f_hz, ts)) / (1.0 - q * zinv ** self.d)


def open_loop_reports(params: dict) -> dict[str, tuple[object, dict]]:
    """label -> (open loop, margins) for feedback only and with the observer."""
    obs = params["disturbance_observer"]
    out = {}
    for label, ol in (("feedback only", OpenLoop(params["drive_plant"], params["servo"])),
                      (f"with observer, Q {obs['q_cutoff_hz']:g} Hz",
                       ObserverOpenLoop(params["drive_plant"], params["servo"], obs))):
        out[label] = (ol, ol.margins().to_dict())
    return out
