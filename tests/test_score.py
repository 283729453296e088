"""``hdd-bench score`` and ``hdd-bench leaderboard`` on a tiny suite: the suite file refused with
the field and the fix; the scorecard's numbers against the same runs' full bags (numpy, and the
analysis' own functions); a refused drive lost in the yield; the margins against LinearLoop; an
open scorecard ranked apart; scorecards of another suite version refused; the same scorecard, bit
for bit, serially in direct mode and with the nominal drive on the node graph and two Dask workers."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from hdd_bench.analysis import LinearLoop, analyze_run, window
from hdd_bench.analysis.metrics import dac_saturations
from hdd_bench.bags import read_run_bag
from hdd_bench.campaigns import compared_part, merge_scorecards, read_scorecards, score_sets, scorecard_digest
from hdd_bench.campaigns.score.card import canonical
from hdd_bench.campaigns.score.plan import NOMINAL, Planner, ScoredSet
from hdd_bench.core import Catalogue
from hdd_bench.plans import draw_drive, load_suite
from hdd_bench.run import build_run, run_direct
from hdd_common.params import ConfigError
from hdd_shaker.profiles import G0

SUITE = """suite: tiny
version: {version}
drive: rigid_once
bench: {{seed: 1, settle_s: 0.01}}
profiles:
  sine100: {{profile: sine100, bench: {{duration_s: 0.06}}, measure: amplitude, weight: 1.0}}
  random_ch4: {{profile: random, bench: {{duration_s: 0.06}}, measure: rms_per_g, weight: 1.0}}
  shock: {{profile: shock, bench: {{duration_s: 0.08, settle_s: 0.0}}, measure: peak, weight: 1.0}}
  runout: {{profile: runout, bench: {{duration_s: 0.06}}, measure: rro, weight: 1.0}}
  quiet:
    profile: quiet
    bench: {{duration_s: 0.05}}
    params: {{drive_plant: {{pes.noise_rms_m: 0.05e-6}}}}
    measure: three_sigma
    weight: 0.5
  stepped:
    profile: stepped
    shaker: {{profile.points: 3, profile.dwell_s: 0.02, profile.min_cycles: 2, profile.f_start_hz: 100.0}}
    measure: response
    weight: 1.0
training: {{profile: train, duration_s: 0.2}}
population:
  drives: {drives}
  seed: {seed}
  vary: {{drive_plant.amp.k_f: {{relative: {spread}}}, accel_pair.gain_error_a: {{uniform: [-0.02, 0.02]}}}}
off_track: {{track_pitch_m: 12.7e-6, write_inhibit_fraction: 0.15}}
margins_profile: runout
headline: {{min_yield: 0.5}}
cost: {{profile: sine100, duration_s: 1.05, repeats: 1, graph_check: {{profile: sine100, duration_s: 0.01}}}}
"""
THRESHOLD_M = 0.15 * 12.7e-6


def write_suite(folder: Path, version=1, drives=2, seed=7, spread=0.03, name="suite.yaml", edit=None) -> Path:
    text = SUITE.format(version=version, drives=drives, seed=seed, spread=spread)
    if edit:
        text = edit(text)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / name).write_text(text)
    return folder / name


@pytest.fixture(scope="module")
def scored(tmp_path_factory):
    """fb, dob and the peak filter scored on the tiny suite, directly, one run after another."""
    base = tmp_path_factory.mktemp("score")
    suite = write_suite(base)
    cards = score_sets(suite, ["fb", "dob", "servo+peak_filter"], base / "out", quiet=True, graph_modes=(),
                       measure_cost=False)
    return suite, base / "out", {c["set"]["name"]: c for c in cards}


# ---- the suite file ---------------------------------------------------------------------------

@pytest.mark.parametrize("edit, words", [
    (lambda t: t.replace("version: 1\n", ""), ["missing 'version'"]),
    (lambda t: t.replace("measure: peak", "measure: amplitude"),
     ["profiles.shock.measure = amplitude", "does not fit a shock profile", "give one of peak, three_sigma"]),
    (lambda t: t.replace("measure: rro", "measure: rms"), ["profiles.runout.measure = 'rms'", "give one of amplitude"]),
    (lambda t: t.replace("weight: 0.5", "weight: -1"), ["profiles.quiet.weight = -1", "give a number >= 0"]),
    (lambda t: t.replace("profile: random,", "profile: randum,"), ["profiles.random_ch4.profile = 'randum'",
                                                                  "is not a named profile; give one of"]),
    (lambda t: t.replace("margins_profile: runout", "margins_profile: sine40"),
     ["margins_profile = 'sine40'", "give one of the suite's profiles"]),
    (lambda t: t.replace("drives: 2", "drives: 0"), ["population: drives = 0", "give a whole number of drives >= 1"]),
    (lambda t: t.replace("drive_plant.amp.k_f:", "servo.gain_scale:"),
     ["vary: servo.gain_scale", "a drawn drive varies the drive"]),
    (lambda t: t.replace("headline: {min_yield: 0.5}", "headline: {min_yield: 1.5}"),
     ["headline.min_yield = 1.5", "give a number >= 0 and <= 1"]),
    (lambda t: t.replace("suite: tiny", "suite: tiny\nsuit_extra: 1"), ["unknown key(s) suit_extra; allowed:"]),
    (lambda t: t.replace("params: {drive_plant: {pes.noise_rms_m: 0.05e-6}}", "params: {drive_plant: {pes.noise_rms_m: -1}}"),
     ["profiles.quiet", "pes.noise_rms_m = -1", "allowed"]),
])
def test_a_bad_suite_is_refused_naming_the_field_and_the_fix(tmp_path, edit, words):
    path = write_suite(tmp_path, edit=edit)
    with pytest.raises(ConfigError) as exc:
        load_suite(path)
    text = str(exc.value)
    assert str(path) in text
    for w in words:
        assert w in text, text


def test_the_content_hash_ignores_comments_and_changes_with_a_value(tmp_path):
    a = load_suite(write_suite(tmp_path / "a"))
    b = load_suite(write_suite(tmp_path / "b", edit=lambda t: "# a comment\n" + t.replace("seed: 7", "seed:   7  # x")))
    c = load_suite(write_suite(tmp_path / "c", seed=8))
    assert a.hash == b.hash != c.hash and a.hash.startswith("sha256:") and len(a.hash) == 7 + 64
    shipped = load_suite(Path(__file__).resolve().parents[1] / "config" / "score" / "suite-v1.yaml")
    assert shipped.version == "1" and shipped.population.drives >= 20
    assert {"sine40", "sine60", "sine100", "sine200", "stepped", "random_ch4", "random_ch6", "shock", "runout",
            "quiet"} == set(shipped.profiles)


# ---- the numbers against the full bags of the same runs ---------------------------------------

def _bag_of(suite_path: Path, label: str, profile: str, tag: str, folder: Path, designs_from=None):
    """The scored run of ``label`` on ``profile`` and drive ``tag``, simulated again with its full bag."""
    suite = load_suite(suite_path)
    cat = Catalogue.load()
    planner = Planner(suite, cat)
    sset = ScoredSet.resolve(label, cat)
    designs = None
    if tag != NOMINAL:
        designs = planner.designs_of(sset, planner.run(sset, profile, NOMINAL))
    cfg = planner.run(sset, profile, tag, designs=designs)
    res = run_direct(cfg, folder / cfg.run_id)
    assert res.status == "ok"
    return read_run_bag(folder / cfg.run_id)


def _lstsq_amplitude(x: np.ndarray, f_hz: float, ts: float) -> float:
    n = int(np.floor(x.size * f_hz * ts) / (f_hz * ts))        # whole cycles, at the end
    x = x[x.size - n:]
    t = np.arange(n) * ts
    coef = np.linalg.lstsq(np.column_stack([np.sin(2 * np.pi * f_hz * t), np.cos(2 * np.pi * f_hz * t),
                                            np.ones(n)]), x, rcond=None)[0]
    return float(np.hypot(coef[0], coef[1]))


def test_the_numbers_are_those_of_the_runs_full_bags(scored, tmp_path):
    suite, _, cards = scored
    dob = cards["dob"]["profiles"]
    bags = {(label, p): _bag_of(suite, label, p, NOMINAL, tmp_path) for label in ("dob", "fb")
            for p in ("sine100", "random_ch4", "quiet")}

    def pes(b):
        return b.signal("pes")[window(b)]
    # the sine's reduction: an amplitude fitted here, against the same drive's fb run
    a, a_fb = (_lstsq_amplitude(pes(bags[(s, "sine100")]), 100.0, 50e-6) * 1e6 for s in ("dob", "fb"))
    n = dob["sine100"]["nominal"]
    assert n["measure"] == pytest.approx(a, rel=1e-9) and n["fb_measure"] == pytest.approx(a_fb, rel=1e-9)
    assert n["reduction_pct"] == pytest.approx(100 * (1 - a / a_fb), rel=1e-9)
    # PES 3-sigma and the time beyond the write-inhibit threshold, from the samples
    for p in ("sine100", "random_ch4", "quiet"):
        x = pes(bags[("dob", p)])
        e = dob[p]["nominal"]
        assert e["pes_3sigma_um"] == 3 * np.std(x) * 1e6
        assert e["off_track_fraction"] == np.mean(np.abs(x) > THRESHOLD_M)
        assert e["dac_saturations"] == dac_saturations(bags[("dob", p)])
        assert e["dac_saturation_fraction"] == e["dac_saturations"] / bags[("dob", p)].signal("pes").size
    # random: PES RMS per base RMS [um/G], the base's angular acceleration at the G radius
    x, x_fb = pes(bags[("dob", "random_ch4")]), pes(bags[("fb", "random_ch4")])
    g, g_fb = (bags[(s, "random_ch4")].signal("base_accel")[window(bags[(s, "random_ch4")])] * 70e-3 / G0
               for s in ("dob", "fb"))
    ratio = (np.sqrt(np.mean(x ** 2)) / np.sqrt(np.mean(g ** 2))) / (np.sqrt(np.mean(x_fb ** 2)) / np.sqrt(np.mean(g_fb ** 2)))
    assert dob["random_ch4"]["nominal"]["ratio"] == pytest.approx(ratio, rel=1e-9)
    # the quiet run's noise floor: the ratio of the 3-sigmas, bit for bit what the analysis gives the bags
    q, q_fb = (analyze_run(bags[(s, "quiet")])["pes_3sigma_um"] for s in ("dob", "fb"))
    assert dob["quiet"]["nominal"]["ratio"] == q / q_fb


def test_the_worst_drawn_drive_is_the_worst_of_the_bags(scored, tmp_path):
    suite, _, cards = scored
    ratios = {}
    for tag in ("d000", "d001"):
        bags = {s: _bag_of(suite, s, "sine100", tag, tmp_path) for s in ("dob", "fb")}
        amp = {s: _lstsq_amplitude(b.signal("pes")[window(b)], 100.0, 50e-6) for s, b in bags.items()}
        ratios[tag] = amp["dob"] / amp["fb"]
    worst = max(ratios, key=ratios.get)
    pop = cards["dob"]["profiles"]["sine100"]["population"]
    assert pop["ratio"]["worst_drive"] == worst and pop["ratio"]["worst"] == pytest.approx(ratios[worst], rel=1e-9)
    assert pop["ratio"]["median"] == pytest.approx(np.median(list(ratios.values())), rel=1e-9)


def test_the_headline_is_the_weighted_geometric_mean_of_the_table(scored):
    _, out, cards = scored
    for card in cards.values():
        p = card["profiles"]
        w = np.array([v["weight"] for v in p.values()])
        r = np.array([v["nominal"]["ratio"] for v in p.values()])
        assert card["score"]["value"] == pytest.approx(np.exp(np.sum(w * np.log(r)) / np.sum(w)), rel=1e-12)
    assert cards["fb"]["score"]["value"] == 1.0 and cards["fb"]["score"]["ranked"]
    # the page, its figures and each scorecard's file
    page = (out / "scorecard.md").read_text()
    for name in ("fb", "dob", "servo+peak_filter"):
        assert json.loads((out / f"{name}.scorecard.json").read_text())["digest"] == cards[name]["digest"]
        assert name in page
    for profile in cards["fb"]["profiles"]:
        assert (out / "figures" / f"scorecard_{profile}.png").stat().st_size > 10_000
    assert (out / "scorecard.html").exists() and "tiny" in page and cards["fb"]["suite"]["hash"] in page
    assert not (out / ".score-work").exists()


def test_the_margins_are_the_linear_loops(scored):
    suite_path, _, cards = scored
    suite = load_suite(suite_path)
    runout = suite.profiles["runout"]
    m = cards["dob"]["margins"]
    assert m["declared"] and m["profile"] == "runout"
    nominal = build_run("runout", "dob", layers=runout.layers(), bench=suite.bench_of(runout))
    exact = LinearLoop(nominal.params, nominal.specs).margins()
    assert m["nominal"]["phase_margin_deg"] == exact.phase_margin_deg
    assert m["nominal"]["gain_margin_db"] == exact.gain_margin_db
    assert m["nominal"]["stability_margin"] == exact.stability_margin
    design = {"disturbance_observer": {k: nominal.params["disturbance_observer"][k]
                                       for k in ("inverse.b", "inverse.a", "delay_samples")}}
    drawn = {}
    for i in range(suite.population.drives):
        cfg = build_run("runout", "dob", layers=runout.layers() + [("drive", draw_drive(suite.population, i)),
                                                                    ("nominal design", design)],
                        bench=suite.bench_of(runout))
        drawn[f"d{i:03d}"] = LinearLoop(cfg.params, cfg.specs).margins()
    worst = min(drawn, key=lambda t: drawn[t].stability_margin)
    assert m["worst_drive"]["drive"] == worst
    assert m["worst_drive"]["stability_margin"] == drawn[worst].stability_margin
    assert m["worst_drive"]["phase_margin_deg"] == drawn[worst].phase_margin_deg
    assert len({d.stability_margin for d in drawn.values()}) == len(drawn)    # the drives do differ


# ---- the yield, open runs, merging -------------------------------------------------------------

def test_a_refused_drive_counts_as_lost_in_the_yield(tmp_path):
    # a force constant spread of 40 %: drive d002 draws 1.68 x nominal, beyond the loop's 3.5 dB gain margin
    suite = write_suite(tmp_path, drives=3, seed=29, spread=0.4)
    (card,) = score_sets(suite, ["fb"], tmp_path / "out", quiet=True, graph_modes=(), measure_cost=False)
    s = load_suite(suite)
    refused = []
    for i in range(3):
        try:
            build_run("sine100", "fb", layers=[("drive", draw_drive(s.population, i))])
        except ConfigError as exc:
            assert "unstable" in str(exc)
            refused.append(f"d{i:03d}")
    assert 0 < len(refused) < 3
    assert card["population"]["yield"] == (3 - len(refused)) / 3
    assert [x["drive"] for x in card["population"]["lost"]] == refused
    assert all("unstable" in x["why"] for x in card["population"]["lost"])
    assert card["profiles"]["sine100"]["population"]["ok"] == 3 - len(refused)
    assert card["score"]["ranked"] == (card["population"]["yield"] >= 0.5)


def test_an_open_scorecard_is_ranked_apart_and_a_controller_value_is_recorded(scored, tmp_path):
    suite, _, cards = scored
    (opened,) = score_sets(suite, ["servo+peak_filter"], tmp_path / "open", quiet=True, graph_modes=(),
                           measure_cost=False, layers=[("--set", {"drive_plant": {"amp.k_f": 3.0},
                                                                  "peak_filter": {"width_hz": 10.0}})])
    assert opened["open"]["open"]
    (change,) = opened["open"]["changes"]
    assert change["key"] == "drive_plant.amp.k_f" and change["value"] == 3.0 and change["suite"] == 2.8
    assert opened["set"]["command_line"] == [{"from": "--set", "values": {"drive_plant": {"amp.k_f": 3.0},
                                                                           "peak_filter": {"width_hz": 10.0}}}]
    assert opened["controllers"]["peak_filter"]["parameters"]["width_hz"] == 10.0
    assert not cards["servo+peak_filter"]["open"]["open"] and not cards["dob"]["open"]["open"]
    board = merge_scorecards([(n, c) for n, c in cards.items()] + [("open", opened)])
    assert [e["set"] for e in board["open"]] == ["servo+peak_filter"] and board["open"][0]["rank"] == 1
    assert {e["set"] for e in board["closed"]} == {"fb", "dob", "servo+peak_filter"}
    ranked = [e["score"]["value"] for e in board["closed"]]
    assert ranked == sorted(ranked)


def test_scorecards_of_different_suite_versions_are_not_merged(scored, tmp_path):
    suite, out, cards = scored
    other = json.loads(json.dumps(cards["dob"]))
    other["suite"]["version"] = "2"
    other["digest"] = scorecard_digest(other)
    with pytest.raises(ConfigError, match="different suite versions cannot be merged.*v1.*v2"):
        merge_scorecards([("a", cards["fb"]), ("b", other)])
    edited = json.loads(json.dumps(cards["dob"]))
    edited["profiles"]["sine100"]["nominal"]["ratio"] = 0.001
    with pytest.raises(ConfigError, match="digest does not match its content"):
        merge_scorecards([("a", cards["fb"]), ("b", edited)])
    # the command: the same refusal, exit 2
    (tmp_path / "v2").mkdir()
    (tmp_path / "v2" / "dob.scorecard.json").write_text(canonical(other))
    from hdd_bench.cli.commands import main
    assert main(["leaderboard", str(out), str(tmp_path / "v2")]) == 2
    assert main(["leaderboard", str(out), "--out", str(tmp_path / "board")]) == 0
    assert (tmp_path / "board" / "leaderboard.md").exists()
    assert [c["digest"] for _, c in read_scorecards([out])] == [cards[n]["digest"] for n in ("dob", "fb", "servo+peak_filter")]


# ---- determinism --------------------------------------------------------------------------------

def test_the_same_scorecard_in_direct_mode_and_on_the_graph_with_two_workers(tmp_path):
    suite = write_suite(tmp_path, drives=2)
    (serial,) = score_sets(suite, ["fxlms"], tmp_path / "serial", quiet=True, graph_modes=("single",),
                           measure_cost=False)
    (graph,) = score_sets(suite, ["fxlms"], tmp_path / "graph", quiet=True, mode="single", workers=2,
                          graph_modes=(), measure_cost=False)
    assert canonical(compared_part(serial)) == canonical(compared_part(graph))
    assert serial["digest"] == graph["digest"]
    assert serial["cost"]["graph_modes"]["single"] == {**serial["cost"]["graph_modes"]["single"], "runs": True,
                                                       "same_as_direct": True}
    assert serial["population"]["yield"] == 1.0 and serial["profiles"]["sine100"]["nominal"]["ratio"] < 1.0
