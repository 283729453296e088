"""The accelerometer pair: two tangential sensors on the base.

Each sensor at signed radius r_i from the actuator axis sees the tangential
acceleration ``r_i theta_b''``, with a gain error and white noise, through a
low-pass (-3 dB at 1 kHz) and an ADC.  The difference of the two readings
over their separation is the base angular acceleration the feedforward uses;
a translation of the base would cancel in it.

The sensor low-pass is discretized with a zero-order hold on the sampled base
acceleration, so the reading at sample k depends on the base motion up to
k-1 (no algebraic loop through the reaction-torque path).
"""
from __future__ import annotations

import numpy as np

from hdd_common.jit import njit, precompile

from .electronics import Converter, convert_v, lowpass
from .lti import zoh_integrals
from .noise import NoiseStream


@njit
def accel_read(pair: tuple):
    """``(a_a, a_b, theta_ddot)``: the digitized readings of the low-pass states as they are
    (``pair`` is :attr:`AccelerometerPair.kernel`)."""
    _, _, c, x, _, _, sens, adc, r_a, r_b = pair
    f_a = f_b = 0.0
    for j in range(c.size):
        f_a += x[0, j] * c[j]
        f_b += x[1, j] * c[j]
    a_a = convert_v(f_a * sens, adc[0], adc[1], adc[2], adc[3]) / sens
    a_b = convert_v(f_b * sens, adc[0], adc[1], adc[2], adc[3]) / sens
    return a_a, a_b, (a_a - a_b) / (r_a - r_b)


@njit
def accel_take(pair: tuple, base_accel: float, noise_a: float, noise_b: float) -> None:
    """Take in the base acceleration of this sample [rad/s^2] with the sensors' noise [m/s^2]:
    each low-pass state advances with ``x <- phi x + gam (gain base_accel + noise)``."""
    phi, gam, c, x, x_next, gain, _, _, _, _ = pair
    n = c.size
    sensed_a = gain[0] * base_accel + noise_a
    sensed_b = gain[1] * base_accel + noise_b
    for i in range(n):
        acc_a = acc_b = 0.0
        for j in range(n):
            acc_a += x[0, j] * phi[i, j]
            acc_b += x[1, j] * phi[i, j]
        x_next[0, i] = acc_a + sensed_a * gam[i]
        x_next[1, i] = acc_b + sensed_b * gam[i]
    for i in range(n):
        x[0, i] = x_next[0, i]
        x[1, i] = x_next[1, i]


@njit
def accel_step(pair: tuple, base_accel: float, noise_a: float, noise_b: float):
    """The readings of this sample (:func:`accel_read`), then take in its base acceleration
    (:func:`accel_take`): a reading depends on the base motion up to the previous sample."""
    readings = accel_read(pair)
    accel_take(pair, base_accel, noise_a, noise_b)
    return readings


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
        self._phi, self._gam, self._c = np.ascontiguousarray(phi), np.ascontiguousarray(gam[:, 0]), np.ascontiguousarray(lpf.C[0])
        self.sens = params["sensitivity_v_per_mps2"]
        self.adc = Converter(params["adc.bits"], params["adc.span_v"], params["adc.quantize"])
        self._step, self._take, self._read = accel_step, accel_take, accel_read     # precompile specializes them
        self.reset()

    def reset(self) -> None:
        n = self._phi.shape[0]
        self._x = np.zeros((2, n))
        self._x_next = np.zeros((2, n))
        self._kernel = (self._phi, self._gam, self._c, self._x, self._x_next, self.gain, float(self.sens),
                        self.adc.kernel, float(self.r[0]), float(self.r[1]))
        self._noise = NoiseStream(np.random.default_rng(self.p["seed"]), self.noise_sigma,
                                  width=2)

    def noise(self, n: int) -> np.ndarray:
        """The sensors' next ``n`` noise samples, shape ``(n, 2)`` [m/s^2]."""
        return self._noise.take(n)

    @property
    def kernel(self) -> tuple:
        """What :func:`accel_step` takes: the low-pass, its state, gains, the ADC, the radii."""
        return self._kernel

    def step(self, base_accel: float) -> tuple[float, float, float]:
        """Readings at this sample, then take in ``base_accel`` [rad/s^2] of this sample.

        Returns
        -------
        a_a, a_b : float
            Digitized tangential accelerations of sensors A and B [m/s^2].
        theta_ddot : float
            Combined base angular acceleration [rad/s^2].
        """
        noise = self._noise.next()
        return self._step(self._kernel, float(base_accel), noise[0], noise[1])

    def precompile(self) -> None:
        self._step = precompile(accel_step, self.kernel, 0.0, 0.0, 0.0)
        self._take = precompile(accel_take, self.kernel, 0.0, 0.0, 0.0)
        self._read = precompile(accel_read, self.kernel)

    def read(self) -> tuple[float, float, float]:
        """The readings the next :meth:`step` returns, without taking a sample in."""
        return self._read(self._kernel)

    def take(self, base_accel: float) -> None:
        """The second half of :meth:`step`: take in ``base_accel`` [rad/s^2] of this sample."""
        noise = self._noise.next()
        self._take(self._kernel, float(base_accel), noise[0], noise[1])
