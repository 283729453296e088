"""A run bag's format: what the bench's writer, reader and recovery agree on.

A run bag is a rosbag2 directory with MCAP storage (written and read with rosbags): every sample
of every sample topic (:mod:`hdd_common.topics`), the run's full configuration as a
``std_msgs/String`` JSON message at t = 0 and in ``metadata.yaml``'s ``custom_data``, and a status
record at the end saying how the run ended (:mod:`hdd_bench.bags.status`).  Here: the format's
names and versions, the message types of its own topics, the sample topics a configuration
implies, the bag directory's files, and :class:`BagError`.
"""
from __future__ import annotations

from pathlib import Path

from rosbags.typesys import Stores, get_typestore

from hdd_common.topics import TOPIC_BY_NAME, Topic, command_topic

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
STRING = "std_msgs/msg/String"
BAG_FORMAT = "hdd_bench.run/2"
# /1: the same, except that a bag written before controllers were declared has no
# controller_declarations in its configuration (its controllers are the registered built-ins)
OLD_BAG_FORMAT = "hdd_bench.run/1"
READ_FORMATS = (BAG_FORMAT, OLD_BAG_FORMAT)


class BagError(RuntimeError):
    """A bag that cannot be read as a bench run; the message says what is wrong."""


def string_msg(text: str) -> bytes:
    """The CDR of a ``std_msgs/String`` holding ``text`` (the configuration and status records)."""
    msg = TYPESTORE.types[STRING](data=text)
    return bytes(TYPESTORE.serialize_cdr(msg, STRING))


def bag_topics(config: dict) -> dict[str, Topic]:
    """The sample topics a bag can hold: the fixed table and the command topic of each controller its
    configuration declares (so a bag stays readable where the plugin that wrote it is not installed)."""
    out = dict(TOPIC_BY_NAME)
    declared = config.get("controller_declarations")
    if declared is None and config.get("format") == OLD_BAG_FORMAT:   # the registered built-ins
        from hdd_common.registry import registered
        declared = {n: {"command": s.command} for n, s in registered().items() if n in config.get("controllers", [])}
    for name, d in (declared or {}).items():
        t = command_topic(name, d["command"])
        out[t.name] = t
    return out


def bag_megabytes(bag: Path | str) -> float:
    """The size of what a run has written so far [MB]: its MCAP file(s)."""
    try:
        return sum(f.stat().st_size for f in Path(bag).glob("*.mcap")) / 1e6
    except OSError:
        return 0.0


def unfinished_mcap(path: Path) -> Path | None:
    """The MCAP file of a bag directory that has no metadata.yaml (a writer that was killed)."""
    files = sorted(Path(path).glob("*.mcap")) if Path(path).is_dir() else []
    return files[0] if files and not (Path(path) / "metadata.yaml").exists() else None
