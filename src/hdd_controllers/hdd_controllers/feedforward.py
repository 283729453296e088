"""Fixed IIR acceleration feedforward: a 3rd-order fit to G_ref (eq. 3.1), bilinear at Ts.

::

    G_ref(s) = G_bt(s) / (K_a K_F G_Fh(s)),   G_bt = l_h / s^2

G_bt maps base angular acceleration to track motion (x_t = l_h theta_b); the feedforward
must make the head follow it, so its command [V at the DAC] per measured base acceleration
[rad/s^2] is G_bt / (K_2 K_3 K_a K_F G_Fh) in the bench's units (K_2 K_3 sit between the
DAC and the amplifier; the paper's eq. 3.1 counts from the amplifier input).  The VCM
low-pass, the notches, the sensors and the loop delay are left out of the target, as in the
paper.  The fit is designed in continuous time (a stable 3rd-order denominator searched by
nonlinear least squares, the numerator by linear least squares) and discretized with the
bilinear transform.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal

from hdd_common.jit import precompile
from hdd_plant.actuator import actuator_tf_eval
from hdd_plant.drive import actuator_params

from .iir import DiscreteFilter, tdf2_step


def g_ref(drive: dict, f_hz) -> np.ndarray:
    """G_ref(j 2 pi f) [V/(rad/s^2)] of a validated ``drive_plant`` parameter dict."""
    s = 2j * np.pi * np.asarray(f_hz, dtype=float)
    k = drive["amp.k_2"] * drive["amp.k_3"] * drive["amp.k_a"] * drive["amp.k_f"]
    return drive["actuator.l_h"] / s ** 2 / (k * actuator_tf_eval(actuator_params(drive), s))


def fit_third_order(f_hz: np.ndarray, h: np.ndarray, f_max_pole: float = 5000.0) -> tuple[np.ndarray, np.ndarray]:
    """Stable 3rd-order ``B(s)/A(s)`` (descending powers) minimising the relative error
    ``sum |B/(A h) - 1|^2`` at ``f_hz``.

    A = (s + p)(s^2 + 2 zeta w s + w^2) with p, zeta, w > 0 (log-parameterized, so every
    candidate is stable); for each A the numerator follows by linear least squares
    (variable projection).  Several starts across the band; the best fit wins.  Poles are
    kept between 0.1 Hz and ``f_max_pole``: a faster one would land near z = -1 after the
    bilinear transform and ring at Nyquist.
    """
    from scipy.optimize import least_squares
    w0 = 2 * np.pi * np.sqrt(f_hz.min() * f_hz.max())
    s = 2j * np.pi * f_hz / w0          # scaled for conditioning

    def den_of(theta):
        p, w, z = np.exp(theta)
        return np.polymul([1.0, p], [1.0, 2 * z * w, w * w])

    def num_and_residual(theta):
        basis = np.column_stack([s ** k for k in (3, 2, 1, 0)]) / (np.polyval(den_of(theta), s) * h)[:, None]
        A = np.vstack([basis.real, basis.imag])
        rhs = np.concatenate([np.ones(s.size), np.zeros(s.size)])
        c, *_ = np.linalg.lstsq(A, rhs, rcond=None)
        return c, A @ c - rhs

    lo = np.log([2 * np.pi * 0.1 / w0, 2 * np.pi * 0.1 / w0, 1e-3])
    hi = np.log([2 * np.pi * f_max_pole / w0, 2 * np.pi * f_max_pole / w0, 10.0])
    best = None
    for p0 in (0.05, 0.5, 5.0):
        for w_0 in (0.05, 0.5, 5.0):
            for z0 in (0.05, 0.7):
                x0 = np.clip(np.log([p0, w_0, z0]), lo + 1e-9, hi - 1e-9)
                r = least_squares(lambda th: num_and_residual(th)[1], x0, bounds=(lo, hi))
                if best is None or r.cost < best.cost:
                    best = r
    num, _ = num_and_residual(best.x)
    den = den_of(best.x)
    # undo the scaling of s
    num = num * w0 ** -np.arange(3, -1, -1)
    den = den * w0 ** -np.arange(3, -1, -1)
    return num / den[0], den / den[0]


@dataclass(frozen=True)
class IirDesign:
    """A fitted feedforward: continuous (num, den) and discrete (b, a) in z^-1."""

    num: np.ndarray
    den: np.ndarray
    b: np.ndarray
    a: np.ndarray
    f_lo: float
    f_hi: float
    max_mag_err_db: float
    max_phase_err_deg: float
    rms_mag_err_db: float

    def to_params(self) -> dict:
        return {"b": [float(x) for x in self.b], "a": [float(x) for x in self.a]}


def design_iir(drive: dict, ts: float, f_lo: float = 20.0, f_hi: float = 1000.0, points: int = 200) -> IirDesign:
    """Fit G_ref of ``drive`` over ``f_lo``-``f_hi`` Hz with a 3rd-order IIR, bilinear at ``ts``."""
    f = np.geomspace(f_lo, f_hi, points)
    h = g_ref(drive, f)
    num, den = fit_third_order(f, h)
    b, a = signal.bilinear(num, den, fs=1.0 / ts)
    fit = np.polyval(num, 2j * np.pi * f) / np.polyval(den, 2j * np.pi * f)
    err = fit / h
    mag = 20 * np.log10(np.abs(err))
    return IirDesign(num, den, b / a[0], a / a[0], f_lo, f_hi, float(np.max(np.abs(mag))),
                     float(np.max(np.abs(np.degrees(np.angle(err))))), float(np.sqrt(np.mean(mag ** 2))))


class IirFeedforward:
    """Feedforward core: ``step(base_accel_meas rad/s^2) -> command V``."""

    def __init__(self, params: dict):
        if len(params["b"]) < 1 or len(params["a"]) < 1:
            raise ValueError("iir_ff: coefficients b and a are empty; the bench designs them from the drive")
        self.filter = DiscreteFilter(params["b"], params["a"])
        if np.any(np.abs(np.roots(self.filter.a)) >= 1.0):
            raise ValueError("iir_ff: the filter's poles are not inside the unit circle")

    def reset(self) -> None:
        self.filter.reset()

    @property
    def kernel(self) -> tuple:
        """``(b, a, state)`` of the filter (what :func:`hdd_controllers.iir.tdf2_step` takes before x)."""
        return self.filter.kernel

    def precompile(self) -> None:
        precompile(tdf2_step, *self.filter.kernel, 0.0)

    def step(self, base_accel: float) -> float:
        return self.filter.step(base_accel)
