"""A discrete IIR section with explicit state, stepped one sample at a time.

Transposed direct form II, the structure of ``scipy.signal.lfilter``; the
state is a plain array so a controller can be reset, saved or inspected.
"""
from __future__ import annotations

import numpy as np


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
        self._b = [float(x) for x in self.b]
        self._a = [float(x) for x in self.a]
        self.reset()

    @property
    def order(self) -> int:
        return self.b.size - 1

    def reset(self) -> None:
        self.state = [0.0] * self.order

    def step(self, x: float) -> float:
        """One sample in, one out (feedthrough ``b0``)."""
        b, a, z = self._b, self._a, self.state
        y = b[0] * x + (z[0] if z else 0.0)
        n = len(z)
        for i in range(n - 1):
            z[i] = b[i + 1] * x + z[i + 1] - a[i + 1] * y
        if n:
            z[n - 1] = b[n] * x - a[n] * y
        return y

    def freqresp(self, f_hz, ts: float) -> np.ndarray:
        """Complex response at ``f_hz`` for sample period ``ts``."""
        zinv = np.exp(-2j * np.pi * np.asarray(f_hz, dtype=float) * ts)
        return np.polyval(self.b[::-1], zinv) / np.polyval(self.a[::-1], zinv)
