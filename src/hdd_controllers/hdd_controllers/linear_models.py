"""The built-in controllers' linear models, as their declarations give them to the bench.

Each function takes the controller's validated (and designed) parameters and returns
``{input signal: (b, a)}``: the command's response [V per unit of the input] to each declared
input *as the core's step gets it* (the bench adds the input's lag), as coefficient arrays in
ascending powers of z^-1 (``scipy.signal.lfilter``'s convention).  Paths that share their poles
are given over one common denominator, so the bench realizes those poles once (a pole realized
twice, once per input, could not be moved by the feedback and would show as a closed-loop pole).
"""
from __future__ import annotations

import numpy as np

from .dob import q_filter
from .fxlms import update_every
from .lead_lag import lead_lag_tustin


def servo_model(params: dict) -> dict:
    """The lead-lag servo: ``u = K G_c(z) pes_adc`` (eqs. 2.19, 2.20) [V/m]."""
    b, a = lead_lag_tustin(params["lead_lag.zeros_hz"], params["lead_lag.poles_hz"], params["sample_time_s"])
    gain = params["gain_scale"] * params["k_1"] * params["loopgain"] * params["pes_gain_v_per_m"]
    return {"pes_adc": (gain * np.asarray(b, dtype=float), np.asarray(a, dtype=float))}


def iir_model(params: dict) -> dict:
    """The fixed IIR feedforward: ``u = (b / a) base_accel_meas`` [V/(rad/s^2)]."""
    return {"base_accel_meas": (np.asarray(params["b"], dtype=float), np.asarray(params["a"], dtype=float))}


def fxlms_model(params: dict) -> dict:
    """The FxLMS feedforward at its present weights, as a base-rate LTI system.

    Every ``N = update_period_s / sample_time_s`` base samples the FIR takes the measured base
    acceleration and its command is held for N samples: ``u(k) = sum_i w_i x(N floor(k/N) - N i)``.
    That is periodically time-varying; its response at the frequency of an input sine is
    ``(1/N) sum_j z^-j  W(z^N)`` (the hold's average times the FIR on the slow grid), which is
    the model given here.  The images it also makes, at multiples of the slow rate +- f, are left
    out.  The PES only adapts the weights: while adapting the model is that of the weights of
    the moment, and the PES path is zero.
    """
    every = update_every(params["sample_time_s"], params["update_period_s"])
    w = np.asarray(params["weights"] or np.zeros(params["taps"]), dtype=float)
    fir = np.zeros(every * (w.size - 1) + 1)
    fir[::every] = w
    hold = np.full(every, 1.0 / every)
    return {"base_accel_meas": (np.convolve(hold, fir), np.array([1.0]))}


def disturbance_observer_model(params: dict) -> dict:
    """The observer of :func:`hdd_controllers.dob.dob_step`, from ``pes_adc`` and ``u_servo[k-1]``.

    ``u_dob = -Q (G_inv pes - z^-d (u_servo + u_dob))`` gives, with ``u_servo[k-1] = z^-1 u_servo``::

        u_dob = [-Q G_inv pes + Q z^-(d-1) u_servo[k-1]] / (1 - Q z^-d)

    over the common denominator ``A_inv (a_Q - b_Q z^-d)``.  ``1 - Q z^-d`` vanishes at z = 1:
    the observer's integrator, which the servo's feedback moves inside the unit circle.
    """
    qb, qa = q_filter(params["q_cutoff_hz"], params["sample_time_s"])
    ib = np.asarray(params["inverse.b"], dtype=float)
    ia = np.asarray(params["inverse.a"], dtype=float)
    d = int(params["delay_samples"])
    delayed_q = np.concatenate([np.zeros(d), qb])
    one_minus = np.zeros(max(qa.size, delayed_q.size))
    one_minus[:qa.size] += qa
    one_minus[:delayed_q.size] -= delayed_q
    den = np.convolve(ia, one_minus)
    from_pes = -np.convolve(qb, ib)
    from_servo = np.convolve(np.concatenate([np.zeros(d - 1), qb]), ia)
    return {"pes_adc": (from_pes, den), "u_servo": (from_servo, den)}
