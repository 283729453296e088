"""Shaker profiles against their definitions: levels in G, RMS, timing, seeding."""
import numpy as np
import pytest
from scipy import signal

from hdd_common.params import ConfigError
from hdd_shaker.profiles import G0, make_profile, stepped_schedule
from hdd_shaker.schema import SHAKER
from hdd_shaker.shaker import Shaker

TS = 50e-6
RAD_PER_G = 9.80665 / 0.070   # 1 G tangential at l_h = 70 mm


def params(**over):
    return SHAKER.validate({k.replace("__", "."): v for k, v in over.items()}, "test")


def test_one_g_is_140_rad_per_s2():
    assert G0 / 0.070 == pytest.approx(140.095, abs=1e-3)
    x = make_profile(params(profile__kind="sine", profile__freq_hz=100.0), 1).block(2000)
    assert np.max(np.abs(x)) == pytest.approx(RAD_PER_G, rel=1e-4)


def test_sine_amplitude_and_frequency():
    x = Shaker(params(profile__kind="sine", profile__freq_hz=40.0, profile__amplitude_g=0.25)).block(40000)
    spec = np.abs(np.fft.rfft(x[20000:])) * 2 / 20000
    f = np.fft.rfftfreq(20000, TS)
    assert f[np.argmax(spec)] == pytest.approx(40.0)
    assert spec.max() == pytest.approx(0.25 * RAD_PER_G, rel=1e-3)   # the 1 Hz washout costs 0.03 % at 40 Hz


def test_uniform_random_rms_and_hold():
    p = params(profile__kind="random_uniform", profile__rms_g=0.53, profile__hold_s=1e-3)
    x = make_profile(p, 7).block(20 * 20000)
    held = x.reshape(-1, 20)
    assert np.all(held == held[:, :1])                        # each value held 1 ms = 20 samples
    assert np.sqrt(np.mean(x ** 2)) / RAD_PER_G == pytest.approx(0.53, rel=0.02)
    assert np.max(np.abs(x)) / RAD_PER_G <= 0.53 * np.sqrt(3) + 1e-12   # uniform on [-a, a], a = sqrt(3) rms


def test_hold_not_a_multiple_of_ts_is_refused():
    with pytest.raises(ValueError, match="whole multiple"):
        make_profile(params(profile__kind="random_uniform", profile__hold_s=1.23e-4), 1)


def test_band_limited_random():
    p = params(profile__kind="random_band", profile__rms_g=0.3, profile__band_hz=[50.0, 500.0])
    x = make_profile(p, 3).block(200000)
    assert np.sqrt(np.mean(x[20000:] ** 2)) / RAD_PER_G == pytest.approx(0.3, rel=0.03)
    f, pxx = signal.welch(x, fs=1 / TS, nperseg=8192)
    inband = (f >= 50) & (f <= 500)
    assert pxx[inband].sum() / pxx.sum() > 0.9


def test_half_sine_shock():
    p = params(profile__kind="shock", profile__peak_g=2.0, profile__pulse_s=10e-3, profile__start_s=0.05)
    x = make_profile(p, 1).block(4000)
    on = np.nonzero(x)[0]
    assert on[0] * TS == pytest.approx(0.05, abs=1.5 * TS)   # sin(0) = 0 at the onset sample
    assert (on[-1] - on[0] + 1) * TS == pytest.approx(10e-3, abs=2 * TS)
    assert x.max() == pytest.approx(2.0 * RAD_PER_G, rel=1e-3)
    # velocity change of a half sine: 2 A T / pi
    assert x.sum() * TS == pytest.approx(2 * 2.0 * RAD_PER_G * 10e-3 / np.pi, rel=1e-3)


def test_stepped_schedule_is_log_spaced_with_whole_cycles():
    sched = stepped_schedule(10.0, 1000.0, 24, 0.1, 8, TS)
    f = np.array([s.freq_hz for s in sched])
    assert len(sched) == 24 and f[0] == pytest.approx(10) and f[-1] == pytest.approx(1000)
    np.testing.assert_allclose(np.diff(np.log(f)), np.log(100) / 23, rtol=1e-9)
    for s in sched:
        cycles = (s.stop - s.start) * TS * s.freq_hz
        # whole cycles, up to rounding the dwell to whole samples (half a sample of phase)
        assert abs(cycles - round(cycles)) <= 0.5 * s.freq_hz * TS + 1e-9
        assert round(cycles) >= 8 and (s.stop - s.start) * TS >= 0.1 - TS
    assert all(a.stop == b.start for a, b in zip(sched, sched[1:]))


def test_sweep_instantaneous_frequency():
    p = params(profile__kind="sweep", profile__f_start_hz=10.0, profile__f_stop_hz=1000.0, profile__sweep_s=2.0)
    prof = make_profile(p, 1)
    x = prof.block(40000)
    t = np.arange(40000) * TS
    # zero crossings near t = 1 s are spaced at half the instantaneous period (100 Hz at mid-sweep)
    zc = np.nonzero(np.diff(np.signbit(x)))[0]
    near = zc[(t[zc] > 0.99) & (t[zc] < 1.01)]
    period = 2 * np.mean(np.diff(near)) * TS
    assert 1 / period == pytest.approx(prof.instantaneous_frequency_hz(np.array([1.0]))[0], rel=0.02)
    assert prof.instantaneous_frequency_hz(np.array([1.0]))[0] == pytest.approx(100.0)


@pytest.mark.parametrize("kind", ["sine", "multisine", "stepped", "sweep", "random_uniform", "random_band",
                                  "shock", "quiet_then_sine"])
def test_blocks_do_not_change_the_samples(kind):
    p = params(profile__kind=kind)
    whole = Shaker(p).block(9000)
    s = Shaker(p)
    parts = np.concatenate([s.block(n) for n in (1, 7, 992, 3000, 5000)])
    np.testing.assert_array_equal(whole, parts)


def _copy_of(shaker):
    """A copy the way a run gets its shaker (hdd_bench.run.FixedBlocks.make)."""
    import copy
    fresh = copy.copy(shaker)
    fresh.reset()
    return fresh


def _in_blocks(shaker, sizes):
    return np.concatenate([shaker.block(n) for n in sizes])


@pytest.mark.parametrize("kind", ["random_uniform", "random_band", "sine"])
def test_copies_hand_out_the_profile_through_the_washout_in_any_blocks(kind):
    # the reference is the profile alone through scipy's washout, not the shaker: the replayed
    # chunks, the chunks made after them and a copy that asks in other sizes all give it
    from hdd_shaker.shaker import REPLAY_SAMPLES
    p = params(profile__kind=kind, seed=5)
    n = REPLAY_SAMPLES + 30_000           # past what is kept, so copies make the rest themselves
    sos = signal.butter(2, p["washout_hz"], btype="highpass", fs=1.0 / TS, output="sos")
    expected = signal.sosfilt(sos, make_profile(p, 5).block(n))
    template = Shaker(p)
    runs = [(10_000,) * (n // 10_000) + (n % 10_000,),      # the first fills what is kept
            (10_000,) * (n // 10_000) + (n % 10_000,),      # the same sizes: replayed, then made
            (1, 7, 992, 3000, 20_000, n - 24_000),          # other sizes: made from the start
            (10_000, 10_000, 2_000, n - 22_000)]            # replayed, then other sizes
    for sizes in runs:
        np.testing.assert_allclose(_in_blocks(_copy_of(template), sizes), expected, rtol=1e-12, atol=1e-12 * RAD_PER_G)
    a, b = _copy_of(template), _copy_of(template)
    # two copies at once, interleaved, and the same floats as a shaker that shares nothing
    got_a, got_b = [], []
    for _ in range(n // 10_000):
        got_a.append(a.block(10_000))
        got_b.append(b.block(10_000))
    alone = Shaker(p).block(10_000 * (n // 10_000))
    np.testing.assert_array_equal(np.concatenate(got_a), alone)
    np.testing.assert_array_equal(np.concatenate(got_b), alone)


def test_a_copy_that_writes_in_its_samples_changes_no_other():
    template = Shaker(params(profile__kind="random_uniform", seed=3))
    first = _copy_of(template).block(10_000)
    kept = first.copy()
    first[:] = 0.0
    again = _copy_of(template).block(10_000)
    np.testing.assert_array_equal(again, kept)
    again[:] = 1.0
    np.testing.assert_array_equal(_copy_of(template).block(10_000), kept)


def test_seeded_and_reproducible():
    p = params(profile__kind="random_uniform", seed=11)
    a, b = Shaker(p).block(5000), Shaker(p).block(5000)
    np.testing.assert_array_equal(a, b)
    c = Shaker(params(profile__kind="random_uniform", seed=12)).block(5000)
    assert not np.array_equal(a, c)


def test_washout_keeps_the_table_velocity_bounded():
    # a sine from zero phase has a mean velocity A/w; the washout removes it
    p = params(profile__kind="sine", profile__freq_hz=10.0)
    x = Shaker(p).block(20 * 20000)
    v = np.cumsum(x) * TS
    assert abs(np.mean(v[-20000:])) < 0.01 * RAD_PER_G / (2 * np.pi * 10)
    raw = Shaker(params(profile__kind="sine", profile__freq_hz=10.0, washout_hz=0.0)).block(20000)
    assert np.mean(np.cumsum(raw) * TS) == pytest.approx(RAD_PER_G / (2 * np.pi * 10), rel=0.01)


def test_quiet_then_sine():
    p = params(profile__kind="quiet_then_sine", profile__quiet_s=0.1, profile__freq_hz=40.0)
    x = make_profile(p, 1).block(4000)
    assert np.all(x[:2000] == 0) and np.max(np.abs(x[2000:])) == pytest.approx(RAD_PER_G, rel=1e-3)


def test_plant_input_target_is_in_volts_without_washout():
    p = params(profile__kind="sine", profile__target="plant_input", profile__amplitude_v=0.05)
    s = Shaker(p)
    assert s.sos is None
    assert np.max(np.abs(s.block(4000))) == pytest.approx(0.05, rel=1e-3)


def test_schema_refuses_bad_values_by_name():
    with pytest.raises(ConfigError, match="profile.kind"):
        params(profile__kind="square")
    with pytest.raises(ConfigError, match="profile.rms_g.*below"):
        params(profile__rms_g=-1.0)
