"""``hdd_bench.api.read_run``: a run's samples as named arrays, checked against an independent
reading of the same bag (the ``mcap`` library's reader and rosbags' CDR deserializer), and the
bags it refuses."""
import shutil

import numpy as np
import pytest
from mcap.reader import make_reader
from rosbags.typesys import Stores, get_typestore

from hdd_bench.api import BagError, Bench, RunData, read_run
from hdd_bench.bags import RunBagWriter
from hdd_common.topics import TOPIC_BY_NAME

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
# the commands this run's controllers publish, by topic (their declarations: servo -> u_servo, iir_ff -> u_iir)
COMMANDS = {"/servo/command": "u_servo", "/iir_ff/command": "u_iir"}


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("read_run")
    outcome = Bench("direct", out).run("sine100", ["servo", "iir_ff"], duration_s=0.05, bench={"settle_s": 0.0})
    assert outcome.ok, outcome.status
    return outcome


def field(msg, dotted: str):
    for part in dotted.split("."):
        msg = getattr(msg, part)
    return msg


def independent(bag) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Every sample signal of the bag, by name, and each sample topic's header stamps [ns], decoded
    message by message with the mcap library and rosbags' deserializer."""
    values, stamps = {}, {}
    (mcap_file,) = bag.glob("*.mcap")
    with open(mcap_file, "rb") as fh:
        for schema, channel, message in make_reader(fh).iter_messages(log_time_order=False):
            topic = TOPIC_BY_NAME.get(channel.topic)
            fields = ({s: f for s, (f, _) in topic.signals.items()} if topic is not None else
                      {COMMANDS[channel.topic]: "vector.x"} if channel.topic in COMMANDS else None)
            if fields is None:
                continue                       # configuration, status
            msg = TYPESTORE.deserialize_cdr(message.data, schema.name)
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            assert stamp == message.log_time
            stamps.setdefault(channel.topic, []).append(stamp)
            for sig, f in fields.items():
                values.setdefault(sig, []).append(field(msg, f))
    return ({s: np.array(v) for s, v in values.items()},
            {t: np.array(v, dtype=np.int64) for t, v in stamps.items()})


def test_every_signal_is_the_bags_samples_decoded_message_by_message(run):
    data = read_run(run.bag)
    assert isinstance(data, RunData)
    values, stamps = independent(run.bag)
    assert set(data.signals) == set(values)
    assert {"pes_adc", "pes", "track", "base_accel", "accel_a", "accel_b", "base_accel_meas", "dac_v", "force",
            "u_cmd", "u_servo", "u_iir", "table_accel"} <= set(data.signals)
    for sig, expected in values.items():
        assert data[sig].dtype == np.float64
        np.testing.assert_array_equal(data[sig], expected, err_msg=sig)
    units = {s: u for t in TOPIC_BY_NAME.values() for s, (_, u) in t.signals.items()} | dict.fromkeys(COMMANDS.values(), "V")
    assert data.units == {s: units[s] for s in values}
    # one time axis: every topic's header stamps, which are k Ts
    n = run.samples
    assert n == 1000                                        # 0.05 s at 50 us
    for topic, st in stamps.items():
        np.testing.assert_array_equal(st, data.stamps_ns, err_msg=topic)
    np.testing.assert_array_equal(data.stamps_ns, np.arange(n, dtype=np.int64) * 50_000)
    np.testing.assert_array_equal(data.t_s, data.stamps_ns / 1e9)
    np.testing.assert_allclose(data.t_s, np.arange(n) * 50e-6, rtol=0, atol=1e-15)
    assert data.samples == n and data.ts == 50e-6


def test_the_status_and_the_configuration_are_the_runs(run):
    data = read_run(run.bag)
    assert data.status == run.run_status and data.status.ok
    assert data.status_record["status"] == run.status == "ok" and data.status_record["samples"] == run.samples
    assert data.run_id == run.run_id == "sine100_servo+iir_ff"
    assert data.profile == "sine100" and data.controllers == ("servo", "iir_ff")
    assert data.config["controller_set"] == "servo+iir_ff"
    assert data.config["params"]["bench"]["duration_s"] == 0.05 and data.config["params"]["bench"]["settle_s"] == 0.0
    assert {"servo", "iir_ff", "drive_plant", "shaker"} <= set(data.config["params"])
    assert data.weights == {}                               # neither controller records snapshots


def test_signals_restricts_what_is_read_and_decoded(run, monkeypatch):
    import hdd_bench.bags.mcap_bulk as bulk
    asked = []
    stream = bulk.stream_mcap

    def spy(path, topics=None, end=None):
        asked.append(None if topics is None else set(topics))
        return stream(path, topics, end)
    monkeypatch.setattr(bulk, "stream_mcap", spy)
    data = read_run(run.bag, signals=["pes", "u_iir"])
    assert list(data.signals) == ["pes", "u_iir"]
    values, _ = independent(run.bag)
    np.testing.assert_array_equal(data["pes"], values["pes"])
    np.testing.assert_array_equal(data["u_iir"], values["u_iir"])
    assert data.t_s.size == run.samples and data.status.ok
    samples = {"/drive/pes", "/iir_ff/command"}
    assert asked and all(a is not None and not (a - samples - {"/bench/run_config", "/bench/run_status",
                                                               "/servo/weights", "/iir_ff/weights"}) for a in asked)
    with pytest.raises(KeyError, match="no signal 'track' read; read: pes, u_iir"):
        data["track"]
    with pytest.raises(BagError, match="no signal 'injection_v' in this bag; it holds .*table_accel"):
        read_run(run.bag, signals=["pes", "injection_v"])      # a base-excitation run has no injection


def test_the_mcap_file_itself_reads_as_its_bag(run):
    (mcap_file,) = run.bag.glob("*.mcap")
    np.testing.assert_array_equal(read_run(mcap_file)["u_iir"], read_run(run.bag)["u_iir"])


def test_weights_snapshots_of_every_controller_that_records_them(tmp_path):
    """Snapshots as a graph run records them (out of time order between blocks), on the topics of
    two controllers: each is ``(k, w)`` in sample order, as the mcap library and rosbags read them."""
    ts_ns = 50_000
    config = {"run_id": "sine100_servo+fxlms_ff+my_ff", "profile": "sine100", "controllers": ["servo", "fxlms_ff", "my_ff"],
              "params": {"bench": {"sample_time_s": ts_ns * 1e-9}}, "topics": ["/drive/pes"]}
    w = RunBagWriter(tmp_path / "b", [TOPIC_BY_NAME["/drive/pes"]], config, weights=["/fxlms_ff/weights", "/my_ff/weights"])
    n = 400
    w.write_samples(np.arange(n, dtype=np.int64) * ts_ns, {"pes_adc": np.zeros(n), "pes": np.arange(n) * 1e-9,
                                                            "track": np.zeros(n)})
    rng = np.random.default_rng(7)
    snaps = {"/fxlms_ff/weights": (np.array([399, 99, 199, 299]), rng.normal(size=(4, 5))),
             "/my_ff/weights": (np.array([0, 399]), rng.normal(size=(2, 3)))}
    for topic, (ks, ws) in snaps.items():
        for k, row in zip(ks, ws):
            w.write_weights(topic, int(k) * ts_ns, row)
    w.close({"status": "ok", "samples": n})
    data = read_run(tmp_path / "b")
    expected = {}
    (mcap_file,) = (tmp_path / "b").glob("*.mcap")
    with open(mcap_file, "rb") as fh:
        for schema, channel, message in make_reader(fh).iter_messages():     # in log time order
            if channel.topic.endswith("/weights"):
                msg = TYPESTORE.deserialize_cdr(message.data, schema.name)
                stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
                expected.setdefault(channel.topic.split("/")[1], []).append((stamp // ts_ns, msg.position))
    assert set(data.weights) == set(expected) == {"fxlms_ff", "my_ff"}
    for name, rows in expected.items():
        k, ws = data.weights[name]
        np.testing.assert_array_equal(k, [r[0] for r in rows])
        np.testing.assert_array_equal(ws, np.array([r[1] for r in rows]))
    np.testing.assert_array_equal(data.weights["fxlms_ff"][0], [99, 199, 299, 399])
    np.testing.assert_array_equal(data["pes"], np.arange(n) * 1e-9)


def _foreign_mcap(path):
    from mcap.writer import Writer
    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start()
        sid = w.register_schema("Greeting", "jsonschema", b"{}")
        cid = w.register_channel("/chatter", "json", sid)
        w.add_message(cid, log_time=0, data=b'{"hello": 1}', publish_time=0)
        w.finish()
    return path


def test_a_foreign_mcap_is_refused_plainly(tmp_path):
    (tmp_path / "foreign").mkdir()
    mcap_file = _foreign_mcap(tmp_path / "foreign" / "foreign.mcap")
    for given in (mcap_file, mcap_file.parent):
        with pytest.raises(BagError, match="not a run bag the bench wrote") as err:
            read_run(given)
        assert err.value.__cause__ is None and "recover" not in str(err.value)
    garbage = tmp_path / "garbage.mcap"
    garbage.write_bytes(b"not an mcap file at all" * 10)
    with pytest.raises(BagError, match="not a run bag the bench wrote"):
        read_run(garbage)


def test_another_programs_rosbag2_bag_is_refused(tmp_path):
    from rosbags.rosbag2 import Writer
    from rosbags.rosbag2.enums import StoragePlugin
    msg = TYPESTORE.types["std_msgs/msg/String"](data="hello")
    with Writer(tmp_path / "theirs", version=9, storage_plugin=StoragePlugin.MCAP) as w:
        c = w.add_connection("/chatter", "std_msgs/msg/String", typestore=TYPESTORE)
        w.write(c, 0, bytes(TYPESTORE.serialize_cdr(msg, "std_msgs/msg/String")))
    with pytest.raises(BagError, match="no /bench/run_config topic, so not a bag the bench wrote"):
        read_run(tmp_path / "theirs")


def test_a_truncated_bag_is_refused(run, tmp_path):
    cut = tmp_path / "cut"
    shutil.copytree(run.bag, cut)
    (mcap_file,) = cut.glob("*.mcap")
    data = mcap_file.read_bytes()
    mcap_file.write_bytes(data[: len(data) // 2])
    with pytest.raises(BagError, match="cannot be read") as err:
        read_run(cut)
    assert str(cut) in str(err.value) and err.value.__cause__ is None


def test_a_killed_writers_bag_is_refused_with_the_recover_hint(run, tmp_path):
    """What a writer killed mid-run leaves: the MCAP's first part, no metadata.yaml."""
    killed = tmp_path / "killed"
    killed.mkdir()
    (mcap_file,) = run.bag.glob("*.mcap")
    data = mcap_file.read_bytes()
    (killed / mcap_file.name).write_bytes(data[: int(len(data) * 0.6)])
    for given in (killed, killed / mcap_file.name):
        with pytest.raises(BagError, match=f"`hdd-bench recover {killed}`"):
            read_run(given)
