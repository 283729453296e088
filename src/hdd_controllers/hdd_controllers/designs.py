"""What the bench designs for the built-in controllers before a run, from the run's own drive.

- the fixed IIR feedforward: a 3rd-order fit to G_ref (eq. 3.1);
- the disturbance observer: the nominal plant, its ZPET-like inverse and the delay d (eq. 5.15);
- the FxLMS feedforward: the a-priori estimate G_out_hat (the closed loop from the feedforward
  command to the PES, at the filter's update period) and the step size from the bound.

Each is a controller's ``design`` hook (:class:`hdd_common.controller.DesignContext`): it writes
its result into the run's parameters, so the bag records exactly what ran and a node gets
everything it needs from its own parameters.
"""
from __future__ import annotations

import numpy as np

from hdd_common.params import ConfigError

# the largest pole radius a fixed IIR feedforward may have: a fit with a lightly damped pair at
# |z| = 0.9994 (a decay time of about 1700 samples, 83 ms at 50 us) diverged through the
# reaction-torque loop
IIR_POLE_RADIUS_LIMIT = 0.999
# the pilot that sizes the FxLMS step: at most this much of the run, in windows of this length
PILOT_S = 1.0
PILOT_WINDOW_S = 0.1


def coefficients_given(params: dict, node: str) -> bool:
    """Whether a filter's ``b`` and ``a`` were given (nothing to design); half of them is refused."""
    if bool(params["b"]) != bool(params["a"]):
        raise ConfigError(f"{node}: give both b and a, or neither (then the bench designs them)")
    return bool(params["b"])


def design_iir_ff(ctx) -> None:
    """Fit the IIR feedforward to G_ref of the run's drive unless coefficients were given; either
    way, refuse a denominator with a pole too near the unit circle (:func:`check_iir_poles`)."""
    from .feedforward import design_iir
    ff = ctx.params["iir_ff"]
    if not coefficients_given(ff, "iir_ff"):
        d = design_iir(ctx.params["drive_plant"], ff["sample_time_s"], ff["fit_low_hz"], ff["fit_high_hz"])
        ff.update(d.to_params())
    check_iir_poles(ff["a"], ff["sample_time_s"], "iir_ff.a")


def check_iir_poles(a, ts: float, key: str, limit: float = IIR_POLE_RADIUS_LIMIT) -> None:
    """Refuse a denominator ``a`` (in z^-1) with a pole at |z| >= ``limit``.

    Parameters
    ----------
    a : sequence of float
        Denominator coefficients, ``a[0]`` first.
    ts : float
        Sample period [s], to name the pole's frequency [Hz].
    key : str
        The parameter the message names.
    limit : float
        Largest pole radius accepted [1].

    Raises
    ------
    ConfigError
        Naming the key, the pole's |z| and frequency, and the fix.
    """
    poles = np.roots(np.asarray(a, dtype=float)) if len(a) > 1 else np.zeros(0)
    near = poles[np.abs(poles) >= limit]
    if near.size:
        p = near[np.argmax(np.abs(near))]
        f_hz = abs(np.angle(p)) / (2 * np.pi * ts)
        why = "on or outside the unit circle: the filter is unstable" if abs(p) >= 1.0 else \
            f"within {1 - limit:g} of the unit circle: the filter rings there and can drive the loop through the " \
            "reaction torque"
        raise ConfigError(f"iir_ff: {key} has a pole at |z| = {abs(p):.6g} ({f_hz:.1f} Hz at Ts = {ts * 1e6:g} us), "
                          f"{why}; allowed: all poles at |z| < {limit:g}. Damp that pole (move it inward), or "
                          "leave b and a empty and the bench fits G_ref (hdd-bench iir-design)")


def observer_design(params: dict[str, dict]):
    """The :class:`hdd_controllers.dob.ObserverDesign` of a run's drive and observer keys."""
    from .dob import design_observer
    p = params["disturbance_observer"]
    try:
        return design_observer(params["drive_plant"], p["sample_time_s"], p["extra_delay_s"],
                               p["delay_includes_hold"], p["cancel_radius"])
    except ValueError as exc:
        raise ConfigError(str(exc)) from None


def design_disturbance_observer(ctx) -> None:
    """Fill the observer's inverse and delay unless given."""
    p = ctx.params["disturbance_observer"]
    if p["inverse.b"] and p["inverse.a"] and p["delay_samples"] > 0:
        return
    if p["inverse.b"] or p["inverse.a"] or p["delay_samples"]:
        raise ConfigError("disturbance_observer: give inverse.b, inverse.a and delay_samples together, "
                          "or none of them (then the bench designs them)")
    p.update(observer_design(ctx.params).to_params(p["alignment_extra_samples"]))


def design_fxlms(ctx) -> None:
    """Fill G_out_hat, the step size and the starting weights of a run's FxLMS feedforward.

    ``ctx.load_weights(ref)`` turns ``weights_from`` into weights; a reference it cannot resolve
    yet (a campaign run that has not run) is left for the campaign, which loads it just before
    the run.  G_out_hat is the run's closed loop with its in-loop controllers (``g_out_hat.model:
    active``) or with the servo alone.  The step bound comes from a feedback-only pilot of the
    run's profile: the measured base acceleration filtered by G_out_hat is the regressor.
    """
    from .fxlms import step_bound, update_every
    params = ctx.params
    p = params["fxlms_ff"]
    try:
        every = update_every(p["sample_time_s"], p["update_period_s"])
    except ValueError as exc:
        raise ConfigError(str(exc)) from None
    if p["weights"] and len(p["weights"]) != p["taps"]:
        raise ConfigError(f"fxlms_ff: {len(p['weights'])} weights given for taps = {p['taps']}")
    if p["weights_from"]:
        w = ctx.load_weights(p["weights_from"])
        if w is None:
            ctx.defer("fxlms_ff", f"its weights come from campaign run {p['weights_from']}")
        else:
            if len(w) != p["taps"]:
                raise ConfigError(f"fxlms_ff.weights_from = {p['weights_from']}: {len(w)} weights, but taps = "
                                  f"{p['taps']}; train with the same taps")
            p["weights"] = [float(v) for v in w]
    if p["mode"] == "frozen" and not p["weights"] and not p["weights_from"]:
        raise ConfigError("fxlms_ff: mode frozen needs trained weights: set fxlms_ff.weights_from to a training "
                          "run's bag (e.g. hdd-bench run --profile train --controllers fxlmsad --out bags/train, "
                          "then --set fxlms_ff.weights_from=bags/train/train_fxlmsad)")
    if not p["g_out_hat.impulse"]:
        loop = ctx.loop_controllers() if p["g_out_hat.model"] == "active" else ("servo",)
        h = ctx.closed_loop_impulse(loop, every, p["g_out_hat.length_s"])
        p["g_out_hat.impulse"] = [float(v) for v in h]
    if p["mode"] == "adapt" and p["step_bound"] == 0.0:
        from scipy import signal
        pilot = ctx.pilot(("servo",), PILOT_S)
        xf = signal.lfilter(np.asarray(p["g_out_hat.impulse"]), [1.0], pilot["base_accel_meas"][::every])
        win = max(1, int(round(PILOT_WINDOW_S / (every * p["sample_time_s"]))))
        try:
            p["step_bound"] = step_bound(xf, p["taps"], win)
        except ValueError:
            if p["mu"] == 0.0:
                raise ConfigError(f"run {ctx.run_id}: the profile gives the FxLMS no reference signal; "
                                  "give fxlms_ff.mu") from None
            return
        if p["mu"] == 0.0:
            p["mu"] = p["step_fraction"] * p["step_bound"]
        elif p["mu"] > p["step_bound"] and not params["bench"]["allow_unstable"]:
            raise ConfigError(f"fxlms_ff: mu = {p['mu']:g} is above this run's stability bound "
                              f"1/((L+1) mean(xf^2)) = {p['step_bound']:.4g} V^2/(m^2 (rad/s^2)^2); allowed: > 0 "
                              f"and <= {p['step_bound']:.4g}, or leave mu at 0 and set step_fraction (<= 1); "
                              "bench.allow_unstable: true runs it anyway")
