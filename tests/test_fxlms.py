"""Filtered-x LMS core against the Wiener solution computed directly (synthetic problem)."""
import numpy as np
import pytest
from scipy import signal

from hdd_controllers.fxlms import Diverged, FxLms, step_bound

G_OUT = ([0.0, 0.6, 0.25], [1.0])      # command -> error path: one-sample delay, FIR
DIST = [0.0, 0.3, -0.5, 0.2, 0.1]       # reference -> disturbance at the error
TAPS = 8


def problem(n, seed=0):
    x = np.random.default_rng(seed).standard_normal(n)
    d = signal.lfilter(DIST, [1.0], x)
    return x, d


def wiener(x, d):
    """w* = -R^-1 p with Xf the filtered regressor: the weights minimising E[(d + G_out y)^2]."""
    xf = signal.lfilter(*G_OUT, x)
    X = np.column_stack([np.r_[np.zeros(i), xf[:xf.size - i]] for i in range(TAPS)])
    R = X.T @ X / x.size
    p = X.T @ d / x.size
    return -np.linalg.solve(R, p), xf


def run(lms, x, d):
    """Closed path: e(k) = d(k) + (G_out * y)(k), the true path equal to the estimate."""
    b = np.array(G_OUT[0])
    y_hist = np.zeros(b.size)
    for xk, dk in zip(x, d):
        y = lms.output(xk)
        y_hist = np.roll(y_hist, 1)
        y_hist[0] = y
        lms.adapt(dk + b @ y_hist)
    return lms.w


def test_converges_to_the_wiener_solution():
    x, d = problem(60000)
    w_star, xf = wiener(x, d)
    mu = 0.1 * step_bound(xf, TAPS)       # a tenth of the bound, as MODEL.md suggests
    w = run(FxLms(TAPS, mu, G_OUT), x, d)
    assert np.linalg.norm(w - w_star) / np.linalg.norm(w_star) < 0.05


def test_residual_falls_to_the_wiener_minimum():
    x, d = problem(40000, seed=1)
    w_star, xf = wiener(x, d)
    lms = FxLms(TAPS, 0.1 * step_bound(xf, TAPS), G_OUT)
    run(lms, x, d)
    frozen = FxLms(TAPS, 0.0, G_OUT, weights=lms.w, adapt=False)
    x2, d2 = problem(20000, seed=2)
    b = np.array(G_OUT[0])
    y = np.array([frozen.output(v) for v in x2])
    e = d2 + signal.lfilter(b, [1.0], y)
    # the ideal canceller -DIST/G_OUT has one pole, at z = -0.25/0.6, which dies out within 8 taps
    assert np.var(e) < 0.02 * np.var(d2)


def test_diverges_above_the_bound():
    x, d = problem(20000, seed=3)
    _, xf = wiener(x, d)
    with pytest.raises(Diverged, match="diverged"):
        run(FxLms(TAPS, 5.0 * step_bound(xf, TAPS), G_OUT), x, d)


def test_frozen_weights_do_not_move():
    x, d = problem(2000, seed=4)
    w0 = np.linspace(-0.1, 0.1, TAPS)
    lms = FxLms(TAPS, 1e-2, G_OUT, weights=w0, adapt=False)
    np.testing.assert_array_equal(run(lms, x, d), w0)
