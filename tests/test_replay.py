"""Replay: a reader in another process receives every recorded message, in order, with the
recorded stamps, and /clock follows them; a reader the replay cannot vouch for (a default-QoS
queue of 10, best-effort, a depth it is not told) is named before anything is sent, a lossless
replay refuses it, and the replay never claims more than it knows: an "up to N missed" figure only
where it bounds the loss, the rate it reached, and exactly the decimated samples."""
import itertools
import json
import os
import re
import subprocess
import sys
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest

from hdd_bench.bags.format import bag_topics
from hdd_bench.bags.reader import read_run_bag
from hdd_bench.run.build import build_run
from hdd_bench.run.direct import run_direct
from hdd_bench.run.graph.domain import claim_domain, release_domain
from hdd_bench.run.replay import ALL, ReaderQoS, ReplaySummary, decimation, reader_fix, reader_shortfall

READER = str(Path(__file__).with_name("replay_reader.py"))
RATE_LINE = re.compile(r"^replayed (\d+) messages from \S+ of [\d.e+-]+ s in [\d.]+ s: [\d.e+-]+x real time "
                       r"\(asked ([\d.]+)x", re.MULTILINE)


@pytest.fixture(scope="module")
def short_bag(tmp_path_factory):
    """0.05 s of a recorded run: 1000 messages on each of six sample topics; ``types`` of the
    sample topics, ``stamps`` of each, and ``log_times`` of every message in the bag."""
    out = tmp_path_factory.mktemp("replay") / "bag"
    run_direct(build_run("sine100", "fb", bench={"duration_s": 0.05, "settle_s": 0.005}), out)
    bag = read_run_bag(out)
    topics = [t for t in bag.stamps_ns if not t.startswith("/bench/")]
    from rosbags.rosbag2 import Reader
    with Reader(out) as reader:
        log_times = [(c.topic, stamp) for c, stamp, _d in reader.messages()]
    return {"path": out, "types": {t: bag_topics(bag.config)[t].msgtype for t in topics},
            "stamps": {t: bag.stamps_ns[t] for t in topics}, "log_times": log_times}


def _clock_count(stamps) -> int:
    """One /clock per change of log time, as the replay sends it."""
    return 1 + sum(a != b for a, b in itertools.pairwise(stamps))


def _counts(stamps: dict, n_clock: int) -> dict:
    """Messages per topic of ``stamps`` (per sample topic), with ``n_clock`` on /clock."""
    return {**{t: int(len(s)) for t, s in stamps.items()}, "/clock": n_clock}


@pytest.fixture
def graph():
    """A ROS domain of the test's own and the environment that puts a process in it."""
    domain = claim_domain()
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    for v in ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE"):
        env.pop(v, None)
    try:
        yield env
    finally:
        release_domain(domain)


@contextmanager
def reader(tmp_path, env, types, name="replay_listener", history="all", depth=10, reliability="reliable",
           delay_s=0.0, profile=None, expect=None):
    """A reader process (tests/replay_reader.py); yields ``result()``, which tells it the replay is
    over, waits until it holds ``expect`` (messages per topic) or has taken what its queue holds,
    and returns the stamps it got per topic.  The process is ended whatever happens."""
    out, stop = tmp_path / f"{name}.json", tmp_path / f"{name}.stop"
    cfg = {"name": name, "topics": types, "history": history, "depth": depth, "reliability": reliability,
           "delay_s": delay_s, "out": str(out), "stop": str(stop), "idle_s": 3.0, "deadline_s": 150,
           "expect": expect}
    proc_env = {**env, "FASTRTPS_DEFAULT_PROFILES_FILE": str(profile)} if profile else env
    for f in (out, stop):               # a reader of the same name before this one
        f.unlink(missing_ok=True)
    proc = subprocess.Popen([sys.executable, READER, json.dumps(cfg)], env=proc_env)

    def result() -> dict:
        stop.write_text("")
        proc.wait(timeout=170)
        return json.loads(out.read_text())
    try:
        yield result
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=30)


def run_replay(env, bag, *args, timeout=180):
    r = subprocess.run([sys.executable, "-m", "hdd_bench.cli", "replay", str(bag), *args], env=env,
                       capture_output=True, text=True, timeout=timeout)
    print(f"replay {' '.join(args)}: exit {r.returncode}\n{r.stderr}")
    return r


# --- who gets every message: the rules, without a graph ----------------------------------------

DEFAULT_QOS = ReaderQoS("RELIABLE", "KEEP_LAST", 10, "VOLATILE")
REPORTED_BY_FAST_DDS = ReaderQoS("RELIABLE", "UNKNOWN", 0, "VOLATILE")     # what discovery shows of any reader


def test_a_queue_shallower_than_the_messages_sent_is_named_with_the_depth_and_the_decimation_that_fit():
    problem = reader_shortfall(DEFAULT_QOS, 8000)
    assert "holds 10 of the 8000 messages" in problem
    fix = reader_fix(DEFAULT_QOS, 8000, 8000)
    assert "history KEEP_ALL (or KEEP_LAST depth >= 8000)" in fix and "--decimate 800 (10 messages)" in fix
    assert "--max-rate" in fix
    # ceil(8001 / 801) = 10: the decimation offered always fits the queue
    assert "--decimate 801 (10 messages)" in reader_fix(DEFAULT_QOS, 8001, 8001)


def test_only_a_queue_that_keeps_all_it_is_sent_is_vouched_for():
    assert reader_shortfall(ReaderQoS("RELIABLE", "KEEP_ALL", 0, "VOLATILE"), 8000) is None
    assert reader_shortfall(ReaderQoS("RELIABLE", "KEEP_ALL", 0, "VOLATILE"), None) is None      # --loop
    assert reader_shortfall(ReaderQoS("RELIABLE", "KEEP_LAST", 8000, "VOLATILE"), 8000) is None
    assert "--loop" in reader_shortfall(ReaderQoS("RELIABLE", "KEEP_LAST", 10**6, "VOLATILE"), None)
    assert reader_shortfall(DEFAULT_QOS, 10) is None            # decimated to what the queue holds
    assert "best-effort" in reader_shortfall(ReaderQoS("BEST_EFFORT", "KEEP_LAST", 10**6, "VOLATILE"), 10)
    assert "reliability RELIABLE" in reader_fix(ReaderQoS("BEST_EFFORT", "KEEP_LAST", 10, "VOLATILE"), 8000, 8000)
    late = ReaderQoS("RELIABLE", "KEEP_ALL", 0, "TRANSIENT_LOCAL")
    assert "gets nothing" in reader_shortfall(late, 10) and "VOLATILE" in reader_fix(late, 10, 10)


def test_a_depth_discovery_does_not_report_counts_only_as_the_user_states_it():
    assert "not reported" in reader_shortfall(REPORTED_BY_FAST_DDS, 1000)
    assert "--reader-depth all (or 1000)" in reader_fix(REPORTED_BY_FAST_DDS, 1000, 1000)
    assert reader_shortfall(REPORTED_BY_FAST_DDS, 1) is None        # any queue holds one message
    assert reader_shortfall(REPORTED_BY_FAST_DDS, 1000, declared=ALL) is None
    assert reader_shortfall(REPORTED_BY_FAST_DDS, 1000, declared=1000) is None
    assert "holds 999 of the 1000" in reader_shortfall(REPORTED_BY_FAST_DDS, 1000, declared=999)


def test_max_rate_becomes_the_decimation_that_keeps_each_topic_under_it():
    span = 7999 * 50_000            # 8000 samples at 20 kHz [ns]
    assert decimation(8000, span) == 1
    assert decimation(8000, span, max_rate=1000, rate=0.5) == 10          # 10 000 msg/s at 0.5x -> 1000
    assert decimation(8000, span, max_rate=1000, rate=1.0) == 20
    assert decimation(8000, span, max_rate=999, rate=0.5) == 11
    assert decimation(8000, span, decimate=30, max_rate=1000, rate=0.5) == 30     # the larger wins
    assert decimation(1, 0, max_rate=1.0) == 1


def test_the_summary_says_the_rate_reached_and_when_it_fell_short():
    def summary(sim_s, wall_s, waited_s):
        return ReplaySummary(Path("bag"), 56002, sim_s, wall_s, waited_s, 1.0, {}, False, [], [], [])
    slow = summary(0.4, 12.3, 0.0).rate_text()
    assert slow.startswith("of 0.4 s in 12.3 s: 0.033x real time (asked 1x; fell short: publishing here takes "
                           "220 us a message, 1x needs 7 us")
    assert "waiting for readers to acknowledge" in summary(0.4, 12.3, 11.0).rate_text()
    assert "fell short" not in summary(0.4, 0.4, 0.0).rate_text()
    assert "no reader was matched" in str(summary(0.4, 0.4, 0.0))


def test_bad_options_are_refused_with_the_fix(short_bag):
    from hdd_bench.run.replay import replay_bag as replay
    for kwargs, words in [({"decimate": 0}, "--decimate 0"), ({"max_rate": -1.0}, "--max-rate -1.0"),
                          ({"reader_depth": "deep"}, "--reader-depth deep"), ({"rate": 0}, "--rate 0")]:
        with pytest.raises(ValueError, match=re.escape(words)):
            replay(short_bag["path"], **kwargs)


# --- in another process -------------------------------------------------------------------------

def test_replay_delivers_every_message_in_order_with_its_stamp(tmp_path, graph):
    cfg = build_run("sine100", "fb", bench={"duration_s": 0.02, "settle_s": 0.005})
    run_direct(cfg, tmp_path / "bag")
    bag = read_run_bag(tmp_path / "bag")
    topics = [t for t in bag.stamps_ns if not t.startswith("/bench/")]
    types = {t: bag_topics(bag.config)[t].msgtype for t in topics}
    from rosbags.rosbag2 import Reader
    with Reader(tmp_path / "bag") as r:
        n_clock = _clock_count([stamp for _c, stamp, _d in r.messages()])
    with reader(tmp_path, graph, types, history="last", depth=5000,
                expect=_counts({t: bag.stamps_ns[t] for t in topics}, n_clock)) as got:
        r = run_replay(graph, tmp_path / "bag", "--rate", "0.5", "--wait-subscribers", "1", "--reader-depth", "5000")
        got = got()
    assert r.returncode == 0, r.stderr[-2000:]
    for t in topics:
        np.testing.assert_array_equal(np.array(got[t], dtype=np.int64), bag.stamps_ns[t], err_msg=t)
    clocks = np.array(got["/clock"])
    assert np.all(np.diff(clocks) > 0)
    assert set(bag.stamps_ns["/drive/pes"].tolist()) <= set(clocks.tolist())
    rate = RATE_LINE.search(r.stderr)
    assert rate and rate.group(2) == "0.5", r.stderr
    assert re.search(r"^lossless: .*/replay_listener", r.stderr, re.MULTILINE), r.stderr


def test_replay_refuses_a_foreign_bag_plainly(tmp_path):
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "metadata.yaml").write_text("not: a bag\n")
    r = subprocess.run([sys.executable, "-m", "hdd_bench.cli", "replay", str(tmp_path / "junk")],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "Traceback" not in r.stderr and "junk" in r.stderr


def test_a_default_qos_reader_is_named_before_anything_is_sent_and_lossless_refuses_it(tmp_path, graph, short_bag):
    # a viewer's QoS (KEEP_LAST, depth 10) and a callback that sleeps: the replay cannot see the
    # depth (discovery does not report it), and could not vouch for 10 of 1000 if it could
    types = short_bag["types"]
    with reader(tmp_path, graph, types, name="viewer", history="last", depth=10, delay_s=0.001) as got:
        refused = run_replay(graph, short_bag["path"], "--wait-subscribers", "1")
        allowed = run_replay(graph, short_bag["path"], "--wait-subscribers", "1", "--allow-lossy-readers")
        got = got()
    assert refused.returncode == 2 and "Traceback" not in refused.stderr, refused.stderr[-3000:]
    err = refused.stderr
    assert "replay refused: lossless" in err and "nothing was sent" in err
    named = re.search(r"^  /viewer on 6 topics \(([^)]*)\), RELIABLE, history not reported", err, re.MULTILINE)
    assert named and set(named.group(1).split(", ")) == set(types), err
    assert "KEEP_ALL (or KEEP_LAST depth >= 1000)" in err and "--reader-depth all" in err
    assert "--decimate 100 --reader-depth 10" in err and "--allow-lossy-readers" in err
    assert "replaying" not in err and "replayed" not in err
    # accepted: replayed, never called lossless for it, and no number of what it missed
    assert allowed.returncode == 0, allowed.stderr[-3000:]
    err = allowed.stderr
    assert "replayed" in err and not re.search(r"^lossless", err, re.MULTILINE)
    assert re.search(r"^not known to be complete.*\n  /viewer on 6 topics, RELIABLE, history not reported", err,
                     re.MULTILINE), err
    assert "missed up to" not in err
    # what it got came from the second replay only, in order
    for t in types:
        assert np.all(np.diff(got[t]) > 0) and set(got[t]) <= set(short_bag["stamps"][t].tolist()), t


def test_a_deep_queue_reader_gets_every_message_and_no_alarm_is_raised(tmp_path, graph, short_bag):
    types, stamps = short_bag["types"], short_bag["stamps"]
    n_clock = _clock_count([s for _t, s in short_bag["log_times"]])
    for mode in (["--lossless"], ["--no-lossless"]):
        with reader(tmp_path, graph, types, name="recorder", history="all", expect=_counts(stamps, n_clock)) as got:
            r = run_replay(graph, short_bag["path"], "--wait-subscribers", "1", "--reader-depth", "all", *mode)
            got = got()
        assert r.returncode == 0, (mode, r.stderr[-3000:])
        for t in types:
            np.testing.assert_array_equal(np.array(got[t], dtype=np.int64), stamps[t], err_msg=f"{mode} {t}")
        assert len(got["/clock"]) == n_clock
        assert "missed" not in r.stderr and "cannot vouch" not in r.stderr and "not known" not in r.stderr
        assert re.search(r"/recorder \(7 topics\)", r.stderr), r.stderr      # /clock too


# A deliberately slow reader: KEEP_ALL, reliable, a callback that sleeps, and a middleware queue kept
# small (Fast DDS's default reader limits, lowered by a profile in its environment only), so a short
# bag already leaves it behind at the DDS level, where the replay's publishers would overwrite what
# it has not acknowledged.
SMALL_READER_QUEUE = """<?xml version="1.0" encoding="UTF-8" ?>
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_reader profile_name="small_queue" is_default_profile="true">
    <topic><resourceLimitsQos><max_samples>50</max_samples><max_instances>1</max_instances>
      <max_samples_per_instance>50</max_samples_per_instance><allocated_samples>50</allocated_samples>
    </resourceLimitsQos></topic>
  </data_reader>
</profiles>
"""


def _replay_to_slow_reader(tmp_path, graph, short_bag, delay_s, *replay_args):
    (tmp_path / "small.xml").write_text(SMALL_READER_QUEUE)
    sent = _counts(short_bag["stamps"], _clock_count([s for _t, s in short_bag["log_times"]]))
    with reader(tmp_path, graph, short_bag["types"], name="slow_reader", history="all", delay_s=delay_s,
                profile=tmp_path / "small.xml", expect=sent) as got:
        r = run_replay(graph, short_bag["path"], "--wait-subscribers", "1", "--window", "100", "--reader-depth", "all",
                       *replay_args, timeout=120)
        got = got()
    got = {t: len(v) for t, v in got.items()}
    print(f"sent {sent}; got {got}")
    return r, sent, got


def test_lossless_replay_waits_for_a_slow_reader_in_another_process(tmp_path, graph, short_bag):
    r, sent, got = _replay_to_slow_reader(tmp_path, graph, short_bag, 0.001, "--rate", "1")
    assert r.returncode == 0, r.stderr[-3000:]
    assert re.search(r"^lossless: .*/slow_reader", r.stderr, re.MULTILINE) and RATE_LINE.search(r.stderr), r.stderr
    assert got == sent


def test_paced_replay_never_claims_success_when_a_reader_missed_messages(tmp_path, graph, short_bag):
    # 5 ms a message: the reader cannot catch up within the replay's short look at a full window
    r, sent, got = _replay_to_slow_reader(tmp_path, graph, short_bag, 0.005, "--rate", "1000", "--no-lossless")
    short = {t: sent[t] - got[t] for t in sent if got[t] < sent[t]}
    if not short:
        assert r.returncode == 0, r.stderr[-3000:]
        return
    assert r.returncode == 1, f"the reader missed {short} and the replay said: {r.stderr[-3000:]}"
    assert "replayed" not in r.stderr and "Traceback" not in r.stderr
    assert re.search(r"^sent \d+ messages from .* real time .*; not every reader received them", r.stderr,
                     re.MULTILINE), r.stderr
    for t, missed in short.items():
        # the topic, the reader by its node's name, and an upper bound of what it missed
        line = re.search(rf"^  {re.escape(t)}: reader\(s\) [^:]*slow_reader[^:]*: may have missed up to (\d+) of "
                         rf"{sent[t]} messages", r.stderr, re.MULTILINE)
        assert line, (t, r.stderr[-3000:])
        assert int(line.group(1)) >= missed, (t, missed, line.group(0))


def _decimated(short_bag, every: int) -> tuple[dict, list]:
    """What a replay decimated by ``every`` sends: the stamps per sample topic, and the /clock
    stamps (each change of log time among the messages sent, /bench topics included)."""
    stamps = {t: s[::every] for t, s in short_bag["stamps"].items()}
    index = dict.fromkeys(short_bag["types"], 0)
    times = []
    for topic, stamp in short_bag["log_times"]:
        if topic in index:
            index[topic] += 1
            if (index[topic] - 1) % every:
                continue
        if not times or times[-1] != stamp:
            times.append(stamp)
    return stamps, times


def _others(short_bag) -> int:
    """The bag's messages that are not decimated (configuration, status)."""
    return sum(t not in short_bag["types"] for t, _s in short_bag["log_times"])


def test_decimate_sends_exactly_every_nth_sample_with_clock_following(tmp_path, graph, short_bag):
    stamps, clocks = _decimated(short_bag, 7)
    with reader(tmp_path, graph, short_bag["types"], name="plot", history="all",
                expect=_counts(stamps, len(clocks))) as got:
        r = run_replay(graph, short_bag["path"], "--wait-subscribers", "1", "--reader-depth", "all", "--decimate", "7")
        got = got()
    assert r.returncode == 0, r.stderr[-3000:]
    for t in stamps:
        np.testing.assert_array_equal(np.array(got[t], dtype=np.int64), stamps[t], err_msg=t)
    assert got["/clock"] == clocks
    assert int(RATE_LINE.search(r.stderr).group(1)) == sum(s.size for s in stamps.values()) + _others(short_bag)


def test_the_python_api_takes_max_rate_as_a_decimation(tmp_path, graph, short_bag):
    from hdd_bench import api
    stamps, clocks = _decimated(short_bag, 10)
    with reader(tmp_path, graph, short_bag["types"], name="live_plot", history="all",
                expect=_counts(stamps, len(clocks))) as got:
        # 20 kHz at 0.5x is 10 000 messages per wall second per topic; at most 1000: every 10th
        summary = api.replay(short_bag["path"], rate=0.5, max_rate=1000, wait_subscribers=1, reader_depth="all")
        got = got()
    assert summary.decimated == dict.fromkeys(short_bag["types"], 10)
    for t in stamps:
        np.testing.assert_array_equal(np.array(got[t], dtype=np.int64), stamps[t], err_msg=t)
    assert got["/clock"] == clocks
    assert summary.lossless and summary.published == sum(s.size for s in stamps.values()) + _others(short_bag)
    assert summary.asked_rate == 0.5 and summary.reached_rate is not None     # (its value: the machine's)
