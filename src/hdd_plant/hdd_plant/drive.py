"""The drive plant: a discrete-time block from control voltage and table motion to PES.

The analog chain (VCM low-pass, notches, amplifier, actuator G_Fh, base on
its shock mounts with the coil's reaction torque, the shaker table) is one
continuous linear system, discretized exactly with a zero-order hold and the
loop's fractional delay (modified z-transform).  Around it sit the memoryless
parts: DAC, PES noise and ADC.

Timing (the lockstep of :mod:`hdd_common.wiring`): :meth:`DrivePlant.output` at sample k
depends on control inputs up to k-1 only; :meth:`DrivePlant.update` takes the
control of sample k and advances to k+1.

Inputs
    ``u_cmd`` [V]     sum of the active controllers' commands, before the DAC
    ``table_accel``   shaker-table angular acceleration [rad/s^2], held over the sample
    ``injection`` [V] signal added at the DAC output (plant-input frequency response)
    ``runout`` [m]    the track's repeatable runout; that of sample k is in the track of k+1,
                      ``track[k+1] = l_h theta_base[k+1] + runout[k]``, as the table
                      acceleration of k first shows in the outputs of k+1
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from hdd_common.jit import njit, precompile
from hdd_common.lanes import LANES, lane_blocks, matvec_lanes
from hdd_common.memo import DesignMemo, subset_key
from hdd_common.wiring import EXCITATIONS, summation_order

from .actuator import ActuatorParams, actuator_ss
from .electronics import Converter, convert_v, lowpass, notch_bank
from .lti import StateSpace, gain, series, zoh_with_delay
from .noise import NoiseStream


def actuator_params(p: dict) -> ActuatorParams:
    """ActuatorParams from a validated ``drive_plant`` parameter dict."""
    s = p["actuator.arm_mode_scale"]
    keys = ("l_h", "l_c", "l_gy", "m_h", "b_h", "k_h", "m_g", "J_g", "beta_r", "b_r", "k_r")
    return ActuatorParams(**{k: p[f"actuator.{k}"] for k in keys},
                          m_s=p["actuator.m_s"] * s, b_s=p["actuator.b_s"] * s, k_s=p["actuator.k_s"] * s,
                          reading=p["actuator.reading"])


# the parameters the force chain is made of: its design is kept by them (FORCE_CHAINS), so the
# drives of a population, which share their electronics, share it
FORCE_CHAIN_KEYS = ("amp.", "vcm_lpf.", "notch.")
FORCE_CHAINS = DesignMemo("force chain")


def force_chain(p: dict) -> StateSpace:
    """DAC output voltage [V] to coil force [N]: K_2 K_3, VCM LPF, notches, K_a K_F (made once per
    process for the same :data:`FORCE_CHAIN_KEYS` values; read-only)."""
    return FORCE_CHAINS.get(subset_key(p, FORCE_CHAIN_KEYS), lambda: series(
        gain(p["amp.k_2"] * p["amp.k_3"]),
        lowpass(p["vcm_lpf.freq_hz"], p["vcm_lpf.zeta"], p["vcm_lpf.order"]),
        notch_bank(p["notch.freqs_hz"], p["notch.zeta"]),
        gain(p["amp.k_a"] * p["amp.k_f"])))


# output rows of the analog model
X_HEAD, THETA_BASE, ACCEL_BASE, FORCE = range(4)


def analog_model(p: dict) -> StateSpace:
    """Continuous model, inputs ``[v_dac V, table_accel rad/s^2]``.

    Outputs ``[x_h m, theta_base rad, theta_base'' rad/s^2, F_c N]``.  The base
    obeys ``J_d theta_b'' = -b_sm (theta_b' - theta_s') - k_sm (theta_b - theta_s)
    - l_c F_c`` (eq. 2.17; the reaction torque opposes the torque on the arm),
    written in the mount deflection ``z = theta_b - theta_s`` so the table's
    acceleration is the input.
    """
    chain = force_chain(p)
    act = actuator_ss(actuator_params(p))
    j, b, k = p["base.J_d"], p["base.b_sm"], p["base.k_sm"]
    r = p["actuator.l_c"] / j if p["base.reaction_torque"] else 0.0
    if np.any(chain.D):
        raise AssertionError("force chain must be strictly proper (the VCM low-pass sees to that)")
    n1, n2 = chain.n_states, act.n_states
    n = n1 + n2 + 4
    A = np.zeros((n, n))
    B = np.zeros((n, 2))
    C = np.zeros((4, n))
    i_act, i_base, i_table = n1, n1 + n2, n1 + n2 + 2
    A[:n1, :n1] = chain.A
    B[:n1, :1] = chain.B
    A[i_act:i_base, :n1] = act.B @ chain.C
    A[i_act:i_base, i_act:i_base] = act.A
    # base: z' = z_dot ; z_dot' = -(k/J) z - (b/J) z_dot - (l_c/J) F - theta_s''
    A[i_base, i_base + 1] = 1.0
    A[i_base + 1, i_base] = -k / j
    A[i_base + 1, i_base + 1] = -b / j
    A[i_base + 1, :n1] = -r * chain.C[0]
    B[i_base + 1, 1] = -1.0
    # table: theta_s' = omega_s ; omega_s' = table accel
    A[i_table, i_table + 1] = 1.0
    B[i_table + 1, 1] = 1.0
    C[X_HEAD, i_act:i_base] = act.C[0]
    C[THETA_BASE, i_base] = 1.0
    C[THETA_BASE, i_table] = 1.0
    C[ACCEL_BASE, i_base] = -k / j
    C[ACCEL_BASE, i_base + 1] = -b / j
    C[ACCEL_BASE, :n1] = -r * chain.C[0]
    C[FORCE, :n1] = chain.C[0]
    return StateSpace(A, B, C, np.zeros((4, 2)))


@dataclass
class PlantOutput:
    """What the plant emits at one sample (SI units)."""

    pes_adc_m: float       # PES as read by the servo ADC (noise, quantization, clipping)
    pes_true_m: float      # head-to-track error x_h - x_t
    track_m: float         # track position x_t = l_h theta_base
    base_accel: float      # base angular acceleration [rad/s^2]
    force_n: float         # coil force [N]


def sum_commands(commands: dict[str, float]) -> float:
    """The DAC command: the active controllers' contributions [V], summed in the wiring's order
    (:func:`hdd_common.wiring.summation_order`) so every execution mode adds the same floats in the
    same order."""
    u = 0.0
    for name in summation_order(commands):
        u += commands[name]
    return u


def dac_update_delay_s(p: dict) -> float:
    """Time from a PES sample to the DAC update it causes [s] (the delay split)."""
    delay = p["loop.delay_s"]
    if p["loop.delay_includes_hold"]:
        delay -= 0.5 * p["sample_time_s"]
        if delay < 0:
            raise ValueError(f"drive_plant: loop.delay_s = {p['loop.delay_s']} s is shorter than the hold's "
                             f"Ts/2 = {0.5 * p['sample_time_s']} s; set loop.delay_includes_hold false or raise it")
    return delay


class PlantKernel(NamedTuple):
    """What :func:`plant_output` and :func:`plant_update` take: the matrices, the state and the
    converters (the arrays themselves, updated in place)."""

    m_blocks: np.ndarray      # M of x[k+1] = M [x[k], v_now, v_prev, table_accel[k]], as lane_blocks
    c_blocks: np.ndarray      # the output rows C (X_HEAD ... FORCE), as lane_blocks
    z: np.ndarray             # [x[k], v_now, v_prev, table_accel[k]]
    dac_queue: np.ndarray     # DAC values of the whole-sample delay, newest last [V]
    x_next: np.ndarray        # x[k+1] and the lane blocks' padding rows
    y: np.ndarray             # the output rows of this sample and padding
    runout: np.ndarray        # the track runout of the last update [m] (1 element): in this sample's track
    l_h: float                # head arm length [m]
    k_pes: float              # PES gain [V/m]
    adc: tuple                # the converters' kernels (Converter.kernel)
    dac: tuple


@njit
def plant_output(plant: PlantKernel, noise_m: float):
    """``(pes_adc_m, pes_true_m, track_m, base_accel, force_n)`` of the current sample.

    ``plant`` is :attr:`DrivePlant.kernel`; ``noise_m`` the PES noise of this sample [m].
    """
    y, adc = plant.y, plant.adc
    n = plant.c_blocks.shape[1]
    matvec_lanes(plant.c_blocks, plant.z[:n], y)      # the four output rows, each summed in state order
    track = plant.l_h * y[THETA_BASE] + plant.runout[0]
    pes = y[X_HEAD] - track
    v = convert_v(plant.k_pes * (pes + noise_m), adc[0], adc[1], adc[2], adc[3])
    return v / plant.k_pes, pes, track, y[ACCEL_BASE], y[FORCE]


@njit
def plant_update(plant: PlantKernel, u_cmd: float, table_accel: float, injection: float, runout: float) -> float:
    """Apply the command of sample k [V], the table acceleration [rad/s^2] held over it, the
    injection [V] and the track runout [m] of k, and advance the state to k+1; returns the DAC
    output [V] (converter plus injection).

    The DAC value reaches the analog chain after the delay line (whole samples) and, within
    the sample, the fractional delay: ``x[k+1] = M [x[k], v_now, v_prev, table_accel[k]]``.  The
    runout is kept for :func:`plant_output`: the track of k+1 is ``l_h theta_base[k+1] + runout``.
    """
    z, queue, x_next, dac = plant.z, plant.dac_queue, plant.x_next, plant.dac
    plant.runout[0] = runout
    v = convert_v(u_cmd, dac[0], dac[1], dac[2], dac[3]) + injection
    d1 = queue.size                       # whole delay + 1
    v_prev = queue[0]
    v_now = queue[1] if d1 > 1 else v
    for i in range(d1 - 1):
        queue[i] = queue[i + 1]
    queue[d1 - 1] = v
    n = z.size - 3
    z[n] = v_now
    z[n + 1] = v_prev
    z[n + 2] = table_accel
    # four states per vector, each state's sum over j in order (the floats of the scalar loop,
    # 2.4 times as fast); x_next holds the padding rows too
    matvec_lanes(plant.m_blocks, z, x_next)
    for i in range(n):
        z[i] = x_next[i]
    return v


# profile.target -> its code in :func:`plant_excite` (the wiring's targets, in its order)
TARGET_CODES = {target: i for i, target in enumerate(EXCITATIONS)}
TARGET_BASE, TARGET_PLANT_INPUT, TARGET_TRACK = (TARGET_CODES[t] for t in ("base", "plant_input", "track"))


def target_code(target: str) -> int:
    """The code :func:`plant_excite` takes for a ``profile.target`` (base, plant_input, track)."""
    if target not in TARGET_CODES:
        raise ValueError(f"profile.target = {target!r}: not a target; one of {', '.join(TARGET_CODES)}")
    return TARGET_CODES[target]


@njit
def plant_excite(plant: PlantKernel, u_cmd: float, target: int, excitation: float) -> float:
    """:func:`plant_update` with the shaker's one signal of sample k routed to its input by
    ``target`` (:func:`target_code`): table acceleration, injection or track runout, the other
    two 0.0.  Every mode routes it here, so they hand the plant the same floats."""
    if target == TARGET_BASE:
        return plant_update(plant, u_cmd, excitation, 0.0, 0.0)
    if target == TARGET_PLANT_INPUT:
        return plant_update(plant, u_cmd, 0.0, excitation, 0.0)
    return plant_update(plant, u_cmd, 0.0, 0.0, excitation)


def delay_split(p: dict) -> tuple[int, float]:
    """The DAC update delay (:func:`dac_update_delay_s`) as whole samples and the fraction left [s]."""
    ts = p["sample_time_s"]
    delay = dac_update_delay_s(p)
    whole = int(math.floor(delay / ts + 1e-9))
    frac = delay - whole * ts
    return whole, (0.0 if frac < 1e-12 else frac)


def with_dac_delay_line(phi: np.ndarray, g0: np.ndarray, g1: np.ndarray, whole_delay: int):
    """``(A, B)`` of ``x[k+1] = phi x + g0 v_now + g1 v_prev`` with the DAC's delay line as states.

    The states after ``x`` are ``w_i = v[k-i]``, i = 1 .. d+1 (d = ``whole_delay`` samples); the
    input is the DAC value ``v[k]``.  ``v_now`` is ``v[k-d]`` and ``v_prev`` is ``v[k-d-1]``, the
    two values the fractional delay splits the sample between (:func:`plant_update`).
    """
    n, d = phi.shape[0], whole_delay
    nd = d + 1
    A = np.zeros((n + nd, n + nd))
    B = np.zeros((n + nd, 1))
    A[:n, :n] = phi
    if d == 0:
        B[:n] = g0
        A[:n, n:n + 1] = g1
    else:
        A[:n, n + d - 1:n + d] = g0
        A[:n, n + d:n + d + 1] = g1
    B[n, 0] = 1.0
    for i in range(1, nd):
        A[n + i, n + i - 1] = 1.0
    return A, B


class DrivePlant:
    """Discrete drive plant; see the module docstring for the timing contract."""

    def __init__(self, params: dict):
        self.p = params
        ts = params["sample_time_s"]
        self.ts = ts
        self.whole_delay, frac = delay_split(params)
        self.analog = analog_model(params)
        phi, g0, g1 = zoh_with_delay(self.analog.A, self.analog.B[:, :1], ts, frac)
        _, ga, _ = zoh_with_delay(self.analog.A, self.analog.B[:, 1:], ts, 0.0)
        # one matrix: x[k+1] = M @ [x[k], v_now, v_prev, table_accel[k]]
        self._m = np.hstack([phi, g0, g1, ga])
        self._c = self.analog.C.copy()
        self._m_blocks = lane_blocks(self._m)
        self._c_blocks = lane_blocks(self._c)
        self.l_h = params["actuator.l_h"]
        self.dac = Converter(params["dac.bits"], params["dac.span_v"], params["dac.quantize"])
        self.adc = Converter(params["adc.bits"], params["adc.span_v"], params["adc.quantize"])
        self.k_pes = params["pes.k_pes"]
        self.noise_rms = params["pes.noise_rms_m"]
        # precompile specializes them
        self._output_step, self._update_step, self._excite_step = plant_output, plant_update, plant_excite
        self.reset()

    @property
    def n_states(self) -> int:
        return self.analog.n_states

    @property
    def update_matrix(self) -> np.ndarray:
        """``M`` of ``x[k+1] = M @ [x[k], v_now, v_prev, table_accel[k]]``: the analog chain's
        zero-order-hold image with the fractional delay (read only: the steps run on it)."""
        return self._m

    def reset(self) -> None:
        """Zero state, empty delay line, noise generator re-seeded."""
        self._z = np.zeros(self.analog.n_states + 3)
        self._x_next = np.zeros(self._m_blocks.shape[0] * LANES)    # the states and the padding rows
        self._y = np.zeros(self._c_blocks.shape[0] * LANES)         # the output rows (and padding)
        self._dac_queue = np.zeros(self.whole_delay + 1)   # DAC values, newest last
        self._runout = np.zeros(1)                          # no runout before the first update
        self._noise = NoiseStream(np.random.default_rng(self.p["seed"]), self.noise_rms)
        self._kernel = PlantKernel(self._m_blocks, self._c_blocks, self._z, self._dac_queue, self._x_next, self._y,
                                   self._runout, self.l_h, self.k_pes, self.adc.kernel, self.dac.kernel)
        self.k = 0

    def pes_noise(self, n: int) -> np.ndarray:
        """The next ``n`` samples of PES noise [m] (:class:`hdd_plant.noise.NoiseStream`)."""
        return self._noise.take(n)

    @property
    def kernel(self) -> PlantKernel:
        """What :func:`plant_output` and :func:`plant_update` take (the arrays themselves, so the
        steps update this plant)."""
        return self._kernel

    def precompile(self) -> None:
        self._output_step = precompile(plant_output, self.kernel, 0.0)
        self._update_step = precompile(plant_update, self.kernel, 0.0, 0.0, 0.0, 0.0)
        self._excite_step = precompile(plant_excite, self.kernel, 0.0, TARGET_BASE, 0.0)

    def output(self) -> PlantOutput:
        """Outputs at the current sample k (depend on controls up to k-1)."""
        return PlantOutput(*self._output_step(self._kernel, self._noise.next()))

    def update(self, u_cmd: float, table_accel: float, injection: float = 0.0, runout: float = 0.0) -> float:
        """Apply the control [V] and the excitation of sample k (table acceleration [rad/s^2],
        injection [V], track runout [m]), advance to k+1; returns the DAC output [V]."""
        v = self._update_step(self._kernel, float(u_cmd), float(table_accel), float(injection), float(runout))
        self.k += 1
        return v

    def excite(self, u_cmd: float, target: int, excitation: float) -> float:
        """:meth:`update` with the shaker's signal of sample k routed by ``target``
        (:func:`target_code`) through :func:`plant_excite`; returns the DAC output [V]."""
        v = self._excite_step(self._kernel, float(u_cmd), int(target), float(excitation))
        self.k += 1
        return v

    def loop_model(self, output: str = "pes") -> StateSpace:
        """Linear discrete model from the DAC output [V] to the true PES [m] (``output="head"``: to
        the head position x_h [m], without the track's motion).

        The same matrices :meth:`update` uses, with the delay line as extra
        states; the converters enter the loop analysis as their unit gains.
        The table's two integrator states are left out: the control cannot
        reach them (they are the shaker's), and their poles at z = 1 would
        only blur the loop's.
        """
        full = self.analog.n_states
        n = full - 2                       # table states are the last two
        A, B = with_dac_delay_line(self._m[:n, :n], self._m[:n, full:full + 1], self._m[:n, full + 1:full + 2],
                                   self.whole_delay)
        nd = self.whole_delay + 1
        if output not in ("pes", "head"):
            raise ValueError(f"loop_model: output {output!r}; use 'pes' or 'head'")
        c_out = (self._c[X_HEAD] - (self.l_h * self._c[THETA_BASE] if output == "pes" else 0.0))[:n]
        C = np.concatenate([c_out, np.zeros(nd)])[None, :]
        return StateSpace(A, B, C, np.zeros((1, 1)), self.ts)
