"""Bag round trip: what the bench writes is read back the same by rosbags, by the mcap
library with rclpy's own CDR decoder, and by the bench's bulk reader."""
import importlib
import json

import numpy as np
import pytest
from mcap.reader import make_reader
from rclpy.serialization import deserialize_message

from hdd_bench.bags.format import BagError
from hdd_bench.bags.reader import read_run_bag
from hdd_bench.bags.writer import RunBagWriter
from hdd_bench.run.build import build_run
from hdd_bench.run.direct import run_direct
from hdd_common.registry import registered
from hdd_common.topics import CONFIG_TOPIC, STATUS_TOPIC, TOPIC_BY_NAME
from hdd_common.wiring import run_topics

FB = {"servo": registered()["servo"]}


@pytest.fixture(scope="module")
def short_bag(tmp_path_factory):
    cfg = build_run("sine100", "fb", bench={"duration_s": 0.25, "settle_s": 0.05})
    path = tmp_path_factory.mktemp("bags") / cfg.run_id
    res = run_direct(cfg, path)
    return cfg, path, res


def get_message(msgtype):
    pkg, _, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{pkg}.msg"), name)


def field(msg, dotted):
    for part in dotted.split("."):
        msg = getattr(msg, part)
    return msg


def mcap_messages(mcap_file, topics=None) -> dict[str, list[tuple[int, bytes]]]:
    """Every message (or those of ``topics``) as the mcap library reads them, in file order:
    ``{topic: [(log_time, data), ...]}``."""
    got = {}
    with open(mcap_file, "rb") as fh:
        for _, channel, message in make_reader(fh).iter_messages(log_time_order=False):
            if topics is None or channel.topic in topics:
                got.setdefault(channel.topic, []).append((message.log_time, bytes(message.data)))
    return got


def test_mcap_library_and_rclpy_decode_the_same_samples(short_bag):
    cfg, path, res = short_bag
    bag = read_run_bag(path)
    (mcap_file,) = path.glob("*.mcap")
    seen = {}
    with open(mcap_file, "rb") as fh:
        reader = make_reader(fh)
        for schema, channel, message in reader.iter_messages():
            seen.setdefault(channel.topic, []).append((schema.name, message.log_time, message.data))
    n = cfg.samples
    for topic in run_topics("base", FB):
        msgs = seen[topic.name]
        assert len(msgs) == n, topic.name                      # one message per sample, none lost
        cls = get_message(topic.msgtype)
        assert msgs[0][0] == topic.msgtype
        stamps = [m[1] for m in msgs]
        assert stamps == [k * 50_000 for k in range(n)]        # log time = k Ts
        decoded = [deserialize_message(m[2], cls) for m in msgs]
        assert [d.header.stamp.sec * 10**9 + d.header.stamp.nanosec for d in decoded] == stamps
        assert all(d.header.frame_id == topic.frame_id for d in decoded)
        for sig, (fld, _) in topic.signals.items():
            np.testing.assert_array_equal([field(d, fld) for d in decoded], bag.signal(sig))


def test_rosbags_sees_config_and_status(short_bag):
    cfg, path, res = short_bag
    bag = read_run_bag(path)
    assert bag.config["run_id"] == "sine100_fb"
    assert bag.config["params"]["drive_plant"] == cfg.params["drive_plant"]
    assert bag.config["topics"] == [t.name for t in run_topics("base", FB)]
    assert bag.status["status"] == "ok" and bag.status["samples"] == cfg.samples
    meta = (path / "metadata.yaml").read_text()
    assert "hdd_bench.config" in meta and "hdd_bench.status" in meta


def test_same_config_same_samples(short_bag, tmp_path):
    cfg, path, _ = short_bag
    run_direct(cfg, tmp_path / "again")
    a, b = read_run_bag(path), read_run_bag(tmp_path / "again")
    for sig in a.signals:
        np.testing.assert_array_equal(a.signals[sig], b.signals[sig])


def test_refuses_what_is_not_a_bench_bag(tmp_path):
    with pytest.raises(BagError, match="no such bag"):
        read_run_bag(tmp_path / "nothing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(BagError, match="no metadata.yaml"):
        read_run_bag(tmp_path / "empty")
    f = tmp_path / "file.mcap"
    f.write_bytes(b"")
    with pytest.raises(BagError, match="directory"):
        read_run_bag(f)


def test_truncated_mcap_is_refused_with_a_message(short_bag, tmp_path):
    import shutil
    _, path, _ = short_bag
    copy = tmp_path / "cut"
    shutil.copytree(path, copy)
    (mcap_file,) = copy.glob("*.mcap")
    data = mcap_file.read_bytes()
    mcap_file.write_bytes(data[: len(data) // 3])
    with pytest.raises(BagError, match="cut"):
        read_run_bag(copy)


def test_foreign_bag_is_refused(tmp_path):
    from rosbags.rosbag2 import Writer
    from rosbags.rosbag2.enums import StoragePlugin

    from hdd_bench.bags.format import TYPESTORE, string_msg
    with Writer(tmp_path / "foreign", version=9, storage_plugin=StoragePlugin.MCAP) as w:
        c = w.add_connection("/chatter", "std_msgs/msg/String", typestore=TYPESTORE)
        w.write(c, 0, string_msg("hello"))
    with pytest.raises(BagError, match=f"no {CONFIG_TOPIC} topic"):
        read_run_bag(tmp_path / "foreign")


def test_unfinished_bag_reads_as_failed(tmp_path):
    topics = [TOPIC_BY_NAME["/drive/pes"]]
    w = RunBagWriter(tmp_path / "b", topics, {"run_id": "x", "params": {"bench": {"sample_time_s": 5e-5}}})
    w.write_samples(np.arange(3, dtype=np.int64) * 50_000, {"pes_adc": np.zeros(3), "pes": np.ones(3), "track": np.zeros(3)})
    w._writer.close()   # finalize the file but skip the status record, as a crash after the last chunk would
    bag = read_run_bag(tmp_path / "b")
    assert bag.status["status"].startswith("failed")
    np.testing.assert_array_equal(bag.signal("pes"), np.ones(3))
    assert json.loads(json.dumps(bag.config))["run_id"] == "x"
    assert STATUS_TOPIC not in bag.stamps_ns


def test_bulk_reader_agrees_with_the_mcap_library_message_for_message(tmp_path):
    """Fixed-size blocks, single messages of varying size between them (weights) and a channel
    added after messages (as a rosbags writer does when a topic appears late)."""
    from rosbags.rosbag2 import Writer
    from rosbags.rosbag2.enums import StoragePlugin

    from hdd_bench.bags.format import TYPESTORE, string_msg
    from hdd_bench.bags.mcap_bulk import read_mcap
    from hdd_bench.bags.weights import weights_msg
    cfg = build_run("sine100", "fxlmsad", bench={"duration_s": 0.12, "settle_s": 0.02})
    run_direct(cfg, tmp_path / "fx")
    late = tmp_path / "late"
    with Writer(late, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        a = w.add_connection("/a", "std_msgs/msg/String", typestore=TYPESTORE)
        for k in range(5):
            w.write(a, k, string_msg("x" * k))
        b = w.add_connection("/b", "sensor_msgs/msg/JointState", typestore=TYPESTORE)
        w.write(b, 7, weights_msg(7, [1.0, 2.0]))
    for path in (tmp_path / "fx", late):
        (mcap_file,) = path.glob("*.mcap")
        want = mcap_messages(mcap_file)
        got = read_mcap(mcap_file)
        assert set(got) == set(want)
        for topic, msgs in want.items():
            payload = got[topic].payload()
            assert got[topic].times().tolist() == [t for t, _ in msgs], topic
            assert [bytes(p) for p in payload] == [d for _, d in msgs], topic


def test_the_metadata_counts_every_message_the_mcap_holds(short_bag):
    """The seam with rosbags' private writer state: the bulk path adds its blocks' messages to
    ``_writer.counts`` itself, and metadata.yaml must then agree with the MCAP, topic by topic."""
    import yaml
    _, path, _ = short_bag
    meta = yaml.safe_load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    declared = {t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]}
    (mcap,) = path.glob("*.mcap")
    with open(mcap, "rb") as fh:
        actual = {}
        for _, channel, _ in make_reader(fh).iter_messages():
            actual[channel.topic] = actual.get(channel.topic, 0) + 1
    assert declared == actual
    assert meta["message_count"] == sum(actual.values())


def test_the_bags_yaml_is_emitted_and_parsed_by_libyaml_and_reads_back_whole(tmp_path):
    """rosbags writes and reads a bag's YAML (metadata.yaml, the MCAP's metadata record, each
    channel's QoS) with ruamel's ``YAML(typ='safe')``; with ``ruamel.yaml.clib`` installed that is
    libyaml's C parser and emitter, not the pure-Python ones (7x slower on a run's metadata).
    The documents must still be what the mcap library and PyYAML read, the configuration whole."""
    import yaml
    from mcap.reader import make_reader
    from rosbags.rosbag2 import Reader
    from ruamel.yaml import YAML
    from ruamel.yaml.main import CEmitter, CParser
    safe = YAML(typ="safe")
    assert CParser is not None and safe.Parser is CParser and safe.Emitter is CEmitter, \
        "ruamel.yaml.clib is missing: run scripts/ensure-venv"
    topics = [TOPIC_BY_NAME["/drive/pes"]]
    config = {"run_id": "x", "params": {"bench": {"sample_time_s": 5e-5}}, "note": "quotes ' \" and : { } [ ]"}
    w = RunBagWriter(tmp_path / "b", topics, config)
    w.write_samples(np.arange(3, dtype=np.int64) * 50_000,
                    {"pes_adc": np.zeros(3), "pes": np.ones(3), "track": np.zeros(3)})
    w.close({"status": "ok", "samples": 3})
    (mcap,) = (tmp_path / "b").glob("*.mcap")
    with open(mcap, "rb") as fh:
        reader = make_reader(fh)
        (record,) = reader.iter_metadata()
        qos = {c.topic: yaml.safe_load(c.metadata["offered_qos_profiles"])
               for c in reader.get_summary().channels.values()}
    meta = yaml.safe_load((tmp_path / "b" / "metadata.yaml").read_text())
    info = meta["rosbag2_bagfile_information"]
    assert yaml.safe_load(record.metadata["serialized_metadata"]) == info
    assert json.loads(info["custom_data"]["hdd_bench.config"])["note"] == config["note"]
    assert len(qos) == 3 and all(isinstance(q, list) and all("depth" in p for p in q) for q in qos.values())
    with Reader(tmp_path / "b") as reader:
        assert reader.message_count == 5
    assert read_run_bag(tmp_path / "b").status["status"] == "ok"


@pytest.fixture(scope="module")
def chunked_bag(tmp_path_factory):
    """An FxLMS run of two blocks (two sample chunks, weights between them) and a bit."""
    from hdd_bench.run.direct import DIRECT_BLOCK
    cfg = build_run("sine100", "fxlmsad", bench={"duration_s": (2 * DIRECT_BLOCK + 300) * 5e-5, "settle_s": 0.0})
    path = tmp_path_factory.mktemp("chunked") / cfg.run_id
    res = run_direct(cfg, path)
    assert res.status == "ok"
    return cfg, path


def test_the_streamed_reading_is_the_whole_file_decoded_message_by_message(chunked_bag):
    """read_run_bag decodes each chunk as it reads it and keeps only the signals: stamps,
    signals and weights must be those of every message decoded one by one (the mcap library)."""
    from hdd_bench.bags.format import TYPESTORE, bag_topics
    from hdd_common.topics import WEIGHTS_TOPIC, WEIGHTS_TYPE
    cfg, path = chunked_bag
    bag = read_run_bag(path)
    (mcap_file,) = path.glob("*.mcap")
    msgs = mcap_messages(mcap_file)
    sample_topics = [t for t in bag_topics(bag.config).values() if t.name in msgs]
    assert len(sample_topics) == len(bag.config["topics"]) and bag.weights.shape[0] > 2
    for topic in sample_topics:
        stamps, values = topic.layout.decode([d for _, d in msgs[topic.name]])
        assert stamps.size == cfg.samples
        np.testing.assert_array_equal(bag.stamps_ns[topic.name], stamps, err_msg=topic.name)
        for sig, (fld, _) in topic.signals.items():
            np.testing.assert_array_equal(bag.signal(sig), values[:, topic.layout.fields.index(fld)], err_msg=sig)
    # every chunk's copies survive the buffer's reuse for the next chunk
    from hdd_bench.bags.mcap_bulk import read_mcap
    whole = read_mcap(mcap_file)
    for topic, expected in msgs.items():
        assert [bytes(p) for p in whole[topic].payload()] == [d for _, d in expected], topic
    weights = [TYPESTORE.deserialize_cdr(d, WEIGHTS_TYPE).position for _, d in msgs[WEIGHTS_TOPIC]]
    np.testing.assert_array_equal(bag.weights, np.array(weights))
    np.testing.assert_array_equal(bag.weights_stamps_ns, [t for t, _ in msgs[WEIGHTS_TOPIC]])


def test_a_topic_subset_reads_the_same_signals(chunked_bag):
    _, path = chunked_bag
    full, part = read_run_bag(path), read_run_bag(path, topics={"/drive/pes"})
    assert set(part.signals) == {"pes_adc", "pes", "track"} and set(part.stamps_ns) == {"/drive/pes"}
    for sig in part.signals:
        np.testing.assert_array_equal(part.signals[sig], full.signals[sig])


def test_streamed_columns_share_stamps_until_they_differ_and_outgrow_a_short_count():
    """The reader stores one topic's stamps for all that have the same, and sizes its arrays
    from metadata.yaml's counts: a topic whose stamps part from the first's mid-way, and counts
    below or above what the file holds, must still read back every message as written."""
    from hdd_bench.bags.reader import _Columns
    layout = TOPIC_BY_NAME["/drive/pes"].layout
    rng = np.random.default_rng(3)
    chunks = [np.arange(k, k + n, dtype=np.int64) * 50_000 for k, n in ((0, 5), (5, 7), (12, 4))]
    theirs = [c.copy() for c in chunks]
    theirs[1][3] += 1                                     # the second topic's stamps differ from chunk 2 on
    first, second = _Columns(layout, [1], expected=3), None
    second = _Columns(layout, [0, 2], expected=100, same_stamps_as=first)
    values_a, values_b = [], []
    for a, b in zip(chunks, theirs):
        va, vb = rng.standard_normal((a.size, 3)), rng.standard_normal((b.size, 3))
        first.add(layout.encode(a, va))
        second.add(layout.encode(b, vb))
        values_a.append(va), values_b.append(vb)
    st_a, got_a = first.result()
    st_b, got_b = second.result()
    np.testing.assert_array_equal(st_a, np.concatenate(chunks))
    np.testing.assert_array_equal(st_b, np.concatenate(theirs))
    assert set(got_a) == {1} and set(got_b) == {0, 2}
    np.testing.assert_array_equal(got_a[1], np.concatenate(values_a)[:, 1])
    np.testing.assert_array_equal(got_b[2], np.concatenate(values_b)[:, 2])
    same = _Columns(layout, [1], expected=16, same_stamps_as=first)
    for a in chunks:
        same.add(layout.encode(a, np.zeros((a.size, 3))))
    assert same.owner is first and same.stamps.size == 0          # not stored twice
    np.testing.assert_array_equal(same.result()[0], st_a)


def test_reading_some_topics_loads_only_the_chunks_that_hold_them(chunked_bag, monkeypatch):
    """A chunk's records are read only when one of its messages is wanted: the status alone of
    a long bag costs its index records, not its samples."""
    from hdd_bench.bags import mcap_bulk

    _, path = chunked_bag
    (mcap_file,) = path.glob("*.mcap")
    loaded = []
    load = mcap_bulk._Chunk.load
    monkeypatch.setattr(mcap_bulk._Chunk, "load", lambda self, buf: (loaded.append(self.at), load(self, buf))[1])
    got = list(mcap_bulk.stream_mcap(mcap_file, {CONFIG_TOPIC, STATUS_TOPIC}))
    assert [p.topic for p in got] == [CONFIG_TOPIC, STATUS_TOPIC]
    assert len(set(loaded)) == 2                # the first chunk (definitions, config) and the last (status)
    loaded.clear()
    list(mcap_bulk.stream_mcap(mcap_file))
    assert len(set(loaded)) > 4                 # every chunk, when every topic is wanted
    # a chunk holds one topic: the /drive/pes topic alone reads its own chunks' bytes, and
    # those are the pes messages' bytes (a message record is its 31-byte header and its CDR)
    sizes = {}
    monkeypatch.setattr(mcap_bulk._Chunk, "load", lambda self, buf: (sizes.__setitem__(self.at, self.n), load(self, buf))[1])
    pes = [p for p in mcap_bulk.stream_mcap(mcap_file, {"/drive/pes"}) if p.topic == "/drive/pes"]
    count = sum(p.log_times.size for p in pes)
    assert count == bag_samples(mcap_file) and len(sizes) == 3      # two whole blocks and the last, short one
    assert sum(sizes.values()) == count * (mcap_bulk.MESSAGE_HEADER + pes[0].payloads.shape[1])


def bag_samples(mcap_file) -> int:
    """The samples a bag holds, as the mcap library counts the /drive/pes messages."""
    with open(mcap_file, "rb") as fh:
        summary = make_reader(fh).get_summary()
    (cid,) = [c.id for c in summary.channels.values() if c.topic == "/drive/pes"]
    return summary.statistics.channel_message_counts[cid]


def test_weights_decode_in_bulk_as_rclpy_does_and_message_by_message_when_they_differ():
    """Snapshots of one layout are cut out of their CDR in one numpy step; rclpy's own decoder
    must read the same positions.  One snapshot whose names differ (a foreign writer's) sends
    the whole topic through the per-message decoder, with the same result for the others."""
    from sensor_msgs.msg import JointState

    from hdd_bench.bags.weights import WeightsLayout, decode_weights, weights_msg
    rng = np.random.default_rng(3)
    stamps = np.arange(5, dtype=np.int64) * 1_250_000_000 + 7
    w = rng.normal(size=(5, 12))
    payloads = WeightsLayout(12).encode(stamps, w)
    for i in range(5):
        msg = deserialize_message(payloads[i].tobytes(), JointState)
        np.testing.assert_array_equal(msg.position, w[i])
        assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == divmod(int(stamps[i]), 1_000_000_000)
        assert payloads[i].tobytes() == weights_msg(int(stamps[i]), w[i])
    np.testing.assert_array_equal(decode_weights(payloads), w)
    assert WeightsLayout(12).decode(payloads) is not None
    odd = payloads.copy()
    odd[2, payloads[2].tobytes().find(b"w1\x00")] = ord("v")          # one name is "v1", not "w1"
    assert WeightsLayout(12).decode(odd) is None
    np.testing.assert_array_equal(decode_weights(odd), w)
    np.testing.assert_array_equal(decode_weights([p.tobytes() for p in payloads]), w)   # sizes that vary: a list


def assert_same_bag(kept, read):
    """Two RunBags hold the same configuration, status, stamps, signals and weights, bit for bit."""
    assert kept.config == read.config and kept.status == read.status
    assert set(kept.signals) <= set(read.signals) and set(kept.stamps_ns) <= set(read.stamps_ns)
    for name, v in kept.signals.items():
        assert v.dtype == read.signals[name].dtype and np.array_equal(v, read.signals[name]), name
    for topic, st in kept.stamps_ns.items():
        assert np.array_equal(st, read.stamps_ns[topic]), topic
    assert np.array_equal(kept.weights, read.weights) and kept.weights.shape == read.weights.shape
    assert np.array_equal(kept.weights_stamps_ns, read.weights_stamps_ns)


def test_what_the_writer_keeps_is_what_the_bag_reads_back(tmp_path):
    """RunBagWriter(keep=...) hands back, from memory, exactly what read_run_bag reads of those
    signals' topics: an adapting FxLMS run (its weights too) and a run that never wrote a sample."""
    from hdd_bench.analysis.metrics import METRIC_SIGNALS, metric_topics
    cfg = build_run("random", "fxlms", bench={"duration_s": 0.6, "settle_s": 0.05},
                    layers=[("t", {"fxlms_ff": {"mode": "adapt"}})])
    res = run_direct(cfg, tmp_path / "run", keep=METRIC_SIGNALS)
    read = read_run_bag(tmp_path / "run", topics=metric_topics())
    assert res.kept.weights.shape[0] > 1 and set(res.kept.signals) == {"pes", "base_accel", "u_cmd"}
    assert res.kept.signals["pes"].size == cfg.samples
    assert_same_bag(res.kept, read)
    assert run_direct(cfg, tmp_path / "plain").kept is None      # nothing kept unless asked
    topics = run_topics("base", cfg.specs)
    w = RunBagWriter(tmp_path / "empty", topics, {"run_id": "x", "topics": [t.name for t in topics]}, keep={"pes"})
    w.close({"status": "failed: stopped", "samples": 0})
    assert_same_bag(w.kept(), read_run_bag(tmp_path / "empty", topics={"/drive/pes"}))
    assert w.kept().signals["pes"].size == 0


def test_the_metadata_emitter_writes_yaml_that_pyyaml_and_ruamel_read_back_as_given():
    """rosbag2_metadata.yaml_text against two independent parsers (YAML 1.1 and 1.2), on the
    strings a configuration can hold: quotes, YAML's indicators, line breaks (also the ones only
    YAML 1.1 breaks at), a tab, non-ASCII and astral characters, and keys YAML would misread."""
    import io

    import yaml
    from ruamel.yaml import YAML

    from hdd_bench.bags.rosbag2_metadata import yaml_text
    doc = {"text": "quotes ' \" \\ : { } [ ] # & * ! | > % @ ` - ? ,\ta\nline\r\n\u2028\x85 \u00b5m \u2206 \U0001f600 ",
           "on": 1, "null": "null", "123": "0123", "": "", "n": None, "t": True, "big": 2 ** 63 + 1, "neg": -5,
           "nested": {"list": [[], {}, [1, [2, "x"]], {"a": None, "b": [{"c": "d"}]}], "empty": {}, "none": []}}
    text = yaml_text(doc)
    assert yaml.safe_load(text) == doc
    assert YAML(typ="safe").load(io.StringIO(text)) == doc
    assert yaml_text({}) == "{}\n" and yaml.safe_load(yaml_text({"a": {}})) == {"a": {}}


def test_the_bags_metadata_is_the_document_rosbags_writes(tmp_path, monkeypatch):
    """Our writer emits the metadata itself (hdd_bench.bags.rosbag2_metadata); metadata.yaml and the
    MCAP's rosbag2 record read as the same documents as from rosbags' own Writer.close, for the
    same bag, and rosbags reads the bag the same way."""
    import yaml
    from mcap.reader import make_reader
    from rosbags.rosbag2 import Reader, Writer

    from hdd_bench.bags.rosbags_compat import BulkWriter
    topics = [TOPIC_BY_NAME["/drive/pes"], TOPIC_BY_NAME["/drive/base_accel"]]
    config = {"run_id": "x", "note": "quotes ' \" and : { } [ ] \u00b5m \U0001f600\nnext line"}

    def write(where):
        w = RunBagWriter(where / "b", topics, config, weights=["/fxlms_ff/weights"])
        w.write_samples(np.arange(3, dtype=np.int64) * 50_000 + 7,
                        {"pes_adc": np.zeros(3), "pes": np.ones(3), "track": np.zeros(3), "base_accel": np.ones(3)})
        w.write_weights("/fxlms_ff/weights", 50_007, np.ones(4))
        w.close({"status": "ok", "samples": 3, "warnings": ["a 'quoted' warning"]})
        (mcap,) = (where / "b").glob("*.mcap")
        with open(mcap, "rb") as fh:
            (record,) = make_reader(fh).iter_metadata()
        with Reader(where / "b") as reader:
            seen = (reader.message_count, reader.duration, reader.start_time,
                    [(c.topic, c.msgtype, c.msgcount, c.digest, c.msgdef) for c in reader.connections])
        return yaml.safe_load((where / "b" / "metadata.yaml").read_text()), \
            yaml.safe_load(record.metadata["serialized_metadata"]), seen

    ours = write(tmp_path / "ours")
    monkeypatch.setattr(BulkWriter, "close", Writer.close)
    monkeypatch.setattr(BulkWriter, "add_connection", Writer.add_connection)
    theirs = write(tmp_path / "rosbags")
    assert ours == theirs
    info = ours[0]["rosbag2_bagfile_information"]
    assert info["message_count"] == 3 + 3 + 1 + 2
    assert json.loads(info["custom_data"]["hdd_bench.config"])["note"] == config["note"]


def test_a_killed_writers_hole_before_its_last_page_is_cut_off_by_recovery(chunked_bag, tmp_path):
    """The pages of an uncached bag are written behind while a block's last partial page goes
    through an ordinary descriptor: a writer killed in between leaves pages it never wrote (a
    hole, read as zeros) before that page.  An MCAP reader skips zeros as empty records of an
    unknown kind, 9 bytes each, and so reaches the page after the hole at some offset in it,
    where its bytes may read as a message of channel 0.  Recovery reads nothing past the first
    hole, and the samples it keeps are the ones written."""
    import os
    import struct

    from hdd_bench.bags.recovery import recover_run_bag
    from hdd_bench.run.direct import DIRECT_BLOCK
    cfg, path = chunked_bag
    (src,) = path.glob("*.mcap")
    whole = src.read_bytes()
    written = read_run_bag(path)
    at = 8                                 # past the magic: the top-level records, to one past 3/5 of the file
    while at < len(whole) * 3 // 5:
        at += 9 + int.from_bytes(whole[at + 1:at + 9], "little")
    hole = -(-at // 4096) * 4096           # the written pages end there; zeros from the record's end to it
    last = hole + 3 * 4096                 # the page written through the other descriptor
    landing = at + 9 * -(-(last - at) // 9)  # where zeros read as 9-byte records give way to that page
    stray = struct.pack("<BQHIQQ", 5, 2 + 4 + 8 + 8 + 4, 0, 0, 1, 1) + b"junk"   # a message of channel 0
    page = bytearray(4096)
    page[landing - last:landing - last + len(stray)] = stray
    bag = tmp_path / cfg.run_id
    bag.mkdir()
    with open(bag / src.name, "wb") as fh:
        fh.write(whole[:at] + bytes(hole - at))
        fh.seek(last)                      # never written: a hole, not zeros on disk
        fh.write(page)
    fd = os.open(bag / src.name, os.O_RDONLY)
    assert os.lseek(fd, 0, os.SEEK_HOLE) == hole
    os.close(fd)
    status = recover_run_bag(bag)
    kept = read_run_bag(bag)
    assert 0 < status["samples"] < cfg.samples and status["samples"] % DIRECT_BLOCK == 0
    for name in ("pes", "u_servo", "base_accel_meas"):
        np.testing.assert_array_equal(kept.signal(name), written.signal(name)[:status["samples"]])


@pytest.fixture(scope="module")
def compressed_bags(tmp_path_factory):
    """One adapting FxLMS run of four blocks, written as it is and with each compression."""
    folder = tmp_path_factory.mktemp("compressed")
    out = {}
    for compression in ("none", "lz4", "zstd"):
        cfg = build_run("sine100", "fxlmsad", bench={"duration_s": 1.6, "settle_s": 0.05,
                                                     "bag_compression": compression})
        run_direct(cfg, folder / compression)
        out[compression] = (cfg, folder / compression)
    return out


@pytest.mark.parametrize("compression, smaller", [("lz4", 2.0), ("zstd", 3.0)])
def test_a_compressed_bag_holds_the_same_messages_in_fewer_bytes(compressed_bags, compression, smaller):
    """MCAP's own chunk compression: the mcap library, rosbags and the bench's reader find every
    message of the run as the bag written uncompressed holds it."""
    from rosbags.rosbag2 import Reader

    from hdd_bench.analysis.metrics import metric_topics
    from hdd_bench.bags.format import bag_megabytes
    cfg, plain = compressed_bags["none"]
    _, packed = compressed_bags[compression]
    topics = {t.name for t in run_topics("base", cfg.specs)} | {"/fxlms_ff/weights"}
    (plain_file,), (packed_file,) = plain.glob("*.mcap"), packed.glob("*.mcap")
    want, got = mcap_messages(plain_file, topics), mcap_messages(packed_file, topics)
    assert set(got) == topics and all(got[t] == want[t] for t in topics)
    (mcap_file,) = packed.glob("*.mcap")
    with open(mcap_file, "rb") as fh:
        kinds = {c.compression for c in make_reader(fh).get_summary().chunk_indexes}
    assert kinds == {"", compression}         # the samples' chunks; rosbags' own (definitions, config) as they were
    with Reader(plain) as a, Reader(packed) as b:
        assert a.message_count == b.message_count > 0
        assert sum(1 for _ in b.messages()) == b.message_count
    a, b = read_run_bag(plain), read_run_bag(packed)
    assert b.status["status"] == "ok" and set(a.signals) == set(b.signals)
    for s in a.signals:
        np.testing.assert_array_equal(a.signal(s), b.signal(s))
    np.testing.assert_array_equal(a.weights, b.weights)
    some = read_run_bag(packed, topics=metric_topics())      # a population's summary reads these
    np.testing.assert_array_equal(some.signal("pes"), a.signal("pes"))
    assert bag_megabytes(packed) * smaller < bag_megabytes(plain)
    print(f"\n{compression}: {bag_megabytes(packed):.2f} MB against {bag_megabytes(plain):.2f} MB")


def test_a_killed_compressed_writer_is_recovered_to_its_last_whole_block(compressed_bags, tmp_path):
    """Recovery keeps the whole blocks, the snapshots taken in them, and the run's compression."""
    import shutil

    from hdd_bench.bags.format import bag_megabytes
    from hdd_bench.bags.recovery import recover_run_bag
    from hdd_bench.run.direct import DIRECT_BLOCK
    cfg, path = compressed_bags["lz4"]
    written = read_run_bag(path)
    cut = tmp_path / cfg.run_id
    shutil.copytree(path, cut)
    (cut / "metadata.yaml").unlink()                  # the writer never finished
    (mcap_file,) = cut.glob("*.mcap")
    data = mcap_file.read_bytes()
    mcap_file.write_bytes(data[:len(data) * 2 // 3])
    status = recover_run_bag(cut)
    kept = read_run_bag(cut)
    n = status["samples"]
    assert 0 < n < cfg.samples and n % DIRECT_BLOCK == 0
    for name in ("pes", "u_fxlms", "base_accel_meas"):
        np.testing.assert_array_equal(kept.signal(name), written.signal(name)[:n])
    before = written.weights_stamps_ns < n * round(cfg.ts * 1e9)
    np.testing.assert_array_equal(kept.weights, written.weights[before])
    # rebuilt as it was written: the samples' chunks compressed, so it is no larger than what it kept
    (rebuilt,) = cut.glob("*.mcap")
    with open(rebuilt, "rb") as fh:
        kinds = {c.compression for c in make_reader(fh).get_summary().chunk_indexes}
    assert kinds == {"", "lz4"}
    plain_per_sample = bag_megabytes(compressed_bags["none"][1]) / cfg.samples
    assert bag_megabytes(cut) < 0.6 * plain_per_sample * n


def test_an_unknown_bag_compression_is_refused_naming_the_choices():
    from hdd_common.params import ConfigError
    with pytest.raises(ConfigError, match=r"bag_compression.*(lz4|none)"):
        build_run("sine100", "fb", bench={"bag_compression": "gzip"})


def test_reading_some_topics_of_a_compressed_bag_decompresses_only_their_chunks(compressed_bags, monkeypatch):
    from hdd_bench.bags import mcap_bulk

    _, path = compressed_bags["lz4"]
    (mcap_file,) = path.glob("*.mcap")
    unpacked = []
    decompress = mcap_bulk._decompress
    monkeypatch.setattr(mcap_bulk, "_decompress", lambda c, data, size: (unpacked.append(size), decompress(c, data, size))[1])
    pes = [p for p in mcap_bulk.stream_mcap(mcap_file, {"/drive/pes"}) if p.topic == "/drive/pes"]
    assert sum(p.log_times.size for p in pes) == bag_samples(mcap_file)
    assert len(unpacked) == 4                   # its four blocks' chunks, no other topic's
    unpacked.clear()
    got = list(mcap_bulk.stream_mcap(mcap_file, {CONFIG_TOPIC, STATUS_TOPIC}))
    assert [p.topic for p in got] == [CONFIG_TOPIC, STATUS_TOPIC] and unpacked == []


def test_a_bag_whose_definitions_sit_in_compressed_chunks_reads_whole(tmp_path):
    """rosbags' own writer with storage compression puts the schemas and channels in zstd chunks,
    and a channel may be defined in one chunk and used in a later one: the bulk reader finds them
    in the chunks it passed over, and agrees with the mcap library."""
    from rosbags.rosbag2 import Writer
    from rosbags.rosbag2.enums import CompressionFormat, CompressionMode, StoragePlugin

    from hdd_bench.bags.format import TYPESTORE, string_msg
    from hdd_bench.bags.mcap_bulk import read_mcap
    from hdd_bench.bags.weights import weights_msg
    path = tmp_path / "zstd"
    w = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
    w.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    with w:
        a = w.add_connection("/a", "std_msgs/msg/String", typestore=TYPESTORE)
        b = w.add_connection("/b", "sensor_msgs/msg/JointState", typestore=TYPESTORE)
        w.storage.close_chunk()               # a chunk of definitions alone; the messages in the next
        for k in range(3):
            w.write(a, k, string_msg("x" * k))
        w.write(b, 7, weights_msg(7, [1.0, 2.0]))
    (mcap_file,) = path.glob("*.mcap")
    with open(mcap_file, "rb") as fh:
        assert {c.compression for c in make_reader(fh).get_summary().chunk_indexes} == {"zstd"}
    want = mcap_messages(mcap_file)
    got = read_mcap(mcap_file)
    assert sorted(got) == sorted(want) == ["/a", "/b"]
    assert {t: [(int(lt), bytes(d)) for lt, d in zip(got[t].times(), got[t].payload())] for t in got} == want


def test_a_forked_process_compresses_with_threads_of_its_own():
    """The chunk compressors' pool is per process: a child forked after its parent compressed
    would otherwise queue its chunks on threads it does not have, and wait for ever."""
    import multiprocessing

    from hdd_bench.bags.mcap_bulk import _decompress, compress_chunks
    data = np.arange(50_000, dtype=np.uint8)
    # both of the parent's threads made and idle, so a child's chunks would wait for them
    assert all(_decompress("lz4", p, data.size) == data.tobytes() for p in compress_chunks("lz4", [data] * 8))

    def child():
        packed = compress_chunks("zstd", [data, data])
        raise SystemExit(0 if all(_decompress("zstd", p, data.size) == data.tobytes() for p in packed) else 1)
    proc = multiprocessing.get_context("fork").Process(target=child)
    proc.start()
    proc.join(30)
    if proc.is_alive():
        proc.kill()
    assert proc.exitcode == 0
