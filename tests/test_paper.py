"""The numbers the report's interpretations quote, against closed forms."""
import numpy as np
import pytest

from hdd_bench.run.build import build_run
from hdd_bench.studies.paper import equivalent_delay_s, feedforward_chain_residual, observer_ratio


def ideal_chain(params):
    p = {k: dict(v) for k, v in params.items()}
    p["accel_pair"].update({"gain_error_a": 0.0, "gain_error_b": 0.0, "lpf.freq_hz": 1e9})
    p["drive_plant"]["vcm_lpf.freq_hz"] = 1e9
    return p


@pytest.mark.parametrize("f_hz, delay_s", [(40.0, 100e-6), (200.0, 175e-6), (700.0, 30e-6)])
def test_a_pure_delay_leaves_two_sin_half_the_phase(f_hz, delay_s):
    p = ideal_chain(build_run("sine100", "iir").params)
    want = 2 * abs(np.sin(np.pi * f_hz * delay_s))            # |1 - e^(-j w tau)|
    assert feedforward_chain_residual(p, f_hz, delay_s) == pytest.approx(want, rel=1e-4)
    assert equivalent_delay_s(p, f_hz, want) == pytest.approx(delay_s, abs=1e-6)


def test_gain_error_alone_leaves_itself():
    p = ideal_chain(build_run("sine100", "iir").params)
    p["accel_pair"].update({"gain_error_a": 0.05, "gain_error_b": 0.03})
    assert feedforward_chain_residual(p, 100.0) == pytest.approx(0.04, rel=1e-6)


def test_observer_ratio_is_one_without_q():
    # Q far below the drive frequency: the observer is out of the loop there
    p = build_run("sine100", "dob", layers=[("test", {"disturbance_observer": {"q_cutoff_hz": 1.0}})]).params
    assert observer_ratio(p, 2000.0) == pytest.approx(1.0, abs=0.02)
    assert observer_ratio(build_run("sine100", "dob").params, 40.0) < 0.2
