"""The linear loop of any controller set (hdd_bench.analysis.linear_loop) against independent
closed forms, the simulated runs, and the stability check before a run."""
import dataclasses
import json

import numpy as np
import pytest
from scipy import signal

from hdd_bench.analysis import LinearLoop, ObserverOpenLoop, OpenLoop, closed_form_reduction_pct, tdf2_realization
from hdd_bench.analysis.linear_loop import controller_state_space
from hdd_bench.api import Bench, linear_loop
from hdd_bench.core import Catalogue
from hdd_bench.run import build_run, impulse_check, loop_verdict
from hdd_common.controller import ControllerSpec, Input
from hdd_common.params import ConfigError, Param, Schema
from hdd_shaker.profiles import g_to_rad_s2

F = np.geomspace(5.0, 9000.0, 60)
SINES_HZ = (40, 100, 200)


def test_the_feedback_loop_is_the_servo_and_plant_closed_form():
    """fb: L = -C P from the servo's own coefficients and the plant's delay-line model
    (analysis.loop.OpenLoop, built without the declared models), and the same closed-loop poles."""
    cfg = build_run("sine100", "fb")
    loop = LinearLoop(cfg.params, cfg.specs)
    ref = OpenLoop(cfg.params["drive_plant"], cfg.params["servo"])
    np.testing.assert_allclose(loop.loop_gain(F), ref.response(F), rtol=1e-9)
    ours, theirs = np.sort_complex(loop.poles), np.sort_complex(ref.closed_loop_poles())
    # the linear loop also holds the runout's hold (a pole at 0) and the sensors (their own poles)
    for p in theirs:
        assert np.min(np.abs(ours - p)) < 1e-7
    assert loop.stable


def test_the_observer_loop_is_eq_5_15_closed_form():
    """dob: L = -P (C - Q G_inv) / (1 - Q z^-d) (ObserverOpenLoop), from the observer's two declared
    paths (pes_adc and u_servo[k-1]) over their common denominator."""
    cfg = build_run("sine100", "dob")
    loop = LinearLoop(cfg.params, cfg.specs)
    p = cfg.params
    ref = ObserverOpenLoop(p["drive_plant"], p["servo"], p["disturbance_observer"])
    np.testing.assert_allclose(loop.loop_gain(F), ref.response(F), rtol=1e-8)


def test_a_multi_input_realization_is_each_paths_transfer_function():
    rng = np.random.default_rng(1)
    a = np.poly([0.9, 0.5 + 0.3j, 0.5 - 0.3j]).real
    nums = [rng.normal(size=4), rng.normal(size=2)]
    ss = tdf2_realization(nums, a, 1e-3)
    assert ss.n_states == 3
    w = np.linspace(0.01, 3.1, 40)
    resp = ss.freqresp(w / (2 * np.pi * 1e-3))
    for i, b in enumerate(nums):
        _, h = signal.freqz(b, a, worN=w)
        np.testing.assert_allclose(resp[:, 0, i], h, rtol=1e-10)


def _spec(name, model, inputs=(Input("pes_adc"),), command=None, in_loop=True, core=None):
    schema = Schema(name, "test", (Param("sample_time_s", "float", 50e-6, "s", "base period", min=1e-6, max=1e-3),
                                   Param("gain", "float", 1.0, "1", "gain"),
                                   Param("width_hz", "float", 0.5, "Hz", "resonance width", min=0, min_open=True)))
    return ControllerSpec(name, "test", schema, inputs=inputs, command=command or f"u_{name}",
                          make_core=core or (lambda p: None), in_loop=in_loop, linear_model=model)


def test_a_declared_lag_is_added_by_the_bench():
    spec = _spec("lagged", lambda p: {"u_servo": ([0.0, 2.0], [1.0])}, inputs=(Input("u_servo", lag=3),))
    ss = controller_state_space(spec, {"sample_time_s": 1e-3}, 1e-3)
    f = np.array([10.0, 100.0])
    z = np.exp(2j * np.pi * f * 1e-3)
    np.testing.assert_allclose(ss.freqresp(f)[:, 0, 0], 2.0 * z ** -4, rtol=1e-12)


def test_l_s_t_as_python_control_objects_and_their_export(tmp_path):
    loop = linear_loop("dob")
    cs = loop.control_systems()
    f = np.array([50.0, 700.0, 3000.0])
    z = np.exp(2j * np.pi * f * loop.ts)
    np.testing.assert_allclose(cs["L"](z), loop.loop_gain(f), rtol=1e-8)
    np.testing.assert_allclose(cs["S"](z) + cs["T"](z), 1.0, atol=1e-9)
    np.testing.assert_allclose(cs["S"](z), 1.0 / (1.0 + loop.loop_gain(f)), rtol=1e-8)
    npz = np.load(loop.export(tmp_path / "dob.npz", f))
    np.testing.assert_allclose(npz["L_response"], loop.loop_gain(f), rtol=1e-12)
    assert npz["L_A"].shape[0] == npz["L_A"].shape[1] > 0 and float(npz["dt"]) == loop.ts
    rows = (tmp_path / "dob.csv")
    loop.export(rows, f)
    lines = rows.read_text().splitlines()
    assert lines[0].startswith("f_hz,L_mag_db,L_phase_deg,S_mag_db") and len(lines) == 1 + f.size
    assert abs(float(lines[1].split(",")[1]) - 20 * np.log10(abs(loop.loop_gain(f[:1])[0]))) < 1e-4


def _frozen_fxlms_weights() -> list:
    """An FIR on the FxLMS's 100 us grid: the IIR design's impulse response, cut to 40 taps (4 ms,
    shorter than its slow poles need, so it amplifies the PES where the IIR reduces it; any weights
    that change the PES do for the comparison)."""
    ff = build_run("sine100", "iir").params["iir_ff"]
    h = signal.lfilter(ff["b"], ff["a"], np.r_[1.0, np.zeros(79)])
    return list(2.0 * h[::2][:40])


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    """PES amplitudes of short direct runs of each set on the sines [um]."""
    out = tmp_path_factory.mktemp("linear_loop")
    w = _frozen_fxlms_weights()
    sets = {"fb": ("fb", None), "iir": ("iir", None), "dob": ("dob", None), "dobrobust": ("dobrobust", None),
            "fxlms": (["servo", "fxlms_ff"], {"fxlms_ff": {"mode": "frozen", "weights": w}}),
            "peak_filter": ("servo+peak_filter", None)}
    amp = {}
    with Bench("direct", out) as bench:
        for f in SINES_HZ:
            for label, (ctrl, params) in sets.items():
                res = bench.run(f"sine{f}", ctrl, duration_s=0.5, bench={"settle_s": 0.25}, params=params,
                                run_id=f"sine{f}_{label}")
                assert res.ok, res.status
                amp[(f, label)] = res.metrics["pes_amp_um"]
    return sets, amp


def test_the_closed_form_reduction_matches_the_simulated_run_within_one_point(simulated):
    """For each built-in set (the FxLMS frozen at given weights: an adapting one is no LTI system)
    and the peak-filter example, the declared models' reduction at 40, 100 and 200 Hz against the
    runs' (10-bit PES, DAC); each set designed for its profile (the peak filter tunes to it)."""
    sets, amp = simulated
    fb_cfg = build_run("sine100", "fb")
    fb = LinearLoop(fb_cfg.params, fb_cfg.specs)
    fs = np.array(SINES_HZ, dtype=float)
    # the absolute level too: 1 G at the G radius through the closed loop
    level = g_to_rad_s2(1.0, fb_cfg.params["shaker"]["g_radius_m"])
    np.testing.assert_allclose(np.abs(fb.response(fs)) * level * 1e6, [amp[(f, "fb")] for f in SINES_HZ], rtol=0.01)
    for label, (ctrl, params) in sets.items():
        if label == "fb":
            continue
        predicted = []
        for f in SINES_HZ:
            cfg = build_run(f"sine{f}", ctrl, layers=[("test", params)] if params else [])
            predicted.append(closed_form_reduction_pct(LinearLoop(cfg.params, cfg.specs), fb, [float(f)])[0])
        predicted = np.array(predicted)
        measured = [100 * (1 - amp[(f, label)] / amp[(f, "fb")]) for f in SINES_HZ]
        assert np.max(np.abs(predicted - measured)) < 1.0, (label, predicted, measured)
        assert np.min(np.abs(predicted)) > 5.0, (label, predicted)      # each set changes the PES


class _AddOn:
    """u = gain * BP(z) * u_servo[k-1] in Python (no compiled step, no model unless declared)."""

    def __init__(self, params, b, a):
        self.g, self.b, self.a = params["gain"], np.asarray(b), np.asarray(a)
        self.zi = np.zeros(max(len(b), len(a)) - 1)

    def step(self, u_servo_prev):
        y, self.zi = signal.lfilter(self.b, self.a, [u_servo_prev], zi=self.zi)
        return self.g * float(y[0])


def _resonance(p):
    """A unit-peak band-pass at 60 Hz, ``width_hz`` wide (-3 dB)."""
    ts = p["sample_time_s"]
    return signal.iirpeak(60.0, 60.0 / p["width_hz"], fs=1.0 / ts)


def _add_on(name, declared: bool, gain: float, width_hz: float = 0.5):
    def make(p):
        return _AddOn(p, *_resonance(p))

    def model(p):
        b, a = _resonance(p)
        return {"u_servo": (p["gain"] * b, a)}

    spec = _spec(name, model if declared else None, inputs=(Input("u_servo", lag=1),), core=make)
    catalogue = Catalogue.load(None, "", extra={name: spec})
    layers = [("test", {name: {"gain": gain, "width_hz": width_hz}})]
    return catalogue, layers


def test_a_stable_loop_with_a_half_hertz_resonance_passes_either_check():
    """0.5 Hz wide: the impulse still rings after 0.2 s (the old check's tail/peak 1e-3 refused
    it); the poles say stable, and the impulse check over 1 s sees it decay."""
    for declared in (True, False):
        catalogue, layers = _add_on("narrow", declared, gain=1.0)
        cfg = build_run("sine100", "servo+narrow", catalogue=catalogue, layers=layers)
        verdict = loop_verdict(cfg)
        assert verdict.stable, verdict
        if not declared:
            assert verdict.horizon_s == 1.0 and verdict.decay_ratio < 0.9
            assert "over 1 s" in verdict.words() and f"{verdict.tail_ratio:.2g}" in verdict.words()
            # what the old check saw: after 0.2 s the tail is still above 1e-3 of the peak
            assert impulse_check(cfg, ["servo", "narrow"], 0.2).tail_ratio > 1e-3
        else:
            # the resonance's own pole pair, moved little by the loop: |z| near 1 - pi 0.5 Ts
            assert 1 - 3 * np.pi * 0.5 * cfg.ts < verdict.radius < 1.0


def test_an_unstable_add_on_is_refused_naming_pole_controller_and_key():
    """Doubling the servo's gain at 60 Hz and beyond (a wide band-pass with gain 1 on u_servo):
    past the 3.5 dB gain margin, the loop goes unstable."""
    catalogue, layers = _add_on("boost", True, gain=1.5, width_hz=2000.0)
    with pytest.raises(ConfigError) as err:
        build_run("sine100", "servo+boost", catalogue=catalogue, layers=layers)
    msg = str(err.value)
    assert "closed-loop pole at |z| = 1." in msg and " Hz" in msg
    assert "without boost it is stable" in msg and "bench.allow_unstable: true" in msg
    # the poles the message quotes are the loop's own
    cfg = build_run("sine100", "servo+boost", catalogue=catalogue, layers=layers, bench={"allow_unstable": True})
    z, radius, f = LinearLoop(cfg.params, cfg.specs).worst_pole()
    assert f"|z| = {radius:.6f}, {f:.1f} Hz" in msg
    # and the impulse check, for the same controller without its model, refuses it too
    catalogue, layers = _add_on("boost", False, gain=1.5, width_hz=2000.0)
    with pytest.raises(ConfigError, match="declares no linear model"):
        build_run("sine100", "servo+boost", catalogue=catalogue, layers=layers)


def test_loop_cli_for_an_ad_hoc_set(tmp_path, capsys):
    from hdd_bench.cli.commands import main
    png = tmp_path / "loop.png"
    assert main(["loop", "--controllers", "servo+iir_ff", "--plot", str(png), "--json",
                 "--export", str(tmp_path / "l.csv")]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert png.stat().st_size > 10_000 and (tmp_path / "l.csv").exists()
    assert rep["stable"] and rep["controllers"] == ["servo", "iir_ff"]
    cfg = build_run("sine100", "iir")
    margins = LinearLoop(cfg.params, cfg.specs).margins()
    assert rep["phase_margin_deg"] == pytest.approx(margins.phase_margin_deg)
    assert main(["loop", "--controllers", "servo+nosuch"]) == 2


def test_a_controller_without_a_model_is_named():
    spec = dataclasses.replace(_spec("plain", None), in_loop=False)
    with pytest.raises(ConfigError, match="plain declares no linear model"):
        LinearLoop(build_run("sine100", "fb").params | {"plain": {"sample_time_s": 50e-6}},
                   {**build_run("sine100", "fb").specs, "plain": spec})
