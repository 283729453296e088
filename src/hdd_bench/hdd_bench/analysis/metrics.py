"""PES analysis of run bags: pure functions over the arrays a bag holds.

Definitions: ``pes_amp_um`` is the 0-to-peak amplitude of
PES at the drive frequency over the analysed window (a least-squares fit of
a sine and a cosine over whole cycles); RMS, peak and 3-sigma are over the
same window.  Levels in G are tangential acceleration at the shaker's G
radius.

A runout run (the track's repeatable runout, ``profile.kind: runout``) has
``pes_harmonics_um``: the 0-to-peak PES at each harmonic n f_spin of the spindle
frequency, n = 1..N, from one least-squares fit of every harmonic's sine and
cosine (and a constant) over the whole revolutions at the end of the analysed
window (a lock-in: over whole revolutions the harmonics are orthogonal);
``runout_harmonics_um`` the same of the recorded runout; and ``pes_rro_um``,
the RMS of the PES's repeatable part, ``sqrt(sum_n A_n^2 / 2)``.  Its
``reduction_pct`` is on ``pes_rro_um``: the PES noise and quantization, which
no controller of the runout changes, are left out.
"""
from __future__ import annotations

import math

import numpy as np
from scipy import signal as sps

from hdd_bench.bags import RunBag
from hdd_bench.core import fb_run_id, parse_run_id, tag_of
from hdd_plant.electronics import Converter
from hdd_shaker.profiles import G0, stepped_schedule

UM = 1e6


def sine_amplitude(x: np.ndarray, f_hz: float, ts: float) -> float:
    """0-to-peak amplitude of the ``f_hz`` component of ``x`` (least squares, whole cycles)."""
    n_cycle = 1.0 / (f_hz * ts)
    n = int(math.floor(x.size / n_cycle) * n_cycle) if x.size >= n_cycle else x.size
    x = x[x.size - n:]
    t = np.arange(n) * ts
    basis = np.column_stack([np.sin(2 * np.pi * f_hz * t), np.cos(2 * np.pi * f_hz * t), np.ones(n)])
    coef, *_ = np.linalg.lstsq(basis, x, rcond=None)
    return float(math.hypot(coef[0], coef[1]))


def sine_phasor(x: np.ndarray, f_hz: float, ts: float) -> complex:
    """Complex amplitude of the ``f_hz`` component (``x ~ Re(c exp(j w t))``)."""
    n_cycle = 1.0 / (f_hz * ts)
    n = max(int(math.floor(x.size / n_cycle) * n_cycle), min(x.size, 2))
    x = x[x.size - n:]
    t = np.arange(n) * ts
    basis = np.column_stack([np.cos(2 * np.pi * f_hz * t), np.sin(2 * np.pi * f_hz * t), np.ones(n)])
    coef, *_ = np.linalg.lstsq(basis, x, rcond=None)
    return complex(coef[0], -coef[1])


def harmonic_phasors(x: np.ndarray, f0_hz: float, harmonics: int, ts: float) -> np.ndarray:
    """Complex amplitudes of harmonics 1..``harmonics`` of ``f0_hz`` in ``x``.

    ``x ~ c_0 + sum_n Re(c_n exp(j 2 pi n f0 t))`` with t = 0 at the first sample fitted: one
    least-squares fit over the last whole revolutions (periods of ``f0_hz``, rounded to whole
    samples) that ``x`` holds, or all of ``x`` if it holds less than one.

    Parameters
    ----------
    x : array
        Samples at period ``ts`` [s], any unit.
    f0_hz : float
        The fundamental [Hz] (the spindle frequency).
    harmonics : int
        How many harmonics, n = 1..harmonics.
    ts : float
        Sample period [s].

    Returns
    -------
    complex array of ``harmonics`` entries, in the unit of ``x`` (0-to-peak magnitudes).
    """
    revolutions = math.floor(x.size * ts * f0_hz + 1e-9)
    n = min(x.size, int(round(revolutions / (f0_hz * ts)))) if revolutions else x.size
    x = x[x.size - n:]
    t = np.arange(n) * ts
    cols = [np.ones(n)]
    for h in range(1, harmonics + 1):
        cols += [np.cos(2 * np.pi * h * f0_hz * t), np.sin(2 * np.pi * h * f0_hz * t)]
    coef, *_ = np.linalg.lstsq(np.column_stack(cols), x, rcond=None)
    return coef[1::2] - 1j * coef[2::2]


def to_g(accel_rad_s2: np.ndarray, radius_m: float) -> np.ndarray:
    return accel_rad_s2 * radius_m / G0


def window(bag: RunBag) -> slice:
    k = int(round(bag.config["params"]["bench"]["settle_s"] / bag.ts))
    return slice(k, None)


def stepped_response(bag: RunBag, source: str, scale: float) -> tuple[list[float], list[float]]:
    """Per dwell of a stepped sine: |PES| / |source| at the dwell frequency.

    The first ``settle_fraction`` of each dwell is skipped (loop transients).
    """
    sp = bag.config["params"]["shaker"]
    sched = stepped_schedule(sp["profile.f_start_hz"], sp["profile.f_stop_hz"], sp["profile.points"],
                             sp["profile.dwell_s"], sp["profile.min_cycles"], bag.ts)
    pes = bag.signal("pes")
    src = bag.signal(source)
    freqs, gains = [], []
    for seg in sched:
        if seg.stop > pes.size:
            break
        start = seg.start + (seg.stop - seg.start) // 3
        a_src = sine_amplitude(src[start:seg.stop], seg.freq_hz, bag.ts) * scale
        a_pes = sine_amplitude(pes[start:seg.stop], seg.freq_hz, bag.ts) * UM
        freqs.append(seg.freq_hz)
        gains.append(a_pes / a_src if a_src > 0 else float("nan"))
    return freqs, gains


def dac_saturations(bag: RunBag) -> int:
    """Samples whose controller command lay beyond the DAC's range (half an LSB of slack)."""
    p = bag.config["params"]["drive_plant"]
    return int(np.count_nonzero(Converter(p["dac.bits"], p["dac.span_v"]).saturated(bag.signal("u_cmd"))))


# the signals analyze_run reads; the rest of a bag (the accelerometers' readings, the commands,
# the table) is what the figures and the replay need, not the metrics
METRIC_SIGNALS = frozenset({"pes", "base_accel", "u_cmd", "injection_v", "runout_m"})


def metric_topics() -> set[str]:
    """The topics a bag is read with when only :func:`analyze_run`'s metrics are wanted (a
    population's summary): those carrying :data:`METRIC_SIGNALS`, and the FxLMS weights."""
    from hdd_common.topics import TOPIC_BY_NAME, WEIGHTS_TOPIC
    return {n for n, t in TOPIC_BY_NAME.items() if METRIC_SIGNALS & set(t.signals)} | {WEIGHTS_TOPIC}


def analyze_run(bag: RunBag) -> dict:
    """Metrics of one run bag, in the units of summary.json, with how it ended (``status``, and
    ``run_status``: :meth:`hdd_bench.bags.status.RunStatus.to_json`)."""
    cfg = bag.config
    if "pes" not in bag.signals:      # a run that never started (its record says why)
        return {"profile": cfg["profile"], "controller_set": cfg.get("controller_set"), "controllers": cfg["controllers"],
                "status": bag.status.get("status", "?"), "run_status": bag.run_status.to_json(), "samples": 0}
    sp = cfg["params"]["shaker"]
    radius = sp["g_radius_m"]
    w = window(bag)
    pes = bag.signal("pes")[w]
    base_g = to_g(bag.signal("base_accel")[w], radius)
    out = {"profile": cfg["profile"], "controller_set": cfg.get("controller_set"), "controllers": cfg["controllers"],
           "status": bag.status.get("status", "?"),
           "run_status": bag.run_status.to_json(), "samples": int(bag.signal("pes").size),
           "pes_rms_um": float(np.sqrt(np.mean(pes ** 2)) * UM) if pes.size else None,
           "pes_peak_um": float(np.max(np.abs(pes)) * UM) if pes.size else None,
           "pes_3sigma_um": float(3 * np.std(pes) * UM) if pes.size else None,
           "base_accel_rms_g": float(np.sqrt(np.mean(base_g ** 2))) if base_g.size else None,
           "base_accel_amp_g": None, "pes_amp_um": None, "drive_freq_hz": None,
           "dac_saturations": dac_saturations(bag), "wall_s": bag.status.get("wall_s"),
           "warnings": bag.status.get("warnings", [])}
    conv = weights_convergence(bag)
    if conv is not None:
        out["fxlms_weights"] = {k: v for k, v in conv.items() if k != "final_weights"}
    kind = sp["profile.kind"]
    if kind in ("sine", "quiet_then_sine") and pes.size:
        f = sp["profile.freq_hz"]
        out["drive_freq_hz"] = f
        out["pes_amp_um"] = sine_amplitude(pes, f, bag.ts) * UM
        out["base_accel_amp_g"] = sine_amplitude(base_g, f, bag.ts)
    if kind == "stepped":
        if sp["profile.target"] == "base":
            f, g = stepped_response(bag, "base_accel", radius / G0)
            out["freq_hz"], out["pes_per_g_um"] = f, g
        else:
            f, g = stepped_response(bag, "injection_v", 1.0)
            out["freq_hz"], out["pes_per_v_um"] = f, g
    if kind == "runout" and pes.size:
        f0, harmonics = sp["profile.spindle_hz"], len(sp["profile.runout_amplitudes_m"])
        amps = np.abs(harmonic_phasors(pes, f0, harmonics, bag.ts)) * UM
        out["spindle_hz"] = f0
        out["pes_harmonics_um"] = amps.tolist()
        out["pes_rro_um"] = float(np.sqrt(np.sum(amps ** 2) / 2))
        out["runout_harmonics_um"] = None
        if "runout_m" in bag.signals:
            runout = bag.signal("runout_m")[w]
            out["runout_harmonics_um"] = (np.abs(harmonic_phasors(runout, f0, harmonics, bag.ts)) * UM).tolist()
    if kind == "sweep" and pes.size:
        fs = 1.0 / bag.ts
        nper = min(pes.size, int(fs * 0.05))
        f, pxy = sps.csd(base_g, pes * UM, fs=fs, nperseg=nper)
        _, pxx = sps.welch(base_g, fs=fs, nperseg=nper)
        band = (f >= sp["profile.f_start_hz"]) & (f <= sp["profile.f_stop_hz"])
        out["freq_hz"] = f[band].tolist()
        out["pes_per_g_um"] = np.abs(pxy[band] / pxx[band]).tolist()
    return out


def weights_convergence(bag: RunBag, tolerance: float = 0.1) -> dict | None:
    """How an FxLMS run's weights settled: the final weights, their norm, and the time after which
    ``||w(t) - w_final|| <= tolerance ||w_final||`` for good [s] (None without weights)."""
    if bag.weights.size == 0:
        return None
    w, t = bag.weights, bag.weights_stamps_ns * 1e-9
    final = w[-1]
    norm = float(np.linalg.norm(final))
    dist = np.linalg.norm(w - final, axis=1)
    outside = np.flatnonzero(dist > tolerance * norm) if norm > 0 else np.zeros(0, dtype=int)
    settle = float(t[outside[-1] + 1]) if outside.size and outside[-1] + 1 < t.size else float(t[0])
    return {"snapshots": int(t.size), "final_weights": final.tolist(), "final_norm": norm,
            "settling_time_s": settle, "tolerance": tolerance}


def psd_summary(bag: RunBag, points: int = 60) -> dict:
    """Welch PSDs over the analysed window, on a log grid of ``points`` frequencies: PES [um^2/Hz]
    and base acceleration [G^2/Hz], and the frequency of the PES peak."""
    w = window(bag)
    radius = bag.config["params"]["shaker"]["g_radius_m"]
    f, p_pes = psd(bag.signal("pes")[w] * UM, bag.ts)
    _, p_base = psd(to_g(bag.signal("base_accel")[w], radius), bag.ts)
    grid = np.geomspace(max(f[1], 1.0), f[-1], points)
    return {"freq_hz": grid.tolist(), "pes_um2_per_hz": np.interp(grid, f, p_pes).tolist(),
            "base_g2_per_hz": np.interp(grid, f, p_base).tolist(), "pes_peak_hz": float(f[1:][np.argmax(p_pes[1:])])}


def psd(x: np.ndarray, ts: float, seconds: float = 0.1) -> tuple[np.ndarray, np.ndarray]:
    """Welch PSD (one-sided), Hann windows of ``seconds``."""
    nper = min(x.size, max(16, int(seconds / ts)))
    return sps.welch(x, fs=1.0 / ts, nperseg=nper)


def reduction_pct(run: dict, fb: dict) -> float | None:
    """100 (1 - m / m_fb): amplitude for sines, RMS per base RMS for random, peak for shock, the
    RMS of the repeatable PES at the spindle harmonics (``pes_rro_um``) for runout; for
    frequency-response runs, m / m_fb is the geometric mean of the magnitude ratio over the grid."""
    for key in ("pes_per_g_um", "pes_per_v_um"):
        if run.get(key) and fb.get(key) and len(run[key]) == len(fb[key]):
            ratio = np.asarray(run[key]) / np.asarray(fb[key])
            return 100.0 * (1.0 - float(np.exp(np.mean(np.log(ratio)))))
    if run.get("pes_rro_um") is not None:
        return 100.0 * (1.0 - run["pes_rro_um"] / fb["pes_rro_um"]) if fb.get("pes_rro_um") else None
    kind_amp = run.get("pes_amp_um"), fb.get("pes_amp_um")
    if None not in kind_amp and fb["pes_amp_um"] > 0:
        return 100.0 * (1.0 - kind_amp[0] / kind_amp[1])
    if run["profile"].startswith("shock"):
        return 100.0 * (1.0 - run["pes_peak_um"] / fb["pes_peak_um"])
    if run.get("base_accel_rms_g") and fb.get("base_accel_rms_g"):
        return 100.0 * (1.0 - (run["pes_rms_um"] / run["base_accel_rms_g"]) / (fb["pes_rms_um"] / fb["base_accel_rms_g"]))
    return None


def controller_set_of(run_id: str, m: dict) -> str:
    """A run's controller set: as its bag recorded it (``m["controller_set"]``), else as its run id
    says (a summary written before the metrics carried it); ``''`` for an id that says none."""
    if m.get("controller_set"):
        return m["controller_set"]
    try:
        return parse_run_id(run_id, m.get("profile")).controller_set
    except ValueError:
        return ""


def pair_reductions(runs: dict) -> None:
    """Fill ``reduction_pct`` and ``reduction_against`` of every run (``{run id: metrics}``).

    A run is compared with the feedback-only run of its profile and tag in the same collection
    (:func:`hdd_bench.core.fb_run_id`).  A run without a tag for which there is none (a script's own
    run ids, a baseline run under a tag) is compared with the profile's feedback-only run if the
    collection holds exactly one.  ``reduction_against`` names the run compared with; both are
    None for fb runs and for runs with no run to compare with.
    """
    fb_runs: dict[str, list[str]] = {}       # profile -> its feedback-only runs
    for rid, m in runs.items():
        if "profile" in m and controller_set_of(rid, m) == "fb":
            fb_runs.setdefault(m["profile"], []).append(rid)
    for rid, m in runs.items():
        if "profile" not in m:
            continue
        m["reduction_pct"] = m["reduction_against"] = None
        if controller_set_of(rid, m) == "fb":
            continue
        ref = fb_run_id(rid, m["profile"], runs)
        if ref not in runs and not tag_of(rid) and len(fb_runs.get(m["profile"], [])) == 1:
            ref = fb_runs[m["profile"]][0]
        fb = runs.get(ref)
        if fb is None:
            continue
        m["reduction_against"] = ref
        if m.get("samples") and fb.get("samples"):
            m["reduction_pct"] = reduction_pct(m, fb)
