"""The compensated feedforward's core: one IIR section stepped per sample, with explicit state.

No rclpy here.  The section is the bench's own (:class:`hdd_controllers.iir.DiscreteFilter`, whose
compiled :func:`~hdd_controllers.iir.tdf2_step` every built-in filter uses), so the compiled step
below is a thin call the direct mode inlines into its fused loop, and :meth:`step` calls the same
function: the nodes and the fused loop compute the same floats.
"""
from __future__ import annotations

import numpy as np

from hdd_common.jit import njit
from hdd_controllers.iir import DiscreteFilter, tdf2_step


@njit
def comp_ff_step(state, k, base_accel_meas):
    """Measured base angular acceleration [rad/s^2] of sample k in, command [V at the DAC input] out."""
    b, a, z = state
    return tdf2_step(b, a, z, base_accel_meas)


class CompensatedFeedforward:
    """Core: ``step(base_accel_meas) -> command V`` with the designed (or given) ``b``, ``a``."""

    def __init__(self, params: dict):
        if not params["b"] or not params["a"] or params["a"][0] == 0.0:
            raise ValueError("comp_ff: b and a are empty (the bench designs them from the drive) or a[0] = 0")
        self.filter = DiscreteFilter(params["b"], params["a"])
        if np.any(np.abs(np.roots(self.filter.a)) >= 1.0):
            raise ValueError("comp_ff: the filter's poles are not inside the unit circle")

    @property
    def kernel(self) -> tuple:
        return self.filter.kernel

    def step(self, base_accel_meas: float) -> float:
        return comp_ff_step(self.kernel, 0, float(base_accel_meas))
