"""The discrete drive plant against continuous responses and scipy's discretization."""
import numpy as np
import pytest
from scipy import signal

from hdd_plant.actuator import actuator_tf_eval
from hdd_plant.drive import ACCEL_BASE, FORCE, THETA_BASE, X_HEAD, DrivePlant, actuator_params, analog_model


def chain_eval(p, s):
    """DAC volts to coil force from the printed factors, pointwise."""
    w = 2 * np.pi * p["vcm_lpf.freq_hz"]
    z = p["vcm_lpf.zeta"]
    h = p["amp.k_2"] * p["amp.k_3"] * p["amp.k_a"] * p["amp.k_f"] * w ** 2 / (s ** 2 + 2 * z * w * s + w ** 2)
    for fn in p["notch.freqs_hz"]:
        wn = 2 * np.pi * fn
        h = h * (s ** 2 + wn ** 2) / (s ** 2 + 2 * p["notch.zeta"] * wn * s + wn ** 2)
    return h


@pytest.mark.parametrize("drive", ["defaults", "literal"])
def test_analog_model_matches_printed_equations(drive, request):
    p = request.getfixturevalue(drive)["drive_plant"]
    f = np.geomspace(5, 9e3, 300)
    s = 2j * np.pi * f
    h = analog_model(p).freqresp(f)
    force = chain_eval(p, s)
    np.testing.assert_allclose(h[:, FORCE, 0], force, rtol=1e-8)
    # base: J theta'' + b theta' + k theta = -l_c F (+ mounts to the table): eq. 2.17 with the reaction sign
    j, b, k, lc = p["base.J_d"], p["base.b_sm"], p["base.k_sm"], p["actuator.l_c"]
    g_fb = -lc * s ** 2 / (j * s ** 2 + b * s + k)
    np.testing.assert_allclose(h[:, ACCEL_BASE, 0], g_fb * force, rtol=1e-7)
    np.testing.assert_allclose(h[:, X_HEAD, 0], actuator_tf_eval(actuator_params(p), s) * force, rtol=1e-7)
    # table to base: mount transmissibility (b s + k) / (J s^2 + b s + k), as acceleration
    np.testing.assert_allclose(h[:, ACCEL_BASE, 1], (b * s + k) / (j * s ** 2 + b * s + k), rtol=1e-8)
    np.testing.assert_allclose(h[:, THETA_BASE, 1], (b * s + k) / (j * s ** 2 + b * s + k) / s ** 2, rtol=1e-7)


def _plant(params, **over):
    p = dict(params["drive_plant"])
    p.update({"dac.quantize": False, "adc.quantize": False, "dac.span_v": 1e6, "adc.span_v": 1e9, **over})
    return DrivePlant(p)


def test_zero_delay_matches_scipy_zoh(defaults):
    plant = _plant(defaults, **{"loop.delay_s": 25e-6})   # includes the hold: DAC update delay 0
    sysd = signal.cont2discrete((plant.analog.A, plant.analog.B, plant.analog.C, plant.analog.D),
                                plant.ts, method="zoh")
    rng = np.random.default_rng(1)
    u = rng.standard_normal((400, 2)) * [0.1, 10.0]
    _, y, _ = signal.dlsim(sysd[:4] + (plant.ts,), u)
    got = []
    for uk in u:
        o = plant.output()
        got.append([o.pes_true_m + o.track_m, o.base_accel, o.force_n])
        plant.update(uk[0], uk[1])
    got = np.array(got)
    np.testing.assert_allclose(got[:, 0], y[:, X_HEAD], rtol=1e-8, atol=1e-12 * np.abs(y[:, X_HEAD]).max())
    np.testing.assert_allclose(got[:, 2], y[:, FORCE], rtol=1e-8, atol=1e-12)


def test_the_plain_hold_is_the_general_formula_at_no_delay_to_the_bit(defaults):
    # one exponential at no delay where the modified z-transform takes three: the same floats
    from hdd_plant.lti import zoh_integrals, zoh_with_delay
    plant = _plant(defaults)
    a, b, ts = plant.analog.A, plant.analog.B, plant.ts
    phi, gamma0, gamma1 = zoh_with_delay(a, b, ts, 0.0)
    e_rest, g0 = zoh_integrals(a, b, ts - 0.0)
    assert (phi == zoh_integrals(a, b, ts)[0]).all() and (gamma0 == g0).all()
    assert (gamma1 == e_rest @ zoh_integrals(a, b, 0.0)[1]).all() and not gamma1.any()
    sysd = signal.cont2discrete((a, b, plant.analog.C, plant.analog.D), ts, method="zoh")
    np.testing.assert_allclose(gamma0, sysd[1], rtol=1e-9, atol=1e-12 * np.abs(sysd[1]).max())


def test_fractional_delay_matches_a_fine_zoh(defaults):
    """u[k] applied at k Ts + 15 us: a 5 us ZOH grid reproduces it exactly."""
    plant = _plant(defaults)
    assert plant.whole_delay == 0
    sub = 10
    fine = signal.cont2discrete((plant.analog.A, plant.analog.B[:, :1], plant.analog.C, plant.analog.D[:, :1]),
                                plant.ts / sub, method="zoh")
    u = np.random.default_rng(2).standard_normal(300) * 0.1
    shift = 3  # 15 us on the 5 us grid
    u_fine = np.zeros(u.size * sub)
    for k, uk in enumerate(u):
        u_fine[k * sub + shift:] = uk
    _, y, _ = signal.dlsim(fine[:4] + (plant.ts / sub,), u_fine)
    got = []
    for uk in u:
        got.append(plant.output().force_n)
        plant.update(uk, 0.0)
    np.testing.assert_allclose(got, y[::sub, FORCE], rtol=1e-7, atol=1e-12)


def test_discrete_loop_plant_tracks_continuous_below_nyquist(defaults):
    """P(e^jwT) ~ P(jw) * ZOH(jw) * exp(-jw tau) well below Nyquist (aliasing small)."""
    plant = _plant(defaults)
    f = np.geomspace(20, 1000, 40)
    s = 2j * np.pi * f
    ts = plant.ts
    h = analog_model(plant.p).freqresp(f)
    p_cont = h[:, X_HEAD, 0] - plant.l_h * h[:, THETA_BASE, 0]
    zoh = (1 - np.exp(-s * ts)) / (s * ts)
    want = p_cont * zoh * np.exp(-s * 15e-6)
    got = plant.loop_model().freqresp(f)[:, 0, 0]
    np.testing.assert_allclose(np.abs(got), np.abs(want), rtol=0.02)
    np.testing.assert_allclose(np.angle(got / want), 0, atol=np.radians(1.0))


def test_whole_sample_delays(defaults):
    """A 2.5-sample delay: the loop model's response is the 0.5-sample one times z^-2."""
    p_half = _plant(defaults, **{"loop.delay_s": 50e-6})   # 25 us after the hold
    p_long = _plant(defaults, **{"loop.delay_s": 150e-6})  # 125 us = 2 Ts + 25 us
    assert p_long.whole_delay == 2
    f = np.geomspace(10, 5000, 30)
    z = np.exp(2j * np.pi * f * p_half.ts)
    np.testing.assert_allclose(p_long.loop_model().freqresp(f)[:, 0, 0],
                               p_half.loop_model().freqresp(f)[:, 0, 0] / z ** 2, rtol=1e-9)


def test_output_depends_only_on_past_controls(defaults):
    plant = _plant(defaults)
    before = plant.output()
    plant_b = _plant(defaults)
    plant.update(1.0, 0.0)
    plant_b.update(-1.0, 0.0)
    assert before.pes_true_m == 0.0
    # sample 1 already differs (15 us of the interval carried the new command)
    assert plant.output().force_n != plant_b.output().force_n


def test_pes_noise_is_seeded_and_at_its_rms(defaults):
    p = dict(defaults["drive_plant"])
    p.update({"pes.noise_rms_m": 5e-8, "adc.quantize": False})
    a, b = DrivePlant(p), DrivePlant(p)
    xa = np.array([a.output().pes_adc_m for _ in range(20000)])
    xb = np.array([b.output().pes_adc_m for _ in range(20000)])
    np.testing.assert_array_equal(xa, xb)
    assert np.std(xa) == pytest.approx(5e-8, rel=0.03)
