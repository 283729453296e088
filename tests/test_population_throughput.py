"""What makes a population's runs cheap changes none of their numbers: runs planned in the main
process and built where they run are the runs built there, the fixed blocks' designs made once
and copied give the samples fresh ones give, the run watch's quick checks agree with the sample
by sample ones; ``hdd-bench report`` on a population's folder reads its records; a second
population on a store prefix another holds is refused; a task builds its runs ahead, in order, and
runs them together as each alone."""
import json
import os
import pickle

import numpy as np
import pytest

from hdd_bench.campaigns.population import run_population
from hdd_bench.plans import PlannedRun, load_population, plan_population

POP = """campaign: throughput_test
defaults: {{drive: rigid_once, bench: {{duration_s: 0.05, settle_s: 0.01, seed: 3}}}}
population:
  drives: 3
  seed: 11
  vary:
    drive_plant.actuator.l_gy: {{normal: [0.096e-3, 0.1e-3]}}
    drive_plant.actuator.k_h: {{relative: 0.1}}
  profiles: [random]
  controllers: [fb, fxlms, dobrobust]
  sweep: {{key: servo.gain_scale, values: [2.0, 40.0], controllers: [fb]}}
  keep_bags: {keep}
"""


def population_file(tmp_path, keep="none"):
    f = tmp_path / "pop.yaml"
    f.write_text(POP.format(keep=keep))
    return f


def without_wall_times(summary: dict) -> dict:
    runs = {rid: {k: v for k, v in m.items() if k not in ("wall_s",)} for rid, m in summary["runs"].items()}
    pop = {k: v for k, v in summary["population"].items() if k != "interrupted_attempts"}
    return {"runs": runs, "population": pop}


def test_a_planned_run_built_elsewhere_is_the_run_built_here(tmp_path):
    f = population_file(tmp_path)
    built = load_population(f)
    planned = plan_population(f)
    assert all(isinstance(r, PlannedRun) for r in planned.runs) and not planned.refused
    # what a task carries: the plan once, and each run's drive, profile and set
    shipped = pickle.loads(pickle.dumps(planned.runs))
    here = {c.run_id: c.to_json() for c in built.runs}
    refused = {rid for rid, *_ in built.refused}
    assert refused == {"random_fb@s001"}          # the servo's gain scaled 40 times: unstable
    for r in shipped:
        if r.run_id in refused:
            with pytest.raises(Exception, match="unstable"):
                r.build()
            continue
        assert r.build().to_json() == here[r.run_id]
    assert [r.run_id for r in planned.runs if r.run_id not in refused] == [c.run_id for c in built.runs]


def test_a_bagless_population_is_the_same_serially_and_on_two_workers_its_refused_drive_recorded(tmp_path):
    f = population_file(tmp_path, "none")
    serial = run_population(f, tmp_path / "serial", workers=1, quiet=True)
    cluster = run_population(f, tmp_path / "cluster", workers=2, quiet=True)
    assert without_wall_times(serial) == without_wall_times(cluster)
    st = serial["population"]["statistics"]
    assert st["sweep"]["random_fb"]["failed"] == 1 and st["drives"]["random_dobrobust"]["drives"] == 3
    # the refused run has the bag saying why (built in the worker), and did not run
    assert serial["runs"]["random_fb@s001"]["status"].startswith("failed: not run: run random_fb@s001:")
    assert (tmp_path / "cluster" / "random_fb@s001" / "metadata.yaml").exists()
    assert "random_fb@s001" not in serial["population"]["runs_this_invocation"]
    # each run that kept no bag has exactly one record, in one of the files its tasks wrote
    from hdd_bench.campaigns.population.records import parse_records
    files = sorted((tmp_path / "cluster" / "records").glob("*.json"))
    records = sorted(r["run_id"] for f in files for r in parse_records(f.read_text()))
    assert records == sorted(rid for rid, m in cluster["runs"].items() if not m["bag_kept"])


def test_fixed_blocks_made_once_give_the_samples_of_fresh_ones(tmp_path):
    from hdd_bench.run import build_run, run_direct
    from hdd_bench.run.direct import FixedBlocks
    cfg = build_run("random", "dobrobust", bench={"duration_s": 0.05, "settle_s": 0.0})
    FixedBlocks._built.clear()
    FixedBlocks.hits = FixedBlocks.misses = 0
    first = run_direct(cfg, tmp_path / "a", keep=frozenset({"pes", "u_cmd", "accel_a"}), write_bag=False).kept
    assert FixedBlocks.misses == 3 and FixedBlocks.hits == 0
    second = run_direct(cfg, tmp_path / "b", keep=frozenset({"pes", "u_cmd", "accel_a"}), write_bag=False).kept
    assert FixedBlocks.hits == 3             # the same parameters: the designs copied, reset
    for s in ("pes", "u_cmd", "accel_a"):
        assert np.array_equal(first.signal(s), second.signal(s)), s
    # another seed is another noise stream: not the cached block
    other = build_run("random", "dobrobust", bench={"duration_s": 0.05, "settle_s": 0.0, "seed": 4})
    third = run_direct(other, tmp_path / "c", keep=frozenset({"pes"}), write_bag=False).kept
    assert not np.array_equal(first.signal("pes"), third.signal("pes"))


def test_the_build_s_checks_read_the_shared_templates_and_leave_the_runs_samples_alone(tmp_path):
    from hdd_bench.run import build_run, run_direct
    from hdd_bench.run.direct import FixedBlocks
    from hdd_plant.drive import DrivePlant
    keep = frozenset({"pes", "u_cmd", "accel_a", "accel_b"})
    FixedBlocks._built.clear()
    cfg = build_run("random", "dobrobust", bench={"duration_s": 0.05, "settle_s": 0.0})
    # the checks (the blocks' designs, the feedback loop's and the observer loop's poles) took
    # the templates: the plant's is the one kept, and the run copies it
    plant = FixedBlocks.template(DrivePlant, cfg.params["drive_plant"])
    assert FixedBlocks.template(DrivePlant, cfg.params["drive_plant"]) is plant
    after_checks = run_direct(cfg, tmp_path / "a", keep=keep, write_bag=False)
    FixedBlocks._built.clear()               # blocks built afresh for the same run
    fresh = run_direct(cfg, tmp_path / "b", keep=keep, write_bag=False)
    for s in keep:
        assert np.array_equal(after_checks.kept.signal(s), fresh.kept.signal(s)), s
    # the time in the fused loop is within the run's and counted for every block
    assert 0.0 < after_checks.loop_s < after_checks.wall_s


def test_a_fixed_block_s_key_tells_apart_what_its_design_would():
    import numpy as np

    from hdd_bench.run.direct import block_key
    from hdd_plant.drive import DrivePlant
    from hdd_shaker.shaker import Shaker
    base = {"a": 1.0, "b": [1.0, 2.0], "c": "x", "d": True, "e": 3}
    assert block_key(Shaker, base) == block_key(Shaker, dict(reversed(list(base.items()))))    # order: no matter
    assert block_key(Shaker, base) != block_key(DrivePlant, base)                              # another kind
    for key, other in [("a", 1), ("a", 1.0000000000000002), ("b", [1.0, 2.0, 3.0]), ("b", (1.0, 2.0)),
                       ("d", 1), ("e", 3.0), ("c", "y")]:
        assert block_key(Shaker, base) != block_key(Shaker, {**base, key: other}), (key, other)
    # values a tuple cannot hold: their JSON text, still equal for equal values
    nested = {**base, "b": [[1.0, 2.0], [3.0]]}
    assert block_key(Shaker, nested) == block_key(Shaker, {**nested, "b": [[1.0, 2.0], [3.0]]})
    assert block_key(Shaker, nested) != block_key(Shaker, {**nested, "b": [[1.0, 2.0], [4.0]]})
    assert isinstance(block_key(Shaker, {**base, "f": np.zeros(2)})[1], str)


def test_the_local_cluster_s_workers_keep_glibc_s_adaptive_malloc_and_single_thread_blas():
    from dask.distributed import Client

    from hdd_bench.campaigns import local_cluster

    def environment():
        import os
        return {k: os.environ.get(k) for k in ("MALLOC_TRIM_THRESHOLD_", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS")}
    with local_cluster(1) as cluster, Client(cluster) as client:
        (env,) = client.run(environment).values()
    # Dask's default MALLOC_TRIM_THRESHOLD_ turns glibc's adaptive mmap threshold off: a run's
    # block arrays are then mapped and faulted in afresh each time (11 % slower runs)
    assert env == {"MALLOC_TRIM_THRESHOLD_": os.environ.get("MALLOC_TRIM_THRESHOLD_"), "OMP_NUM_THREADS": "1",
                   "OPENBLAS_NUM_THREADS": "1"}


def test_the_local_cluster_s_workers_drop_only_a_closing_worker_s_failed_heartbeat():
    """A worker closing as its population's cluster closes may log its last heartbeat's failure,
    with tracebacks, on the bench's stderr: its filter drops that error then, and only then."""
    import logging
    from types import SimpleNamespace

    from dask.distributed import Client
    from distributed.core import Status

    from hdd_bench.campaigns import local_cluster
    from hdd_bench.campaigns.worker_logs import HEARTBEAT_FAILED, ClosingHeartbeatFilter

    def record(msg):
        return logging.LogRecord("distributed.worker", logging.ERROR, __file__, 1, msg, None, None)
    for status, kept in [(Status.running, True), (Status.paused, True), (Status.closing_gracefully, True),
                         (Status.closing, False), (Status.closed, False)]:
        f = ClosingHeartbeatFilter(SimpleNamespace(status=status))
        assert f.filter(record(HEARTBEAT_FAILED)) is kept, status
        assert f.filter(record("Unexpected exception during heartbeat. Closing worker.")), status

    def probe(dask_worker):
        import logging

        from hdd_bench.campaigns.worker_logs import HEARTBEAT_FAILED, ClosingHeartbeatFilter
        filters = [f for f in logging.getLogger("distributed.worker").filters if isinstance(f, ClosingHeartbeatFilter)]
        rec = logging.LogRecord("distributed.worker", logging.ERROR, __file__, 1, HEARTBEAT_FAILED, None, None)
        return [(f.worker is dask_worker, f.filter(rec)) for f in filters]
    with local_cluster(2) as cluster, Client(cluster) as client:
        seen = client.run(probe)
    # each worker has one filter, on itself, and keeps the error while it runs
    assert list(seen.values()) == [[(True, True)]] * 2, seen

def reference_watch(pes, u, limit, lo, hi):
    """The watch's verdict sample by sample: the first sample beyond the limit or not finite, and
    the samples of the command beyond the DAC's range by more than half a count."""
    for i, x in enumerate(pes):
        if not np.isfinite(x) or abs(x) > limit:
            return i, None
    return None, [bool(v < lo or v > hi) for v in u]


@pytest.mark.parametrize("case", ["quiet", "railed", "nan", "beyond", "short", "inf"])
def test_the_run_watch_s_quick_checks_agree_with_the_sample_by_sample_ones(case):
    from hdd_bench.run import build_run
    from hdd_bench.run.direct import RunWatch
    cfg = build_run("random", "fb", bench={"duration_s": 0.05, "settle_s": 0.0})
    rng = np.random.default_rng(7)
    n = 37 if case == "short" else 3000
    pes = rng.normal(0.0, 1e-8, n)
    watch = RunWatch(cfg)
    lo, hi = watch.dac.limits_v
    half = 0.5 * watch.dac.lsb_v
    u = rng.uniform(lo * 0.5, hi * 0.5, n)
    if case == "railed":
        u[100:200] = hi + 1.0
        u[2990:] = lo - 1.0
    if case == "nan":
        pes[1234] = np.nan
    if case == "beyond":
        pes[17] = 2 * watch.limit_m
    if case == "inf":
        pes[5] = -np.inf
    blocks = [(0, slice(0, n // 2)), (n // 2, slice(n // 2, n))]
    ref_watch_recent = np.zeros(0, dtype=bool)
    for k0, sl in blocks:
        status = watch.block({"pes": pes[sl], "u_cmd": u[sl]}, k0)
        bad, sat = reference_watch(pes[sl], u[sl], watch.limit_m, lo - half, hi + half)
        if bad is not None:
            assert status.startswith("failed: diverged") and watch.failed_at == k0 + bad
            return
        assert status == "ok"
        flags = np.concatenate([ref_watch_recent, np.array(sat, dtype=bool)])
        ref_watch_recent = flags[-(watch.window - 1):]
        assert np.array_equal(watch.recent, ref_watch_recent)
    assert watch.saturated == int(np.count_nonzero((u < lo - half) | (u > hi + half)))


def test_hdd_bench_report_on_a_population_folder_reads_its_records(tmp_path):
    from hdd_bench.cli.commands import build_parser
    f = population_file(tmp_path, "[failed, {worst: 1, best: 1, metric: pes_rms_um}]")
    out = tmp_path / "out"
    first = run_population(f, out, workers=1, quiet=True)
    assert (out / "records").is_dir() and any(not m["bag_kept"] for m in first["runs"].values())
    (out / "population.md").unlink()
    args = build_parser().parse_args(["report", str(out)])
    assert args.func(args) == 0
    again = json.loads((out / "summary.json").read_text())
    assert without_wall_times(again) == without_wall_times(first)
    assert {k: v for k, v in again.items() if k not in ("runs", "population", "wall_s")} == \
        {k: v for k, v in first.items() if k not in ("runs", "population", "wall_s")}
    assert (out / "population.md").exists()
    # every run but the refused one keeps no bag: the records alone are the population
    bare = tmp_path / "bare"
    f = population_file(tmp_path, "none")
    first = run_population(f, bare, workers=1, quiet=True)
    args = build_parser().parse_args(["report", str(bare)])
    assert args.func(args) == 0
    assert without_wall_times(json.loads((bare / "summary.json").read_text())) == without_wall_times(first)


def test_a_second_population_on_a_store_prefix_another_holds_is_refused(tmp_path):
    import socket

    from hdd_bench.bags import OutputStore, StoreError
    pytest.importorskip("fsspec")
    url = f"memory://bench-{os.getpid()}/pop"
    store = OutputStore(url)
    f = population_file(tmp_path, "none")
    with store.locked("population elsewhere.yaml"):
        with pytest.raises(StoreError, match=r"another bench is writing there \(population elsewhere.yaml, process "
                                             rf"{os.getpid()} on {socket.gethostname()}"):
            run_population(f, url, workers=1, quiet=True)
    assert not store.fs.exists(store.key("summary.json"))         # refused before anything was written
    # a holder of this host that is gone (killed): its lock is taken over, and released after
    store.put_text(".hdd-bench.store-lock", json.dumps({"host": socket.gethostname(), "pid": 2 ** 22 + 12345,
                                                        "what": "population killed.yaml", "token": "old"}))
    summary = run_population(f, url, workers=1, quiet=True)
    assert summary["population"]["statistics"]["drives"]["random_fb"]["drives"] == 3
    assert not store.fs.exists(store.key(".hdd-bench.store-lock"))
    # one of another host is not this host's to judge: refused
    store.put_text(".hdd-bench.store-lock", json.dumps({"host": "elsewhere", "pid": 1, "what": "population x.yaml",
                                                        "token": "theirs", "since": 0}))
    with pytest.raises(StoreError, match="on elsewhere, since .*remove memory://.*/.hdd-bench.store-lock"):
        run_population(f, url, workers=1, quiet=True, resume=True)


def test_a_task_builds_its_runs_ahead_then_runs_them_together_as_each_alone(tmp_path, monkeypatch):
    # the runs ahead are built stage by stage (each stage of every run before the next); a build
    # that raises is that run's entry in its place; the runs that keep no bag go through their
    # steps together (run_bagless), and each gives what it gives run alone, bit for bit
    from hdd_bench.campaigns.population import store_tasks, tasks
    pop = plan_population(population_file(tmp_path))
    runs = [r for r in pop.runs if r.controller_set in ("fb", "dobrobust")][:6]     # none loads a training run
    broken = runs[2].run_id
    events = []
    build_stages, run_bagless = PlannedRun.build_stages, tasks.run_bagless

    def traced_stages(self, reused=None):
        stages, stage = build_stages(self, reused), "build"
        while True:
            events.append((stage, self.run_id))
            if self.run_id == broken and stage == "design":
                raise RuntimeError("a bug in the design")
            try:
                stage = next(stages)
            except StopIteration as stop:
                return stop.value
            yield stage

    def traced_run(cfgs, *args, **kwargs):
        events.append(("run", *[c.run_id for c in cfgs]))
        return run_bagless(cfgs, *args, **kwargs)

    def rounds(ids):
        out = []
        for stage in ("build", "build", "stability", "design", "stability"):
            out += [(stage, i) for i in ids]
            ids = [i for i in ids if not (stage == "design" and i == broken)]
        return out
    monkeypatch.setattr(PlannedRun, "build_stages", traced_stages)
    monkeypatch.setattr(tasks, "run_bagless", traced_run)
    monkeypatch.setattr(store_tasks, "BUILD_AHEAD", 4)
    out = tmp_path / "out"
    out.mkdir()
    results = store_tasks.run_tasks(runs, str(out), "direct", summary_threshold_m=pop.spec.threshold_m,
                                    bags=set())
    ids = [r.run_id for r in runs]
    assert events == (rounds(ids[:4]) + [("run", *[i for i in ids[:4] if i != broken])]
                      + rounds(ids[4:]) + [("run", *ids[4:])])
    assert [r["run_id"] for r in results] == ids
    assert results[2] == {"run_id": broken, "raised": "RuntimeError: a bug in the design"}
    monkeypatch.undo()
    for planned, together in zip(runs, results):
        if planned.run_id == broken:
            continue
        alone = tasks.run_task(planned.build(), str(tmp_path / "alone"), "direct",
                               summary_threshold_m=pop.spec.threshold_m, bag=False)
        assert together["status"] == alone["status"] == "ok" and together["samples"] == alone["samples"] > 0
        assert together["config_hash"] == alone["config_hash"]
        strip = lambda summary: {**summary, "metrics": {k: v for k, v in summary["metrics"].items() if k != "wall_s"}}
        assert strip(together["summary"]) == strip(alone["summary"])
        assert together["wall_s"] > together["timings"]["simulate"] > together["loop_s"] > 0


def test_runs_built_stage_by_stage_are_the_runs_built_one_by_one(tmp_path):
    # every run of a population with a refused one and an FxLMS set (its pilot run in the design),
    # built together and one at a time: the same configuration, the same refusal
    from hdd_bench.campaigns.population.store_tasks import BuiltRun, build_planned_together
    planned = plan_population(population_file(tmp_path)).runs
    together = build_planned_together(planned)
    assert all(isinstance(b, BuiltRun) for b in together)
    for r, b in zip(planned, together):
        try:
            alone = r.build()
        except Exception as exc:
            assert b.built is None and b.refusal == f"failed: not run: {exc}" and "unstable" in b.refusal
            continue
        assert b.refusal is None and b.built.to_json() == alone.to_json()
        assert b.wall_s >= sum(b.timings.values()) * (1 - 1e-9) and b.timings["design"] > 0 < b.timings["stability"]


def test_drives_that_share_a_design_are_built_in_waves_and_reuse_it(tmp_path):
    # drives that differ in their accelerometers only share the observer's design: built together,
    # the first designs it and the others, each in a later wave, are given it (the same floats)
    from hdd_bench.campaigns.population.store_tasks import build_planned_together
    f = tmp_path / "accel.yaml"
    f.write_text(POP.format(keep="none").replace("drive_plant.actuator.l_gy: {normal: [0.096e-3, 0.1e-3]}",
                                                 "accel_pair.sensitivity_v_per_mps2: {relative: 0.05}")
                 .replace("    drive_plant.actuator.k_h: {relative: 0.1}\n", "")
                 .replace("  sweep: {key: servo.gain_scale, values: [2.0, 40.0], controllers: [fb]}\n", ""))
    planned = [r for r in plan_population(f).runs if r.controller_set == "dobrobust"]
    assert len(planned) == 3 and len({r.design_key() for r in planned}) == 1
    together = build_planned_together(planned)
    assert [b.designs["observer"] for b in together] == [False, True, True]
    for r, b in zip(planned, together):
        assert b.built.to_json() == r.build().to_json()


def test_the_collector_runs_with_the_populations_thresholds_within_and_as_before_after():
    import gc

    from hdd_bench.campaigns.population.collector import POPULATION_THRESHOLDS, population_collector
    before = gc.get_threshold()
    try:
        gc.set_threshold(700, 10, 10)
        with population_collector():
            assert gc.get_threshold() == POPULATION_THRESHOLDS
            gc.set_threshold(10 ** 6, 10, 10)          # a caller's higher threshold stays inside
            with population_collector():
                assert gc.get_threshold() == (10 ** 6, 10, 10)
        assert gc.get_threshold() == (700, 10, 10)
        with pytest.raises(RuntimeError), population_collector():
            raise RuntimeError("a run's bug")
        assert gc.get_threshold() == (700, 10, 10)
    finally:
        gc.set_threshold(*before)


def test_a_populations_tasks_and_its_execution_run_under_the_collectors_thresholds(tmp_path, monkeypatch):
    import gc
    from types import SimpleNamespace

    import hdd_bench.campaigns.population.cluster as cluster
    import hdd_bench.campaigns.population.store_tasks as store_tasks
    from hdd_bench.campaigns.population.collector import POPULATION_THRESHOLDS
    seen = []
    monkeypatch.setattr(store_tasks, "run_task_at", lambda cfg, *a, **k: seen.append(gc.get_threshold()) or
                        {"run_id": cfg.run_id, "status": "ok"})
    before = gc.get_threshold()
    runs = [SimpleNamespace(run_id=f"random_fb@d{d}") for d in range(3)]
    try:
        assert [r["run_id"] for r in store_tasks.run_tasks(runs, str(tmp_path))] == [r.run_id for r in runs]
        # a worker keeps them after its task: put back, the collections put off fell between tasks
        assert seen == [POPULATION_THRESHOLDS] * 3 and gc.get_threshold() == POPULATION_THRESHOLDS
    finally:
        gc.set_threshold(*before)
    # the main process too (a local cluster's scheduler is there), and as before after execute
    seen.clear()
    monkeypatch.setattr(cluster, "run_tasks", lambda cfgs, *a, **k: seen.append(gc.get_threshold()) or
                        [{"run_id": c.run_id, "status": "ok"} for c in cfgs])
    cluster.execute(runs, tmp_path, workers=1)
    assert seen == [POPULATION_THRESHOLDS] * 3 and gc.get_threshold() == before
