"""The benchmark's parts run and report consistent quantities (its speeds are never asserted)."""
import re
import subprocess
import sys
from pathlib import Path

import pytest

from hdd_bench.perf.benchmark import deliveries_per_sample, measure_floor, measure_mode


def test_direct_measurement_reports_what_it_wrote_and_read(tmp_path):
    row = measure_mode("direct", 0.02, tmp_path)
    assert row["samples"] == 400 and row["sim_s"] == 400 * 50e-6
    # the full node set records eight sample topics, plus the weights snapshots
    assert row["bag_messages"] >= 8 * 400
    assert row["rtf"] > 0 and row["analysis_msgs_per_s"] > 0 and row["peak_rss_mb"] > 0
    # its ceilings, taken in turn with it
    assert row["ceiling_rtf"] == min(row["disk_rtf"], row["simulation_rtf"]) > 0
    assert row["ratio_to_ceiling"] == row["rtf"] / row["ceiling_rtf"]
    assert len(row["rtf_runs"]) == len(row["simulation_rtf_runs"]) == len(row["ratio_to_ceiling_runs"]) == 1


def test_floor_ring_closes_once_per_sample():
    row = measure_floor("single", 50)
    # the full set's deliveries: table 2, PES 4, base 2, actuation 1, readings 2, servo 3, FxLMS 2, observer 2
    assert row["samples"] == 50 and row["messages_per_sample"] == len(deliveries_per_sample()) == 18
    assert row["us_per_sample"] > 0


def test_population_throughput_counts_its_runs():
    from hdd_bench.perf.benchmark import measure_population
    row = measure_population(1, drives=1, duration_s=0.06)
    assert row["runs"] == 4 and row["failed"] == 0 and row["runs_per_min"] > 0
    assert row["summarized_runs"] == 4 and row["end_to_end_runs_per_min"] <= row["runs_per_min"]
    # one worker (this process): its tasks' phases add up to its busy time, which is the runs' wall time
    w, = row["per_worker"]
    assert w["tasks"] == 4 and w["process_start_s"] is not None
    phases = sum(w[f"{k}_s"] for k in ("config", "simulate", "write", "summarize", "other"))
    assert phases == pytest.approx(w["busy_s"], rel=0.01)
    assert w["idle_s"] >= 0
    assert w["busy_s"] + w["idle_s"] == pytest.approx(row["wall_s"])
    if "disk_written_mb" in row:       # Linux, on a block device: at least the bags the runs wrote
        assert row["disk_written_mb"] >= 0.9 * row["bags_mb"] and 0 <= row["disk_busy_fraction"] <= 1.05


def test_a_population_with_compressed_bags_writes_them_compressed():
    """The benchmark's second population writes its bags with lz4: the same runs, and under half
    the bytes (a compressed bag is 0.41-0.43 of the plain one)."""
    from hdd_bench.perf.benchmark import measure_population
    plain = measure_population(1, drives=1, duration_s=0.06)
    lz4 = measure_population(1, drives=1, duration_s=0.06, compression="lz4")
    assert (plain["bag_compression"], lz4["bag_compression"]) == ("none", "lz4")
    assert lz4["runs"] == plain["runs"] == 4 and lz4["failed"] == 0 and lz4["summarized_runs"] == 4
    assert 0.2 * plain["bags_mb"] < lz4["bags_mb"] < 0.6 * plain["bags_mb"]
    assert lz4["bags_mb_per_s"] == pytest.approx(lz4["bags_mb"] / lz4["wall_s"])


def test_the_compressed_population_asks_its_children_for_compressed_bags(monkeypatch, capsys):
    import hdd_bench.perf.benchmark as bm
    asked = []

    def child(kind, mode, workers, *extra):
        asked.append((workers, extra))
        wall = 3.0 if workers == 1 else 2.0
        return {"workers": workers, "runs_per_min": 192 / wall * 60, "end_to_end_runs_per_min": 1000.0, "runs": 192,
                "wall_s": wall, "bags_mb": 1236.0, "main_cpu_s": 2.7, "sim_s_per_run": 1.0, "failed": 0,
                "cluster_start_s": 1.0, "bags_mb_per_s": 1236.0 / wall}
    monkeypatch.setattr(bm, "run_child", child)
    monkeypatch.setattr(bm, "measure_parallel_cpu", lambda: {"speedup": 1.9, "steal_fraction": 0.0})
    monkeypatch.setattr(bm, "measure_parallel_memory", lambda: {"speedup": 1.4, "steal_fraction": 0.0})
    monkeypatch.setattr(bm, "measure_disk", lambda folder, mb, repeats=1: 500.0)
    monkeypatch.setattr(bm, "measure_disk_writers", lambda folder, mb, writers, synced=True: 600.0)
    rows, sp = bm.measure_population_scaling(repeats=1, compression="lz4")
    assert asked == [(1, ("--bag-compression", "lz4")), (2, ("--bag-compression", "lz4"))]
    assert sp["bag_compression"] == "lz4" and sp["runs_per_min"] == pytest.approx(1.5)
    # one worker used 0.9 of a core: 2 cores allow 2.22x; the disk 600 MB/s over its 412 MB/s
    assert sp["ceiling_pairs"][0]["limit"] == "disk" and sp["ceiling_pairs"][0]["ceiling"] == pytest.approx(600 / 412)
    direct = {"mode": "direct", "sim_s": 10.0, "rtf": 60.0, "us_per_sample": 0.8, "peak_rss_mb": 300,
              "bag_write_mb_per_s": 1000.0, "bag_write_msgs_per_s": 8e6, "analysis_msgs_per_s": 5e6,
              "simulation_rtf": 120.0, "simulation_us_per_sample": 0.4, "bag_mb_per_sim_s": 17.5,
              "disk_mb_per_s": 1300.0, "disk_rtf": 74.3}
    bm.print_table({"full_set": "fxlmsdob", "rows": [direct], "deliveries_per_sample": 18, "loop_path": ["a"],
                    "machine": {"cpus": 2}, "population": rows, "population_speedup": sp,
                    "population_compressed": {"bag_compression": "lz4", "population": rows, "population_speedup": sp}})
    out = capsys.readouterr().out
    assert "its bags compressed (bench.bag_compression lz4)" in out
    assert out.count("2 workers / 1 worker = 1.50x") == 2 and "bags written at 412 MB/s" in out
    assert "two processes that only copy memory got 1.40x" in out


def test_the_disk_counters_are_the_devices_bytes_and_busy_time(tmp_path):
    """/proc/diskstats counts 512-byte sectors: a synced file of 8 MB written past the page cache
    is at least 8 MB more written on the device that holds it."""
    import os

    from hdd_bench.bags.uncached import reopen_uncached
    from hdd_bench.perf.probes import disk_counters, disk_traffic
    assert disk_traffic(None, (1, 2, 3), 1.0) == {}
    assert disk_traffic((0, 0, 0), (1e6, 3e6, 500), 2.0) == {"disk_read_mb": 1.0, "disk_written_mb": 3.0,
                                                             "disk_busy_fraction": 0.25}
    before = disk_counters(tmp_path)
    if before is None:
        pytest.skip("no block device behind the temporary folder (or not Linux)")
    f = reopen_uncached(open(tmp_path / "probe", "wb"))
    f.write(os.urandom(8 << 20))
    f.close()
    fd = os.open(tmp_path / "probe", os.O_RDONLY)
    os.fsync(fd)
    os.close(fd)
    after = disk_counters(tmp_path)
    assert after[1] - before[1] >= 8 << 20 and after[2] >= before[2]


def test_the_workers_breakdown_accounts_for_the_wall_time():
    from hdd_bench.perf.benchmark import worker_breakdown
    t = {"config": 0.1, "simulate": 0.2, "write": 0.3, "summarize": 0.1, "other": 0.0}
    results = [{"pid": p, "worker": f"w{p}", "wall_s": 0.7, "cpu_s": 0.5, "timings": t} for p in (1, 1, 2)]
    rows = worker_breakdown(results, 2.0, {1: 0.4, 2: 0.5})
    assert [r["tasks"] for r in rows] == [2, 1]
    assert rows[0]["busy_s"] == pytest.approx(1.4) and rows[0]["idle_s"] == pytest.approx(0.6)
    assert rows[1]["process_start_s"] == 0.5 and rows[0]["cpu_per_busy"] == pytest.approx(0.5 / 0.7)
    assert "run_s" not in rows[0]


def test_the_bench_runs_openblas_on_one_thread_unless_told_otherwise():
    import os
    code = "import hdd_bench, os; print(os.environ['OPENBLAS_NUM_THREADS'])"
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    assert subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True).stdout.strip() == "1"
    env["OPENBLAS_NUM_THREADS"] = "2"
    assert subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True).stdout.strip() == "2"


def test_the_long_bag_analysis_counts_the_messages_it_read(tmp_path):
    from hdd_bench.perf.benchmark import measure_analysis, write_bag
    wrote = write_bag(0.02, tmp_path / "bag")
    row = measure_analysis(tmp_path / "bag")
    assert wrote["samples"] == 400 and row["sim_s"] == 400 * 50e-6 and row["bag_mb"] == wrote["bag_mb"]
    assert row["messages"] >= 8 * 400 and row["msgs_per_s"] > 0
    assert row["peak_rss_mb"] >= row["import_rss_mb"] > 0


def test_a_measurement_in_a_child_process_returns_what_it_measured_there(tmp_path):
    """The benchmark's children (``python -m hdd_bench.perf._children``) hand back their result as
    JSON; one that fails is named with its kind and its error output."""
    from hdd_bench.perf.benchmark import run_child, write_bag
    write_bag(0.02, tmp_path / "bag")
    row = run_child("analyse-bag", str(tmp_path / "bag"), 0.02)
    assert row["sim_s"] == 400 * 50e-6 and row["messages"] >= 8 * 400
    with pytest.raises(RuntimeError, match="benchmark analyse-bag .*missing failed"):
        run_child("analyse-bag", str(tmp_path / "missing"), 0.02)


CHILD_KINDS = [      # a child's options -> the measurement it runs, with its arguments
    (["--mode", "single", "0.2"], ("measure_mode", "single", 0.2, 1)),
    (["--mode", "direct", "10"], ("measure_mode", "direct", 10.0, 5)),
    (["--floor", "single", "4000"], ("measure_floor", "single", 4000)),
    (["--floor", "processes", "4000"], ("measure_graph_floor", "processes", 4000)),
    (["--floor", "processes", "4000", "--layout", "ring"], ("measure_floor", "processes", 4000)),
    (["--simulation", "direct", "1.5"], ("measure_simulation", 1.5)),
    (["--population", "direct", "2"], ("measure_population", 2, "none")),
    (["--population", "direct", "1", "--bag-compression", "lz4"], ("measure_population", 1, "lz4")),
    (["--plugin", "single", "0.2"], ("measure_plugin", "single", 0.2, False)),
    (["--plugin", "direct", "1", "--python-step"], ("measure_plugin", "direct", 1.0, True)),
    (["--compressed", "zstd", "10"], ("measure_compressed", "zstd", 10.0)),
    (["--write-bag", "/some/bag", "60"], ("write_bag", 60.0, "/some/bag")),
    (["--analyse-bag", "/some/bag", "60"], ("measure_analysis", "/some/bag")),
]


@pytest.mark.parametrize("argv, called", CHILD_KINDS, ids=[" ".join(a) for a, _ in CHILD_KINDS])
def test_a_child_runs_the_measurement_its_options_name_and_prints_its_json(monkeypatch, capsys, argv, called):
    import json

    import hdd_bench.perf.benchmark as bm
    from hdd_bench.perf import _children
    calls = []

    def recorder(name):
        def measurement(*args, **kwargs):
            if name == "measure_mode":      # its temporary folder is the child's own
                args = [a for a in args if not isinstance(a, Path)]
            calls.append((name, *(str(a) if isinstance(a, Path) else a for a in args), *kwargs.values()))
            return {"measured": name}
        return measurement
    for name in ("measure_mode", "measure_floor", "measure_graph_floor", "measure_simulation", "measure_population",
                 "measure_plugin", "measure_compressed", "write_bag", "measure_analysis"):
        monkeypatch.setattr(bm, name, recorder(name))
    assert _children.main(argv) == 0
    assert calls == [called]
    assert json.loads(capsys.readouterr().out) == {"measured": called[0]}


def test_the_benchmark_command_takes_only_the_users_options(capsys):
    """``hdd-bench benchmark`` lists and takes what a user sets; a child's options are refused
    there (they are the child module's)."""
    from hdd_bench.perf import _children
    from hdd_bench.perf.benchmark import main
    with pytest.raises(SystemExit) as done:
        main(["--help"])
    assert done.value.code == 0
    shown = capsys.readouterr().out
    assert all(o in shown for o in ("--direct-s", "--graph-s", "--floor-samples", "--analysis-s", "--json"))
    child_options = {o for a in _children.parser()._actions for o in a.option_strings} - {"-h", "--help"}
    assert len(child_options) >= 12 and not child_options & set(re.findall(r"--[\w-]+", shown))
    with pytest.raises(SystemExit) as done:
        main(["--mode", "direct", "1"])
    assert done.value.code == 2 and "unrecognized arguments: --mode direct 1" in capsys.readouterr().err


def test_the_table_shows_the_ceiling_ratio_and_the_long_analysis(capsys):
    from hdd_bench.perf.benchmark import print_table
    direct = {"mode": "direct", "sim_s": 10.0, "rtf": 60.0, "us_per_sample": 0.8, "peak_rss_mb": 300,
              "bag_write_mb_per_s": 1000.0, "bag_write_msgs_per_s": 8e6, "analysis_msgs_per_s": 5e6,
              "simulation_rtf": 120.0, "simulation_us_per_sample": 0.4, "bag_mb_per_sim_s": 17.5,
              "disk_mb_per_s": 1300.0, "disk_rtf": 74.3, "ceiling_rtf": 74.3, "ratio_to_ceiling": 60 / 74.3,
              "rtf_runs": [59.0, 60.0, 61.0],
              "analysis_60s": {"sim_s": 60.0, "bag_mb": 1050.0, "messages": 9.6e6, "wall_s": 1.5,
                               "msgs_per_s": 6.4e6, "peak_rss_mb": 440.0, "import_rss_mb": 170.0}}
    print_table({"full_set": "fxlmsdob", "rows": [direct], "deliveries_per_sample": 18, "loop_path": ["a", "b"]})
    out = capsys.readouterr().out
    assert "0.81 of its ceiling" in out and "median of 3" in out
    assert "peak 440 MB" in out and "6.4 M messages/s" in out


def test_the_machines_own_two_process_ceiling_and_its_steal_time(tmp_path):
    """The population's speed-up is set beside what two CPU-bound processes get on the machine,
    and the share of CPU time the hypervisor took (/proc/stat's steal column).  The measurement's
    arithmetic is checked on processes that report fixed times: what the machine's own processes
    take is the benchmark's to print, not a test's to bound."""
    from hdd_bench.perf.probes import cpu_steal, measure_parallel_cpu, steal_fraction
    assert steal_fraction((10, 1000), (40, 1100)) == pytest.approx(0.3)
    assert steal_fraction(None, (1, 2)) is None and steal_fraction((5, 100), (5, 100)) is None
    if sys.platform.startswith("linux"):       # the bench runs on Linux, where /proc/stat exists
        steal, total = cpu_steal()
        assert 0 <= steal <= total and total > 0
    # each process reports 0.3 s once alone; with two at once, the first to start 0.6 s and the
    # second 0.5 s: the speed-up is two processes' work over the slower one's time
    starts = tmp_path / "starts"
    code = (""
            f"f = open({str(starts)!r}, 'a+'); f.seek(0); n = len(f.read()); f.write('x'); f.close(); "
            "print([0.3, 0.6, 0.5][n])")
    m = measure_parallel_cpu(code=code)
    assert (m["one_s"], m["two_s"]) == (0.3, 0.6) and m["speedup"] == pytest.approx(2 * 0.3 / 0.6)
    assert m["steal_fraction"] is None or 0 <= m["steal_fraction"] <= 1


def test_a_graph_mode_is_shown_at_the_median_of_its_turns_each_beside_its_own_floor(monkeypatch):
    import hdd_bench.perf.benchmark as bm
    turns = iter([("floor", 200.0), ("mode", 300.0), ("floor", 250.0), ("mode", 500.0), ("floor", 150.0), ("mode", 260.0)])

    def child(kind, mode, value, *extra):
        want, us = next(turns)
        assert kind == want and mode == "processes"       # each turn: its floor, then its run
        return {"us_per_sample": us, "messages_per_sample": 18, "layout": "graph"} if kind == "floor" else \
            {"mode": mode, "us_per_sample": us}
    monkeypatch.setattr(bm, "run_child", child)
    row, floor = bm.graph_turns("processes", 0.2, 4000, turns=3)
    assert row["ratio_to_floor_runs"] == pytest.approx([1.5, 2.0, 260 / 150])
    # the median turn, its run and its own floor; not the median run over the median floor (300 / 200)
    assert row["us_per_sample"] == 260.0 and floor["us_per_sample"] == row["floor_us_per_sample"] == 150.0
    assert row["ratio_to_floor"] == pytest.approx(260 / 150) and row["us_per_sample_runs"] == [300.0, 500.0, 260.0]
    assert row["ratio_of_fastest"] == pytest.approx(260 / 150)     # the fastest run, the fastest floor


def test_the_population_speed_up_is_the_median_of_pairs_run_back_to_back_in_alternating_order(monkeypatch):
    """A machine whose speed drifts: each pair's two measurements are taken together, 1 then 2
    workers and then 2 then 1, and the speed-up is the median pair's ratio, not the fastest 2-worker
    measurement over the fastest 1-worker one."""
    import hdd_bench.perf.benchmark as bm
    # (workers, runs per minute) in the order they are asked for; the machine slows down over time
    asked = iter([(1, 1000.0), (2, 1700.0), (2, 1300.0), (1, 800.0), (1, 700.0), (2, 1050.0)])
    seen = []

    def child(kind, mode, workers, *extra):
        want, rpm = next(asked)
        assert kind == "population" and mode == "direct" and workers == want and extra == ()     # bags uncompressed
        seen.append(workers)
        # 64 runs of 15 MB; with one worker the runs use 1.28 cores (the main process's CPU)
        wall = 64 / rpm * 60
        return {"workers": workers, "runs_per_min": rpm, "end_to_end_runs_per_min": rpm / 2, "runs": 64,
                "wall_s": wall, "bags_mb": 960.0, "main_cpu_s": 1.28 * wall}
    monkeypatch.setattr(bm, "run_child", child)
    machine = iter([1.9, 1.3, 1.6])
    monkeypatch.setattr(bm, "measure_parallel_cpu", lambda: {"speedup": next(machine), "steal_fraction": 0.0})
    memory = iter([1.8, 1.9, 1.4])        # two processes streaming memory
    monkeypatch.setattr(bm, "measure_parallel_memory", lambda: {"speedup": next(memory), "steal_fraction": 0.0})
    # the disk: one writer, then two at once, synced; then two writing the population's 960 MB as
    # bags are written (not synced), after each pair
    disk_one, disk_two, disk_bags = iter([300.0, 500.0, 900.0]), iter([420.0, 400.0, 100.0]), iter([350.0, 600.0, 50.0])
    monkeypatch.setattr(bm, "measure_disk", lambda folder, mb, repeats=1: next(disk_one))

    def writers(folder, mb, writers, synced=True):
        assert writers == 2 and mb == (200.0 if synced else 480.0)
        return next(disk_two if synced else disk_bags)
    monkeypatch.setattr(bm, "measure_disk_writers", writers)
    monkeypatch.setattr(bm.os, "cpu_count", lambda: 2)
    rows, speedup = bm.measure_population_scaling(repeats=3)
    assert seen == [1, 2, 2, 1, 1, 2]
    assert speedup["runs_per_min_pairs"] == pytest.approx([1.7, 1.625, 1.5])
    assert speedup["runs_per_min"] == pytest.approx(1.625) and speedup["end_to_end_runs_per_min"] == pytest.approx(1.625)
    assert speedup["best_of_runs_per_min"] == pytest.approx(1.7)       # 1700 / 1000
    assert [r["runs_per_min"] for r in rows] == [1000.0, 1700.0]        # each count's fastest, for its breakdown
    assert rows[0]["repeats_runs_per_min"] == [1000.0, 800.0, 700.0]
    assert speedup["ratio_to_machine"] == pytest.approx(1.625 / 1.9)
    # each pair against the machine's figure taken right after it
    assert speedup["ratio_to_machine_pairs"] == pytest.approx([1.7 / 1.9, 1.625 / 1.3, 1.5 / 1.6])
    assert speedup["ratio_to_machine_by_pair"] == pytest.approx(1.5 / 1.6)
    # each pair's ceiling: the lowest of the machine's figure, 2 cores / 1.28, and the disk's MB/s
    # (the best of one writer and two synced, and two unsynced) over the 1-worker run's 15 MB x runs per second
    assert speedup["disk_mb_per_s_runs"] == [420.0, 500.0, 900.0]
    assert speedup["disk_as_bags_mb_per_s_runs"] == [350.0, 600.0, 50.0]
    disk = [420.0 / (15 * 1000 / 60), 600.0 / (15 * 800 / 60), 900.0 / (15 * 700 / 60)]
    assert [c["disk"] for c in speedup["ceiling_pairs"]] == pytest.approx(disk)      # 1.68, 3.0, 5.14
    assert [c["cores"] for c in speedup["ceiling_pairs"]] == pytest.approx([2 / 1.28] * 3)
    # two memory-copying processes are reported beside each pair, not taken as its ceiling
    assert speedup["memory_speedup_runs"] == [1.8, 1.9, 1.4]
    assert [c["memory"] for c in speedup["ceiling_pairs"]] == [1.8, 1.9, 1.4]
    assert [(c["limit"], c["ceiling"]) for c in speedup["ceiling_pairs"]] == \
        [("cores", pytest.approx(1.5625)), ("machine", pytest.approx(1.3)), ("cores", pytest.approx(1.5625))]
    assert speedup["ratio_to_ceiling_pairs"] == pytest.approx([1.7 / 1.5625, 1.625 / 1.3, 1.5 / 1.5625])
    assert speedup["ratio_to_ceiling"] == pytest.approx(1.7 / 1.5625)
    assert speedup["bag_compression"] == "none"


def test_a_population_ceiling_is_the_disk_when_one_worker_already_writes_at_its_speed():
    from hdd_bench.perf.benchmark import population_ceiling
    # one worker wrote 960 MB in 3 s (320 MB/s) using 0.8 of a core; the disk takes 400 MB/s
    one = {"runs": 64, "wall_s": 3.0, "bags_mb": 960.0, "main_cpu_s": 2.4}
    c = population_ceiling(one, machine_speedup=1.9, disk_mb_per_s=400.0, cpus=2)
    assert c == {"machine": 1.9, "cores": pytest.approx(2.5), "disk": pytest.approx(1.25),
                 "ceiling": pytest.approx(1.25), "limit": "disk"}
    # on a disk twice as fast the machine's figure stops them first; two processes that only
    # stream memory at 1.4x of one are shown beside it, not taken as the ceiling (a run is not that)
    c = population_ceiling(one, machine_speedup=1.9, disk_mb_per_s=800.0, cpus=2, memory_speedup=1.4)
    assert (c["limit"], c["ceiling"], c["disk"], c["memory"]) == ("machine", 1.9, pytest.approx(2.5), 1.4)


def test_two_processes_that_copy_memory_are_measured_like_the_pure_python_loop(monkeypatch):
    """The memory figure is the CPU figure's measurement on code that copies a 1 s bag's 15 MB
    ``copies`` times; that code runs and reports its own seconds."""
    from hdd_bench.perf import probes
    asked = []
    monkeypatch.setattr(probes, "measure_parallel_cpu", lambda code=None, **kw: asked.append(code) or {"speedup": 1.0})
    assert probes.measure_parallel_memory(copies=2) == {"speedup": 1.0}
    assert asked == [probes.MEMORY_LOOP.format(n=2)]
    r = subprocess.run([sys.executable, "-c", asked[0]], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and float(r.stdout) > 0


def test_a_compressed_bag_is_measured_with_its_size_and_cpu():
    from hdd_bench.perf.benchmark import measure_compressed
    plain, packed = measure_compressed("none", 0.05), measure_compressed("lz4", 0.05)
    assert plain["sim_s"] == packed["sim_s"] == pytest.approx(0.05)
    assert plain["rtf"] > 0 and packed["rtf"] > 0 and packed["cpu_ms_per_sim_s"] > 0
    # the full node set: 17.5 MB per simulated second as written, under half of it with lz4
    assert 16 < plain["bag_mb_per_sim_s"] < 19 and packed["bag_mb_per_sim_s"] < 0.5 * plain["bag_mb_per_sim_s"]


def test_the_bagless_population_is_judged_against_its_targets_pair_by_pair(capsys):
    """Each pair counts as met for a worker count when its workers reach half the loop alone's
    simulated seconds per second; the speed-up is judged on its median."""
    from hdd_bench.perf.benchmark import _print_bagless_targets, bagless_targets
    b = {"per_worker_of_loop": {"1": [0.52, 0.49, 0.5], "2": [0.41, 0.5, 0.38]}, "speedup_pairs": [1.9, 1.7, 1.75],
         "speedup": 1.75}
    t = bagless_targets(b)
    assert t["per_worker_met"] == {"1": 2, "2": 1} and t["pairs"] == 3 and not t["speedup_met"]
    assert bagless_targets({**b, "speedup": 1.8})["speedup_met"]
    _print_bagless_targets({**b, "targets": t})
    out = capsys.readouterr().out
    assert "each worker 0.49-0.52 with 1 worker (met in 2 of 3 pairs), 0.38-0.50 with 2 (met in 1 of 3)" in out
    assert "2 / 1 = 1.75x, the median: not met" in out


def test_the_bagless_population_says_what_limits_it_from_what_it_measured(tmp_path, capsys):
    """Each worker's CPU time over the wall time, the size of what the runs wrote (the files
    themselves) and the disk's busy share, measured in a small population of its own."""
    from hdd_bench.perf.benchmark import _print_bagless_limit, measure_bagless_population
    from hdd_bench.perf.probes import folder_megabytes
    (tmp_path / "a").mkdir()
    (tmp_path / "a" / "records-1.jsonl").write_bytes(b"x" * 1500)
    (tmp_path / "b.json").write_bytes(b"y" * 500)
    assert folder_megabytes(tmp_path) == pytest.approx(2000 / 1e6)
    assert folder_megabytes(tmp_path / "none") == 0.0
    r = measure_bagless_population(1, drives=2, duration_s=0.3)
    assert r["runs"] == 4 and r["failed"] == 0
    # the runs ran in this process, on its core, nearly all of the wall time; a bagless run's record
    # is a line of JSON, a few kB, not the 17.5 MB a simulated second's bag is
    (cpu,) = r["cpu_per_wall_per_worker"]
    assert 0.3 < cpu <= 1.05
    assert 0 < r["written_mb"] < 0.1
    assert r["written_kb_per_sim_s"] == pytest.approx(1e3 * r["written_mb"] / 1.2)
    _print_bagless_limit([r, {**r, "workers": 2, "cpu_per_wall_per_worker": [0.9, 0.8], "disk_busy_fraction": 0.004}])
    out = capsys.readouterr().out
    assert f"1 worker(s) on a core {cpu:.2f} of the wall time, {r['written_mb']:.2f} MB written" in out
    assert "2 worker(s) on a core 0.90, 0.80 of the wall time" in out and "the disk busy 0.004 of it" in out
