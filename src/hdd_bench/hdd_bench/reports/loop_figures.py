"""The figure of a controller set's linear loop (``hdd-bench loop --controllers``): Bode of L with
|S| and |T|, Nyquist around -1, and the closed loop's poles in the z-plane."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from .plots import save_figure


def loop_figure(loops: dict[str, object], path: Path, title: str, points: int = 3000) -> Path:
    """One PNG for one or more :class:`hdd_bench.analysis.LinearLoop` (label -> loop): |L|, |S|
    and |T| [dB], the phase of L [deg], the Nyquist curve of L near -1, and the closed-loop poles."""
    fig, ax = plt.subplots(2, 2, figsize=(12, 9))
    (mag, nyq), (phase, poles) = ax
    first = next(iter(loops.values()))
    f = np.geomspace(1.0, 0.999 * 0.5 / first.ts, points)
    for i, (label, loop) in enumerate(loops.items()):
        color = f"C{i}"
        L = loop.loop_gain(f)
        mag.semilogx(f, 20 * np.log10(np.abs(L)), color=color, label=f"|L| {label}")
        mag.semilogx(f, 20 * np.log10(np.abs(1.0 / (1.0 + L))), color=color, ls="--", label=f"|S| {label}")
        mag.semilogx(f, 20 * np.log10(np.abs(L / (1.0 + L))), color=color, ls=":", label=f"|T| {label}")
        phase.semilogx(f, np.degrees(np.unwrap(np.angle(L))), color=color, label=label)
        nyq.plot(L.real, L.imag, color=color, label=label)
        nyq.plot(L.real, -L.imag, color=color, alpha=0.3)
        p = loop.poles
        # the first loop's poles as rings, so those a later one shares stay in sight
        poles.plot(p.real, p.imag, "o" if i == 0 else "x", mfc="none", ms=8 if i == 0 else 6, color=color,
                   label=f"{label}: max |z| {np.max(np.abs(p)):.6f}")
    mag.axhline(0.0, color="k", lw=0.5)
    mag.set_ylim(-60, 60)
    mag.set_ylabel("dB")
    mag.set_title("loop gain L at the plant input, S = 1/(1+L), T = L/(1+L)")
    mag.legend(fontsize=7, ncol=2)
    phase.set_xlabel("frequency [Hz]")
    phase.set_ylabel("phase of L [deg]")
    phase.axhline(-180.0, color="k", lw=0.5)
    circle = np.exp(1j * np.linspace(0, 2 * np.pi, 400))
    nyq.plot(-1 + circle.real, circle.imag, color="0.7", lw=0.5)
    nyq.plot([-1], [0], "r+", ms=12)
    nyq.set_xlim(-3, 1.5)
    nyq.set_ylim(-2.25, 2.25)
    nyq.set_aspect("equal")
    nyq.set_title("Nyquist of L (near -1; the circle: |1 + L| = 1)")
    nyq.legend(fontsize=7)
    poles.plot(circle.real, circle.imag, color="0.5", lw=0.8)
    poles.set_aspect("equal")
    poles.set_title("closed-loop poles (z-plane)")
    poles.legend(fontsize=7, loc="lower left")
    for a in (mag, phase):
        a.grid(True, which="both", alpha=0.3)
    nyq.grid(True, alpha=0.3)
    poles.grid(True, alpha=0.3)
    fig.suptitle(title)
    return save_figure(fig, path, rect=(0, 0, 1, 0.96))
