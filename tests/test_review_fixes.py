"""Small mends: old bags still read, bags and summaries are synced once at their close, iir_ff refuses a
pole near the unit circle, a misspelt controller gets a suggestion, the population report has its
HTML page, the benchmark shows the close's fsync."""
import json
import os

import numpy as np
import pytest

import hdd_bench.bags.writer as writer_module
from hdd_bench.api import Bench
from hdd_bench.bags.format import BAG_FORMAT, OLD_BAG_FORMAT
from hdd_bench.bags.reader import read_run_bag
from hdd_bench.bags.writer import RunBagWriter
from hdd_bench.campaigns.campaign import write_atomically
from hdd_bench.core.controller_sets import Catalogue
from hdd_common.params import ConfigError
from hdd_common.topics import TOPIC_BY_NAME, command_topic

TS_NS = 50_000


def _write_bag(path, config, topics):
    w = RunBagWriter(path, topics, {"run_id": "x", "params": {"bench": {"sample_time_s": 5e-5}},
                                    "topics": [t.name for t in topics], **config})
    signals = {s: np.arange(3, dtype=float) for t in topics for s in t.signals}
    w.write_samples(np.arange(3, dtype=np.int64) * TS_NS, signals)
    return w


def test_a_bag_of_the_old_format_without_declarations_reads_its_builtin_commands(tmp_path):
    """A /1 bag written before controllers were declared: its servo command is a built-in's."""
    servo = command_topic("servo", "u_servo")
    w = _write_bag(tmp_path / "old", {"format": OLD_BAG_FORMAT, "controllers": ["servo"]},
                   [TOPIC_BY_NAME["/drive/pes"], servo])
    w.close({"status": "ok", "samples": 3})
    bag = read_run_bag(tmp_path / "old")
    assert bag.config["format"] == OLD_BAG_FORMAT and "controller_declarations" not in bag.config
    assert list(bag.signal("u_servo")) == [0.0, 1.0, 2.0]


def test_a_new_bag_has_the_new_format_and_its_declarations(tmp_path):
    with Bench("direct", tmp_path) as bench:
        out = bench.run("sine100", ["servo", "iir_ff"], duration_s=0.01, bench={"settle_s": 0.0})
    bag = read_run_bag(out.bag)
    assert bag.config["format"] == BAG_FORMAT != OLD_BAG_FORMAT
    assert "iir_ff" in bag.config["controller_declarations"]


def test_a_bag_is_synced_once_at_its_close_not_per_block(tmp_path, monkeypatch):
    synced = []
    real = os.fsync
    monkeypatch.setattr(os, "fsync", lambda fd: (synced.append(os.readlink(f"/proc/self/fd/{fd}")), real(fd))[1])
    w = _write_bag(tmp_path / "bag", {}, [TOPIC_BY_NAME["/drive/pes"]])
    w.write_samples(np.arange(3, 6, dtype=np.int64) * TS_NS,
                    {s: np.zeros(3) for s in TOPIC_BY_NAME["/drive/pes"].signals})
    w.settle()
    assert synced == []                 # two blocks written, nothing synced yet
    before = dict(writer_module.SYNCS)
    w.close({"status": "ok", "samples": 6})
    files = sorted(str(f) for f in (tmp_path / "bag").iterdir())
    assert sorted(synced[:len(files)]) == files       # every file of the bag ...
    assert synced[len(files):] == [str(tmp_path / "bag"), str(tmp_path)]   # ... its folder, the folder above
    assert writer_module.SYNCS["bags"] == before["bags"] + 1 and writer_module.SYNCS["s"] >= before["s"]


def test_a_summary_is_synced_before_and_after_its_rename(tmp_path, monkeypatch):
    synced = []
    real = os.fsync
    monkeypatch.setattr(os, "fsync", lambda fd: (synced.append(os.readlink(f"/proc/self/fd/{fd}")), real(fd))[1])
    write_atomically(tmp_path / "summary.json", json.dumps({"runs": {}}))
    assert json.loads((tmp_path / "summary.json").read_text()) == {"runs": {}}
    assert len(synced) == 2 and synced[0].endswith(".tmp") and synced[1] == str(tmp_path)
    assert [p.name for p in tmp_path.iterdir()] == ["summary.json"]


def _pole_pair(radius: float, f_hz: float, ts: float = 50e-6) -> list[float]:
    """a = (1 - p z^-1)(1 - p* z^-1) of the pole pair at ``radius``, ``f_hz``."""
    w = 2 * np.pi * f_hz * ts
    return [1.0, -2 * radius * np.cos(w), radius ** 2]


def test_iir_ff_refuses_a_pole_near_the_unit_circle_before_the_run(tmp_path):
    """The early fit's pair at |z| = 0.9994 diverged through the reaction torque; refused, named."""
    with Bench("direct", tmp_path) as bench:
        with pytest.raises(ConfigError) as err:
            bench.run("sine100", ["servo", "iir_ff"], duration_s=0.3,
                      params={"iir_ff": {"b": [1e-3, 0.0, 0.0], "a": _pole_pair(0.9994, 300.0)}})
    text = str(err.value)
    assert "iir_ff.a" in text and "|z| = 0.9994" in text and "300.0 Hz at Ts = 50 us" in text
    assert "all poles at |z| < 0.999" in text and "rings there" in text and "Damp that pole" in text
    assert not list(tmp_path.rglob("*.mcap"))     # refused before anything ran


def test_iir_ff_takes_a_higher_order_filter_with_its_poles_inside_the_limit(tmp_path):
    a = np.convolve(_pole_pair(0.95, 300.0), _pole_pair(0.9, 1500.0)).tolist()      # 4th order
    b = [1e-4 * sum(a), 0.0, 0.0, 0.0, 0.0]         # 1e-4 V/(rad/s^2) at DC: a small command
    with Bench("direct", tmp_path) as bench:
        out = bench.run("sine100", ["servo", "iir_ff"], duration_s=0.01, bench={"settle_s": 0.0},
                        params={"iir_ff": {"b": b, "a": a}})
    assert out.ok and read_run_bag(out.bag).config["params"]["iir_ff"]["a"] == pytest.approx(a)


def test_a_misspelt_controller_set_or_controller_gets_the_nearest_name():
    cat = Catalogue.load()
    with pytest.raises(ConfigError, match=r"controller set 'dbo' unknown \(did you mean dob\?\)"):
        cat.get("dbo")
    with pytest.raises(ConfigError, match=r"unknown controller\(s\) iir_fff \(did you mean iir_ff\?\)"):
        Catalogue.load({"controller_sets": {"mine": {"controllers": ["servo", "iir_fff"]}}}, "c.yaml")
    with pytest.raises(ConfigError) as err:
        cat.get("zzzz")
    assert "did you mean" not in str(err.value)


def _stat(cset: str, rms: list[float]) -> dict:
    per = {f"d{i:03d}": {"pes_rms_um": v, "reduction_pct": 10.0 * i} for i, v in enumerate(rms)}
    moments = {"mean": float(np.mean(rms)), "three_sigma": 3 * float(np.std(rms)), "worst": max(rms)}
    return {"profile": "sine100", "controller_set": cset, "drives": len(rms), "failed": 0, "pes_rms_um": moments,
            "reduction_pct": {"mean": 10.0, "worst": 0.0}, "off_track_fraction": {"mean": 0.0, "worst": 0.0},
            "off_track_events": {"mean": 0.0, "worst": 0}, "yield": 1.0, "per_drive": per, "failed_runs": []}


def test_the_population_report_has_its_html_page_beside_it(tmp_path):
    import re

    from hdd_bench.reports.population_report import write_population_report
    summary = {"campaign": "pop", "population": {
        "drives": 3, "seed": 1, "fxlms": "adapting", "track_pitch_m": 1e-6, "write_inhibit_fraction": 0.1,
        "vary": {"drive_plant.actuator.l_h": "normal"}, "drives_drawn": {},
        "statistics": {"threshold_um": 0.1, "sweep": {},
                       "drives": {"sine100_fb": _stat("fb", [0.2, 0.25, 0.3]),
                                  "sine100_iir": _stat("iir", [0.1, 0.12, 0.15])}}}}
    md = write_population_report(tmp_path, summary)
    page = (tmp_path / "population.html").read_text(encoding="utf-8")
    assert md == tmp_path / "population.md" and page.startswith("<!doctype html>")
    assert "<table>" in page and "<title>Population pop</title>" in page
    images = re.findall(r'<img src="([^"]+)"', page)
    assert images and all((tmp_path / src).is_file() for src in images)


def test_a_yield_of_zero_is_explained_where_every_drive_left_the_track(tmp_path):
    from hdd_bench.campaigns.population.statistics import _stats
    from hdd_bench.reports.population_report import write_population_report, zero_yield_note
    crossed, clean = _stat("fb", [2.0, 2.1]), _stat("iir", [0.1, 0.12])
    crossed.update({"yield": 0.0, "off_track_events": _stats([3.0, 5.0])})
    clean.update({"off_track_events": _stats([0.0, 0.0])})
    note = zero_yield_note({"random_fb": crossed, "random_iir": clean}, 1.905)
    assert note.startswith("Yield 0 % (sine100 fb): every drive ran, and each crossed 1.905 um")
    assert zero_yield_note({"random_iir": clean}, 1.905) is None
    # a set whose runs all failed has no events counted: its 0 % is the failures' (the table says so)
    failed = {**_stat("dob", [0.1]), "yield": 0.0, "failed": 1, "off_track_events": _stats([])}
    assert zero_yield_note({"random_dob": failed}, 1.905) is None
    summary = {"campaign": "pop", "population": {
        "drives": 2, "seed": 1, "fxlms": "adapting", "track_pitch_m": 12.7e-6, "write_inhibit_fraction": 0.15,
        "vary": {}, "drives_drawn": {},
        "statistics": {"threshold_um": 1.905, "sweep": {}, "drives": {"random_fb": crossed, "random_iir": clean}}}}
    assert note in write_population_report(tmp_path, summary).read_text()


def test_the_benchmark_reports_the_close_fsync_of_the_direct_run(tmp_path, capsys):
    from hdd_bench.perf.benchmark import measure_mode, print_table
    row = measure_mode("direct", 0.02, tmp_path)
    assert len(row["close_sync_s_runs"]) == 1 and row["close_sync_s"] >= 0
    print_table({"full_set": "fxlmsdob", "rows": [row], "deliveries_per_sample": 18, "loop_path": ["a"]})
    assert "the bag's fsync at its close (once per run, in the wall time) took" in capsys.readouterr().out


def test_a_run_no_longer_than_the_settle_time_is_refused_saying_so(tmp_path):
    with Bench("direct", tmp_path) as bench:
        with pytest.raises(ConfigError, match=r"bench.duration_s = 0.05 s must exceed bench.settle_s = 0.2 s"):
            bench.run("sine100", "fb", duration_s=0.05)
