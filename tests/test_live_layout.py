"""The shipped Foxglove layout (config/foxglove/hdd_bench_layout.json) names only what the bench
records: every topic and message field its panels plot or show is in the bags of the paper's
controller sets (fb, fxlmsad, dob), decoded with each bag's own MCAP schema; the write-inhibit
lines of its user script are the off-track threshold of the population campaigns."""
from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from mcap.reader import make_reader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from hdd_bench.plans.population_spec import TRACK_PITCH_M, PopulationSpec
from hdd_bench.run import Bench

ROOT = Path(__file__).resolve().parents[1]
LAYOUT = ROOT / "config" / "foxglove" / "hdd_bench_layout.json"
PAPER_SETS = ("fb", "fxlmsad", "dob")
SCRIPT_TOPIC = "/studio_script/"


@pytest.fixture(scope="module")
def paper_bags(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper_sets")
    with Bench("direct", out) as bench:
        for cset in PAPER_SETS:
            cfg = bench.configure("sine40", cset, duration_s=0.05, bench={"settle_s": 0})
            assert bench.run_config(cfg).status == "ok"
    return sorted(p for p in out.iterdir() if (p / "metadata.yaml").exists())


def bag_fields(bag: Path) -> dict[str, object]:
    """Topic -> one of its messages, decoded with the types of the bag's own schema records."""
    store = get_typestore(Stores.EMPTY)
    first: dict[str, object] = {}
    with open(next(bag.glob("*.mcap")), "rb") as f:
        for schema, channel, msg in make_reader(f).iter_messages():
            if channel.topic in first:
                continue
            text = schema.data.decode()
            # a ros2msg schema: the type's own definition, then each nested one after a line of '='
            parts = re.split(r"^=+\s*$", text, flags=re.M)
            types = get_types_from_msg(parts[0], schema.name)
            for part in parts[1:]:
                head, _, body = part.strip().partition("\n")
                types.update(get_types_from_msg(body, head.removeprefix("MSG: ").strip()))
            store.register({k: v for k, v in types.items() if k not in store.fielddefs})
            first[channel.topic] = store.deserialize_cdr(bytes(msg.data), schema.name)
    return first


def layout_paths(layout: dict) -> list[str]:
    """Every message path the layout's panels read."""
    paths = []
    for panel in layout["configById"].values():
        paths += [p["value"] for p in panel.get("paths", [])]
        if "topicPath" in panel:
            paths.append(panel["topicPath"])
    return paths


def resolve(msg, fields: str):
    """The value at ``.a.b[:]`` of a decoded message (``[:]``: an array, its first element)."""
    for part in fields.strip(".").split("."):
        name, slice_ = re.fullmatch(r"(\w+)(\[:\])?", part).groups()
        msg = getattr(msg, name)
        if slice_:
            assert len(msg) > 0
            msg = msg[0]
    return msg


def test_every_path_of_the_layout_is_in_the_paper_sets_bags(paper_bags):
    layout = json.loads(LAYOUT.read_text())
    assert len(paper_bags) == len(PAPER_SETS)
    decoded = [bag_fields(b) for b in paper_bags]
    topics = set().union(*decoded)
    scripts = {}
    for node in layout["userNodes"].values():
        src = node["sourceCode"]
        output = re.search(r'export const output = "([^"]+)"', src).group(1)
        inputs = json.loads(re.search(r"export const inputs = (\[[^\]]*\])", src).group(1))
        assert set(inputs) <= topics, f"{node['name']} reads {inputs}"
        scripts[output] = src
    checked = set()
    for path in layout_paths(layout):
        if path.startswith(SCRIPT_TOPIC):
            topic, _, field = path.rpartition(".")
            assert topic in scripts and re.search(rf"\b{field}:", scripts[topic]), path
            continue
        topic = max((t for t in topics if path.startswith(t + ".")), key=len, default=None)
        assert topic is not None, f"{path}: no bag of {PAPER_SETS} records its topic"
        for found in decoded:
            if topic in found:
                value = resolve(found[topic], path[len(topic):])
                assert isinstance(value, (float, int, str)), path
        checked.add(topic)
    # the panels the layout promises
    assert {"/drive/pes", "/servo/command", "/fxlms_ff/command", "/disturbance_observer/command",
            "/drive/base_accel", "/accel_pair/base_accel", "/fxlms_ff/weights", "/bench/run_status"} <= checked


def test_the_write_inhibit_lines_are_the_off_track_threshold():
    layout = json.loads(LAYOUT.read_text())
    src = next(n["sourceCode"] for n in layout["userNodes"].values() if "write_inhibit" in n["sourceCode"])
    threshold = float(re.search(r"const THRESHOLD_M = ([0-9.e+-]+);", src).group(1))
    fraction = PopulationSpec.__dataclass_fields__["write_inhibit_fraction"].default
    assert threshold == pytest.approx(fraction * TRACK_PITCH_M, rel=1e-12)
    labels = [p["label"] for p in layout["configById"]["Plot!pes"]["paths"] if "write_inhibit" in p["value"]]
    assert labels == [f"write inhibit +{threshold * 1e6:g} um", f"write inhibit -{threshold * 1e6:g} um"]
