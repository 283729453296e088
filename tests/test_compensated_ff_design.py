"""The compensated feedforward example (examples/compensated_ff): its target against the plant's
and the sensors' own time-domain steps and against G_ref, and the fit on both drive readings."""


import numpy as np
import pytest

from compensated_ff.design import command_to_head, design_compensated_ff, sensor_path, target_response
from hdd_controllers.feedforward import g_ref
from hdd_plant.accelerometer import AccelerometerPair
from hdd_plant.drive import DrivePlant

TS = 50e-6


def phasor(x, f, ts):
    """Complex amplitude of ``x`` at ``f``, fitted beside a quadratic trend (the rigid body's
    drift from the start)."""
    t = np.arange(x.size) * ts
    basis = np.column_stack([np.cos(2 * np.pi * f * t), np.sin(2 * np.pi * f * t), np.ones_like(t), t, t * t])
    c, *_ = np.linalg.lstsq(basis, x, rcond=None)
    return c[0] - 1j * c[1]


def steady_sine(f, ts, cycles=6, settle_cycles=4):
    n_per = int(round(1 / (f * ts)))
    assert abs(n_per * f * ts - 1) < 1e-9, "choose f with a whole number of samples per period"
    return n_per * settle_cycles, n_per * cycles


@pytest.mark.parametrize("f", [100.0, 400.0, 1000.0])
def test_command_path_matches_the_plant_stepped_in_time(defaults, f):
    # the DAC and ADC ideal; the head position is PES + track, which the table does not move
    p = {**defaults["drive_plant"], "adc.quantize": False, "dac.quantize": False}
    plant = DrivePlant(p)
    settle, n = steady_sine(f, TS)
    u = 0.1 * np.cos(2 * np.pi * f * TS * np.arange(settle + n))
    x_h = np.empty(settle + n)
    for k in range(settle + n):
        out = plant.output()
        x_h[k] = out.pes_true_m + out.track_m
        plant.update(u[k], 0.0)
    measured = phasor(x_h[settle:], f, TS) / phasor(u[settle:], f, TS)
    expected = command_to_head(p, TS, f)[0]
    assert abs(measured / expected - 1) < 1e-4


@pytest.mark.parametrize("f", [100.0, 400.0, 1000.0])
def test_sensor_path_matches_the_pair_stepped_in_time(defaults, f):
    a = {**defaults["accel_pair"], "noise_density": 0.0, "adc.quantize": False, "adc.span_v": 1e6,
         "gain_error_a": 0.05, "gain_error_b": 0.02}
    pair = AccelerometerPair(a)
    settle, n = steady_sine(f, TS)
    base = 50.0 * np.cos(2 * np.pi * f * TS * np.arange(settle + n))
    meas = np.array([pair.step(x)[2] for x in base])
    measured = phasor(meas[settle:], f, TS) / phasor(base[settle:], f, TS)
    assert abs(measured / sensor_path(a, TS, f)[0] - 1) < 1e-6


@pytest.mark.parametrize("reading", ["defaults", "literal"])
def test_target_reduces_to_g_ref_when_sensors_vcm_and_delay_are_ideal(request, reading):
    params = request.getfixturevalue(reading)
    drive = {**params["drive_plant"], "vcm_lpf.freq_hz": 1e6, "vcm_lpf.order": 1, "notch.freqs_hz": [],
             "loop.delay_s": 0.0, "loop.delay_includes_hold": False}
    accel = {**params["accel_pair"], "lpf.freq_hz": 1e6, "lpf.order": 1, "gain_error_a": 0.0, "gain_error_b": 0.0}
    f = np.geomspace(20, 1000, 60)
    # what the sampled loop keeps even then: the reading's one sample and the DAC hold's half
    lag = np.exp(-2j * np.pi * f * 1.5 * TS)
    ratio = target_response(drive, accel, TS, f) * lag / g_ref(drive, f)
    assert np.max(np.abs(20 * np.log10(np.abs(ratio)))) < 0.05
    assert np.max(np.abs(np.degrees(np.angle(ratio)))) < 0.5


def test_target_leads_g_ref_by_the_path_it_compensates(defaults):
    f = np.array([40.0, 200.0])
    ratio = target_response(defaults["drive_plant"], defaults["accel_pair"], TS, f) / g_ref(defaults["drive_plant"], f)
    # the 4.25 % gain error of both sensors, and about 0.47 ms of lead (low-passes, notches, delays)
    np.testing.assert_allclose(np.abs(ratio), 1 / 1.0425, rtol=0.01)
    np.testing.assert_allclose(np.angle(ratio) / (2 * np.pi * f), 0.47e-3, rtol=0.05)


@pytest.mark.parametrize("reading", ["defaults", "literal"])
def test_fit_follows_the_target_in_band_and_stays_bounded_outside(request, reading):
    params = request.getfixturevalue(reading)
    drive, accel = params["drive_plant"], params["accel_pair"]
    d = design_compensated_ff(drive, accel, TS, order=4, points=80)
    assert d.a[0] == 1.0 and len(d.a) == len(d.b) == 5
    assert np.max(np.abs(np.roots(d.a))) < 0.9995
    f = np.geomspace(20, 200, 40)
    residual = np.abs(1 - d.freqresp(f) / target_response(drive, accel, TS, f))
    # the built-in fit to G_ref leaves 13 % at 40 Hz and 60 % at 200 Hz (gain error and lag)
    assert np.max(residual) < 0.15
    assert np.max(np.abs(1 - d.freqresp([400.0]) / target_response(drive, accel, TS, [400.0]))) < 0.3
    assert d.max_gain_above_band < 10 ** (20 / 20) * 1.5
    low = np.abs(d.freqresp(np.geomspace(0.5, 20, 30)))
    assert np.max(low) < 2 * np.abs(target_response(drive, accel, TS, [20.0]))[0]
    assert d.to_params() == {"b": list(d.b), "a": list(d.a)}
