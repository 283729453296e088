"""The actuator G_Fh against the dissertation's closed forms (eqs. 2.8, 2.13, 2.14, 2.16)."""
import numpy as np
import pytest

from hdd_plant.actuator import ActuatorParams, actuator_ss, actuator_tf_eval, mode_table, pivot_partial_fractions, pivot_tf
from hdd_plant.drive import actuator_params

P = ActuatorParams()


def hz(w):
    return w / (2 * np.pi)


def test_mode_frequencies_from_closed_forms():
    rows = {r["mode"]: r for r in mode_table(P)}
    # bearing: sqrt(k_h / m_h)
    assert rows["bearing (G_h)"]["f_hz"] == pytest.approx(hz(np.sqrt(1080 / 0.0121)), rel=1e-12)
    assert rows["bearing (G_h)"]["f_hz"] == pytest.approx(47.55, abs=0.01)
    # pivot bending: k_r (m_g l_gy^2 + J_g) / (m_g J_g)  (denominator of 2.13) ~ 2.1 kHz
    j_eff = 116.3e-3 * 0.096e-3 ** 2 + 59.194e-6
    w_r = np.sqrt(20e6 * j_eff / (116.3e-3 * 59.194e-6))
    assert rows["pivot bending (G_r)"]["f_hz"] == pytest.approx(hz(w_r), rel=1e-12)
    assert 2050 < rows["pivot bending (G_r)"]["f_hz"] < 2150
    # arm bending with the x1e3 scaling: 4.15 kHz, zeta 0.0054
    assert rows["arm (G_s)"]["f_hz"] == pytest.approx(hz(np.sqrt(17e6 / 25e-3)), rel=1e-12)
    assert rows["arm (G_s)"]["f_hz"] == pytest.approx(4150, rel=0.002)
    assert rows["arm (G_s)"]["zeta"] == pytest.approx(7 / (2 * np.sqrt(17e6 * 25e-3)), rel=1e-12)
    assert rows["arm (G_s)"]["zeta"] == pytest.approx(0.0054, abs=1e-4)


def test_dc_gains():
    rows = {r["mode"]: r for r in mode_table(P)}
    assert rows["bearing (G_h)"]["dc_gain_m_per_n"] == pytest.approx((36e-3 / 70e-3) / 1080, rel=1e-12)
    assert rows["arm (G_s)"]["dc_gain_m_per_n"] == pytest.approx((36e-3 / 70e-3) / 17e6, rel=1e-12)


def test_rigid_body_gain_is_the_inertia_at_the_coil():
    pf = pivot_partial_fractions(P)
    assert pf["a"] == pytest.approx(70e-3 * 36e-3 / (116.3e-3 * 0.096e-3 ** 2 + 59.194e-6), rel=1e-12)
    # the bearing term's high-frequency gain (l_c/l_h)/m_h is the same inertia: the double count
    assert (36e-3 / 70e-3) / 0.0121 == pytest.approx(pf["a"], rel=0.01)


def test_partial_fractions_rebuild_the_printed_pivot_term():
    pf = pivot_partial_fractions(P)
    num, den = pivot_tf(P)
    s = 2j * np.pi * np.geomspace(1, 2e4, 50)
    printed = np.polyval(num, s) / np.polyval(den, s)
    split = (pf["a"] + pf["b"] * s) / s ** 2 + (pf["c"] * s + pf["e"]) / (pf["d2"] * s ** 2 + pf["d1"] * s + pf["d0"])
    np.testing.assert_allclose(split, printed, rtol=1e-9)


@pytest.mark.parametrize("reading", ["rigid_once", "literal"])
def test_state_space_matches_the_printed_transfer_functions(reading):
    p = ActuatorParams(reading=reading)
    f = np.geomspace(1, 9e3, 300)
    got = actuator_ss(p).freqresp(f)[:, 0, 0]
    want = actuator_tf_eval(p, 2j * np.pi * f)
    np.testing.assert_allclose(got, want, rtol=1e-8)


def test_literal_reading_has_the_34_hz_antiresonance():
    # G_h + rigid body = 0 where (l_c/l_h)/(k_h - m_h w^2) = a / w^2 (damping neglected)
    p = ActuatorParams(reading="literal")
    a = pivot_partial_fractions(p)["a"]
    g = 36e-3 / 70e-3
    w2 = a * 1080 / (g + a * 0.0121)
    f_anti = hz(np.sqrt(w2))
    assert f_anti == pytest.approx(34, abs=1.0)
    f = np.geomspace(20, 60, 2000)
    mag = np.abs(actuator_ss(p).freqresp(f)[:, 0, 0])
    assert f[np.argmin(mag)] == pytest.approx(f_anti, rel=0.03)


def test_arm_mode_scale_applies_to_all_three_constants(defaults):
    p = dict(defaults["drive_plant"])
    a = actuator_params(p)
    assert (a.m_s, a.b_s, a.k_s) == pytest.approx((25e-3, 7.0, 17e6))
    p["actuator.arm_mode_scale"] = 1.0
    a = actuator_params(p)
    assert (a.m_s, a.b_s, a.k_s) == pytest.approx((25e-6, 7e-3, 17e3))
