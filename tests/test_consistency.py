"""The joint search of the interpretation keys (hdd_bench.studies.consistency) and the alignment
study's unstable rows, against independent results: the report's own tables of the paper against the
bench for the default drive, a planted optimum, the closed loop's eigenvalues from another assembly.
Runs are simulated in memory (no bag is written)."""
from __future__ import annotations

import math
import re

import numpy as np
import pytest
import yaml

from hdd_bench.analysis.linear_loop import LinearLoop
from hdd_bench.analysis.loop import OpenLoop
from hdd_bench.analysis.metrics import analyze_run, pair_reductions
from hdd_bench.reports.campaign_report import causes_text, design_loop_text
from hdd_bench.reports.consistency_report import PROPOSAL, consistency_section
from hdd_bench.run.build import build_run
from hdd_bench.run.offline import simulate
from hdd_bench.studies import consistency as cs
from hdd_bench.studies.paper import PAPER_FXLMS_FROZEN, chapter_tables, points_reproduced, reproduced
from hdd_bench.studies.report_studies import designs_by_alignment

SINES = ("sine40", "sine60", "sine100", "sine200")


def campaign_runs_in_memory(drive: str = "rigid_once", seed: int = 1):
    """The paper campaign's runs of one drive that its published figures read, built as the campaign
    builds them (the frozen FxLMS naming its training run, its weights loaded from that run) and
    simulated in memory: ``(metrics by run id, bags by run id)``, the reductions paired as the summary
    pairs them."""
    bags = {}
    for prof in SINES + ("random", "shock", "stepped"):
        for cset in ("fb", "dob"):
            cfg = build_run(prof, cset, drive=drive, bench={"seed": seed})
            bags[cfg.run_id] = simulate(cfg)
    trained = simulate(build_run("train", "fxlmsad", drive=drive, bench={"seed": seed}), keep=()).weights[-1]
    for prof in PAPER_FXLMS_FROZEN:
        cfg = build_run(prof, "fxlms", drive=drive, bench={"seed": seed},
                        layers=[("campaign", {"fxlms_ff": {"weights_from": "train_fxlmsad"}})],
                        weights_loader=lambda ref: trained if ref == "train_fxlmsad" else None)
        assert cfg.params["fxlms_ff"]["weights"] == pytest.approx(list(trained), rel=0, abs=0)
        bags[cfg.run_id] = simulate(cfg)
    runs = {rid: analyze_run(b) for rid, b in bags.items()}
    pair_reductions(runs)
    return runs, bags


# the report's rows (quantity, as paper.py words it) -> the study's figures, in the order of the
# differences the row prints ("-1 / -4 dB": the band's two ends)
ROWS = {"crossover [Hz]": ["open_loop.crossover_hz"], "gain margin [dB]": ["open_loop.gain_margin_db"],
        "phase margin [deg]": ["open_loop.phase_margin_deg"],
        **{f"PES, {p} at 1 G [um] (Table 6.1)": [f"fb.{p}"] for p in SINES},
        "PES RMS, random, scaled to 0.53 G RMS [um] (Ch. 4)": ["fb.random_ch4"],
        "PES RMS, random, scaled to 0.48 G RMS [um] (Ch. 6.1)": ["fb.random_ch6"],
        "PES peak, 2 G 10 ms half-sine shock [um] (Ch. 4)": ["fb.shock"],
        **{f"frozen FxLMS, {p}: PES [um] (reduction)": [f"fxlms.{p}"] for p in PAPER_FXLMS_FROZEN},
        **{f"PES with observer, {p} [um] (reduction) (Table 6.1)": [f"dob.{p}"] for p in SINES},
        "observer, random: PES RMS per base RMS (reduction) (Ch. 6.1)": ["dob.random"],
        "observer, shock: PES peak [um] (reduction) (Ch. 6)": ["dob.shock"],
        "observer, stepped sines 10-50 Hz: reduction [dB] (Fig. 6.1)": ["dob.stepped_10hz", "dob.stepped_50hz"],
        "observer, stepped sines 50-500 Hz: reduction [dB] (Fig. 6.1)": ["dob.stepped_50hz", "dob.stepped_500hz"]}


def test_the_studys_residual_for_rigid_once_is_what_the_report_prints(tmp_path):
    # the report's path: the campaign's runs, the tables of the paper against the bench, the section
    runs, bags = campaign_runs_in_memory()
    for m in runs.values():
        m["status"] = "ok"
    params = bags["sine100_dob"].config["params"]
    open_loops = {"": OpenLoop(params["drive_plant"], params["servo"]).report()}
    rows = [r for _, table in chapter_tables(runs, bags, open_loops) for r in table]
    printed = {}
    for r in rows:
        ids = ROWS.get(r.quantity)
        if ids:
            for fid, diff in zip(ids, r.difference.split(" / ")):
                printed.setdefault(fid, []).append(re.sub(r" (dB|%|points)$", "", diff.strip()))
    assert set(printed) == {f.id for f in cs.PUBLISHED_FIGURES}
    # the study's path: its own runs and reading of them
    ev = cs.evaluate_reading(cs.Reading.of("rigid_once"), seed=1, margins=False)
    assert ev.error is None
    for f in cs.PUBLISHED_FIGURES:
        mine = re.sub(r" (dB|%|points)$", "", f.difference_text(ev.figures[f.id]))
        assert set(printed[f.id]) == {mine}, f.id
        # the residual is that difference over the report's tolerance (15 % of a value, 5 points, 3 dB),
        # and |r| <= 1 is its verdict
        percent = 100.0 if f.kind == "relative" else 1.0
        assert ev.residuals[f.id] * f.tolerance * percent == pytest.approx(f.deviation(ev.figures[f.id]), rel=1e-12)
        ok = reproduced(ev.figures[f.id], f.paper) if f.kind == "relative" else \
            points_reproduced(ev.figures[f.id], f.paper) if f.kind == "points" else abs(ev.residuals[f.id]) <= 1
        assert (abs(ev.residuals[f.id]) <= 1 + 1e-12) == ok, f.id
    # and the report's consistency section prints the same residuals for the drive, figure by figure
    lines = consistency_section(runs, bags, {"": "rigid_once"}, {"": params}, open_loops, tmp_path)
    table = {ln.split(" | ")[0].lstrip("| "): ln for ln in lines if ln.startswith("| ")}
    for f in cs.PUBLISHED_FIGURES:
        cell = table[f.label].split(" | ")[2]
        assert cell.endswith(f"({ev.residuals[f.id]:+.2f})"), (f.id, cell)
    assert table["**RMS residual, every figure**"].split(" | ")[2] == f"{ev.total:.2f}"


def synthetic_keys():
    return (cs.Key("a", "a ratio key", "1", 10.0, 1.0, 1000.0, (1.0, 10.0, 100.0, 1000.0), (1.0, 1000.0), "test"),
            cs.Key("b", "a linear key", "1", 0.9, 0.0, 1.0, (0.0, 0.5, 1.0), (0.0, 1.0), "test", log=False),
            cs.Key("c", "a quantized key", "1", 1.0, 0.5, 10.0, (0.5, 2.0, 5.0, 10.0), (0.5, 10.0), "test",
                   log=False, quantum=0.5))


def test_the_search_finds_a_planted_optimum_off_its_grid():
    a0, b0, c0 = 37.0, 0.3, 6.5            # on no grid; the keys interact

    def objective(v):
        x, y, z = math.log10(v["a"] / a0), v["b"] - b0, v["c"] - c0
        return x * x + 4 * y * y + 0.1 * z * z + 0.8 * x * y + 0.2

    keys = synthetic_keys()
    res = cs.coordinate_search(keys, objective, refine=8)
    assert abs(math.log10(res.best["a"] / a0)) < 0.03
    assert res.best["b"] == pytest.approx(b0, abs=0.02)
    assert res.best["c"] == c0
    assert res.best_value == pytest.approx(0.2, abs=2e-3)
    assert res.best_value == min(res.evaluated.values())
    # every point tried lies within its key's bounds and on its quantum
    for point in res.evaluated:
        for k, v in zip(keys, point):
            assert k.lo <= v <= k.hi
        assert point[2] / 0.5 == round(point[2] / 0.5)
    # an objective the search cannot have everywhere: it steps around the refused points
    res = cs.coordinate_search(keys, lambda v: math.inf if v["b"] > 0.6 else objective(v), refine=8)
    assert res.best["b"] == pytest.approx(b0, abs=0.02)


def test_the_pareto_front_is_every_point_nothing_beats_on_both():
    rng = np.random.default_rng(4)
    pts = [(float(a), float(b), i) for i, (a, b) in enumerate(rng.random((200, 2)))] + [(math.inf, 0.0, -1)]
    front = cs.pareto_front(pts)
    brute = [p for p in pts if math.isfinite(p[0]) and not any(q[0] <= p[0] and q[1] <= p[1] and q != p for q in pts
                                                              if math.isfinite(q[0]))]
    assert sorted(p[2] for p in front) == sorted(p[2] for p in brute)
    assert [p[0] for p in front] == sorted(p[0] for p in front)


def test_a_reading_written_as_a_drive_file_is_that_reading_again(tmp_path):
    reading = cs.Reading.of("rigid_once", {"vcm_lpf.zeta": 0.5, "profile.hold_s": 2.5e-3,
                                           "dac_update_delay_s": 25e-6, "arm_mode_scale": 3000.0})
    e = {"reading": reading.to_dict(), "groups": {g: 1.0 for g in (*cs.FIGURE_GROUPS, "all")}, "reproduced": 0, "margins": {}}
    path = tmp_path / "fit.yaml"
    path.write_text(cs.drive_yaml(e, "fit", 2.0))
    assert yaml.safe_load(path.read_text())["servo"]["ros__parameters"]["gain_scale"] == 2.0
    from_file = build_run("random", "dob", drive=str(path)).params
    from_layers = build_run("random", "dob", drive="rigid_once", layers=reading.layers()).params
    assert cs.reading_of(from_file) == reading
    for node in ("drive_plant", "servo", "shaker", "disturbance_observer"):
        a, b = from_file[node], from_layers[node]
        assert {k: v for k, v in a.items() if not k.startswith("loop.")} == \
            {k: v for k, v in b.items() if not k.startswith("loop.")}, node


def test_the_offered_drive_lies_within_the_bounds_the_text_allows():
    p = build_run("random", "dob", drive=PROPOSAL).params
    r = cs.reading_of(p)
    assert r.drive in cs.READINGS
    for k in cs.INTERPRETATION_KEYS:
        assert k.lo <= r.value[k.name] <= k.hi, k.name
    assert any(r.value[k.name] != k.default for k in cs.INTERPRETATION_KEYS)


def _independent_poles(cfg) -> np.ndarray:
    """The closed loop's eigenvalues from the controllers' declared linear models (LinearLoop), another
    assembly than the study's python-control loop."""
    return LinearLoop(cfg.params, cfg.specs).poles


@pytest.mark.parametrize("drive, scale_that_holds", [("rigid_once", 1e4), ("literal", 3e3)])
def test_each_unstable_alignment_row_names_its_cause_and_its_pole(drive, scale_that_holds):
    designs = designs_by_alignment(drive, 1)
    assert designs[5]["stable"] and not designs[5]["unstable_poles"]
    for d in (2, 3, 4):
        assert not designs[d]["stable"] and designs[d]["unstable_poles"], d
        cfg = build_run("sine100", "dob", drive=drive, bench={"seed": 1, "allow_unstable": True},
                        layers=[("test", {"disturbance_observer": {"extra_delay_s": designs[d]["extra_delay_s"]}})])
        z = _independent_poles(cfg)
        z = z[(np.abs(z) > 1) & (z.imag >= 0)]
        found = sorted((abs(p), abs(np.angle(p)) / (2 * np.pi * 50e-6)) for p in z)
        for pole in designs[d]["unstable_poles"]:
            near = min(found, key=lambda q: abs(q[1] - pole["freq_hz"]))
            assert near[0] == pytest.approx(pole["radius"], abs=1e-6), (d, pole)
            assert near[1] == pytest.approx(pole["freq_hz"], abs=0.5), (d, pole)
        assert len(found) == len(designs[d]["unstable_poles"])
    # d = 4 (125 us, the paper's 3 + 1): the arm-bending mode as read, its pole near 4.2 kHz
    (pole,) = designs[4]["unstable_poles"]
    assert designs[4]["extra_delay_s"] == pytest.approx(125e-6)
    assert pole["cause"] == "arm_mode" and 4000 < pole["freq_hz"] < 4400
    assert pole["stable_with"] == scale_that_holds
    held = build_run("sine100", "dob", drive=drive, bench={"seed": 1, "allow_unstable": True},
                     layers=[("test", {"disturbance_observer": {"extra_delay_s": 125e-6},
                                       "drive_plant": {"actuator.arm_mode_scale": scale_that_holds}})])
    assert np.max(np.abs(_independent_poles(held))) < 1
    # d <= 3: the lags the paper states; the pole stays without the flexible modes
    for d in (2, 3):
        causes = {p["cause"] for p in designs[d]["unstable_poles"]}
        assert "stated_delays" in causes, d
        slow = next(p for p in designs[d]["unstable_poles"] if p["cause"] == "stated_delays")
        assert 800 < slow["freq_hz"] < 1100 and ["the notches"] in slow["removed_by"]
    # and the report's rows say it, with the pole
    text = design_loop_text(designs[4])
    assert f"pole |z| {pole['radius']:.4f} at {pole['freq_hz']:.0f} Hz" in text
    assert "the arm-bending mode as read (x1000)" in text and f"stable with x{scale_that_holds:g}" in text
    assert "the delays the paper states" in design_loop_text(designs[2])
    summary = causes_text(designs, 5)
    assert "the delays the paper states: d = 2, 3" in summary and "d = 3, 4" in summary
