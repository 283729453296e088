"""Fixed IIR feedforward: G_ref (eq. 3.1) from its closed form, the fit, the filter, the effect."""
import numpy as np
import pytest
from scipy import signal

from hdd_bench.analysis.metrics import sine_amplitude
from hdd_bench.bags.reader import read_run_bag
from hdd_bench.run.build import build_run
from hdd_bench.run.direct import run_direct
from hdd_common.params import ConfigError
from hdd_controllers.feedforward import IirFeedforward, design_iir, g_ref
from hdd_plant.actuator import pivot_partial_fractions
from hdd_plant.drive import actuator_params


def k_chain(p):
    return p["amp.k_2"] * p["amp.k_3"] * p["amp.k_a"] * p["amp.k_f"]


def test_g_ref_is_nearly_constant_when_the_rigid_body_counts_once(defaults):
    p = defaults["drive_plant"]
    a = pivot_partial_fractions(actuator_params(p))["a"]
    # G_Fh ~ a / s^2 well below the 2.1 kHz mode: G_ref ~ l_h / (K a)
    const = p["actuator.l_h"] / (k_chain(p) * a)
    h = g_ref(p, np.array([20.0, 100.0, 300.0]))
    np.testing.assert_allclose(np.abs(h), const, rtol=0.01)


def test_g_ref_peaks_at_the_literal_antiresonance(literal):
    f = np.geomspace(20, 60, 2000)
    h = np.abs(g_ref(literal["drive_plant"], f))
    # the lightly damped pole pair of G_ref sits at the antiresonance of G_Fh (~34 Hz undamped)
    assert f[np.argmax(h)] == pytest.approx(33, abs=2.0)
    d = design_iir(literal["drive_plant"], 50e-6)
    pair = [r for r in np.roots(d.den) if abs(r.imag) > 0]
    assert abs(pair[0]) / (2 * np.pi) == pytest.approx(33.6, abs=1.0)
    assert -pair[0].real / abs(pair[0]) < 0.2


@pytest.mark.parametrize("drive", ["defaults", "literal"])
def test_fit_error_over_20hz_to_1khz_is_bounded(drive, request):
    p = request.getfixturevalue(drive)["drive_plant"]
    d = design_iir(p, 50e-6)
    print(f"{drive}: max {d.max_mag_err_db:.4f} dB, {d.max_phase_err_deg:.3f} deg")
    assert d.max_mag_err_db < 0.1 and d.max_phase_err_deg < 1.0
    assert np.all(np.roots(d.den).real < 0) and np.all(np.abs(np.roots(d.a)) < 1)
    # independent check of the error, on a denser grid than the fit used
    f = np.geomspace(20, 1000, 1000)
    fit = signal.freqs(d.num, d.den, 2 * np.pi * f)[1]
    assert np.max(np.abs(20 * np.log10(np.abs(fit / g_ref(p, f))))) < 0.1


def test_discrete_filter_is_the_fit_at_warped_frequency(defaults):
    d = design_iir(defaults["drive_plant"], 50e-6)
    f = np.geomspace(10, 9000, 200)
    zinv = np.exp(-2j * np.pi * f * 50e-6)
    disc = np.polyval(d.b[::-1], zinv) / np.polyval(d.a[::-1], zinv)
    fw = np.tan(np.pi * f * 50e-6) / (np.pi * 50e-6)
    np.testing.assert_allclose(disc, signal.freqs(d.num, d.den, 2 * np.pi * fw)[1], rtol=1e-8)


def test_unstable_or_half_given_coefficients_are_refused():
    with pytest.raises(ConfigError, match="poles"):
        build_run("sine100", "iir", layers=[("t", {"iir_ff": {"b": [1.0], "a": [1.0, -1.5]}})])
    with pytest.raises(ConfigError, match="both b and a"):
        build_run("sine100", "iir", layers=[("t", {"iir_ff": {"b": [1.0]}})])


def test_the_feedforward_cancels_most_of_a_sine(tmp_path):
    amps = {}
    for cset in ("fb", "iir"):
        cfg = build_run("sine100", cset, bench={"duration_s": 0.4, "settle_s": 0.2})
        run_direct(cfg, tmp_path / cset)
        bag = read_run_bag(tmp_path / cset)
        amps[cset] = sine_amplitude(bag.signal("pes")[4000:], 100.0, bag.ts)
        if cset == "iir":
            assert "u_iir" in bag.signals and np.any(bag.signals["u_iir"] != 0)
    # what is left is the sensors' 4.25 % gain error and the ~18 deg of lag in the sensor
    # low-pass, delays and VCM filters that G_ref leaves out: |1 - 1.0425 exp(-j 18 deg)| ~ 0.33
    assert amps["iir"] / amps["fb"] == pytest.approx(0.33, abs=0.06)


def test_core_steps_like_lfilter(defaults):
    d = design_iir(defaults["drive_plant"], 50e-6)
    ff = IirFeedforward(d.to_params())
    x = np.random.default_rng(0).standard_normal(3000)
    np.testing.assert_allclose([ff.step(v) for v in x], signal.lfilter(d.b, d.a, x), rtol=1e-10, atol=1e-15)
