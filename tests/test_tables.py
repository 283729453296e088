"""The command line's results as text (hdd_bench.reports.tables), the errors it prints as one line,
and the message classes taken from a type string: each said once, for every command that uses it."""
import subprocess
import sys
from pathlib import Path

import pytest

from hdd_bench.reports.tables import campaign_lines, failed_runs, metrics_lines

SUMMARY = {"campaign": "tiny", "runs": {"sine100_fb": {"status": "ok"},
                                        "sine100_dob": {"status": "failed: disturbance_observer: diverged at t=0.1 s"},
                                        "sine40_fb": {}}}


def test_a_campaigns_outcome_names_its_failed_runs_with_their_status():
    assert failed_runs(SUMMARY) == ["sine100_dob", "sine40_fb"]       # a run with no status did not end ok
    assert campaign_lines(SUMMARY, Path("out")) == [
        "campaign tiny: 3 runs, 2 failed; summary out/summary.json, report out/report.md",
        "  sine100_dob: failed: disturbance_observer: diverged at t=0.1 s",
        "  sine40_fb: None"]


def test_hdd_launch_and_bench_node_print_the_campaigns_outcome_as_hdd_bench_does():
    # in a process of its own: the launcher's module sets how its process takes a Ctrl-C
    code = ("import sys; from pathlib import Path; from hdd_bench.cli.launch import campaign_status; "
            f"sys.exit(campaign_status({SUMMARY!r}, Path('out')))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 1, r.stderr
    assert r.stdout.splitlines() == campaign_lines(SUMMARY, Path("out"))


def test_a_runs_metrics_show_what_the_run_measured():
    m = {"status": "ok", "samples": 6000, "drive_freq_hz": 100.0, "pes_amp_um": 3.0991, "base_accel_amp_g": 1.0,
         "pes_rms_um": 2.1912, "pes_peak_um": 3.115, "pes_3sigma_um": 6.574, "base_accel_rms_g": 0.7071}
    assert metrics_lines(m) == ["  status ok, 6000 samples",
                                "  PES amplitude at 100 Hz: 3.099 um (base 1.000 G)",
                                "  PES RMS 2.191 um, peak 3.115 um, 3-sigma 6.574 um, base RMS 0.707 G"]
    # a run that stopped before its analysed window: its status only
    assert metrics_lines({"status": "failed: diverged", "samples": 12, "pes_rms_um": None}) == [
        "  status failed: diverged, 12 samples"]


def test_the_errors_a_user_causes_are_caught_without_importing_rclpy():
    code = ("import sys; from hdd_bench.cli.errors import user_errors; "
            "print(sorted(e.__name__ for e in user_errors()), 'rclpy' in sys.modules)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["['BagError',", "'ConfigError',", "'DomainError',", "'GraphError']", "False"]


def test_a_message_class_comes_from_its_type_string():
    from geometry_msgs.msg import Vector3Stamped

    from hdd_common.topics import TOPIC_BY_NAME, message_class, msgtype_class
    assert msgtype_class("geometry_msgs/msg/Vector3Stamped") is Vector3Stamped
    assert message_class(TOPIC_BY_NAME["/drive/pes"]) is Vector3Stamped
    with pytest.raises(ImportError):
        msgtype_class("no_such_msgs/msg/Thing")
    with pytest.raises(AttributeError):
        msgtype_class("geometry_msgs/msg/NoSuchMessage")
