"""The accelerometer pair against its definition: geometry, gain error, low-pass, noise."""
import numpy as np
import pytest

from hdd_plant.accelerometer import AccelerometerPair
from hdd_plant.schema import ACCEL_PAIR

TS = 50e-6


def pair(**over):
    return AccelerometerPair(ACCEL_PAIR.validate({k.replace("__", "."): v for k, v in over.items()}, "test"))


def run(acc, x):
    return np.array([acc.step(v) for v in x])


def test_combined_reading_scales_by_the_gain_errors():
    a = pair(noise_density=0.0, adc__quantize=False, gain_error_a=0.016, gain_error_b=0.079)
    out = run(a, np.full(4000, 50.0))
    ra, rb = 45e-3, -45e-3
    want = (ra * 1.016 - rb * 1.079) / (ra - rb) * 50.0
    assert out[-1, 2] == pytest.approx(want, rel=1e-9)
    assert out[-1, 0] == pytest.approx(ra * 1.016 * 50.0, rel=1e-9)
    assert out[-1, 1] == pytest.approx(rb * 1.079 * 50.0, rel=1e-9)


def test_lowpass_is_3db_down_at_1khz():
    a = pair(noise_density=0.0, adc__quantize=False, gain_error_a=0.0, gain_error_b=0.0)
    t = np.arange(20000) * TS
    x = 100.0 * np.sin(2 * np.pi * 1000.0 * t)
    y = run(a, x)[10000:, 2]
    amp = np.sqrt(2 * np.mean(y ** 2))
    # ZOH on a 20 kHz-sampled input adds its own sinc droop: |sinc(f Ts)| at 1 kHz = 0.9959
    assert 20 * np.log10(amp / 100.0) == pytest.approx(-3.01 + 20 * np.log10(np.sinc(1000 * TS)), abs=0.05)


def test_reading_lags_the_input_by_a_sample():
    a = pair(noise_density=0.0, adc__quantize=False)
    first = a.step(1000.0)
    assert first == (0.0, 0.0, 0.0)
    assert a.step(0.0)[2] != 0.0


def test_noise_density():
    a = pair(noise_density=2e-3, adc__quantize=False, lpf__freq_hz=9999.0, lpf__order=1)
    y = run(a, np.zeros(100000))[:, 0]
    # white at 2e-3 (m/s^2)/sqrt(Hz) over 10 kHz is 0.2 m/s^2 RMS before a 1st-order filter at ~Nyquist
    sigma_in = 2e-3 * np.sqrt(0.5 / TS)
    assert sigma_in == pytest.approx(0.2)
    assert 0.5 * sigma_in < np.std(y) < sigma_in


def test_adc_resolution_and_range():
    a = pair(noise_density=0.0, gain_error_a=0.0, gain_error_b=0.0)
    out = run(a, np.full(4000, 10.0))
    lsb = 5.0 / 4096 / 0.051     # 12 bits over 5 V, in m/s^2
    assert out[-1, 0] == pytest.approx(0.45, abs=lsb / 2 + 1e-12)
    big = run(pair(noise_density=0.0), np.full(4000, 1e4))
    assert big[-1, 0] == pytest.approx((2.5 - 5.0 / 4096) / 0.051, rel=1e-9)   # clipped at full scale
