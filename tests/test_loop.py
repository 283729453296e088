"""Open-loop margins: our routine against textbook closed forms and python-control."""
import control
import numpy as np
import pytest

from hdd_bench.loop import OpenLoop, margins


def test_margins_of_a_textbook_loop():
    # L(s) = 2 / (s + 1)^3: phase -180 at w = sqrt(3), |L| = 2/8 -> GM = 20 log10(4) = 12.04 dB;
    # |L| = 1 at w = sqrt(2^(2/3) - 1), PM = 180 - 3 atan(w)
    L = lambda f: 2.0 / (2j * np.pi * f + 1) ** 3  # noqa: E731
    m = margins(L, 1e-3, 10.0)
    wc = np.sqrt(2 ** (2 / 3) - 1)
    assert m.crossover_hz == pytest.approx(wc / (2 * np.pi), rel=1e-6)
    assert m.phase_margin_deg == pytest.approx(180 - 3 * np.degrees(np.arctan(wc)), abs=1e-4)
    assert m.gain_margin_db == pytest.approx(20 * np.log10(4), abs=1e-4)
    assert m.phase_crossover_hz == pytest.approx(np.sqrt(3) / (2 * np.pi), rel=1e-6)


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
