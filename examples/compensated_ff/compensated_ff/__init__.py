"""Compensated IIR acceleration feedforward: an example user controller for the bench.

The bench's ``iir_ff`` fits G_ref (eq. 3.1) alone.  :mod:`compensated_ff.design` fits the
feedforward that cancels the base's effect on the PES through the whole sampled path the
command and the measurement actually take: the accelerometer pair (low-pass, gain error,
the reading's one-sample lag), the DAC hold and loop delay, the VCM low-pass and the analog
notches.  The result runs in the bench's ``iir_ff`` node unchanged (its ``b`` and ``a``).
"""
from .design import CompensatedDesign, design_compensated_ff, target_response

__all__ = ["CompensatedDesign", "design_compensated_ff", "target_response"]
