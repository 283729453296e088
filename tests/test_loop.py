"""Open-loop margins: our routine against textbook closed forms and python-control."""
import control
import numpy as np
import pytest

from hdd_bench.analysis.loop import ObserverOpenLoop, OpenLoop, margins


def test_margins_of_a_textbook_loop():
    # L(s) = 2 / (s + 1)^3: phase -180 at w = sqrt(3), |L| = 2/8 -> GM = 20 log10(4) = 12.04 dB;
    # |L| = 1 at w = sqrt(2^(2/3) - 1), PM = 180 - 3 atan(w)
    L = lambda f: 2.0 / (2j * np.pi * f + 1) ** 3
    m = margins(L, 1e-3, 10.0)
    wc = np.sqrt(2 ** (2 / 3) - 1)
    assert m.crossover_hz == pytest.approx(wc / (2 * np.pi), rel=1e-6)
    assert m.phase_margin_deg == pytest.approx(180 - 3 * np.degrees(np.arctan(wc)), abs=1e-4)
    assert m.gain_margin_db == pytest.approx(20 * np.log10(4), abs=1e-4)
    assert m.phase_crossover_hz == pytest.approx(np.sqrt(3) / (2 * np.pi), rel=1e-6)


def test_every_crossing_of_a_loop_with_a_resonance():
    """L(s) = K wn^2 / (s (s^2 + 2 zeta wn s + wn^2)): the lightly damped mode lifts |L| back over 1,
    so it crosses three times, and its phase passes -180 deg exactly at wn, where |L| > 1."""
    K, wn, zeta = 1.0, 10.0, 0.01
    L = lambda f: K * wn ** 2 / ((2j * np.pi * f) * ((2j * np.pi * f) ** 2 + 2 * zeta * wn * 2j * np.pi * f + wn ** 2))
    m = margins(L, 1e-2, 10.0, n=40000)
    # |L| = 1: x (wn^2 - x)^2 + (2 zeta wn)^2 x^2 = K^2 wn^4 with x = w^2, a cubic in x
    x = np.roots([1.0, -2 * wn ** 2 + (2 * zeta * wn) ** 2, wn ** 4, -(K * wn ** 2) ** 2])
    w = np.sort(np.sqrt(x[np.abs(x.imag) < 1e-9].real))
    assert len(w) == 3
    np.testing.assert_allclose(m.gain_crossings_hz, w / (2 * np.pi), rtol=1e-6)
    pm = 180 - 90 - np.degrees(np.arctan2(2 * zeta * wn * w, wn ** 2 - w ** 2))
    np.testing.assert_allclose(m.phase_margins_deg, pm, atol=1e-3)
    # the quoted phase margin is the smallest of the three, wherever it is
    assert m.phase_margin_deg == pytest.approx(pm[np.argmin(np.abs(pm))], abs=1e-3)
    # -180 deg at wn, where |L| = K / (2 zeta wn) = 5: a 14 dB gain decrease destabilizes
    assert m.phase_crossings_hz == pytest.approx([wn / (2 * np.pi)], rel=1e-6)
    assert m.lower_gain_margin_db == pytest.approx(-20 * np.log10(K / (2 * zeta * wn)), abs=1e-4)
    assert m.upper_gain_margin_db is None
    # the closest approach to -1: |1 + L| over a fine grid
    f = np.geomspace(1e-2, 10.0, 400000)
    assert m.stability_margin == pytest.approx(np.min(np.abs(1 + L(f))), rel=1e-4)
    assert m.sensitivity_peak_db == pytest.approx(-20 * np.log10(m.stability_margin), abs=1e-9)


def _observer_loop_in_python_control(ol):
    """The observer loop L = -P (C - Q G_inv) / (1 - Q z^-d) built from python-control objects."""
    pm = ol.plant_model
    ts = pm.dt
    z = lambda b, a: control.tf(np.asarray(b, float), np.asarray(a, float), ts)  # z^-1 = z coefficients, equal lengths

    def pad(b, a):
        n = max(len(b), len(a))
        return np.pad(np.asarray(b, float), (0, n - len(b))), np.pad(np.asarray(a, float), (0, n - len(a)))
    servo = z(*pad(ol.servo.input_gain * np.asarray(ol.servo.filter.b), ol.servo.filter.a))
    q = z(*pad(ol.q.b, ol.q.a))
    inv = z(*pad(ol.inverse.b, ol.inverse.a))
    delay = control.tf([1.0], [1.0] + [0.0] * ol.d, ts)
    plant = control.ss(pm.A, pm.B, pm.C, pm.D, ts)
    return -plant * (servo - q * inv) * control.feedback(1, q * delay, sign=1)    # 1 / (1 - Q z^-d)


def test_the_observer_loop_has_three_crossings_and_the_conservative_margin_is_at_the_first(defaults, run_dob):
    """The disturbance observer's loop crosses |L| = 1 three times; the quoted phase margin is the
    smallest (at about 714 Hz), not the last crossing's, and python-control's own evaluation of the
    loop, built from its objects, agrees at every crossing."""
    p = run_dob
    ol = ObserverOpenLoop(p["drive_plant"], p["servo"], p["disturbance_observer"])
    fb = OpenLoop(p["drive_plant"], p["servo"]).margins()
    ours = ol.margins()
    assert len(ours.gain_crossings_hz) == 3
    assert ours.crossover_hz == min(ours.gain_crossings_hz)
    assert ours.phase_margin_deg == min(ours.phase_margins_deg, key=abs)
    assert ours.phase_margin_deg < fb.phase_margin_deg - 5        # the observer costs phase margin
    assert ours.stability_margin < fb.stability_margin
    loop = _observer_loop_in_python_control(ol)
    ts = ol.plant.ts
    for f, pm in zip(ours.gain_crossings_hz, ours.phase_margins_deg):
        at = loop(np.exp(2j * np.pi * f * ts))
        assert abs(at) == pytest.approx(1.0, abs=1e-5)
        assert (np.degrees(np.angle(at)) % 360.0) - 180.0 == pytest.approx(pm, abs=1e-3)
    for f, gm in zip(ours.phase_crossings_hz, ours.gain_margins_db):
        at = loop(np.exp(2j * np.pi * f * ts))
        assert abs(abs(np.angle(at)) - np.pi) < 1e-4     # at the notches |L| ~ 1e-4: the phase is steep there
        assert -20 * np.log10(abs(at)) == pytest.approx(gm, abs=1e-3)


@pytest.mark.parametrize("drive", ["defaults", "literal"])
def test_bench_margins_agree_with_python_control(drive, request):
    p = request.getfixturevalue(drive)
    ol = OpenLoop(p["drive_plant"], p["servo"])
    pm = ol.plant_model
    ts = pm.dt
    plant = control.ss(pm.A, pm.B, pm.C, pm.D, ts)
    b, a = ol.servo.filter.b, ol.servo.filter.a
    servo = control.tf(-ol.servo.input_gain * b, a, ts)   # z^-1 coefficients equal z coefficients here
    loop = control.tf2ss(servo) * plant   # state space: a 20th-order polynomial form is ill-conditioned
    with pytest.warns(UserWarning):      # python-control falls back to its 'frd' search
        gms, pms, *_ = control.stability_margins(loop, returnall=True)
    ours = ol.margins()
    assert ours.phase_margin_deg == pytest.approx(float(np.min(pms)), abs=1e-3)
    # python-control lists every phase crossing (the loop is conditionally stable); ours is the
    # first one above the crossover, and must be among them
    assert np.min(np.abs(20 * np.log10(gms) - ours.gain_margin_db)) < 0.01
    # exactly, with python-control's own evaluation of the loop at our frequencies
    at_c = loop(np.exp(2j * np.pi * ours.crossover_hz * ts))
    assert abs(at_c) == pytest.approx(1.0, abs=1e-6)
    assert 180 + np.degrees(np.angle(at_c)) == pytest.approx(ours.phase_margin_deg, abs=1e-4)
    at_p = loop(np.exp(2j * np.pi * ours.phase_crossover_hz * ts))
    assert abs(abs(np.angle(at_p)) - np.pi) < 1e-6
    assert -20 * np.log10(abs(at_p)) == pytest.approx(ours.gain_margin_db, abs=1e-6)


def test_closed_loop_is_stable(defaults):
    ol = OpenLoop(defaults["drive_plant"], defaults["servo"])
    pm = ol.plant_model
    b, a = ol.servo.filter.b, ol.servo.filter.a
    # closed-loop poles: zeros of a(z) D(z) + g b(z) N(z) via a state-space closing
    n = pm.n_states
    # servo as state space in the loop: e = P u ; u = C e
    from scipy import signal
    sa, sb, sc, sd = signal.tf2ss(ol.servo.input_gain * b, a)
    A = np.block([[pm.A + pm.B @ (sd * pm.C), pm.B @ sc], [sb @ pm.C, sa]])
    assert n == A.shape[0] - sa.shape[0]
    assert np.max(np.abs(np.linalg.eigvals(A))) < 1.0


@pytest.fixture
def run_dob():
    from hdd_bench.run.build import build_run
    return build_run("sine100", "dob").params
