"""The peak filter example (examples/peak_filter): its band-pass against scipy's frequency
response, its phase match against the servo's own response, its compiled step against
``scipy.signal.lfilter`` of the linear model it declares, its design hook on the run's profile,
and a run on the 100 Hz sine against the closed-loop sensitivities of the loop with and without it."""
import math
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy import signal
from scipy.optimize import brentq

from hdd_bench.analysis import OpenLoop
from hdd_bench.bags.reader import read_run_bag
from hdd_bench.core import Catalogue
from hdd_bench.run import build_run
from hdd_bench.run.session import Bench, controller_set
from hdd_common.params import ConfigError
from hdd_common.registry import load_spec
from hdd_controllers.lead_lag import LeadLagServo

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "examples" / "peak_filter"))      # the example, without installing it
from peak_filter.core import PeakFilter, peak_filter_step  # noqa: E402 - from examples/, put on sys.path above
from peak_filter.design import bandpass, filter_coefficients, phase_match, target_response  # noqa: E402

SPEC = load_spec("peak_filter.plugin:CONTROLLER")
CATALOGUE = Catalogue.load(extra={SPEC.name: SPEC})
TS = 50e-6
PF = ["servo", "peak_filter"]


def freqz_at(b, a, f_hz, ts=TS):
    """scipy's response of ``b/a`` (ascending powers of z^-1) at ``f_hz`` [Hz]."""
    return signal.freqz(b, a, worN=np.atleast_1d(np.asarray(f_hz, dtype=float)), fs=1.0 / ts)[1]


def designed(profile="sine100", **params):
    """The run's designed peak_filter parameters and the whole run configuration."""
    layers = [("test", {"peak_filter": params})] if params else []
    run = build_run(profile, _set(), layers=layers, catalogue=CATALOGUE)
    return run.params["peak_filter"], run


def _set():
    """The unnamed set servo + peak_filter, as ``Bench.run(profile, PF)`` makes it."""
    return controller_set(PF, CATALOGUE)


@pytest.mark.parametrize("f0, width", [(100.0, 5.0), (60.0, 1.0), (40.0, 20.0), (1000.0, 50.0), (8000.0, 400.0)])
def test_the_band_pass_is_one_at_f0_and_its_3db_width_is_width_hz(f0, width):
    b, a = bandpass(f0, width, TS)
    h0 = freqz_at(b, a, f0)[0]
    assert abs(h0 - 1.0) < 1e-9                  # unit gain, zero phase at the centre

    def half_power(f):
        return abs(freqz_at(b, a, f)[0]) ** 2 - 0.5

    # the two -3 dB edges, found on scipy's response on each side of the peak
    lo = brentq(half_power, f0 - 5 * width if f0 > 5 * width else 1e-3, f0, xtol=1e-10)
    hi = brentq(half_power, f0, min(f0 + 5 * width, 0.5 / TS - 1e-3), xtol=1e-10)
    assert hi - lo == pytest.approx(width, rel=1e-7)
    # stable: both poles inside the unit circle
    assert np.max(np.abs(np.roots(a))) < 1.0


def test_the_filter_at_f0_is_the_servos_response_times_g():
    servo = build_run("sine100", "fb").params["servo"]
    for f0, gain_db in ((100.0, 20.0), (60.0, 12.0), (440.0, 6.0)):
        # C from the servo's own coefficients, by scipy; g from the gain in dB
        s = LeadLagServo(servo)
        c = (10 ** (gain_db / 20) - 1) * s.input_gain * freqz_at(s.filter.b, s.filter.a, f0)[0]
        assert target_response(servo, f0, gain_db) == pytest.approx(c, rel=1e-12)
        alpha, beta = phase_match(c, f0, TS)
        b, a = filter_coefficients(f0, 5.0, alpha, beta, TS)
        assert freqz_at(b, a, f0)[0] == pytest.approx(c, rel=1e-9)
        # hence the feedback at f0 is the servo's times 10^(gain_db/20)
        total = s.input_gain * freqz_at(s.filter.b, s.filter.a, f0)[0] + freqz_at(b, a, f0)[0]
        assert total / (c / (10 ** (gain_db / 20) - 1)) == pytest.approx(10 ** (gain_db / 20), rel=1e-9)


def test_the_compiled_step_is_lfilter_of_the_declared_linear_model():
    p, _ = designed("sine100")
    b, a = SPEC.linear_model(p)["pes_adc"]
    x = np.random.default_rng(7).normal(0.0, 1e-7, 4000)        # PES readings [m]
    want = signal.lfilter(b, a, x)
    core = SPEC.make_core(p)
    core.precompile()
    got = np.array([core.step(v) for v in x])
    np.testing.assert_array_equal(got, want)       # the same transposed direct form, operation for operation
    fresh = PeakFilter(p)
    got_kernel = np.array([peak_filter_step(fresh.kernel, k, v) for k, v in enumerate(x)])
    np.testing.assert_array_equal(got_kernel, want)


@pytest.mark.parametrize("profile, f0", [("sine100", 100.0), ("sine40", 40.0), ("converge40", 40.0),
                                         ("runout", 60.0), ("random", 100.0)])
def test_the_design_takes_f0_from_the_profile(profile, f0):
    p, run = designed(profile)
    assert p["freq_hz"] == f0
    shaker = run.params["shaker"]
    if shaker["profile.kind"] == "runout":
        assert f0 == shaker["profile.spindle_hz"]
    # and alpha, beta match F to g C at that frequency
    b, a = SPEC.linear_model(p)["pes_adc"]
    c = (10 ** (p["gain_db"] / 20) - 1) * LeadLagServo(run.params["servo"]).freqresp(np.array([f0]))[0]
    assert freqz_at(b, a, f0)[0] == pytest.approx(c, rel=1e-9)


def test_the_design_keeps_the_declared_frequency_when_told_to():
    p, _ = designed("sine100", freq_from_profile=False, freq_hz=250.0)
    assert p["freq_hz"] == 250.0
    p, _ = designed("random", freq_hz=75.0)       # a profile without one frequency: the declared one
    assert p["freq_hz"] == 75.0


def test_the_design_refuses_f0_at_nyquist_and_a_band_reaching_0_hz():
    with pytest.raises(ConfigError, match=r"freq_hz = 10000 Hz .* not below Nyquist, 10000 Hz"):
        designed("random", freq_hz=10000.0)
    with pytest.raises(ConfigError, match=r"freq_hz = 12000 Hz \(peak_filter.freq_hz\) is not below Nyquist"):
        designed("sine100", freq_from_profile=False, freq_hz=12000.0)
    with pytest.raises(ConfigError, match=r"width_hz = 40 Hz is not below the centre frequency 40 Hz"):
        designed("sine40", width_hz=40.0)


def test_alpha_and_beta_are_the_designs_own():
    p, _ = designed("sine100")
    again, _ = designed("sine100", alpha=p["alpha"], beta=p["beta"])        # a bag's recorded values
    assert (again["alpha"], again["beta"]) == (p["alpha"], p["beta"])
    with pytest.raises(ConfigError, match=r"alpha = 1\.0, beta = 2\.0 V/m: these are designed .* gain_db"):
        designed("sine100", alpha=1.0, beta=2.0)


def closed_loop_poles(run):
    """Poles of the plant closed by servo + peak filter, built here from the plant's model and the
    two controllers' coefficients (u = (C + F) y)."""
    ol = OpenLoop(run.params["drive_plant"], run.params["servo"])
    s = ol.servo
    bc, ac = s.input_gain * s.filter.b, s.filter.a
    bf, af = SPEC.linear_model(run.params["peak_filter"])["pes_adc"]
    num = np.polyadd(np.convolve(bc, af)[::-1], np.convolve(bf, ac)[::-1])[::-1]
    den = np.convolve(ac, af)
    den = np.concatenate([den, np.zeros(num.size - den.size)])
    sa, sb, sc, sd = signal.tf2ss(num, den)
    pm = ol.plant_model
    return np.linalg.eigvals(np.block([[pm.A + pm.B @ (sd * pm.C), pm.B @ sc], [sb @ pm.C, sa]]))


def test_the_bench_refuses_the_band_that_destabilizes_the_loop():
    """A 20 Hz band at 40 Hz reaches down where the servo's lag leaves little phase: the loop's
    poles leave the unit circle, and the bench refuses the run; 5 Hz there is stable and runs."""
    layers = [("test", {"peak_filter": {"width_hz": 20.0}})]
    wide = build_run("sine40", _set(), layers=layers, bench={"allow_unstable": True}, catalogue=CATALOGUE)
    assert np.max(np.abs(closed_loop_poles(wide))) > 1.0
    with pytest.raises(ConfigError, match="unstable"):
        build_run("sine40", _set(), layers=layers, catalogue=CATALOGUE)
    _, narrow = designed("sine40")
    assert np.max(np.abs(closed_loop_poles(narrow))) < 1.0


def test_a_run_on_the_100_hz_sine_cuts_the_pes_as_the_sensitivities_say(tmp_path):
    options = dict(duration_s=0.3, bench={"settle_s": 0.1})
    with Bench("direct", tmp_path, controllers={SPEC.name: SPEC}) as bench:
        fb = bench.run("sine100", "fb", **options)
        pf = bench.run("sine100", PF, **options)
        cfg = bench.configure("sine100", PF, **options)
    assert fb.ok and pf.ok, (fb.status, pf.status)
    measured = 100.0 * (1.0 - pf.metrics["pes_amp_um"] / fb.metrics["pes_amp_um"])
    assert pf.reduction_pct == pytest.approx(measured)
    assert measured >= 80.0
    # the closed form: the disturbance reaches the PES through S = 1/(1 + L), L = -C P without
    # and -(C + F) P with the filter
    p = cfg.params
    ol = OpenLoop(p["drive_plant"], p["servo"])
    f = np.array([100.0])
    plant, servo = ol.plant_response(f)[0], ol.controller_response(f)[0]
    b, a = SPEC.linear_model(p["peak_filter"])["pes_adc"]
    ratio = abs(1.0 - servo * plant) / abs(1.0 - (servo + freqz_at(b, a, f)[0]) * plant)
    assert measured == pytest.approx(100.0 * (1.0 - ratio), abs=1.0)
    # what ran is the linear model: the recorded command is the filter of the recorded PES reading
    bag = read_run_bag(pf.bag)
    np.testing.assert_array_equal(bag.signals["u_pf"], signal.lfilter(b, a, bag.signals["pes_adc"]))
    assert math.isclose(bag.config["params"]["peak_filter"]["freq_hz"], 100.0)


def test_the_same_samples_in_every_mode(tmp_path, monkeypatch):
    # the nodes of processes mode load the declaration by its locator, peak_filter.plugin:CONTROLLER
    monkeypatch.setenv("PYTHONPATH", str(ROOT / "examples" / "peak_filter"))
    samples = {}
    for mode in ("direct", "single", "processes"):
        with Bench(mode, tmp_path / mode, controllers={SPEC.name: SPEC}) as bench:
            out = bench.run("sine100", PF, duration_s=0.02, bench={"settle_s": 0.0})
        assert out.ok, (mode, out.status)
        bag = read_run_bag(out.bag)
        samples[mode] = bag.signals
        if mode == "direct":     # the compiled step joined the fused loop: no per-sample note
            assert not any("peak_filter" in w for w in bag.status.get("warnings", []))
    assert np.any(samples["direct"]["u_pf"] != 0)
    for mode in ("single", "processes"):
        assert set(samples[mode]) == set(samples["direct"])
        for name, values in samples["direct"].items():
            np.testing.assert_array_equal(samples[mode][name], values, err_msg=f"{mode}: {name}")


def test_the_example_campaign_is_valid_and_small():
    from hdd_bench.plans import load_campaign
    _, runs = load_campaign(ROOT / "examples" / "peak_filter" / "campaign.yaml", controllers={SPEC.name: SPEC})
    ids = {r.run_id for r in runs}
    assert {"runout_fb", "sine100_pf", "sine40_pf", "runout_pf~width_hz=1", "runout_pf~width_hz=20"} <= ids
    widths = sorted(r.params["peak_filter"]["width_hz"] for r in runs if r.profile == "runout" and "peak_filter" in r.specs)
    assert widths == [1.0, 5.0, 20.0]
    # f0 followed each run's profile: the spindle on the runout, the sine elsewhere
    for r in runs:
        if "peak_filter" in r.specs:
            shaker = r.params["shaker"]
            want = shaker["profile.spindle_hz"] if shaker["profile.kind"] == "runout" else shaker["profile.freq_hz"]
            assert r.params["peak_filter"]["freq_hz"] == want
    assert sum(r.bench["duration_s"] for r in runs) <= 5.0          # a few simulated seconds (17.5 MB each)
