"""Design of a compensated IIR acceleration feedforward (pure functions, no ROS).

Sampled-data picture, one sample ``k`` of the bench's lockstep (hdd_bench.run.direct)::

    PES[k] = x_h[k] - l_h theta_b[k]
    x_h    = P_cmd(z) u[k]               u: DAC command [V], the servo's and the feedforward's sum
    a_m    = S(z) theta_b''[k]           a_m: base_accel_meas [rad/s^2], read at k
    u_ff   = F(z) a_m[k]                 applied at k like the servo's command

The head position does not depend on the base (the actuator model is inertial), so with
``theta_b[k] = -theta_b''[k] / w^2`` for the sampled base motion the feedforward cancels the
base's part of the PES exactly when::

    F(z) = G_bt / (P_cmd(z) S(z)),   G_bt = l_h / (j w)^2

whatever moves the base (the table through the shock mounts, or the coil's reaction torque,
which only feeds back through ``a_m``), and whatever the servo does.  ``1 - H/F`` of a
realized filter ``H`` is then the fraction of the base-driven PES it leaves.

``P_cmd`` is the drive plant's own discretization (zero-order hold with the loop's fractional
delay, hdd_plant.drive), so it carries the DAC hold, the ~40 us loop delay, the VCM low-pass
and the notches; ``S`` is the accelerometer pair's (hdd_plant.accelerometer): the low-pass,
the pair's gain error, and the reading's lag (a reading of sample k sees the base up to k-1).
G_ref of eq. 3.1 is F with all of those made ideal, up to the 1.5 samples of lag the sampled
loop keeps even then (the reading's one sample, the DAC hold's half).

The lag of the chain (about 65 us in the defaults, plus the phase of the low-passes) asks for
an advance; the causal fit approximates it inside the band only, and its error there is the
part left uncompensated.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from hdd_controllers.iir import DiscreteFilter
from hdd_plant.drive import DrivePlant
from hdd_plant.electronics import lowpass
from hdd_plant.lti import zoh_integrals


def _zinv(f_hz, ts: float) -> np.ndarray:
    return np.exp(-2j * np.pi * np.atleast_1d(np.asarray(f_hz, dtype=float)) * ts)


def _discrete_response(phi: np.ndarray, gam0: np.ndarray, gam1: np.ndarray, c: np.ndarray,
                       zinv: np.ndarray) -> np.ndarray:
    """``c (z I - phi)^-1 (gam0 + gam1 z^-1)`` at each ``zinv``."""
    eye = np.eye(phi.shape[0])
    return np.array([c @ np.linalg.solve(eye / q - phi, gam0 + gam1 * q) for q in zinv])


def command_to_head(drive: dict, ts: float, f_hz) -> np.ndarray:
    """Sampled response from the DAC command of sample k [V] to the head position [m].

    Parameters
    ----------
    drive : dict
        Validated ``drive_plant`` parameters.
    ts : float
        Sample period [s].
    f_hz : array_like
        Frequencies [Hz], below Nyquist.

    Returns
    -------
    ndarray of complex
        ``P_cmd(e^{j w ts})`` [m/V]: the plant's own zero-order-hold discretization with the
        whole-sample and fractional parts of the loop delay, the DAC as a unit gain.
    """
    # the plant's own sampled model (the matrices its update steps), read at the head
    return DrivePlant(drive).loop_model(output="head").freqresp(f_hz)[:, 0, 0]


def pair_gain(accel: dict) -> float:
    """Gain [1] of the pair's combined angular acceleration per true base angular acceleration.

    Each sensor reads ``r_i (1 + e_i) theta_b''``; the pair divides the difference by the
    nominal separation, so equal gain errors pass straight through.
    """
    r_a, r_b = accel["radius_a_m"], accel["radius_b_m"]
    return (r_a * (1 + accel["gain_error_a"]) - r_b * (1 + accel["gain_error_b"])) / (r_a - r_b)


def sensor_path(accel: dict, ts: float, f_hz) -> np.ndarray:
    """Sampled response from the true base angular acceleration to ``base_accel_meas`` [1].

    Parameters
    ----------
    accel : dict
        Validated ``accel_pair`` parameters.
    ts : float
        Sample period [s].
    f_hz : array_like
        Frequencies [Hz].

    Returns
    -------
    ndarray of complex
        The pair's gain times its low-pass, discretized with a hold on the base acceleration
        samples as the sensor model steps it (so the reading of sample k sees k-1); the ADC as
        a unit gain.
    """
    lpf = lowpass(accel["lpf.freq_hz"], accel["lpf.zeta"], accel["lpf.order"])
    phi, gam = zoh_integrals(lpf.A, lpf.B, ts)
    zinv = _zinv(f_hz, ts)
    return pair_gain(accel) * _discrete_response(phi, gam[:, 0], np.zeros_like(gam[:, 0]), lpf.C[0], zinv)


def base_to_track(drive: dict, f_hz) -> np.ndarray:
    """G_bt = l_h / (j w)^2 [m/(rad/s^2)]: the track's motion per base angular acceleration,
    exact between the samples of a sinusoid."""
    w = 2 * np.pi * np.atleast_1d(np.asarray(f_hz, dtype=float))
    return -drive["actuator.l_h"] / w ** 2 + 0j


def target_response(drive: dict, accel: dict, ts: float, f_hz) -> np.ndarray:
    """The ideal feedforward ``F = G_bt / (P_cmd S)`` [V/(rad/s^2)].

    Parameters
    ----------
    drive : dict
        Validated ``drive_plant`` parameters.
    accel : dict
        Validated ``accel_pair`` parameters.
    ts : float
        Sample period [s] of the loop and the feedforward.
    f_hz : array_like
        Frequencies [Hz], between 0 and Nyquist (exclusive).

    Returns
    -------
    ndarray of complex
        The command [V] per measured base acceleration [rad/s^2] that, read at sample k and
        applied at k, cancels the base-driven PES; non-causal in general (it leads).
    """
    return base_to_track(drive, f_hz) / (command_to_head(drive, ts, f_hz) * sensor_path(accel, ts, f_hz))


# ---------------------------------------------------------------------------------------------
# the fit
#
# The band sits near z = 1 (w ts = 0.006-0.3), where the powers of z^-1 are nearly equal and a
# fit in the raw coefficients is ill-conditioned beyond order 4.  The fit is therefore done in
# the bilinear variable w = (2/ts)(1 - z^-1)/(1 + z^-1), a one-to-one map of rational functions
# of the same order (|z| < 1 <=> Re w < 0), evaluated at the exact images w = j (2/ts) tan(w ts/2)
# of the frequencies: it fits the discrete target itself, nothing is approximated.  Numerator
# and denominator are products of quadratic factors in the scaled variable w/w0, the
# denominator's coefficients kept positive (stable by construction).


def _warped(f_hz, ts: float) -> np.ndarray:
    """The bilinear variable's value [rad/s] on the unit circle at ``f_hz``."""
    return 1j * (2.0 / ts) * np.tan(np.pi * np.asarray(f_hz, dtype=float) * ts)


def _levy(s, h, weight, m, n, iterations=40):
    """Sanathanan-Koerner (iterated Levy): the equation error ``N - h D`` reweighted by the last
    ``1/|D|`` until it settles at the output error ``N/D - h``; monic ``D`` of degree ``n``."""
    cols_n = np.column_stack([s ** k for k in range(m, -1, -1)])
    cols_d = np.column_stack([-h * s ** k for k in range(n - 1, -1, -1)])
    basis = np.hstack([cols_n, cols_d])
    norm = np.linalg.norm(basis, axis=0)
    den = np.concatenate([[1.0], np.zeros(n)])
    num = np.zeros(m + 1)
    for _ in range(iterations):
        w = weight / np.abs(np.polyval(den, s))
        rows = basis * w[:, None] / norm
        rhs = h * s ** n * w
        x, *_ = np.linalg.lstsq(np.vstack([rows.real, rows.imag]), np.concatenate([rhs.real, rhs.imag]), rcond=None)
        x = x / norm
        num, den = x[:m + 1], np.concatenate([[1.0], x[m + 1:]])
    return num, den


def _quadratics(roots: np.ndarray) -> list[np.ndarray]:
    """Real monic factors of degree 2 (one of degree 1 when the count is odd) of ``roots``."""
    roots = np.asarray(roots, dtype=complex)
    cpx = [r for r in roots if r.imag > 1e-9 * max(1.0, abs(r))]
    real = sorted(r.real for r in roots if abs(r.imag) <= 1e-9 * max(1.0, abs(r)))
    out = [np.array([1.0, -2 * r.real, abs(r) ** 2]) for r in cpx]
    out += [np.poly(real[i:i + 2]).real for i in range(0, len(real), 2)]
    return out


class _Factored:
    """``k prod(num factors) / prod(den factors)``: each denominator factor written in
    ``p = s + sigma`` as ``p^2 + e^c1 p + e^c0`` (or ``p + e^c0``), so every pole has a real
    part below ``-sigma`` (a margin inside |z| = 1); the numerator's factors are free."""

    def __init__(self, m: int, n: int, sigma: float):
        self.m, self.n, self.sigma = m, n, sigma

    def split(self, x):
        m = self.m
        return x[0], x[1:1 + m], x[1 + m:]

    def polys(self, x):
        k, cn, cd = self.split(x)
        num, den = np.array([k]), np.array([1.0])
        for i in range(0, self.m - 1, 2):
            num = np.polymul(num, [1.0, cn[i], cn[i + 1]])
        if self.m % 2:
            num = np.polymul(num, [1.0, cn[-1]])
        e = np.exp(np.clip(cd, -60.0, 60.0))
        sg = self.sigma
        for i in range(0, self.n - 1, 2):
            den = np.polymul(den, [1.0, 2 * sg + e[i], sg * sg + e[i] * sg + e[i + 1]])
        if self.n % 2:
            den = np.polymul(den, [1.0, sg + e[-1]])
        return num, den

    def start(self, num, den):
        """Parameters of a given ``num/den`` (descending powers), its poles mirrored into the
        left half plane and moved left of ``-sigma`` where needed."""
        zeros, poles = np.roots(num), np.roots(den)
        re = -np.abs(poles.real)
        poles = np.minimum(re, -1.5 * self.sigma) + 1j * poles.imag
        cn = [f[1:] for f in _quadratics(zeros)] if zeros.size else []
        cd = []
        for f in _quadratics(poles - (-self.sigma)):     # factors in p = s + sigma
            cd.append(np.log(np.maximum(f[1:], 1e-12)))
        k = num[0] / den[0]
        return np.concatenate([[k], *cn, *cd])


def fit_discrete(f_hz, h, ts, order, weight=None, guard_f_hz=None, guard_mag=None, guard_weight=1.0,
                 num_order=None, min_pole_hz=2.0, max_pole_hz=5000.0, steps=8):
    """Stable ``b(z^-1)/a(z^-1)`` of ``order`` fitted to ``h`` at ``f_hz`` by weighted output error.

    Parameters
    ----------
    f_hz, h : ndarray
        Frequencies [Hz] (below Nyquist) and the complex response to fit there.
    ts : float
        Sample period [s].
    order : int
        Order of ``a`` and ``b`` in z^-1.
    weight : ndarray, optional
        Weight of the relative error ``H/h - 1`` at each frequency (default 1).
    guard_f_hz, guard_mag : ndarray or float, optional
        Frequencies [Hz] outside the band where ``|H|`` should stay below ``guard_mag``: a soft
        bound, the excess in dB penalised with ``guard_weight``.
    num_order : int, optional
        Degree of the numerator in the bilinear variable (default ``order``); each degree less
        puts a zero of ``b`` at z = -1.
    min_pole_hz : float
        Every pole's real part (in the bilinear variable) lies below ``-2 pi min_pole_hz``:
        a pole radius of at most about ``exp(-2 pi min_pole_hz ts)``.
    max_pole_hz : float
        Bound on the poles' magnitude in the bilinear variable [Hz]: a faster pole would sit
        near z = -1 and ring at Nyquist.
    steps : int
        Steps of the homotopy that gives the target's lead back (Notes).

    Returns
    -------
    b, a : ndarray
        Coefficients in z^-1, ``a[0] = 1``; every pole inside the unit circle.

    Notes
    -----
    Iterated Levy over the frequency response of the target with its low-frequency lead
    removed gives a stable start; Gauss-Newton refinements of the weighted relative output
    error (and the guard) in the factored parameters then follow the lead back in ``steps``.
    """
    from scipy import signal
    m = order if num_order is None else num_order
    n = order
    f_hz = np.asarray(f_hz, dtype=float)
    w0 = 2 * np.pi * float(np.sqrt(f_hz.min() * f_hz.max()))
    s = _warped(f_hz, ts) / w0
    w_rel = np.ones(f_hz.size) if weight is None else np.asarray(weight, dtype=float)
    model = _Factored(m, n, 2 * np.pi * min_pole_hz / w0)
    sg = _warped(guard_f_hz, ts) / w0 if guard_f_hz is not None else None
    # A target that leads is fitted best by unstable poles (an advance), and mirroring them
    # ruins the fit.  So: fit the target with its low-frequency lead taken off (nearly minimum
    # phase, a stable fit is easy), then give the lead back in steps, each fit starting from
    # the last (a homotopy), so the stable optimum is followed rather than searched for.
    omega = 2 * np.pi * f_hz
    lead_s = max(0.0, float(np.angle(h[0]) / omega[0]))
    num0, den0 = _levy(s, h * np.exp(-1j * omega * lead_s), w_rel / np.abs(h), m, n)
    x = model.start(num0, den0)

    def residual(x, target):
        num, den = model.polys(x)
        err = (np.polyval(num, s) / np.polyval(den, s) / target - 1.0) * w_rel
        parts = [err.real, err.imag]
        if sg is not None:
            excess_db = 20 * np.log10(np.abs(np.polyval(num, sg) / np.polyval(den, sg)) / guard_mag)
            parts.append(guard_weight * np.logaddexp(0.0, excess_db) / np.sqrt(sg.size))
        return np.concatenate(parts)

    fast = 2 * np.pi * max_pole_hz / w0
    lower = np.full(x.size, -np.inf)
    upper = np.full(x.size, np.inf)
    upper[1 + m:] = np.tile([np.log(2 * fast), np.log(fast ** 2)], n)[:n] if n % 2 == 0 else \
        np.concatenate([np.tile([np.log(2 * fast), np.log(fast ** 2)], n // 2), [np.log(fast)]])
    x = np.minimum(x, upper - 1e-6)
    for alpha in np.linspace(0.0, 1.0, steps + 1):
        target = h * np.exp(-1j * omega * lead_s * (1.0 - alpha))
        x = least_squares(residual, x, args=(target,), bounds=(lower, upper), method="trf", max_nfev=200,
                          x_scale="jac").x
    sol = least_squares(residual, x, args=(h,), bounds=(lower, upper), method="trf", max_nfev=500,
                        x_scale="jac")
    num, den = model.polys(sol.x)
    # back to the unscaled bilinear variable, then to z (signal.bilinear maps s = 2 fs (z-1)/(z+1))
    num = num * w0 ** -np.arange(m, -1, -1.0)
    den = den * w0 ** -np.arange(n, -1, -1.0)
    b, a = signal.bilinear(num, den, fs=1.0 / ts)
    b = np.concatenate([b, np.zeros(n + 1 - b.size)])
    return b / a[0], a / a[0]


@dataclass(frozen=True)
class CompensatedDesign:
    """A compensated feedforward: ``b(z^-1)/a(z^-1)`` [V/(rad/s^2)] at ``ts``, and how well it fits.

    Attributes
    ----------
    b, a : tuple of float
        Coefficients in z^-1, ``a[0] = 1`` (the bench's ``iir_ff.b`` and ``iir_ff.a``).
    ts : float
        Sample period [s].
    f_lo_hz, f_hi_hz : float
        The fitted band [Hz].
    max_mag_err_db, max_phase_err_deg : float
        Largest magnitude [dB] and phase [deg] error of the filter against the target in band.
    rms_mag_err_db : float
        RMS magnitude error [dB] in band.
    max_residual : float
        Largest ``|1 - H/F|`` in band: the fraction of the base-driven PES left where the fit
        is worst (1 = no better than no feedforward).
    max_pole_radius : float
        Largest pole magnitude.
    max_gain_above_band : float
        Largest ``|H|`` between the band's top and Nyquist over the target's ``|F(f_hi)|`` [1].
    """

    b: tuple
    a: tuple
    ts: float
    f_lo_hz: float
    f_hi_hz: float
    max_mag_err_db: float
    max_phase_err_deg: float
    rms_mag_err_db: float
    max_residual: float
    max_pole_radius: float
    max_gain_above_band: float

    def to_params(self) -> dict:
        """``{"b": [...], "a": [...]}`` for the bench's ``iir_ff`` node."""
        return {"b": [float(x) for x in self.b], "a": [float(x) for x in self.a]}

    def freqresp(self, f_hz) -> np.ndarray:
        """The filter's response [V/(rad/s^2)] at ``f_hz``."""
        return DiscreteFilter(self.b, self.a).freqresp(f_hz, self.ts)


def design_compensated_ff(drive: dict, accel: dict, ts: float, f_lo_hz: float = 20.0, f_hi_hz: float = 1000.0,
                          order: int = 6, points: int = 150, rolloff_hz: float = 300.0,
                          guard_db: float = 20.0, num_order: int | None = None) -> CompensatedDesign:
    """Fit a stable IIR of ``order`` to :func:`target_response` over ``f_lo_hz``-``f_hi_hz``.

    Parameters
    ----------
    drive, accel : dict
        Validated ``drive_plant`` and ``accel_pair`` parameters.
    ts : float
        Sample period [s].
    f_lo_hz, f_hi_hz : float
        The band [Hz] the fit covers.
    order : int
        Numerator and denominator order in z^-1.
    points : int
        Log-spaced frequencies of the fit.
    rolloff_hz : float
        The relative error is weighted ``1/(1 + (f/rolloff_hz)^2)``: the base-driven PES falls as
        ``1/f^2``, so an error high in the band costs little PES, while the lead asked for there
        (the low-passes' phase and the delay) is what costs gain above the band.
    guard_db : float
        Soft bound on ``|H|`` from ``f_hi_hz`` to Nyquist and from 0.5 Hz to ``f_lo_hz``, in dB
        over ``|F(f_hi_hz)|``: the
        exact inverse rises 40 dB/decade beyond the sensors' low-pass and would feed their
        noise and the shock's high frequencies to the coil.
    num_order : int, optional
        Numerator degree in the bilinear variable (:func:`fit_discrete`), default ``order``.

    Returns
    -------
    CompensatedDesign
    """
    nyquist = 0.5 / ts
    if not 0 < f_lo_hz < f_hi_hz < nyquist:
        raise ValueError(f"band {f_lo_hz}-{f_hi_hz} Hz must lie inside 0-{nyquist:g} Hz")
    f = np.geomspace(f_lo_hz, f_hi_hz, points)
    target = target_response(drive, accel, ts, f)
    weight = 1.0 / (1.0 + (f / rolloff_hz) ** 2)
    # the guard joins the band without a gap, or the fit parks a sharp resonance in the gap
    # to buy phase lead at the band's edge (seen: a pair at 1.09 kHz, |z| = 0.9994, which
    # closed an unstable loop through the coil's reaction torque on the base and the sensors);
    # below the band it keeps the sensors' offsets and drift away from the DAC
    guard_f = np.concatenate([np.geomspace(0.5, f_lo_hz, 30, endpoint=False),
                              np.geomspace(f_hi_hz, 0.98 * nyquist, 150)])
    ref_mag = float(np.abs(target[-1]))
    b, a = fit_discrete(f, target, ts, order, weight, guard_f, ref_mag * 10 ** (guard_db / 20), num_order=num_order)
    h = DiscreteFilter(b, a).freqresp(f, ts)
    ratio = h / target
    mag = 20 * np.log10(np.abs(ratio))
    above = np.abs(DiscreteFilter(b, a).freqresp(np.linspace(f_hi_hz, nyquist, 4000), ts)) / ref_mag
    return CompensatedDesign(
        tuple(float(x) for x in b), tuple(float(x) for x in a), ts, f_lo_hz, f_hi_hz,
        float(np.max(np.abs(mag))), float(np.max(np.abs(np.degrees(np.angle(ratio))))),
        float(np.sqrt(np.mean(mag ** 2))), float(np.max(np.abs(1 - ratio))),
        float(np.max(np.abs(np.roots(a)))) if len(a) > 1 else 0.0, float(np.max(above)))
