"""What the bench designs for a run before it starts, from the run's own drive and loop.

- the fixed IIR feedforward: a 3rd-order fit to G_ref (eq. 3.1);
- the disturbance observer: the nominal plant, its ZPET-like inverse and the delay d;
- the FxLMS feedforward: the a-priori estimate G_out_hat (the closed loop from the feedforward
  command to the PES, at the filter's update period) and the step size from the bound.

Each result is written into the run's parameters, so the bag records exactly what ran and a
node gets everything it needs from its own parameters.
"""
from __future__ import annotations

import numpy as np

from hdd_plant.params import ConfigError

# the pilot that sizes the FxLMS step: at most this much of the run, in windows of this length
PILOT_S = 1.0
PILOT_WINDOW_S = 0.1


def design_feedforward(params: dict[str, dict]) -> None:
    """Fit the IIR feedforward to G_ref of the run's drive unless coefficients were given."""
    ff = params["iir_ff"]
    if ff["b"] and ff["a"]:
        return
    if bool(ff["b"]) != bool(ff["a"]):
        raise ConfigError("iir_ff: give both b and a, or neither (then the bench designs them)")
    from hdd_controllers.feedforward import design_iir
    d = design_iir(params["drive_plant"], ff["sample_time_s"], ff["fit_low_hz"], ff["fit_high_hz"])
    ff.update(d.to_params())


def observer_design(params: dict[str, dict]):
    """The :class:`hdd_controllers.dob.ObserverDesign` of the run's drive and observer keys."""
    from hdd_controllers.dob import design_observer
    p = params["disturbance_observer"]
    try:
        return design_observer(params["drive_plant"], p["sample_time_s"], p["extra_delay_s"],
                               p["delay_includes_hold"], p["cancel_radius"])
    except ValueError as exc:
        raise ConfigError(str(exc)) from None


def design_disturbance_observer(params: dict[str, dict]) -> None:
    """Fill the observer's inverse and delay unless given."""
    p = params["disturbance_observer"]
    if p["inverse.b"] and p["inverse.a"] and p["delay_samples"] > 0:
        return
    if p["inverse.b"] or p["inverse.a"] or p["delay_samples"]:
        raise ConfigError("disturbance_observer: give inverse.b, inverse.a and delay_samples together, "
                          "or none of them (then the bench designs them)")
    p.update(observer_design(params).to_params())


def _linear(params: dict[str, dict]) -> dict[str, dict]:
    """The run's parameters with the converters ideal and the PES noise off (a linear loop)."""
    lin = {k: dict(v) for k, v in params.items()}
    lin["drive_plant"].update({"adc.quantize": False, "dac.quantize": False, "pes.noise_rms_m": 0.0})
    return lin


def g_out_impulse(params: dict[str, dict], controllers, update_every: int, length_s: float) -> np.ndarray:
    """G_out_hat as an impulse response at the update period [m/V]: the PES answer to a command
    pulse held over one update period, sampled every ``update_every`` base samples.

    It comes from the run's own cores in a linear loop (ideal converters, no noise, no
    excitation), so it is the actual closed loop of eq. (3.2) for whichever feedback
    controllers are active, with every delay and mode of the plant model.
    """
    from .config import RunConfig
    from .direct import Cores, simulate_block
    lin = _linear(params)
    cset = "dob" if "disturbance_observer" in controllers else "fb"
    cores = Cores(RunConfig("g_out_hat", "sine100", cset, lin))
    ts = lin["drive_plant"]["sample_time_s"]
    n_slow = max(2, int(round(length_s / (update_every * ts))))
    pulse = 1e-3       # V; small enough that nothing clips
    # the pulse enters at the DAC output (the plant-input path of the direct loop); with ideal
    # converters that is the command sum itself
    exc = np.zeros(n_slow * update_every)
    exc[:update_every] = pulse
    names = ("pes_adc", "pes", "track", "base_accel", "force", "accel_a", "accel_b", "base_accel_meas",
             "u_servo", "u_cmd", "dac_v", "u_dob")
    out = {k: np.zeros(exc.size) for k in names}
    simulate_block(cores, exc, "plant_input", out)
    h = out["pes"][::update_every] / pulse
    return h


def regressor_power(run, h: np.ndarray, update_every: int) -> float:
    """Largest mean-square filtered reference mean(xf^2) of any window of a feedback-only pilot.

    The pilot simulates the run's profile, drive and sensors with the servo alone for up to
    ``PILOT_S``; the measured base acceleration, taken every update period and filtered by
    ``h``, is the FxLMS regressor.  The largest window power gives the tightest bound.
    """
    from scipy import signal

    from .config import RunConfig
    from .direct import Cores, simulate_block
    pilot = RunConfig(run.run_id + ".pilot", run.profile, "fb", {k: dict(v) for k, v in run.params.items()})
    cores = Cores(pilot)
    target = pilot.params["shaker"]["profile.target"]
    n = int(round(min(PILOT_S, run.bench["duration_s"]) / run.ts))
    names = ("pes_adc", "pes", "track", "base_accel", "force", "accel_a", "accel_b", "base_accel_meas",
             "u_servo", "u_cmd", "dac_v")
    out = {s: np.zeros(n) for s in names}
    simulate_block(cores, cores.shaker.block(n), target, out)
    x = out["base_accel_meas"][::update_every]
    xf = signal.lfilter(h, [1.0], x)
    win = max(1, int(round(PILOT_WINDOW_S / (update_every * run.ts))))
    powers = [np.mean(xf[i:i + win] ** 2) for i in range(0, max(1, xf.size - win + 1), win)]
    return float(max(powers))


def design_fxlms(run, weights_loader=None) -> None:
    """Fill G_out_hat, the step size and the starting weights of a run's FxLMS feedforward.

    ``weights_loader(ref)`` turns ``weights_from`` into weights; a reference it cannot resolve
    yet (a campaign run that has not run) is left for the campaign, which loads it just
    before the run.
    """
    params = run.params
    p = params["fxlms_ff"]
    every = p["update_period_s"] / p["sample_time_s"]
    if abs(every - round(every)) > 1e-6 or round(every) < 1:
        raise ConfigError(f"fxlms_ff: update_period_s = {p['update_period_s']} s is not a whole number of base "
                          f"periods ({p['sample_time_s']} s); use a multiple such as {2 * p['sample_time_s']:g}")
    every = int(round(every))
    if p["weights"] and len(p["weights"]) != p["taps"]:
        raise ConfigError(f"fxlms_ff: {len(p['weights'])} weights given for taps = {p['taps']}")
    if p["weights_from"] and weights_loader is not None:
        w = weights_loader(p["weights_from"])
        if w is not None:
            if len(w) != p["taps"]:
                raise ConfigError(f"fxlms_ff.weights_from = {p['weights_from']}: {len(w)} weights, but taps = "
                                  f"{p['taps']}; train with the same taps")
            p["weights"] = [float(v) for v in w]
    if p["mode"] == "frozen" and not p["weights"] and not p["weights_from"]:
        raise ConfigError("fxlms_ff: mode frozen needs trained weights: set fxlms_ff.weights_from to a training "
                          "run's bag (e.g. hdd-bench run --profile train --controllers fxlmsad --out bags/train, "
                          "then --set fxlms_ff.weights_from=bags/train/train_fxlmsad)")
    if not p["g_out_hat.impulse"]:
        loop = run.controllers if p["g_out_hat.model"] == "active" else ("servo",)
        p["g_out_hat.impulse"] = [float(v) for v in g_out_impulse(params, loop, every, p["g_out_hat.length_s"])]
    if p["mode"] == "adapt" and p["step_bound"] == 0.0:
        h = np.asarray(p["g_out_hat.impulse"])
        power = regressor_power(run, h, every)
        if power <= 0:
            if p["mu"] == 0.0:
                raise ConfigError(f"run {run.run_id}: the profile gives the FxLMS no reference signal; "
                                  "give fxlms_ff.mu")
            return
        p["step_bound"] = 1.0 / (p["taps"] * power)
        if p["mu"] == 0.0:
            p["mu"] = p["step_fraction"] * p["step_bound"]
        elif p["mu"] > p["step_bound"] and not params["bench"]["allow_unstable"]:
            raise ConfigError(f"fxlms_ff: mu = {p['mu']:g} is above this run's stability bound "
                              f"1/((L+1) mean(xf^2)) = {p['step_bound']:.4g} V^2/(m^2 (rad/s^2)^2); allowed: > 0 "
                              f"and <= {p['step_bound']:.4g}, or leave mu at 0 and set step_fraction (<= 1); "
                              "bench.allow_unstable: true runs it anyway")


def linear_loop_decays(params: dict[str, dict], controllers, seconds: float = 0.2) -> tuple[bool, float]:
    """Whether the run's loop, linearized, is stable: its impulse response must die out.

    Returns ``(stable, ratio)``, ratio = the largest |response| in the last tenth of ``seconds``
    over the largest overall (a stable loop here decays by many decades in 0.2 s).
    """
    h = np.abs(g_out_impulse(params, controllers, 1, seconds))
    tail = h[int(0.9 * h.size):]
    ratio = float(np.max(tail) / np.max(h)) if np.max(h) > 0 else 0.0
    return bool(np.isfinite(ratio) and ratio < 1e-3), ratio
