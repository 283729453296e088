"""Design of the peak filter (pure functions, no ROS): the band-pass, the phase match, f0.

The filter, in the bench's sampled loop (the servo and the filter read the same PES sample)::

    u_servo = C(z) pes_adc           C: the lead-lag servo, PES [m] to command [V]
    u_pf    = F(z) pes_adc           F(z) = BP(z) (alpha + beta z^-1)
    u_cmd   = u_servo + u_pf = (C + F) pes_adc

``BP`` is the second-order band-pass built on an all-pass section (Regalia and Mitra)::

    A(z)  = (a - (1 + a) cos(w0) z^-1 + z^-2) / (1 - (1 + a) cos(w0) z^-1 + a z^-2)
    BP(z) = (1 - A(z)) / 2 = (1 - a)/2 (1 - z^-2) / (1 - (1 + a) cos(w0) z^-1 + a z^-2)

``A(e^{j w0}) = -1`` exactly, so ``BP(e^{j w0}) = 1``: unit gain and zero phase at
``w0 = 2 pi f0 Ts``.  ``|BP|^2 = (1 - cos phi_A) / 2`` falls to 1/2 where the all-pass phase is
``phi_A = -pi/2`` and ``-3 pi/2``, and those two frequencies lie exactly ``B`` apart when
``a = (1 - tan(B/2)) / (1 + tan(B/2))``, ``B = 2 pi width_hz Ts`` [rad/sample]: the -3 dB width is
``width_hz`` (the two edges sit slightly asymmetrically around f0, their difference is exact).
For ``0 < width_hz < 1/(2 Ts)`` the pole radius ``sqrt(a)`` is below 1: the filter is stable.

The loop's open-loop gain is ``L = -C P`` (:mod:`hdd_bench.analysis.loop`: P from the DAC to the
PES, the sign of the negative feedback inside C), so with the filter it is ``L' = -(C + F) P``.
Choosing ``F(e^{j w0}) = c = g C(e^{j w0})``, ``g = 10^(gain_db/20) - 1``, makes the feedback at
f0 ``C (1 + g)`` and ``L'(f0) = (1 + g) L(f0)``: where ``|L| >> 1`` the sensitivity
``S = 1 / (1 + L)`` at f0 drops by about ``1 + g`` (20 dB by default).  ``BP`` is 1 there, so
``alpha + beta e^{-j w0} = c``, with alpha and beta real::

    beta  = -Im(c) / sin(w0)
    alpha =  Re(c) - beta cos(w0)

which needs ``sin(w0) != 0``: ``0 < f0 < 1/(2 Ts)``.
"""
from __future__ import annotations

import math

import numpy as np

from hdd_common.params import ConfigError
from hdd_controllers.lead_lag import LeadLagServo

# profile kinds whose frequency is ``profile.freq_hz`` (the sine of the shaker)
SINE_KINDS = ("sine", "quiet_then_sine")
# profile kinds whose frequency is the spindle's (repeatable runout as track motion)
SPINDLE_KINDS = ("runout",)


def bandwidth_pole(width_hz: float, ts: float) -> float:
    """The band-pass's ``a`` [1] for a -3 dB width of ``width_hz`` [Hz] at sample period ``ts`` [s]."""
    t = math.tan(math.pi * width_hz * ts)          # tan(B / 2), B = 2 pi width ts
    return (1.0 - t) / (1.0 + t)


def bandpass(f0_hz: float, width_hz: float, ts: float) -> tuple[np.ndarray, np.ndarray]:
    """``(b, a)`` of BP(z) in ascending powers of z^-1 (``scipy.signal.lfilter``'s convention).

    Parameters
    ----------
    f0_hz : float
        Centre frequency [Hz], where the gain is 1 and the phase 0.
    width_hz : float
        -3 dB width [Hz].
    ts : float
        Sample period [s].
    """
    a = bandwidth_pole(width_hz, ts)
    w0 = 2.0 * math.pi * f0_hz * ts
    k = 0.5 * (1.0 - a)
    return np.array([k, 0.0, -k]), np.array([1.0, -(1.0 + a) * math.cos(w0), a])


def filter_coefficients(f0_hz: float, width_hz: float, alpha: float, beta: float,
                        ts: float) -> tuple[np.ndarray, np.ndarray]:
    """``(b, a)`` of F(z) = BP(z) (alpha + beta z^-1) [V/m], ascending powers of z^-1, ``a[0] = 1``
    (four numerator and three denominator coefficients).

    This is what the core steps and what the declaration's ``linear_model`` gives the bench, so the
    loop the bench analyses is the one that runs.
    """
    b_bp, a_bp = bandpass(f0_hz, width_hz, ts)
    return np.convolve(b_bp, [alpha, beta]), a_bp


def response(b, a, f_hz, ts: float) -> np.ndarray:
    """``b(z) / a(z)`` at ``z = e^{j 2 pi f ts}`` for each ``f_hz`` [Hz]."""
    zinv = np.exp(-2j * np.pi * np.atleast_1d(np.asarray(f_hz, dtype=float)) * ts)
    return np.polyval(np.asarray(b, dtype=float)[::-1], zinv) / np.polyval(np.asarray(a, dtype=float)[::-1], zinv)


def target_response(servo: dict, f0_hz: float, gain_db: float) -> complex:
    """``c = (10^(gain_db/20) - 1) C(e^{j w0})`` [V/m]: what F must be at f0 for the feedback there
    to be ``C 10^(gain_db/20)``; ``servo`` is the run's validated ``servo`` parameters."""
    g = 10.0 ** (gain_db / 20.0) - 1.0
    return complex(g * LeadLagServo(servo).freqresp(np.array([f0_hz]))[0])


def phase_match(c: complex, f0_hz: float, ts: float) -> tuple[float, float]:
    """Real ``(alpha, beta)`` [V/m] with ``alpha + beta e^{-j w0} = c``, ``w0 = 2 pi f0 ts``."""
    w0 = 2.0 * math.pi * f0_hz * ts
    beta = -c.imag / math.sin(w0)
    return c.real - beta * math.cos(w0), beta


def check_band(f0_hz: float, width_hz: float, ts: float, where: str) -> None:
    """Refuse a centre at or above Nyquist, or a width not below the centre (:class:`ConfigError`)."""
    nyquist = 0.5 / ts
    if not 0.0 < f0_hz < nyquist:
        raise ConfigError(f"peak_filter: freq_hz = {f0_hz:g} Hz ({where}) is not below Nyquist, {nyquist:g} Hz at "
                          f"sample_time_s = {ts:g} s: the band-pass needs 0 < f0 < 1/(2 Ts); use a profile or a "
                          "peak_filter.freq_hz below it")
    if width_hz >= f0_hz:
        raise ConfigError(f"peak_filter: width_hz = {width_hz:g} Hz is not below the centre frequency {f0_hz:g} Hz "
                          f"({where}): the band would reach 0 Hz; lower peak_filter.width_hz (e.g. {f0_hz / 20:g})")


def centre_frequency(shaker: dict, own: dict) -> tuple[float, str]:
    """f0 [Hz] and where it came from: the run's profile when ``own["freq_from_profile"]`` and the
    profile has one frequency (``profile.freq_hz`` of a sine, ``profile.spindle_hz`` of a runout),
    else the declared ``own["freq_hz"]``."""
    kind = shaker["profile.kind"]
    if own["freq_from_profile"] and kind in SINE_KINDS:
        return float(shaker["profile.freq_hz"]), f"shaker.profile.freq_hz of the {kind} profile"
    if own["freq_from_profile"] and kind in SPINDLE_KINDS:
        return float(shaker["profile.spindle_hz"]), f"shaker.profile.spindle_hz of the {kind} profile"
    return float(own["freq_hz"]), "peak_filter.freq_hz"
