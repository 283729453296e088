"""The lead-lag servo G_c (eq. 2.19), bilinear at 50 us (eq. 2.20), against scipy.signal."""
import numpy as np
import pytest
from scipy import signal

from hdd_controllers.iir import DiscreteFilter
from hdd_controllers.lead_lag import LeadLagServo, lead_lag_continuous, lead_lag_tustin

Z, P, TS = [64.0, 67.0], [6.1, 3280.0], 50e-6


def continuous_tf():
    w = lambda f: 2 * np.pi * f
    return np.poly([-w(z) for z in Z]), np.poly([-w(p) for p in P])


def test_tustin_matches_scipy_bilinear():
    b, a = lead_lag_tustin(Z, P, TS)
    bs, as_ = signal.bilinear(*continuous_tf(), fs=1 / TS)
    np.testing.assert_allclose(b, bs / as_[0], rtol=1e-12)
    np.testing.assert_allclose(a, as_ / as_[0], rtol=1e-12)


def test_tustin_is_the_continuous_design_at_warped_frequency():
    b, a = lead_lag_tustin(Z, P, TS)
    f = np.geomspace(1, 9000, 100)
    got = DiscreteFilter(b, a).freqresp(f, TS)
    f_warp = np.tan(np.pi * f * TS) / (np.pi * TS)   # (2/T) tan(w T / 2) / (2 pi)
    np.testing.assert_allclose(got, lead_lag_continuous(Z, P, f_warp), rtol=1e-10)


def test_dc_gain():
    b, a = lead_lag_tustin(Z, P, TS)
    assert b.sum() / a.sum() == pytest.approx(64 * 67 / (6.1 * 3280), rel=1e-12)


def test_discrete_filter_step_equals_lfilter():
    b, a = lead_lag_tustin(Z, P, TS)
    x = np.random.default_rng(3).standard_normal(5000)
    flt = DiscreteFilter(b, a)
    y = np.array([flt.step(v) for v in x])
    np.testing.assert_allclose(y, signal.lfilter(b, a, x), rtol=1e-12, atol=1e-12)


def test_servo_gain_chain(defaults):
    s = defaults["servo"]
    servo = LeadLagServo(s)
    k = s["gain_scale"] * 4.0 * -3.1060218 * 0.11e6
    assert servo.freqresp([1e-6])[0].real == pytest.approx(k * 64 * 67 / (6.1 * 3280), rel=1e-9)
    assert servo.step(1e-6) == pytest.approx(k * 1e-6 * lead_lag_tustin(Z, P, TS)[0][0], rel=1e-12)
