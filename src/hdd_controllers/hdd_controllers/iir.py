"""A discrete IIR section with explicit state, stepped one sample at a time.

Transposed direct form II, the structure of ``scipy.signal.lfilter``; the
state is a plain array so a controller can be reset, saved or inspected.
The step itself is compiled (:func:`tdf2_step`): the servo, the feedforwards,
the observer and the direct mode's fused loop all call that one function.
"""
from __future__ import annotations

import numpy as np

from hdd_common.jit import njit


@njit
def tdf2_step(b, a, z, x):
    """One sample ``x`` through ``b/a`` (``a[0] = 1``) with state ``z`` (updated in place); returns y."""
    n = z.size
    y = b[0] * x + (z[0] if n else 0.0)
    for i in range(n - 1):
        z[i] = b[i + 1] * x + z[i + 1] - a[i + 1] * y
    if n:
        z[n - 1] = b[n] * x - a[n] * y
    return y


class DiscreteFilter:
    """``H(z) = (b0 + b1 z^-1 + ...) / (1 + a1 z^-1 + ...)``.

    Parameters
    ----------
    b, a : array_like
        Coefficients in powers of ``z^-1``; ``a`` is normalized by ``a[0]``.
    """

    def __init__(self, b, a):
        b = np.atleast_1d(np.asarray(b, dtype=float))
        a = np.atleast_1d(np.asarray(a, dtype=float))
        n = max(b.size, a.size)
        self.b = np.concatenate([b, np.zeros(n - b.size)]) / a[0]
        self.a = np.concatenate([a, np.zeros(n - a.size)]) / a[0]
        self.reset()

    @property
    def order(self) -> int:
        return self.b.size - 1

    def reset(self) -> None:
        self.state = np.zeros(self.order)

    @property
    def kernel(self) -> tuple:
        """``(b, a, state)``: what :func:`tdf2_step` takes before ``x``."""
        return (self.b, self.a, self.state)

    def step(self, x: float) -> float:
        """One sample in, one out (feedthrough ``b0``)."""
        return tdf2_step(self.b, self.a, self.state, float(x))

    def freqresp(self, f_hz, ts: float) -> np.ndarray:
        """Complex response at ``f_hz`` for sample period ``ts``."""
        zinv = np.exp(-2j * np.pi * np.asarray(f_hz, dtype=float) * ts)
        return np.polyval(self.b[::-1], zinv) / np.polyval(self.a[::-1], zinv)
