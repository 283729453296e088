"""The rotary shake table: a profile, then the table's stroke-limiting washout.

A real table cannot hold a net velocity, so the commanded angular
acceleration passes a 2nd-order Butterworth high-pass (``washout_hz``, 1 Hz by
default): two zeros at DC keep the table's velocity and angle bounded under
any profile (a sine started at zero phase has a mean velocity, a held random
signal a random-walk velocity).  At 10 Hz it changes the level by 0.005 %.
The plant-input target (injected volts) and the track target (the runout, metres of
track motion, which is no motion of the table) are not washed out.

This block has no feedback through it, so it runs block-wise: samples are made
``CHUNK`` at a time and handed out as asked (the graph's shaker node asks for a few
per clock tick; filtering a chunk costs what filtering one sample does).
"""
from __future__ import annotations

import numpy as np
from scipy import signal

from hdd_common.sos import sosfilt

from .profiles import check_level, make_profile

CHUNK = 2000   # samples made at a time


class Shaker:
    """``block(n)`` -> next ``n`` samples of table acceleration [rad/s^2], injection [V] or track
    runout [m], as ``profile.target`` says."""

    def __init__(self, params: dict):
        check_level(params)
        self.p = params
        self.ts = params["sample_time_s"]
        self.target = params["profile.target"]
        self.sos = None
        if self.target == "base" and params["washout_hz"] > 0:
            self.sos = signal.butter(2, params["washout_hz"], btype="highpass", fs=1.0 / self.ts, output="sos")
        self.reset()

    def reset(self) -> None:
        self.profile = make_profile(self.p, self.p["seed"])
        self.zi = None if self.sos is None else np.zeros((self.sos.shape[0], 2))
        self._made = np.zeros(0)    # made, not yet handed out

    def natural_duration_s(self) -> float | None:
        return self.profile.natural_duration_s()

    def block(self, n: int) -> np.ndarray:
        if n > self._made.size:
            made = self._make(max(CHUNK, n - self._made.size))
            self._made = np.concatenate([self._made, made]) if self._made.size else made
        out, self._made = self._made[:n], self._made[n:]
        return out

    def _make(self, n: int) -> np.ndarray:
        x = self.profile.block(n)
        if self.sos is None:
            return x
        y, self.zi = sosfilt(self.sos, x, self.zi)
        return y
