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
    mu = 0.1 * step_bound(xf, TAPS)       # a tenth of the bound, the usual choice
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


@pytest.mark.parametrize("n", [1, 3, 8])
def test_a_delay_line_holds_the_last_n_samples_newest_first_across_its_wraps(n):
    from hdd_controllers.fxlms import line_view, push
    line, pos = np.zeros(2 * n), np.zeros(1, dtype=np.int64)
    seen = []
    for v in np.random.default_rng(n).standard_normal(5 * n + 2):
        view = push(line, pos, 0, v)
        seen.insert(0, v)
        expect = (seen + [0.0] * n)[:n]
        np.testing.assert_array_equal(view, expect)
        np.testing.assert_array_equal(line_view(line, pos[0]), expect)


def test_the_regressors_are_the_reference_and_its_filtered_copy_newest_first():
    """X(k) is the last L+1 references and Xf(k) the same of G_out_hat * x (scipy's lfilter), after
    the lines have wrapped many times."""
    x, _ = problem(200, seed=5)
    lms = FxLms(TAPS, 0.0, G_OUT, adapt=False)
    for xk in x:
        lms.output(xk)
    xf = signal.lfilter(*G_OUT, x)
    np.testing.assert_array_equal(lms.regressor, x[::-1][:TAPS])
    np.testing.assert_allclose(lms.filtered_regressor, xf[::-1][:TAPS], rtol=1e-14, atol=1e-15)


# --- the feedforward as the bench runs it --------------------------------------------------

def test_multirate_filter_holds_its_command_between_updates():
    from hdd_controllers.fxlms import FxlmsFeedforward
    p = {"sample_time_s": 50e-6, "update_period_s": 150e-6, "taps": 3, "mode": "frozen", "mu": 0.0,
         "weights": [1.0, 0.5, 0.25], "g_out_hat.impulse": [0.0, 1.0], "weight_limit": 10.0,
         "snapshot_period_s": 0.01}
    ff = FxlmsFeedforward(p)
    x = np.arange(1.0, 10.0)
    out = [ff.step(v, 0.0) for v in x]
    # new outputs at samples 0, 3, 6 from x = 1, 4, 7; held in between
    expect_new = [1.0, 4.0 + 0.5 * 1.0, 7.0 + 0.5 * 4.0 + 0.25 * 1.0]
    np.testing.assert_allclose(out, np.repeat(expect_new, 3))


def test_g_out_hat_is_the_closed_loop_at_the_update_period():
    """The bench's impulse response against P / (1 + L) from the loop model, held over two base
    periods and sampled every second one (the aliasing sum of a decimated system)."""
    from hdd_bench.analysis.loop import OpenLoop
    from hdd_bench.run.build import build_run
    cfg = build_run("sine100", "fxlmsad", bench={"duration_s": 0.3})
    h = np.array(cfg.params["fxlms_ff"]["g_out_hat.impulse"])
    ts, n = cfg.ts, 2
    ol = OpenLoop({**cfg.params["drive_plant"], "adc.quantize": False, "dac.quantize": False}, cfg.params["servo"])

    def held(f):
        g = ol.plant_response(f) / (1 + ol.response(f))
        return g * sum(np.exp(-2j * np.pi * f * i * ts) for i in range(n))
    for f in (40.0, 100.0, 400.0, 1500.0):
        fa = np.array([f, f + 1 / (n * ts)])
        expect = np.mean(held(fa))
        got = np.sum(h * np.exp(-2j * np.pi * f * n * ts * np.arange(h.size)))
        assert abs(got - expect) < 1e-3 * abs(expect), f


def test_step_size_is_the_fraction_of_the_bound_and_recorded():
    from hdd_bench.run.build import build_run
    cfg = build_run("sine100", "fxlmsad", bench={"duration_s": 0.3})
    p = cfg.params["fxlms_ff"]
    assert p["step_bound"] > 0 and p["mu"] == pytest.approx(p["step_fraction"] * p["step_bound"], rel=1e-12)
    assert cfg.to_json()["params"]["fxlms_ff"]["mu"] == p["mu"]


def test_divergence_stops_the_run_with_a_readable_bag(tmp_path):
    from hdd_bench.bags.reader import read_run_bag
    from hdd_bench.run.build import build_run
    from hdd_bench.run.direct import run_direct
    cfg = build_run("sine200", "fxlmsad", bench={"duration_s": 1.0, "settle_s": 0.01},
                    layers=[("test", {"fxlms_ff": {"step_fraction": 1.0}})])
    res = run_direct(cfg, tmp_path / "bag")
    assert "diverged" in res.status and 0 < res.samples < cfg.samples
    bag = read_run_bag(tmp_path / "bag")
    assert bag.status["status"] == res.status and bag.signal("pes").size == res.samples


def test_frozen_run_needs_weights_and_names_the_fix():
    from hdd_bench.run.build import build_run
    from hdd_common.params import ConfigError
    with pytest.raises(ConfigError, match="weights_from"):
        build_run("sine100", "fxlms")


def test_frozen_run_loads_and_keeps_the_trained_weights(tmp_path):
    from hdd_bench.bags.reader import final_weights, read_run_bag
    from hdd_bench.run.build import build_run
    from hdd_bench.run.direct import run_direct
    train = build_run("sine100", "fxlmsad", bench={"duration_s": 0.4, "settle_s": 0.01})
    assert run_direct(train, tmp_path / "train").status == "ok"
    w = final_weights(tmp_path / "train")
    assert np.any(w != 0)
    frozen = build_run("sine100", "fxlms", bench={"duration_s": 0.3, "settle_s": 0.01},
                       layers=[("test", {"fxlms_ff": {"weights_from": str(tmp_path / "train")}})])
    assert run_direct(frozen, tmp_path / "frozen").status == "ok"
    bag = read_run_bag(tmp_path / "frozen")
    np.testing.assert_array_equal(bag.weights[0], w)
    np.testing.assert_array_equal(bag.weights[-1], w)


def test_campaign_records_why_a_frozen_run_could_not_start(tmp_path):
    """The training run diverges: it stops with its reason, and the frozen run that needed its
    weights is recorded as not run, with the reason, instead of vanishing from the summary."""
    from hdd_bench.campaigns.campaign import run_campaign
    f = tmp_path / "c.yaml"
    f.write_text("campaign: t\nruns:\n"
                 "  - profiles: [train]\n    controllers: [fxlmsad]\n"
                 "    params: {fxlms_ff: {weight_limit: 1.0e-9}}\n"
                 "    bench: {duration_s: 0.2, settle_s: 0.01}\n"
                 "  - profiles: [sine100]\n    controllers: [fb, fxlms]\n"
                 "    bench: {duration_s: 0.2, settle_s: 0.01}\n")
    summary = run_campaign(f, tmp_path / "out", quiet=True)
    runs = summary["runs"]
    assert runs["train_fxlmsad"]["status"].startswith("failed: fxlms_ff: diverged")
    assert runs["sine100_fxlms"]["status"].startswith("failed: not run") and "train_fxlmsad" in \
        runs["sine100_fxlms"]["status"]
    assert runs["sine100_fb"]["status"] == "ok"
