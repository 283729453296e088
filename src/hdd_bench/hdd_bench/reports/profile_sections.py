"""The report's sections by profile: for every profile a folder's runs used, one figure of every
run on it and one table of their metrics, the same for the paper's controller sets, a user's
declared sets and ad-hoc ones (``sine100_servo+my_ff``).

The figure (:func:`hdd_bench.reports.plots.profile_comparison`) shows PES over a representative
window and its Welch PSD, and for a stepped or swept sine the frequency response of PES and its
ratio to feedback alone.  The table gives per run the profile's metrics, the reduction against
feedback alone and the run it is against (:func:`hdd_bench.analysis.pair_reductions`), the DAC
saturation, the wall time its bag records and the status.  Every number is read from the bags
and their summary.json entries.
"""
from __future__ import annotations

from pathlib import Path

import matplotlib
import numpy as np

from hdd_bench.analysis import UM, controller_set_of, psd, window
from hdd_bench.core import fb_run_id, sweep_point, tag_of
from hdd_bench.reports.plots import profile_comparison
from hdd_bench.studies import fb_pes_model_um
from hdd_common.md_table import header, row
from hdd_shaker.schema import PROFILES

# profile kinds whose runs measure a frequency response (analyze_run's freq_hz and pes_per_*_um)
RESPONSE_KINDS = ("stepped", "sweep")
SINE_KINDS = ("sine", "quiet_then_sine")
# the paper's controller sets, in the order its chapters take them; any other set follows, by name
SET_ORDER = ("fb", "iir", "fxlms", "fxlmsad", "dob", "dobq400", "fxlmsdob")
TAG_STYLES = ("-", "--", ":", "-.")
TRACE_S = 0.05            # the trace window of a random or other broadband run [s]
TRACE_CYCLES = 5          # ... and of a sine run, in cycles of its frequency

REDUCTION_TEXT = {
    "sine": "the PES amplitude at the drive frequency",
    "shock": "the PES peak",
    "response": "the geometric mean, over the frequency grid, of the ratio of the PES responses",
    "runout": "the RMS of the repeatable PES at the spindle harmonics",
    "other": "the PES RMS per base-acceleration RMS",
}


def _kind_and_target(profile: str, rids: list[str], bags: dict) -> tuple[str, str, dict | None]:
    """The profile's kind and target as its runs recorded them (the named profile's when no run
    finished ok), and the shaker parameters of one of its runs."""
    for rid in rids:
        if rid in bags:
            sp = bags[rid].config["params"]["shaker"]
            return sp["profile.kind"], sp["profile.target"], sp
    named = PROFILES.get(profile, {}).get("shaker", {})
    return named.get("profile.kind", "?"), named.get("profile.target", "base"), None


def _family(kind: str) -> str:
    if kind in SINE_KINDS:
        return "sine"
    if kind in RESPONSE_KINDS:
        return "response"
    return kind if kind in ("shock", "runout") else "other"


def _response_key(m: dict) -> str | None:
    return next((k for k in ("pes_per_g_um", "pes_per_v_um") if m.get(k)), None)


def _geo_mean(values) -> float | None:
    v = np.asarray(values or [], dtype=float)
    v = v[np.isfinite(v) & (v > 0)]
    return float(np.exp(np.mean(np.log(v)))) if v.size else None


def _num(x, nd=3) -> str:
    return "-" if x is None else f"{x:.{nd}f}"


def metric_columns(kind: str, target: str) -> list[tuple[str, object]]:
    """The metric columns of a profile's table: (header, value of a summary entry)."""
    family = _family(kind)
    if family == "sine":
        return [("PES amplitude [um]", lambda m: _num(m.get("pes_amp_um"))),
                ("PES RMS [um]", lambda m: _num(m.get("pes_rms_um"))),
                ("base amplitude [G]", lambda m: _num(m.get("base_accel_amp_g")))]
    if family == "shock":
        return [("PES peak [um]", lambda m: _num(m.get("pes_peak_um"))),
                ("PES RMS [um]", lambda m: _num(m.get("pes_rms_um"))),
                ("base RMS [G]", lambda m: _num(m.get("base_accel_rms_g")))]
    if family == "response":
        unit = "um/G" if target == "base" else "um/V"
        return [(f"PES per {unit[3:]} [{unit}], geometric mean over the grid",
                 lambda m: _num(_geo_mean(m.get(_response_key(m) or "")))),
                ("grid points", lambda m: len(m.get("freq_hz") or []) or "-")]
    if family == "runout":
        return [("repeatable PES RMS [um]", lambda m: _num(m.get("pes_rro_um"))),
                ("PES RMS [um]", lambda m: _num(m.get("pes_rms_um")))]
    return [("PES RMS [um]", lambda m: _num(m.get("pes_rms_um"))),
            ("PES 3-sigma [um]", lambda m: _num(m.get("pes_3sigma_um"))),
            ("base RMS [G]", lambda m: _num(m.get("base_accel_rms_g")))]


def run_order(runs: dict) -> list[str]:
    """Run ids as the sections list them: feedback only first, then the paper's sets, then the
    rest by name; within a set the untagged run first."""
    def key(rid):
        s = controller_set_of(rid, runs[rid])
        return (SET_ORDER.index(s) if s in SET_ORDER else len(SET_ORDER), s, tag_of(rid) != "", tag_of(rid), rid)
    return sorted(runs, key=key)


def _colour_key(rid: str, m: dict) -> tuple[str, str]:
    # a controller set, and the sweep point of a swept run (``~q_cutoff_hz=3000``): each its own colour
    try:
        point = sweep_point(rid)
    except ValueError:          # a folder renamed by hand
        point = ()
    return controller_set_of(rid, m), str(point)


def run_styles(runs: dict) -> dict[str, dict]:
    """One colour per controller set (and sweep point) and one line style per tag, the same in
    every figure."""
    order = run_order(runs)
    keys = list(dict.fromkeys(_colour_key(r, runs[r]) for r in order))
    tags = list(dict.fromkeys(tag_of(r) for r in order))
    colors = matplotlib.colormaps["tab10" if len(keys) <= 10 else "tab20"]
    return {r: {"color": colors(keys.index(_colour_key(r, runs[r])) % colors.N),
                "ls": TAG_STYLES[tags.index(tag_of(r)) % len(TAG_STYLES)]} for r in order}


def trace_window(kind: str, sp: dict, duration_s: float) -> tuple[float, str]:
    """Where the trace panel starts [s] and how its title says the window."""
    if kind in SINE_KINDS and sp.get("profile.freq_hz"):
        span = max(TRACE_CYCLES / sp["profile.freq_hz"], 0.01)
        if span < duration_s:
            return duration_s - span, f"PES, the last {span * 1e3:.3g} ms ({span * sp['profile.freq_hz']:.3g} cycles " \
                                      f"at {sp['profile.freq_hz']:g} Hz)"
        return 0.0, "PES, the whole run"
    if kind in ("shock", *RESPONSE_KINDS) or duration_s <= TRACE_S:
        return 0.0, "PES, the whole run" + (" (min-max envelope where it is long)" if kind in RESPONSE_KINDS else "")
    return duration_s - TRACE_S, f"PES, the last {TRACE_S * 1e3:g} ms"


def _ratio_db(m: dict, fb: dict | None) -> tuple[list, list] | None:
    """20 log10 |PES / PES_fb| on the run's frequency grid (the fb response interpolated on log f
    where the grids differ)."""
    key = _response_key(m)
    if fb is None or key is None or not fb.get(key):
        return None
    f, g = np.asarray(m["freq_hz"], float), np.asarray(m[key], float)
    f_fb, g_fb = np.asarray(fb["freq_hz"], float), np.asarray(fb[key], float)
    if f.shape == f_fb.shape and np.allclose(f, f_fb):
        ref = g_fb
    else:
        inside = (f >= f_fb.min()) & (f <= f_fb.max())
        f, g = f[inside], g[inside]
        ref = np.exp(np.interp(np.log(f), np.log(f_fb), np.log(g_fb)))
    with np.errstate(divide="ignore", invalid="ignore"):
        db = 20 * np.log10(g / ref)
    return f.tolist(), db.tolist()


def _against(rid: str, m: dict, runs: dict) -> str:
    """The table's 'against' cell: the fb run the reduction is against, and why that one."""
    if controller_set_of(rid, m) == "fb":
        return "(the reference)"
    ref = m.get("reduction_against")
    if ref is None:
        return "no fb run of this profile and tag"
    try:
        usual = fb_run_id(rid, m["profile"], runs)
    except ValueError:          # a run id that is no <profile>_<set>[@tag][~sweep]
        usual = None
    return ref if ref == usual else f"{ref} (the profile's only fb run)"


def _dac(m: dict) -> str:
    n = (m.get("run_status") or {}).get("dac_saturated_samples")
    n = m.get("dac_saturations") if n is None else n
    if n is None:
        return "-"
    return f"{n} ({100 * n / m['samples']:.1f} % of samples)" if n and m.get("samples") else str(n)


def _status(m: dict) -> str:
    return str(m.get("status", "?")) + "".join(f" ({w})" for w in m.get("warnings") or [])


def _describe(kind: str, target: str, sp: dict | None, rids: list[str], runs: dict) -> str:
    """A line on the profile as its runs recorded it."""
    what = f"profile kind `{kind}`"
    if sp is not None and target in ("base", "plant_input") and kind in (*SINE_KINDS, *RESPONSE_KINDS):
        level = f"{sp['profile.amplitude_g']:g} G" if target == "base" else f"{sp['profile.amplitude_v']:g} V at the plant input"
        band = (f"{sp['profile.freq_hz']:g} Hz" if kind in SINE_KINDS else
                f"{sp['profile.f_start_hz']:g}-{sp['profile.f_stop_hz']:g} Hz")
        what += f", {band} at {level}"
    n = len(rids)
    return f"{n} run{'s' if n != 1 else ''}; {what}."


def profile_section(profile: str, rids: list[str], runs: dict, bags: dict, out: Path, styles: dict) -> list[str]:
    """One profile's heading, figure and table (``rids``: its runs, in :func:`run_order`)."""
    kind, target, sp = _kind_and_target(profile, rids, bags)
    family = _family(kind)
    lines = [f"### {profile}", "", _describe(kind, target, sp, rids, runs), ""]
    drawn = [r for r in rids if r in bags and runs[r].get("samples")]
    if drawn:
        curves = {}
        start_s, trace_title = None, ""
        model = None
        for rid in drawn:
            bag, m = bags[rid], runs[rid]
            pes = bag.signal("pes")
            t = np.arange(pes.size) * bag.ts
            start_s, trace_title = trace_window(kind, bag.config["params"]["shaker"], pes.size * bag.ts)
            sel = t >= start_s - 0.5 * bag.ts
            analysed = pes[window(bag)]
            key = _response_key(m)
            fb = runs.get(m.get("reduction_against") or "")
            curves[rid] = {"t_s": t[sel], "pes_um": pes[sel] * UM, "psd": psd(analysed * UM, bag.ts),
                           "response": (m["freq_hz"], m[key]) if key else None,
                           "ratio_db": _ratio_db(m, fb), **styles[rid]}
            if (model is None and family == "response" and target == "base" and controller_set_of(rid, m) == "fb"
                    and key):
                p = bag.config["params"]
                f = np.geomspace(p["shaker"]["profile.f_start_hz"], p["shaker"]["profile.f_stop_hz"], 200)
                model = (f"model |S| l_h/w^2, feedback only ({rid})", f, [fb_pes_model_um(p, x) for x in f])
        ylabel = None
        if family == "response":
            ylabel = "PES per base acceleration [um/G]" if target == "base" else "PES per input voltage [um/V]"
        png = profile_comparison(curves, f"{profile}: every run on this profile", trace_title,
                                 out / "figures" / f"profile_{profile}.png", response_ylabel=ylabel, model=model)
        lines += [f"![{profile}]({png.relative_to(out)})", ""]
    cols = metric_columns(kind, target)
    lines += header("run", "controllers", *(c[0] for c in cols), "reduction vs fb", "against", "DAC saturations",
                    "wall [s]", "status")
    for rid in rids:
        m = runs[rid]
        red = m.get("reduction_pct")
        lines.append(row(rid, " + ".join(m.get("controllers") or []) or "-", *(c[1](m) for c in cols),
                         "-" if red is None else f"{red:.1f} %", _against(rid, m, runs), _dac(m),
                         _num(m.get("wall_s")), _status(m)))
    lines += ["", f"Reduction: 100 (1 - x / x_fb), x being {REDUCTION_TEXT[family]}; the wall time is the one "
                  "each run's bag records.", ""]
    return lines


def profile_order(profiles) -> list[str]:
    """The named profiles in the bench's order (:data:`hdd_shaker.schema.PROFILES`), then any other."""
    named = [p for p in PROFILES if p in profiles]
    return named + sorted(set(profiles) - set(named))


def profile_sections(runs: dict, bags: dict, out: Path) -> list[str]:
    """The report's ``Runs by profile`` chapter: one section per profile of ``runs``.

    Parameters
    ----------
    runs : dict
        summary.json's runs (run id -> metrics; refused bags, which have no profile, are left out).
    bags : dict
        The bags of the runs that finished ok, by run id (the figures' samples).
    out : Path
        The report's folder; the figures go to ``out/figures/profile_<profile>.png``.

    Returns
    -------
    list of str
        Markdown lines (``[]`` when no run has a profile).
    """
    with_profile = {r: m for r, m in runs.items() if m.get("profile")}
    if not with_profile:
        return []
    styles = run_styles(with_profile)
    by_profile: dict[str, list[str]] = {}
    for rid in run_order(with_profile):
        by_profile.setdefault(with_profile[rid]["profile"], []).append(rid)
    lines = ["## Runs by profile", "",
             "Every run of the folder, grouped by profile: one figure of all the runs on it (colour: controller set, "
             "line style: tag) and a table of their metrics.", ""]
    for profile in profile_order(by_profile):
        lines += profile_section(profile, by_profile[profile], runs, bags, out, styles)
    return lines
