"""Parameter sweeps in campaign files: expansion (grid and zip), run ids that name each point,
the fb pairing, every refusal before anything runs, summary.json's ``sweep``, and the report's
sweep figure."""
import itertools
import json
import textwrap

import pytest

from hdd_bench.core import RunId, fb_run_id, parse_run_id, run_id_of, sweep_values, tag_of
from hdd_bench.plans import load_campaign
from hdd_common.params import ConfigError


def campaign(tmp_path, body: str, name="c.yaml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(body))
    return path


def load(tmp_path, body: str):
    return load_campaign(campaign(tmp_path, body))[1]


# ---------------------------------------------------------------- expansion


def test_grid_is_the_cartesian_product_in_the_order_written(tmp_path):
    runs = load(tmp_path, """
        campaign: g
        defaults: {bench: {duration_s: 0.1, settle_s: 0.0}}
        runs:
          - profiles: [sine100]
            controllers: [dob]
            params: {disturbance_observer: {q_cutoff_hz: 2000.0}}
            sweep:
              disturbance_observer.q_cutoff_hz: [1500, 3000, 5000]
              shaker.profile.amplitude_g: [0.5, 1.0]
        """)
    grid = list(itertools.product([1500.0, 3000.0, 5000.0], [0.5, 1.0]))
    assert len(runs) == 6
    assert [r.run_id for r in runs] == [f"sine100_dob~q_cutoff_hz={q:g},profile.amplitude_g={a:g}" for q, a in grid]
    for r, (q, a) in zip(runs, grid):
        # the swept values go on top of the entry's params (2000 Hz there) and the set's (5000 Hz)
        assert r.params["disturbance_observer"]["q_cutoff_hz"] == q
        assert r.params["shaker"]["profile.amplitude_g"] == a
        assert r.params["shaker"]["profile.freq_hz"] == 100.0     # the profile's own values stay
        assert r.profile == "sine100" and r.controller_set == "dob"


def test_zip_pairs_the_lists_and_the_sweep_applies_to_every_set(tmp_path):
    runs = load(tmp_path, """
        campaign: z
        defaults: {bench: {duration_s: 0.1, settle_s: 0.0}}
        runs:
          - profiles: [sine40, sine100]
            controllers: [fb, iir]
            tag: lvl
            sweep_mode: zip
            sweep:
              shaker.profile.amplitude_g: [0.25, 0.5, 1.0]
              drive_plant.actuator.l_gy: [0.0, 0.1e-3, 0.2e-3]
        """)
    assert len(runs) == 2 * 2 * 3
    want = [f"{p}_{c}@lvl~profile.amplitude_g={a:g},actuator.l_gy={lg:g}"
            for p in ("sine40", "sine100") for c in ("fb", "iir") for a, lg in zip([0.25, 0.5, 1.0], [0.0, 0.1e-3, 0.2e-3])]
    assert [r.run_id for r in runs] == want
    assert runs[2].params["drive_plant"]["actuator.l_gy"] == pytest.approx(0.2e-3)
    assert runs[2].params["shaker"]["profile.amplitude_g"] == 1.0


def test_a_short_name_two_keys_share_is_written_node_dot_param(tmp_path):
    """A key is written as the parameter's name in its node (``profile.amplitude_g``), and as
    ``node.param`` where another node has a parameter of that name: bench.seed (four nodes have a
    'seed'), drive_plant.adc.bits (both converters have one)."""
    runs = load(tmp_path, """
        campaign: s
        defaults: {bench: {duration_s: 0.1, settle_s: 0.0, seed: 7}}
        runs:
          - profiles: [sine100]
            controllers: [fb]
            sweep: {bench.seed: [1, 2], drive_plant.adc.bits: [10, 12]}
        """)
    assert [r.run_id for r in runs] == [f"sine100_fb~bench.seed={s},drive_plant.adc.bits={b}"
                                        for s, b in itertools.product([1, 2], [10, 12])]
    # bench keys swept beat the entry's bench options (seed 7 in the defaults)
    assert [r.bench["seed"] for r in runs] == [1, 1, 2, 2]
    assert [r.params["drive_plant"]["adc.bits"] for r in runs] == [10, 12, 10, 12]


def test_a_frozen_fxlms_point_loads_the_training_run_of_the_same_point(tmp_path):
    runs = load(tmp_path, """
        campaign: f
        defaults: {bench: {duration_s: 0.1, settle_s: 0.0}}
        runs:
          - profiles: [train, sine100]
            controllers: [fxlmsad, fxlms]
            sweep: {drive_plant.actuator.l_gy: [0.0, 1.0e-3]}
        """)
    ids = [r.run_id for r in runs]
    # the training runs first (the frozen runs load them), each point's from its own point
    assert ids[:2] == ["train_fxlmsad~actuator.l_gy=0", "train_fxlmsad~actuator.l_gy=0.001"]
    frozen = {r.run_id: r.params["fxlms_ff"]["weights_from"] for r in runs if r.controller_set == "fxlms"}
    assert frozen == {f"{p}_fxlms~actuator.l_gy={v}": f"train_fxlmsad~actuator.l_gy={v}"
                      for p in ("train", "sine100") for v in ("0", "0.001")}


# ---------------------------------------------------------------- run ids


@pytest.mark.parametrize("profile, cset, tag, sweep, text", [
    ("sine100", "dob", "", (("q_cutoff_hz", 3000.0),), "sine100_dob~q_cutoff_hz=3000"),
    ("random_band", "servo+iir_ff", "lit", (("width_hz", 5), ("gain_db", 20.0)),
     "random_band_servo+iir_ff@lit~width_hz=5,gain_db=20"),
    ("sine40", "fb", "", (("bench.seed", 3), ("noise_rms_m", 5e-8)), "sine40_fb~bench.seed=3,noise_rms_m=5e-08"),
    ("shock", "iir", "", (("b", [1.0, -0.5, 0.25]),), "shock_iir~b=1_-0.5_0.25"),
    ("sine60", "fb", "", (("quantize", False), ("reading", "literal")), "sine60_fb~quantize=false,reading=literal"),
    ("sine60", "fb", "", (("x", 0.1 + 0.2),), "sine60_fb~x=0.30000000000000004"),   # :g would lose it
    ("sine40", "fb", "t1", (), "sine40_fb@t1"),
])
def test_run_ids_format_and_parse_back(profile, cset, tag, sweep, text, tmp_path):
    rid = run_id_of(profile, cset, tag, sweep)
    assert rid == text
    parsed = parse_run_id(rid)
    assert (parsed.profile, parsed.controller_set, parsed.tag) == (profile, cset, tag)
    assert [k for k, _ in parsed.sweep] == [k for k, _ in sweep]
    assert str(parsed) == rid and parsed.base == run_id_of(profile, cset, tag)
    assert tag_of(rid) == tag
    for (_, written), (_, value) in zip(parsed.sweep, sweep):
        if isinstance(value, float):
            assert float(written) == value           # the text gives the very number back
    folder = tmp_path / rid                          # a run id is one folder name
    folder.mkdir()
    assert [p.name for p in tmp_path.iterdir()] == [rid]


def test_run_ids_refuse_what_a_folder_name_cannot_hold():
    with pytest.raises(ConfigError, match="cannot be part of a run id"):
        run_id_of("sine40", "fb", "", (("drive", "my/drives/x.yaml"),))
    with pytest.raises(ConfigError, match="longer than a folder name"):
        run_id_of("sine40", "fb", "", tuple((f"k{i}", 1234.5678) for i in range(30)))
    assert RunId("sine40", "fb", "", (("a", "1"),)).sweep == (("a", "1"),)


def test_fb_pairing():
    assert fb_run_id("sine100_dob~q_cutoff_hz=3000", "sine100") == "sine100_fb"
    assert fb_run_id("sine100_dob@lit~q_cutoff_hz=3000", "sine100", {"sine100_fb@lit"}) == "sine100_fb@lit"
    # fb swept in the same entry: the fb run of the same point
    among = {"sine100_fb", "sine100_fb~profile.amplitude_g=0.5", "sine100_dob~profile.amplitude_g=0.5"}
    assert fb_run_id("sine100_dob~profile.amplitude_g=0.5", "sine100", among) == "sine100_fb~profile.amplitude_g=0.5"
    assert fb_run_id("sine100_dob~profile.amplitude_g=0.25", "sine100", among) == "sine100_fb"
    assert fb_run_id("sine100_dob", "sine100", among) == "sine100_fb"


def test_pair_reductions_compares_each_point_with_its_fb_run():
    """Sines: 100 (1 - a / a_fb) with a the PES amplitude at the drive frequency."""
    from hdd_bench.analysis import pair_reductions
    m = {"profile": "sine100", "samples": 10}
    runs = {"sine100_fb": {**m, "pes_amp_um": 4.0},
            "sine100_dob~q_cutoff_hz=1500": {**m, "pes_amp_um": 1.0},
            "sine100_dob~q_cutoff_hz=3000": {**m, "pes_amp_um": 0.5},
            "sine40_fb~profile.amplitude_g=0.5": {**m, "profile": "sine40", "pes_amp_um": 2.0},
            "sine40_fb": {**m, "profile": "sine40", "pes_amp_um": 8.0},
            "sine40_iir~profile.amplitude_g=0.5": {**m, "profile": "sine40", "pes_amp_um": 1.0}}
    pair_reductions(runs)
    assert runs["sine100_dob~q_cutoff_hz=1500"]["reduction_pct"] == pytest.approx(75.0)
    assert runs["sine100_dob~q_cutoff_hz=3000"]["reduction_pct"] == pytest.approx(87.5)
    assert runs["sine40_iir~profile.amplitude_g=0.5"]["reduction_pct"] == pytest.approx(50.0)    # against the 0.5 G fb
    assert runs["sine40_fb~profile.amplitude_g=0.5"]["reduction_pct"] is None


def test_sweep_values_resolve_the_full_keys_from_the_recorded_params():
    params = {"bench": {"seed": 2}, "shaker": {"seed": 5, "profile.amplitude_g": 0.5},
              "drive_plant": {"seed": 9, "actuator.l_gy": 1e-3}, "disturbance_observer": {"q_cutoff_hz": 3000.0}}
    got = sweep_values("sine100_dob~q_cutoff_hz=3000,bench.seed=2,actuator.l_gy=0.001,profile.amplitude_g=0.5", params)
    assert got == {"disturbance_observer.q_cutoff_hz": 3000.0, "bench.seed": 2, "drive_plant.actuator.l_gy": 1e-3,
                   "shaker.profile.amplitude_g": 0.5}
    assert list(got) == ["disturbance_observer.q_cutoff_hz", "bench.seed", "drive_plant.actuator.l_gy",
                         "shaker.profile.amplitude_g"]
    assert sweep_values("sine100_dob", params) == {}


# ---------------------------------------------------------------- refusals

ENTRY = textwrap.dedent("""\
    campaign: bad
    defaults: {bench: {duration_s: 0.1, settle_s: 0.0}}
    runs:
      - profiles: [sine100]
        controllers: [CONTROLLERS]
    """)


@pytest.mark.parametrize("extra, controllers, words", [
    ("sweep: {observer.q_cutoff_hz: [1]}", "dob", ["sweep", "observer.q_cutoff_hz", "unknown node", "disturbance_observer",
                                                   "drive_plant", "shaker", "accel_pair", "bench"]),
    ("sweep: {disturbance_observer.q_cutof_hz: [1]}", "dob", ["disturbance_observer.q_cutof_hz", "unknown parameter",
                                                              "did you mean q_cutoff_hz", "extra_delay_s"]),
    ("sweep: {disturbance_observer.q_cutoff_hz: [1500, -3]}", "dob",
     ["sweep", "q_cutoff_hz = -3", "below the allowed range", "allowed: a number > 0"]),
    ("sweep: {drive_plant.adc.bits: [10, 12.5]}", "fb", ["adc.bits = 12.5", "wrong type", "an integer"]),
    ("sweep: {drive_plant.adc.bits: []}", "fb", ["drive_plant.adc.bits", "empty list", "at least one value"]),
    ("sweep: {drive_plant.adc.bits: 10}", "fb", ["drive_plant.adc.bits", "expected a list", "[10]"]),
    ("sweep: {drive_plant.adc.bits: [10, 10]}", "fb", ["drive_plant.adc.bits", "10 is listed twice"]),
    ("sweep: {}", "fb", ["sweep", "expected a mapping", "disturbance_observer.q_cutoff_hz: [1500, 3000]"]),
    ("sweep: {q_cutoff_hz: [1]}", "dob", ["q_cutoff_hz", "<node>.<parameter>"]),
    ("sweep_mode: zip\n    sweep: {drive_plant.adc.bits: [10, 12], shaker.profile.amplitude_g: [0.5]}", "fb",
     ["zip", "drive_plant.adc.bits: 2", "shaker.profile.amplitude_g: 1", "same length", "sweep_mode: grid"]),
    ("sweep_mode: pairs\n    sweep: {drive_plant.adc.bits: [10]}", "fb", ["sweep_mode = 'pairs'", "grid", "zip"]),
    ("sweep_mode: zip", "fb", ["sweep_mode without 'sweep:'"]),
    ("sweep: {disturbance_observer.q_cutoff_hz: [1500]}", "fb, dob",
     ["disturbance_observer.q_cutoff_hz", "controller set fb has no disturbance_observer", "fb: servo",
      "a run entry of its own"]),
    ("sweep: {shaker.seed: [1, 2]}", "fb", ["shaker.seed", "sweep bench.seed instead"]),
    ("sweep: {servo.sample_time_s: [5.0e-5]}", "fb", ["servo.sample_time_s", "bench.sample_time_s"]),
    ("sweep: {bench.drive: [config/drives/literal.yaml]}", "fb", ["cannot be part of a run id"]),
    ("sweep_max_points: 0\n    sweep: {drive_plant.adc.bits: [10]}", "fb", ["sweep_max_points = 0", ">= 1"]),
])
def test_each_refusal_names_the_key_and_the_fix(tmp_path, extra, controllers, words):
    path = campaign(tmp_path, ENTRY.replace("CONTROLLERS", controllers) + "    " + extra + "\n")
    with pytest.raises(ConfigError) as err:
        load_campaign(path)
    msg = str(err.value)
    assert str(path) in msg and "runs[0]" in msg
    for w in words:
        assert w in msg, f"{w!r} missing from: {msg}"


def test_more_points_than_the_limit_are_refused_unless_raised(tmp_path):
    body = ENTRY.replace("CONTROLLERS", "fb") + """\
    sweep:
      drive_plant.actuator.l_gy: [%s]
      shaker.profile.amplitude_g: [%s]
""" % (", ".join(f"{i * 1e-5:g}" for i in range(41)), ", ".join(f"{0.02 * (i + 1):g}" for i in range(25)))
    with pytest.raises(ConfigError) as err:
        load_campaign(campaign(tmp_path, body))
    msg = str(err.value)
    assert "1025 points (grid of 41 x 25)" in msg and "sweep_max_points = 1000" in msg \
        and "raise sweep_max_points: 1025" in msg
    # the limit is the entry's to raise; a smaller one refuses a smaller sweep
    with pytest.raises(ConfigError, match="3 points .* more than sweep_max_points = 2"):
        load_campaign(campaign(tmp_path, ENTRY.replace("CONTROLLERS", "fb")
                               + "    sweep_max_points: 2\n    sweep: {drive_plant.adc.bits: [8, 10, 12]}\n"))


def test_a_point_the_bench_refuses_names_its_run_id(tmp_path):
    """The schema accepts 15 kHz; the observer's design refuses it above the Nyquist frequency of
    its update: the message says which point."""
    path = campaign(tmp_path, ENTRY.replace("CONTROLLERS", "dob")
                    + "    sweep: {disturbance_observer.q_cutoff_hz: [3000, 15000]}\n")
    with pytest.raises(ConfigError, match=r"sine100_dob~q_cutoff_hz=15000"):
        load_campaign(path)


# ---------------------------------------------------------------- a real campaign


def test_a_tiny_swept_campaign_records_the_sweep_in_summary_and_bags(tmp_path):
    from hdd_bench.bags import read_run_bag
    from hdd_bench.campaigns import run_campaign, summarize
    path = campaign(tmp_path, """
        campaign: tiny_sweep
        defaults: {bench: {duration_s: 0.05, settle_s: 0.0}}
        runs:
          - profiles: [sine100]
            controllers: [fb]
          - profiles: [sine100]
            controllers: [dob]
            sweep: {disturbance_observer.q_cutoff_hz: [2000, 4000]}
        """)
    out = tmp_path / "out"
    summary = run_campaign(path, out, quiet=True)
    ids = {"sine100_fb", "sine100_dob~q_cutoff_hz=2000", "sine100_dob~q_cutoff_hz=4000"}
    assert set(summary["runs"]) == ids and {p.name for p in out.iterdir() if p.is_dir()} >= ids
    fb = summary["runs"]["sine100_fb"]
    assert "sweep" not in fb
    for q in (2000.0, 4000.0):
        rid = f"sine100_dob~q_cutoff_hz={q:g}"
        m = summary["runs"][rid]
        assert m["status"] == "ok" and m["sweep"] == {"disturbance_observer.q_cutoff_hz": q}
        assert read_run_bag(out / rid).config["params"]["disturbance_observer"]["q_cutoff_hz"] == q
        assert m["reduction_pct"] == pytest.approx(100 * (1 - m["pes_amp_um"] / fb["pes_amp_um"]))
    on_disk = json.loads((out / "summary.json").read_text())
    assert on_disk["runs"]["sine100_dob~q_cutoff_hz=2000"]["sweep"] == {"disturbance_observer.q_cutoff_hz": 2000.0}
    # hdd-bench report DIR rebuilds summary.json from the bags alone: the sweep comes back
    again = summarize(out, {"campaign": "tiny_sweep"})
    assert {r: m.get("sweep") for r, m in again["runs"].items()} == {r: m.get("sweep") for r, m in summary["runs"].items()}


# ---------------------------------------------------------------- the report's section


def _entry(values: dict, amp: float, status="ok") -> dict:
    return {"profile": "sine100", "status": status, "sweep": values, "pes_amp_um": amp, "pes_rms_um": amp / 1.4,
            "pes_3sigma_um": 3 * amp / 1.4, "reduction_pct": 100 * (1 - amp / 4.0)}


def test_sweep_section_draws_two_keys_and_tabulates_every_point(tmp_path):
    from hdd_bench.reports import sweep_section
    runs = {"sine100_fb": {"profile": "sine100", "status": "ok", "pes_amp_um": 4.0, "reduction_pct": None}}
    for q, a in itertools.product([1500.0, 3000.0, 5000.0], [0.5, 1.0]):
        runs[f"sine100_dob~q_cutoff_hz={q:g},profile.amplitude_g={a:g}"] = _entry(
            {"disturbance_observer.q_cutoff_hz": q, "shaker.profile.amplitude_g": a}, a * 1500.0 / q)
    runs["sine100_iir~profile.amplitude_g=0.5"] = _entry({"shaker.profile.amplitude_g": 0.5}, 2.0, status="failed: x")
    lines = sweep_section(runs, tmp_path)
    text = "\n".join(lines)
    png = tmp_path / "figures" / "sweep_sine100_dob.png"
    assert png.stat().st_size > 10_000 and "![sweep sine100_dob](figures/sweep_sine100_dob.png)" in text
    assert "| disturbance_observer.q_cutoff_hz | shaker.profile.amplitude_g | pes_amp_um |" in text
    for q, a in itertools.product([1500, 3000, 5000], [0.5, 1]):
        assert f"| {q} | {a:g} | {a * 1500 / q:.3g} |" in text
        assert f"`sine100_dob~q_cutoff_hz={q},profile.amplitude_g={a:g}`" in text
    assert "sine100_fb`" not in text
    # a sweep whose every point failed: its table, no figure
    assert "### sine100_iir: shaker.profile.amplitude_g" in text and "failed: x" in text
    assert not (tmp_path / "figures" / "sweep_sine100_iir.png").exists()


def test_sweep_section_with_one_key_or_more_than_two(tmp_path):
    from hdd_bench.reports import sweep_section
    one = {f"sine100_dob@lit~q_cutoff_hz={q}": _entry({"disturbance_observer.q_cutoff_hz": float(q)}, 1e3 / q)
           for q in (1500, 3000, 5000)}
    lines = sweep_section(one, tmp_path)
    assert (tmp_path / "figures" / "sweep_sine100_dob_lit.png").exists()
    assert sum(1 for line in lines if line.startswith("| 1500 ") or line.startswith("| 3000 ")
               or line.startswith("| 5000 ")) == 3
    three = {f"sine100_fb~a={i},b={i},c={i}": _entry({"x.a": i, "x.b": i, "x.c": i}, 1.0) for i in (1, 2)}
    lines = sweep_section(three, tmp_path / "t")
    assert "3 keys swept: the table only." in lines and not (tmp_path / "t" / "figures").exists()
    assert sweep_section({"sine100_fb": {"profile": "sine100"}}, tmp_path) == []
