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

from hdd_controllers.dob import DisturbanceObserver
from hdd_controllers.feedforward import IirFeedforward
from hdd_controllers.fxlms import Diverged, FxlmsFeedforward, snapshot_due
from hdd_controllers.lead_lag import LeadLagServo
from hdd_plant.accelerometer import AccelerometerPair
from hdd_plant.drive import DrivePlant, sum_commands
from hdd_shaker.shaker import Shaker

from .bag import RunBagWriter
from .config import RunConfig
from hdd_plant.topics import run_topics

BLOCK = 2000   # samples per bag write / progress report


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
        self.u_servo_prev = 0.0  # the servo's command of the previous sample (the observer's input)


def simulate_block(cores: Cores, excitation: np.ndarray, target: str, out: dict[str, np.ndarray],
                   k0: int = 0, samples: int = 0, snapshots: list | None = None) -> None:
    """Run ``len(excitation)`` lockstep samples from sample ``k0``, filling the signal arrays of ``out``.

    With an FxLMS core, ``(k, weights)`` pairs go to ``snapshots`` on its schedule (``samples``
    is the run's length, so the last sample is always one).
    """
    plant, accel, servo, iir = cores.plant, cores.accel, cores.servo, cores.iir
    fxlms, dob = cores.fxlms, cores.dob
    base = target == "base"
    cols = {k: v for k, v in out.items()}
    pes_adc, pes, track = cols["pes_adc"], cols["pes"], cols["track"]
    base_accel, force = cols["base_accel"], cols["force"]
    acc_a, acc_b, acc_m = cols["accel_a"], cols["accel_b"], cols["base_accel_meas"]
    u_servo, u_cmd, dac_v = cols["u_servo"], cols["u_cmd"], cols["dac_v"]
    u_iir, u_fxlms, u_dob = cols.get("u_iir"), cols.get("u_fxlms"), cols.get("u_dob")
    u_servo_prev = cores.u_servo_prev
    for i, e in enumerate(excitation.tolist()):
        y = plant.output()
        a_a, a_b, a_m = accel.step(y.base_accel)
        commands = {"servo": servo.step(y.pes_adc_m)}
        if iir is not None:
            commands["iir_ff"] = u_iir[i] = iir.step(a_m)
        if fxlms is not None:
            commands["fxlms_ff"] = u_fxlms[i] = fxlms.step(a_m, y.pes_adc_m)
            if snapshots is not None and snapshot_due(k0 + i, samples, fxlms.snapshot_every):
                snapshots.append((k0 + i, fxlms.weights.copy()))
        if dob is not None:
            commands["disturbance_observer"] = u_dob[i] = dob.step(y.pes_adc_m, u_servo_prev)
        u_servo_prev = cores.u_servo_prev = commands["servo"]
        u = sum_commands(commands)
        v = plant.update(u, e, 0.0) if base else plant.update(u, 0.0, e)
        pes_adc[i], pes[i], track[i], base_accel[i], force[i] = y.pes_adc_m, y.pes_true_m, y.track_m, y.base_accel, y.force_n
        acc_a[i], acc_b[i], acc_m[i] = a_a, a_b, a_m
        u_servo[i], u_cmd[i], dac_v[i] = commands["servo"], u, v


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

    def block(self, signals: dict[str, np.ndarray], k0: int) -> str:
        """'ok', or the failed status of the first bad sample of this block."""
        pes = signals["pes"]
        bad = ~np.isfinite(pes) | (np.abs(np.nan_to_num(pes, nan=np.inf)) > self.limit_m)
        if bad.any():
            i = int(np.argmax(bad))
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
    done = 0
    watch = RunWatch(cfg)
    try:
        for k0 in range(0, n, BLOCK):
            m = min(BLOCK, n - k0)
            out = {s: np.zeros(m) for s in signals + ["u_cmd", "dac_v", "force", "u_servo"]}
            exc = cores.shaker.block(m)
            out["table_accel" if target == "base" else "injection_v"] = exc
            snapshots = []
            try:
                simulate_block(cores, exc, target, out, k0, n, snapshots)
                m_done = m
            except Diverged as err:
                # the samples before the one that diverged are valid: keep them
                m_done = cores.fxlms.k - k0
                status = f"failed: fxlms_ff: diverged: {err} (t={(k0 + m_done) * cfg.ts:.6f} s)"
            if status == "ok":
                status = watch.block({k: v[:m_done] for k, v in out.items()}, k0)
            bag.write_samples((k0 + np.arange(m_done, dtype=np.int64)) * ts_ns, {k: v[:m_done] for k, v in out.items()})
            for k, w in snapshots:
                bag.write_weights(k * ts_ns, w)
            done += m_done
            if progress:
                progress(done, n, time.perf_counter() - t0)
            if status != "ok":
                break
    except BaseException as exc:
        status = f"failed: {type(exc).__name__}: {exc}" if not isinstance(exc, KeyboardInterrupt) else "failed: interrupted"
        raise
    finally:
        bag.close({"status": status, "samples": done, "sim_time_s": done * cfg.ts, "mode": "direct",
                   "wall_s": round(time.perf_counter() - t0, 3), **watch.record()})
    return RunResult(cfg.run_id, bag_path, done, status, time.perf_counter() - t0)
