"""The voice-coil actuator: coil force F_c [N] to head position x_h [m].

White's dissertation, eqs. (2.8), (2.13), (2.14), (2.16)::

    G_Fh(s) = G_h(s) + G_r(s) + G_s(s)

G_h is the pivot-bearing mode, G_r the pivot-bending mode (which carries the
rigid-body inertia), G_s the arm-bending mode.  Two readings are offered
(two readings, selected by ``actuator.reading``):

``literal``
    the printed sum; the rigid-body inertia appears in both G_h and G_r, which
    the paper's 635 Hz crossover needs with the listed gains, and which puts an
    antiresonance near 34 Hz into G_Fh.
``rigid_once``
    G_r + G_s: the rigid body counted once, the bearing mode dropped; the
    servo gain is doubled (``servo.gain_scale``) to keep the crossover.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .lti import StateSpace, parallel, ss

READINGS = ("rigid_once", "literal")


@dataclass(frozen=True)
class ActuatorParams:
    """Actuator constants, SI units (Table A.1 of the dissertation)."""

    l_h: float = 70e-3        # m, head moment arm
    l_c: float = 36e-3        # m, coil moment arm
    l_gy: float = 0.096e-3    # m, pivot to arm mass centre
    m_h: float = 0.0121       # kg, equivalent head mass (J = m_h l_h^2)
    b_h: float = 1.205        # N s/m, bearing damping
    k_h: float = 1080.0       # N/m, bearing stiffness
    m_g: float = 116.3e-3     # kg, actuator mass
    J_g: float = 59.194e-6    # kg m^2, about the mass centre
    beta_r: float = 7.0       # 1, fit coefficient of the pivot damping term
    b_r: float = 36.0         # N s/m, pivot bending damping
    k_r: float = 20e6         # N/m, pivot bending stiffness
    m_s: float = 25e-3        # kg, arm bending (printed 25e-6 times arm_mode_scale)
    b_s: float = 7.0          # N s/m
    k_s: float = 17e6         # N/m
    reading: str = "rigid_once"

    def __post_init__(self) -> None:
        if self.reading not in READINGS:
            raise ValueError(f"actuator reading {self.reading!r} not in {READINGS}")


def bearing_tf(p: ActuatorParams) -> tuple[np.ndarray, np.ndarray]:
    """G_h = (l_c/l_h) / (m_h s^2 + b_h s + k_h), eq. (2.8)."""
    return np.array([p.l_c / p.l_h]), np.array([p.m_h, p.b_h, p.k_h])


def pivot_tf(p: ActuatorParams) -> tuple[np.ndarray, np.ndarray]:
    """G_r of eq. (2.13) as (numerator, denominator) in descending powers of s."""
    num = np.array([
        (p.l_h - p.l_gy) * (p.l_c + p.l_gy) * p.m_g - p.J_g,
        p.beta_r * p.b_r * p.l_h * p.l_c,
        p.k_r * p.l_h * p.l_c,
    ])
    j_eff = p.m_g * p.l_gy ** 2 + p.J_g
    den = np.array([p.m_g * p.J_g, p.b_r * j_eff, p.k_r * j_eff, 0.0, 0.0])
    return num, den


def arm_tf(p: ActuatorParams) -> tuple[np.ndarray, np.ndarray]:
    """G_s = (l_c/l_h) / (m_s s^2 + b_s s + k_s), eq. (2.14)."""
    return np.array([p.l_c / p.l_h]), np.array([p.m_s, p.b_s, p.k_s])


def pivot_partial_fractions(p: ActuatorParams) -> dict[str, float]:
    """Split G_r = (a + b s)/s^2 + (c s + e)/(d2 s^2 + d1 s + d0).

    The first term is the rigid body (a = l_h l_c / (m_g l_gy^2 + J_g), the
    inertia seen at the coil), the second the 2.1 kHz pivot-bending mode.
    Matching coefficients of N = (a + b s) D + (c s + e) s^2 gives the closed
    form used here.
    """
    num, den = pivot_tf(p)
    n2, n1, n0 = num
    d2, d1, d0 = den[:3]
    a = n0 / d0
    b = (n1 - a * d1) / d0
    e = n2 - a * d2 - b * d1
    c = -b * d2
    return {"a": a, "b": b, "c": c, "e": e, "d2": d2, "d1": d1, "d0": d0}


def normalized_mode(w: float, zeta: float, c_pos: float, c_vel: float) -> StateSpace:
    """``(c_pos w^2 + c_vel w s) / (s^2 + 2 zeta w s + w^2)``.

    States ``(q, q'/w)`` with ``q`` the unit-DC-gain response: both of the
    input's order of magnitude, so the realization stays well conditioned
    across modes from 47 Hz to 20 kHz.
    """
    A = [[0.0, w], [-w, -2.0 * zeta * w]]
    return ss(A, [[0.0], [w]], [[c_pos, c_vel]], [[0.0]])


def quadratic_mode(num: np.ndarray, den: np.ndarray) -> StateSpace:
    """``(n1 s + n0) / (d2 s^2 + d1 s + d0)`` in normalized coordinates."""
    num = np.atleast_1d(num)
    n1, n0 = (num[0], num[1]) if num.size == 2 else (0.0, num[0])
    d2, d1, d0 = den
    w = np.sqrt(d0 / d2)
    zeta = d1 / (2.0 * np.sqrt(d0 * d2))
    return normalized_mode(w, zeta, n0 / (d2 * w ** 2), n1 / (d2 * w))


def mode_table(p: ActuatorParams) -> list[dict[str, float]]:
    """Natural frequency [Hz], damping ratio [1] and DC gain [m/N] of each mode."""
    rows = []
    for name, (num, den) in {"bearing (G_h)": bearing_tf(p), "arm (G_s)": arm_tf(p)}.items():
        m, b, k = den
        rows.append({"mode": name, "f_hz": np.sqrt(k / m) / (2 * np.pi),
                     "zeta": b / (2 * np.sqrt(k * m)), "dc_gain_m_per_n": num[0] / k})
    pf = pivot_partial_fractions(p)
    rows.append({"mode": "pivot bending (G_r)", "f_hz": np.sqrt(pf["d0"] / pf["d2"]) / (2 * np.pi),
                 "zeta": pf["d1"] / (2 * np.sqrt(pf["d0"] * pf["d2"])),
                 "dc_gain_m_per_n": pf["e"] / pf["d0"]})
    rows.append({"mode": "rigid body (in G_r)", "f_hz": 0.0, "zeta": 0.0,
                 "dc_gain_m_per_n": float("inf"), "inertia_gain_m_per_n_s2": pf["a"]})
    return rows


def rigid_body(p: ActuatorParams) -> StateSpace:
    """``(a + b s) / s^2``: states (displacement, velocity) of a unit double integrator."""
    pf = pivot_partial_fractions(p)
    return ss([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]], [[pf["a"], pf["b"]]], [[0.0]])


def actuator_ss(p: ActuatorParams) -> StateSpace:
    """G_Fh of the configured reading, input F_c [N], output x_h [m]."""
    pf = pivot_partial_fractions(p)
    parts = [rigid_body(p),
             quadratic_mode(np.array([pf["c"], pf["e"]]), np.array([pf["d2"], pf["d1"], pf["d0"]])),
             quadratic_mode(*arm_tf(p))]
    if p.reading == "literal":
        parts.insert(0, quadratic_mode(*bearing_tf(p)))
    return parallel(*parts)


def actuator_tf_eval(p: ActuatorParams, s: np.ndarray) -> np.ndarray:
    """G_Fh(s) evaluated straight from the printed rational functions (for checks)."""
    s = np.asarray(s, dtype=complex)
    parts = [pivot_tf(p), arm_tf(p)] + ([bearing_tf(p)] if p.reading == "literal" else [])
    return sum(np.polyval(num, s) / np.polyval(den, s) for num, den in parts)
