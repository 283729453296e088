"""The feedback servo: lead-lag G_c of eq. (2.19), bilinear at Ts (eq. 2.20).

::

    G_c(s) = (s + 2 pi 64)(s + 2 pi 67) / ((s + 2 pi 6.1)(s + 2 pi 3280))

The digital chain of Fig. 2.9 around it: the PES reading [m] becomes the ADC
voltage (K_pes), is scaled by K_1 and LOOPGAIN (whose sign makes the feedback
negative) and filtered by G_c; the result is the DAC command in volts.
``gain_scale`` multiplies the whole chain (2 for the rigid-once reading).
"""
from __future__ import annotations

import numpy as np

from hdd_common.jit import njit, precompile
from hdd_plant.lti import bilinear_first_order

from .iir import DiscreteFilter, tdf2_step


@njit
def servo_step(servo: tuple, pes_m: float) -> float:
    """PES reading [m] to DAC command [V]: the input gain, then G_c (``servo`` is
    :attr:`LeadLagServo.kernel`)."""
    b, a, z, input_gain = servo
    return tdf2_step(b, a, z, input_gain * pes_m)


def lead_lag_tustin(zeros_hz, poles_hz, ts: float) -> tuple[np.ndarray, np.ndarray]:
    """Coefficients (b, a) in z^-1 of prod(s + 2 pi z_i) / prod(s + 2 pi p_i), Tustin at ``ts``.

    Each first-order factor maps in closed form (:func:`bilinear_first_order`);
    with as many zeros as poles the ``(1 + z^-1)`` factors cancel.
    """
    if len(zeros_hz) != len(poles_hz):
        raise ValueError("lead-lag needs as many zeros as poles")
    b = np.array([1.0])
    a = np.array([1.0])
    for zf in zeros_hz:
        b = np.convolve(b, bilinear_first_order(2 * np.pi * zf, ts))
    for pf in poles_hz:
        a = np.convolve(a, bilinear_first_order(2 * np.pi * pf, ts))
    return b / a[0], a / a[0]


def lead_lag_continuous(zeros_hz, poles_hz, f_hz) -> np.ndarray:
    """G_c(j 2 pi f) of the continuous design."""
    s = 2j * np.pi * np.asarray(f_hz, dtype=float)
    out = np.ones_like(s)
    for zf in zeros_hz:
        out = out * (s + 2 * np.pi * zf)
    for pf in poles_hz:
        out = out / (s + 2 * np.pi * pf)
    return out


class LeadLagServo:
    """Feedback servo core: ``step(pes_m) -> u_V``."""

    def __init__(self, params: dict):
        self.p = params
        self.ts = params["sample_time_s"]
        b, a = lead_lag_tustin(params["lead_lag.zeros_hz"], params["lead_lag.poles_hz"], self.ts)
        self.filter = DiscreteFilter(b, a)
        self.input_gain = (params["gain_scale"] * params["k_1"] * params["loopgain"] * params["pes_gain_v_per_m"])
        self._step = servo_step       # precompile specializes it

    def reset(self) -> None:
        self.filter.reset()

    @property
    def kernel(self) -> tuple:
        """What :func:`servo_step` takes."""
        return (*self.filter.kernel, float(self.input_gain))

    def precompile(self) -> None:
        self._step = precompile(servo_step, self.kernel, 0.0)

    def step(self, pes_m: float) -> float:
        """PES reading [m] of sample k to DAC command [V] of sample k."""
        return self._step(self.kernel, float(pes_m))

    def freqresp(self, f_hz) -> np.ndarray:
        """Response from PES [m] to command [V] (negative: the feedback sign)."""
        return self.input_gain * self.filter.freqresp(f_hz, self.ts)
