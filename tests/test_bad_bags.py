"""A corpus of bags the bench did not write, or wrote and then lost part of: analyze, replay and
report each refuse them with a message that names the bag and what is wrong, never a traceback,
and a campaign folder with some broken or failed runs still reports the rest."""
import json
import shutil

import numpy as np
import pytest
from rosbags.rosbag2 import Writer
from rosbags.rosbag2.enums import StoragePlugin

from hdd_bench.bags.format import TYPESTORE, string_msg
from hdd_bench.bags.writer import RunBagWriter
from hdd_bench.campaigns.campaign import summarize
from hdd_bench.cli.commands import main
from hdd_bench.reports.campaign_report import write_report
from hdd_bench.run.build import build_run
from hdd_bench.run.direct import run_direct
from hdd_common.topics import CONFIG_TOPIC, TOPIC_BY_NAME


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    cfg = build_run("sine200", "fb", bench={"duration_s": 0.12, "settle_s": 0.02})
    path = tmp_path_factory.mktemp("good") / cfg.run_id
    run_direct(cfg, path)
    return path


def _copy_with_mcap(good, dest, cut=None):
    shutil.copytree(good, dest)
    (mcap,) = dest.glob("*.mcap")
    if cut is not None:
        data = mcap.read_bytes()
        mcap.write_bytes(data[: int(len(data) * cut)])
    return dest


def _foreign(dest, topics):
    with Writer(dest, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        for name, msgtype, data in topics:
            c = w.add_connection(name, msgtype, typestore=TYPESTORE)
            w.write(c, 0, data)
    return dest


def _wrong_type(dest):
    config = json.dumps({"format": "hdd_bench.run/1", "run_id": "x", "topics": ["/drive/pes"]})
    return _foreign(dest, [(CONFIG_TOPIC, "std_msgs/msg/String", string_msg(config)),
                           ("/drive/pes", "std_msgs/msg/String", string_msg("1.0"))])


def _missing_topic(dest):
    topics = [TOPIC_BY_NAME["/drive/pes"]]
    w = RunBagWriter(dest, topics, {"run_id": "x", "params": {"bench": {"sample_time_s": 5e-5}},
                                    "topics": ["/drive/pes", "/base/accel"]})
    w.write_samples(np.arange(3, dtype=np.int64) * 50_000,
                    {"pes_adc": np.zeros(3), "pes": np.ones(3), "track": np.zeros(3)})
    w.close({"status": "ok", "samples": 3})
    return dest


CORPUS = {
    # name: (builder(good, dest) -> path given to the command, words the message must contain)
    "empty file": (lambda g, d: (d.write_bytes(b""), d)[1], "directory"),
    "empty folder": (lambda g, d: (d.mkdir(), d)[1], "no metadata.yaml"),
    "empty mcap": (lambda g, d: _copy_with_mcap(g, d, cut=0.0), "cannot be read"),
    "truncated mcap": (lambda g, d: _copy_with_mcap(g, d, cut=0.4), "cannot be read"),
    "garbage metadata": (lambda g, d: (d.mkdir(), (d / "metadata.yaml").write_text("not: a bag\n"), d)[2],
                         "cannot be read"),
    "another program's bag": (lambda g, d: _foreign(d, [("/chatter", "std_msgs/msg/String", string_msg("hi"))]),
                              f"no {CONFIG_TOPIC} topic"),
    "topic of an unexpected type": (lambda g, d: _wrong_type(d), "/drive/pes has type std_msgs/msg/String"),
    "topic missing": (lambda g, d: _missing_topic(d), "['/base/accel']"),
}


@pytest.mark.parametrize("case", list(CORPUS))
@pytest.mark.parametrize("command", ["analyze", "replay"])
def test_bad_bag_is_refused_plainly(case, command, good, tmp_path, capsys):
    build, words = CORPUS[case]
    path = build(good, tmp_path / "bad")
    code = main([command, str(path)])
    err = capsys.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err and str(path) in err and words in err, err


def test_report_of_a_folder_with_broken_and_failed_runs_lists_them_and_reports_the_rest(good, tmp_path, capsys):
    out = tmp_path / "campaign"
    out.mkdir()
    shutil.copytree(good, out / "sine200_fb")
    _copy_with_mcap(good, out / "sine100_fb", cut=0.4)            # a bag cut short on the way
    cfg = build_run("sine40", "fb", bench={"duration_s": 0.12, "settle_s": 0.02})
    RunBagWriter(out / cfg.run_id, [], {**cfg.to_json(), "topics": [], "samples": 0}).close(
        {"status": "failed: not run: stopped by a test", "samples": 0})
    header = {"campaign": "mixed", "description": "", "config_hash": "x", "version": "0"}
    (out / "summary.json").write_text(json.dumps(summarize(out, header)))
    assert main(["report", str(out)]) == 0
    md = (out / "report.md").read_text()
    assert "3 runs, 1 ok, 2 failed" in md
    failed = md[md.index("## Failed runs"):md.index("## Paper against bench")]
    assert "sine100_fb | failed: unreadable bag" in failed and "sine40_fb | failed: not run: stopped by a test" in failed
    assert "| PES, sine200 at 1 G [um] (Table 6.1) | rigid_once | 3.63 |" in md       # the good run is still compared


def test_report_of_a_folder_with_no_good_run_says_so(tmp_path):
    out = tmp_path / "campaign"
    out.mkdir()
    (out / "summary.json").write_text(json.dumps({"campaign": "none", "config_hash": "x", "version": "0",
                                                  "runs": {}}))
    write_report(out)
    assert "No run finished ok" in (out / "report.md").read_text()
