"""Where a bench writes: output paths it cannot use, a disk too small for the runs, a disk that
fills mid-run, a second bench on the same folder, and what a long run's progress line says.
Each case is provoked; the small filesystems are tmpfs mounts the tests make and remove."""
import json
import os
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
import yaml

from hdd_bench.bags.outputs import check_disk, estimate_bag_bytes
from hdd_bench.bags.reader import read_run_bag
from hdd_bench.campaigns.campaign import Progress, duration_text, run_campaign
from hdd_bench.run.build import build_run
from hdd_bench.run.direct import DIRECT_BLOCK, run_direct
from hdd_common.params import ConfigError

BENCH = [sys.executable, "-m", "hdd_bench.cli"]


def bench(*args, cwd=None):
    env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    return subprocess.run(BENCH + list(args), capture_output=True, text=True, cwd=cwd, env=env, timeout=300)


@contextmanager
def tmpfs(path: Path, size: str, *options: str):
    """A filesystem of ``size`` of this test's own at ``path`` (root only; CI runs as root)."""
    path.mkdir(parents=True, exist_ok=True)
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", ",".join((f"size={size}",) + options), "tmpfs", str(path)],
                       capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({r.stderr.strip()}); the bench's CI runs as root")
    try:
        yield path
    finally:
        subprocess.run(["umount", "-l", str(path)], check=False)


def _refused(r, *words):
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr, r.stderr
    for w in words:
        assert w in r.stderr, f"{w!r} missing from {r.stderr}"


def test_an_output_that_is_a_file_a_path_under_a_file_or_read_only_is_refused(tmp_path):
    (tmp_path / "notes.md").write_text("a file\n")
    run = ("run", "--profile", "sine100", "--duration", "0.3")
    _refused(bench(*run, "--out", "notes.md", cwd=tmp_path), "--out notes.md: is a file, not a folder")
    _refused(bench(*run, "--out", "notes.md/bags", cwd=tmp_path), "notes.md is a file, so no folder can be made")
    camp = tmp_path / "c.yaml"
    camp.write_text("runs:\n  - {profiles: [sine40], controllers: [fb]}\n")
    _refused(bench("campaign", str(camp), "--out", "notes.md", cwd=tmp_path), "is a file, not a folder")
    with tmpfs(tmp_path / "ro", "1M", "ro") as ro:
        _refused(bench(*run, "--out", str(ro / "bags")), f"cannot write in {ro}", "give a folder you can write to")
    assert (tmp_path / "notes.md").read_text() == "a file\n"


def test_the_size_estimate_covers_the_bag_a_run_writes(tmp_path):
    for profile, cset, layers in (("sine100", "fb", []), ("sine100", "fxlmsdob", [("t", {"fxlms_ff": {"mode": "adapt"}})])):
        cfg = build_run(profile, cset, bench={"duration_s": 0.5, "settle_s": 0.0}, layers=layers)
        run_direct(cfg, tmp_path / cfg.run_id)
        actual = sum(f.stat().st_size for f in (tmp_path / cfg.run_id).iterdir())
        assert actual <= estimate_bag_bytes(cfg) <= 1.15 * actual, (cfg.run_id, actual, estimate_bag_bytes(cfg))
    from hdd_bench.bags.outputs import COMPRESSED_SHARE
    from hdd_bench.core.bench_schema import CHUNK_COMPRESSIONS
    assert set(COMPRESSED_SHARE) == {"none", *CHUNK_COMPRESSIONS}      # a share for every compression offered
    for compression in CHUNK_COMPRESSIONS:     # compressed: the share allowed covers it, with some room
        cfg = build_run("sine100", "fxlmsdob", bench={"duration_s": 0.5, "settle_s": 0.0, "bag_compression": compression},
                        layers=[("t", {"fxlms_ff": {"mode": "adapt"}})])
        run_direct(cfg, tmp_path / compression)
        actual = sum(f.stat().st_size for f in (tmp_path / compression).iterdir())
        assert actual <= estimate_bag_bytes(cfg) <= 1.5 * actual, (compression, actual, estimate_bag_bytes(cfg))


def test_a_run_bigger_than_the_disk_is_refused_before_it_starts(tmp_path):
    r = bench("run", "--profile", "sine100", "--duration", "1e9", "--out", str(tmp_path / "out"))
    _refused(r, "need about", "MB free", "bench.check_disk: false")
    assert not (tmp_path / "out").exists() or not any(p.is_dir() for p in (tmp_path / "out").iterdir())
    huge = build_run("sine100", "fb", bench={"duration_s": 1e9, "check_disk": False})
    check_disk(tmp_path, [huge])          # the key skips the check (it does not run here)
    with pytest.raises(ConfigError, match="need about"):
        check_disk(tmp_path, [build_run("sine100", "fb", bench={"duration_s": 1e9})])


def test_a_disk_that_fills_mid_run_keeps_every_whole_block_and_the_campaign_record(tmp_path):
    with tmpfs(tmp_path / "disk", "24M") as disk:
        camp = tmp_path / "c.yaml"
        camp.write_text(yaml.safe_dump({"campaign": "full", "defaults": {"bench": {"settle_s": 0.01}}, "runs": [
            {"profiles": ["sine100"], "controllers": ["fb"], "bench": {"duration_s": 0.1}},
            # 2 s are four blocks of 8.8 MB: two fit beside the first bag and the bench's reserve
            {"profiles": ["sine200"], "controllers": ["fb"], "bench": {"duration_s": 2.0, "check_disk": False}},
            {"profiles": ["sine40"], "controllers": ["fb"], "bench": {"duration_s": 0.1}}]}))
        out = disk / "bags"
        t0 = time.perf_counter()
        summary = run_campaign(camp, out, quiet=True)
        wall = time.perf_counter() - t0
        runs = summary["runs"]
        assert runs["sine100_fb"]["status"] == "ok" and read_run_bag(out / "sine100_fb").signals["pes"].size == 2000
        full = read_run_bag(out / "sine200_fb")                       # readable, finalized
        kept = full.status["samples"]
        assert full.status["status"].startswith("failed: disk full at t=")
        assert 0 < kept < 40_000 and kept % DIRECT_BLOCK == 0          # every whole block, up to the last complete one
        for name in ("pes", "u_servo", "dac_v", "base_accel_meas"):
            assert full.signals[name].size == kept and np.all(np.isfinite(full.signals[name]))
        assert np.all(np.diff(full.stamps_ns["/drive/pes"]) == 50_000)
        assert runs["sine40_fb"]["status"] == "failed: not run: the disk filled during sine200_fb"
        on_disk = json.loads((out / "summary.json").read_text())      # whole, and it names all three
        assert set(on_disk["runs"]) == {"sine100_fb", "sine200_fb", "sine40_fb"}
        print(f"disk full: kept {kept} of {40_000} samples, campaign ended in {wall:.1f} s")


@pytest.mark.parametrize("compression, duration_s", [("none", 2.0), ("lz4", 6.0)])
def test_what_a_writer_keeps_of_a_run_the_disk_cut_short_is_what_its_bag_holds(tmp_path, compression, duration_s):
    """The blocks the disk did not take are not in what the writer kept for the summary either,
    and a compressed bag is taken back to its last whole block as a plain one is."""
    from test_bag import assert_same_bag

    from hdd_bench.analysis.metrics import METRIC_SIGNALS, metric_topics
    cfg = build_run("random", "fxlms", bench={"duration_s": duration_s, "settle_s": 0.01, "bag_compression": compression},
                    layers=[("t", {"fxlms_ff": {"mode": "adapt"}})])
    with tmpfs(tmp_path / "disk", "24M") as disk:
        res = run_direct(cfg, disk / "run", keep=METRIC_SIGNALS)
        assert res.status.startswith("failed: disk full at t="), res.status
        assert 0 < res.samples < cfg.samples and res.kept.signals["pes"].size == res.samples
        assert res.kept.weights_stamps_ns[-1] <= res.kept.stamps_ns["/drive/pes"][-1]
        assert_same_bag(res.kept, read_run_bag(disk / "run", topics=metric_topics()))
        whole = read_run_bag(disk / "run")
        assert whole.status["samples"] == res.samples and res.samples % DIRECT_BLOCK == 0
        assert all(whole.signal(s).size == res.samples for s in ("pes", "u_fxlms", "accel_a"))


def test_a_second_bench_on_the_same_folder_is_refused_until_the_holder_ends(tmp_path):
    out = tmp_path / "out"
    holder = subprocess.Popen([sys.executable, "-c", "import sys, time; from hdd_bench.bags.outputs import OutputLock\n"
                               f"with OutputLock({str(out)!r}):\n    print('held', flush=True); time.sleep(60)"],
                              stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        r = bench("run", "--profile", "sine100", "--duration", "0.3", "--out", str(out))
        _refused(r, f"another bench (pid {holder.pid}) is writing there")
        holder.kill()                 # SIGKILL: the kernel releases the lock
        holder.wait()
        r = bench("run", "--profile", "sine100", "--duration", "0.3", "--out", str(out))
        assert r.returncode == 0, r.stderr
    finally:
        holder.kill()


def test_a_long_runs_progress_line_gives_a_readable_eta_and_the_bag_so_far(tmp_path):
    assert duration_text(42) == "42 s" and duration_text(200) == "3 min 20 s"
    assert duration_text(5 * 3600 + 7 * 60) == "5 h 07 min" and duration_text(22_000_000) == "254 d 15 h"
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "run_0.mcap").write_bytes(b"\0" * 3_500_000)

    class Stream:
        text = ""

        def isatty(self):
            return False

        def write(self, s):
            Stream.text += s

        def flush(self):
            pass
    p = Progress(1, 3600.0, stream=Stream())
    p(1, "sine100_fb", 360.0, 3600.0, 36.0, final=True, bag=tmp_path / "run")
    assert "bag 4 MB" in Stream.text and "campaign ETA 5 min" in Stream.text, Stream.text


def test_a_disk_that_fills_in_a_graph_run_keeps_the_whole_flushes(tmp_path):
    from hdd_bench.run.direct import BLOCK
    from hdd_bench.run.session import Bench
    with tmpfs(tmp_path / "disk", "5M") as disk:
        camp = tmp_path / "c.yaml"
        camp.write_text(yaml.safe_dump({"campaign": "full", "runs": [
            {"profiles": ["sine100"], "controllers": ["fb"],
             "bench": {"duration_s": 0.3, "settle_s": 0.01, "check_disk": False}}]}))
        with Bench("single", disk / "bags") as b:
            summary = run_campaign(camp, disk / "bags", quiet=True, bench=b)
        status = summary["runs"]["sine100_fb"]["status"]
        assert status.startswith("failed: disk full at t="), status
        bag = read_run_bag(disk / "bags" / "sine100_fb")
        assert bag.status["samples"] == bag.signals["pes"].size and bag.status["samples"] % BLOCK == 0
        assert 0 < bag.status["samples"] < 6000
        print(f"disk full (single mode): kept {bag.status['samples']} of 6000 samples")
