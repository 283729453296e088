"""Drive populations: seeded draws, the off-track statistics against a closed form, the same
results serially and on a 2-worker Dask LocalCluster, failed drives recorded and left out."""
import json

import numpy as np
import pytest

from hdd_bench.bags.reader import read_run_bag
from hdd_bench.campaigns.population import run_population
from hdd_bench.campaigns.population.statistics import off_track
from hdd_bench.plans.population_spec import PopulationSpec, draw_drive, load_population
from hdd_common.params import ConfigError

SMALL = """campaign: pop_test
defaults: {{drive: rigid_once, bench: {{duration_s: {duration}, settle_s: 0.01, seed: 3}}}}
population:
  drives: {drives}
  seed: 11
  vary:
    drive_plant.actuator.l_gy: {{normal: [0.096e-3, 0.1e-3]}}
    drive_plant.actuator.k_h: {{relative: 0.1}}
    accel_pair.gain_error_a: {{uniform: [-0.02, 0.02]}}
  profiles: [random]
  controllers: {controllers}
{extra}"""


def write(tmp_path, drives=2, duration=0.05, controllers="[fb, iir]", extra=""):
    f = tmp_path / "pop.yaml"
    f.write_text(SMALL.format(drives=drives, duration=duration, controllers=controllers, extra=extra))
    return f


def spec(**kw):
    base = dict(drives=3, seed=5, vary={"drive_plant.a": {"normal": [1.0, 0.1]}, "drive_plant.b": {"relative": 0.2},
                                        "accel_pair.c": {"uniform": [-1.0, 1.0]}},
                fixed={}, profiles=["random"], controllers=["fb"], nominal={"drive_plant": {"b": 10.0}})
    base.update(kw)
    return PopulationSpec(**base)


def test_a_drive_draws_from_its_seed_and_index_only():
    assert draw_drive(spec(drives=3), 2) == draw_drive(spec(drives=50), 2)
    assert draw_drive(spec(), 1) != draw_drive(spec(), 2)
    assert draw_drive(spec(), 1) != draw_drive(spec(seed=6), 1)


def test_the_draws_follow_their_distributions():
    s = spec(drives=4000)
    d = [draw_drive(s, i) for i in range(4000)]
    a = np.array([x["drive_plant"]["a"] for x in d])
    b = np.array([x["drive_plant"]["b"] for x in d])
    c = np.array([x["accel_pair"]["c"] for x in d])
    n = a.size
    assert abs(a.mean() - 1.0) < 4 * 0.1 / np.sqrt(n) and abs(a.std() - 0.1) < 0.01
    assert abs(b.mean() - 10.0) < 4 * 2.0 / np.sqrt(n) and abs(b.std() - 2.0) < 0.2     # relative 20 % of 10
    assert c.min() >= -1.0 and c.max() <= 1.0 and abs(c.std() - 2 / np.sqrt(12)) < 0.03


def test_off_track_time_and_events_match_a_sine():
    # |A sin| exceeds T for 1 - (2/pi) asin(T/A) of the time, in two excursions per period
    amp, thr, periods, per = 2.0, 1.2, 50, 4000
    t = np.arange(periods * per) / per
    frac, events = off_track(amp * np.sin(2 * np.pi * t + 0.1), thr)
    assert frac == pytest.approx(1 - 2 / np.pi * np.arcsin(thr / amp), abs=1e-3)
    assert events == 2 * periods
    assert off_track(np.zeros(10), thr) == (0.0, 0)


def test_a_drive_s_runs_go_to_dask_in_tasks_of_consecutive_runs_training_first(tmp_path):
    from types import SimpleNamespace

    from hdd_bench.campaigns.population.cluster import task_groups, task_key
    runs = [SimpleNamespace(run_id=f"{p}@d{d:03d}") for d in range(2) for p in ("train_fxlmsad", "random_fb",
                                                                               "random_iir", "random_fxlms")]
    by_id = lambda groups: [[r.run_id for r in g] for g in groups]
    # 8 runs on 2 worker threads: one run a task keeps 8 tasks per thread within reach
    assert by_id(task_groups(runs, 2)) == [[r.run_id] for r in runs]
    assert by_id(task_groups(runs, 2, runs_per_task=3)) == [
        ["train_fxlmsad@d000", "random_fb@d000", "random_iir@d000"], ["random_fxlms@d000"],
        ["train_fxlmsad@d001", "random_fb@d001", "random_iir@d001"], ["random_fxlms@d001"]]
    # 64 drives of 4 runs on 2 threads: ceil(256 / 16) = 16 runs a task, at most 8, and a task is one drive's
    many = [SimpleNamespace(run_id=f"{p}@d{d:03d}") for d in range(64) for p in ("train_fxlmsad", "random_fb",
                                                                                "random_iir", "random_fxlms")]
    groups = task_groups(many, 2)
    assert len(groups) == 64 and all(len({g_r.run_id.split("@")[1] for g_r in g}) == 1 and len(g) == 4 for g in groups)
    assert task_key(groups[0]) == "runs-train_fxlmsad@d000..random_fxlms@d000"
    assert task_key(groups[0][:1]) == "run-train_fxlmsad@d000"
    with pytest.raises(ConfigError, match=r"runs_per_task \(--runs-per-task\) = 0: .*1 or more"):
        task_groups(runs, 2, runs_per_task=0)
    # refused before anything runs or is written
    with pytest.raises(ConfigError, match="--runs-per-task"):
        run_population(write(tmp_path), tmp_path / "out", workers=2, runs_per_task=0)
    assert not (tmp_path / "out").exists()


def test_a_worker_death_names_the_run_it_ran_those_it_had_finished_and_those_it_had_not_started():
    from hdd_bench.campaigns.population.deaths import worker_deaths
    events = [(10.0, {"action": "remove-worker", "worker": "tcp://w1", "expected": False,
                      "processing-tasks": ["runs-a..c", "run-d"], "lost-computed-tasks": []}),
              (11.0, {"action": "remove-worker", "worker": "tcp://w2", "expected": True, "processing-tasks": ["run-e"]}),
              (12.0, {"action": "add-worker", "worker": "tcp://w3"})]
    attempts = [{"run_id": "b", "worker": "tcp://w1", "pid": 7}, {"run_id": "e", "worker": "tcp://w2", "pid": 8}]
    (death,) = worker_deaths(events, attempts, {"runs-a..c": ["a", "b", "c"], "run-d": ["d"]},
                             [{"run_id": "a", "reused": True}, {"run_id": "c"}, {"run_id": "d"}])
    assert death == {"worker": "tcp://w1", "pid": 7, "detected": 10.0, "running": ["b"], "finished": ["a"],
                     "queued": ["c", "d"], "results_lost_and_recomputed": []}
    # without the task map, a key run-<id> is that one run
    assert worker_deaths(events, attempts)[0]["queued"] == ["d"]


def test_a_bad_distribution_is_refused_with_its_key(tmp_path):
    f = write(tmp_path)
    f.write_text(f.read_text().replace("{relative: 0.1}", "{lognormal: 0.1}"))
    with pytest.raises(ConfigError, match="drive_plant.actuator.k_h.*normal: \\[mean, sd\\]"):
        load_population(f)
    f = write(tmp_path)
    f.write_text(f.read_text().replace("actuator.k_h", "actuator.k_hh"))
    with pytest.raises(ConfigError, match="actuator.k_hh is not a parameter"):
        load_population(f)


def _without_wall_times(summary: dict) -> dict:
    s = json.loads(json.dumps(summary))
    s.pop("wall_s")
    for m in s["runs"].values():
        m.pop("wall_s", None)
    return s


def test_serial_and_a_two_worker_cluster_give_the_same_population(tmp_path):
    f = write(tmp_path, drives=2, controllers="[fb, iir, fxlms]")
    serial = run_population(f, tmp_path / "serial", workers=1, quiet=True)
    cluster = run_population(f, tmp_path / "cluster", workers=2, quiet=True)
    assert _without_wall_times(serial) == _without_wall_times(cluster)
    # two runs a task: each drive's [train, fb] then [iir, fxlms], which waits for the training's task
    chunked = run_population(f, tmp_path / "chunked", workers=2, quiet=True, runs_per_task=2)
    assert _without_wall_times(serial) == _without_wall_times(chunked)
    st = serial["population"]["statistics"]["drives"]
    assert set(st) == {"random_fb", "random_iir", "random_fxlms"} and st["random_fb"]["drives"] == 2
    # the IIR was designed once, on the nominal drive; the FxLMS trained on each drive
    bags = [read_run_bag(tmp_path / "serial" / f"random_{c}@d00{i}") for c in ("iir", "fxlms") for i in range(2)]
    iir = [b.config["params"]["iir_ff"]["b"] for b in bags[:2]]
    assert iir[0] == iir[1]
    assert not np.array_equal(bags[2].weights[-1], bags[3].weights[-1])
    assert bags[2].config["params"]["drive_plant"]["actuator.l_gy"] != bags[3].config["params"]["drive_plant"]["actuator.l_gy"]
    assert (tmp_path / "serial" / "population.md").exists()


def test_a_refused_drive_is_recorded_and_left_out_of_the_statistics(tmp_path):
    extra = "  sweep: {key: servo.gain_scale, values: [2.0, 40.0], controllers: [fb]}\n"
    f = write(tmp_path, drives=1, controllers="[fb]", extra=extra)
    summary = run_population(f, tmp_path / "out", workers=1, quiet=True)
    sweep = summary["population"]["statistics"]["sweep"]["random_fb"]
    assert sweep["drives"] == 1 and sweep["failed"] == 1
    (failed,) = sweep["failed_runs"]
    assert failed["run"] == "random_fb@s001" and "unstable" in failed["status"]
    assert summary["runs"]["random_fb@s001"]["status"].startswith("failed: not run:")


def test_graph_mode_runs_on_two_workers_take_their_own_domains_and_agree_with_direct(tmp_path):
    f = write(tmp_path, drives=2, duration=0.03, controllers="[fb, iir]")
    graph = run_population(f, tmp_path / "single", mode="single", workers=2, quiet=True)
    direct = run_population(f, tmp_path / "direct", workers=1, quiet=True)
    assert graph["population"]["statistics"] == direct["population"]["statistics"]
    domains = {read_run_bag(tmp_path / "single" / rid, topics=set()).status["ros_domain_id"] for rid in graph["runs"]}
    assert len(domains) >= 2       # each worker's bench claimed its own


# ---- a worker killed mid-run; --resume -------------------------------------------------------

def _slow_down_this_worker():
    """On a worker: 500-sample blocks (one bag chunk each), 40 ms apiece, so a run is in progress
    long enough to be killed after some of its chunks are on disk.  A restarted worker is not slowed."""
    import time as _time

    from hdd_bench.run import direct

    if getattr(direct, "_slowed", False):
        return
    block = direct.next_block

    def slow(*args, **kw):
        _time.sleep(0.04)
        return block(*args, **kw)
    direct.DIRECT_BLOCK, direct.next_block, direct._slowed = 500, slow, True


def _kill_one_mid_run(out, pids, killed: dict, stop, runs=None):
    """SIGKILL the worker of the first attempt (of one of ``runs``, if given) with two chunks
    (>= 1000 samples) on disk and no finished bag yet; ``killed`` gets its attempt.json and the time."""
    import os
    import signal
    import time
    while not stop.is_set():
        for a in sorted((out / ".attempts").glob("*/attempt.json")):
            try:
                info = json.loads(a.read_text())
            except (OSError, ValueError):
                continue
            mcap = sorted((a.parent / info["run_id"]).glob("*.mcap"))
            if info["pid"] in pids and (runs is None or info["run_id"] in runs) and mcap \
                    and mcap[0].stat().st_size > 700_000 and not (a.parent / info["run_id"] / "metadata.yaml").exists():
                os.kill(info["pid"], signal.SIGKILL)
                killed.update(info, t=time.time())
                return
        time.sleep(0.005)


@pytest.mark.parametrize("allowed_failures", [3, 0], ids=["rerun", "no-rerun"])
def test_a_worker_killed_mid_run_leaves_every_run_once_and_no_partial_bag_counted(tmp_path, allowed_failures):
    """Dask's default (3): the run is rerun on another worker and ends ok; 0: it is recorded as
    failed, naming the worker that died."""
    import os
    import sys
    import threading

    import cloudpickle
    import dask
    from dask.distributed import Client, LocalCluster

    f = write(tmp_path, drives=4, duration=0.3, controllers="[fb]")
    samples = {r.run_id: r.samples for r in load_population(f).runs}
    out = tmp_path / "out"
    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    with dask.config.set({"distributed.scheduler.allowed-failures": allowed_failures}), \
            LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None,
                      silence_logs=40) as cluster, Client(cluster) as client:
        assert all(a.startswith("tcp://127.0.0.1:") for a in client.scheduler_info()["workers"])
        client.run(_slow_down_this_worker)
        pids = set(client.run(os.getpid).values())
        killed, stop = {}, threading.Event()
        watcher = threading.Thread(target=_kill_one_mid_run, args=(out, pids, killed, stop), daemon=True)
        watcher.start()
        try:
            summary = run_population(f, out, scheduler=cluster.scheduler_address, quiet=True)
        finally:
            stop.set()
            watcher.join(5)
    assert killed, "no run was caught in progress"
    rid = killed["run_id"]
    # every run exactly once; the killed attempt's bag was moved aside, not counted
    assert sorted(summary["runs"]) == sorted(samples)
    saved = json.loads((out / "summary.json").read_text())
    assert sorted(saved["runs"]) == sorted(samples)
    assert not (out / ".attempts").exists()
    for r, m in summary["runs"].items():
        if m["status"] == "ok":
            bag = read_run_bag(out / r)
            assert bag.status["status"] == "ok" and bag.signal("pes").size == samples[r] == bag.status["samples"]
        elif r == killed["run_id"]:
            assert allowed_failures == 0
            assert m["status"] == (f"failed: worker {killed['worker']} (pid {killed['pid']}) died while running it "
                                   "(Dask reran it 0 times)")
        else:      # Dask counts a run queued on the dying worker as failed too (it never started)
            assert allowed_failures == 0 and r in summary["population"]["worker_deaths"][0]["queued"]
            assert m["status"].startswith(f"failed: not run: worker {killed['worker']} (pid {killed['pid']}) "
                                          "died with it in its queue"), m["status"]
    assert (summary["runs"][killed["run_id"]]["status"] == "ok") == (allowed_failures > 0)
    pop = summary["population"]
    (attempt,) = [a for a in pop["interrupted_attempts"] if a["pid"] == killed["pid"]]
    assert attempt["run_id"] == rid and 0 < attempt["samples_kept"] < samples[rid]
    assert attempt["moved_to"] == f"{rid}.failed-1" and (out / attempt["moved_to"] / "metadata.yaml").exists()
    aside = read_run_bag(out / attempt["moved_to"])
    assert aside.status["status"].startswith("failed: the bench stopped while writing")
    assert aside.signal("pes").size == attempt["samples_kept"]
    (death,) = pop["worker_deaths"]
    assert death["pid"] == killed["pid"] and death["worker"] == killed["worker"] and death["running"] == [rid]
    assert summary["runs"][rid].get("interrupted_attempts") == 1
    assert f"interrupted attempt of {rid}" in (out / "population.md").read_text()
    detection = death["detected"] - killed["t"]
    print(f"\nkilled {rid} (pid {killed['pid']}) with {attempt['samples_kept']}/{samples[rid]} samples on disk; "
          f"recorded: {summary['runs'][rid]['status']}; queued on it: {death['queued']}; "
          f"Dask noticed after {detection * 1e3:.0f} ms")
    assert -0.5 < detection < 10


@pytest.mark.parametrize("allowed_failures", [3, 0], ids=["rerun", "no-rerun"])
def test_a_worker_killed_in_the_middle_of_a_task_of_three_runs_keeps_the_one_it_finished(tmp_path, allowed_failures):
    """A task runs three of a drive's runs; its worker is killed during the second.  The first
    run's bag is kept either way (a rerun of the task does not run it again); the second is rerun
    (Dask's default) or recorded as dying with its worker; the third, never started on that
    worker, runs in the rerun or is recorded as queued."""
    import os
    import sys
    import threading

    import cloudpickle
    import dask
    from dask.distributed import Client, LocalCluster

    from hdd_bench.campaigns.population.cluster import task_groups

    f = write(tmp_path, drives=2, duration=0.3, controllers="[fb, iir, dob]")
    runs = load_population(f).runs
    groups = task_groups(runs, 2, runs_per_task=3)
    assert [len(g) for g in groups] == [3, 3]
    second = {g[1].run_id: g for g in groups}          # the run to kill -> its task's runs
    out = tmp_path / "out"
    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    with dask.config.set({"distributed.scheduler.allowed-failures": allowed_failures}), \
            LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None,
                         silence_logs=40) as cluster, Client(cluster) as client:
        client.run(_slow_down_this_worker)
        pids = set(client.run(os.getpid).values())
        killed, stop = {}, threading.Event()
        watcher = threading.Thread(target=_kill_one_mid_run, args=(out, pids, killed, stop, set(second)), daemon=True)
        watcher.start()
        try:
            summary = run_population(f, out, scheduler=cluster.scheduler_address, quiet=True, runs_per_task=3)
        finally:
            stop.set()
            watcher.join(5)
    assert killed, "no second run of a task was caught in progress"
    first, mid, third = (r.run_id for r in second[killed["run_id"]])
    assert sorted(summary["runs"]) == sorted(r.run_id for r in runs)
    (death,) = summary["population"]["worker_deaths"]
    assert death["pid"] == killed["pid"] and death["running"] == [mid]
    assert first in death["finished"] and first not in death["queued"]
    # the first run finished before the kill: its bag is the one kept, written once
    assert summary["runs"][first]["status"] == "ok" and read_run_bag(out / first).status["status"] == "ok"
    assert not list(out.glob(f"{first}.failed-*"))
    assert (out / f"{mid}.failed-1" / "metadata.yaml").exists()
    if allowed_failures:
        assert all(m["status"] == "ok" for m in summary["runs"].values())
    else:
        who = f"{killed['worker']} (pid {killed['pid']})"
        assert summary["runs"][mid]["status"] == f"failed: worker {who} died while running it (Dask reran it 0 times)"
        assert third in death["queued"]
        assert summary["runs"][third]["status"].startswith(f"failed: not run: worker {who} died with it in its queue")
        assert read_run_bag(out / third, topics=set()).status["status"] == summary["runs"][third]["status"]


def test_resume_keeps_the_finished_runs_and_runs_only_the_rest(tmp_path):
    import shutil

    from hdd_bench.cli.commands import build_parser

    f = write(tmp_path, drives=3, duration=0.05, controllers="[fb]")
    out = tmp_path / "out"
    first = run_population(f, out, workers=1, quiet=True)
    ids = sorted(first["runs"])
    assert len(ids) == 3 and all(m["status"] == "ok" for m in first["runs"].values())
    mtimes = {r: (out / r / "metadata.yaml").stat().st_mtime_ns for r in ids}
    gone, cut = ids[0], ids[1]
    shutil.rmtree(out / gone)                              # a bag deleted
    (out / cut / "metadata.yaml").unlink()                 # a bag whose writer was killed
    with pytest.raises(ConfigError, match="--resume"):
        run_population(f, out, workers=1, quiet=True)
    args = build_parser().parse_args(["population", str(f), "--out", str(out), "--workers", "1", "--resume",
                                      "--quiet"])
    assert args.func(args) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["population"]["runs_this_invocation"] == sorted([gone, cut])
    assert sorted(summary["runs"]) == ids and all(m["status"] == "ok" for m in summary["runs"].values())
    assert (out / ids[2] / "metadata.yaml").stat().st_mtime_ns == mtimes[ids[2]]          # kept, not rerun
    for r in (gone, cut):
        assert (out / r / "metadata.yaml").stat().st_mtime_ns > mtimes[r]
        assert read_run_bag(out / r).status["status"] == "ok"
    assert (out / f"{cut}.failed-1").is_dir() and f"{cut}.failed-1" not in summary["runs"]
    # the statistics cover every drive again, and the rerun is the same run
    assert summary["population"]["statistics"] == first["population"]["statistics"]


def test_worst_means_worse_and_a_refused_drive_is_a_lost_drive(monkeypatch, tmp_path):
    """For a reduction the worst drive is the one with the smallest reduction; PES and time off
    track are worst where largest. The yield counts every drawn drive: a drive whose observer was
    refused as unstable is lost, not left out."""
    import hdd_bench.bags as bags
    from hdd_bench.campaigns.population.statistics import population_statistics
    from hdd_bench.plans.population_spec import PopulationSpec

    class Bag:          # a quiet drive: no off-track event (the statistics read only the PES)
        ts = 5e-5
        config = {"params": {"bench": {"settle_s": 0.0}}}

        def signal(self, name):
            return np.zeros(100)
    monkeypatch.setattr(bags, "read_run_bag", lambda *a, **k: Bag())
    runs = {f"random_dob@d00{i}": {"status": "ok", "profile": "random", "pes_rms_um": rms, "reduction_pct": red}
            for i, (rms, red) in enumerate([(0.5, 52.0), (0.9, 20.0), (0.6, 40.0)])}
    runs.update({f"random_dob@d00{i}": {"status": "failed: the linearized loop is unstable", "profile": "random"}
                 for i in range(3, 8)})
    spec = PopulationSpec(drives=8, seed=1, vary={}, fixed={}, profiles=["random"], controllers=["dob"])
    s = population_statistics(runs, tmp_path, spec)["drives"]["random_dob"]
    assert s["reduction_pct"]["worst"] == 20.0 and s["reduction_pct"]["best"] == 52.0
    assert s["pes_rms_um"]["worst"] == 0.9 and s["pes_rms_um"]["best"] == 0.5
    assert s["drives"] == 3 and s["failed"] == 5
    assert s["yield"] == pytest.approx(3 / 8)     # every clean drive over every drawn drive


def test_the_summary_the_workers_keep_is_the_summary_read_from_disk(tmp_path):
    """The workers summarize their runs from what their writers kept; the main process reading
    every bag itself gives the same summary.json runs and statistics."""
    from hdd_bench.campaigns.population.cluster import execute
    from hdd_bench.campaigns.population.statistics import summarize_population
    pop = load_population(write(tmp_path, drives=2, controllers="[fb, fxlms]"))
    out = tmp_path / "out"
    results = execute(pop.runs, out, "direct", 1, summary_threshold_m=pop.spec.threshold_m)
    assert all("summary" in r for r in results)
    ok = [r for r in results if r["status"] == "ok" and not r["run_id"].startswith("train_")]
    assert ok and all("off_track" in r["summary"] for r in ok)
    from_workers = summarize_population(out, pop.header, pop.spec, results)
    from_disk = summarize_population(out, pop.header, pop.spec, [])
    assert json.dumps(from_workers, sort_keys=True) == json.dumps(from_disk, sort_keys=True)


def test_a_task_says_where_its_time_went(tmp_path):
    from hdd_bench.campaigns.population.tasks import run_task
    pop = load_population(write(tmp_path, drives=1, controllers="[fb]"))
    r = run_task(pop.runs[0], str(tmp_path / "out"), "direct", summary_threshold_m=pop.spec.threshold_m)
    assert r["status"] == "ok" and r["samples"] == pop.runs[0].samples
    assert set(r["timings"]) == {"config", "simulate", "write", "other", "summarize"}
    # the phases are consecutive stretches of the task: they add up to its wall time
    assert sum(r["timings"].values()) == pytest.approx(r["wall_s"], rel=0.01, abs=1e-3)
    assert r["cpu_s"] > 0 and r["pid"] > 0
    # the status it returns without reading the bag back is the bag's
    assert read_run_bag(tmp_path / "out" / r["run_id"], topics=set()).status["status"] == r["status"]


def test_an_attempt_that_finishes_second_is_moved_aside_and_the_first_bag_kept(tmp_path, monkeypatch, capsys):
    """Two attempts of one run (Dask can start a task again while the first still runs): the one
    that renames its bag into place second finds the run's bag there, keeps it, and moves its own
    beside it as ``<run id>.failed-N``."""
    import os
    import shutil
    from pathlib import Path

    from hdd_bench.campaigns.population.tasks import run_task
    pop = load_population(write(tmp_path, drives=1, controllers="[fb]"))
    cfg, out = pop.runs[0], tmp_path / "out"
    (out / f"{cfg.run_id}.failed-1").mkdir(parents=True)         # taken: the next free number is 2
    rename = os.rename

    def first_attempt_lands_first(src, dst):
        if Path(dst) == out / cfg.run_id and not Path(dst).exists():
            shutil.copytree(src, dst)          # the other attempt's bag, finished a moment before
        rename(src, dst)
    monkeypatch.setattr(os, "rename", first_attempt_lands_first)
    r = run_task(cfg, str(out), "direct")
    assert r["status"] == "ok" and r["reused"] is True
    assert read_run_bag(out / cfg.run_id).status["status"] == "ok"
    assert read_run_bag(out / f"{cfg.run_id}.failed-2").status["status"] == "ok"
    assert not list((out / ".attempts").iterdir())
    assert f"another attempt finished first; this one is {out / f'{cfg.run_id}.failed-2'}" in capsys.readouterr().err


def test_the_population_figure_is_drawn_when_a_set_has_no_finished_run(tmp_path, monkeypatch):
    """A set whose every run failed is left out of the box plot (the table says so); with no set
    left, the plot says that no run finished; the others' boxes are their drives' PES RMS."""
    import matplotlib.image

    import hdd_bench.reports.population_report as pr
    failed = {"drives": 2, "controller_set": "dob",
              "per_drive": {"d0": {"pes_rms_um": None, "reduction_pct": None},
                            "d1": {"pes_rms_um": None, "reduction_pct": None}}}
    ok = {"drives": 2, "controller_set": "fb",
          "per_drive": {"d0": {"pes_rms_um": 1.1, "reduction_pct": None}, "d1": {"pes_rms_um": 1.3, "reduction_pct": None}}}
    save, drawn = pr.save_figure, []
    monkeypatch.setattr(pr, "save_figure", lambda fig, path: drawn.append(fig) or save(fig, path))
    pr.box_and_histograms({"dob": failed}, tmp_path / "none.png")
    boxes = drawn[-1].axes[0]
    assert [t.get_text() for t in boxes.texts] == ["no run finished"] and not boxes.lines
    png = pr.box_and_histograms({"dob": failed, "fb": ok}, tmp_path / "box.png")
    boxes = drawn[-1].axes[0]
    assert [t.get_text() for t in boxes.get_xticklabels()] == ["fb"] and not boxes.texts
    # the box's median line is at the median of the two finished drives
    assert any(len(line.get_ydata()) == 2 and np.allclose(line.get_ydata(), 1.2) for line in boxes.lines)
    height, width = matplotlib.image.imread(png).shape[:2]
    assert (width, height) == (round(11 * 110), round(4.2 * 110))      # the figure's size at the report's dpi


def test_the_metrics_from_the_topics_a_summary_reads_are_the_metrics_of_the_whole_bag(tmp_path):
    """run_summary reads only analysis.metric_topics(), or what the writer kept of METRIC_SIGNALS;
    every metric of a sine, a stepped sine injected at the actuator, a sweep and an adapting FxLMS
    run is what the whole bag gives."""
    from hdd_bench.analysis.metrics import METRIC_SIGNALS, analyze_run, metric_topics
    from hdd_bench.run.build import build_run
    from hdd_bench.run.direct import run_direct
    seen = set()
    for profile, cset, layers in (("sine100", "fb", []), ("inputfr", "fb", []), ("sweep", "dob", []),
                                  ("random", "fxlms", [("t", {"fxlms_ff": {"mode": "adapt"}})])):
        cfg = build_run(profile, cset, bench={"duration_s": 0.3, "settle_s": 0.05}, layers=layers)
        res = run_direct(cfg, tmp_path / cfg.run_id, keep=METRIC_SIGNALS)
        whole = analyze_run(read_run_bag(tmp_path / cfg.run_id))
        part = analyze_run(read_run_bag(tmp_path / cfg.run_id, topics=metric_topics()))
        assert json.dumps(part, sort_keys=True) == json.dumps(whole, sort_keys=True), profile
        # what the writer kept of the metrics' signals, never read from the file, gives them too
        assert json.dumps(analyze_run(res.kept), sort_keys=True) == json.dumps(whole, sort_keys=True), profile
        assert whole["pes_rms_um"] > 0
        seen |= set(whole)
    assert {"pes_amp_um", "pes_per_v_um", "pes_per_g_um", "fxlms_weights"} <= seen     # every branch ran
