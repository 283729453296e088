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

Its samples depend on its parameters alone (the seed is one of them), so a shaker and its
copies (``copy.copy`` then ``reset()``: how a run gets its blocks) share what the first of them
made: a copy hands out the same chunks again (a copy of each: a taker may write in it; a read-only
array would also be a second signature of each compiled loop), as long as it asks for them in the same
sizes, and makes its own from where they end (``REPLAY_SAMPLES`` are kept).  A population's runs
share their shaker's parameters; its random profile took a fifteenth of a 1 s run.
"""
from __future__ import annotations

import numpy as np
from scipy import signal

from hdd_common.sos import sosfilt

from .profiles import check_level, make_profile

CHUNK = 2000   # samples made at a time
# samples a shaker keeps for its copies to hand out again (Shaker._make): 512 kB, 3.3 s at 20 kHz
REPLAY_SAMPLES = 65_536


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
        # the chunks made from the start (_make), shared with this shaker's copies
        self._replay: list[np.ndarray] = []
        self.reset()
        self.profile          # made now: a bad profile is refused when the shaker is built

    def reset(self) -> None:
        self._profile = None        # made when a chunk is (a copy that replays needs none)
        self.zi = None if self.sos is None else np.zeros((self.sos.shape[0], 2))
        self._made = np.zeros(0)    # made, not yet handed out
        self._chunks = 0            # chunks handed to block() since the reset
        self._state_at = 0          # chunks the profile and the washout's state have run over
        self._on_replay = True      # each chunk so far was the replay's

    @property
    def profile(self):
        if self._profile is None:
            self._profile = make_profile(self.p, self.p["seed"])
        return self._profile

    def natural_duration_s(self) -> float | None:
        return self.profile.natural_duration_s()

    def block(self, n: int) -> np.ndarray:
        if n > self._made.size:
            made = self._make(max(CHUNK, n - self._made.size))
            self._made = np.concatenate([self._made, made]) if self._made.size else made
        out, self._made = self._made[:n], self._made[n:]
        return out

    def _make(self, n: int) -> np.ndarray:
        """The next chunk of ``n`` samples: the replay's, where this shaker has asked for the same
        sizes from its reset, else made (after the replayed chunks, which it then makes too)."""
        i, replay = self._chunks, self._replay
        self._chunks += 1
        if self._on_replay and i < len(replay) and replay[i].size == n:
            return replay[i].copy()
        if self._on_replay:
            while self._state_at < i:         # the state where the replayed chunks leave it
                self._generate(replay[self._state_at].size)
        y = self._generate(n)
        if self._on_replay and i == len(replay) and sum(c.size for c in replay) + n <= REPLAY_SAMPLES:
            replay.append(y.copy())           # each taker gets its own: it may write in it
        else:
            self._on_replay = False
        return y

    def _generate(self, n: int) -> np.ndarray:
        """The profile's next ``n`` samples through the washout."""
        self._state_at += 1
        x = self.profile.block(n)
        if self.sos is None:
            return x
        y, self.zi = sosfilt(self.sos, x, self.zi)
        return y
