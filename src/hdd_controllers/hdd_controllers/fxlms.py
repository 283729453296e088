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

Not yet wired as a node or a controller set (issue 4).
"""
from __future__ import annotations

import numpy as np

from .iir import DiscreteFilter


def step_bound(xf: np.ndarray, taps: int) -> float:
    """Mean-convergence bound 1 / ((L+1) mean(xf^2)) [1/(units of xf)^2] (MODEL.md section 5)."""
    power = float(np.mean(np.asarray(xf, dtype=float) ** 2))
    if power <= 0:
        raise ValueError("fxlms: the filtered reference has no power; the bound is undefined")
    return 1.0 / (taps * power)


class Diverged(RuntimeError):
    """The weights grew without bound; the message says when and how large."""


class FxLms:
    """Filtered-x LMS FIR: ``output(x)`` then ``adapt(eps)`` once per feedforward sample.

    Parameters
    ----------
    taps : int
        L + 1.
    mu : float
        Step size, in 1 / ((units of eps) (units of xf)).
    g_out_hat : (b, a)
        The estimate of the command-to-PES path, in z^-1 at the feedforward rate.
    weight_limit : float
        |w| beyond this counts as divergence.
    """

    def __init__(self, taps: int, mu: float, g_out_hat: tuple, weights=None, adapt: bool = True,
                 weight_limit: float = 1e6):
        self.taps, self.mu, self.adapting, self.weight_limit = int(taps), float(mu), adapt, weight_limit
        self.model = DiscreteFilter(*g_out_hat)
        self.w = np.zeros(self.taps) if weights is None else np.array(weights, dtype=float)
        if self.w.shape != (self.taps,):
            raise ValueError(f"fxlms: {self.w.size} weights for {self.taps} taps")
        self.x = np.zeros(self.taps)     # regressor X(k), newest first
        self.xf = np.zeros(self.taps)    # filtered regressor Xf(k)
        self.k = 0

    def output(self, x: float) -> float:
        """Take the reference sample x(k); return the command y(k) [V]."""
        self.x = np.roll(self.x, 1)
        self.x[0] = x
        self.xf = np.roll(self.xf, 1)
        self.xf[0] = self.model.step(x)
        return float(self.w @ self.x)

    def adapt(self, eps: float) -> None:
        """Update with the error eps(k) that followed y(k) (eq. 3.10)."""
        if self.adapting:
            self.w -= 2.0 * self.mu * eps * self.xf
            norm = float(np.max(np.abs(self.w)))
            if not np.isfinite(norm) or norm > self.weight_limit:
                raise Diverged(f"fxlms weights diverged at feedforward sample {self.k} (max |w| = {norm:.3g})")
        self.k += 1
