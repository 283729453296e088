"""The track's repeatable runout: the profile against its closed form, the refusals, the plant's
timing (the runout of k in the track of k+1), the PES the feedback loop leaves against
|S(f)| a_n, the metrics, and the same samples in every execution mode."""
import subprocess
import sys

import numpy as np
import pytest

from hdd_bench.analysis import OpenLoop, analyze_run, reduction_pct
from hdd_bench.bags.reader import read_run_bag
from hdd_bench.run.build import build_run
from hdd_bench.run.direct import Cores, run_direct, simulate_block
from hdd_common.params import ConfigError
from hdd_common.wiring import excitation_signal, min_lag, run_topics
from hdd_plant.drive import DrivePlant
from hdd_shaker.profiles import make_profile
from hdd_shaker.schema import SHAKER
from hdd_shaker.shaker import Shaker

TS = 50e-6
AMPS = [2e-6, 0.5e-6, 0.2e-6]
PHASES = [30.0, -75.0, 200.0]
IDEAL = {"adc.quantize": False, "dac.quantize": False, "pes.noise_rms_m": 0.0}


def shaker_params(**over):
    p = {"profile.kind": "runout", "profile.target": "track", "profile.runout_amplitudes_m": AMPS,
         "profile.runout_phases_deg": PHASES}
    p.update({k.replace("__", "."): v for k, v in over.items()})
    return SHAKER.validate(p, "test")


def closed_form(k: np.ndarray, f_spin: float, amps, phases_deg) -> np.ndarray:
    """sum_n a_n sin(2 pi n f t + phi_n) at t = k Ts."""
    t = k * TS
    return sum(a * np.sin(2 * np.pi * n * f_spin * t + np.radians(ph))
               for n, (a, ph) in enumerate(zip(amps, phases_deg), start=1))


def test_the_profile_is_the_sum_of_its_harmonics_in_any_blocks():
    n = 12_345
    want = closed_form(np.arange(n), 60.0, AMPS, PHASES)
    whole = make_profile(shaker_params(), 1).block(n)
    np.testing.assert_allclose(whole, want, rtol=0, atol=1e-12 * sum(AMPS))
    pieces = make_profile(shaker_params(), 1)
    sizes = [1, 7, 333, 2000, 1, 4999]
    got = np.concatenate([pieces.block(m) for m in sizes] + [pieces.block(n - sum(sizes))])
    np.testing.assert_array_equal(got, whole)
    # the shaker hands the profile out as it is: the track is no table, so no washout
    shaker = Shaker(shaker_params())
    np.testing.assert_array_equal(np.concatenate([shaker.block(m) for m in (3, 2500, n - 2503)]), whole)


def test_a_spindle_frequency_of_its_own_and_other_harmonics():
    x = make_profile(shaker_params(profile__spindle_hz=90.0, profile__runout_amplitudes_m=[1e-6, 0.0, 0.0, 3e-7],
                                   profile__runout_phases_deg=[0.0, 0.0, 0.0, 90.0]), 1).block(4000)
    np.testing.assert_allclose(x, closed_form(np.arange(4000), 90.0, [1e-6, 0, 0, 3e-7], [0, 0, 0, 90]),
                               rtol=0, atol=1e-18)


@pytest.mark.parametrize("layer,key,fix", [
    ({"profile.target": "base"}, "profile.kind = runout", "shaker.profile.target: track"),
    ({"profile.target": "plant_input"}, "profile.kind = runout", "shaker.profile.target: track"),
    ({"profile.spindle_hz": 4000.0}, "profile.spindle_hz = 4000", "below 3333.33 Hz"),
    ({"profile.runout_phases_deg": [0.0]}, "profile.runout_phases_deg", "one phase per entry"),
    ({"profile.runout_amplitudes_m": [], "profile.runout_phases_deg": []}, "profile.runout_amplitudes_m",
     "at least one harmonic"),
])
def test_a_runout_that_cannot_run_is_refused_naming_the_key(layer, key, fix):
    with pytest.raises(ConfigError) as err:
        build_run("runout", "fb", layers=[("test", {"shaker": layer})])
    assert key in str(err.value) and fix in str(err.value), str(err.value)


@pytest.mark.parametrize("kind", ["sine", "stepped", "random_uniform"])
def test_the_track_takes_the_runout_alone(kind):
    with pytest.raises(ConfigError, match="profile.target = track .*set shaker.profile.kind: runout"):
        build_run("sine100", "fb", layers=[("test", {"shaker": {"profile.kind": kind, "profile.target": "track"}})])


def test_the_runout_is_a_hidden_topic_of_its_own():
    assert excitation_signal("track") == "runout_m"
    names = [t.name for t in run_topics("track", {})]
    assert "/shaker/track_runout" in names
    assert "/shaker/table_accel" not in names and "/shaker/input_injection" not in names
    assert "/shaker/track_runout" not in [t.name for t in run_topics("base", {})]
    assert "/shaker/track_runout" not in [t.name for t in run_topics("plant_input", {})]
    assert min_lag("runout_m", set()) is None         # no controller reads the true runout


def test_the_runout_of_sample_k_is_in_the_track_of_k_plus_1(defaults):
    plant = DrivePlant({**defaults["drive_plant"], **IDEAL})
    y0 = plant.output()
    assert y0.track_m == 0.0 and y0.pes_true_m == 0.0
    plant.update(0.0, 0.0, 0.0, 1e-6)
    y1 = plant.output()
    # no command, no table motion: the head and the base stand still, the track is the runout
    assert y1.track_m == 1e-6 and y1.pes_true_m == -1e-6
    plant.update(0.0, 0.0, 0.0, -3e-7)
    assert plant.output().track_m == -3e-7
    plant.update(0.0, 0.0, 0.0, 0.0)
    assert plant.output().track_m == 0.0


def test_feedback_leaves_the_sensitivity_times_the_runout(tmp_path):
    """PES = x_h - x_t with x_t[k] = ... + r[k-1]: closed through the servo, PES = -z^-1 S r with
    S = 1 / (1 + L), so the amplitude at each harmonic is |S(n f)| a_n (|z^-1| = 1) and the
    phase that of -z^-1 S."""
    cfg = build_run("runout", "fb", bench={"duration_s": 0.2, "settle_s": 0.1},
                    layers=[("test", {"drive_plant": IDEAL, "shaker": {"profile.runout_phases_deg": PHASES}})])
    assert run_direct(cfg, tmp_path / "r").status == "ok"
    bag = read_run_bag(tmp_path / "r")
    n = 2000                           # the last 0.1 s: exactly 6 revolutions at 60 Hz, 20 kHz
    pes, runout = bag.signal("pes")[-n:], bag.signal("runout_m")[-n:]
    np.testing.assert_allclose(bag.signal("runout_m"), closed_form(np.arange(cfg.samples), 60.0, AMPS, PHASES),
                               rtol=0, atol=1e-12 * sum(AMPS))
    # a DFT over whole revolutions: harmonic h of 60 Hz is bin 6 h
    pes_f, run_f = np.fft.rfft(pes) * 2 / n, np.fft.rfft(runout) * 2 / n
    ol = OpenLoop(cfg.params["drive_plant"], cfg.params["servo"])
    metrics = analyze_run(bag)
    for h, a in ((1, AMPS[0]), (2, AMPS[1])):
        f = 60.0 * h
        s = 1.0 / (1.0 + ol.response(np.array([f]))[0])
        delay = np.exp(-2j * np.pi * f * TS)
        assert abs(pes_f[6 * h]) == pytest.approx(abs(s) * a * abs(delay), rel=0.01)
        assert abs(run_f[6 * h]) == pytest.approx(a, rel=1e-9)
        ratio = pes_f[6 * h] / run_f[6 * h]
        assert np.degrees(np.angle(ratio / (-delay * s))) == pytest.approx(0.0, abs=0.2)
        # the metric's lock-in over the analysed window's whole revolutions
        assert metrics["pes_harmonics_um"][h - 1] == pytest.approx(abs(pes_f[6 * h]) * 1e6, rel=1e-6)
        assert metrics["runout_harmonics_um"][h - 1] == pytest.approx(a * 1e6, rel=1e-6)
    amps = np.asarray(metrics["pes_harmonics_um"])
    assert len(amps) == 3 and metrics["spindle_hz"] == 60.0
    assert metrics["pes_rro_um"] == pytest.approx(np.sqrt(np.sum(amps ** 2) / 2), rel=1e-12)
    # with no noise and ideal converters the PES is its repeatable part
    assert metrics["pes_rms_um"] == pytest.approx(metrics["pes_rro_um"], rel=1e-4)


def test_the_reduction_of_a_runout_run_is_on_its_repeatable_pes():
    fb = {"profile": "runout", "pes_rro_um": 0.1, "pes_rms_um": 0.2, "pes_amp_um": None, "base_accel_rms_g": 1e-5}
    run = {**fb, "pes_rro_um": 0.025, "pes_rms_um": 0.19}
    assert reduction_pct(run, fb) == pytest.approx(75.0)
    assert reduction_pct(run, {**fb, "pes_rro_um": 0.0}) is None


def _short_runout(**bench):
    return build_run("runout", "fb", bench={"duration_s": 0.05, "settle_s": 0.0, **bench})


def test_the_python_per_sample_path_gives_the_fused_loops_floats():
    cfg = _short_runout()
    fused, python = Cores(cfg), Cores(cfg)
    python.layout.compiled = False
    outs = {}
    for name, cores in (("fused", fused), ("python", python)):
        exc = cores.shaker.block(700)
        outs[name] = {s: np.zeros(700) for s in cores.layout.signals}
        simulate_block(cores, exc, "track", outs[name], 0, 700)
    assert np.any(outs["fused"]["track"] != 0)
    for s in fused.layout.signals:
        np.testing.assert_array_equal(outs["python"][s], outs["fused"][s], err_msg=s)


def test_direct_and_single_mode_record_the_same_runout_samples(tmp_path):
    import os
    env = {k: v for k, v in os.environ.items() if k != "ROS_DOMAIN_ID"}
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    bags = {}
    for mode in ("direct", "single"):
        r = subprocess.run([sys.executable, "-m", "hdd_bench.cli", "run", "--profile", "runout", "--controllers", "fb",
                            "--duration", "0.05", "--set", "bench.settle_s=0.0", "--mode", mode,
                            "--out", str(tmp_path / mode)], capture_output=True, text=True, timeout=300, env=env)
        assert r.returncode == 0, r.stderr[-2000:]
        bags[mode] = read_run_bag(tmp_path / mode / "runout_fb")
    ref = bags["direct"]
    assert "/shaker/track_runout" in ref.stamps_ns and "/shaker/table_accel" not in ref.stamps_ns
    assert ref.config["samples"] == 1000
    bag = bags["single"]
    assert bag.status["status"] == "ok" and bag.config["mode"] == "single"
    assert set(bag.signals) == set(ref.signals)
    for sig, values in ref.signals.items():
        np.testing.assert_array_equal(bag.signals[sig], values, err_msg=sig)
    # the track moved by the runout, one sample late: the table stood still
    np.testing.assert_allclose(ref.signal("track")[1:], ref.signal("runout_m")[:-1], rtol=0, atol=5e-9)
