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
from scipy.optimize import brentq

from hdd_controllers.lead_lag import LeadLagServo
from hdd_plant.drive import DrivePlant, dac_update_delay_s

PAPER = {"crossover_hz": 635.0, "gain_margin_db": 5.0, "phase_margin_deg": 25.0}


@dataclass
class Margins:
    crossover_hz: float
    phase_margin_deg: float
    gain_margin_db: float
    phase_crossover_hz: float
    lower_gain_margin_db: float | None
    all_crossovers_hz: list[float]


def margins(freq_fn, f_lo: float, f_hi: float, n: int = 4000) -> Margins:
    """Gain and phase margins of a loop ``L(f)`` given as a function.

    The crossover is the highest frequency where |L| falls through 1; the gain
    margin is ``-20 log10 |L|`` at the first phase crossing of -180 deg above it
    (the 'upper' margin), the lower gain margin is the one at the highest
    phase crossing below it (a conditionally stable loop).
    """
    f = np.geomspace(f_lo, f_hi, n)
    resp = freq_fn(f)
    mag = np.abs(resp)
    phase = np.unwrap(np.angle(resp))
    idx = np.where((mag[:-1] >= 1.0) & (mag[1:] < 1.0))[0]
    if idx.size == 0:
        raise ValueError("the loop gain never crosses 1 in the analysed band")

    def refine(g, i):
        return brentq(lambda x: g(x), f[i], f[i + 1], xtol=1e-9)

    logmag = lambda x: np.log(np.abs(freq_fn(np.array([x]))[0]))  # noqa: E731
    crossings = [refine(logmag, i) for i in idx]
    fc = crossings[-1]
    ic = idx[-1]
    ph_c = phase[ic] + np.angle(freq_fn(np.array([fc]))[0] / resp[ic])
    pm = float((np.degrees(ph_c) + 180.0) % 360.0)
    pm = pm - 360.0 if pm > 180.0 else pm
    # phase crossings of -180 (mod 360)
    turns = np.floor((phase + np.pi) / (2 * np.pi))
    pidx = np.where(np.diff(turns) != 0)[0]
    upper = [i for i in pidx if f[i] > fc]
    lower = [i for i in pidx if f[i] < fc]

    def im_zero(i):
        k = turns[i + 1] if turns[i + 1] > turns[i] else turns[i]
        ref = (2 * k - 1) * np.pi
        g = lambda x: phase[i] + np.angle(freq_fn(np.array([x]))[0] / resp[i]) - ref  # noqa: E731
        try:
            return refine(g, i)
        except ValueError:
            return float(f[i])

    if upper:
        fp = im_zero(upper[0])
        gm = float(-20 * np.log10(np.abs(freq_fn(np.array([fp]))[0])))
    else:
        fp, gm = float("nan"), float("inf")
    lgm = None
    if lower:
        fl = im_zero(lower[-1])
        lgm = float(-20 * np.log10(np.abs(freq_fn(np.array([fl]))[0])))
    return Margins(float(fc), pm, gm, float(fp), lgm, [float(c) for c in crossings])


class OpenLoop:
    """Open loop of one configured drive (validated ``drive_plant`` and ``servo`` params)."""

    def __init__(self, plant_params: dict, servo_params: dict):
        self.plant_params, self.servo_params = plant_params, servo_params
        self.plant = DrivePlant(plant_params)
        self.servo = LeadLagServo(servo_params)
        self.plant_model = self.plant.loop_model()

    def plant_response(self, f_hz) -> np.ndarray:
        """DAC output [V] to PES [m]."""
        return self.plant_model.freqresp(f_hz)[:, 0, 0]

    def response(self, f_hz) -> np.ndarray:
        return -self.servo.freqresp(f_hz) * self.plant_response(f_hz)

    def closed_loop_poles(self) -> np.ndarray:
        """Poles (z-plane) of the loop closed through the servo: plant ``y = P u``, servo ``u = C y``."""
        from scipy import signal
        pm = self.plant_model
        sa, sb, sc, sd = signal.tf2ss(self.servo.input_gain * self.servo.filter.b, self.servo.filter.a)
        A = np.block([[pm.A + pm.B @ (sd * pm.C), pm.B @ sc], [sb @ pm.C, sa]])
        return np.linalg.eigvals(A)

    def margins(self) -> Margins:
        nyq = 0.5 / self.plant.ts
        return margins(self.response, 1.0, 0.999 * nyq)

    def report(self) -> dict:
        m = self.margins()
        p, s = self.plant_params, self.servo_params
        return {
            "crossover_hz": m.crossover_hz, "gain_margin_db": m.gain_margin_db,
            "phase_margin_deg": m.phase_margin_deg, "phase_crossover_hz": m.phase_crossover_hz,
            "lower_gain_margin_db": m.lower_gain_margin_db, "paper": PAPER,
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

    def __init__(self, plant_params: dict, servo_params: dict, observer_params: dict):
        from hdd_controllers.dob import q_filter
        from hdd_controllers.iir import DiscreteFilter
        super().__init__(plant_params, servo_params)
        self.inverse = DiscreteFilter(observer_params["inverse.b"], observer_params["inverse.a"])
        self.q = DiscreteFilter(*q_filter(observer_params["q_cutoff_hz"], observer_params["sample_time_s"]))
        self.d = int(observer_params["delay_samples"])

    def response(self, f_hz) -> np.ndarray:
        ts = self.plant.ts
        zinv = np.exp(-2j * np.pi * np.asarray(f_hz, dtype=float) * ts)
        q = self.q.freqresp(f_hz, ts)
        c_eq = (self.servo.freqresp(f_hz) - q * self.inverse.freqresp(f_hz, ts)) / (1.0 - q * zinv ** self.d)
        return -c_eq * self.plant_response(f_hz)
