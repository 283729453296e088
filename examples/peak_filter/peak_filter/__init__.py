"""A peak filter: an example in-loop controller plugin for the bench.

The servo's loop gain falls with frequency, so a disturbance at one known frequency (a sine of
the shaker, the spindle's repeatable runout) is left at ``|S| = 1 / |1 + L|`` of its size.  The
peak filter reads the same PES as the servo and adds, in parallel with it, ``F(z) = BP(z)
(alpha + beta z^-1)``: a unit-gain band-pass at f0 whose gain and phase there are matched to
``g C(e^{j w0})``, so that the feedback at f0 becomes ``C (1 + g)`` and the PES at f0 drops by
about ``1 + g`` (20 dB by default).  Away from f0 the band-pass closes and the loop is the
servo's.  :mod:`peak_filter.design` holds the closed forms, :mod:`peak_filter.core` the step,
:mod:`peak_filter.plugin` the declaration.
"""
from .design import bandpass, bandwidth_pole, filter_coefficients, phase_match, target_response

__all__ = ["bandpass", "bandwidth_pole", "filter_coefficients", "phase_match", "target_response"]
