"""The declaration the bench loads (entry point ``hdd_bench.controllers: comp_ff``): what the
controller reads, what it publishes, its parameters, its core, its compiled step and its design."""
import functools
import json

from hdd_common.controller import ControllerSpec, Input
from hdd_common.params import ConfigError, Param, Schema
from hdd_controllers.designs import coefficients_given

from .core import CompensatedFeedforward, comp_ff_step
from .design import design_compensated_ff

SCHEMA = Schema("comp_ff", "IIR acceleration feedforward fitted to the whole path from base acceleration to PES", (
    Param("sample_time_s", "float", 50e-6, "s", "sample period (set by the bench to Ts)", min=1e-6, max=1e-3),
    Param("b", "float_list", [], "V/(rad/s^2)", "numerator in z^-1; empty = designed from the run's drive and sensors"),
    Param("a", "float_list", [], "1", "denominator in z^-1 (a[0] = 1); empty = designed with b"),
    Param("fit_low_hz", "float", 20.0, "Hz", "low end of the fitted band (the sensors are usable from 20 Hz)",
          min=0, min_open=True),
    Param("fit_high_hz", "float", 1000.0, "Hz", "high end of the fitted band (the sensors' 1 kHz low-pass)",
          min=0, min_open=True),
    Param("order", "int", 6, "1", "order of the fitted IIR", min=1, max=12),
))


def design(ctx) -> None:
    """Fit b/a to the run's own drive and accelerometer parameters unless they were given."""
    p = ctx.params["comp_ff"]
    if coefficients_given(p, "comp_ff"):
        return
    if p["fit_low_hz"] >= p["fit_high_hz"]:
        raise ConfigError(f"comp_ff: fit_low_hz = {p['fit_low_hz']} Hz must lie below fit_high_hz = "
                          f"{p['fit_high_hz']} Hz")
    p.update(_designed(json.dumps([ctx.params["drive_plant"], ctx.params["accel_pair"], p["sample_time_s"],
                                   p["fit_low_hz"], p["fit_high_hz"], p["order"]], sort_keys=True)))


@functools.lru_cache(maxsize=16)
def _designed(key: str) -> dict:
    # the fit takes seconds and a campaign designs every run: the same drive gets the same filter
    drive, accel, ts, f_lo, f_hi, order = json.loads(key)
    return design_compensated_ff(drive, accel, ts, f_lo, f_hi, order=order).to_params()


def linear_model(params: dict) -> dict:
    """The filter itself: the command per measured base acceleration, b / a in z^-1."""
    return {"base_accel_meas": (params["b"], params["a"])}


CONTROLLER = ControllerSpec(
    "comp_ff", "IIR feedforward compensating the sensors' low-pass and gain, the VCM low-pass and the loop delay",
    SCHEMA, inputs=(Input("base_accel_meas"),), command="u_comp",
    make_core=CompensatedFeedforward, kernel_step=comp_ff_step, design=design, linear_model=linear_model)
