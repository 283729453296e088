"""Servo-channel electronics: VCM low-pass, analog notches, converters.

Fig. 2.9 and Table A.2 of the dissertation.  Filters are continuous models
(discretized with the rest of the analog chain in :mod:`hdd_plant.drive`);
the converters are memoryless quantizers with a bit depth and a range.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hdd_common.jit import njit

from .actuator import normalized_mode
from .lti import StateSpace, series, ss


def lowpass(f_hz: float, zeta: float, order: int) -> StateSpace:
    """Unit-DC-gain low-pass: 1st order ``w/(s+w)`` or 2nd order ``w^2/(s^2+2 zeta w s+w^2)``.

    ``f_hz`` is the natural frequency; for ``zeta = 1/sqrt(2)`` (Butterworth)
    it is also the -3 dB frequency.
    """
    w = 2 * np.pi * f_hz
    if order == 1:
        return ss([[-w]], [[w]], [[1.0]], [[0.0]])
    if order == 2:
        return normalized_mode(w, zeta, 1.0, 0.0)
    raise ValueError(f"low-pass order {order} not in (1, 2)")


def notch(f_hz: float, zeta: float) -> StateSpace:
    """``(s^2 + w^2) / (s^2 + 2 zeta w s + w^2)``, one factor of eq. (2.18).

    Written as ``1 - 2 zeta w s / (s^2 + 2 zeta w s + w^2)`` in normalized
    coordinates (unit feedthrough).
    """
    w = 2 * np.pi * f_hz
    mode = normalized_mode(w, zeta, 0.0, -2.0 * zeta)
    return StateSpace(mode.A, mode.B, mode.C, np.array([[1.0]]))


def notch_bank(freqs_hz, zeta: float) -> StateSpace:
    """Product of notches, eq. (2.18); an empty list is a unit gain."""
    if len(freqs_hz) == 0:
        return ss(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), [[1.0]])
    return series(*[notch(f, zeta) for f in freqs_hz])


@njit
def convert_v(v: float, lsb_v: float, lo_v: float, hi_v: float, quantize: bool) -> float:
    """A converter's output [V] for input ``v`` [V]: rounded to a code of ``lsb_v`` (when
    ``quantize``) and clipped to ``[lo_v, hi_v]``.  Compiled: the plant and the sensors call it
    from their own compiled steps."""
    if quantize:
        v = math.floor(v / lsb_v + 0.5) * lsb_v
    return min(max(v, lo_v), hi_v)


@dataclass(frozen=True)
class Converter:
    """Bipolar mid-tread converter of ``bits`` over a full span ``span_v`` [V].

    One count is ``span_v / 2**bits`` volts; codes run from ``-2**(bits-1)``
    to ``2**(bits-1) - 1``.  With ``quantize`` off it is an ideal gain (for
    analysing the linear loop) that still saturates.
    """

    bits: int
    span_v: float
    quantize: bool = True

    @property
    def lsb_v(self) -> float:
        return self.span_v / 2 ** self.bits

    @property
    def limits_v(self) -> tuple[float, float]:
        half = 2 ** (self.bits - 1)
        return -half * self.lsb_v, (half - 1) * self.lsb_v

    @property
    def kernel(self) -> tuple:
        """``(lsb_v, lo_v, hi_v, quantize)``: the arguments :func:`convert_v` takes after ``v``."""
        lo, hi = self.limits_v
        return (float(self.lsb_v), float(lo), float(hi), bool(self.quantize))

    def convert(self, v: float) -> float:
        """Volts in, volts out (quantized to a code and clipped to the range)."""
        return convert_v(float(v), *self.kernel)

    def saturated(self, v):
        """Whether ``v`` [V] (a number or an array) lies beyond the range by more than half a count."""
        lo, hi = self.limits_v
        return (v < lo - 0.5 * self.lsb_v) | (v > hi + 0.5 * self.lsb_v)
