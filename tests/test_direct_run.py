"""Closed-loop runs against the loop model: PES = -S(e^jwT) x_track, x_track = l_h theta_b."""
import numpy as np
import pytest

from hdd_bench.analysis.loop import OpenLoop
from hdd_bench.analysis.metrics import sine_amplitude, sine_phasor
from hdd_bench.bags.reader import read_run_bag
from hdd_bench.run.build import build_run
from hdd_bench.run.direct import run_direct


def predicted_pes_per_base_accel(params, f):
    ol = OpenLoop(params["drive_plant"], params["servo"])
    s = 1.0 / (1.0 + ol.response(np.array([f]))[0])
    # PES = x_h - x_t = -S x_t with x_t = l_h theta'' / (jw)^2
    return -s * params["drive_plant"]["actuator.l_h"] / -(2 * np.pi * f) ** 2


@pytest.mark.parametrize("profile,drive,f", [("sine100", "rigid_once", 100.0), ("sine40", "literal", 40.0)])
def test_sine_pes_matches_the_sensitivity_function(profile, drive, f, tmp_path):
    cfg = build_run(profile, "fb", drive=drive, bench={"duration_s": 0.4, "settle_s": 0.2},
                    layers=[("test", {"drive_plant": {"adc.quantize": False, "dac.quantize": False}})])
    run_direct(cfg, tmp_path / "b")
    bag = read_run_bag(tmp_path / "b")
    w = slice(int(0.2 / bag.ts), None)
    pes = sine_phasor(bag.signal("pes")[w], f, bag.ts)
    acc = sine_phasor(bag.signal("base_accel")[w], f, bag.ts)
    want = predicted_pes_per_base_accel(cfg.params, f)
    # the reaction torque and the loop's own effect on the base are left out of the prediction (< 0.1 %)
    assert abs(pes / acc) == pytest.approx(abs(want), rel=5e-3)
    assert np.angle(pes / acc / want) == pytest.approx(0.0, abs=np.radians(0.5))


def test_quantized_converters_change_the_sine_amplitude_little(tmp_path):
    cfg = build_run("sine100", "fb", bench={"duration_s": 0.4, "settle_s": 0.2})
    run_direct(cfg, tmp_path / "q")
    bag = read_run_bag(tmp_path / "q")
    w = slice(int(0.2 / bag.ts), None)
    amp = sine_amplitude(bag.signal("pes")[w], 100.0, bag.ts)
    acc = sine_amplitude(bag.signal("base_accel")[w], 100.0, bag.ts)
    assert amp / acc == pytest.approx(abs(predicted_pes_per_base_accel(cfg.params, 100.0)), rel=0.01)
    # the servo reads the 10-bit ADC: its PES differs from the true one by at most half a count
    lsb_m = 10.0 / 1024 / 0.11e6
    assert np.max(np.abs(bag.signal("pes_adc") - bag.signal("pes"))) <= lsb_m / 2 + 1e-15


def test_every_topic_has_one_message_per_sample(tmp_path):
    cfg = build_run("shock", "fb", bench={"duration_s": 0.06})
    run_direct(cfg, tmp_path / "s")
    bag = read_run_bag(tmp_path / "s")
    n = cfg.samples
    assert n == 1200
    for topic, stamps in bag.stamps_ns.items():
        if topic.startswith("/bench"):
            continue
        np.testing.assert_array_equal(stamps, np.arange(n) * 50_000)


def test_stepped_input_injection_records_its_topic(tmp_path):
    cfg = build_run("inputfr", "fb", layers=[("test", {"shaker": {"profile.points": 3, "profile.f_start_hz": 100.0,
                                                                  "profile.f_stop_hz": 400.0}})])
    run_direct(cfg, tmp_path / "i")
    bag = read_run_bag(tmp_path / "i")
    assert "/shaker/input_injection" in bag.stamps_ns and "/shaker/table_accel" not in bag.stamps_ns
    assert np.max(np.abs(bag.signal("injection_v"))) == pytest.approx(0.05, rel=1e-3)


def test_dac_saturation_is_counted_from_the_recorded_commands(tmp_path):
    from hdd_bench.analysis.metrics import analyze_run
    calm = build_run("shock", "fb", bench={"duration_s": 0.08})
    hard = build_run("shock", "fb", bench={"duration_s": 0.08},
                     layers=[("test", {"shaker": {"profile.peak_g": 20.0, "profile.accept_shock_g": 20.0}})])   # non-operating
    run_direct(calm, tmp_path / "calm")
    run_direct(hard, tmp_path / "hard")
    calm_bag, hard_bag = read_run_bag(tmp_path / "calm"), read_run_bag(tmp_path / "hard")
    assert analyze_run(calm_bag)["dac_saturations"] == 0
    n = analyze_run(hard_bag)["dac_saturations"]
    assert n > 0
    assert n == np.count_nonzero(np.abs(hard_bag.signal("u_cmd") - hard_bag.signal("dac_v")) > 5 / 1024)
