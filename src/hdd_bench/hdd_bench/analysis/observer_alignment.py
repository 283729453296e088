"""What the observer's alignment delay costs: the closed form ``1 - Q z^-d`` against the paper.

Below its bandwidth the observer leaves ``1 - Q z^-d`` of the feedback-only PES, whatever the
servo (with an exact inverse the outer loop sees the nominal plant, and the disturbance passes the
observer as ``(1 - Q z^-d) d``).  ``d`` is the alignment: the samples the causal inverse of
eq. (5.15) must be delayed by, ``rho + sigma`` for the design.  The exact linear result on this
bench's drive is the loop ratio ``S_dob / S_fb = (1 + L_fb) / (1 + L_dob)``; both are applied
here to the measured feedback-only PES of sines, random and shock.

Pure functions over numpy arrays and the observer's recorded parameters (``q_cutoff_hz``,
``sample_time_s``; ``delay_samples`` for the loop ratio).
"""
from __future__ import annotations

import numpy as np
from scipy import signal

from hdd_controllers.dob import q_filter

# The paper's own split (Ch. 5): rho = 3 samples of delay, sigma = 1 uncancellable zero.
PAPER_RHO, PAPER_SIGMA = 3, 1
SWEEP_D = (2, 3, 4, 5)


def leftover(obs: dict, f_hz, d: int) -> np.ndarray:
    """``1 - Q(z) z^-d`` at ``f_hz`` [Hz] (complex, [1]): what the observer leaves of the PES."""
    ts = obs["sample_time_s"]
    b, a = q_filter(obs["q_cutoff_hz"], ts)
    _, q = signal.freqz(b, a, worN=np.atleast_1d(np.asarray(f_hz, dtype=float)), fs=1.0 / ts)
    return 1.0 - q * np.exp(-2j * np.pi * np.atleast_1d(f_hz) * ts * d)


def sine_reduction_pct(obs: dict, f_hz: float, d: int) -> float:
    """``100 (1 - |1 - Q z^-d|)`` at one frequency [%]."""
    return float(100.0 * (1.0 - abs(leftover(obs, f_hz, d)[0])))


def filter_leftover(x: np.ndarray, obs: dict, d: int) -> np.ndarray:
    """``x`` through ``1 - Q z^-d`` in the time domain (zero initial state): e.g. a shock's PES."""
    b, a = q_filter(obs["q_cutoff_hz"], obs["sample_time_s"])
    delayed = np.concatenate([np.zeros(d), x[:x.size - d]]) if d > 0 else x
    return x - signal.lfilter(b, a, delayed)


def filter_response(x: np.ndarray, ts: float, response) -> np.ndarray:
    """``x`` [any unit] through a linear system given by its frequency response ``response(f_hz)``
    (complex), by FFT with zero padding to twice the length (the trace must have died out by its
    end, as a shock's has, or the wrap-around shows)."""
    n = 2 * x.size
    f = np.fft.rfftfreq(n, ts)
    return np.fft.irfft(np.fft.rfft(x, n) * response(f), n)[:x.size]


def spectral_ratio(x: np.ndarray, ts: float, response, seconds: float = 0.1) -> float:
    """RMS of ``x`` through ``response`` over the RMS of ``x``, from ``x``'s Welch spectrum
    (Hann windows of ``seconds``): ``sqrt(int P |H|^2 df / int P df)`` [1]."""
    f, p = signal.welch(x, fs=1.0 / ts, nperseg=min(x.size, int(round(seconds / ts))))
    return float(np.sqrt(np.sum(p * np.abs(response(f)) ** 2) / np.sum(p)))


def implied_alignment(obs: dict, paper_pct: dict[float, float], candidates=range(0, 9)) -> tuple[int, float]:
    """The ``d`` whose ``1 - |1 - Q z^-d|`` is nearest the paper's reductions ``{f_hz: %}``, and the
    largest difference at that ``d`` [points]."""
    worst = {d: max(abs(sine_reduction_pct(obs, f, d) - r) for f, r in paper_pct.items()) for d in candidates}
    d = min(worst, key=worst.get)
    return d, float(worst[d])
