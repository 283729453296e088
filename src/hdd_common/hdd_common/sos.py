"""``scipy.signal.sosfilt``'s recursion, compiled: the same floats, at a fraction of the cost.

The shaker filters every sample it makes (the washout high-pass, the band-limited random
profile's band-pass).  Called per sample, scipy's ``sosfilt`` costs a noticeable share of a
whole lockstep sample of the direct mode (docs/performance.md); this costs less than half, and
releases the interpreter while it runs.  It is the same transposed direct form II, section by
section, with the same operations in the same order, so each output is bit for bit scipy's
(a test checks it against scipy for several orders and block splits).
"""
from __future__ import annotations

import numpy as np

from .jit import njit


@njit
def _sosfilt(sos, x, z, y):
    """``y[n]`` from ``x[n]`` through the sections ``sos`` (rows ``b0 b1 b2 a0 a1 a2``, a0 = 1),
    updating their states ``z`` (sections x 2) in place."""
    sections = sos.shape[0]
    for n in range(x.size):
        xc = x[n]
        for s in range(sections):
            xn = sos[s, 0] * xc + z[s, 0]
            z[s, 0] = sos[s, 1] * xc - sos[s, 4] * xn + z[s, 1]
            z[s, 1] = sos[s, 2] * xc - sos[s, 5] * xn
            xc = xn
        y[n] = xc


def sosfilt(sos: np.ndarray, x: np.ndarray, zi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``scipy.signal.sosfilt(sos, x, zi=zi)`` for a 1-D ``x``.

    Parameters
    ----------
    sos : ndarray, shape (sections, 6)
        Second-order sections as scipy makes them (``output="sos"``: ``a0 = 1``).
    x : ndarray, shape (n,)
        The input [any unit].
    zi : ndarray, shape (sections, 2)
        The sections' states before ``x[0]`` (not changed).

    Returns
    -------
    y : ndarray, shape (n,)
        The output [the unit of ``x``].
    zf : ndarray, shape (sections, 2)
        The states after ``x[-1]``, to pass as ``zi`` with the next block.
    """
    sos = np.ascontiguousarray(sos, dtype=float)
    if sos.ndim != 2 or sos.shape[1] != 6 or not np.all(sos[:, 3] == 1.0):
        raise ValueError(f"sosfilt: sos must be (sections, 6) with a0 = 1, not shape {sos.shape}")
    x = np.ascontiguousarray(x, dtype=float)
    if x.ndim != 1:
        raise ValueError(f"sosfilt: x must be 1-D, not shape {x.shape}")
    zf = np.array(zi, dtype=float, order="C")          # a copy: zi itself is left as it was
    if zf.shape != (sos.shape[0], 2):
        raise ValueError(f"sosfilt: zi must have shape {(sos.shape[0], 2)}, not {zf.shape}")
    y = np.empty_like(x)
    _sosfilt(sos, x, zf, y)
    return y, zf
