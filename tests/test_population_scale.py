"""Populations at scale: metrics computed as a run runs (no bag) equal, bit for bit, the analysis
of that run's bag; keep_bags keeps the bags it names, each equal to the bag a population keeping
every bag writes; records of bagless runs resume; the 10 000-drive file is valid."""
import json
from pathlib import Path

import numpy as np
import pytest

from hdd_bench.analysis import METRIC_SIGNALS, analyze_run
from hdd_bench.bags import read_run_bag
from hdd_bench.campaigns.population import run_population
from hdd_bench.campaigns.population.records import read_records
from hdd_bench.campaigns.population.tasks import run_summary
from hdd_bench.plans import load_population, parse_keep_bags, read_population
from hdd_bench.run import build_run, run_direct
from hdd_common.params import ConfigError

ROOT = Path(__file__).resolve().parents[1]

POP = """campaign: scale_test
defaults: {{drive: rigid_once, bench: {{duration_s: 0.08, settle_s: 0.01, seed: 3, pes_limit_m: 1.0e-5}}}}
population:
  drives: 3
  seed: 11
  vary:
    drive_plant.actuator.l_gy: {{normal: [0.096e-3, 0.1e-3]}}
    drive_plant.actuator.k_h: {{relative: 0.1}}
    accel_pair.gain_error_a: {{uniform: [-0.02, 0.02]}}
  profiles: [random, shock]
  controllers: [fb, fxlms]
  fxlms: adapt
  keep_bags: {keep}
"""


def population_file(tmp_path, keep, name="pop.yaml"):
    f = tmp_path / name
    f.write_text(POP.format(keep=keep))
    return f


@pytest.mark.parametrize("profile, cset, duration", [
    ("sine100", "fb", 0.1), ("random", "dob", 0.1), ("random", "fxlmsad", 0.1), ("shock", "fxlmsad", 0.1),
    ("stepped", "dob", 0.3), ("runout", "fb", 0.1), ("sine100", "fxlmsad", 0.05)])
def test_metrics_in_the_loop_are_the_bags_metrics_bit_for_bit(tmp_path, profile, cset, duration):
    def cfg():
        return build_run(profile, cset, drive="rigid_once", bench={"duration_s": duration, "settle_s": 0.02, "seed": 4},
                         run_id=f"{profile}_{cset}")
    full = run_direct(cfg(), tmp_path / "full")
    loop = run_direct(cfg(), tmp_path / "none", keep=METRIC_SIGNALS, write_bag=False)
    assert not (tmp_path / "none").exists()              # no bag written
    assert loop.status == full.status and loop.samples == full.samples
    bag = read_run_bag(full.bag)
    a, b = analyze_run(bag), analyze_run(loop.kept)
    assert a.pop("wall_s") is not None and b.pop("wall_s") is not None
    assert a.keys() == b.keys()
    for key in a:                   # exactly: the same floats, not close ones
        assert a[key] == b[key], key
    threshold = 0.15 * 12.7e-6
    assert run_summary(bag, threshold).get("off_track") == run_summary(loop.kept, threshold).get("off_track")


def test_the_accelerometers_noise_is_drawn_only_where_their_outputs_are_read():
    from hdd_bench.run import Cores
    fb, ad = (build_run("random", c, drive="rigid_once", bench={"duration_s": 0.01, "settle_s": 0.0}) for c in ("fb", "fxlmsad"))
    assert Cores(fb).sensors_read                                      # a bag records the sensors
    assert not Cores(fb, observed=METRIC_SIGNALS).sensors_read          # the metrics read none of them
    assert Cores(fb, observed=METRIC_SIGNALS | {"accel_a"}).sensors_read
    assert Cores(ad, observed=METRIC_SIGNALS).sensors_read              # the FxLMS reads base_accel_meas


def test_keep_bags_rules_and_their_errors():
    assert parse_keep_bags("all", "k") == [{"all": True}]
    assert parse_keep_bags("none", "k") == []
    assert parse_keep_bags(["failed", {"worst": 3, "best": 1, "metric": "pes_3sigma_um"}, {"sample": 5, "seed": 2}],
                           "k") == [{"failed": True}, {"worst": 3, "best": 1, "metric": "pes_3sigma_um"},
                                    {"sample": 5, "seed": 2}]
    assert parse_keep_bags(["failed", "all"], "k") == [{"all": True}]
    for bad, word in [("some", "keep_bags"), ({"worst": 2, "metric": "speed"}, "metric"),
                      ({"worst": 0, "metric": "pes_rms_um"}, "worst"), ({"sample": -1}, "sample"),
                      ({"worst": 1, "metric": "pes_rms_um", "most": 2}, "most")]:
        with pytest.raises(ConfigError, match=word):
            parse_keep_bags(bad, "population: keep_bags")


def test_the_shipped_files_keep_bags(tmp_path):
    assert read_population(ROOT / "config/campaigns/population.yaml").spec.keep_bags == [{"all": True}]
    big = read_population(ROOT / "config/campaigns/population_10k.yaml").spec
    assert big.drives == 10_000 and set(big.controllers) == {"fb", "dobrobust"} and big.profiles == ["random"]
    assert {"all": True} not in big.keep_bags
    assert big.vary and big.keep_bags


def signals_equal(a, b):
    assert sorted(a.signals) == sorted(b.signals)
    for s in a.signals:
        assert np.array_equal(a.signals[s], b.signals[s]), s
    assert np.array_equal(a.weights, b.weights) and np.array_equal(a.weights_stamps_ns, b.weights_stamps_ns)


def test_kept_bags_are_the_full_populations_bags(tmp_path):
    everything = run_population(population_file(tmp_path, "all", "all.yaml"), tmp_path / "all", quiet=True)
    rules = "[failed, {worst: 1, best: 1, metric: pes_3sigma_um}, {sample: 1, seed: 5}]"
    some = run_population(population_file(tmp_path, rules), tmp_path / "some", workers=2, quiet=True)
    runs_all, runs_some = everything["runs"], some["runs"]
    assert runs_all.keys() == runs_some.keys()
    failed = {rid for rid, m in runs_all.items() if m["status"] != "ok"}
    assert failed, "the population should hold failed runs (the adapting FxLMS passes bench.pes_limit_m on the shock)"
    # the selection, from the full population's metrics
    want = set(failed)
    for cset in ("fb", "fxlmsad"):
        for profile in ("random", "shock"):
            group = {rid: m["pes_3sigma_um"] for rid, m in runs_all.items()
                     if m["status"] == "ok" and rid.startswith(f"{profile}_{cset}@")}
            if group:
                want |= {max(group, key=group.get), min(group, key=group.get)}
    kept = some["population"]["bags_kept"]
    assert want <= set(kept) and len(set(kept) - want) <= 1           # the sample's run
    records = read_records(tmp_path / "some")
    for rid in runs_all:
        assert runs_some[rid]["bag_kept"] == (rid in kept)
        if rid in kept:
            full, other = read_run_bag(tmp_path / "all" / rid), read_run_bag(tmp_path / "some" / rid)
            signals_equal(full, other)
            assert {k: v for k, v in full.status.items() if k != "wall_s"} == \
                {k: v for k, v in other.status.items() if k != "wall_s"}
        else:
            assert not (tmp_path / "some" / rid).exists() and rid in records
        a = {k: v for k, v in runs_all[rid].items() if k not in ("wall_s", "bag_kept", "bag")}
        b = {k: v for k, v in runs_some[rid].items() if k not in ("wall_s", "bag_kept", "bag")}
        assert a == b, rid
    assert everything["population"]["statistics"] == some["population"]["statistics"]


def test_a_tasks_records_go_into_one_file_that_a_rerun_of_the_task_takes(tmp_path, monkeypatch):
    import hdd_bench.campaigns.population.store_tasks as store_tasks
    pop = load_population(population_file(tmp_path, "none"))
    cfgs = [r for r in pop.runs if r.controller_set == "fb"][:3]
    out = tmp_path / "out"
    first = store_tasks.run_tasks(cfgs, str(out), "direct", summary_threshold_m=pop.spec.threshold_m, bags=set())
    assert len(list((out / "records").glob("*.json"))) == 1                # one file for the task's three runs
    written = read_records(out)
    assert sorted(written) == sorted(c.run_id for c in cfgs)
    assert [written[r["run_id"]]["summary"] for r in first] == [r["summary"] for r in first]
    assert all("record" not in r for r in first)
    # Dask rerunning the task after its result was lost with its worker: the file is its result
    monkeypatch.setattr(store_tasks, "run_task_at", lambda *a, **k: pytest.fail("a run ran again"))
    again = store_tasks.run_tasks(cfgs, str(out), "direct", summary_threshold_m=pop.spec.threshold_m, bags=set())
    assert [r["summary"] for r in again] == [r["summary"] for r in first] and all(r["reused"] for r in again)
    # a task of only some of those runs (another grouping) has a file of its own, not that one
    from hdd_bench.campaigns.population.records import read_task_records
    assert read_task_records(out, [c.run_id for c in cfgs[:2]]) == {}
    assert sorted(read_task_records(out, [c.run_id for c in cfgs])) == sorted(written)
    # a run recorded again later (resumed after it failed, in a task of another grouping): the
    # latest record is the run's, whichever file's name sorts first
    rerun = {**written[cfgs[1].run_id], "status": "ok, again", "written": 0}
    (out / "records" / "0-first.json").write_text(json.dumps({"written": 4e9, "records": [rerun]}))
    assert read_records(out)[cfgs[1].run_id]["status"] == "ok, again"
    (out / "records" / "0-first.json").unlink()
    # a folder of an earlier version, one record a file, reads alike; a torn file gives nothing
    (out / "records" / "old@d009.json").write_text(json.dumps({**written[cfgs[0].run_id], "run_id": "old@d009"}))
    (out / "records" / "torn.json").write_text('{"records": [{"run_id": "x"')
    assert set(read_records(out)) == set(written) | {"old@d009"}


def test_records_resume_and_summarize_as_they_ran(tmp_path):
    f = population_file(tmp_path, "none")
    first = run_population(f, tmp_path / "out", quiet=True)
    assert not any(m["bag_kept"] for m in first["runs"].values())
    again = run_population(f, tmp_path / "out", quiet=True, resume=True)
    ok = [rid for rid, m in first["runs"].items() if m["status"] == "ok"]
    assert ok and not set(ok) & set(again["population"]["runs_this_invocation"])
    assert first["runs"].keys() == again["runs"].keys()
    for rid in first["runs"]:       # the failed ones ran again, the same
        assert {k: v for k, v in first["runs"][rid].items() if k != "wall_s"} == \
            {k: v for k, v in again["runs"][rid].items() if k != "wall_s"}
    assert first["population"]["statistics"] == again["population"]["statistics"]
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["population"]["keep_bags"] == []



def test_drives_that_share_the_observers_inputs_share_its_design(tmp_path, monkeypatch):
    import hdd_controllers.designs as designs
    calls = []
    real = designs.observer_design
    monkeypatch.setattr(designs, "observer_design", lambda params: calls.append(1) or real(params))
    f = tmp_path / "accels.yaml"      # the drives differ in their accelerometers only, then in a plant key
    f.write_text(POP.format(keep="none").replace("drive_plant.actuator.l_gy: {normal: [0.096e-3, 0.1e-3]}\n", "")
                 .replace("    drive_plant.actuator.k_h: {relative: 0.1}\n", "")
                 .replace("controllers: [fb, fxlms]", "controllers: [fb, dobrobust]").replace("profiles: [random, shock]",
                                                                                           "profiles: [random]"))
    pop = load_population(f)
    assert len(calls) == 1            # three drives, one design
    pf = read_population(f)
    for cfg in pop.runs:              # the same parameters as each drive's own design
        own = build_run(cfg.profile, cfg.controller_set, drive=pf.drive, bench=pf.bench, run_id=cfg.run_id,
                        layers=pf.layers({}, cfg.run_id.split("@")[1], pop.drives[cfg.run_id.split("@")[1]]))
        assert own.to_json()["config_hash"] == cfg.to_json()["config_hash"]
    calls.clear()
    load_population(write_varied(tmp_path))
    assert len(calls) == 3            # every drive's plant differs: each its own design


def write_varied(tmp_path):
    f = tmp_path / "plants.yaml"
    f.write_text(POP.format(keep="none").replace("controllers: [fb, fxlms]", "controllers: [dobrobust]")
                 .replace("profiles: [random, shock]", "profiles: [random]"))
    return f


def test_bagless_tasks_span_drives_each_drives_runs_in_order():
    from types import SimpleNamespace

    from hdd_bench.campaigns.population.cluster import MAX_BAGLESS_RUNS_PER_TASK, task_groups
    runs = [SimpleNamespace(run_id=f"{p}@d{d:04d}") for d in range(1000) for p in ("train_fxlmsad", "random_fb",
                                                                                  "random_fxlms")]
    groups = task_groups(runs, 2, span_drives=True)
    assert [r for g in groups for r in g] == runs                      # every run once, in order
    assert max(map(len, groups)) == MAX_BAGLESS_RUNS_PER_TASK
    assert len(task_groups(runs[:60], 2, span_drives=True)) == 15      # 8 tasks a thread where runs allow: 4 runs a task
    given = task_groups(runs, 2, runs_per_task=50, span_drives=True)   # a size given is each task's
    assert [len(g) for g in given] == [50] * 60 and [r for g in given for r in g] == runs


@pytest.mark.parametrize("n, slots", [(3000, 2), (20000, 2), (3000, 8), (301, 1)])
def test_the_last_bagless_tasks_are_smaller_so_the_workers_end_together(n, slots):
    from types import SimpleNamespace

    from hdd_bench.campaigns.population.cluster import MIN_TAIL_RUNS_PER_TASK, task_groups
    runs = [SimpleNamespace(run_id=f"random_fb@d{d:05d}") for d in range(n)]
    sizes = [len(g) for g in task_groups(runs, slots, span_drives=True)]
    assert sum(sizes) == n and sizes == sorted(sizes, reverse=True)
    # a task takes at most a (2 slots)-th of the runs left from it, or the smallest size: when the
    # last one starts, every other thread is at most one small task from its end
    left = n - np.cumsum([0] + sizes[:-1])
    assert all(k <= max(MIN_TAIL_RUNS_PER_TASK, -(-r // (2 * slots))) for k, r in zip(sizes, left))
    assert sizes[-1] <= MIN_TAIL_RUNS_PER_TASK < sizes[0]
    assert len(sizes) <= -(-n // sizes[0]) + 2 * slots * 4      # a few more tasks than untapered, not many
