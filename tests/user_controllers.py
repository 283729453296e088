"""Controllers as a user would write them, for the plugin tests (imported by locator
``user_controllers:NAME``, so the tests folder must be on the path of every process).

- ``GAIN_FF``: a static acceleration feedforward, a Python step only;
- ``LEAKY_FF``: a first-order feedforward with a compiled step (the fused loop inlines it);
- ``RAISES``, ``NOT_FINITE``, ``NOT_FINITE_COMPILED``, ``SILENT``: a gain feedforward that raises,
  returns NaN, or never answers at sample ``FAIL_AT``;
- ``RAISES_COMPILED``: one whose compiled step raises at ``FAIL_AT`` (inside the fused loop in the
  direct mode, inside ``step`` in the graph modes);
- ``LOOP_RAISES``, ``LOOP_RAISES_COMPILED``: an in-loop controller (feedback from ``pes_adc``, a
  negligible gain) that raises at ``FAIL_AT``, so inside the stability check before a run (0.2 s);
- ``UNTYPABLE``: one whose compiled step numba cannot compile;
- ``PAUSE_ONCE``: a gain feedforward that stops at sample ``PAUSE_AT`` until killed, once: the
  test that kills the bench mid-run kills it at a known sample, however fast the machine.

:func:`installed_env` is the environment of a process where some of them are installed as plugins.
"""
import math
import os
import time
from pathlib import Path

import numpy as np

from hdd_common.controller import ControllerSpec, Input
from hdd_common.jit import njit
from hdd_common.params import Param, Schema

FAIL_AT = 40
PAUSE_AT = 25_000          # in the third 10 000-sample block of a direct run
HERE = Path(__file__).resolve().parent


def _schema(name: str) -> Schema:
    return Schema(name, f"test controller {name}", (
        Param("sample_time_s", "float", 50e-6, "s", "base period (set by the bench)", min=1e-6, max=1e-3),
        Param("gain", "float", -1.5e-3, "V/(rad/s^2)", "command per measured base acceleration"),
        Param("pole", "float", 0.5, "1", "first-order pole in z", min=0.0, max=0.99),
    ))


class Gain:
    """u(k) = gain * base_accel_meas(k); misbehaves at sample FAIL_AT as ``how`` says."""

    def __init__(self, params, how=None):
        self.gain, self.how, self.k = params["gain"], how, 0

    def step(self, base_accel_meas):
        k, self.k = self.k, self.k + 1
        if k == FAIL_AT and self.how == "raise":
            raise RuntimeError("the plugin's own bug")
        if k == FAIL_AT and self.how == "nan":
            return math.nan
        if k == FAIL_AT and self.how == "silent":
            time.sleep(3600)
        return self.gain * base_accel_meas


@njit
def leaky_step(state, k, base_accel_meas, u_servo_prev):
    """y(k) = pole y(k-1) + gain (a(k) + u_servo(k-1)): reads a lagged command too."""
    gain_pole, y = state
    y[0] = gain_pole[1] * y[0] + gain_pole[0] * (base_accel_meas + u_servo_prev)
    return y[0]


@njit
def nan_step(state, k, base_accel_meas):
    return math.nan if k == FAIL_AT else state[0][0] * base_accel_meas


class Leaky:
    def __init__(self, params):
        self.kernel = (np.array([params["gain"], params["pole"]]), np.zeros(1))

    def step(self, base_accel_meas, u_servo_prev):
        return leaky_step(self.kernel, 0, float(base_accel_meas), float(u_servo_prev))


class GainKernel:
    def __init__(self, params):
        self.kernel, self.k = (np.array([params["gain"]]),), 0

    def step(self, base_accel_meas):
        self.k += 1
        return nan_step(self.kernel, self.k - 1, float(base_accel_meas))


def _spec(name, make_core, inputs=(Input("base_accel_meas"),), **kw):
    return ControllerSpec(name, f"test controller {name}", _schema(name), inputs, f"u_{name}", make_core=make_core,
                          locator=f"user_controllers:{name.upper()}", **kw)


GAIN_FF = _spec("gain_ff", Gain)
LEAKY_FF = _spec("leaky_ff", Leaky, (Input("base_accel_meas"), Input("u_servo", 1)), kernel_step=leaky_step)
RAISES = _spec("raises", lambda p: Gain(p, "raise"))
NOT_FINITE = _spec("not_finite", lambda p: Gain(p, "nan"))
NOT_FINITE_COMPILED = _spec("not_finite_compiled", GainKernel, kernel_step=nan_step)
SILENT = _spec("silent", lambda p: Gain(p, "silent"))


@njit
def raising_step(state, k, x):
    """u(k) = gain * x(k); raises at sample FAIL_AT."""
    if k == FAIL_AT:
        raise ValueError("the compiled step's own bug")
    return state[0][0] * x


class CompiledGain:
    """u(k) = gain * x(k) through the compiled step ``fn``, called from ``step`` as the graph modes do."""

    def __init__(self, params, fn):
        self.kernel, self.k, self.fn = (np.array([params["gain"]]),), 0, fn

    def step(self, x):
        k, self.k = self.k, self.k + 1
        return self.fn(self.kernel, k, float(x))


class LoopGain(Gain):
    """Gain on the PES as the ADC reads it (an in-loop controller); ``how`` as :class:`Gain`."""

    def step(self, pes_adc):
        return super().step(pes_adc)


RAISES_COMPILED = _spec("raises_compiled", lambda p: CompiledGain(p, raising_step), kernel_step=raising_step)
LOOP_RAISES = _spec("loop_raises", lambda p: LoopGain(p, "raise"), (Input("pes_adc"),), in_loop=True)
LOOP_RAISES_COMPILED = _spec("loop_raises_compiled", lambda p: CompiledGain(p, raising_step), (Input("pes_adc"),),
                             kernel_step=raising_step, in_loop=True)


@njit
def untypable_step(state, k, x):
    """Calls what numba cannot compile (a Python class), as a first compiled step might."""
    return state[0][0] * x + len(str(object()))


UNTYPABLE = _spec("untypable", lambda p: CompiledGain(p, untypable_step), kernel_step=untypable_step)


class UnloadableGain(Gain):
    """A core whose compiled steps cannot be loaded: its node refuses to configure."""

    def precompile(self):
        raise RuntimeError("its compiled step could not be loaded")


UNLOADABLE = _spec("unloadable", UnloadableGain)


class PauseOnce(Gain):
    """:class:`Gain` that, at sample PAUSE_AT, creates the file ``HDD_TEST_PAUSE_MARKER`` names and
    sleeps until killed; not if that file exists already, so a resumed campaign runs through."""

    def step(self, base_accel_meas):
        marker = os.environ.get("HDD_TEST_PAUSE_MARKER")
        if self.k == PAUSE_AT and marker and not os.path.exists(marker):
            Path(marker).touch()
            time.sleep(3600)
        return super().step(base_accel_meas)


PAUSE_ONCE = _spec("pause_once", PauseOnce)


def installed_env(tmp_path: Path, names, **extra) -> dict:
    """The environment of a process where the test controllers ``names`` are installed as a plugin
    would be (an entry point in a dist-info folder on the path), with ``extra`` variables."""
    site = tmp_path / "site"
    info = site / "user_controllers_test-0.0.dist-info"
    info.mkdir(parents=True, exist_ok=True)
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: user-controllers-test\nVersion: 0.0\n")
    (info / "entry_points.txt").write_text("[hdd_bench.controllers]\n" + "".join(
        f"{n} = user_controllers:{n.upper()}\n" for n in names))
    return {**os.environ, "PYTHONPATH": os.pathsep.join([str(site), str(HERE), os.environ.get("PYTHONPATH", "")]),
            **extra}
