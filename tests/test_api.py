"""The Python API for launcher scripts (hdd_bench.api): the example launcher run as a user runs it,
the same samples from a Bench in direct and single mode, and a node set kept up by hdd-launch
taking campaigns from bench_node, one at a time."""
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import psutil
import pytest

from hdd_bench.analysis.metrics import analyze_run
from hdd_bench.api import Bench
from hdd_bench.bags.reader import read_run_bag
from hdd_bench.run.graph.domain import DomainError, claim_domain, release_domain

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
ADHOC = ["servo", "iir_ff", "disturbance_observer"]
EXPECTED = {"sine100_fb": ["servo"], "sine100_iir": ["servo", "iir_ff"], "sine100_dob": ["servo", "disturbance_observer"],
            "sine100_" + "+".join(ADHOC): ADHOC}
TINY = "campaign: tiny\nruns:\n  - profiles: [sine100]\n    controllers: [fb]\n" \
       "    bench: {duration_s: 0.05, settle_s: 0.0}\n"


def env_without_domain():
    env = dict(os.environ)
    env.pop("ROS_DOMAIN_ID", None)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    return env


def test_the_example_launcher_runs_four_controller_sets_and_reports_them(tmp_path):
    out = tmp_path / "bags"
    r = subprocess.run([sys.executable, str(ROOT / "examples" / "launch_bench.py"), "--mode", "single",
                        "--out", str(out), "--duration", "0.05"], capture_output=True, text=True, timeout=300,
                       env=env_without_domain(), cwd=tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr[-2000:]
    rows = {line.split()[0]: line.split() for line in r.stdout.splitlines() if line.startswith("sine100_")}
    assert list(rows) == list(EXPECTED), r.stdout
    amp = {}
    for run_id, (rid, status, printed_amp, printed_red, bag_path) in rows.items():
        assert status == "ok"
        assert Path(bag_path) == out / run_id
        bag = read_run_bag(bag_path)
        assert bag.status["status"] == "ok" and bag.config["mode"] == "single"
        assert bag.config["controllers"] == EXPECTED[run_id]
        assert bag.status["samples"] == 1000          # 0.05 s at 20 kHz
        amp[run_id] = analyze_run(bag)["pes_amp_um"]
        assert float(printed_amp) == pytest.approx(amp[run_id], abs=6e-5)
    assert rows["sine100_fb"][3] == "-"                # the reference itself has no reduction
    # the observer rejects the 100 Hz base sine: less PES than feedback alone, by what the script says
    fb, dob = amp["sine100_fb"], amp["sine100_dob"]
    assert dob < 0.5 * fb
    assert float(rows["sine100_dob"][3]) == pytest.approx(100 * (1 - dob / fb), abs=0.006)


def test_a_bench_in_direct_and_single_mode_records_the_same_samples(tmp_path, monkeypatch):
    monkeypatch.delenv("ROS_DOMAIN_ID", raising=False)       # a free domain (restored afterwards)
    runs = {}
    for mode in ("direct", "single"):
        with Bench(mode=mode, out=tmp_path / mode) as bench:
            runs[mode] = bench.run("sine100", "dob", duration_s=0.02, bench={"settle_s": 0.005})
            assert (bench.domain is None) == (mode == "direct")
        assert runs[mode].ok, runs[mode].status
    direct, single = (read_run_bag(runs[m].bag) for m in ("direct", "single"))
    assert single.config["mode"] == "single" and single.config["config_hash"] == direct.config["config_hash"]
    assert direct.status["samples"] == single.status["samples"] == 400
    assert set(single.signals) == set(direct.signals) and "u_dob" in direct.signals   # the observer's command too
    for sig, values in direct.signals.items():
        np.testing.assert_array_equal(single.signals[sig], values, err_msg=sig)
    assert runs["single"].metrics["pes_amp_um"] == runs["direct"].metrics["pes_amp_um"]


CLAIM = """import sys
from hdd_bench.run.graph.domain import DomainError, claim_domain
try:
    print("claimed", claim_domain(int(sys.argv[1]), role=sys.argv[2]))
except DomainError as exc:
    print("refused:", exc)
"""


def _claim_elsewhere(domain: int, role: str) -> str:
    """What another process is told when it claims ``domain`` in ``role``."""
    r = subprocess.run([sys.executable, "-c", CLAIM, str(domain), role], capture_output=True, text=True, timeout=60,
                       env=env_without_domain())
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr[-2000:]
    return r.stdout.strip()


def test_one_bench_per_node_set_also_within_one_process(monkeypatch):
    """The domain claims behind "one campaign at a time": a node set and a bench on it in this
    process, what other processes are then told, and what each release frees."""
    monkeypatch.delenv("ROS_DOMAIN_ID", raising=False)     # claim_domain exports it; restored afterwards
    n = claim_domain(role="nodes")                         # a node set of this process, in a free domain
    claims = [n]
    try:
        claims.append(claim_domain(n, role="join"))        # a bench on it
        with pytest.raises(DomainError, match="another bench is running a campaign on these nodes"):
            claim_domain(n, role="join")                   # a second bench on it, in this same process
        assert _claim_elsewhere(n, "join").startswith(f"refused: ROS domain {n}: another bench is running")
        assert _claim_elsewhere(n, "bench").startswith(f"refused: ROS domain {n} is in use by another bench")
        release_domain(claims.pop())                       # the bench ends; the node set stays up
        assert _claim_elsewhere(n, "bench").startswith("refused:")
        assert _claim_elsewhere(n, "join") == f"claimed {n}"
        release_domain(claims.pop())                       # the node set ends
        # a bench slot held on nodes started by hand (no node set claim): a bench of its own is refused
        claims.append(claim_domain(n, role="join"))
        assert _claim_elsewhere(n, "bench").startswith(f"refused: ROS domain {n} is in use by another bench")
        release_domain(claims.pop())
        assert _claim_elsewhere(n, "bench") == f"claimed {n}"
    finally:
        for d in reversed(claims):
            release_domain(d)


def _wait_for_domain(log: Path, proc: subprocess.Popen, timeout: float = 60.0) -> int:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        m = re.search(r"ROS_DOMAIN_ID=(\d+)", log.read_text())
        if m:
            return int(m.group(1))
        assert proc.poll() is None, f"hdd-launch ended: {proc.returncode}"
        time.sleep(0.1)
    raise AssertionError(f"hdd-launch printed no domain in {timeout:.0f} s: {log.read_text()}")


def _bench_node(campaign: Path, out: Path, domain: int) -> subprocess.CompletedProcess:
    env = {**env_without_domain(), "ROS_DOMAIN_ID": str(domain)}
    return subprocess.run([str(BIN / "bench_node"), "--ros-args", "-p", f"campaign:={campaign}", "-p", f"out:={out}"],
                          env=env, capture_output=True, text=True, timeout=180, cwd=out.parent)


def test_a_node_set_kept_up_takes_campaigns_from_bench_node_one_at_a_time(tmp_path, monkeypatch):
    monkeypatch.delenv("ROS_DOMAIN_ID", raising=False)     # claim_domain below exports it; restored afterwards
    log, err = tmp_path / "launch.out", tmp_path / "launch.err"
    with open(log, "w") as fo, open(err, "w") as fe:
        launch = subprocess.Popen([str(BIN / "hdd-launch"), "--mode", "processes",
                                   "--nodes", "shaker,drive_plant,accel_pair,servo", "--out", str(tmp_path / "launch")],
                                  stdout=fo, stderr=fe,
                                  env=env_without_domain(), cwd=tmp_path, start_new_session=True)
    me = psutil.Process(launch.pid)
    children, held = [], None
    try:
        domain = _wait_for_domain(log, launch)
        children = me.children(recursive=True)
        assert len(children) == 4, [c.cmdline() for c in children]
        camp = tmp_path / "tiny.yaml"
        camp.write_text(TINY)
        r = _bench_node(camp, tmp_path / "first", domain)
        assert r.returncode == 0, r.stderr[-2000:]
        bag = read_run_bag(tmp_path / "first" / "sine100_fb")
        assert bag.status["status"] == "ok" and bag.status["samples"] == 1000
        assert bag.config["mode"] == "external" and bag.status["ros_domain_id"] == domain

        # one at a time: while a bench holds the node set's bench slot, another is refused
        held = claim_domain(domain, role="join")
        r = _bench_node(camp, tmp_path / "refused", domain)
        assert r.returncode == 2, r.stdout + r.stderr[-2000:]
        assert "Traceback" not in r.stderr
        assert f"ROS domain {domain}: another bench is running a campaign on these nodes" in r.stderr
        assert not (tmp_path / "refused" / "sine100_fb").exists()
        release_domain(held)
        held = None

        # the slot is free again: the same nodes take the next campaign
        r = _bench_node(camp, tmp_path / "second", domain)
        assert r.returncode == 0, r.stderr[-2000:]
        second = read_run_bag(tmp_path / "second" / "sine100_fb")
        assert second.status["status"] == "ok"
        np.testing.assert_array_equal(second.signal("pes"), bag.signal("pes"))   # no state carried over
        assert all(c.is_running() for c in children) and launch.poll() is None

        # a campaign file with a mistake: refused before anything runs, the file named, no traceback
        bad = tmp_path / "bad.yaml"
        bad.write_text(TINY.replace("sine100", "sine101"))
        r = _bench_node(bad, tmp_path / "bad", domain)
        assert r.returncode == 2, r.stdout + r.stderr[-2000:]
        assert "Traceback" not in r.stderr
        assert str(bad) in r.stderr and "profile 'sine101' is not a named profile" in r.stderr
        # and a domain that is no number (a typo of the one printed)
        r = subprocess.run([str(BIN / "bench_node"), "--ros-args", "-p", f"campaign:={camp}", "-p",
                            f"out:={tmp_path / 'typo'}"], env={**env_without_domain(), "ROS_DOMAIN_ID": f"{domain}x"},
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr[-2000:]
        assert f"ROS_DOMAIN_ID='{domain}x' is not a number" in r.stderr

        # Ctrl-C stops the launcher and every node it started
        launch.send_signal(signal.SIGINT)
        launch.wait(timeout=60)
        assert launch.returncode == 130, err.read_text()
        assert "Traceback" not in err.read_text()
        gone, alive = psutil.wait_procs(children, timeout=10)
        assert not alive, [c.cmdline() for c in alive]
    finally:        # never leave a node set behind, whatever the outcome
        if held is not None:
            release_domain(held)
        for c in children:
            if c.is_running():
                c.kill()
        if launch.poll() is None:
            os.killpg(launch.pid, signal.SIGKILL)
            launch.wait()
