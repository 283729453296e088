"""Run ids: ``<profile>_<controller set>``, with ``@<tag>`` when a campaign entry carries a tag
(``sine40_fb``, ``random_band_dob@literal``), and ``~<key>=<value>[,<key>=<value>...]`` for a
point of a campaign entry's sweep (``sine100_dob~q_cutoff_hz=3000``,
``runout_servo+peak_filter~width_hz=5,gain_db=20``).  Formatted and taken apart only here.

A run id is the name of the run's bag folder, so every character of it is one a folder name
takes without quoting: letters, digits and ``_ . + - @ ~ = ,``.  A swept key is the parameter's
name within its node (``q_cutoff_hz``) or, where that would not name one key alone, ``node.param``
(the planner decides, :mod:`hdd_bench.plans.sweeps`); a value is written compactly (``3000``,
``1e-05``, ``true``), the items of a list joined by ``_`` (a ``/`` would make a sub-folder).
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass

from hdd_common.params import ConfigError
from hdd_shaker.schema import PROFILES

SWEEP_MARK = "~"          # between a run's name and its sweep point
LIST_JOIN = "_"           # between the items of a list value
VALUE_TEXT = re.compile(r"[A-Za-z0-9_.+-]*")     # what a value may be written as in a folder name
KEY_TEXT = re.compile(r"[A-Za-z_][A-Za-z0-9_.]*")
MAX_NAME_BYTES = 255      # a folder name's limit on the usual file systems


@dataclass(frozen=True)
class RunId:
    """A run id taken apart; ``sweep`` is the sweep point as written in the id, ``((key, value
    text), ...)`` in the order of the entry's sweep keys (empty for a run outside a sweep)."""

    profile: str
    controller_set: str
    tag: str = ""
    sweep: tuple[tuple[str, str], ...] = ()

    def __str__(self) -> str:
        return run_id_of(self.profile, self.controller_set, self.tag, self.sweep)

    @property
    def base(self) -> str:
        """The run id without its sweep point (``sine100_dob@tag``)."""
        return run_id_of(self.profile, self.controller_set, self.tag)


def sweep_value_text(value) -> str:
    """A swept value as a run id writes it: ``3000``, ``0.5``, ``1e-05``, ``true``, ``1_0.5``.

    A float is written with ``:g`` where that gives the same number back, else in full (so two
    values never share a run id); a string must already be a folder name's characters.

    Raises
    ------
    ConfigError
        For a string with other characters, or a value of another type.
    """
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ConfigError(f"sweep value {value!r}: not a finite number")
        short = f"{value:g}"
        return short if float(short) == value else repr(value)
    if isinstance(value, (list, tuple)):
        return LIST_JOIN.join(sweep_value_text(v) for v in value)
    if isinstance(value, str):
        if not VALUE_TEXT.fullmatch(value):
            raise ConfigError(f"sweep value {value!r} cannot be part of a run id (the name of its bag folder): "
                              "a swept string may hold letters, digits and . _ + - only")
        return value
    raise ConfigError(f"sweep value {value!r}: expected a number, a bool, a string or a list of numbers")


def _sweep_part(sweep) -> str:
    items = list(sweep.items()) if isinstance(sweep, dict) else list(sweep or ())
    parts = []
    for key, value in items:
        if not isinstance(key, str) or not KEY_TEXT.fullmatch(key):
            raise ConfigError(f"sweep key {key!r} cannot be part of a run id: expected a parameter name")
        parts.append(f"{key}={sweep_value_text(value)}")      # a text parsed back from an id is kept as it is
    return SWEEP_MARK + ",".join(parts) if parts else ""


def run_id_of(profile: str, controller_set: str, tag: str | None = None, sweep=None) -> str:
    """``<profile>_<set>[@<tag>][~<key>=<value>,...]``.

    Parameters
    ----------
    sweep : dict or sequence of (key, value), optional
        The run's sweep point, keys as the run id writes them, values as numbers, bools, strings
        or lists (formatted by :func:`sweep_value_text`) or as text already formatted.

    Raises
    ------
    ConfigError
        When the id would not be a folder name (a character it cannot hold, longer than 255 bytes).
    """
    rid = f"{profile}_{controller_set}" + (f"@{tag}" if tag else "") + _sweep_part(sweep)
    if len(rid.encode()) > MAX_NAME_BYTES:
        raise ConfigError(f"run id {rid[:60]}... is {len(rid.encode())} bytes, longer than a folder name may be "
                          f"({MAX_NAME_BYTES}); sweep fewer keys in one entry or give the controller set a shorter name")
    return rid


def tag_of(run_id: str) -> str:
    """The tag of a run id (``''`` if none); a sweep point is not part of it."""
    head = run_id.split(SWEEP_MARK, 1)[0]
    return head.split("@", 1)[1] if "@" in head else ""


def parse_run_id(run_id: str, profile: str | None = None) -> RunId:
    """Take a run id apart; the profile is the longest named profile it starts with (profile names
    contain underscores, e.g. ``random_band``), unless ``profile`` is known."""
    name = run_id.split(SWEEP_MARK, 1)[0]
    head, tag = (name.split("@", 1) + [""])[:2]
    if profile is None:
        candidates = [p for p in PROFILES if head.startswith(p + "_")]
        if not candidates:
            raise ValueError(f"run id {run_id!r} does not start with a named profile and '_'")
        profile = max(candidates, key=len)
    return RunId(profile, head[len(profile) + 1:], tag, sweep_point(run_id))


def sweep_point(run_id: str) -> tuple[tuple[str, str], ...]:
    """The sweep point a run id names, ``((key, value text), ...)``; ``()`` outside a sweep."""
    point = run_id.partition(SWEEP_MARK)[2]
    if not point:
        return ()
    out = []
    for item in point.split(","):
        key, eq, value = item.partition("=")
        if not eq or not key:
            raise ValueError(f"run id {run_id!r}: sweep point {point!r} is not <key>=<value>[,<key>=<value>...]")
        out.append((key, value))
    return tuple(out)


def fb_run_id(run_id: str, profile: str, among=None) -> str:
    """The feedback-only run a run is compared with: same profile, same tag.

    A sweep point is compared with the one feedback-only run outside the sweep (``sine100_fb``
    for ``sine100_dob~q_cutoff_hz=3000``), unless the feedback-only run is swept too (its entry
    sweeps a key fb has, such as a shaker or drive key): then with the fb run of the same point,
    when ``among`` (the run ids at hand) holds it.
    """
    try:
        rid = parse_run_id(run_id, profile)
    except ValueError:        # a folder renamed by hand ("sine100_dob~old"): no sweep point
        rid = parse_run_id(run_id.split(SWEEP_MARK, 1)[0], profile)
    if rid.sweep and among is not None:
        same_point = run_id_of(profile, "fb", rid.tag, rid.sweep)
        if same_point in among:
            return same_point
    return run_id_of(profile, "fb", rid.tag)


def sweep_values(run_id: str, params: dict[str, dict]) -> dict:
    """The swept values of a run under their full keys (``{"disturbance_observer.q_cutoff_hz":
    3000.0}``), from its run id's keys and the parameters its bag recorded (``{node: {flat key:
    value}}``); ``{}`` for a run outside a sweep.  A key the parameters do not resolve to one node
    keeps the id's key and text."""
    out = {}
    for key, text in sweep_point(run_id):
        node, _, name = key.partition(".")
        if name and name in (params.get(node) or {}):
            out[key] = params[node][name]
            continue
        owners = [n for n, p in params.items() if isinstance(p, dict) and key in p]
        if len(owners) == 1:
            out[f"{owners[0]}.{key}"] = params[owners[0]][key]
        else:
            out[key] = text
    return out
