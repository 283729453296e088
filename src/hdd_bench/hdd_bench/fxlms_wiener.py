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
keeps the command inside it (:mod:`hdd_bench.fxlms_study` finds it by simulation).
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


def wiener_weights(base_accel_meas: np.ndarray, pes_fb: np.ndarray, h: np.ndarray, every: int, taps: int,
                   start: int = 0, command_penalty: float = 0.0) -> WienerSolution:
    """The least-squares optimum of a ``taps``-tap FIR at the update period ``every`` Ts.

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
    command_penalty : float
        ``lambda`` [m^2/V^2] of ``sum pes^2 + lambda sum y^2``; 0 = the plain Wiener optimum.
    """
    x, d = np.asarray(base_accel_meas)[::every], np.asarray(pes_fb)[::every]
    xf = filtered_regressor(x, h, taps)
    n0 = -(-int(start) // every)
    a, b = xf[n0:], d[n0:]
    if command_penalty > 0:
        # the penalty as extra rows: sqrt(lambda) X w ~ 0, X the unfiltered regressor (y = X w)
        x_rows = filtered_regressor(x, np.ones(1), taps)[n0:]
        a_fit, b_fit = np.vstack([a, np.sqrt(command_penalty) * x_rows]), np.concatenate([b, np.zeros(b.size)])
    else:
        a_fit, b_fit = a, b
    # scaled columns: the regressor's eigenvalue spread (~1e12) is the square of this condition number
    scale = np.linalg.norm(a_fit, axis=0)
    scale[scale == 0] = 1.0
    # rcond far below the default (eps x rows): no singular value is dropped, so the penalty alone
    # decides how far the fit may go along the weakly excited directions
    w, *_ = np.linalg.lstsq(a_fit / scale, -b_fit, rcond=1e-15)
    w = w / scale
    return WienerSolution(w, b + a @ w, b, float(np.linalg.cond(a)))
