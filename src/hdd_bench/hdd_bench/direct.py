"""The direct execution mode: the node cores wired in one loop, no middleware.

This module is the one place where the signal flow of a run is written down
for the embedded path; the graph modes wire the same cores over topics in the
same order (ARCHITECTURE.md, lockstep):

    sample k:  shaker -> table_accel[k]
               plant.output()          PES[k], base accel[k]   (controls <= k-1)
               accel_pair.step         readings[k]             (base accel <= k-1)
               servo.step(PES[k])      u_servo[k]
               iir_ff.step(readings[k])              u_iir[k]
               fxlms_ff.step(readings[k], PES[k])    u_fxlms[k]  (new every update period)
               observer.step(PES[k], u_servo[k-1])   u_dob[k]
               plant.update(sum u[k])  advance to k+1
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hdd_plant.jit import borrow, njit

from hdd_controllers.dob import DisturbanceObserver, dob_step
from hdd_controllers.feedforward import IirFeedforward
from hdd_controllers.fxlms import Diverged, FxlmsFeedforward, fxlms_ff_step
from hdd_controllers.iir import tdf2_step
from hdd_controllers.lead_lag import LeadLagServo, servo_step
from hdd_plant.accelerometer import AccelerometerPair, accel_step
from hdd_plant.drive import DrivePlant, plant_output, plant_update
from hdd_shaker.shaker import Shaker

from .bag import RunBagWriter
from .config import RunConfig
from hdd_plant.topics import run_topics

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


class Cores:
    """The cores of one run, built from its validated parameters."""

    def __init__(self, cfg: RunConfig):
        p = cfg.params
        self.shaker = Shaker(p["shaker"])
        self.plant = DrivePlant(p["drive_plant"])
        self.accel = AccelerometerPair(p["accel_pair"])
        self.servo = LeadLagServo(p["servo"])
        c = cfg.controllers
        self.iir = IirFeedforward(p["iir_ff"]) if "iir_ff" in c else None
        self.fxlms = FxlmsFeedforward(p["fxlms_ff"]) if "fxlms_ff" in c else None
        self.dob = DisturbanceObserver(p["disturbance_observer"]) if "disturbance_observer" in c else None
        self.u_servo_prev = np.zeros(1)  # the servo's command of the previous sample (the observer's input)


# rows of the signal array the fused loop fills
SIGNALS = ("pes_adc", "pes", "track", "base_accel", "force", "accel_a", "accel_b", "base_accel_meas",
           "u_servo", "u_cmd", "dac_v", "u_iir", "u_fxlms", "u_dob")
ROW = {name: i for i, name in enumerate(SIGNALS)}
DIVERGED = -1


@njit
def lockstep_block(plant, accel, servo, iir, fxlms, dob, excitation, base_target, pes_noise, accel_noise,
                   k0, u_servo_prev, out, snap_every, samples, snap_k, snap_w):
    """Samples ``k0 ...`` of the run, one per ``excitation`` value, in the order of the module
    docstring; fills ``out[ROW[signal], i]``.  Every core is stepped by its own compiled step
    (the one the graph's nodes call); a core that is ``None`` is not in the run.

    Returns ``(samples done, snapshots taken)``; ``samples done`` is ``DIVERGED - i`` when the
    FxLMS diverged at sample ``i`` of the block (the samples before it are valid).
    """
    # the states once, without reference counting (see borrow); the `is None` tests stay on the
    # arguments, so the compiler drops the code of the cores that are not in the run
    plant_s, accel_s, servo_s = borrow(plant), borrow(accel), borrow(servo)
    iir_s, fxlms_s, dob_s = iir, fxlms, borrow(dob)
    snaps = 0
    for i in range(excitation.size):
        k = k0 + i
        pes_adc, pes, track, base_accel, force = plant_output(plant_s, pes_noise[i])
        a_a, a_b, a_m = accel_step(accel_s, base_accel, accel_noise[i, 0], accel_noise[i, 1])
        u_servo = servo_step(servo_s, pes_adc)
        u = 0.0                      # summed in name order, as sum_commands does
        if dob is not None:
            u_dob = dob_step(dob_s, pes_adc, u_servo_prev[0])
            out[13, i] = u_dob
            u += u_dob
        if fxlms is not None:
            u_fx, ok = fxlms_ff_step(fxlms_s, k, a_m, pes_adc)
            if not ok:
                return DIVERGED - i, snaps
            out[12, i] = u_fx
            u += u_fx
            if (k + 1) % snap_every == 0 or k == samples - 1:
                snap_k[snaps] = k
                snap_w[snaps, :] = fxlms_s[0][0]
                snaps += 1
        if iir is not None:
            u_iir = tdf2_step(iir_s[0], iir_s[1], iir_s[2], a_m)
            out[11, i] = u_iir
            u += u_iir
        u += u_servo
        u_servo_prev[0] = u_servo
        e = excitation[i]
        v = plant_update(plant_s, u, e, 0.0) if base_target else plant_update(plant_s, u, 0.0, e)
        out[0, i], out[1, i], out[2, i], out[3, i], out[4, i] = pes_adc, pes, track, base_accel, force
        out[5, i], out[6, i], out[7, i] = a_a, a_b, a_m
        out[8, i], out[9, i], out[10, i] = u_servo, u, v
    return excitation.size, snaps


def simulate_block(cores: Cores, excitation: np.ndarray, target: str, out: dict[str, np.ndarray],
                   k0: int = 0, samples: int = 0, snapshots: list | None = None) -> int:
    """Run ``len(excitation)`` lockstep samples from sample ``k0``, filling the signal arrays of ``out``;
    returns how many were done (fewer when the FxLMS diverged: :class:`Diverged` is then raised
    after ``out`` holds the good ones, and the cores' counters say where).

    With an FxLMS core, ``(k, weights)`` pairs go to ``snapshots`` on its schedule (``samples``
    is the run's length, so the last sample is always one).
    """
    m = len(excitation)
    fx = cores.fxlms
    rows = np.zeros((len(SIGNALS), m))
    every = fx.snapshot_every if fx is not None else 1
    n_snap = m // every + 2 if fx is not None else 0
    snap_k = np.zeros(n_snap, dtype=np.int64)
    snap_w = np.zeros((n_snap, fx.weights.size if fx is not None else 0))
    done, snaps = lockstep_block(
        cores.plant.kernel, cores.accel.kernel, cores.servo.kernel,
        cores.iir.filter.kernel if cores.iir is not None else None,
        fx.kernel if fx is not None else None,
        cores.dob.kernel if cores.dob is not None else None,
        np.ascontiguousarray(excitation, dtype=float), target == "base", cores.plant.pes_noise(m),
        cores.accel.noise(m), k0, cores.u_servo_prev, rows, every, samples, snap_k, snap_w)
    diverged = done < 0
    if diverged:
        done = DIVERGED - done
    for name, arr in out.items():
        if name in ROW:
            arr[:done] = rows[ROW[name], :done]
    if snapshots is not None:
        snapshots.extend((int(snap_k[j]), snap_w[j].copy()) for j in range(snaps))
    cores.plant.k += done
    if fx is not None:
        fx.k = k0 + done
        if diverged:
            raise fx.diverged(k0 + done)
    return done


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
        self.fail_on_saturation = cfg.bench["dac_saturation"] == "fail"
        self.saturated, self.first_saturated_k = 0, None
        self.window = max(1, int(round(self.RAILED_WINDOW_S / self.ts)))
        self.recent = np.zeros(0, dtype=bool)      # the last window - 1 saturation flags
        self.railed, self.railed_k = 0.0, None      # the largest fraction railed in a window, and where
        self.failed_at: int | None = None           # the sample that failed the run

    def block(self, signals: dict[str, np.ndarray], k0: int) -> str:
        """'ok', or the failed status of the first bad sample of this block."""
        pes = signals["pes"]
        bad = ~np.isfinite(pes) | (np.abs(np.nan_to_num(pes, nan=np.inf)) > self.limit_m)
        if bad.any():
            i = int(np.argmax(bad))
            self.failed_at = k0 + i
            what = "not finite" if not np.isfinite(pes[i]) else f"|PES| = {abs(pes[i]) * 1e6:.1f} um > bench.pes_limit_m"
            return f"failed: diverged: {what} at t={(k0 + i) * self.ts:.6f} s"
        sat = self.dac.saturated(signals["u_cmd"])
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

    def __init__(self, bag: RunBagWriter, watch: RunWatch, ts_ns: int):
        import queue
        import threading
        self.bag, self.watch, self.ts_ns = bag, watch, ts_ns
        self.status = "ok"
        self.samples = 0             # samples written
        self.error: BaseException | None = None
        self._queue = queue.Queue(maxsize=2)      # bounds the blocks in memory
        self._thread = threading.Thread(target=self._run, name="direct-recorder", daemon=True)
        self._thread.start()

    def put(self, k0: int, signals: dict[str, np.ndarray], snapshots: list, status: str) -> None:
        """Block of samples ``k0 ...`` (as many as the arrays hold); ``status`` is the simulation's."""
        self._queue.put((k0, signals, snapshots, status))

    def _run(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                return
            if self.status != "ok" or self.error is not None:
                continue
            k0, signals, snapshots, status = item
            try:
                if status == "ok":
                    status = self.watch.block(signals, k0)
                m = len(next(iter(signals.values())))
                if self.watch.failed_at is not None:
                    # the run ends with the sample that failed it
                    m = self.watch.failed_at - k0 + 1
                    signals = {name: v[:m] for name, v in signals.items()}
                    snapshots = [(k, w) for k, w in snapshots if k < k0 + m]
                self.bag.write_samples((k0 + np.arange(m, dtype=np.int64)) * self.ts_ns, signals)
                if snapshots:
                    self.bag.write_weights_block(np.array([k for k, _ in snapshots], dtype=np.int64) * self.ts_ns,
                                                 np.array([w for _, w in snapshots]))
                self.samples += m
                self.status = status
            except BaseException as exc:      # handed to the simulating thread in close()
                self.error = exc

    def close(self) -> None:
        """Wait for every block put so far; re-raise what went wrong in the thread."""
        self._queue.put(None)
        self._thread.join()
        if self.error is not None:
            raise self.error


def run_direct(cfg: RunConfig, bag_path: Path, progress=None) -> RunResult:
    """Simulate one run and record it; returns how it went.

    ``progress(samples_done, samples_total, wall_s)`` is called after each block.
    """
    t0 = time.perf_counter()
    cores = Cores(cfg)
    target = cfg.params["shaker"]["profile.target"]
    topics = run_topics(target, cfg.controllers)
    signals = [s for t in topics for s in t.signals]
    n = cfg.samples
    ts_ns = int(round(cfg.ts * 1e9))
    config = {**cfg.to_json(), "topics": [t.name for t in topics], "mode": "direct", "samples": n}
    bag = RunBagWriter(bag_path, topics, config, weights=cores.fxlms is not None)
    status = "ok"
    watch = RunWatch(cfg)
    recorder = BlockRecorder(bag, watch, ts_ns)
    simulated = 0
    try:
        try:
            for k0 in range(0, n, DIRECT_BLOCK):
                if recorder.status != "ok" or recorder.error is not None:
                    break
                m = min(DIRECT_BLOCK, n - k0)
                out = {s: np.zeros(m) for s in signals + ["u_cmd", "dac_v", "force", "u_servo"]}
                exc = cores.shaker.block(m)
                out["table_accel" if target == "base" else "injection_v"] = exc
                snapshots = []
                sim_status = "ok"
                try:
                    m_done = simulate_block(cores, exc, target, out, k0, n, snapshots)
                except Diverged as err:
                    # the samples before the one that diverged are valid: keep them
                    m_done = cores.fxlms.k - k0
                    sim_status = f"failed: fxlms_ff: diverged: {err} (t={(k0 + m_done) * cfg.ts:.6f} s)"
                recorder.put(k0, {k: v[:m_done] for k, v in out.items()}, snapshots, sim_status)
                simulated += m_done
                if progress:
                    progress(simulated, n, time.perf_counter() - t0)
                if sim_status != "ok":
                    break
        finally:
            recorder.close()
        status = recorder.status
    except BaseException as exc:
        status = f"failed: {type(exc).__name__}: {exc}" if not isinstance(exc, KeyboardInterrupt) else "failed: interrupted"
        raise
    finally:
        done = recorder.samples
        bag.close({"status": status, "samples": done, "sim_time_s": done * cfg.ts, "mode": "direct",
                   "wall_s": round(time.perf_counter() - t0, 3), **watch.record()})
    return RunResult(cfg.run_id, bag_path, done, status, time.perf_counter() - t0)
