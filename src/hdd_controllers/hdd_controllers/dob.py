"""PES-only disturbance observer with a ZPET-like inverse of the nominal plant.

::

    G_pn(z^-1)    = z^-rho B(z^-1) / A(z^-1),   B = B^- B^+   (uncancellable, cancellable)
    G_pn^-1      ~= z^(rho+sigma) A(z^-1) B^-(z) / (B^+(z^-1) B^-(1)^2)              (5.15)
    d_hat(k)      = Q(z^-1) [ z^-d G_pn^-1 pes(k) - u(k-d) ],   d = rho + sigma
    command(k)    = -d_hat(k)

``u`` is the feedback command: the servo's plus the observer's own.  A feedforward command is
left out on purpose: it then counts as part of the disturbance, so the observer works on what
the feedforward leaves, and the two combine as ``(1 - Q z^-d) (d + u_ff)``.  (Subtracting the
feedforward too would make the observer cancel the disturbance a second time.)  The PES is the
servo ADC's reading [m].  ``z^-d G_pn^-1`` is causal: the advance ``z^(rho+sigma)``
is spent on the delay ``z^-d``.  ``B^-(z) / B^-(1)^2`` leaves the inverse with zero phase and
unit gain at DC, so a constant input disturbance is estimated exactly in steady state.

The nominal plant is the double integrator of the actuator's rigid body (plus the bearing
mode when the drive's reading has one), the VCM low-pass, the amplifier gains and the
observer's extra delay, discretized with a zero-order hold: no notches and no flexible modes.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from scipy import signal

from hdd_common.jit import njit, precompile
from hdd_common.memo import DesignMemo, subset_key
from hdd_plant.actuator import bearing_tf, quadratic_mode, rigid_body
from hdd_plant.drive import actuator_params
from hdd_plant.electronics import lowpass
from hdd_plant.lti import StateSpace, gain, parallel, series, ss2tf_siso, zoh_with_delay

from .iir import DiscreteFilter, tdf2_step

# relative size below which a leading numerator coefficient counts as zero (the delay's)
_LEADING_ZERO = 1e-9


def nominal_continuous(drive: dict) -> StateSpace:
    """G_pn(s) without its delay: DAC volts [V] to head position [m].

    ``K_2 K_3``, the VCM low-pass, ``K_a K_F`` and the actuator's rigid body (the bearing mode
    too in the literal reading) -- the paper's "double integrator with the bearing mode".
    """
    act = actuator_params(drive)
    body = rigid_body(act)
    if act.reading == "literal":
        body = parallel(quadratic_mode(*bearing_tf(act)), body)
    return series(nominal_electronics(drive), body)


# the electronics of the nominal plant by their values: a population's drives share them
NOMINAL_ELECTRONICS = DesignMemo("observer's nominal electronics")
NOMINAL_ELECTRONICS_KEYS = ("amp.", "vcm_lpf.")


def nominal_electronics(drive: dict) -> StateSpace:
    """``K_2 K_3``, the VCM low-pass and ``K_a K_F`` in series: DAC volts [V] to force [N] without
    the notches (made once per process for the same :data:`NOMINAL_ELECTRONICS_KEYS` values)."""
    return NOMINAL_ELECTRONICS.get(subset_key(drive, NOMINAL_ELECTRONICS_KEYS), lambda: series(
        gain(drive["amp.k_2"] * drive["amp.k_3"]),
        lowpass(drive["vcm_lpf.freq_hz"], drive["vcm_lpf.zeta"], drive["vcm_lpf.order"]),
        gain(drive["amp.k_a"] * drive["amp.k_f"])))


def discretize_with_delay(sys: StateSpace, ts: float, delay_s: float) -> tuple[np.ndarray, np.ndarray]:
    """ZOH image of ``sys(s) e^(-delay s)`` as ``(num, den)`` in powers of z^-1.

    The delay's whole samples become leading zeros of ``num``; its fraction enters through
    the modified z-transform, exactly as the drive plant itself is discretized.
    """
    whole = int(math.floor(delay_s / ts + 1e-9))
    frac = delay_s - whole * ts
    if frac < 1e-12 * ts:
        frac = 0.0
    phi, g0, g1 = zoh_with_delay(sys.A, sys.B, ts, frac)
    n = sys.n_states
    # x[k+1] = phi x + g0 u[k] + g1 u[k-1]: one extra state holds u[k-1]
    A = np.zeros((n + 1, n + 1))
    A[:n, :n] = phi
    A[:n, n:] = g1
    B = np.vstack([g0, [[1.0]]])
    C = np.hstack([sys.C, np.zeros((1, 1))])
    num, den = ss2tf_siso(A, B, C, sys.D)
    num, den = np.atleast_1d(num[0]), np.atleast_1d(den)
    # coefficients of z^(n+1) ... z^0 are those of z^0 ... z^-(n+1) after dividing by z^(n+1)
    num = np.concatenate([np.zeros(whole), num])
    den = np.concatenate([den, np.zeros(whole)])
    num[np.abs(num) < _LEADING_ZERO * np.max(np.abs(num))] = 0.0
    # poles at z = 0 (the extra state, the padding) are trailing zeros in z^-1: drop them
    den = den[: np.flatnonzero(np.abs(den) > _LEADING_ZERO * np.max(np.abs(den)))[-1] + 1]
    return num, den / den[0]


def _poly_from_roots(roots) -> np.ndarray:
    """Real polynomial in z^-1, ``prod (1 - r z^-1)``, coefficients ascending in z^-1."""
    return np.real(np.poly(np.asarray(roots, dtype=complex))) if len(roots) else np.ones(1)


@dataclass
class ObserverDesign:
    """A designed observer: the causal inverse ``z^-d G_pn^-1`` and the facts behind it."""

    num: np.ndarray          # G_pn numerator in z^-1 (leading zeros = the delay)
    den: np.ndarray          # G_pn denominator in z^-1
    rho: int                 # plant delay [samples]: leading zeros of num
    zeros: np.ndarray        # zeros of B (z-plane)
    cancellable: np.ndarray  # zeros in B^+
    uncancellable: np.ndarray  # zeros in B^-
    inv_b: np.ndarray        # numerator of z^-d G_pn^-1 in z^-1
    inv_a: np.ndarray        # denominator of z^-d G_pn^-1 in z^-1
    ts: float

    @property
    def sigma(self) -> int:
        return int(len(self.uncancellable))

    @property
    def d(self) -> int:
        return self.rho + self.sigma

    def nominal_response(self, f_hz) -> np.ndarray:
        """G_pn(e^(j w Ts)) [m/V]."""
        return _response(self.num, self.den, f_hz, self.ts)

    def inverse_response(self, f_hz) -> np.ndarray:
        """The realized inverse with its delay removed, ``z^d (z^-d G_pn^-1)``: compare with 1/G_pn."""
        zinv = np.exp(-2j * np.pi * np.asarray(f_hz, dtype=float) * self.ts)
        return _response(self.inv_b, self.inv_a, f_hz, self.ts) / zinv ** self.d

    def to_params(self, extra_samples: int = 0) -> dict:
        """The observer's parameters; ``extra_samples`` delays the inverse and the ``u`` alignment
        alike (d = rho + sigma + extra), a what-if of a longer alignment than the design needs."""
        inv_b = np.concatenate([np.zeros(int(extra_samples)), self.inv_b])
        return {"inverse.b": [float(x) for x in inv_b], "inverse.a": [float(x) for x in self.inv_a],
                "delay_samples": self.d + int(extra_samples), "rho": self.rho, "sigma": self.sigma}

    def summary(self) -> dict:
        fmt = lambda zs: [[float(z.real), float(z.imag)] for z in zs]
        return {"rho": self.rho, "sigma": self.sigma, "d": self.d, "zeros": fmt(self.zeros),
                "cancellable": fmt(self.cancellable), "uncancellable": fmt(self.uncancellable)}


def _response(b, a, f_hz, ts) -> np.ndarray:
    zinv = np.exp(-2j * np.pi * np.asarray(f_hz, dtype=float) * ts)
    return np.polyval(np.asarray(b)[::-1], zinv) / np.polyval(np.asarray(a)[::-1], zinv)


def zpet_inverse(num, den, ts: float, cancel_radius: float) -> ObserverDesign:
    """Split the zeros of ``num`` and build the causal ZPET-like inverse of eq. (5.15).

    A zero is cancellable when it lies inside the unit circle and, if it is on the left half
    of the z-plane (``Re z < 0``, the sampling zeros that ring at Nyquist), inside
    ``cancel_radius``.  Slow, lightly damped zeros near z = 1 (the literal reading's 34 Hz
    antiresonance) are cancelled: left in B^-, the ``B^-(z) B^-(z^-1) / B^-(1)^2`` factor
    would amplify the band above them by orders of magnitude.
    """
    num, den = np.asarray(num, dtype=float), np.asarray(den, dtype=float)
    nz = np.flatnonzero(num)
    if nz.size == 0:
        raise ValueError("disturbance_observer: the nominal plant has no gain")
    rho = int(nz[0])
    b = num[rho:]
    b = b[: np.flatnonzero(b)[-1] + 1]
    zeros = np.roots(b) if b.size > 1 else np.zeros(0, dtype=complex)
    r = np.abs(zeros)
    ok = (r < 1.0 - 1e-9) & ((zeros.real >= 0) | (r < cancel_radius))
    plus, minus = zeros[ok], zeros[~ok]
    b_plus = b[0] * _poly_from_roots(plus)          # B^+(z^-1), the gain included
    b_minus = _poly_from_roots(minus)               # B^-(z^-1) = prod (1 - z_j z^-1)
    # z^-sigma B^-(z) = prod (z^-1 - z_j): the reversed polynomial
    b_minus_rev = b_minus[::-1]
    g1 = float(np.sum(b_minus))                     # B^-(1)
    inv_b = np.convolve(den, b_minus_rev) / g1 ** 2
    inv_a = b_plus
    scale = inv_a[0]
    return ObserverDesign(num, den, rho, zeros, plus, minus, inv_b / scale, inv_a / scale, ts)


def design_observer(drive: dict, ts: float, extra_delay_s: float, delay_includes_hold: bool,
                    cancel_radius: float) -> ObserverDesign:
    """Nominal plant of ``drive`` with the observer's delay, discretized at ``ts``, and its inverse.

    ``delay_includes_hold``: the extra delay is the whole effective delay, the hold's ``Ts/2``
    inside it (rho = 3 for 150 us at 50 us), or a pure delay with the hold on top (rho = 4).
    """
    delay = extra_delay_s - (0.5 * ts if delay_includes_hold else 0.0)
    if delay < 0:
        raise ValueError(f"disturbance_observer: extra_delay_s = {extra_delay_s} s is shorter than the hold's "
                         f"Ts/2; set delay_includes_hold false or raise it")
    num, den = discretize_with_delay(nominal_continuous(drive), ts, delay)
    return zpet_inverse(num, den, ts, cancel_radius)


def q_filter(cutoff_hz: float, ts: float) -> tuple[np.ndarray, np.ndarray]:
    """2nd-order Butterworth low-pass Q (bilinear, cut-off pre-warped), unit DC gain."""
    nyq = 0.5 / ts
    if not 0 < cutoff_hz < nyq:
        raise ValueError(f"disturbance_observer: q_cutoff_hz = {cutoff_hz} Hz must lie below Nyquist ({nyq:.0f} Hz)")
    b, a = _butter_q(float(cutoff_hz), float(ts))
    return b.copy(), a.copy()


@functools.lru_cache(maxsize=64)
def _butter_q(cutoff_hz: float, ts: float) -> tuple[np.ndarray, np.ndarray]:
    # designed once per process and cut-off: a population's every observer run asks for it three
    # times (its design, its core checked, its core), each costing scipy more than a short run's loop
    return signal.butter(2, cutoff_hz, fs=1.0 / ts)


@njit
def dob_step(obs: tuple, pes_m: float, u_servo_prev_v: float) -> float:
    """The observer's command of this sample [V]: ``-Q (z^-d G_pn^-1 pes - u(k-d))``.

    ``obs`` is :attr:`DisturbanceObserver.kernel`; ``u_hist`` holds u(k-1) ... u(k-d) after the
    shift, ``command`` (one element) the observer's previous command.
    """
    inv_b, inv_a, inv_z, q_b, q_a, q_z, u_hist, command = obs
    d = u_hist.size
    for i in range(d - 1, 0, -1):
        u_hist[i] = u_hist[i - 1]
    u_hist[0] = u_servo_prev_v + command[0]
    command[0] = -tdf2_step(q_b, q_a, q_z, tdf2_step(inv_b, inv_a, inv_z, pes_m) - u_hist[d - 1])
    return command[0]


class DisturbanceObserver:
    """Observer core: ``step(pes_m, u_servo_prev_v) -> command V`` once per sample.

    ``u_servo_prev_v`` is the servo's command of the previous sample; the observer adds its own
    previous command to make u(k-1).
    """

    def __init__(self, params: dict):
        b, a, d = params["inverse.b"], params["inverse.a"], int(params["delay_samples"])
        if not b or not a or d < 1:
            raise ValueError("disturbance_observer: inverse.b, inverse.a and delay_samples are unset; "
                             "the bench designs them from the drive")
        self.inverse = DiscreteFilter(b, a)
        if np.any(np.abs(np.roots(self.inverse.a)) >= 1.0):
            raise ValueError("disturbance_observer: the inverse has poles on or outside the unit circle; "
                             "lower cancel_radius")
        self.q = DiscreteFilter(*q_filter(params["q_cutoff_hz"], params["sample_time_s"]))
        self.d = d
        self._step = dob_step         # precompile specializes it
        self.reset()

    def reset(self) -> None:
        self.inverse.reset()
        self.q.reset()
        self.u_hist = np.zeros(self.d)     # u(k-1) ... u(k-d) once a step has shifted it
        self._command = np.zeros(1)

    @property
    def command(self) -> float:
        return float(self._command[0])

    @property
    def kernel(self) -> tuple:
        """What :func:`dob_step` takes: the inverse and Q with their states, the command history."""
        return (*self.inverse.kernel, *self.q.kernel, self.u_hist, self._command)

    def precompile(self) -> None:
        self._step = precompile(dob_step, self.kernel, 0.0, 0.0)

    def step(self, pes_m: float, u_servo_prev_v: float) -> float:
        return self._step(self.kernel, float(pes_m), float(u_servo_prev_v))
