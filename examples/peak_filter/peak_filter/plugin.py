"""The declaration the bench loads (entry point ``hdd_bench.controllers: peak_filter``): what the
controller reads, what it publishes, its parameters, its core, its compiled step, its design and
its linear model."""
from __future__ import annotations

import math

from hdd_common.controller import ControllerSpec, Input
from hdd_common.params import ConfigError, Param, Schema

from .core import PeakFilter, peak_filter_step
from .design import centre_frequency, check_band, filter_coefficients, phase_match, target_response

SCHEMA = Schema("peak_filter", "peak filter beside the servo: more loop gain in a narrow band around f0", (
    Param("sample_time_s", "float", 50e-6, "s", "sample period (set by the bench to Ts)", min=1e-6, max=1e-3),
    Param("freq_hz", "float", 100.0, "Hz", "centre frequency f0; with freq_from_profile the design hook sets it "
          "from the run's profile (a sine's profile.freq_hz, a runout's profile.spindle_hz)", min=0, min_open=True),
    Param("freq_from_profile", "bool", True, "", "take f0 from the run's profile when it has one frequency; "
          "false: always freq_hz"),
    Param("gain_db", "float", 20.0, "dB", "the feedback at f0 becomes the servo's times 10^(gain_db/20): "
          "the PES at f0 drops by about as much (0: the filter does nothing)", min=0),
    Param("width_hz", "float", 5.0, "Hz", "-3 dB width of the band-pass around f0", min=0, min_open=True),
    Param("alpha", "float", 0.0, "V/m", "F = BP (alpha + beta z^-1): filled by the design hook so that "
          "F(f0) = (10^(gain_db/20) - 1) C(f0); leave it unset"),
    Param("beta", "float", 0.0, "V/m", "see alpha: the phase match at f0, filled by the design hook"),
))


def design(ctx) -> None:
    """Set f0 from the run's profile (unless ``freq_from_profile`` is false) and match alpha and
    beta to the run's own servo at f0.

    Raises
    ------
    ConfigError
        For f0 at or above Nyquist, a width not below f0, or alpha and beta given with values
        other than the design's.
    """
    p = ctx.params["peak_filter"]
    ts = p["sample_time_s"]
    f0, where = centre_frequency(ctx.params["shaker"], p)
    check_band(f0, p["width_hz"], ts, where)
    alpha, beta = phase_match(target_response(ctx.params["servo"], f0, p["gain_db"]), f0, ts)
    given = (p["alpha"], p["beta"])
    if given != (0.0, 0.0) and not all(math.isclose(x, y, rel_tol=1e-9) for x, y in zip(given, (alpha, beta))):
        # the same parameters designed again (a bag's recorded values) give the same numbers; others
        # would be silently replaced
        raise ConfigError(f"peak_filter: alpha = {given[0]!r}, beta = {given[1]!r} V/m: these are designed from "
                          f"gain_db and the servo at f0 ({alpha!r}, {beta!r} here); remove them and set "
                          "peak_filter.gain_db instead")
    p.update(freq_hz=f0, alpha=alpha, beta=beta)


def linear_model(params: dict) -> dict:
    """``{"pes_adc": (b, a)}``: the command's response to the PES reading, F(z) [V/m], from the
    designed parameters (the core steps exactly these coefficients)."""
    return {"pes_adc": filter_coefficients(params["freq_hz"], params["width_hz"], params["alpha"], params["beta"],
                                           params["sample_time_s"])}


CONTROLLER = ControllerSpec(
    "peak_filter", "PES-driven peak filter: the servo's feedback times 10^(gain_db/20) in a band around f0",
    SCHEMA, inputs=(Input("pes_adc"),), command="u_pf",
    make_core=PeakFilter, kernel_step=peak_filter_step, design=design, in_loop=True,
    linear_model=linear_model)
