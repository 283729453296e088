"""Disturbance observer core against closed forms and scipy (eqs. 5.1, 5.15)."""
import numpy as np
import pytest
from scipy import signal

from hdd_bench.run.build import build_run
from hdd_controllers.dob import DisturbanceObserver, design_observer, discretize_with_delay, q_filter
from hdd_controllers.iir import DiscreteFilter
from hdd_controllers.lead_lag import LeadLagServo
from hdd_plant.lti import ss, ss2tf_siso

TS = 50e-6


@pytest.fixture(scope="module")
def run():
    return build_run("sine100", "dob")


def test_discretization_matches_scipy_zoh_with_a_whole_sample_delay():
    # double integrator behind a 2nd-order low-pass, 3 samples of pure delay
    w, z = 2 * np.pi * 2800.0, 0.7071
    A = [[0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1], [0, 0, -w * w, -2 * z * w]]
    sys = ss(A, [[0], [0], [0], [w * w * 30.0]], [[1, 0, 0, 0]], [[0]])
    num, den = discretize_with_delay(sys, TS, 3 * TS)
    bd, ad, *_ = signal.cont2discrete((np.array(A, float), sys.B, sys.C, sys.D), TS, method="zoh")
    nz, dz = signal.ss2tf(bd, ad, sys.C, sys.D)
    f = np.array([10.0, 100.0, 1000.0, 4000.0])
    zz = np.exp(2j * np.pi * f * TS)
    ref = np.polyval(nz[0], zz) / np.polyval(dz, zz) * zz ** -3
    ours = np.polyval(num[::-1], 1 / zz) / np.polyval(den[::-1], 1 / zz)
    np.testing.assert_allclose(ours, ref, rtol=1e-6)
    assert np.flatnonzero(num)[0] == 4          # rho: 3 samples + the hold's own


@pytest.mark.parametrize("n", [1, 2, 5, 8])
def test_the_siso_transfer_function_is_scipys_to_the_last_bit(n):
    rng = np.random.default_rng(n)
    for d in (0.0, 0.37):
        A, B, C = rng.standard_normal((n, n)), rng.standard_normal((n, 1)), rng.standard_normal((1, n))
        D = np.array([[d]])
        num, den = ss2tf_siso(A, B, C, D)
        ref_num, ref_den = signal.ss2tf(A, B, C, D)
        assert num.shape == ref_num.shape and den.shape == ref_den.shape
        assert np.array_equal(num, ref_num) and np.array_equal(den, ref_den)     # equal, not close


def test_rho_follows_the_delay_reading(run):
    drive = run.params["drive_plant"]
    assert design_observer(drive, TS, 150e-6, True, 0.9).rho == 3     # the paper's rho
    assert design_observer(drive, TS, 150e-6, False, 0.9).rho == 4


def test_zpet_inverse_has_zero_phase_and_unit_dc_gain(run):
    d = design_observer(run.params["drive_plant"], TS, 150e-6, True, 0.9)
    f = np.geomspace(1.0, 9000.0, 200)
    prod = d.inverse_response(f) * d.nominal_response(f)
    # G_pn^-1 G_pn = B^-(z) B^-(z^-1) / B^-(1)^2: real, positive, 1 at DC
    zinv = np.exp(-2j * np.pi * f * TS)
    bm = np.real(np.poly(d.uncancellable))
    expect = np.abs(np.polyval(bm[::-1], zinv)) ** 2 / np.sum(bm) ** 2
    np.testing.assert_allclose(prod, expect, rtol=1e-6, atol=1e-9)
    assert abs(prod[0] - 1) < 1e-4                 # 1 Hz: unit gain, zero phase
    assert np.all(np.abs(d.cancellable) < 1) and d.sigma == len(d.uncancellable)


def simulate(design, params, plant_num, plant_den, disturbance):
    """Synthetic loop: plant y = G_p (u + d), servo and observer on y; returns y, d_hat."""
    plant = DiscreteFilter(plant_num, plant_den)
    servo = LeadLagServo(params["servo"])
    obs = DisturbanceObserver({**params["disturbance_observer"], **design.to_params()})
    y = np.zeros(disturbance.size)
    d_hat = np.zeros(disturbance.size)
    assert plant.b[0] == 0.0                       # y(k) depends on inputs up to k-1 only
    u_servo_prev = 0.0
    for k, dk in enumerate(disturbance):
        y[k] = plant.state[0]                      # the output before input k arrives
        us = servo.step(y[k])
        ud = obs.step(y[k], u_servo_prev)
        d_hat[k] = -ud
        u_servo_prev = us
        plant.step(us + ud + dk)
    return y, d_hat


def test_constant_input_disturbance_is_estimated_exactly(run):
    p = run.params
    d = design_observer(p["drive_plant"], TS, 150e-6, True, 0.9)
    n = 6000
    dist = np.full(n, 0.05)                       # 50 mV at the plant input
    y, d_hat = simulate(d, p, d.num, d.den, dist)
    assert abs(d_hat[-1] - 0.05) < 1e-9
    assert abs(y[-1]) < 1e-12 * 0.05 / abs(np.sum(d.num))
    # feedback alone leaves an offset: the lead-lag has no integrator
    y_fb, _ = simulate(d, {**p, "disturbance_observer": {**p["disturbance_observer"], "q_cutoff_hz": 1e-6}},
                       d.num, d.den, dist)
    assert abs(y_fb[-1]) > 1e3 * abs(y[-1]) + 1e-12


@pytest.mark.parametrize("f_hz", [5.0, 30.0, 300.0, 1500.0])
def test_disturbance_to_pes_matches_eq_5_1_in_simulation(run, f_hz):
    """A plant 20 % off the nominal, a slow (5 Hz) to fast input disturbance: the simulated sine
    response equals the closed form
    y/d = G_p (1 - Q z^-d) / ((1 - Q z^-d) - C G_p + Q G_inv G_p)."""
    p = run.params
    d = design_observer(p["drive_plant"], TS, 150e-6, True, 0.9)
    gp_num, gp_den = 1.2 * d.num, d.den
    n = 40000
    k = np.arange(n)
    dist = 1e-3 * np.sin(2 * np.pi * f_hz * k * TS)
    y, _ = simulate(d, p, gp_num, gp_den, dist)
    tail = slice(n // 2, n)
    wt = 2 * np.pi * f_hz * k[tail] * TS
    (a, b), *_ = np.linalg.lstsq(np.column_stack([np.sin(wt), np.cos(wt)]), y[tail], rcond=None)
    amp = (a + 1j * b) / 1e-3          # y = |H| sin(wt + arg H) = Re H sin + Im H cos
    zinv = np.exp(-2j * np.pi * f_hz * TS)
    H = lambda b, a: np.polyval(np.asarray(b)[::-1], zinv) / np.polyval(np.asarray(a)[::-1], zinv)
    gp = H(gp_num, gp_den)
    q = H(*q_filter(p["disturbance_observer"]["q_cutoff_hz"], TS))
    c = LeadLagServo(p["servo"]).freqresp(np.array([f_hz]))[0]
    g_inv = H(d.inv_b, d.inv_a)
    s = 1 - q * zinv ** d.d
    expect = gp * s / (s - c * gp + q * g_inv * gp)
    assert abs(amp - expect) < 0.01 * abs(expect)


def test_bench_run_reduces_pes_as_the_sensitivity_ratio_predicts(tmp_path):
    """sine100 through the whole bench, fb and dob, ideal converters: the PES ratio equals
    S_dob / S_fb = (1 - Q z^-d)(1 + L) / ((1 - Q z^-d) + L + Q G_inv P) of the loop models."""
    from hdd_bench.analysis.loop import ObserverOpenLoop, OpenLoop
    from hdd_bench.analysis.metrics import analyze_run
    from hdd_bench.bags.reader import read_run_bag
    from hdd_bench.run.direct import run_direct
    ideal = [("test", {"drive_plant": {"adc.quantize": False, "dac.quantize": False},
                       "accel_pair": {"noise_density": 0.0}})]
    amps = {}
    for cset in ("fb", "dob"):
        cfg = build_run("sine100", cset, layers=ideal, bench={"duration_s": 0.5, "settle_s": 0.2})
        run_direct(cfg, tmp_path / cset)
        amps[cset] = analyze_run(read_run_bag(tmp_path / cset))["pes_amp_um"]
    f = np.array([100.0])
    p = cfg.params
    l_fb = OpenLoop(p["drive_plant"], p["servo"]).response(f)[0]
    l_dob = ObserverOpenLoop(p["drive_plant"], p["servo"], p["disturbance_observer"]).response(f)[0]
    expect = abs((1 + l_fb) / (1 + l_dob))
    assert amps["dob"] / amps["fb"] == pytest.approx(expect, rel=0.03)
    assert expect < 0.25


def test_the_quantized_pes_not_the_observer_itself_rails_the_dac(tmp_path):
    """The observer at Q 5 kHz saturates the DAC on the shock; with an ideal servo ADC it does not,
    and with no disturbance and no noise the PES stays exactly zero. PES noise alone is enough to
    rail it: the inverse's differentiators pass it up to near Nyquist."""
    from hdd_bench.analysis.metrics import analyze_run
    from hdd_bench.bags.reader import read_run_bag
    from hdd_bench.run.direct import run_direct
    sat = {}
    for profile, cset in (("shock", "fb"), ("shock", "dob"), ("shock", "dobideal"), ("quiet", "dob"),
                          ("quiet", "dobnoise")):
        cfg = build_run(profile, cset, bench={"duration_s": 0.3})
        run_direct(cfg, tmp_path / cfg.run_id)
        m = analyze_run(read_run_bag(tmp_path / cfg.run_id))
        sat[cfg.run_id] = m["dac_saturations"]
        if cfg.run_id == "quiet_dob":
            assert m["pes_peak_um"] == 0.0
    assert sat["shock_fb"] == 0 and sat["shock_dobideal"] == 0 and sat["quiet_dob"] == 0
    assert sat["shock_dob"] > 20
    assert sat["quiet_dobnoise"] > 100
