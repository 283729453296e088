"""The compensated feedforward's core: one IIR section stepped per sample, with explicit state.

No rclpy here; the compiled step (:func:`comp_ff_step`) is what the bench's direct mode inlines
into its fused loop, and :meth:`CompensatedFeedforward.step` calls the same function, so the nodes
and the fused loop compute the same floats.
"""
from __future__ import annotations

import numpy as np

from hdd_common.jit import njit


@njit
def comp_ff_step(state, k, base_accel_meas):
    """One sample of ``b/a`` (transposed direct form II, ``a[0] = 1``): measured base angular
    acceleration [rad/s^2] in, command [V at the DAC input] out."""
    b, a, z = state
    n = z.size
    y = b[0] * base_accel_meas + (z[0] if n else 0.0)
    for i in range(n - 1):
        z[i] = b[i + 1] * base_accel_meas + z[i + 1] - a[i + 1] * y
    if n:
        z[n - 1] = b[n] * base_accel_meas - a[n] * y
    return y


class CompensatedFeedforward:
    """Core: ``step(base_accel_meas) -> command V`` with the designed (or given) ``b``, ``a``."""

    def __init__(self, params: dict):
        b, a = np.asarray(params["b"], dtype=float), np.asarray(params["a"], dtype=float)
        if b.size == 0 or a.size == 0 or a[0] == 0.0:
            raise ValueError("comp_ff: b and a are empty (the bench designs them from the drive) or a[0] = 0")
        n = max(b.size, a.size)
        b, a = np.pad(b, (0, n - b.size)) / a[0], np.pad(a, (0, n - a.size)) / a[0]
        if np.any(np.abs(np.roots(a)) >= 1.0):
            raise ValueError("comp_ff: the filter's poles are not inside the unit circle")
        self.kernel = (b, a, np.zeros(n - 1))

    def step(self, base_accel_meas: float) -> float:
        return comp_ff_step(self.kernel, 0, float(base_accel_meas))
