"""A run's status as data: every bag's status record and summary.json carry ``run_status``
(state, reason, node, t_s, cause, restarts, DAC saturation) beside the human string; a bag
written before it existed reads with the same fields, derived from its string."""
import json
import sys
from pathlib import Path

import pytest

from hdd_bench.analysis.metrics import analyze_run
from hdd_bench.bags import writer as writer_module
from hdd_bench.bags.reader import read_run_bag
from hdd_bench.bags.status import CAUSES, RunStatus, parse_status
from hdd_bench.campaigns.campaign import summarize
from hdd_bench.run.build import build_run
from hdd_bench.run.direct import run_direct
from hdd_bench.run.session import Bench
from hdd_common.topics import STATUS_TOPIC

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import user_controllers as uc  # noqa: E402 - from tests/, put on sys.path above

RUN = {"duration_s": 0.02, "settle_s": 0.0}


def _unstable(tmp_path, name="diverged"):
    """A slow runaway the PES limit stops (tests/test_faults.py: servo gain 0.01, pole at 25 Hz)."""
    cfg = build_run("sine100", "fb", layers=[("test", {"servo": {"gain_scale": 0.01}})],
                    bench={"allow_unstable": True, "duration_s": 0.5, "settle_s": 0.0})
    return run_direct(cfg, tmp_path / name), cfg


def _record(path: Path) -> dict:
    """The bag's status record as written (its last message's JSON, also in metadata.yaml)."""
    return read_run_bag(path, topics={STATUS_TOPIC}).status


def test_an_ok_run_records_ok_with_its_dac_count(tmp_path):
    cfg = build_run("sine100", "fb", bench=RUN)
    run_direct(cfg, tmp_path / "ok")
    record = _record(tmp_path / "ok")
    assert record["run_status"] == {"state": "ok", "reason": "", "node": None, "t_s": None, "cause": None,
                                    "restarts": {}, "dac_saturated_samples": 0}
    st = read_run_bag(tmp_path / "ok").run_status
    assert st == RunStatus("ok") and st.ok
    assert summarize(tmp_path, {})["runs"]["ok"]["run_status"] == record["run_status"]


def test_a_diverged_run_records_the_cause_and_the_time_the_pes_limit_stopped_it(tmp_path):
    res, cfg = _unstable(tmp_path)
    assert res.status.startswith("failed: diverged: |PES| = ")
    st = read_run_bag(res.bag).run_status
    assert (st.state, st.cause, st.node) == ("failed", "diverged", None)
    assert st.reason == res.status[len("failed: "):]
    # the sample that failed it is the bag's last
    assert st.t_s == pytest.approx((res.samples - 1) * cfg.ts, abs=1e-9)
    assert analyze_run(read_run_bag(res.bag))["run_status"] == st.to_json()


def test_a_controller_fault_records_the_controller_its_reason_and_the_time(tmp_path):
    with Bench("direct", tmp_path, controllers={"raises": uc.RAISES}) as bench:
        out = bench.run("sine100", ["servo", "raises"], duration_s=0.02, bench={"settle_s": 0.0})
    assert out.run_status == RunStatus("failed", "raised RuntimeError: the plugin's own bug", "raises",
                                       uc.FAIL_AT * 50e-6, "controller")
    assert _record(out.bag)["run_status"] == out.run_status.to_json()
    assert out.to_json()["run_status"] == out.run_status.to_json()
    json.dumps(out.to_json())           # all of it is JSON


def test_a_bag_written_before_the_record_held_run_status_reads_the_same_fields(tmp_path, monkeypatch):
    """The bag is written as the bench wrote them before: the status record without ``run_status``."""
    with Bench("direct", tmp_path / "new", controllers={"raises": uc.RAISES}) as bench:
        new = bench.run("sine100", ["servo", "raises"], duration_s=0.02, bench={"settle_s": 0.0})
    new_diverged, _ = _unstable(tmp_path, "new_diverged")
    with monkeypatch.context() as m:
        m.setattr(writer_module, "with_run_status", lambda record, controllers=(): dict(record))
        with Bench("direct", tmp_path / "old", controllers={"raises": uc.RAISES}) as bench:
            old = bench.run("sine100", ["servo", "raises"], duration_s=0.02, bench={"settle_s": 0.0})
        old_diverged, _ = _unstable(tmp_path, "old_diverged")
    for old_bag, new_bag in ((old.bag, new.bag), (old_diverged.bag, new_diverged.bag)):
        assert "run_status" not in _record(old_bag)
        assert read_run_bag(old_bag).run_status == read_run_bag(new_bag).run_status
        assert analyze_run(read_run_bag(old_bag))["run_status"] == read_run_bag(new_bag).run_status.to_json()


@pytest.mark.parametrize("text, controllers, fields", [
    ("ok", (), ("ok", "", None, None, None)),
    ("failed: my_ff: raised ValueError: bad (t=1 s) (t=0.002000 s)", ("servo", "my_ff"),
     ("failed", "raised ValueError: bad (t=1 s)", "my_ff", 0.002, "controller")),
    ("failed: my_ff: command nan is not a finite number (t=0.002000 s)", ("servo", "my_ff"),
     ("failed", "command nan is not a finite number", "my_ff", 0.002, "controller")),
    ("failed: fxlms_ff: diverged: ||w|| = 12 > fxlms_ff.weight_limit (t=0.500000 s)", ("servo", "fxlms_ff"),
     ("failed", "diverged: ||w|| = 12 > fxlms_ff.weight_limit", "fxlms_ff", 0.5, "diverged")),
    ("failed: diverged: not finite at t=0.012000 s", ("servo",),
     ("failed", "diverged: not finite at t=0.012000 s", None, 0.012, "diverged")),
    ("failed: drive_plant stopped at t=0.250000 s (killed by signal 9)", ("servo",),
     ("failed", "drive_plant stopped at t=0.250000 s (killed by signal 9)", "drive_plant", 0.25, "node_stopped")),
    ("failed: servo, iir_ff stalled at t=0.100000 s: no new sample for 10 s, waiting for /servo/command",
     ("servo", "iir_ff"), ("failed", "servo, iir_ff stalled at t=0.100000 s: no new sample for 10 s, waiting for "
                           "/servo/command", "servo, iir_ff", 0.1, "stalled")),
    ("failed: servo: no answer in 30 s", ("servo",), ("failed", "no answer in 30 s", "servo", None, "graph")),
    ("failed: servo: /drive/pes: sample 5 arrived while 4 was expected (t=0.000250 s)", ("servo",),
     ("failed", "/drive/pes: sample 5 arrived while 4 was expected", "servo", 0.00025, "graph")),
    ("failed: disk full at t=1.500000 s: the bag keeps 30000 samples", ("servo",),
     ("failed", "disk full at t=1.500000 s: the bag keeps 30000 samples", None, 1.5, "disk_full")),
    ("failed: interrupted at t=0.300000 s", ("servo",), ("failed", "interrupted at t=0.300000 s", None, 0.3,
                                                         "interrupted")),
    ("failed: not run: the disk filled during sine100_fb", ("servo",),
     ("not_run", "the disk filled during sine100_fb", None, None, None)),
    ("failed: DAC saturated: 3 samples beyond -5..5 V, the first at t=0.010000 s (bench.dac_saturation: fail)",
     ("servo",), ("failed", "DAC saturated: 3 samples beyond -5..5 V, the first at t=0.010000 s "
                            "(bench.dac_saturation: fail)", None, 0.01, "dac_saturation")),
    ("failed: the bench stopped while writing this bag; recovered 10 whole samples (t < 0.000500 s) from the MCAP's "
     "complete chunks", ("servo",), ("failed", "the bench stopped while writing this bag; recovered 10 whole samples "
                                     "(t < 0.000500 s) from the MCAP's complete chunks", None, None, "unfinished")),
    ("failed: worker tcp://127.0.0.1:4001 (pid 7) died while running it", ("servo",),
     ("failed", "worker tcp://127.0.0.1:4001 (pid 7) died while running it", None, None, "worker_died")),
    ("failed: something new", ("servo",), ("failed", "something new", None, None, "other")),
])
def test_the_status_string_parses_into_its_fields(text, controllers, fields):
    assert parse_status(text, controllers) == (fields[0], fields[1], fields[2], fields[3], fields[4])
    assert fields[4] is None or fields[4] in CAUSES


def test_an_old_record_gives_its_restarts_and_saturation_count():
    st = RunStatus.of_record({"status": "ok", "node_restarts": {"servo": "no answer in 30 s"},
                              "dac_saturated_samples": 12}, ("servo",))
    assert st == RunStatus("ok", restarts={"servo": "no answer in 30 s"}, dac_saturated_samples=12)
    assert RunStatus.from_json(json.loads(json.dumps(st.to_json()))) == st
