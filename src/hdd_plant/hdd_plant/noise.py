"""Seeded white-noise streams drawn in fixed blocks, so a block's samples never depend on how
the caller takes them (one at a time in a node, a block at a time in the direct mode)."""
from __future__ import annotations

import numpy as np

NOISE_BLOCK = 4096


class NoiseStream:
    """Gaussian samples of standard deviation ``sigma`` from ``rng``, ``width`` per sample
    (``None``: scalars), drawn ``NOISE_BLOCK`` samples at a time; ``sigma = 0`` draws nothing."""

    def __init__(self, rng: np.random.Generator, sigma: float, width: int | None = None):
        self.rng, self.sigma, self.width = rng, float(sigma), width
        self._shape = (NOISE_BLOCK,) if width is None else (NOISE_BLOCK, width)
        self._block = np.zeros((0,) + self._shape[1:])
        self._rows = None       # the block as Python floats, made when next() first reads it
        self._i = 0
        self._zero = 0.0 if width is None else (0.0,) * width

    def take(self, n: int) -> np.ndarray:
        """The next ``n`` samples, shape ``(n,)`` or ``(n, width)``."""
        if self.sigma == 0.0:
            return np.zeros((n,) + self._shape[1:])
        out = np.empty((n,) + self._shape[1:])
        i = min(n, self._block.shape[0] - self._i)
        out[:i] = self._block[self._i:self._i + i]
        self._i += i
        if i < n:
            # the rest straight from the generator: its draws come in sequence whatever the size
            # asked, so these are the samples the next blocks would have held
            rest = out[i:]
            self.rng.standard_normal(out=rest)
            rest *= self.sigma
        return out

    def next(self):
        """The next sample: a float, or a tuple of ``width`` floats; the same stream as
        :meth:`take` (a node takes one sample at a time, without an array per sample)."""
        if self.sigma == 0.0:
            return self._zero
        if self._i >= self._block.shape[0]:
            self._refill()
        if self._rows is None:
            rows = self._block.tolist()
            self._rows = rows if self.width is None else [tuple(r) for r in rows]
        self._i += 1
        return self._rows[self._i - 1]

    def _refill(self) -> None:
        self._block = self.rng.standard_normal(self._shape) * self.sigma
        self._rows = None
        self._i = 0
