"""A controller set's scorecard from its runs' metrics: pure functions over plain data.

The inputs are the runs' results as the population's tasks give them (``{"status", "metrics",
"off_track"}``: :func:`hdd_bench.campaigns.population.tasks.run_summary`, computed in the loop
without a bag), the baseline's (feedback only) the same way, and what the main process knows of
the set (its parameters, margins).  Every number of the scorecard comes from those; the JSON
schema is docs/scoring.md's.  The part compared bit for bit across modes and workers is every key
but ``provenance``, ``cost`` and ``digest`` (:data:`UNCOMPARED`), and ``digest`` is its SHA-256
(:func:`scorecard_digest`).
"""
from __future__ import annotations

import hashlib
import json
import math

import numpy as np

SCORECARD_SCHEMA = "hdd-bench-scorecard/1"
UNCOMPARED = ("provenance", "cost", "digest")       # wall-clock and machine: outside the digest
LONG_LIST = 8           # a designed parameter longer than this is recorded by its length and hash


def _finite(x) -> float | None:
    return float(x) if x is not None and math.isfinite(float(x)) else None


def measure_value(measure: str, m: dict) -> float | None:
    """A run's PES figure for ``measure`` (:data:`hdd_bench.plans.MEASURES`) [um, or um/G]."""
    if measure == "amplitude":
        return _finite(m.get("pes_amp_um"))
    if measure == "rms_per_g":
        rms, base = m.get("pes_rms_um"), m.get("base_accel_rms_g")
        return _finite(rms / base) if rms is not None and base else None
    if measure == "peak":
        return _finite(m.get("pes_peak_um"))
    if measure == "rro":
        return _finite(m.get("pes_rro_um"))
    if measure == "three_sigma":
        return _finite(m.get("pes_3sigma_um"))
    if measure == "response":
        g = np.asarray(m.get("pes_per_g_um") or [], dtype=float)
        return _finite(np.exp(np.mean(np.log(g)))) if g.size and np.all(g > 0) else None
    raise ValueError(f"unknown measure {measure!r}")


def measure_ratio(measure: str, m: dict, fb: dict) -> float | None:
    """PES with the set over PES with feedback only, on the same drive and profile [1]: the
    measures' ratio; for ``response`` the geometric mean of the per-frequency ratios."""
    if measure == "response":
        g, g_fb = (np.asarray(x.get("pes_per_g_um") or [], dtype=float) for x in (m, fb))
        if g.size == 0 or g.size != g_fb.size or not (np.all(g > 0) and np.all(g_fb > 0)):
            return None
        return _finite(np.exp(np.mean(np.log(g / g_fb))))
    a, b = measure_value(measure, m), measure_value(measure, fb)
    return _finite(a / b) if a is not None and b else None


def ok(entry: dict | None) -> bool:
    return entry is not None and entry.get("status") == "ok" and entry.get("metrics") is not None


def run_entry(measure: str, entry: dict, fb: dict | None, response: bool = False) -> dict:
    """One run of the scorecard: its status; when it ran, its measure, fb's and their ratio, the
    reduction, PES 3-sigma, the time off track and the DAC's saturations."""
    if not ok(entry):
        return {"status": entry.get("status", "failed: not run")}
    m = entry["metrics"]
    frac, events = entry.get("off_track") or (None, None)
    samples = int(m.get("samples") or 0)
    sat = int(m.get("dac_saturations") or 0)
    ratio = measure_ratio(measure, m, fb["metrics"]) if ok(fb) else None
    out = {"status": "ok", "measure": measure_value(measure, m),
           "fb_measure": measure_value(measure, fb["metrics"]) if ok(fb) else None,
           "ratio": ratio, "reduction_pct": None if ratio is None else 100.0 * (1.0 - ratio),
           "pes_rms_um": _finite(m.get("pes_rms_um")), "pes_3sigma_um": _finite(m.get("pes_3sigma_um")),
           "pes_peak_um": _finite(m.get("pes_peak_um")),
           "off_track_fraction": _finite(frac), "off_track_events": None if events is None else int(events),
           "dac_saturations": sat, "dac_saturation_fraction": sat / samples if samples else None}
    if response and ok(fb) and m.get("pes_per_g_um") and fb["metrics"].get("pes_per_g_um"):
        g, g_fb = np.asarray(m["pes_per_g_um"]), np.asarray(fb["metrics"]["pes_per_g_um"])
        if g.size == g_fb.size:
            out["freq_hz"] = [float(f) for f in m["freq_hz"]]
            out["ratio_per_freq"] = [float(x) for x in g / g_fb]
    return out


def _extreme(values: dict[str, float], worst: str = "max") -> dict:
    """Median, worst and the drive that has it (ties: the first drive in order)."""
    if not values:
        return {"median": None, "worst": None, "worst_drive": None}
    tags = list(values)
    v = np.array([values[t] for t in tags], dtype=float)
    i = int(np.argmax(v) if worst == "max" else np.argmin(v))
    return {"median": float(np.median(v)), "worst": float(v[i]), "worst_drive": tags[i]}


def population_entry(measure: str, runs: dict[str, dict], fb: dict[str, dict], tags: list[str]) -> dict:
    """A profile across the drawn drives ``tags``: how many ran ok, which were lost and why, and
    the median and worst (with its drive) of the ratio to the same drive's fb run, of PES
    3-sigma, of the time off track and of the DAC's saturated share."""
    ran = [t for t in tags if ok(runs.get(t))]
    entries = {t: run_entry(measure, runs[t], fb.get(t)) for t in ran}
    ratios = {t: e["ratio"] for t, e in entries.items() if e["ratio"] is not None}

    def of(key):
        return {t: e[key] for t, e in entries.items() if e[key] is not None}
    return {"drives": len(tags), "ok": len(ran),
            "lost": [{"drive": t, "why": (runs.get(t) or {}).get("status", "failed: not run")}
                     for t in tags if t not in ran],
            "ratio": _extreme(ratios), "pes_3sigma_um": _extreme(of("pes_3sigma_um")),
            "off_track_fraction": _extreme(of("off_track_fraction")),
            "dac_saturation_fraction": _extreme(of("dac_saturation_fraction"))}


def headline(profiles: dict[str, dict], weights: dict[str, float], yield_: float | None, min_yield: float) -> dict:
    """The headline score: the weighted geometric mean of the nominal drive's PES ratio to fb over
    the profiles, ``exp(sum_p w_p ln r_p / sum_p w_p)`` (lower is better; fb is 1), ranked only
    when the yield reaches ``min_yield`` and every nominal run ran; the same over each profile's
    worst drawn drive beside it."""
    used = [p for p, w in weights.items() if w > 0]
    total = sum(weights[p] for p in used)
    missing = [p for p in used if profiles[p]["nominal"].get("ratio") is None or profiles[p]["nominal"]["ratio"] <= 0]

    def mean(ratios):
        return float(math.exp(sum(weights[p] * math.log(ratios[p]) for p in used) / total))
    value = None if missing else mean({p: profiles[p]["nominal"]["ratio"] for p in used})
    worst = {p: profiles[p]["population"]["ratio"]["worst"] for p in used}
    worst_value = mean(worst) if all(v is not None and v > 0 for v in worst.values()) else None
    reason = None
    if missing:
        first = profiles[missing[0]]["nominal"]
        reason = (f"not scored: the nominal drive's {missing[0]} run "
                  + (f"ended '{first['status']}'" if first.get("status") != "ok" else "has no ratio to fb"))
    elif yield_ is None or yield_ < min_yield:
        reason = (f"not ranked by its score: stable and accepted on {100 * (yield_ or 0):.0f} % of the drawn drives, "
                  f"below the suite's {100 * min_yield:.0f} %")
    return {"value": value, "reduction_pct": None if value is None else 100.0 * (1.0 - value),
            "ranked": reason is None, "reason": reason, "yield": yield_, "min_yield": min_yield,
            "worst_drive_value": worst_value,
            "weights": {p: weights[p] for p in weights}}


def yield_of(runs: dict[str, dict[str, dict]], tags: list[str]) -> tuple[float | None, list[dict]]:
    """The share of the drawn drives ``tags`` on which every profile's run was accepted and ended
    ok (a refused or failed run loses its drive), and the lost drives with the first reason each."""
    lost = []
    for t in tags:
        bad = [(p, r[t]) for p, r in runs.items() if not ok(r.get(t))]
        if bad:
            p, entry = bad[0]
            lost.append({"drive": t, "profiles": [b[0] for b in bad], "why": f"{p}: {(entry or {}).get('status')}"})
    return ((len(tags) - len(lost)) / len(tags) if tags else None), lost


def compact(value):
    """A parameter as the scorecard records it: a list longer than :data:`LONG_LIST` (a designed
    filter, trained weights) by its length and the SHA-256 of its JSON, the rest as it is."""
    if isinstance(value, list) and len(value) > LONG_LIST:
        return {"length": len(value), "sha256": hashlib.sha256(json.dumps(value).encode()).hexdigest()[:16]}
    return value


def scorecard(suite: dict, set_info: dict, open_info: dict, profiles_def: list[dict], runs: dict, baseline: dict,
              drawn: list[str], nominal: str, margins: dict, controllers: dict, min_yield: float) -> dict:
    """The scorecard's compared part (every key but :data:`UNCOMPARED`) and its ``digest``.

    Parameters
    ----------
    suite : dict
        ``ScoreSuite.header()`` and the baseline's configuration hash (``baseline_hash``).
    set_info, open_info : dict
        The set (name, controllers, where it was declared, its parameters, the command line's),
        and whether the run is open (``{"open": bool, "changes": [...]}``).
    profiles_def : list of dict
        ``{"name", "profile", "measure", "weight"}`` per suite profile, in the suite's order.
    runs, baseline : dict
        ``{suite profile: {drive tag: result}}`` of the set and of feedback only.
    drawn, nominal : list of str, str
        The drawn drives' tags and the nominal drive's.
    margins, controllers : dict
        The stability margins (nominal and worst drive) and the controllers' declarations and values.
    """
    profiles = {}
    for p in profiles_def:
        name, measure = p["name"], p["measure"]
        r, b = runs.get(name, {}), baseline.get(name, {})
        profiles[name] = {"profile": p["profile"], "measure": measure, "weight": p["weight"],
                          "nominal": run_entry(measure, r.get(nominal) or {}, b.get(nominal), response=measure == "response"),
                          "population": population_entry(measure, r, b, drawn)}
    y, lost = yield_of(runs, drawn)
    card = plain({"schema": SCORECARD_SCHEMA, "suite": suite, "set": set_info, "open": open_info,
                  "score": headline(profiles, {p["name"]: p["weight"] for p in profiles_def}, y, min_yield),
                  "profiles": profiles,
                  "population": {"drives": len(drawn), "yield": y, "accepted": len(drawn) - len(lost), "lost": lost},
                  "margins": margins, "controllers": controllers})
    card["digest"] = scorecard_digest(card)
    return card


def plain(obj):
    """``obj`` as JSON holds it: numpy numbers as Python's, tuples as lists, a non-finite float
    (a margin with no crossing) as None."""
    if isinstance(obj, dict):
        return {str(k): plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [plain(v) for v in obj]
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return float(obj) if math.isfinite(obj) else None
    return obj


def compared_part(card: dict) -> dict:
    """The part of a scorecard that is the same in every mode and with any number of workers."""
    return {k: v for k, v in card.items() if k not in UNCOMPARED}


def canonical(obj) -> str:
    """The JSON text the digest is taken of (and scorecards are written with): sorted keys."""
    return json.dumps(obj, sort_keys=True, indent=1, allow_nan=False)


def scorecard_digest(card: dict) -> str:
    """``sha256:<64 hex>`` of the compared part's canonical JSON."""
    return "sha256:" + hashlib.sha256(canonical(compared_part(card)).encode()).hexdigest()
