"""The best a fixed FIR feedforward can do: the Wiener optimum of the filtered-x problem.

At the FIR's update instants ``n`` (every ``every`` base samples) the filtered-x LMS of
:mod:`hdd_controllers.fxlms` sees

::

    pes(n) = pes_fb(n) + sum_j h_j y(n - j),     y(n) = w^T X(n),   X(n) = [x(n) ... x(n - L)]
           = pes_fb(n) + w^T Xf(n),              Xf(n)_i = (h * x)(n - i)

with ``x`` the measured base acceleration [rad/s^2], ``h`` the command-to-PES impulse response at
the update period [m/V] (the bench's ``g_out_hat.impulse``, exact for the linear loop) and
``pes_fb`` the feedback-only PES [m].  The weights minimizing ``sum pes(n)^2`` over a record are
``w* = -argmin ||pes_fb + Xf w||``: what the LMS converges to in the mean when its estimate is exact
and it has trained long enough.  Comparing ``w*`` with the LMS's frozen weights separates what the
FIR structure allows from what the adaptation reached.

Unconstrained, ``w*`` of a 40-tap FIR on this drive asks for tens of volts (it inverts the
loop along directions the base acceleration hardly excites), so the DAC saturates and the fit's
promise is void.  ``command_penalty`` adds ``lambda ||y||^2`` (the command's energy) to the cost:
the optimum that a DAC of finite range can deliver is the one with the smallest ``lambda`` that
keeps the command inside it (:mod:`hdd_bench.studies.fxlms` finds it by simulation).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal


def filtered_regressor(x: np.ndarray, h: np.ndarray, taps: int) -> np.ndarray:
    """``Xf``: one row per update instant, column ``i`` = ``(h * x)(n - i)`` (zeros before the record)."""
    xf = signal.lfilter(np.asarray(h, dtype=float), [1.0], np.asarray(x, dtype=float))
    rows = np.zeros((xf.size, taps))
    for i in range(taps):
        rows[i:, i] = xf[:xf.size - i]
    return rows


@dataclass
class WienerSolution:
    """``w*`` [V/(rad/s^2)] and the PES it leaves at the update instants [m]."""

    weights: np.ndarray
    residual: np.ndarray
    pes_fb: np.ndarray
    condition: float      # of Xf over the fitted window: the eigenvalue spread is its square

    @property
    def rms_ratio(self) -> float:
        """RMS of the residual over the feedback-only RMS, on the fitted window [1]."""
        return float(np.sqrt(np.mean(self.residual ** 2) / np.mean(self.pes_fb ** 2)))


class WienerProblem:
    """The least-squares problem of a ``taps``-tap FIR at the update period ``every`` Ts, factored
    once (QR of the filtered and of the plain regressor) so that each command penalty is a solve of
    a ``2 taps x taps`` system.

    Parameters
    ----------
    base_accel_meas, pes_fb : ndarray
        The feedback-only run's measured base acceleration [rad/s^2] and the PES the FxLMS reads [m],
        at the base period, from the run's first sample (so the regressor's history is whole).
    h : ndarray
        Command-to-PES impulse response at the update period [m/V].
    every : int
        Update period in base samples.
    taps : int
        L + 1.
    start : int
        First base sample of the fitted window (transients before it still fill the regressor).
    """

    def __init__(self, base_accel_meas: np.ndarray, pes_fb: np.ndarray, h: np.ndarray, every: int, taps: int,
                 start: int = 0):
        x, d = np.asarray(base_accel_meas)[::every], np.asarray(pes_fb)[::every]
        n0 = -(-int(start) // every)
        self.a = filtered_regressor(x, h, taps)[n0:]
        self.b = d[n0:]
        # scaled columns: the regressor's eigenvalue spread (~1e12) is the square of cond(A)
        self.scale = np.linalg.norm(self.a, axis=0)
        self.scale[self.scale == 0] = 1.0
        q, self.r = np.linalg.qr(self.a / self.scale)
        self.qtb = q.T @ self.b
        self.r_x = np.linalg.qr(filtered_regressor(x, np.ones(1), taps)[n0:] / self.scale, mode="r")
        self.condition = float(np.linalg.cond(self.r))

    def solve(self, command_penalty: float = 0.0) -> WienerSolution:
        """``w*`` for ``sum pes^2 + lambda sum y^2``, ``lambda`` = ``command_penalty`` [m^2/V^2]."""
        lhs = np.vstack([self.r, np.sqrt(command_penalty) * self.r_x])
        rhs = np.concatenate([-self.qtb, np.zeros(self.r_x.shape[0])])
        # rcond far below the default: no singular value is dropped, so the penalty alone decides how
        # far the fit may go along the weakly excited directions
        w, *_ = np.linalg.lstsq(lhs, rhs, rcond=1e-15)
        w = w / self.scale
        return WienerSolution(w, self.b + self.a @ w, self.b, self.condition)


def wiener_weights(base_accel_meas: np.ndarray, pes_fb: np.ndarray, h: np.ndarray, every: int, taps: int,
                   start: int = 0, command_penalty: float = 0.0) -> WienerSolution:
    """One solve of :class:`WienerProblem` (its parameters), ``command_penalty`` [m^2/V^2]."""
    return WienerProblem(base_accel_meas, pes_fb, h, every, taps, start).solve(command_penalty)
