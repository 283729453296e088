"""The built-in controllers, declared the way any plugin is (registered in ``setup.py`` under the
entry-point group ``hdd_bench.controllers``).

Each compiled step takes the core's ``kernel``, the sample index and the declared inputs, and
returns the command [V]; it is the same arithmetic the core's ``step`` runs, so the direct mode's
fused loop and the nodes give the same floats.
"""
from __future__ import annotations

from hdd_common.controller import ControllerSpec, Input
from hdd_common.jit import njit

from . import designs, linear_models, schema
from .dob import DisturbanceObserver, dob_step
from .feedforward import IirFeedforward
from .fxlms import FxlmsFeedforward, fxlms_command, fxlms_weights
from .iir import tdf2_step
from .lead_lag import LeadLagServo, servo_step


@njit
def servo_kernel(servo, k, pes_adc_m):
    return servo_step(servo, pes_adc_m)


@njit
def iir_kernel(iir, k, base_accel_meas):
    b, a, z = iir
    return tdf2_step(b, a, z, base_accel_meas)


@njit
def dob_kernel(obs, k, pes_adc_m, u_servo_prev_v):
    return dob_step(obs, pes_adc_m, u_servo_prev_v)


SERVO = ControllerSpec(
    "servo", "lead-lag feedback servo G_c, bilinear at Ts (eqs. 2.19, 2.20)", schema.SERVO,
    inputs=(Input("pes_adc"),), command="u_servo",
    make_core=LeadLagServo, kernel_step=servo_kernel, in_loop=True, required=True,
    linear_model=linear_models.servo_model)

IIR_FF = ControllerSpec(
    "iir_ff", "fixed IIR acceleration feedforward (by default a 3rd-order fit to G_ref, eq. 3.1)", schema.IIR_FF,
    inputs=(Input("base_accel_meas"),), command="u_iir",
    make_core=IirFeedforward, kernel_step=iir_kernel, design=designs.design_iir_ff,
    linear_model=linear_models.iir_model)

FXLMS_FF = ControllerSpec(
    "fxlms_ff", "adaptive FIR acceleration feedforward by filtered-x LMS (eqs. 3.7, 3.10)", schema.FXLMS_FF,
    inputs=(Input("base_accel_meas"), Input("pes_adc")), command="u_fxlms",
    make_core=FxlmsFeedforward, kernel_step=fxlms_command, design=designs.design_fxlms,
    snapshots=True, kernel_snapshot=fxlms_weights, linear_model=linear_models.fxlms_model)

# the servo's command of the previous sample: the observer adds its own to make u(k-1)
DISTURBANCE_OBSERVER = ControllerSpec(
    "disturbance_observer", "PES-only disturbance observer, ZPET-like inverse, delay z^-d, Q filter (eq. 5.15)",
    schema.DISTURBANCE_OBSERVER,
    inputs=(Input("pes_adc"), Input("u_servo", lag=1)), command="u_dob",
    make_core=DisturbanceObserver, kernel_step=dob_kernel, design=designs.design_disturbance_observer,
    in_loop=True, linear_model=linear_models.disturbance_observer_model)
