"""The accelerometer pair: two tangential sensors on the base.

Each sensor at signed radius r_i from the actuator axis sees the tangential
acceleration ``r_i theta_b''``, with a gain error and white noise, through a
low-pass (-3 dB at 1 kHz) and an ADC.  The difference of the two readings
over their separation is the base angular acceleration the feedforward uses
(MODEL.md section 4); a translation of the base would cancel in it.

The sensor low-pass is discretized with a zero-order hold on the sampled base
acceleration, so the reading at sample k depends on the base motion up to
k-1 (no algebraic loop through the reaction-torque path).
"""
from __future__ import annotations

import numpy as np

from .electronics import Converter, lowpass
from .lti import zoh_integrals

NOISE_BLOCK = 4096


class AccelerometerPair:
    """Discrete accelerometer pair; ``step(base_accel) -> (a_a, a_b, theta_ddot)``."""

    def __init__(self, params: dict):
        self.p = params
        ts = params["sample_time_s"]
        self.r = np.array([params["radius_a_m"], params["radius_b_m"]])
        if self.r[0] == self.r[1]:
            raise ValueError("accel_pair: radius_a_m and radius_b_m must differ (their separation divides)")
        self.gain = self.r * (1.0 + np.array([params["gain_error_a"], params["gain_error_b"]]))
        self.noise_sigma = params["noise_density"] * np.sqrt(0.5 / ts)  # white over the Nyquist band
        lpf = lowpass(params["lpf.freq_hz"], params["lpf.zeta"], params["lpf.order"])
        phi, gam = zoh_integrals(lpf.A, lpf.B, ts)
        self._phi, self._gam, self._c = phi, gam[:, 0], lpf.C[0]
        self.sens = params["sensitivity_v_per_mps2"]
        self.adc = Converter(params["adc.bits"], params["adc.span_v"], params["adc.quantize"])
        self.reset()

    def reset(self, seed: int | None = None) -> None:
        n = self._phi.shape[0]
        self._x = np.zeros((2, n))
        self._rng = np.random.default_rng(self.p["seed"] if seed is None else seed)
        self._noise = np.zeros((0, 2))
        self._noise_i = 0

    def _next_noise(self) -> np.ndarray:
        if self._noise_i >= self._noise.shape[0]:
            self._noise = self._rng.standard_normal((NOISE_BLOCK, 2)) * self.noise_sigma
            self._noise_i = 0
        v = self._noise[self._noise_i]
        self._noise_i += 1
        return v

    def step(self, base_accel: float) -> tuple[float, float, float]:
        """Readings at this sample, then take in ``base_accel`` [rad/s^2] of this sample.

        Returns
        -------
        a_a, a_b : float
            Digitized tangential accelerations of sensors A and B [m/s^2].
        theta_ddot : float
            Combined base angular acceleration [rad/s^2].
        """
        filt = self._x @ self._c
        a_a = self.adc.convert(filt[0] * self.sens) / self.sens
        a_b = self.adc.convert(filt[1] * self.sens) / self.sens
        sensed = self.gain * base_accel + self._next_noise()
        self._x = self._x @ self._phi.T + np.outer(sensed, self._gam)
        return a_a, a_b, (a_a - a_b) / (self.r[0] - self.r[1])
