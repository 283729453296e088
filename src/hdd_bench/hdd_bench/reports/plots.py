"""PNG figures in the style of the dissertation's: log-frequency Bode plots,
PES time traces in micrometres, PSDs."""
from __future__ import annotations

from pathlib import Path

import matplotlib
import matplotlib.lines
import matplotlib.ticker

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from hdd_bench.analysis import UM, psd


def save_figure(fig, path: Path, rect: tuple[float, float, float, float] | None = None) -> Path:
    """Write ``fig`` as a PNG (folders made as needed) and close it; ``rect`` is the part of the
    figure (left, bottom, right, top, as fractions) the axes are laid out in, the rest left to a
    figure legend or title."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout(rect=rect)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _continuous_phase_deg(L: np.ndarray, f: np.ndarray, at_hz: float) -> np.ndarray:
    """The phase of ``L`` unwrapped over the whole band, shifted by whole turns so that it lies in
    (-360, 0] deg at ``at_hz`` (the quoted crossover), as the paper's plots show it."""
    ph = np.degrees(np.unwrap(np.angle(L)))
    return ph - 360.0 * np.ceil(np.interp(at_hz, f, ph) / 360.0)


def bode_open_loop(loops: dict[str, tuple[object, dict]], path: Path, f_lo=10.0, f_hi=None,
                   title: str = "Open loop L = -C P (paper, Fig. 2.12: 635 Hz, GM 5 dB, PM 25 deg)") -> Path:
    """Open-loop magnitude and continuous phase (as Fig. 2.12), one curve per loop, every gain
    crossing (circles) and phase crossing (squares) marked.

    ``loops`` maps a label to ``(OpenLoop, margins dict)`` (:meth:`hdd_bench.analysis.loop.Margins.to_dict`).
    """
    fig, (ax_m, ax_p) = plt.subplots(2, 1, figsize=(7.5, 6.5), sharex=True)
    lo, hi = -180.0, -180.0
    for label, (ol, rep) in loops.items():
        f_top = f_hi or 0.999 * 0.5 / ol.plant.ts
        f = np.geomspace(f_lo, f_top, 4000)
        L = ol.response(f)
        ph = _continuous_phase_deg(L, f, rep["crossover_hz"])
        lo, hi = min(lo, ph.min()), max(hi, ph.max())
        line, = ax_m.semilogx(f, 20 * np.log10(np.abs(L)),
                              label=f"{label}: PM {rep['phase_margin_deg']:.1f} deg at {rep['crossover_hz']:.0f} Hz, "
                                    f"GM {rep['gain_margin_db']:.1f} dB at {rep['phase_crossover_hz']:.0f} Hz")
        color = line.get_color()
        ax_p.semilogx(f, ph, color=color)
        gc = [c["freq_hz"] for c in rep["gain_crossings"] if f_lo <= c["freq_hz"] <= f_top]
        pc = [c["freq_hz"] for c in rep["phase_crossings"] if f_lo <= c["freq_hz"] <= f_top]
        ax_m.plot(gc, np.zeros(len(gc)), "o", color=color, mfc="none")
        ax_p.plot(gc, np.interp(gc, f, ph), "o", color=color, mfc="none")
        ax_m.plot(pc, 20 * np.log10(np.abs(ol.response(np.array(pc)))) if pc else [], "s", color=color, mfc="none")
        ax_p.plot(pc, np.interp(pc, f, ph), "s", color=color, mfc="none")
    ax_m.axhline(0.0, color="k", lw=0.7)
    for k in range(int(np.floor((lo + 180.0) / 360.0)), int(np.ceil((hi + 180.0) / 360.0)) + 1):
        ax_p.axhline(-180.0 + 360.0 * k, color="k", lw=0.7)      # every -180 deg (mod 360) the loop may cross
    ax_m.set_ylabel("magnitude [dB]")
    ax_p.set_ylabel("phase [deg], unwrapped")
    ax_p.set_xlabel("frequency [Hz]")
    ax_m.set_title(title, fontsize=10)
    ax_m.set_ylim(-60, 60)
    ax_p.set_ylim(90.0 * np.floor(lo / 90.0) - 20.0, 90.0 * np.ceil(hi / 90.0) + 20.0)
    for ax in (ax_m, ax_p):
        ax.grid(True, which="both", alpha=0.3)
    ax_m.legend(fontsize=7, loc="upper right")
    return save_figure(fig, path)


def nyquist_open_loop(loops: dict[str, tuple[object, dict]], path: Path, title: str, f_lo: float = 1.0,
                      radius: float = 2.5) -> Path:
    """Nyquist curves of open loops near -1, with the circle of each loop's stability margin
    (min |1 + L|): the place a loop with several crossings is read.  ``loops`` as for
    :func:`bode_open_loop`; positive frequencies solid, their mirror dashed."""
    fig, ax = plt.subplots(figsize=(6.5, 6.0))
    t = np.linspace(0, 2 * np.pi, 200)
    for label, (ol, rep) in loops.items():
        f = np.geomspace(f_lo, 0.999 * 0.5 / ol.plant.ts, 6000)
        L = ol.response(f)
        line, = ax.plot(L.real, L.imag, lw=1.0,
                        label=f"{label}: min |1+L| {rep['stability_margin']:.2f} at {rep['stability_margin_hz']:.0f} Hz")
        ax.plot(L.real, -L.imag, lw=0.6, ls="--", color=line.get_color())
        sm = rep["stability_margin"]
        ax.plot(-1 + sm * np.cos(t), sm * np.sin(t), lw=0.7, ls=":", color=line.get_color())
    ax.plot([-1], [0], "k+", ms=12)
    ax.set_xlim(-1 - radius, -1 + radius)
    ax.set_ylim(-radius, radius)
    ax.set_aspect("equal")
    ax.set_xlabel("Re L")
    ax.set_ylabel("Im L")
    ax.set_title(title, fontsize=10)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="upper left")
    return save_figure(fig, path)


def pes_traces(traces: dict[str, tuple[np.ndarray, float]], title: str, path: Path,
               last_s: float | None = 0.1) -> Path:
    """PES [um] against time [s]; ``traces`` maps label -> (pes [m], Ts)."""
    fig, ax = plt.subplots(figsize=(7.5, 3.6))
    for label, (pes, ts) in traces.items():
        t = np.arange(pes.size) * ts
        sel = slice(None) if last_s is None else t >= t[-1] - last_s
        ax.plot(t[sel], pes[sel] * UM, lw=0.8, label=label)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("PES [um]")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return save_figure(fig, path)


def convergence(runs: dict[str, tuple[np.ndarray, float, np.ndarray, np.ndarray]], title: str, path: Path,
                window_s: float = 0.05) -> Path:
    """Adaptation over a run: PES RMS per window [um] and the weights [V/(rad/s^2)] against time.

    ``runs`` maps label -> (pes [m], Ts, weight stamps [s], weights [snapshot x tap]).
    """
    fig, (ax_p, ax_w) = plt.subplots(2, 1, figsize=(7.5, 6.0), sharex=True)
    for label, (pes, ts, t_w, w) in runs.items():
        n = max(1, int(round(window_s / ts)))
        m = pes.size // n
        rms = np.sqrt(np.mean(pes[: m * n].reshape(m, n) ** 2, axis=1))
        line, = ax_p.plot((np.arange(m) + 0.5) * n * ts, rms * UM, label=label)
        if w.size:
            ax_w.plot(t_w, w, lw=0.6, color=line.get_color(), alpha=0.6)
    ax_p.set_ylabel(f"PES RMS per {window_s * 1e3:g} ms [um]")
    ax_w.set_ylabel("weights w_i [V/(rad/s^2)]")
    ax_w.set_xlabel("time [s]")
    ax_p.set_title(title)
    for ax in (ax_p, ax_w):
        ax.grid(True, alpha=0.3)
    ax_p.legend(fontsize=8)
    return save_figure(fig, path)


def pes_psd(traces: dict[str, tuple[np.ndarray, float]], title: str, path: Path, unit: str = "um") -> Path:
    """Welch PSD, ``unit^2/Hz`` on a log scale against log frequency."""
    fig, ax = plt.subplots(figsize=(7.5, 3.6))
    scale = UM if unit == "um" else 1.0
    for label, (x, ts) in traces.items():
        f, p = psd(x * scale, ts)
        ax.loglog(f[1:], p[1:], lw=0.8, label=label)
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel(f"PSD [{unit}^2/Hz]")
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    return save_figure(fig, path)


def frequency_response(curves: dict[str, tuple[list, list]], ylabel: str, title: str, path: Path) -> Path:
    fig, ax = plt.subplots(figsize=(7.5, 3.8))
    for label, (f, g) in curves.items():
        # a prediction is a line, so the measured points on it stay visible
        style = dict(ls="--", color="k", lw=1.0) if label.startswith("model") else dict(marker="o", ms=3, lw=0.9)
        ax.loglog(f, g, label=label, **style)
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    return save_figure(fig, path)


def frequency_response_with_phase(curves: dict[str, tuple], ylabel: str, title: str, path: Path,
                                  band: tuple[float, float] | None = None) -> Path:
    """Magnitude (dB) and phase (deg) of complex responses; ``curves`` maps label -> (f, H)."""
    fig, (ax_m, ax_p) = plt.subplots(2, 1, figsize=(7.5, 6.0), sharex=True)
    for label, (f, h) in curves.items():
        line, = ax_m.semilogx(f, 20 * np.log10(np.abs(h)), label=label)
        ax_p.semilogx(f, np.degrees(np.angle(h)), color=line.get_color(), ls=line.get_linestyle())
    if band:
        for ax in (ax_m, ax_p):
            ax.axvspan(*band, color="0.9", zorder=0)
    unit = ylabel.split("[")[-1].rstrip("]")
    ax_m.set_ylabel("magnitude [dB]" if unit == "1" else f"magnitude [dB re 1 {unit}]")
    ax_p.set_ylabel("phase [deg]")
    ax_p.set_xlabel("frequency [Hz]")
    ax_m.set_title(title)
    for ax in (ax_m, ax_p):
        ax.grid(True, which="both", alpha=0.3)
    ax_m.legend(fontsize=8)
    return save_figure(fig, path)


def observer_tradeoff(design, path: Path) -> Path:
    """The robust observer's trade-off (:class:`hdd_bench.studies.robust_observer.RobustDesign`): left, the mean
    predicted PES reduction (200 Hz and random) against the worst min |1 + L| over the drives, one
    point per Q cut-off (hollow where some drive is unstable or refused); right, against Q, the
    yield (drives that run) and the same reductions."""
    cands = design.candidates
    q = np.array([c.q_cutoff_hz for c in cands])
    sm = np.array([c.worst("stability_margin")[0] for c in cands])
    yld = 100 * np.array([c.fraction_working for c in cands])
    f_top = max(design.sine_hz)
    nan = float("nan")
    red_f = 100 * np.array([c.mean_reduction(f_top) if c.working else nan for c in cands], dtype=float)
    red_r = 100 * np.array([c.mean_reduction() if c.working else nan for c in cands], dtype=float)
    proposed = design.proposed.q_cutoff_hz if design.proposed else None
    fig, (ax_l, ax_r) = plt.subplots(1, 2, figsize=(11.0, 4.6))
    for red, label, marker in ((red_f, f"sine {f_top:g} Hz", "o"), (red_r, "random", "s")):
        line, = ax_l.plot(sm, red, "-", lw=0.8, alpha=0.6, label=f"mean predicted reduction, {label}")
        for x, y, ok in zip(sm, red, yld == 100):
            ax_l.plot(x, y, marker, color=line.get_color(), mfc=line.get_color() if ok else "none")
    for x, y, qq in zip(sm, red_f, q):
        ax_l.annotate(f"{qq:g}", (x, y), textcoords="offset points", xytext=(4, 4), fontsize=7)
    ax_l.axvline(design.min_stability_margin, color="k", lw=0.8, ls="--",
                 label=f"required worst min |1 + L| = {design.min_stability_margin:g}")
    fb_sm = design.feedback_worst("stability_margin")[0]
    if fb_sm is not None:
        ax_l.axvline(fb_sm, color="0.5", lw=0.8, ls=":", label=f"feedback alone: {fb_sm:.3f}")
    if proposed is not None:
        i = int(np.flatnonzero(q == proposed)[0])
        ax_l.plot(sm[i], red_f[i], "*", color="k", ms=13, mfc="none", label=f"proposed: Q {proposed:g} Hz")
    ax_l.set_xlabel("worst min |1 + L_dob| over the drives (unstable drives included)")
    ax_l.set_ylabel("PES reduction [%], mean over the drives that run")
    ax_l.set_title("reduction against robustness (label: Q [Hz]; hollow: some drive lost)", fontsize=9)
    ax_l.legend(fontsize=7, loc="best")
    ax_r.semilogx(q, yld, "k-o", label="drives stable and run (yield)")
    ax_r.semilogx(q, red_f, "-o", label=f"mean reduction, sine {f_top:g} Hz")
    ax_r.semilogx(q, red_r, "-s", label="mean reduction, random")
    if proposed is not None:
        ax_r.axvline(proposed, color="k", lw=0.8, ls="--", label=f"proposed Q {proposed:g} Hz")
    ax_r.set_xticks(q)
    ax_r.xaxis.set_major_formatter(matplotlib.ticker.FormatStrFormatter("%g"))
    ax_r.xaxis.set_minor_locator(matplotlib.ticker.NullLocator())
    ax_r.tick_params(axis="x", labelsize=7)
    ax_r.set_xlabel("Q cut-off [Hz]")
    ax_r.set_ylabel("[%]")
    ax_r.set_ylim(min(-5.0, np.nanmin(np.r_[red_f, red_r]) - 5 if np.isfinite(np.r_[red_f, red_r]).any() else 0), 105)
    ax_r.set_title(f"{len(cands[0].drives)} drives of {Path(design.population).name}", fontsize=9)
    ax_r.legend(fontsize=7, loc="best")
    for ax in (ax_l, ax_r):
        ax.grid(True, which="both", alpha=0.3)
    return save_figure(fig, path)


def alignment_sweep(curves: dict[str, tuple], points: dict[str, tuple], title: str, path: Path) -> Path:
    """Reduction [dB] against frequency: closed forms as lines (``curves``: label -> (f, dB)), published
    and measured values as markers (``points``: label -> (f, dB))."""
    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    for label, (f, db) in curves.items():
        ax.semilogx(f, db, lw=1.1, label=label)
    for (label, (f, db)), marker in zip(points.items(), "os^vDx"):
        ax.semilogx(f, db, ls="none", marker=marker, ms=5, mfc="none", mew=1.2, label=label)
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("reduction against feedback only [dB]")
    ax.set_title(title)
    ax.set_ylim(bottom=-5)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    return save_figure(fig, path)


def training_study(series: dict[str, tuple], ceilings: dict[str, float], title: str, path: Path) -> Path:
    """Reduction [%] against training length [s]: one line per (training signal, profile)
    (``series``: label -> (seconds, %)), and each profile's Wiener ceiling as a dotted level."""
    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    colors = {}
    for label, (t, pct) in series.items():
        profile = label.split(", ")[-1]
        color = colors.setdefault(profile, f"C{len(colors)}")
        ax.semilogx(t, pct, marker="o", ms=3, color=color, ls="-" if "held" in label else "--", label=label)
    values = [v for _, pct in series.values() for v in pct if np.isfinite(v)] + list(ceilings.values())
    top = max(values)
    # each ceiling's label sits above its line, or below it where the next line is too close to
    # leave room (two profiles' ceilings can lie a percent apart), and never on a label placed
    # already: ``taken`` is the top of the labels so far
    gap = 0.05 * (top + 6 - min(min(values), 0.0))      # a label's height in data units, about
    levels = sorted(ceilings.values())

    def crossed(lo, hi):
        return [c for c in levels if lo < c < hi]
    taken = -np.inf
    for profile, pct in sorted(ceilings.items(), key=lambda c: c[1]):
        ax.axhline(pct, color=colors.get(profile, "k"), ls=":", lw=1.0)
        if crossed(pct, pct + gap) and pct - gap >= taken and not crossed(pct - gap, pct):
            y, va, taken = pct, "top", pct
        else:
            y, va = max(pct, taken), "bottom"
            while crossed(y, y + gap):          # sit on the next line up instead
                y = min(crossed(y, y + gap))
            taken = y + gap
        ax.annotate(f"Wiener, {profile}", (0.99, y), xycoords=("axes fraction", "data"), ha="right",
                    va=va, fontsize=7, color=colors.get(profile, "k"))
    ax.set_ylim(top=max(top + 6, taken + 0.5 * gap))       # room for the ceilings' labels
    ax.set_xlabel("training [s]")
    ax.set_ylabel("reduction against feedback only [%]")
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    return save_figure(fig, path)


# a trace longer than this is drawn as its min-max envelope (a stepped sine's whole run)
ENVELOPE_POINTS = 20000
# the PSD panel shows 12 decades below its highest point (the converters' floor lies far under it)
PSD_DECADES = 1e-12


def envelope(t: np.ndarray, y: np.ndarray, bins: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(t, min, max)`` of ``y`` over ``bins`` equal runs of samples: what a long trace looks like
    at a figure's resolution, every peak kept (a stride would alias them away)."""
    k = max(1, y.size // bins)
    n = (y.size // k) * k
    blocks = y[:n].reshape(-1, k)
    return t[:n].reshape(-1, k).mean(axis=1), blocks.min(axis=1), blocks.max(axis=1)


def profile_comparison(curves: dict[str, dict], title: str, trace_title: str, path: Path,
                       response_ylabel: str | None = None, model: tuple | None = None) -> Path:
    """Every run of one profile in one figure: PES against time over a representative window, its
    Welch PSD, and for a frequency-response profile (``response_ylabel`` given) the PES per unit of
    the disturbance over frequency and its ratio to feedback alone in dB.

    Parameters
    ----------
    curves : dict
        label -> ``{"t_s": time [s], "pes_um": PES [um] over the window, "psd": (f [Hz], PSD
        [um^2/Hz]), "response": (f [Hz], gain) or None, "ratio_db": (f [Hz], 20 log10 |PES /
        PES_fb| [dB]) or None, "color": a colour, "ls": a line style}``.
    title, trace_title : str
        The figure's title; the trace panel's (which says the window).
    path : Path
        The PNG.
    response_ylabel : str, optional
        The response panel's axis label (with its unit); None: no response panels.
    model : (label, f [Hz], gain), optional
        A prediction drawn dashed black on the response panel.

    Returns
    -------
    Path
        ``path``.
    """
    fr = response_ylabel is not None
    fig, axes = plt.subplots(2 if fr else 1, 2, figsize=(12.0, 7.8 if fr else 4.4), squeeze=False)
    ax_t, ax_p = axes[0]
    handles = []
    for label, c in curves.items():
        style = dict(color=c["color"], ls=c["ls"], lw=0.9)
        t, y = np.asarray(c["t_s"]), np.asarray(c["pes_um"])
        if y.size > ENVELOPE_POINTS:
            tb, lo, hi = envelope(t, y, ENVELOPE_POINTS // 4)
            ax_t.fill_between(tb, lo, hi, color=c["color"], alpha=0.35, lw=0)
            ax_t.plot(tb, 0.5 * (lo + hi), **{**style, "lw": 0.5})
        else:
            ax_t.plot(t, y, **style)
        f, p = (np.asarray(v) for v in c["psd"])
        keep = (f > 0) & (p > 0)              # a log axis takes neither 0 Hz nor a zero PSD
        ax_p.loglog(f[keep], p[keep], **style)
        handles.append(matplotlib.lines.Line2D([], [], **{**style, "lw": 1.6}, label=label))
    top = max((line.get_ydata().max() for line in ax_p.get_lines() if len(line.get_ydata())), default=None)
    if top is not None:
        ax_p.set_ylim(bottom=max(ax_p.get_ylim()[0], top * PSD_DECADES))     # the range a reader compares
    ax_t.set_xlabel("time [s]")
    ax_t.set_ylabel("PES [um]")
    ax_t.set_title(trace_title, fontsize=10)
    ax_p.set_xlabel("frequency [Hz]")
    ax_p.set_ylabel("PES PSD [um^2/Hz]")
    ax_p.set_title("PES PSD (Welch, the analysed window)", fontsize=10)
    if fr:
        ax_r, ax_d = axes[1]
        compared = False
        for label, c in curves.items():
            # a stepped sine's few dwells as points; a sweep's dense grid as a line
            dense = len((c.get("response") or ((),))[0]) > 60
            style = dict(color=c["color"], ls=c["ls"], lw=0.9, marker="" if dense else "o", ms=3)
            if c.get("response"):
                ax_r.loglog(*c["response"], **style)
            if c.get("ratio_db"):
                ax_d.semilogx(*c["ratio_db"], **style)
                compared = True
        if model is not None:
            ax_r.loglog(model[1], model[2], ls="--", color="k", lw=1.0)
            handles.append(matplotlib.lines.Line2D([], [], ls="--", color="k", lw=1.0, label=model[0]))
        ax_d.axhline(0.0, color="k", lw=0.7)
        if not compared:
            ax_d.text(0.5, 0.5, "no run here to set against feedback only", ha="center", va="center",
                      transform=ax_d.transAxes, fontsize=9)
        ax_r.set_xlabel("frequency [Hz]")
        ax_r.set_ylabel(response_ylabel)
        ax_r.set_title("Frequency response of PES", fontsize=10)
        ax_d.set_xlabel("frequency [Hz]")
        ax_d.set_ylabel("|PES / PES_fb| [dB]")
        ax_d.set_title("Against feedback only (below 0 dB: less PES)", fontsize=10)
    for ax in axes.flat:
        ax.grid(True, which="both", alpha=0.3)
    fig.suptitle(title, fontsize=11)
    ncol = min(4, max(1, len(handles)))
    rows = -(-len(handles) // ncol)
    height = fig.get_figheight()
    legend_frac = min(0.45, (0.22 * rows + 0.25) / height)        # inches of legend, as a fraction
    fig.legend(handles=handles, loc="lower center", ncol=ncol, fontsize=8, frameon=False)
    return save_figure(fig, path, rect=(0.0, legend_frac, 1.0, 0.96))
