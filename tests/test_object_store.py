"""Bags and summaries on an object store: campaigns and populations with ``--out s3://bucket/prefix``
against a real S3 server on loopback (moto's server mode), resume from it, refusals before anything
runs, the server stopped mid-population, and Dask workers in processes of their own that share no
filesystem with the client.

The credentials and the endpoint reach the bench through the standard environment variables
(AWS_ACCESS_KEY_ID, AWS_SECRET_ACCESS_KEY, AWS_DEFAULT_REGION, AWS_ENDPOINT_URL), as a user's would.
"""
from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import pytest

from hdd_bench.bags import OutputStore, read_run_bag
from hdd_bench.plans.population_spec import load_population

moto_server = pytest.importorskip("moto.server")

POPULATION = """campaign: pop_store
defaults: {{drive: rigid_once, bench: {{duration_s: {duration}, settle_s: 0.01, seed: 3}}}}
population:
  drives: {drives}
  seed: 11
  vary:
    drive_plant.actuator.l_gy: {{normal: [0.096e-3, 0.1e-3]}}
    drive_plant.actuator.k_h: {{relative: 0.1}}
  profiles: [random]
  controllers: [fb]
"""
CAMPAIGN = ("campaign: tiny\nruns:\n  - profiles: [sine200]\n    controllers: [fb]\n"
            "    bench: {duration_s: 0.05, settle_s: 0}\n")
METRICS = ("status", "samples", "pes_rms_um", "pes_peak_um", "pes_amp_um")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class S3:
    """A moto S3 server on 127.0.0.1 in this process (its buckets outlive a stop and a restart)."""

    def __init__(self):
        self.port = _free_port()
        self.endpoint = f"http://127.0.0.1:{self.port}"
        self.env = {"AWS_ACCESS_KEY_ID": "testing", "AWS_SECRET_ACCESS_KEY": "testing",
                    "AWS_DEFAULT_REGION": "us-east-1", "AWS_ENDPOINT_URL": self.endpoint}
        self.server = None
        self.start()

    def start(self):
        self.server = moto_server.ThreadedMotoServer(ip_address="127.0.0.1", port=self.port, verbose=False)
        self.server.start()

    def stop(self):
        self.server.stop()

    def client(self):
        import boto3
        return boto3.client("s3", endpoint_url=self.endpoint, region_name="us-east-1",
                            aws_access_key_id="testing", aws_secret_access_key="testing")

    def bucket(self) -> str:
        name = f"bench-{uuid.uuid4().hex[:10]}"
        self.client().create_bucket(Bucket=name)
        return name

    def keys(self, bucket: str, prefix: str = "") -> list[str]:
        pages = self.client().get_paginator("list_objects_v2").paginate(Bucket=bucket, Prefix=prefix)
        return sorted(o["Key"] for p in pages for o in p.get("Contents", ()))

    def text(self, bucket: str, key: str) -> str:
        return self.client().get_object(Bucket=bucket, Key=key)["Body"].read().decode()


@pytest.fixture(scope="module")
def s3():
    server = S3()
    saved = {k: os.environ.get(k) for k in server.env}
    os.environ.update(server.env)          # this process reads the store too (OutputStore)
    yield server
    server.stop()
    for k, v in saved.items():
        os.environ.pop(k) if v is None else os.environ.__setitem__(k, v)


def bench_env(s3, **extra) -> dict:
    env = {**os.environ, **s3.env, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", **extra}
    return env


def bench(s3, *args, cwd, env=None, timeout=600):
    return subprocess.run([sys.executable, "-m", "hdd_bench.cli", *args], capture_output=True, text=True, cwd=cwd,
                          env=env or bench_env(s3), timeout=timeout)


def population_file(tmp_path: Path, drives: int = 2, duration: float = 0.05) -> Path:
    f = tmp_path / "pop.yaml"
    f.write_text(POPULATION.format(drives=drives, duration=duration))
    return f


def bags_on_store(s3, bucket: str, prefix: str, tmp: Path) -> dict:
    """Every whole bag under the prefix, downloaded and read back: ``{run id: RunBag}``."""
    store = OutputStore(f"s3://{bucket}/{prefix}")
    return {rid: read_run_bag(store.get_bag(rid, tmp)) for rid in sorted(store.finished_bags())}


def test_a_campaign_on_the_store_gives_the_local_numbers_and_resumes_and_reports(s3, tmp_path):
    camp = tmp_path / "c.yaml"
    camp.write_text(CAMPAIGN)
    work = tmp_path / "work"
    work.mkdir()
    bucket = s3.bucket()
    url = f"s3://{bucket}/runs/camp"
    r = bench(s3, "campaign", str(camp), "--out", url, "--quiet", cwd=work)
    assert r.returncode == 0, r.stderr
    assert f"{url}/summary.json" in r.stdout and f"{url}/report.md" in r.stdout
    assert list(work.iterdir()) == []              # no local folder named after the URL
    keys = s3.keys(bucket, "runs/camp/")
    assert {"runs/camp/summary.json", "runs/camp/report.md", "runs/camp/report.html",
            "runs/camp/sine200_fb/metadata.yaml"} <= set(keys), keys
    assert not [k for k in keys if ".hdd-bench" in k or "/.attempts/" in k]
    on_store = json.loads(s3.text(bucket, "runs/camp/summary.json"))
    # the same campaign into a local folder: the same numbers
    local = tmp_path / "local"
    r = bench(s3, "campaign", str(camp), "--out", str(local), "--quiet", cwd=work)
    assert r.returncode == 0, r.stderr
    here = json.loads((local / "summary.json").read_text())
    for k in METRICS:
        assert on_store["runs"]["sine200_fb"][k] == here["runs"]["sine200_fb"][k], k
    assert on_store["runs"]["sine200_fb"]["status"] == "ok"
    # resume: the finished bag on the store is kept, not run again
    etag = s3.client().head_object(Bucket=bucket, Key="runs/camp/sine200_fb/sine200_fb.mcap")["ETag"]
    r = bench(s3, "campaign", str(camp), "--out", url, "--resume", cwd=work)
    assert r.returncode == 0, r.stderr
    assert "resume: 1 finished run(s) kept, 0 to run" in r.stderr
    assert s3.client().head_object(Bucket=bucket, Key="runs/camp/sine200_fb/sine200_fb.mcap")["ETag"] == etag
    # the report of the store's bags, written back to it
    s3.client().delete_object(Bucket=bucket, Key="runs/camp/report.md")
    r = bench(s3, "report", url, cwd=work)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == f"{url}/report.md"
    assert "sine200_fb" in s3.text(bucket, "runs/camp/report.md")


def test_a_population_on_the_store_gives_the_local_statistics_and_resumes(s3, tmp_path):
    f = population_file(tmp_path)
    work = tmp_path / "work"
    work.mkdir()
    bucket = s3.bucket()
    url = f"s3://{bucket}/pop"
    r = bench(s3, "population", str(f), "--out", url, "--workers", "1", "--quiet", cwd=work)
    assert r.returncode == 0, r.stderr
    assert list(work.iterdir()) == []
    keys = s3.keys(bucket)
    assert {"pop/summary.json", "pop/population.md"} <= set(keys), keys
    ids = sorted(c.run_id for c in load_population(f).runs)
    on_store = json.loads(s3.text(bucket, "pop/summary.json"))
    assert sorted(on_store["runs"]) == ids
    bags = bags_on_store(s3, bucket, "pop", tmp_path / "dl")
    assert sorted(bags) == ids
    for rid, bag in bags.items():
        assert bag.status["status"] == "ok" and bag.signal("pes").size == bag.status["samples"]
    local = tmp_path / "local"
    r = bench(s3, "population", str(f), "--out", str(local), "--workers", "1", "--quiet", cwd=work)
    assert r.returncode == 0, r.stderr
    here = json.loads((local / "summary.json").read_text())
    assert on_store["population"]["statistics"] == here["population"]["statistics"]
    # a run removed from the store runs again on --resume; the other is kept
    gone = ids[0]
    for k in s3.keys(bucket, f"pop/{gone}/"):
        s3.client().delete_object(Bucket=bucket, Key=k)
    r = bench(s3, "population", str(f), "--out", url, "--workers", "1", "--resume", cwd=work)
    assert r.returncode == 0, r.stderr
    assert "resume: 1 finished run(s) kept, 1 to run" in r.stderr
    again = json.loads(s3.text(bucket, "pop/summary.json"))
    assert again["population"]["runs_this_invocation"] == [gone]
    assert again["population"]["statistics"] == here["population"]["statistics"]


def test_a_population_keeping_its_worst_bag_leaves_records_and_that_bag_on_the_store(s3, tmp_path):
    f = population_file(tmp_path, drives=3)
    f.write_text(f.read_text() + "  keep_bags: [{worst: 1, best: 0, metric: pes_rms_um}]\n")
    work = tmp_path / "work"
    work.mkdir()
    bucket = s3.bucket()
    r = bench(s3, "population", str(f), "--out", f"s3://{bucket}/k", "--workers", "1", "--quiet", cwd=work)
    assert r.returncode == 0, r.stderr
    local = tmp_path / "local"
    r = bench(s3, "population", str(f), "--out", str(local), "--workers", "1", "--quiet", cwd=work)
    assert r.returncode == 0, r.stderr
    here = json.loads((local / "summary.json").read_text())
    on_store = json.loads(s3.text(bucket, "k/summary.json"))
    assert on_store["population"]["statistics"] == here["population"]["statistics"]
    assert on_store["population"]["bags_kept"] == here["population"]["bags_kept"]
    ids = sorted(c.run_id for c in load_population(f).runs)
    keys = set(s3.keys(bucket, "k/"))
    # the runs that kept no bag: their records in one object a task, each run in exactly one
    from hdd_bench.campaigns.population.records import parse_records
    record_keys = [k for k in keys if k.startswith("k/records/")]
    found = [r["run_id"] for k in record_keys for r in parse_records(s3.text(bucket, k))]
    assert sorted(found) == sorted(set(found)) and set(ids) - set(found) <= set(on_store["population"]["bags_kept"])
    assert len(record_keys) < len(found)
    kept = sorted(on_store["population"]["bags_kept"])
    assert len(kept) == 1
    assert sorted(bags_on_store(s3, bucket, "k", tmp_path / "dl")) == kept


@pytest.mark.parametrize("what", ["missing bucket", "bad credentials", "no server"])
def test_a_store_the_bench_cannot_write_is_refused_before_anything_runs(s3, tmp_path, what):
    from moto import settings
    f = population_file(tmp_path)
    work = tmp_path / "work"
    work.mkdir()
    bucket = s3.bucket()
    url = f"s3://{bucket}/pop"
    env = bench_env(s3)
    if what == "missing bucket":
        url = f"s3://no-such-{uuid.uuid4().hex[:8]}/pop"
    elif what == "bad credentials":
        env.update(AWS_ACCESS_KEY_ID="AKIANOTAKEY000000000", AWS_SECRET_ACCESS_KEY="wrong")
    else:
        env.update(AWS_ENDPOINT_URL=f"http://127.0.0.1:{_free_port()}")
    before = settings.INITIAL_NO_AUTH_ACTION_COUNT
    if what == "bad credentials":
        settings.INITIAL_NO_AUTH_ACTION_COUNT = 0          # the server checks the keys from now on
    try:
        for cmd in (["population", str(f), "--workers", "1"], ["campaign", str(tmp_path / "c.yaml")]):
            (tmp_path / "c.yaml").write_text(CAMPAIGN)
            r = bench(s3, *cmd, "--out", url, "--quiet", cwd=work, env=env, timeout=120)
            assert r.returncode == 2, (r.stdout, r.stderr)
            assert f"--out {url}: cannot write to the store" in r.stderr, r.stderr
            assert "AWS_ACCESS_KEY_ID" in r.stderr and "bucket exists" in r.stderr
            assert "Traceback" not in r.stderr
    finally:
        settings.INITIAL_NO_AUTH_ACTION_COUNT = before
    assert s3.keys(bucket) == []                   # nothing ran, nothing was written
    assert list(work.iterdir()) == []


def _stop_after(s3, bucket: str, prefix: str, n: int, stopped: dict, give_up: threading.Event):
    """Stop the server once ``n`` bags are whole under ``prefix``."""
    while not give_up.is_set():
        try:
            whole = [k for k in s3.keys(bucket, prefix) if k.endswith("/metadata.yaml")]
        except Exception:  # the server is busy starting: look again
            whole = []
        if len(whole) >= n:
            s3.stop()
            stopped.update(t=time.time(), whole=sorted(k.split("/")[-2] for k in whole))
            return
        time.sleep(0.02)


@pytest.mark.parametrize("workers", [1, 2], ids=["serial", "dask"])
def test_the_server_stopped_mid_population_keeps_every_finished_run_and_resume_ends_it(s3, tmp_path, workers):
    f = population_file(tmp_path, drives=6)
    ids = sorted(c.run_id for c in load_population(f).runs)
    work = tmp_path / "work"
    work.mkdir()
    bucket = s3.bucket()
    url = f"s3://{bucket}/fault"
    stopped, give_up = {}, threading.Event()
    watcher = threading.Thread(target=_stop_after, args=(s3, bucket, "fault/", 2, stopped, give_up), daemon=True)
    watcher.start()
    try:
        r = bench(s3, "population", str(f), "--out", url, "--workers", str(workers), "--quiet", cwd=work, timeout=300)
    finally:
        give_up.set()
        watcher.join(5)
        if stopped:
            s3.start()
    assert stopped, "the population ended before two bags were on the store"
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert f"--out {url}: the store failed while" in r.stderr and "--resume" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr
    # every run whose bag reached the store is whole there: finished, ok, every sample
    samples = {c.run_id: c.samples for c in load_population(f).runs}
    bags = bags_on_store(s3, bucket, "fault", tmp_path / "dl")
    assert set(stopped["whole"]) <= set(bags) and len(bags) < len(ids)
    for rid, bag in bags.items():
        assert bag.status["status"] == "ok" and bag.signal("pes").size == samples[rid] == bag.status["samples"]
    kept = sorted(bags)
    # the server is back: --resume runs the rest and keeps what was there
    r = bench(s3, "population", str(f), "--out", url, "--workers", str(workers), "--resume", cwd=work, timeout=300)
    assert r.returncode == 0, r.stderr
    assert f"resume: {len(kept)} finished run(s) kept, {len(ids) - len(kept)} to run" in r.stderr
    summary = json.loads(s3.text(bucket, "fault/summary.json"))
    assert sorted(summary["runs"]) == ids
    assert all(m["status"] == "ok" for m in summary["runs"].values())
    assert sorted(summary["population"]["runs_this_invocation"]) == sorted(set(ids) - set(kept))
    # every run exactly once on the store: one whole bag each, nothing moved aside or left mid-upload
    tops = {k.split("/")[1] for k in s3.keys(bucket, "fault/")}
    assert {t for t in tops if t.startswith("random_")} == set(ids), tops
    assert not [t for t in tops if ".failed-" in t or t == ".attempts"], tops


def _dask(*args, cwd: Path, env: dict) -> subprocess.Popen:
    dask = Path(sys.executable).with_name("dask")
    return subprocess.Popen([str(dask), *args], cwd=cwd, env=env, stdout=subprocess.DEVNULL,
                            stderr=open(cwd / "log.txt", "w"), start_new_session=True)


def _kill_one_mid_run(s3, bucket: str, prefix: str, killed: dict, give_up: threading.Event):
    """SIGKILL the worker process that an attempt marker on the store names, while its run runs."""
    while not give_up.is_set():
        try:
            markers = [k for k in s3.keys(bucket, prefix + ".attempts/") if k.endswith("attempt.json")]
            for k in markers:
                info = json.loads(s3.text(bucket, k))
                os.kill(info["pid"], signal.SIGKILL)
                killed.update(info, t=time.time())
                return
        except Exception:  # the marker went away between the listing and the read: look again
            pass
        time.sleep(0.01)


def test_dask_workers_sharing_no_filesystem_write_to_the_store_and_a_killed_one_leaves_every_run_once(s3, tmp_path):
    """A scheduler and two workers started as processes of their own (``dask scheduler``, ``dask
    worker``), each worker in its own temporary working directory (and TMPDIR); the client's
    staging folder is its own.  One worker is killed while it runs a run: Dask reruns it."""
    f = population_file(tmp_path, drives=4, duration=0.3)
    runs = load_population(f).runs
    ids = sorted(c.run_id for c in runs)
    samples = {c.run_id: c.samples for c in runs}
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    procs = []
    env = bench_env(s3)
    try:
        sched = tmp_path / "scheduler"
        sched.mkdir()
        procs.append(_dask("scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard",
                           cwd=sched, env=env))
        for i in range(2):
            w = tmp_path / f"worker{i}"
            w.mkdir()
            procs.append(_dask("worker", address, "--nthreads", "1", "--host", "127.0.0.1", "--no-dashboard",
                               "--local-directory", str(w), cwd=w, env={**env, "TMPDIR": str(w)}))
        from dask.distributed import Client
        with Client(address, timeout=60) as client:
            client.wait_for_workers(2, timeout=120)
            assert all(a.startswith("tcp://127.0.0.1:") for a in client.scheduler_info()["workers"])
        work = tmp_path / "client"
        work.mkdir()
        bucket = s3.bucket()
        url = f"s3://{bucket}/cluster"
        killed, give_up = {}, threading.Event()
        watcher = threading.Thread(target=_kill_one_mid_run, args=(s3, bucket, "cluster/", killed, give_up),
                                   daemon=True)
        watcher.start()
        try:
            r = bench(s3, "population", str(f), "--out", url, "--scheduler", address, "--quiet", cwd=work,
                      env={**env, "TMPDIR": str(work)}, timeout=600)
        finally:
            give_up.set()
            watcher.join(5)
        assert r.returncode == 0, r.stderr
        assert killed, "no run was caught in progress"
        summary = json.loads(s3.text(bucket, "cluster/summary.json"))
        assert sorted(summary["runs"]) == ids
        assert all(m["status"] == "ok" for m in summary["runs"].values()), summary["runs"]
        assert killed["run_id"] in [a["run_id"] for a in summary["population"]["interrupted_attempts"]]
        bags = bags_on_store(s3, bucket, "cluster", tmp_path / "dl")
        assert sorted(bags) == ids
        for rid, bag in bags.items():
            assert bag.status["status"] == "ok" and bag.signal("pes").size == samples[rid] == bag.status["samples"]
        tops = {k.split("/")[1] for k in s3.keys(bucket, "cluster/")}
        assert {t for t in tops if t.startswith("random_")} == set(ids), tops
        assert not [t for t in tops if ".failed-" in t or t == ".attempts"], tops
        # the client's staging folder (under its TMPDIR) is gone with the bags it read back
        assert [p for p in work.rglob("*") if p.suffix == ".mcap"] == []
        # nor left one in their own folders, but the killed worker's unfinished one
        left = [p for i in range(2) for p in (tmp_path / f"worker{i}").rglob("*.mcap")]
        assert len(left) <= 1 and all(killed["run_id"] in str(p) for p in left), left
    finally:
        for p in procs:
            try:
                os.killpg(p.pid, signal.SIGTERM)
            except ProcessLookupError:
                pass
        for p in procs:
            try:
                p.wait(20)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait(5)


def test_a_single_run_refuses_a_store_url_instead_of_making_a_folder_named_after_it(tmp_path):
    r = subprocess.run([sys.executable, "-m", "hdd_bench.cli", "run", "--profile", "sine100", "--controllers", "fb",
                        "--duration", "0.05", "--out", "s3://bucket/prefix"], capture_output=True, text=True,
                       cwd=tmp_path, timeout=300, env={**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"})
    assert r.returncode == 2 and "--out s3://bucket/prefix: `hdd-bench run` writes its bag to a local folder" in r.stderr
    assert list(tmp_path.iterdir()) == []
