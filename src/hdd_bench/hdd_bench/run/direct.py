"""The direct execution mode: the node cores wired in one loop, no middleware.

The loop is the wiring of :mod:`hdd_common.wiring`, composed for the run's controllers by
:mod:`hdd_bench.run.fused`: with every controller compiled it is one compiled function per block; a
controller without a compiled step makes the run go per sample in Python (the same steps, the same
floats, slower).  Either way the run writes the bag the graph modes write, sample for sample.
"""
from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numba
import numpy as np
from numba.core.errors import NumbaError

from hdd_bench.bags import DiskFull, MemoryRecorder, RunBagWriter, disk_full_reason
from hdd_bench.core import RunConfig
from hdd_bench.run.fused import NOT_FAILED, PLANT_SIGNALS, SENSOR_SIGNALS, Composition
from hdd_common.controller import failure_reason, fault_text, raised_reason
from hdd_common.memo import params_key
from hdd_common.wiring import excitation_signal, run_topics
from hdd_plant.accelerometer import AccelerometerPair, accel_step
from hdd_plant.drive import DrivePlant, plant_excite, plant_output, target_code
from hdd_shaker.shaker import Shaker

if TYPE_CHECKING:
    from hdd_bench.bags import RunBag

BLOCK = 2000   # samples per bag chunk in the graph modes
# samples per simulated block in the direct mode (one bag chunk, one progress report): 0.5 s at
# 20 kHz, large enough that the per-block work in Python is small beside the fused loop's
DIRECT_BLOCK = 10_000


@dataclass
class RunResult:
    run_id: str
    bag: Path
    samples: int
    status: str
    wall_s: float
    kept: RunBag | None = None     # what the bag holds of the signals asked for (RunBagWriter.kept)
    # wall time [s] in the fused loop (next_block: the shaker's samples, the noise, the lockstep
    # loop), the rest of wall_s being the run's setup and recording (direct mode; None: a graph run)
    loop_s: float | None = None


class ControllerFailed(RuntimeError):
    """A controller raised, or gave a command that is not a finite number, at sample ``k``, of
    simulated time ``t_s`` [s]; its message is :func:`hdd_common.controller.fault_text`'s, as a
    run's status words it after ``failed: ``."""

    def __init__(self, name: str, k: int, reason: str, ts: float):
        self.name, self.k, self.reason, self.t_s = name, k, reason, k * ts
        super().__init__(fault_text(name, reason, self.t_s))


_SCALARS = (float, int, str, bool, type(None))


def copy_params(values: dict) -> dict:
    """A deep copy of a node's (or every node's) parameters, as ``copy.deepcopy`` makes it: numbers,
    strings and lists of numbers, the values a schema passes, copied without its memo (which
    costs more than the copy: docs/performance.md); anything else by ``copy.deepcopy``."""
    import copy
    out = {}
    for k, v in values.items():
        if isinstance(v, _SCALARS):
            out[k] = v
        elif isinstance(v, dict):
            out[k] = copy_params(v)
        elif isinstance(v, list) and all(isinstance(x, _SCALARS) for x in v):
            out[k] = list(v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def block_key(kind, params: dict) -> tuple:
    """The key of a fixed block's design: its kind and :func:`params_key` of its parameters."""
    return (kind.__name__,) + params_key(params)


class FixedBlocks:
    """The fixed blocks' cores (shaker, drive plant, accelerometer pair) built from parameters,
    each design made once per process for its exact parameter values.

    A block's design (the shaker's washout, the plant's discretized analog chain, the sensors'
    low-pass: scipy's filter designs and matrix exponentials) depends on its parameters only, and
    costs more than a short run's loop (docs/performance.md); a population's runs of one drive share
    it, as do the build's check (:func:`hdd_bench.run.build.check_cores`) and the run.

    Each block is built once as a template that never runs; a run gets a copy of it, ``reset()``:
    a block's reset makes every state it runs on anew (zero states, its noise re-seeded from its
    parameters), so the copy is the block a fresh build gives, to the last bit, and the design's
    arrays, which no step writes, are shared.  The key is the parameters themselves, each value
    with its type (:func:`block_key`)."""

    SIZE = 64             # templates kept (all kinds): a drive's runs come one after another
    _built: dict[tuple, object] = {}
    hits = misses = 0

    @classmethod
    def make(cls, kind, params: dict):
        """A fresh ``kind`` (Shaker, DrivePlant or AccelerometerPair) of ``params``."""
        import copy
        fresh = copy.copy(cls.template(kind, params))
        fresh.reset()
        return fresh

    @classmethod
    def template(cls, kind, params: dict):
        """The shared template of ``kind`` for ``params``, built if it is not kept: for what only
        reads its design (the build's checks: a block's design refuses bad values, the linear
        loop takes the plant's discretization), never to run (:meth:`make` gives a block to run).
        A check that took a fresh block paid for a copy and a reset (a profile made anew, the
        noise re-seeded) it never used."""
        key = block_key(kind, params)
        template = cls._built.pop(key, None)
        if template is None:
            cls.misses += 1
            template = kind(copy_params(params))     # its own parameters: a caller's later edit is not its
        else:
            cls.hits += 1
        cls._built[key] = template      # the most recent last
        while len(cls._built) > cls.SIZE:
            del cls._built[next(iter(cls._built))]
        return template


class Cores:
    """The cores of one run, built from its validated parameters and controller declarations.

    ``observed``: the signals read outside the loop (what a recorder keeps); None, every one (a bag
    records them all).  The accelerometer pair's noise is drawn only where its outputs are read,
    by a controller or from outside: in a population run that keeps no bag, the feedback-only and
    observer sets read neither, and its two streams cost a fifth of the loop's time
    (docs/performance.md).  An output nobody reads feeds nothing back, so the rest is the same."""

    def __init__(self, cfg: RunConfig, observed: frozenset[str] | None = None):
        p = cfg.params
        self.shaker = FixedBlocks.make(Shaker, p["shaker"])
        self.plant = FixedBlocks.make(DrivePlant, p["drive_plant"])
        self.accel = FixedBlocks.make(AccelerometerPair, p["accel_pair"])
        self.specs = cfg.specs
        self.ts = cfg.ts
        self.controllers = {name: spec.make_core(p[name]) for name, spec in cfg.specs.items()}
        self.layout = Composition(cfg.specs)
        # the lagged inputs: row = signal, column = lag - 1 (carried from block to block)
        self.history = np.zeros((max(1, len(self.layout.history_signals)), self.layout.history_len))
        self.snapshots_every = {n: self.controllers[n].snapshot_every for n in self.layout.snapshotting}
        read = {inp.signal for spec in cfg.specs.values() for inp in spec.inputs}
        self.sensors_read = observed is None or bool((read | set(observed)) & set(SENSOR_SIGNALS))

    @property
    def compiled(self) -> bool:
        return self.layout.compiled


def simulate_rows(cores: Cores, excitation: np.ndarray, target: str, k0: int = 0, samples: int = 0,
                  snapshots: dict | None = None) -> tuple[np.ndarray, int, ControllerFailed | None]:
    """Run ``len(excitation)`` lockstep samples from sample ``k0``.

    Returns ``(rows, done, failure)``: ``rows[cores.layout.row[signal], :done]`` are the samples
    of each signal of :attr:`Composition.signals` (a fresh array each call, so a block's rows can
    be handed on without a copy), and ``failure`` is None or the :class:`ControllerFailed` of
    sample ``k0 + done``, the first that failed (``done`` samples before it are valid).
    Snapshots ``(k, array)`` of the controllers that declare them go to ``snapshots[name]`` on their
    schedule (``samples`` is the run's length, so the last sample is always one).
    """
    m = len(excitation)
    layout = cores.layout
    rows = np.empty((len(layout.signals), m))        # the loop writes every row of each sample it does
    excitation = np.ascontiguousarray(excitation, dtype=float)
    pes_noise = cores.plant.pes_noise(m)
    accel_noise = cores.accel.noise(m) if cores.sensors_read else np.zeros((m, 2))
    snaps = {n: (np.zeros(m // cores.snapshots_every[n] + 2, dtype=np.int64),
                 np.zeros((m // cores.snapshots_every[n] + 2, cores.controllers[n].snapshot().size)))
             for n in layout.snapshotting}
    if layout.compiled:
        done, failed = _compiled_block(cores, excitation, target, pes_noise, accel_noise, k0, rows, samples, snaps)
    else:
        done, failed = _python_block(cores, excitation, target, pes_noise, accel_noise, k0, rows, samples, snaps)
    if snapshots is not None:
        for n, (ks, ws, count) in snaps.items():
            snapshots.setdefault(n, []).extend((int(ks[j]), ws[j].copy()) for j in range(count))
    cores.plant.k += done
    return rows, done, None if failed is None else ControllerFailed(failed[0], k0 + done, failed[1], cores.ts)


def simulate_block(cores: Cores, excitation: np.ndarray, target: str, out: dict[str, np.ndarray],
                   k0: int = 0, samples: int = 0, snapshots: dict | None = None) -> int:
    """:func:`simulate_rows`, filling the arrays of ``out`` (any of :attr:`Composition.signals`);
    returns how many samples were done.  A controller that fails raises its
    :class:`ControllerFailed` after ``out`` holds the samples before the one that failed."""
    rows, done, failure = simulate_rows(cores, excitation, target, k0, samples, snapshots)
    for name, arr in out.items():
        if name in cores.layout.row:
            arr[:done] = rows[cores.layout.row[name], :done]
    if failure is not None:
        raise failure
    return done


def next_block(cores: Cores, m: int, target: str, k0: int, samples: int,
               snapshots: dict | None = None) -> tuple[dict[str, np.ndarray], int, ControllerFailed | None]:
    """The direct mode's next block of ``m`` samples from ``k0``, the shaker's excitation
    included: ``({signal: samples}, done, failure)`` as :func:`simulate_rows` (each signal's
    array has ``done`` samples: views of the block's rows)."""
    exc = cores.shaker.block(m)
    rows, done, failure = simulate_rows(cores, exc, target, k0, samples, snapshots)
    signals = {name: rows[r, :done] for name, r in cores.layout.row.items()}
    signals[excitation_signal(target)] = exc[:done]
    return signals, done, failure


def _compiled_block(cores, excitation, target, pes_noise, accel_noise, k0, rows, samples, snaps):
    layout = cores.layout
    args = []
    every = np.ones(len(layout.names), dtype=np.int64)
    count = np.zeros(len(layout.names), dtype=np.int64)
    for j, name in enumerate(layout.names):
        args.append(cores.controllers[name].kernel)
        if name in snaps:
            args += list(snaps[name])
            every[j] = cores.snapshots_every[name]
    loop = layout.compiled_loop()
    at = np.array([0, NOT_FAILED], dtype=np.int64)     # where the loop is: sample, controller
    bad = np.zeros(1)                                    # the command that was not finite
    raised = None
    try:
        done, failed = loop(cores.plant.kernel, cores.accel.kernel, *args, excitation, target_code(target), pes_noise,
                            accel_noise, k0, cores.history, rows, samples, every, count, at, bad)
    except Exception as exc:
        # a compiled step raised, or one does not compile: a plugin's bug ends its run, not the campaign
        if at[1] != NOT_FAILED:
            done, failed, raised = int(at[0]), int(at[1]), exc
        else:
            culprit = _step_that_does_not_compile(cores) if isinstance(exc, NumbaError) else None
            if culprit is None:
                raise                 # not in a controller's step: the bench's own error
            done, (failed, raised) = 0, culprit
    for j, name in enumerate(layout.names):
        if name in snaps:
            snaps[name] = (*snaps[name], int(count[j]))
    if failed < 0:
        return done, None
    name = layout.names[failed]
    if raised is not None:
        return done, (name, raised_reason(raised))
    return done, (name, failure_reason(cores.controllers[name], k0 + done, float(bad[0])))


def _step_that_does_not_compile(cores) -> tuple[int, Exception] | None:
    """The first controller whose compiled step numba cannot compile for what the loop gives it
    (its kernel, the sample index, a float per input), with numba's error; None if each does."""
    for j, name in enumerate(cores.layout.names):
        spec = cores.specs[name]
        try:
            spec.kernel_step.compile((numba.typeof(cores.controllers[name].kernel), numba.int64,
                                      *[numba.float64] * len(spec.inputs)))
        except NumbaError as exc:
            return j, exc
    return None


def _python_block(cores, excitation, target, pes_noise, accel_noise, k0, rows, samples, snaps):
    """The same lockstep, one Python call per block per sample: for controllers without a compiled
    step.  The fixed blocks call the same compiled steps the fused loop inlines, so the floats match."""
    layout = cores.layout
    plant_k, accel_k = cores.plant.kernel, cores.accel.kernel
    hist = cores.history
    steps = []
    for name, spec in cores.specs.items():
        core = cores.controllers[name]
        if spec.kernel_step is not None:
            fn = (lambda kern, step: lambda k, *x: step(kern, k, *x))(core.kernel, spec.kernel_step)
        else:
            fn = (lambda step: lambda k, *x: step(*x))(core.step)
        steps.append((name, spec, core, fn))
    count = {n: 0 for n in snaps}
    code = target_code(target)
    for i in range(excitation.size):
        k = k0 + i
        v = dict(zip(PLANT_SIGNALS, plant_output(plant_k, pes_noise[i])))
        v.update(zip(SENSOR_SIGNALS, accel_step(accel_k, v["base_accel"], accel_noise[i, 0], accel_noise[i, 1])))
        for name, spec, core, fn in steps:
            args = [v[inp.signal] if inp.lag == 0 else hist[layout.history_row[inp.signal], inp.lag - 1]
                    for inp in spec.inputs]
            try:
                u = float(fn(k, *args))
            except Exception as exc:       # a plugin's bug ends its run, not the campaign
                return i, (name, raised_reason(exc))
            if not np.isfinite(u):
                return i, (name, failure_reason(core, k, u))
            v[spec.command] = u
            if name in snaps and ((k + 1) % cores.snapshots_every[name] == 0 or k == samples - 1):
                ks, ws = snaps[name]
                ks[count[name]] = k
                ws[count[name], :] = core.snapshot()
                count[name] += 1
        u_cmd = 0.0
        for name in layout.order:
            u_cmd += v[cores.specs[name].command]
        e = float(excitation[i])
        v["u_cmd"] = u_cmd
        v["dac_v"] = plant_excite(plant_k, u_cmd, code, e)
        for name, r in layout.row.items():
            rows[r, i] = v[name]
        for sig, h in layout.history_row.items():
            hist[h, 1:] = hist[h, :-1]
            hist[h, 0] = v[sig]
    for n in snaps:
        snaps[n] = (*snaps[n], count[n])
    return excitation.size, None


class RunWatch:
    """What the bench checks on every recorded block of a run, whichever mode produced it: a PES
    that ran away (not finite, or beyond ``bench.pes_limit_m``) fails the run; a DAC command beyond
    the converter's range is counted and, with ``bench.dac_saturation: fail``, fails it too."""

    # A loop oscillating against the DAC's limits (unstable, or driven beyond what it can follow)
    # keeps the PES bounded; the status names it when the DAC railed in half of some 50 ms.  It is
    # not called diverged: a legitimate run can rail as long (the frozen FxLMS on a 1 G stepped sine
    # near 1 kHz: 60 %), as can a limit cycle (55-81 % for servo gains of 4-8 x).
    RAILED_WINDOW_S = 0.05
    RAILED_FRACTION = 0.5

    def __init__(self, cfg: RunConfig):
        from hdd_plant.electronics import Converter
        p = cfg.params["drive_plant"]
        self.ts, self.limit_m = cfg.ts, cfg.bench["pes_limit_m"]
        self.dac = Converter(p["dac.bits"], p["dac.span_v"])
        lo, hi = self.dac.limits_v
        # the range Converter.saturated allows: a command within it saturates nothing
        self.dac_lo, self.dac_hi = lo - 0.5 * self.dac.lsb_v, hi + 0.5 * self.dac.lsb_v
        self.fail_on_saturation = cfg.bench["dac_saturation"] == "fail"
        self.saturated, self.first_saturated_k = 0, None
        self.window = max(1, int(round(self.RAILED_WINDOW_S / self.ts)))
        self.recent = np.zeros(0, dtype=bool)      # the last window - 1 saturation flags
        self.railed, self.railed_k = 0.0, None      # the largest fraction railed in a window, and where
        self.failed_at: int | None = None           # the sample that failed the run

    def block(self, signals: dict[str, np.ndarray], k0: int) -> str:
        """'ok', or the failed status of the first bad sample of this block."""
        pes = signals["pes"]
        # the common block is within the limit: its peak says so (a NaN makes the peak NaN, which
        # compares false, and the sample is then found)
        peak = np.max(np.abs(pes)) if pes.size else 0.0
        if not (peak <= self.limit_m and np.isfinite(peak)):
            i = int(np.argmax(~(np.isfinite(pes) & (np.abs(pes) <= self.limit_m))))    # beyond, or not finite
            self.failed_at = k0 + i
            what = "not finite" if not np.isfinite(pes[i]) else f"|PES| = {abs(pes[i]) * 1e6:.1f} um > bench.pes_limit_m"
            return f"failed: diverged: {what} at t={(k0 + i) * self.ts:.6f} s"
        u = signals["u_cmd"]
        if u.size and self.dac_lo <= u.min() and u.max() <= self.dac_hi:
            # the common block: no command beyond the range, so no flag is set (the flags a
            # saturated block's would be, in fewer passes)
            tail = self.window - 1
            self.recent = (np.zeros(tail, dtype=bool) if u.size >= tail else
                           np.concatenate([self.recent, np.zeros(u.size, dtype=bool)])[-tail:]) if tail else self.recent[:0]
            return "ok"
        sat = self.dac.saturated(u)
        flags = np.concatenate([self.recent, sat])
        if flags.size >= self.window and sat.any():
            c = np.concatenate([[0], np.cumsum(flags)])
            frac = (c[self.window:] - c[:-self.window]) / self.window
            i = int(np.argmax(frac))
            if frac[i] > self.railed:
                self.railed, self.railed_k = float(frac[i]), k0 - self.recent.size + i + self.window - 1
        self.recent = flags[-(self.window - 1):] if self.window > 1 else flags[:0]
        if sat.any():
            if self.first_saturated_k is None:
                self.first_saturated_k = k0 + int(np.argmax(sat))
            self.saturated += int(np.count_nonzero(sat))
            if self.fail_on_saturation:
                self.failed_at = self.first_saturated_k
                return f"failed: {self.warnings()[0]} (bench.dac_saturation: fail)"
        return "ok"

    def warnings(self) -> list[str]:
        if not self.saturated:
            return []
        lo, hi = self.dac.limits_v
        text = (f"DAC saturated: {self.saturated} samples beyond {lo:g}..{hi:g} V, the first at "
                f"t={self.first_saturated_k * self.ts:.6f} s")
        if self.railed >= self.RAILED_FRACTION:
            text += (f"; railed in {100 * self.railed:.0f} % of the {self.RAILED_WINDOW_S * 1e3:g} ms before "
                     f"t={self.railed_k * self.ts:.6f} s: the loop oscillates against the DAC's limits "
                     "(unstable, or driven beyond what it can follow)")
        return [text]

    def record(self) -> dict:
        """The status record's part: the warnings and the count."""
        return {"warnings": self.warnings(), "dac_saturated_samples": self.saturated}


class BlockRecorder:
    """Checks and writes the direct mode's blocks on a thread of its own, so the bag is written
    while the next block is simulated (the fused loop releases the interpreter).

    Blocks are taken in order; the first failure (the simulation's own, or the watch's) ends the
    recording, and blocks simulated after it are dropped, so the bag and the status are what a
    block-by-block loop would have written.
    """

    def __init__(self, bag: RunBagWriter, watch: RunWatch, ts_ns: int, threaded: bool = True):
        import queue
        import threading
        self.bag, self.watch, self.ts_ns = bag, watch, ts_ns
        self.status = "ok"
        self.error: BaseException | None = None
        self._queue = queue.Queue(maxsize=2)      # bounds the blocks in memory
        self._thread = None
        if threaded:           # not for a MemoryRecorder: copying a block is quicker than a thread's start
            self._thread = threading.Thread(target=self._run, name="direct-recorder", daemon=True)
            self._thread.start()

    def put(self, k0: int, signals: dict[str, np.ndarray], snapshots: dict, status: str) -> None:
        """Block of samples ``k0 ...`` (as many as the arrays hold); ``status`` is the simulation's."""
        if self._thread is None:
            if self.status == "ok" and self.error is None:
                self._take(k0, signals, snapshots, status)
            return
        self._queue.put((k0, signals, snapshots, status))

    @property
    def samples(self) -> int:
        """Samples the bag keeps (a block the disk did not take is not counted)."""
        return self.bag.samples

    def _run(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                if self.error is None:
                    try:
                        self.bag.settle()     # each block's writes ran behind the next block's simulation
                    except BaseException as exc:
                        self.error = exc
                return
            if self.status != "ok" or self.error is not None:
                continue
            self._take(*item)

    def _take(self, k0: int, signals: dict[str, np.ndarray], snapshots: dict, status: str) -> None:
        """Check and write one block (on the recorder's thread, or in :meth:`put`)."""
        try:
            if status == "ok":
                status = self.watch.block(signals, k0)
            m = len(next(iter(signals.values())))
            if self.watch.failed_at is not None:
                # the run ends with the sample that failed it
                m = self.watch.failed_at - k0 + 1
                signals = {name: v[:m] for name, v in signals.items()}
                snapshots = {t: [(k, w) for k, w in snaps if k < k0 + m] for t, snaps in snapshots.items()}
            self.bag.write_samples((k0 + np.arange(m, dtype=np.int64)) * self.ts_ns, signals)
            for topic, snaps in snapshots.items():
                if snaps:
                    self.bag.write_weights_block(topic, np.array([k for k, _ in snaps], dtype=np.int64) * self.ts_ns,
                                                 np.array([w for _, w in snaps]))
            self.status = status
        except BaseException as exc:      # handed to the simulating thread in close()
            self.error = exc

    def close(self) -> None:
        """Wait for every block put so far; re-raise what went wrong in the thread."""
        if self._thread is None:
            if self.error is None:
                self.bag.settle()
        else:
            self._queue.put(None)
            self._thread.join()
        if self.error is not None:
            raise self.error


def run_direct(cfg: RunConfig, bag_path: Path, progress=None, keep: frozenset[str] = frozenset(),
               write_bag: bool = True, live=None) -> RunResult:
    """Simulate one run and record it; returns how it went.

    ``progress(samples_done, samples_total, wall_s)`` is called after each block.  ``keep``: signals
    the result also carries as the bag holds them (``kept``, :meth:`RunBagWriter.kept`).
    ``write_bag = False``: no bag is written; ``kept`` is what the bag would have held of ``keep``
    (:class:`hdd_bench.bags.MemoryRecorder`: the metrics of a population run, computed as it goes).
    ``live``: a :class:`hdd_bench.run.live.LiveServer` the bag writer also hands what it records
    to (its ``tap``: hdd-bench run --live).  The three steps of :class:`DirectRun`, in turn.
    """
    run = DirectRun(cfg, bag_path, keep, write_bag, live)
    try:
        run.simulate(progress)
    finally:
        result = run.finish()
    return result


class DirectRun:
    """One direct run in three steps: made (its cores, topics and recorder), :meth:`simulate`
    (the blocks, recorded as they come) and :meth:`finish` (the bag closed with its status).

    :func:`run_direct` takes the three in turn.  A population task that keeps no bags takes each
    step for several runs before the next (:func:`hdd_bench.campaigns.population.tasks.run_bagless`):
    the setups and the metrics then run one after another, not each after a loop that left the
    caches cold, and they cost a third less (docs/performance.md).  ``wall_s`` counts this run's
    own steps only."""

    def __init__(self, cfg: RunConfig, bag_path: Path, keep: frozenset[str] = frozenset(), write_bag: bool = True,
                 live=None):
        t0 = time.perf_counter()
        self.cfg, self.bag_path, self.keep = cfg, bag_path, keep
        # a bag, or the live view, reads every signal; a recorder that writes nothing, the kept ones
        self.cores = Cores(cfg, observed=None if write_bag or live is not None else frozenset(keep))
        self.target = cfg.params["shaker"]["profile.target"]
        topics = run_topics(self.target, cfg.specs)
        # every topic's signals, and what the watch reads
        self.recorded = list(dict.fromkeys([s for t in topics for s in t.signals] + ["u_cmd", "dac_v", "force"]))
        self.samples = cfg.samples
        ts_ns = int(round(cfg.ts * 1e9))
        config = {**cfg.to_json(), "topics": [t.name for t in topics], "mode": "direct", "samples": self.samples}
        self.notes = []
        if not self.cores.compiled:
            slow = [name for name, s in cfg.specs.items() if s.kernel_step is None]
            self.notes.append(f"direct mode per sample in Python: {', '.join(slow)} has no compiled step "
                              "(kernel_step); the samples are the same, the run is slower")
            print(f"{cfg.run_id}: {self.notes[-1]}", file=sys.stderr)
        writer = RunBagWriter if write_bag else MemoryRecorder
        weights = [cfg.specs[name].weights_topic for name in self.cores.layout.snapshotting]
        self.bag = writer(bag_path, topics, config, weights=weights, keep=keep, compression=cfg.bench["bag_compression"],
                          **({"tap": live} if live is not None else {}))      # live (F1, issue 38)
        self.status = "ok"
        self.watch = RunWatch(cfg)
        self.recorder = BlockRecorder(self.bag, self.watch, ts_ns, threaded=write_bag)
        self.loop_s = 0.0
        self.wall_s = time.perf_counter() - t0

    def simulate(self, progress=None) -> None:
        """Every block of the run, each handed to the recorder; ``progress`` as :func:`run_direct`'s."""
        t0 = time.perf_counter()
        cfg, cores, recorder, n = self.cfg, self.cores, self.recorder, self.samples
        simulated = 0
        try:
            try:
                for k0 in range(0, n, DIRECT_BLOCK):
                    if recorder.status != "ok" or recorder.error is not None:
                        break
                    m = min(DIRECT_BLOCK, n - k0)
                    snapshots = {}
                    t_block = time.perf_counter()
                    block, m_done, failure = next_block(cores, m, self.target, k0, n, snapshots)
                    self.loop_s += time.perf_counter() - t_block
                    sim_status = "ok"
                    if failure is not None:
                        # the samples before the one that failed are valid: keep them
                        sim_status = f"failed: {failure}"
                    recorder.put(k0, {s: block[s] if s in block else np.zeros(m_done) for s in self.recorded},
                                 {cfg.specs[name].weights_topic: snaps for name, snaps in snapshots.items()}, sim_status)
                    simulated += m_done
                    if progress:
                        progress(simulated, n, self.wall_s + time.perf_counter() - t0)
                    if sim_status != "ok":
                        break
            finally:
                recorder.close()
            self.status = recorder.status
        except DiskFull as exc:
            self.status = f"failed: {disk_full_reason(exc, recorder.samples * cfg.ts)}"
        except BaseException as exc:
            self.status = (f"failed: {type(exc).__name__}: {exc}" if not isinstance(exc, KeyboardInterrupt)
                           else "failed: interrupted")
            raise
        finally:
            self.wall_s += time.perf_counter() - t0

    def finish(self) -> RunResult:
        """Close the bag with the run's status (what was recorded stays, whatever ended it)."""
        t0 = time.perf_counter()
        cfg = self.cfg
        done = self.recorder.samples
        record = self.watch.record()
        record["warnings"] = self.notes + record["warnings"]
        self.bag.close({"status": self.status, "samples": done, "sim_time_s": done * cfg.ts, "mode": "direct",
                        "wall_s": round(self.wall_s + time.perf_counter() - t0, 3), **record})
        kept = self.bag.kept() if self.keep else None
        self.wall_s += time.perf_counter() - t0
        return RunResult(cfg.run_id, self.bag_path, done, self.status, self.wall_s, kept, self.loop_s)
