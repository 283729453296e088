"""The linear loop of any controller set, from the controllers' declared linear models.

Every block of a run, linearized (converters at unit gain, no noise): the drive plant and the
accelerometer pair (:mod:`hdd_plant.linear`) and each controller's declared model
(``ControllerSpec.linear_model``, its inputs' lags added here), wired as the run wires them
(:mod:`hdd_common.wiring`): the plant adds every command, the DAC output is that sum plus any
injection, a controller reads the plant's and the sensors' signals of its own sample and the
commands of earlier ones.  So no algebraic loop can form, and the whole is one discrete state
space, built here signal by signal.

Two of them are kept:

- the closed loop, inputs ``table_accel`` [rad/s^2], ``runout_m`` [m], ``injection_v`` [V];
- the loop opened at the plant input: input ``v`` [V] (what enters the plant), with
  ``L = -u_cmd / v``, so that ``S = 1 / (1 + L)`` is the sensitivity (PES per track motion, the
  plant input's response to an injection) and ``T = L / (1 + L)``.

The closed loop's poles are those of the plant without the table's states (their double pole at
z = 1 is the shaker's, :func:`hdd_plant.linear.plant_model`).
"""
from __future__ import annotations

import csv
import functools
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hdd_common.controller import ControllerSpec
from hdd_common.memo import DesignMemo, params_key
from hdd_common.params import ConfigError
from hdd_plant.linear import PLANT_INPUTS, PLANT_OUTPUTS, SENSOR_OUTPUTS, accel_pair_model, plant_model
from hdd_plant.lti import StateSpace

from .loop import Margins, margins

# signals that are the same in the linear loop: the ADC's reading is the PES itself
ALIASES = {"pes_adc": "pes"}
CLOSED_INPUTS = ("table_accel", "runout_m", "injection_v")
OPEN_INPUTS = ("v", "table_accel", "runout_m")


def _coefficients(pair, where: str) -> tuple[np.ndarray, np.ndarray]:
    try:
        b, a = (np.atleast_1d(np.asarray(x, dtype=float)) for x in pair)
    except (TypeError, ValueError):
        raise ConfigError(f"{where}: a (b, a) pair of coefficient arrays in powers of z^-1 was expected, "
                          f"got {pair!r}") from None
    if a.size == 0 or a[0] == 0.0 or b.size == 0:
        raise ConfigError(f"{where}: b and a must be non-empty with a[0] != 0 (lfilter's convention)")
    if not (np.all(np.isfinite(b)) and np.all(np.isfinite(a))):
        raise ConfigError(f"{where}: the coefficients are not all finite numbers")
    return b / a[0], a / a[0]


def tdf2_realization(nums: list[np.ndarray], a: np.ndarray, ts: float) -> StateSpace:
    """One state space for ``y = sum_i (b_i / a) u_i`` over a common denominator ``a`` (powers of
    z^-1, a[0] = 1): the transposed direct form II, each pole realized once."""
    n = max(a.size, *(b.size for b in nums)) - 1
    a = np.concatenate([a, np.zeros(n + 1 - a.size)])
    A = np.zeros((n, n))
    if n:
        A[:, 0] = -a[1:]
        A[:-1, 1:] = np.eye(n - 1)
    B = np.zeros((n, len(nums)))
    D = np.zeros((1, len(nums)))
    for i, b in enumerate(nums):
        b = np.concatenate([b, np.zeros(n + 1 - b.size)])
        B[:, i] = b[1:] - a[1:] * b[0]
        D[0, i] = b[0]
    C = np.zeros((1, n))
    if n:
        C[0, 0] = 1.0
    return StateSpace(A, B, C, D, ts)


def _block_diag_inputs(systems: list[StateSpace], ts: float) -> StateSpace:
    """The sum of the outputs of independent single-input systems, each on its own input."""
    n = sum(s.n_states for s in systems)
    A = np.zeros((n, n))
    B = np.zeros((n, len(systems)))
    C = np.zeros((1, n))
    D = np.zeros((1, len(systems)))
    i = 0
    for j, s in enumerate(systems):
        m = s.n_states
        A[i:i + m, i:i + m] = s.A
        B[i:i + m, j] = s.B[:, 0]
        C[0, i:i + m] = s.C[0]
        D[0, j] = s.D[0, 0]
        i += m
    return StateSpace(A, B, C, D, ts)


def _as_state_space(transfer, ts: float, where: str) -> StateSpace:
    """A declared transfer (python-control system, ``(b, a)`` or a number) as a 1-input state space."""
    import control
    if isinstance(transfer, (control.TransferFunction, control.StateSpace)):
        if transfer.isctime():
            raise ConfigError(f"{where}: a continuous-time system; give the discrete one at Ts = {ts:g} s "
                              "(control.c2d, or dt=Ts)")
        if transfer.dt not in (True, None) and abs(float(transfer.dt) - ts) > 1e-12 * ts:
            raise ConfigError(f"{where}: its sample time is {transfer.dt} s, the run's is {ts:g} s")
        sys = control.ss(transfer)
        if sys.ninputs != 1 or sys.noutputs != 1:
            raise ConfigError(f"{where}: one input and one output per declared input, got "
                              f"{sys.ninputs} x {sys.noutputs}")
        return StateSpace(np.atleast_2d(sys.A), np.atleast_2d(sys.B).reshape(-1, 1) if sys.nstates else
                          np.zeros((0, 1)), np.atleast_2d(sys.C).reshape(1, -1) if sys.nstates else np.zeros((1, 0)),
                          np.atleast_2d(sys.D), ts)
    if isinstance(transfer, (int, float, np.floating, np.integer)) and not isinstance(transfer, bool):
        return StateSpace(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.array([[float(transfer)]]), ts)
    b, a = _coefficients(transfer, where)
    return tdf2_realization([b], a, ts)


def with_lags(core: StateSpace, lags: list[int], ts: float) -> StateSpace:
    """``core`` with a delay line of ``lags[i]`` samples before its input ``i``."""
    extra = sum(lags)
    n0 = core.n_states
    n = n0 + extra
    m = len(lags)
    A = np.zeros((n, n))
    B = np.zeros((n, m))
    C = np.zeros((1, n))
    A[:n0, :n0] = core.A
    C[0, :n0] = core.C[0]
    D = np.zeros((1, m))
    i = n0
    for j, lag in enumerate(lags):
        if lag == 0:
            B[:n0, j] = core.B[:, j]
            D[0, j] = core.D[0, j]
            continue
        # w_1 = u[k-1] ... w_lag = u[k-lag]: the core sees w_lag
        B[i, j] = 1.0
        for t in range(1, lag):
            A[i + t, i + t - 1] = 1.0
        last = i + lag - 1
        A[:n0, last] += core.B[:, j]
        C[0, last] += core.D[0, j]
        i += lag
    return StateSpace(A, B, C, D, ts)


# the controllers' models by their declaration and parameters: a population's drives share the
# servo's, and the stability check before each run asks for it (docs/performance.md)
CONTROLLER_MODELS = DesignMemo("controller models")


def controller_state_space(spec: ControllerSpec, params: dict, ts: float) -> StateSpace:
    """The declared model of ``spec`` at ``params``, its inputs (in declaration order) lagged as
    declared: one state space from the raw input signals to the command [V].

    A declared model is a function of the controller's parameters alone, so it is made once per
    process for the same declaration, parameters and sample time (read-only)."""
    key = (spec.name, spec.source, spec.linear_model, tuple((i.signal, i.lag) for i in spec.inputs),
           params_key(params), ts)
    return CONTROLLER_MODELS.get(key, lambda: _controller_state_space(spec, params, ts))


def _controller_state_space(spec: ControllerSpec, params: dict, ts: float) -> StateSpace:
    where = f"{spec.name} ({spec.source or 'declared here'}): its linear_model"
    try:
        model = spec.linear_model(params)
    except ConfigError:
        raise
    except Exception as exc:      # a plugin's bug: named, not a traceback
        raise ConfigError(f"{where} raised {type(exc).__name__}: {exc}") from None
    import control
    inputs = [i.signal for i in spec.inputs]
    if isinstance(model, control.StateSpace) and not isinstance(model, dict):
        if model.ninputs != len(inputs) or model.noutputs != 1:
            raise ConfigError(f"{where}: a state space with {len(inputs)} inputs ({', '.join(inputs)}) and one "
                              f"output was expected, got {model.ninputs} x {model.noutputs}")
        core = StateSpace(np.atleast_2d(model.A).reshape(model.nstates, model.nstates),
                          np.atleast_2d(model.B).reshape(model.nstates, len(inputs)),
                          np.atleast_2d(model.C).reshape(1, model.nstates), np.atleast_2d(model.D), ts)
        return with_lags(core, [i.lag for i in spec.inputs], ts)
    if not isinstance(model, dict):
        raise ConfigError(f"{where}: return {{input signal: transfer}} or one state space, got {type(model).__name__}")
    unknown = sorted(set(model) - set(inputs))
    if unknown:
        raise ConfigError(f"{where}: {', '.join(unknown)} is no declared input; the inputs are {', '.join(inputs)}")
    pairs = []
    for sig in inputs:
        t = model.get(sig, 0.0)
        pairs.append(t if isinstance(t, tuple) or isinstance(t, list) else None)
    if all(p is not None for p in pairs):
        coeffs = [_coefficients(p, f"{where}[{s!r}]") for p, s in zip(pairs, inputs)]
        a0 = coeffs[0][1]
        # one denominator for every input: the same to 1e-12 (np.allclose, 15-20 us a call, only
        # where the floats are not equal outright, as a design that shares them gives them)
        if all(a.size == a0.size and (np.array_equal(a, a0) or np.allclose(a, a0, rtol=1e-12, atol=0.0))
               for _, a in coeffs[1:]):
            core = tdf2_realization([b for b, _ in coeffs], a0, ts)
            return with_lags(core, [i.lag for i in spec.inputs], ts)
    parts = [_as_state_space(model.get(s, 0.0), ts, f"{where}[{s!r}]") for s in inputs]
    return with_lags(_block_diag_inputs(parts, ts), [i.lag for i in spec.inputs], ts)


@dataclass
class _Signal:
    """A signal of sample k as ``C x[k] + D e[k]`` over the whole loop's states and inputs."""

    c: np.ndarray
    d: np.ndarray


@dataclass
class _Blocks:
    plant: StateSpace
    sensors: StateSpace
    controllers: dict[str, StateSpace]
    specs: dict[str, ControllerSpec]

    @property
    def n(self) -> int:
        return self.plant.n_states + self.sensors.n_states + sum(s.n_states for s in self.controllers.values())


def assemble(blocks: _Blocks, inputs: tuple[str, ...], outputs: list[str], opened: bool) -> tuple[StateSpace, list[str]]:
    """The whole loop as one state space from ``inputs`` to ``outputs`` (closed, or opened at the
    plant input, whose input is then ``v``)."""
    n, ne = blocks.n, len(inputs)
    ts = blocks.plant.dt
    off = {"plant": 0, "sensors": blocks.plant.n_states}
    i = off["sensors"] + blocks.sensors.n_states
    for name, s in blocks.controllers.items():
        off[name] = i
        i += s.n_states
    signals: dict[str, _Signal] = {}

    def state_rows(block: str, sys: StateSpace) -> np.ndarray:
        c = np.zeros((sys.n_outputs, n))
        c[:, off[block]:off[block] + sys.n_states] = sys.C
        return c

    pc = state_rows("plant", blocks.plant)
    for j, name in enumerate(PLANT_OUTPUTS):
        signals[name] = _Signal(pc[j], np.zeros(ne))
    sc = state_rows("sensors", blocks.sensors)
    for j, name in enumerate(SENSOR_OUTPUTS):
        signals[name] = _Signal(sc[j], np.zeros(ne))
    for alias, real in ALIASES.items():
        signals[alias] = signals[real]
    for sig in inputs:
        e = np.zeros(ne)
        e[inputs.index(sig)] = 1.0
        signals.setdefault(sig, _Signal(np.zeros(n), e))

    def signal(name: str, who: str) -> _Signal:
        if name not in signals:
            raise ConfigError(f"{who} reads {name!r}, which the linear loop does not have")
        return signals[name]

    # the commands: only a lag-0 input passes straight through, and those are the plant's and
    # the sensors' signals, known already; the lagged ones enter the delay lines' states
    for name, sys in blocks.controllers.items():
        spec = blocks.specs[name]
        c = state_rows(name, sys)[0]
        d = np.zeros(ne)
        for j, inp in enumerate(spec.inputs):
            if sys.D[0, j] != 0.0:
                s = signal(inp.signal, name)
                c = c + sys.D[0, j] * s.c
                d = d + sys.D[0, j] * s.d
        signals[spec.command] = _Signal(c, d)
    u_cmd = _Signal(np.zeros(n), np.zeros(ne))
    for spec in blocks.specs.values():
        u_cmd = _Signal(u_cmd.c + signals[spec.command].c, u_cmd.d + signals[spec.command].d)
    signals["u_cmd"] = u_cmd
    if opened:
        signals["dac_v"] = signals["v"]
    else:
        inj = signals["injection_v"]
        signals["dac_v"] = _Signal(u_cmd.c + inj.c, u_cmd.d + inj.d)
    A = np.zeros((n, n))
    B = np.zeros((n, ne))

    def feed(block: str, sys: StateSpace, sources: list[str], who: str) -> None:
        rows = slice(off[block], off[block] + sys.n_states)
        A[rows, rows] += sys.A
        for j, src in enumerate(sources):
            if src is None:
                continue
            s = signal(src, who)
            A[rows] += np.outer(sys.B[:, j], s.c)
            B[rows] += np.outer(sys.B[:, j], s.d)

    feed("plant", blocks.plant, ["dac_v", "table_accel" if "table_accel" in inputs else None,
                                 "runout_m" if "runout_m" in inputs else None], "drive_plant")
    feed("sensors", blocks.sensors, ["base_accel"], "accel_pair")
    for name, sys in blocks.controllers.items():
        feed(name, sys, [i.signal for i in blocks.specs[name].inputs], name)
    C = np.vstack([signal(o, "the analysis").c for o in outputs]) if outputs else np.zeros((0, n))
    D = np.vstack([signal(o, "the analysis").d for o in outputs]) if outputs else np.zeros((0, ne))
    return StateSpace(A, B, C, D, ts), outputs


def _control(sys: StateSpace, inputs, outputs, name: str):
    import control
    return control.ss(sys.A, sys.B, sys.C, sys.D, sys.dt, inputs=list(inputs), outputs=list(outputs), name=name)


class LinearLoop:
    """The linear loop of a run's controllers.

    Parameters
    ----------
    params : dict
        The run's validated ``{node: {parameter: value}}`` after design (``RunConfig.params``).
    specs : dict of ControllerSpec
        The run's controllers; every one needs a ``linear_model``.
    plant : DrivePlant, optional
        The :class:`hdd_plant.drive.DrivePlant` of ``params["drive_plant"]`` if one is at hand:
        its discretization is the loop's plant (:func:`hdd_plant.linear.plant_model`).
    """

    def __init__(self, params: dict, specs: dict[str, ControllerSpec], plant=None):
        missing = [n for n, s in specs.items() if s.linear_model is None]
        if missing:
            raise ConfigError(f"{', '.join(missing)} declares no linear model (ControllerSpec.linear_model), so the "
                              "loop cannot be analysed; declare one (docs/writing-a-controller.md, 'Linear model') "
                              "or leave it out of the set")
        self.params, self.specs = params, dict(specs)
        self.ts = params["drive_plant"]["sample_time_s"]
        self.commands = [s.command for s in specs.values()]
        self._ctrl = {n: controller_state_space(s, params[n], self.ts) for n, s in specs.items()}
        self._sensors = accel_pair_model(params["accel_pair"])
        self._plant = plant
        self._loop = _Blocks(plant_model(params["drive_plant"], table=False, plant=plant), self._sensors, self._ctrl,
                             self.specs)
        self.outputs = ["pes", "u_cmd", "dac_v", "base_accel_meas", *self.commands]
        self._loop_closed, _ = assemble(self._loop, ("runout_m", "injection_v"), ["pes"], opened=False)

    # the closed loop with the table and the loop opened are made when first asked for: the
    # pre-run stability check, once a run, needs the poles only (docs/performance.md)
    @functools.cached_property
    def _with_table(self) -> "_Blocks":
        return _Blocks(plant_model(self.params["drive_plant"], table=True, plant=self._plant), self._sensors, self._ctrl,
                       self.specs)

    @functools.cached_property
    def closed(self) -> StateSpace:
        """The closed loop, inputs :data:`CLOSED_INPUTS`, outputs :attr:`outputs`."""
        return assemble(self._with_table, CLOSED_INPUTS, self.outputs, opened=False)[0]

    @functools.cached_property
    def opened(self) -> StateSpace:
        """The loop opened at the plant input, inputs :data:`OPEN_INPUTS`, outputs ``u_cmd``, ``pes``."""
        return assemble(self._loop, OPEN_INPUTS, ["u_cmd", "pes"], opened=True)[0]

    # --- poles and responses -------------------------------------------------------------
    @property
    def poles(self) -> np.ndarray:
        """The closed loop's poles in z (the table's double pole at 1 left out)."""
        return np.linalg.eigvals(self._loop_closed.A)

    def worst_pole(self) -> tuple[complex, float, float]:
        """The pole of largest |z|: ``(z, |z|, frequency [Hz])``."""
        p = self.poles
        z = complex(p[int(np.argmax(np.abs(p)))]) if p.size else 0j
        return z, abs(z), abs(np.angle(z)) / (2 * np.pi * self.ts)

    @property
    def stable(self) -> bool:
        return self.worst_pole()[1] < 1.0

    def loop_gain(self, f_hz) -> np.ndarray:
        """``L(e^{j 2 pi f Ts})`` at the plant input (``-u_cmd / v`` with the loop opened there)."""
        return -self.opened.freqresp(f_hz)[:, 0, 0]

    def sensitivity(self, f_hz) -> np.ndarray:
        return 1.0 / (1.0 + self.loop_gain(f_hz))

    def complementary(self, f_hz) -> np.ndarray:
        loop = self.loop_gain(f_hz)
        return loop / (1.0 + loop)

    def response(self, f_hz, source: str = "table_accel", output: str = "pes") -> np.ndarray:
        """The closed loop's ``output`` per unit of ``source`` (one of :data:`CLOSED_INPUTS`)."""
        return self.closed.freqresp(f_hz)[:, self.outputs.index(output), CLOSED_INPUTS.index(source)]

    def margins(self, n: int = 6000) -> Margins:
        """Every crossing of L between 1 Hz and just below Nyquist (the grid refined exactly)."""
        return margins(self.loop_gain, 1.0, 0.999 * 0.5 / self.ts, n)

    # --- python-control objects -----------------------------------------------------------
    def control_systems(self) -> dict:
        """``L``, ``S``, ``T``, the closed loop and the plant's paths as python-control systems."""
        import control
        op = _control(self.opened, OPEN_INPUTS, ["u_cmd", "pes"], "opened")
        loop = -op[0, 0]
        loop.name = "L"
        one = control.ss([], [], [], [[1.0]], self.ts)
        sens = control.feedback(one, loop)
        sens.name = "S"
        comp = control.feedback(loop, one)
        comp.name = "T"
        plant = self._with_table.plant
        p = _control(plant, PLANT_INPUTS, ["pes", "track", "head", "base_accel", "force"], "drive_plant")
        return {"L": loop, "S": sens, "T": comp,
                "closed_loop": _control(self.closed, CLOSED_INPUTS, self.outputs, "closed_loop"),
                "plant_dac_to_pes": p[0, 0], "plant_table_to_pes": p[0, 1], "plant_runout_to_pes": p[0, 2],
                "plant_dac_to_base_accel": p[3, 0]}

    def export(self, path: Path, f_hz: np.ndarray | None = None) -> Path:
        """Write L, S, T to ``.npz`` (their A, B, C, D, dt and frequency responses) or ``.csv``
        (the frequency responses: magnitude [dB] and phase [deg])."""
        path = Path(path)
        f = np.geomspace(1.0, 0.999 * 0.5 / self.ts, 2000) if f_hz is None else np.asarray(f_hz, dtype=float)
        loop = self.loop_gain(f)
        resp = {"L": loop, "S": 1.0 / (1.0 + loop), "T": loop / (1.0 + loop),
                "pes_per_table_accel": self.response(f), "pes_per_runout": self.response(f, "runout_m")}
        path.parent.mkdir(parents=True, exist_ok=True)
        if path.suffix == ".npz":
            arrays = {"f_hz": f, "poles": self.poles, "dt": self.ts}
            for name, sys in self.control_systems().items():
                if name in ("L", "S", "T", "closed_loop"):
                    for m in "ABCD":
                        arrays[f"{name}_{m}"] = np.asarray(getattr(sys, m))
            arrays.update({f"{k}_response": v for k, v in resp.items()})
            np.savez(path, **arrays)
        elif path.suffix == ".csv":
            with path.open("w", newline="") as fh:
                w = csv.writer(fh)
                w.writerow(["f_hz"] + [f"{k}_{q}" for k in resp for q in ("mag_db", "phase_deg")])
                for i, fi in enumerate(f):
                    row = [f"{fi:.6g}"]
                    for v in resp.values():
                        row += [f"{20 * np.log10(abs(v[i])):.6g}", f"{np.angle(v[i], deg=True):.6g}"]
                    w.writerow(row)
        else:
            raise ConfigError(f"--export {path}: give a .npz or .csv file name")
        return path


def closed_form_reduction_pct(loop: LinearLoop, baseline: LinearLoop, f_hz, source: str = "table_accel") -> np.ndarray:
    """The closed form of a run's reduction against its baseline at ``f_hz``:
    ``100 (1 - |PES / source| / |PES_baseline / source|)`` [%]."""
    return 100.0 * (1.0 - np.abs(loop.response(f_hz, source)) / np.abs(baseline.response(f_hz, source)))


def loop_report(loop: LinearLoop, baseline: LinearLoop | None = None,
                sine_hz: tuple[float, ...] = (40.0, 60.0, 100.0, 200.0)) -> dict:
    """What ``hdd-bench loop --controllers`` prints: every crossing's margin, the closed loop's
    poles, |S| and |T| peaks, and the closed-form PES reductions against ``baseline`` (fb)."""
    m = loop.margins()
    z, radius, f_pole = loop.worst_pole()
    f = np.geomspace(1.0, 0.999 * 0.5 / loop.ts, 4000)
    gain = loop.loop_gain(f)
    t_mag = np.abs(gain / (1.0 + gain))
    poles = loop.poles
    out = {**m.to_dict(), "stable": bool(radius < 1.0),
           "poles": {"count": int(poles.size), "max_radius": radius, "worst": {"re": z.real, "im": z.imag,
                                                                                "freq_hz": f_pole}},
           "complementary_peak_db": float(20 * np.log10(np.max(t_mag))),
           "complementary_peak_hz": float(f[int(np.argmax(t_mag))]),
           "controllers": list(loop.specs)}
    if baseline is not None:
        fs = np.asarray(sine_hz, dtype=float)
        out["reduction_vs_fb_pct"] = {
            "table_accel": {f"{x:g}": float(r) for x, r in zip(fs, closed_form_reduction_pct(loop, baseline, fs))},
            "runout_m": {f"{x:g}": float(r) for x, r in
                         zip(fs, closed_form_reduction_pct(loop, baseline, fs, "runout_m"))}}
    return out
