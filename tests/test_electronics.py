"""Filters and converters of Fig. 2.9 / Table A.2 against their definitions."""
import numpy as np
import pytest
from scipy import signal

from hdd_plant.electronics import Converter, lowpass, notch, notch_bank


def test_notch_matches_eq_2_18_and_nulls_its_centre():
    f0, zeta = 2100.0, 0.4
    w0 = 2 * np.pi * f0
    f = np.geomspace(10, 5e4, 400)
    want = signal.freqs([1, 0, w0 ** 2], [1, 2 * zeta * w0, w0 ** 2], 2 * np.pi * f)[1]
    np.testing.assert_allclose(notch(f0, zeta).freqresp(f)[:, 0, 0], want, rtol=1e-9, atol=1e-12)
    assert abs(notch(f0, zeta).freqresp([f0])[0, 0, 0]) < 1e-9


def test_notch_bank_is_the_product():
    freqs = [2100.0, 4100.0, 20000.0]
    f = np.geomspace(10, 3e4, 200)
    prod = np.prod([notch(x, 0.4).freqresp(f)[:, 0, 0] for x in freqs], axis=0)
    np.testing.assert_allclose(notch_bank(freqs, 0.4).freqresp(f)[:, 0, 0], prod, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("order", [1, 2])
def test_butterworth_lowpass_is_3db_down_at_its_corner(order):
    h = lowpass(1000.0, 1 / np.sqrt(2), order).freqresp([1e-3, 1000.0])[:, 0, 0]
    assert abs(h[0]) == pytest.approx(1.0, abs=1e-9)
    assert 20 * np.log10(abs(h[1])) == pytest.approx(-3.0103, abs=1e-3)


def test_second_order_lowpass_matches_scipy_butter():
    b, a = signal.butter(2, 2 * np.pi * 2800.0, analog=True)
    f = np.geomspace(10, 2e4, 100)
    want = signal.freqs(b, a, 2 * np.pi * f)[1]
    np.testing.assert_allclose(lowpass(2800.0, 1 / np.sqrt(2), 2).freqresp(f)[:, 0, 0], want, rtol=1e-9)


def test_servo_converters_of_table_a2():
    adc = Converter(10, 10.0)
    dac = Converter(10, 5.0)
    assert adc.lsb_v == pytest.approx(10 / 1024)      # ADGAIN
    assert 1 / adc.lsb_v == pytest.approx(1024 / 10)  # KAD
    assert dac.lsb_v == pytest.approx(5 / 1024)       # KDA
    assert adc.limits_v == pytest.approx((-5.0, 5.0 - 10 / 1024))
    assert dac.convert(0.6 * dac.lsb_v) == pytest.approx(dac.lsb_v)
    assert dac.convert(0.4 * dac.lsb_v) == 0.0
    assert dac.convert(100.0) == pytest.approx(2.5 - 5 / 1024)
    assert dac.convert(-100.0) == pytest.approx(-2.5)
    assert dac.saturated(3.0) and not dac.saturated(2.0)
    ideal = Converter(10, 5.0, quantize=False)
    assert ideal.convert(0.123456) == 0.123456 and ideal.convert(9.0) == pytest.approx(2.5 - 5 / 1024)


def test_quantization_error_is_uniform_within_half_an_lsb():
    adc = Converter(12, 5.0)
    x = np.random.default_rng(0).uniform(-2, 2, 20000)
    err = np.array([adc.convert(v) for v in x]) - x
    assert np.max(np.abs(err)) <= adc.lsb_v / 2 + 1e-15
    assert np.std(err) == pytest.approx(adc.lsb_v / np.sqrt(12), rel=0.03)
