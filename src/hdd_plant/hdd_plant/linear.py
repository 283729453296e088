"""The drive's and the sensors' linear discrete models, for the loop analysis.

The same discretization the simulated blocks run (:class:`hdd_plant.drive.DrivePlant`,
:class:`hdd_plant.accelerometer.AccelerometerPair`), with the converters at unit gain and no
noise, and with the plant's every input and output at once:

- the plant: inputs ``dac_v`` [V] (the DAC output, after the delay line and the fractional
  delay), ``table_accel`` [rad/s^2] (held over the sample), ``runout_m`` [m] (the track's runout
  of sample k, in the track position from sample k+1 on, as the shaker drives it); outputs at
  sample k ``pes``, ``track``, ``head`` [m], ``base_accel`` [rad/s^2], ``force`` [N]; no
  feedthrough (the outputs of k depend on the inputs up to k-1);
- the accelerometer pair: input ``base_accel`` [rad/s^2]; outputs ``accel_a``, ``accel_b``
  [m/s^2] and ``base_accel_meas`` [rad/s^2], from the base motion up to k-1.
"""
from __future__ import annotations

import numpy as np

from hdd_common.memo import DesignMemo, params_key

from .drive import ACCEL_BASE, FORCE, THETA_BASE, X_HEAD, analog_model, delay_split, with_dac_delay_line
from .electronics import lowpass
from .lti import StateSpace, zoh_integrals, zoh_with_delay

PLANT_INPUTS = ("dac_v", "table_accel", "runout_m")
PLANT_OUTPUTS = ("pes", "track", "head", "base_accel", "force")
SENSOR_INPUTS = ("base_accel",)
SENSOR_OUTPUTS = ("accel_a", "accel_b", "base_accel_meas")
TABLE_STATES = 2        # the table's angle and rate: the last two states of the analog model


def plant_model(p: dict, table: bool = True, plant=None) -> StateSpace:
    """The drive plant of validated ``drive_plant`` parameters ``p`` as one discrete system
    (inputs :data:`PLANT_INPUTS`, outputs :data:`PLANT_OUTPUTS`).

    ``table=False`` leaves out the table's two integrator states: nothing but the table's own
    acceleration drives them, so their double pole at z = 1 is the shaker's, not the loop's
    (the closed loop's poles are those of this model's loop and these two).  Without them the
    track is the base's deflection on its mounts alone, so the responses to ``table_accel`` of
    the two models differ; for a disturbance response keep them.

    States: the analog states, the delay line ``v[k-1] ... v[k-d-1]`` and the runout held from
    the previous sample.

    ``plant``: the :class:`hdd_plant.drive.DrivePlant` of ``p`` if one is at hand: its
    discretization is this model's (the same matrices, not computed again).
    """
    ts = p["sample_time_s"]
    if plant is not None:
        analog, d, full = plant.analog, plant.whole_delay, plant.analog.n_states
        m = plant.update_matrix
        phi, g0, g1, ga = m[:, :full], m[:, full:full + 1], m[:, full + 1:full + 2], m[:, full + 2:full + 3]
    else:
        analog = analog_model(p)
        d, frac = delay_split(p)
        phi, g0, g1 = zoh_with_delay(analog.A, analog.B[:, :1], ts, frac)
        _, ga, _ = zoh_with_delay(analog.A, analog.B[:, 1:], ts, 0.0)
    n = analog.n_states - (0 if table else TABLE_STATES)
    phi, g0, g1, ga = phi[:n, :n], g0[:n], g1[:n], ga[:n]
    loop_a, loop_b = with_dac_delay_line(phi, g0, g1, d)
    size = loop_a.shape[0] + 1            # and the runout of the previous sample
    A = np.zeros((size, size))
    B = np.zeros((size, 3))
    A[:-1, :-1] = loop_a
    B[:-1, :1] = loop_b
    B[:n, 1:2] = ga
    B[size - 1, 2] = 1.0
    c = analog.C[:, :n]
    l_h = p["actuator.l_h"]
    C = np.zeros((len(PLANT_OUTPUTS), size))
    track = l_h * c[THETA_BASE]
    C[0, :n] = c[X_HEAD] - track
    C[0, size - 1] = -1.0
    C[1, :n] = track
    C[1, size - 1] = 1.0
    C[2, :n] = c[X_HEAD]
    C[3, :n] = c[ACCEL_BASE]
    C[4, :n] = c[FORCE]
    return StateSpace(A, B, C, np.zeros((len(PLANT_OUTPUTS), 3)), ts)


SENSOR_MODELS = DesignMemo("accelerometer pair model")


def accel_pair_model(p: dict) -> StateSpace:
    """The accelerometer pair of validated ``accel_pair`` parameters (input
    :data:`SENSOR_INPUTS`, outputs :data:`SENSOR_OUTPUTS`): each sensor's low-pass on its gain
    ``r_i (1 + gain_error_i)`` times the base acceleration, read before it takes this sample's.
    Made once per process for the same parameters (a population's drives share their sensors);
    read-only."""
    return SENSOR_MODELS.get(params_key(p), lambda: _accel_pair_model(p))


def _accel_pair_model(p: dict) -> StateSpace:
    ts = p["sample_time_s"]
    r = np.array([p["radius_a_m"], p["radius_b_m"]])
    gains = r * (1.0 + np.array([p["gain_error_a"], p["gain_error_b"]]))
    lpf = lowpass(p["lpf.freq_hz"], p["lpf.zeta"], p["lpf.order"])
    phi, gam = zoh_integrals(lpf.A, lpf.B, ts)
    m = lpf.n_states
    A = np.kron(np.eye(2), phi)
    B = np.vstack([gam * gains[0], gam * gains[1]])
    C = np.zeros((3, 2 * m))
    C[0, :m] = lpf.C[0]
    C[1, m:] = lpf.C[0]
    C[2] = (C[0] - C[1]) / (r[0] - r[1])
    return StateSpace(A, B, C, np.zeros((3, 1)), ts)
