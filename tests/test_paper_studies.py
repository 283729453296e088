"""The report's studies against independent results: the observer's closed forms against simulated
runs, the Wiener optimum against a known FIR and against a frozen run, the in-memory runner against
the direct mode's bag.  Runs are short and simulated in memory (no bag is left behind)."""
from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from hdd_bench.analysis.fxlms_wiener import filtered_regressor, wiener_weights
from hdd_bench.analysis.metrics import analyze_run, reduction_pct, window
from hdd_bench.analysis.observer_alignment import (
    filter_leftover,
    filter_response,
    implied_alignment,
    leftover,
    sine_reduction_pct,
    spectral_ratio,
)
from hdd_bench.bags.reader import read_run_bag
from hdd_bench.run.build import build_run
from hdd_bench.run.direct import run_direct
from hdd_bench.run.offline import run, simulate
from hdd_bench.studies.report_studies import loop_ratio, paper_sine_reductions
from hdd_bench.studies.shock import variants

OBS = {"q_cutoff_hz": 5000.0, "sample_time_s": 50e-6}


def test_an_in_memory_run_is_the_direct_modes_bag_sample_for_sample(tmp_path):
    cfg = build_run("sine100", "fxlmsad", bench={"duration_s": 0.3})
    mem = simulate(cfg, keep=("pes", "base_accel", "u_cmd", "base_accel_meas"))
    run_direct(cfg, tmp_path / "bag")
    bag = read_run_bag(tmp_path / "bag")
    for name in mem.signals:
        assert np.array_equal(mem.signal(name), bag.signal(name)), name
    assert np.array_equal(mem.weights, bag.weights)
    assert np.array_equal(mem.weights_stamps_ns, bag.weights_stamps_ns)
    a, b = analyze_run(mem), analyze_run(bag)
    assert {k: a[k] for k in a if k != "wall_s"} == {k: b[k] for k in b if k != "wall_s"}


def test_a_longer_alignment_delays_the_inverse_and_u_alike():
    plain = build_run("sine100", "dob", bench={"duration_s": 0.3}).params["disturbance_observer"]
    longer = build_run("sine100", "dob", bench={"duration_s": 0.3},
                       layers=[("what-if", {"disturbance_observer": {"alignment_extra_samples": 2}})]
                       ).params["disturbance_observer"]
    assert longer["delay_samples"] == plain["delay_samples"] + 2 == plain["rho"] + plain["sigma"] + 2
    assert longer["inverse.b"] == [0.0, 0.0] + plain["inverse.b"]
    assert longer["inverse.a"] == plain["inverse.a"]


@pytest.mark.parametrize("f_hz", [40.0, 200.0, 1000.0])
def test_the_leftover_in_time_matches_its_frequency_response(f_hz):
    ts = OBS["sample_time_s"]
    t = np.arange(40000) * ts
    y = filter_leftover(np.sin(2 * np.pi * f_hz * t), OBS, 5)[20000:]
    expected = abs(leftover(OBS, f_hz, 5)[0])
    assert np.max(np.abs(y)) == pytest.approx(expected, rel=2e-3)


def test_the_leftover_of_white_noise_from_its_spectrum_matches_the_filtered_record():
    x = np.random.default_rng(3).standard_normal(200000)
    ratio = spectral_ratio(x, OBS["sample_time_s"], lambda f: leftover(OBS, f, 3))
    assert ratio == pytest.approx(np.std(filter_leftover(x, OBS, 3)) / np.std(x), rel=0.01)
    # and the FFT filter is the same system as the recursive one on a trace that dies out
    pulse = np.zeros(4000)
    pulse[100:300] = np.sin(np.pi * np.arange(200) / 200)
    pulse = signal.lfilter([1.0], [1.0, -0.99], pulse)[:4000] * np.exp(-np.arange(4000) / 300)
    assert np.allclose(filter_response(pulse, OBS["sample_time_s"], lambda f: leftover(OBS, f, 3)),
                       filter_leftover(pulse, OBS, 3), atol=1e-9 * np.max(np.abs(pulse)))


def test_table_6_1_implies_an_alignment_of_two_samples_not_the_causal_five():
    d, worst = implied_alignment(OBS, paper_sine_reductions())
    assert d == 2 and worst < 1.0
    assert sine_reduction_pct(OBS, 200.0, 5) < paper_sine_reductions()[200.0] - 15


@pytest.mark.parametrize("extra", [0, 2])
def test_the_closed_form_predicts_the_observer_run_on_a_sine(extra):
    """|1 - Q z^-d| against a simulated run, at the designed d = 5 and a what-if d = 7: within 1 point."""
    layers = [("what-if", {"disturbance_observer": {"alignment_extra_samples": extra}})]
    for prof in ("sine40", "sine100"):
        fb = analyze_run(run(prof, "fb", drive="rigid_once", seed=1, bench={"duration_s": 0.5}))
        bag = run(prof, "dob", drive="rigid_once", seed=1, bench={"duration_s": 0.5}, layers=layers)
        obs = bag.config["params"]["disturbance_observer"]
        assert obs["delay_samples"] == 5 + extra
        closed = sine_reduction_pct(obs, fb["drive_freq_hz"], obs["delay_samples"])
        assert reduction_pct(analyze_run(bag), fb) == pytest.approx(closed, abs=1.0), prof


def test_the_loop_closed_form_predicts_the_observer_on_random_and_shock():
    """(1 + L_fb) / (1 + L_dob) on the measured feedback-only PES against a simulated observer run with
    an ideal PES ADC (the 10-bit PES rails the DAC, which no linear form holds): within 1.5 points."""
    ideal = [("ideal PES ADC", {"drive_plant": {"adc.quantize": False}})]
    for prof, bench in (("random", {"duration_s": 1.5}), ("shock", {})):
        fb = run(prof, "fb", drive="rigid_once", seed=1, bench=bench, layers=ideal)
        ob = run(prof, "dobideal", drive="rigid_once", seed=1, bench=bench)
        ratio = loop_ratio(ob.config["params"])
        x = fb.signal("pes")[window(fb)]
        if prof == "random":
            predicted = 100 * (1 - spectral_ratio(x, fb.ts, ratio))
        else:
            predicted = 100 * (1 - np.max(np.abs(filter_response(x, fb.ts, ratio))) / np.max(np.abs(x)))
        assert reduction_pct(analyze_run(ob), analyze_run(fb)) == pytest.approx(predicted, abs=1.5), prof


@pytest.mark.parametrize("extra", [0, 2])
def test_the_alignment_sweep_predicts_random_and_shock(extra):
    """1 - Q z^-d on the measured feedback-only PES (random: its spectrum; shock: its trace) against an
    observer run aligned by that d, ideal PES ADC: shock within 1.5 points; random within 4, the form
    holding below the observer's bandwidth where most but not all of the random PES lies."""
    ideal = [("ideal PES ADC", {"drive_plant": {"adc.quantize": False}})]
    what_if = [("what-if", {"disturbance_observer": {"alignment_extra_samples": extra}})]
    for prof, bench, tol in (("random", {"duration_s": 1.5}, 4.0), ("shock", {}, 1.5)):
        fb = run(prof, "fb", drive="rigid_once", seed=1, bench=bench, layers=ideal)
        ob = run(prof, "dobideal", drive="rigid_once", seed=1, bench=bench, layers=what_if)
        obs = ob.config["params"]["disturbance_observer"]
        x = fb.signal("pes")[window(fb)]
        d = obs["delay_samples"]
        if prof == "random":
            predicted = 100 * (1 - spectral_ratio(x, fb.ts, lambda f: leftover(obs, f, d)))
        else:
            predicted = 100 * (1 - np.max(np.abs(filter_leftover(x, obs, d))) / np.max(np.abs(x)))
        assert reduction_pct(analyze_run(ob), analyze_run(fb)) == pytest.approx(predicted, abs=tol), (prof, d)


def test_the_wiener_optimum_recovers_a_known_fir():
    rng = np.random.default_rng(7)
    x = rng.standard_normal(6000)
    h = np.array([0.0, 0.5, 0.3, -0.1])            # command-to-PES path at the update period
    g = rng.standard_normal(12)                     # the feedforward that cancels the disturbance
    pes_fb = -signal.lfilter(h, [1.0], signal.lfilter(g, [1.0], x))
    sol = wiener_weights(x, pes_fb, h, every=1, taps=12)
    assert np.allclose(sol.weights, g, atol=1e-8)
    assert sol.rms_ratio < 1e-8
    # a wider FIR finds the same filter with zeros after it
    wide = wiener_weights(x, pes_fb, h, every=1, taps=20)
    assert np.allclose(wide.weights[:12], g, atol=1e-8) and np.allclose(wide.weights[12:], 0, atol=1e-8)


def test_a_command_penalty_trades_pes_for_command():
    rng = np.random.default_rng(8)
    x = signal.lfilter([1.0], [1.0, -0.95], rng.standard_normal(8000))
    h = np.array([0.0, 0.4, 0.2])
    pes_fb = -signal.lfilter(h, [1.0], signal.lfilter([0.3, -0.2, 0.1], [1.0], x)) + 0.01 * rng.standard_normal(8000)
    out = []
    for lam in (0.0, 1e-2, 1e-1, 1.0):
        sol = wiener_weights(x, pes_fb, h, every=1, taps=8, command_penalty=lam)
        y = filtered_regressor(x, np.ones(1), 8) @ sol.weights
        out.append((sol.rms_ratio, float(np.sum(y ** 2))))
    ratios, energies = zip(*out)
    assert list(ratios) == sorted(ratios) and list(energies) == sorted(energies, reverse=True)


def test_the_wiener_prediction_is_what_its_frozen_run_does():
    """The residual promised at the update instants against the same weights run frozen on the bench
    (a penalty that keeps the DAC linear): within 1.5 points."""
    fb_bag = run("random", "fb", drive="rigid_once", seed=1, bench={"duration_s": 1.5},
                 keep=("pes", "pes_adc", "base_accel", "base_accel_meas", "u_cmd"))
    ff = build_run("random", "fxlmsad", bench={"duration_s": 1.5, "seed": 1}).params["fxlms_ff"]
    every = int(round(ff["update_period_s"] / ff["sample_time_s"]))
    sol = wiener_weights(fb_bag.signal("base_accel_meas"), fb_bag.signal("pes_adc"), np.asarray(ff["g_out_hat.impulse"]),
                         every, ff["taps"], window(fb_bag).start, command_penalty=1e-12)
    frozen = analyze_run(run("random", "fxlms", drive="rigid_once", seed=1, bench={"duration_s": 1.5},
                             layers=[("w*", {"fxlms_ff": {"weights": sol.weights.tolist(), "weights_from": ""}})]))
    assert frozen["dac_saturations"] == 0
    assert reduction_pct(frozen, analyze_run(fb_bag)) == pytest.approx(100 * (1 - sol.rms_ratio), abs=1.5)
    assert 100 * (1 - sol.rms_ratio) > 70      # far beyond the 20 s LMS's 63 %: the point of the study


def test_each_shock_variant_changes_only_the_option_it_names():
    base = build_run("shock", "fb").params
    for name, layer in variants(base).items():
        p = build_run("shock", "fb", layers=[(name, layer)] if layer else []).params
        changed = {(node, k) for node in ("shaker", "drive_plant") for k in p[node] if p[node][k] != base[node][k]}
        assert changed == {(node, k) for node, keys in layer.items() for k in keys}, name
