"""Adaptive FIR acceleration feedforward by filtered-x LMS (eqs. 3.7, 3.10). Core only.

::

    y(k)     = w(k)^T X(k),          X(k)  = [x(k), x(k-1), ..., x(k-L)]       (3.7)
    w(k+1)   = w(k) - 2 mu eps(k) Xf(k),   Xf(k) = G_out_hat(q^-1) X(k)        (3.10)

x is the measured base angular acceleration [rad/s^2], y the feedforward command [V],
eps the PES [m], G_out_hat the a-priori estimate of the path from the feedforward command to
the PES [m/V].  The minus sign is this bench's convention (PES = x_h - x_t, G_out positive from
command to PES); the paper writes the same update with its own signs.  With an exact estimate
the mean weights converge to the Wiener solution w* = -R^-1 p, R = E[Xf Xf^T], p = E[Xf d], for
0 < mu < 1 / lambda_max, and lambda_max <= (L+1) mean(xf^2) gives the bound used here.

:class:`FxlmsFeedforward` runs the filter at its own update period (a multiple of the base
period Ts), holding its command in between, as the paper's 100 us feedforward did.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from hdd_common.jit import njit, precompile
from hdd_common.lanes import dot_lanes


def step_bound(xf: np.ndarray, taps: int, window: int | None = None) -> float:
    """Mean-convergence bound 1 / ((L+1) mean(xf^2)) [1/(units of xf)^2], lambda_max <= (L+1) mean(xf^2).

    With ``window`` (samples), mean(xf^2) is the largest over consecutive windows of that length:
    the loudest stretch of a non-stationary reference sets the tightest bound.
    """
    xf = np.asarray(xf, dtype=float)
    win = xf.size if window is None else max(1, min(int(window), xf.size))
    power = max(float(np.mean(xf[i:i + win] ** 2)) for i in range(0, max(1, xf.size - win + 1), win))
    if power <= 0:
        raise ValueError("fxlms: the filtered reference has no power; the bound is undefined")
    return 1.0 / (taps * power)


def update_every(sample_time_s: float, update_period_s: float) -> int:
    """The FIR's update period in base samples; refuses a period that is not a whole multiple."""
    every = update_period_s / sample_time_s
    if abs(every - round(every)) > 1e-6 or round(every) < 1:
        raise ValueError(f"fxlms_ff: update_period_s = {update_period_s} s is not a whole number of base periods "
                         f"({sample_time_s} s); use a multiple such as {2 * sample_time_s:g}")
    return int(round(every))


class Diverged(RuntimeError):
    """The weights grew without bound; the message says when and how large."""


@njit
def push(line, pos, slot: int, value: float):
    """Put ``value`` in front of the delay line ``line`` (newest first) and return the line as a
    view: ``line`` holds it twice over (``2 n`` samples for a line of ``n``), and ``pos[slot]`` is
    where it starts.  Each sample is written at ``i`` and ``i + n``, so ``line[i:i + n]`` is always
    the whole line in order and nothing moves: shifting a 323-sample line costs more than the
    filter's multiply-adds over it.
    """
    n = line.size // 2
    i = pos[slot] - 1
    if i < 0:
        i = n - 1
    pos[slot] = i
    line[i] = value
    line[i + n] = value
    return line[i:i + n]


@njit
def line_view(line, start: int):
    """The delay line :func:`push` keeps in ``line``, newest first, from ``start`` (its
    ``pos[slot]``; a view)."""
    n = line.size // 2
    return line[start:start + n]


# the slots of the delay lines in LmsKernel.pos (push)
X_SLOT, HISTORY_SLOT, XF_SLOT = 0, 1, 2


class LmsKernel(NamedTuple):
    """What :func:`fxlms_output` and :func:`fxlms_adapt` take (the arrays themselves)."""

    w: np.ndarray          # the weights w_0..w_L [V/(rad/s^2)]
    x: np.ndarray          # the regressor X(k), a delay line (push)
    xf: np.ndarray         # the filtered regressor Xf(k) = G_out_hat X(k), a delay line
    x_hist: np.ndarray     # the input history G_out_hat filters, a delay line
    h: np.ndarray          # G_out_hat's impulse response [m/V]
    mu: float              # step size
    pos: np.ndarray        # where each line starts, by slot (X_SLOT, HISTORY_SLOT, XF_SLOT)


@njit
def fxlms_output(lms: LmsKernel, x_new: float) -> float:
    """Take the reference sample x(k); return y(k) = w^T X(k) [V] (eq. 3.7).

    ``lms`` is :attr:`FxLms.kernel`.  The estimate's input history, the regressor X and the
    filtered regressor Xf = G_out_hat X (delay lines, :func:`push`) each take one sample.
    """
    xf_new = dot_lanes(lms.h, push(lms.x_hist, lms.pos, HISTORY_SLOT, x_new))
    push(lms.xf, lms.pos, XF_SLOT, xf_new)
    return dot_lanes(lms.w, push(lms.x, lms.pos, X_SLOT, x_new))


@njit
def fxlms_adapt(lms: LmsKernel, eps: float) -> float:
    """w <- w - 2 mu eps Xf (eq. 3.10); returns max |w| (NaN when a weight is not finite)."""
    w = lms.w
    xf = line_view(lms.xf, lms.pos[XF_SLOT])
    g = 2.0 * lms.mu * eps
    norm = 0.0
    finite = True
    for i in range(w.size):
        w[i] -= g * xf[i]
        a = abs(w[i])
        finite = finite and math.isfinite(a)
        norm = max(norm, a)
    return norm if finite else math.nan


@njit
def fxlms_ff_step(ff: tuple, k: int, base_accel_meas: float, pes_m: float):
    """Base sample ``k`` of the multirate feedforward: ``(command V, ok)``.

    ``ff`` is :attr:`FxlmsFeedforward.kernel`.  Every ``every`` base samples the filter takes
    the sample, computes a new command and (adapting) updates its weights; in between it holds
    the command.  ``ok`` is False when max |w| went beyond the limit or is not finite.
    """
    lms, every, adapting, limit, hold = ff
    if k % every == 0:
        hold[0] = fxlms_output(lms, base_accel_meas)
        if adapting:
            norm = fxlms_adapt(lms, pes_m)
            if not norm <= limit:
                return hold[0], False
    return hold[0], True


class FxLms:
    """Filtered-x LMS FIR: ``output(x)`` then ``adapt(eps)`` once per feedforward sample.

    Parameters
    ----------
    taps : int
        L + 1.
    mu : float
        Step size, in 1 / ((units of eps) (units of xf)).
    g_out_hat : (b, a)
        The estimate of the command-to-PES path in z^-1 at the feedforward rate, an FIR
        (``a = [a0]``): the bench gives its impulse response.
    weight_limit : float
        |w| beyond this counts as divergence.
    """

    def __init__(self, taps: int, mu: float, g_out_hat: tuple, weights=None, adapt: bool = True,
                 weight_limit: float = 1e6):
        self.taps, self.mu, self.adapting, self.weight_limit = int(taps), float(mu), adapt, weight_limit
        b, a = (np.atleast_1d(np.asarray(v, dtype=float)) for v in g_out_hat)
        if a.size != 1:
            raise ValueError("fxlms: g_out_hat must be an FIR estimate (its impulse response, a = [1])")
        self.h = b / a[0]
        # delay lines (push): the estimate's input history, X(k) and Xf(k), each held twice over;
        # pos says where each starts (X_SLOT, HISTORY_SLOT, XF_SLOT)
        self.x_hist = np.zeros(2 * self.h.size)
        self.w = np.zeros(self.taps) if weights is None else np.array(weights, dtype=float)
        if self.w.shape != (self.taps,):
            raise ValueError(f"fxlms: {self.w.size} weights for {self.taps} taps")
        self.x = np.zeros(2 * self.taps)
        self.xf = np.zeros(2 * self.taps)
        self.pos = np.zeros(3, dtype=np.int64)
        self.k = 0

    @property
    def kernel(self) -> LmsKernel:
        """What :func:`fxlms_output` and :func:`fxlms_adapt` take."""
        return LmsKernel(self.w, self.x, self.xf, self.x_hist, self.h, self.mu, self.pos)

    @property
    def regressor(self) -> np.ndarray:
        """X(k), newest first (a view)."""
        return line_view(self.x, self.pos[X_SLOT])

    @property
    def filtered_regressor(self) -> np.ndarray:
        """Xf(k) = G_out_hat X(k), newest first (a view)."""
        return line_view(self.xf, self.pos[XF_SLOT])

    def output(self, x: float) -> float:
        """Take the reference sample x(k); return the command y(k) [V]."""
        return fxlms_output(self.kernel, float(x))

    def adapt(self, eps: float) -> None:
        """Update with the error eps(k) that followed y(k) (eq. 3.10)."""
        if self.adapting:
            norm = fxlms_adapt(self.kernel, float(eps))
            if not norm <= self.weight_limit:
                raise Diverged(diverged_message(self.k, self.w))
        self.k += 1


def diverged_message(k: int, w: np.ndarray) -> str:
    return f"fxlms weights diverged at feedforward sample {k} (max |w| = {float(np.max(np.abs(w))):.3g})"


MODES = ("adapt", "frozen")


class FxlmsFeedforward:
    """Feedforward core: ``step(base_accel_meas rad/s^2, pes_m) -> command V`` at the base period.

    Every ``update_period_s / sample_time_s`` base samples the filter takes the measured base
    acceleration and the PES of that sample, computes a new command and (mode ``adapt``)
    updates its weights; in between it holds the command.  ``g_out_hat.impulse`` is the
    estimate of the command-to-PES path at the update period (the bench computes it from the
    run's closed loop); ``mu`` is the resolved step size.
    """

    def __init__(self, params: dict):
        ts = params["sample_time_s"]
        self.every = update_every(ts, params["update_period_s"])
        h = params["g_out_hat.impulse"]
        if not h:
            raise ValueError("fxlms_ff: g_out_hat.impulse is empty; the bench computes it from the run's loop")
        if params["mode"] not in MODES:
            raise ValueError(f"fxlms_ff: mode {params['mode']!r}; use one of {MODES}")
        adapt = params["mode"] == "adapt"
        weights = params["weights"] or None
        if not adapt and weights is None:
            raise ValueError("fxlms_ff: mode frozen needs weights; set weights_from to a training run's bag")
        if adapt and params["mu"] <= 0:
            raise ValueError("fxlms_ff: mu is 0; the bench sets it from step_fraction of the bound, or give mu")
        self.lms = FxLms(params["taps"], params["mu"], (h, [1.0]), weights=weights, adapt=adapt,
                         weight_limit=params["weight_limit"])
        self.snapshot_every = max(1, int(round(params["snapshot_period_s"] / ts)))
        self._command_step = fxlms_command       # precompile specializes it
        self.reset_hold()

    def reset_hold(self) -> None:
        self.k = 0
        self._hold = np.zeros(1)     # the command held between updates [V]

    @property
    def command(self) -> float:
        return float(self._hold[0])

    @property
    def weights(self) -> np.ndarray:
        return self.lms.w

    @property
    def kernel(self) -> tuple:
        """What :func:`fxlms_ff_step` takes."""
        return (self.lms.kernel, self.every, bool(self.lms.adapting), float(self.lms.weight_limit), self._hold)

    def precompile(self) -> None:
        self._command_step = precompile(fxlms_command, self.kernel, 0, 0.0, 0.0)

    def failure_reason(self, k: int) -> str:
        """Why the command of base sample ``k`` was not finite: the weights ran away."""
        return f"diverged: {diverged_message(k // self.every, self.weights)}"

    def snapshot(self) -> np.ndarray:
        return self.weights

    def step(self, base_accel_meas: float, pes_m: float) -> float:
        """One base sample: the command [V], NaN once the weights ran away (see failure_reason)."""
        command = self._command_step(self.kernel, self.k, float(base_accel_meas), float(pes_m))
        self.k += 1
        return command


@njit
def fxlms_command(ff: tuple, k: int, base_accel_meas: float, pes_m: float) -> float:
    """:func:`fxlms_ff_step` as a controller's compiled step: the command, NaN when it diverged."""
    command, ok = fxlms_ff_step(ff, k, base_accel_meas, pes_m)
    return command if ok else math.nan


@njit
def fxlms_weights(ff: tuple):
    """The weights in :attr:`FxlmsFeedforward.kernel` (what a snapshot records)."""
    return ff[0][0]
