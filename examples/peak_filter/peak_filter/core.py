"""The peak filter's core: one IIR section stepped per sample, with explicit state.

No rclpy here.  The section is the bench's own (:class:`hdd_controllers.iir.DiscreteFilter`, the
transposed direct form II of ``scipy.signal.lfilter``, stepped by the compiled
:func:`~hdd_controllers.iir.tdf2_step` every built-in filter uses), so :func:`peak_filter_step`
is a thin call the direct mode inlines into its fused loop, and :meth:`PeakFilter.step` calls the
same compiled function: the nodes and the fused loop compute the same floats.
"""
from __future__ import annotations

from hdd_common.jit import njit, precompile
from hdd_controllers.iir import DiscreteFilter, tdf2_step

from .design import filter_coefficients


@njit
def peak_filter_step(state, k, pes_adc):
    """PES reading [m] of sample k in, command [V at the DAC input] out (``state`` = ``(b, a, z)``)."""
    b, a, z = state
    return tdf2_step(b, a, z, pes_adc)


class PeakFilter:
    """Core: ``step(pes_adc) -> command V`` through F(z) = BP(z) (alpha + beta z^-1).

    Parameters
    ----------
    params : dict
        The validated and designed ``peak_filter`` parameters (``freq_hz``, ``width_hz``,
        ``alpha``, ``beta``, ``sample_time_s``).
    """

    def __init__(self, params: dict):
        ts, f0, width = params["sample_time_s"], params["freq_hz"], params["width_hz"]
        if not 0.0 < f0 < 0.5 / ts or width >= f0:
            # the design hook refuses these with the profile named; a node given them directly lands here
            raise ValueError(f"peak_filter: freq_hz = {f0:g} Hz and width_hz = {width:g} Hz need "
                             f"width_hz < freq_hz < {0.5 / ts:g} Hz (Nyquist)")
        self.filter = DiscreteFilter(*filter_coefficients(f0, width, params["alpha"], params["beta"], ts))
        self._step = peak_filter_step       # precompile() replaces it with the compiled specialization

    @property
    def kernel(self) -> tuple:
        """``(b, a, z)``: what :func:`peak_filter_step` takes before ``k``; ``z`` is updated in place."""
        return self.filter.kernel

    def precompile(self) -> None:
        """Compile the step for this kernel's types (a node calls this on configure)."""
        self._step = precompile(peak_filter_step, self.kernel, 0, 0.0)

    def step(self, pes_adc: float) -> float:
        """PES reading [m] of this sample to the command [V] of this sample."""
        return self._step(self.kernel, 0, float(pes_adc))
