"""Shaker test signals: pure functions of the sample index, or seeded streams.

Levels are in G of tangential acceleration at ``g_radius_m`` from the
actuator axis (1 G = 9.80665 / 0.070 rad/s^2 by default),
0-to-peak for sines.  Every generator here returns table *angular*
acceleration in rad/s^2 (or volts for the plant-input target, metres of track
motion for the runout profile) and produces the same samples whatever block
sizes it is asked for.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import signal

from hdd_common.sos import sosfilt

G0 = 9.80665  # m/s^2 per G
NOISE_BLOCK = 4096

KINDS = ("sine", "multisine", "stepped", "sweep", "random_uniform", "random_band", "shock", "quiet_then_sine",
         "runout")
# the kinds that move the track rather than the table or the plant input, and the one target they take
TRACK_KINDS = ("runout",)


def g_to_rad_s2(level_g: float, radius_m: float) -> float:
    """Tangential acceleration in G at ``radius_m`` to angular acceleration [rad/s^2]."""
    return level_g * G0 / radius_m


@dataclass(frozen=True)
class Segment:
    """One dwell of a stepped sine: samples ``[start, stop)`` at ``freq_hz``."""

    start: int
    stop: int
    freq_hz: float


def stepped_schedule(f_start_hz: float, f_stop_hz: float, points: int, dwell_s: float,
                     min_cycles: int, ts: float) -> list[Segment]:
    """Log-spaced dwells; each lasts at least ``dwell_s`` and ``min_cycles`` whole cycles."""
    out = []
    k = 0
    for f in np.geomspace(f_start_hz, f_stop_hz, points):
        cycles = max(min_cycles, math.ceil(dwell_s * f))
        n = int(round(cycles / f / ts))
        out.append(Segment(k, k + n, float(f)))
        k += n
    return out


class Profile:
    """Base class: ``block(n)`` returns the next ``n`` samples."""

    def __init__(self, p: dict, ts: float, seed: int):
        self.p = p
        self.ts = ts
        self.seed = seed
        self.scale = g_to_rad_s2(1.0, p["g_radius_m"]) if p["profile.target"] == "base" else 1.0
        self.k = 0

    def level(self, key_g: str, key_v: str = "profile.amplitude_v") -> float:
        """The 0-to-peak level in output units: G scaled to rad/s^2, or volts."""
        return self.p[key_g] * self.scale if self.p["profile.target"] == "base" else self.p[key_v]

    def natural_duration_s(self) -> float | None:
        """Duration the profile defines itself (stepped sines), else None."""
        return None

    def block(self, n: int) -> np.ndarray:
        t = (self.k + np.arange(n)) * self.ts
        out = self._block(self.k, n, t)
        self.k += n
        return out

    def _block(self, k0: int, n: int, t: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def drive_frequency_hz(self) -> float | None:
        """The single drive frequency of a sine profile, else None."""
        return None


class Sine(Profile):
    def drive_frequency_hz(self):
        return self.p["profile.freq_hz"]

    def _block(self, k0, n, t):
        return self.level("profile.amplitude_g") * np.sin(2 * np.pi * self.p["profile.freq_hz"] * t)


class QuietThenSine(Sine):
    def _block(self, k0, n, t):
        on = t >= self.p["profile.quiet_s"]
        tau = t - self.p["profile.quiet_s"]
        return np.where(on, self.level("profile.amplitude_g") * np.sin(2 * np.pi * self.p["profile.freq_hz"] * tau), 0.0)


class MultiSine(Profile):
    def __init__(self, p, ts, seed):
        super().__init__(p, ts, seed)
        f = np.asarray(p["profile.freqs_hz"])
        a = np.asarray(p["profile.amplitudes_g"])
        if a.size != f.size:
            raise ValueError("shaker: profile.amplitudes_g = ... needs one level per entry of profile.freqs_hz")
        self.f = f
        self.a = a * self.scale if p["profile.target"] == "base" else a
        # random phases keep the crest factor down; seeded, so reproducible
        self.phase = np.random.default_rng(seed).uniform(0, 2 * np.pi, f.size)

    def _block(self, k0, n, t):
        return (self.a[None, :] * np.sin(2 * np.pi * self.f[None, :] * t[:, None] + self.phase[None, :])).sum(axis=1)


class Stepped(Profile):
    def __init__(self, p, ts, seed):
        super().__init__(p, ts, seed)
        self.schedule = stepped_schedule(p["profile.f_start_hz"], p["profile.f_stop_hz"], p["profile.points"],
                                         p["profile.dwell_s"], p["profile.min_cycles"], ts)

    def natural_duration_s(self):
        return self.schedule[-1].stop * self.ts

    def _block(self, k0, n, t):
        k = k0 + np.arange(n)
        out = np.zeros(n)
        amp = self.level("profile.amplitude_g")
        for seg in self.schedule:
            m = (k >= seg.start) & (k < seg.stop)
            if m.any():
                out[m] = amp * np.sin(2 * np.pi * seg.freq_hz * (k[m] - seg.start) * self.ts)
        return out


class Sweep(Profile):
    """Logarithmic chirp from f_start to f_stop over ``profile.sweep_s``, then repeats."""

    def _block(self, k0, n, t):
        f0, f1, T = self.p["profile.f_start_hz"], self.p["profile.f_stop_hz"], self.p["profile.sweep_s"]
        tau = np.mod(t, T)
        beta = np.log(f1 / f0) / T
        phase = 2 * np.pi * f0 * (np.exp(beta * tau) - 1.0) / beta
        return self.level("profile.amplitude_g") * np.sin(phase)

    def instantaneous_frequency_hz(self, t: np.ndarray) -> np.ndarray:
        f0, f1, T = self.p["profile.f_start_hz"], self.p["profile.f_stop_hz"], self.p["profile.sweep_s"]
        return f0 * np.exp(np.log(f1 / f0) / T * np.mod(t, T))


class RandomUniform(Profile):
    """Uniform values, like ANSI C ``rand()`` scaled to [min, max], each held ``hold_s``.

    RMS of a uniform variable on [-a, a] is a / sqrt(3), so a = sqrt(3) rms.
    """

    def __init__(self, p, ts, seed):
        super().__init__(p, ts, seed)
        self.hold = int(round(p["profile.hold_s"] / ts))
        if self.hold < 1 or abs(self.hold * ts - p["profile.hold_s"]) > 1e-9:
            raise ValueError(f"shaker: profile.hold_s = {p['profile.hold_s']} s must be a whole multiple of Ts = {ts} s "
                             f"(e.g. {max(1, round(p['profile.hold_s'] / ts)) * ts:g})")
        self.rng = np.random.default_rng(seed)
        self.values = np.zeros(0)
        self.a = math.sqrt(3.0) * self.level("profile.rms_g", "profile.rms_v")

    def _block(self, k0, n, t):
        j = (k0 + np.arange(n)) // self.hold
        need = int(j[-1]) + 1 if n else 0
        while self.values.size < need:
            self.values = np.concatenate([self.values, self.rng.uniform(-self.a, self.a, NOISE_BLOCK)])
        return self.values[j]


class RandomBand(Profile):
    """Gaussian noise through a 4th-order Butterworth band-pass, scaled to ``rms_g``.

    The scale uses the filter's exact noise gain (sum of squared impulse
    response), so the long-run RMS equals the requested level.
    """

    def __init__(self, p, ts, seed):
        super().__init__(p, ts, seed)
        lo, hi = p["profile.band_hz"]
        nyq = 0.5 / ts
        if not 0 < lo < hi < nyq:
            raise ValueError(f"shaker: profile.band_hz = {p['profile.band_hz']}: need 0 < low < high < Nyquist {nyq:g} Hz")
        self.sos = signal.butter(4, [lo, hi], btype="bandpass", fs=1.0 / ts, output="sos")
        impulse = signal.sosfilt(self.sos, np.r_[1.0, np.zeros(int(20.0 / (lo * ts)))])
        self.gain = self.level("profile.rms_g", "profile.rms_v") / math.sqrt(float(np.sum(impulse ** 2)))
        self.zi = np.zeros((self.sos.shape[0], 2))
        self.rng = np.random.default_rng(seed)
        self.pool = np.zeros(0)

    def _block(self, k0, n, t):
        while self.pool.size < n:
            self.pool = np.concatenate([self.pool, self.rng.standard_normal(NOISE_BLOCK)])
        w, self.pool = self.pool[:n], self.pool[n:]
        y, self.zi = sosfilt(self.sos, w, self.zi)     # scipy's floats, compiled
        return self.gain * y


class Shock(Profile):
    """Half-sine pulse of ``pulse_s`` and ``peak_g`` starting at ``start_s``."""

    def _block(self, k0, n, t):
        tau = t - self.p["profile.start_s"]
        T = self.p["profile.pulse_s"]
        on = (tau >= 0) & (tau < T)
        return np.where(on, self.level("profile.peak_g") * np.sin(np.pi * np.clip(tau, 0, T) / T), 0.0)


class Runout(Profile):
    """Repeatable runout of the track: ``sum_n a_n sin(2 pi n f_spin t + phi_n)`` [m], n = 1..N.

    The track's motion under the head that repeats every revolution (the disk's eccentricity on
    its spindle, its distortion by the clamp): harmonics of the spindle frequency, amplitudes
    ``profile.runout_amplitudes_m`` (0-to-peak), phases ``profile.runout_phases_deg``.  No
    washout: it is no table motion.
    """

    def __init__(self, p, ts, seed):
        super().__init__(p, ts, seed)
        a = np.asarray(p["profile.runout_amplitudes_m"], dtype=float)
        phi = np.asarray(p["profile.runout_phases_deg"], dtype=float)
        check_runout_lists(p)
        self.a = a
        self.w = 2 * np.pi * p["profile.spindle_hz"] * np.arange(1, a.size + 1)    # rad/s of each harmonic
        self.phase = np.radians(phi)

    def drive_frequency_hz(self):
        return self.p["profile.spindle_hz"]

    def _block(self, k0, n, t):
        out = np.zeros(n)
        for a, w, phi in zip(self.a, self.w, self.phase):   # harmonic by harmonic: the same sum in any block
            out += a * np.sin(w * t + phi)
        return out


def check_runout_lists(p: dict) -> None:
    """One phase per runout harmonic, and at least one harmonic."""
    a, phi = p["profile.runout_amplitudes_m"], p["profile.runout_phases_deg"]
    if not len(a):
        raise ValueError("shaker: profile.runout_amplitudes_m = []: give at least one harmonic's amplitude [m] "
                         "(e.g. [2e-6]; [0.0] for no runout)")
    if len(phi) != len(a):
        raise ValueError(f"shaker: profile.runout_phases_deg = {list(phi)} needs one phase per entry of "
                         f"profile.runout_amplitudes_m ({len(a)}); e.g. profile.runout_phases_deg: "
                         f"{[0.0] * len(a)}")


_CLASSES = {"sine": Sine, "multisine": MultiSine, "stepped": Stepped, "sweep": Sweep,
            "random_uniform": RandomUniform, "random_band": RandomBand, "shock": Shock,
            "quiet_then_sine": QuietThenSine, "runout": Runout}


# The drive's specification (the dissertation): vibration 5-500 Hz and half-sine shock, operating.
OPERATING_VIBRATION_G = 0.25
OPERATING_SHOCK_G = 2.0


def check_target(p: dict) -> None:
    """A runout moves the track and nothing else does: ``profile.kind`` runout takes
    ``profile.target`` track, and track takes runout only."""
    kind, target = p["profile.kind"], p["profile.target"]
    if kind in TRACK_KINDS and target != "track":
        raise ValueError(f"shaker: profile.kind = {kind} is track motion, but profile.target = {target}; set "
                         "shaker.profile.target: track (the named profile runout does)")
    if target == "track" and kind not in TRACK_KINDS:
        raise ValueError(f"shaker: profile.target = track takes the track's runout only, not profile.kind = {kind}; "
                         f"set shaker.profile.kind: runout, or shaker.profile.target: base for a table motion")


def check_frequencies(p: dict) -> None:
    """The profile's frequencies must lie below Nyquist, and a stepped or swept range must rise."""
    nyq = 0.5 / p["sample_time_s"]
    kind = p["profile.kind"]
    if kind == "runout":
        check_runout_lists(p)
        harmonics = len(p["profile.runout_amplitudes_m"])
        top = harmonics * p["profile.spindle_hz"]
        if top >= nyq:
            raise ValueError(f"shaker: profile.spindle_hz = {p['profile.spindle_hz']:g} Hz puts harmonic {harmonics} of "
                             f"profile.runout_amplitudes_m at {top:g} Hz, not below Nyquist ({nyq:g} Hz at Ts = "
                             f"{p['sample_time_s']:g} s); lower profile.spindle_hz below {nyq / harmonics:g} Hz or "
                             "give fewer harmonics")
    keys = {"sine": ["profile.freq_hz"], "quiet_then_sine": ["profile.freq_hz"], "multisine": ["profile.freqs_hz"],
            "stepped": ["profile.f_start_hz", "profile.f_stop_hz"],
            "sweep": ["profile.f_start_hz", "profile.f_stop_hz"]}.get(kind, [])
    for key in keys:
        top = float(np.max(p[key]))
        if top >= nyq:
            raise ValueError(f"shaker: {key} = {p[key]} Hz is not below Nyquist ({nyq:g} Hz at Ts = "
                             f"{p['sample_time_s']:g} s); allowed: > 0 and < {nyq:g}")
    if kind in ("stepped", "sweep") and not p["profile.f_start_hz"] < p["profile.f_stop_hz"]:
        raise ValueError(f"shaker: profile.f_start_hz = {p['profile.f_start_hz']} Hz must be below "
                         f"profile.f_stop_hz = {p['profile.f_stop_hz']} Hz")


def check_level(p: dict) -> None:
    """Refuse a base excitation beyond the drive's operating spec and beyond the level the
    configuration accepts (``profile.accept_level_g``, ``profile.accept_shock_g``); a kind that does
    not fit its target, or a frequency at or above Nyquist, is refused too."""
    check_target(p)
    check_frequencies(p)
    if p["profile.target"] != "base":
        return
    kind = p["profile.kind"]
    if kind == "shock":
        if p["profile.peak_g"] > max(OPERATING_SHOCK_G, p["profile.accept_shock_g"]):
            raise ValueError(f"shaker: profile.peak_g = {p['profile.peak_g']:g} G is beyond the drive's operating "
                             f"shock spec ({OPERATING_SHOCK_G:g} G; non-operating 20 G) and beyond "
                             f"profile.accept_shock_g = {p['profile.accept_shock_g']:g} G; set "
                             f"shaker.profile.accept_shock_g: {p['profile.peak_g']:g} to run it on purpose")
        return
    if kind in ("random_uniform", "random_band"):
        key, level = "profile.rms_g", np.sqrt(2) * p["profile.rms_g"]
    elif kind == "multisine":
        key, level = "profile.amplitudes_g", float(np.sum(p["profile.amplitudes_g"]))
    else:
        key, level = "profile.amplitude_g", p["profile.amplitude_g"]
    if level > max(OPERATING_VIBRATION_G, p["profile.accept_level_g"]) * (1 + 1e-9):
        raise ValueError(f"shaker: {key} = {p[key]} G gives a level of {level:.3g} G, beyond the drive's operating "
                         f"vibration spec ({OPERATING_VIBRATION_G:g} G, 5-500 Hz) and beyond "
                         f"profile.accept_level_g = {p['profile.accept_level_g']:g} G (the paper's test level); set "
                         f"shaker.profile.accept_level_g: {level:.3g} to run it on purpose")


def make_profile(p: dict, seed: int) -> Profile:
    """The profile object a validated ``shaker`` parameter dict describes."""
    return _CLASSES[p["profile.kind"]](p, p["sample_time_s"], seed)
