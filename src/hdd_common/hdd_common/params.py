"""Declared parameter schemas: one per node, the single source of truth.

In the spirit of generate_parameter_library: each node's parameters are
declared once (name, type, default, unit, allowed range, one-line reason).
From that declaration the node declares its ROS parameters, the bench
validates campaign and parameter files before any run starts, the default
``config/params/*.yaml`` files and the tables of docs/parameters.md are generated.

No ROS here: :class:`hdd_common.ros_node.SampleNode` declares a schema's parameters in rclpy.
"""
from __future__ import annotations

import array
import math
from dataclasses import dataclass, field
from typing import Any

from .md_table import header, row


class ConfigError(ValueError):
    """A configuration value was refused; the message names file, key and fix."""


_TYPES = {"float": (float, int), "int": (int,), "bool": (bool,), "str": (str,),
          "float_list": (list, tuple, array.array)}   # rclpy hands double arrays over as array('d')


@dataclass(frozen=True)
class Param:
    """One declared parameter.

    Parameters
    ----------
    name : str
        Dotted name, e.g. ``actuator.reading``.
    type : {'float', 'int', 'bool', 'str', 'float_list'}
    default : value of that type
    unit : str
        SI unit, ``'1'`` for dimensionless, ``''`` for enumerations.
    description : str
        One line: what it is and why the default.
    min, max : float, optional
        Inclusive bounds (``min_open`` / ``max_open`` make them exclusive).
    choices : tuple of str, optional
        Allowed values for ``str`` parameters.
    """

    name: str
    type: str
    default: Any
    unit: str
    description: str
    min: float | None = None
    max: float | None = None
    min_open: bool = False
    max_open: bool = False
    choices: tuple[str, ...] | None = None

    def allowed(self) -> str:
        """Human-readable allowed range, in the words the error messages use."""
        if self.choices:
            return "one of " + ", ".join(repr(c) for c in self.choices)
        if self.type == "bool":
            return "true or false"
        lo = "" if self.min is None else f"{'>' if self.min_open else '>='} {self.min:g}"
        hi = "" if self.max is None else f"{'<' if self.max_open else '<='} {self.max:g}"
        what = {"float": "a number", "int": "an integer", "str": "a string",
                "float_list": "a list of numbers"}[self.type]
        rng = " and ".join(x for x in (lo, hi) if x)
        return f"{what}{' ' + rng if rng else ''}" + (f" [{self.unit}]" if self.unit not in ("", "1") else "")

    def check(self, value: Any, where: str) -> Any:
        """Return ``value`` coerced to the declared type, or raise :class:`ConfigError`."""
        def fail(problem: str) -> ConfigError:
            return ConfigError(f"{where}: {self.name} = {value!r}: {problem}; allowed: {self.allowed()}. "
                               f"({self.description})")
        if self.type == "bool":
            if not isinstance(value, bool):
                raise fail("wrong type")
            return value
        if isinstance(value, bool) or not isinstance(value, _TYPES[self.type]):
            raise fail("wrong type")
        if self.type == "float_list":
            items = []
            for v in value:
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                    raise fail("every item must be a finite number")
                items.append(float(v))
            for v in items:
                self._check_range(v, fail)
            return items
        if self.type == "float":
            value = float(value)
            if not math.isfinite(value):
                raise fail("not a finite number")
        if self.type == "str":
            if self.choices and value not in self.choices:
                raise fail("not an allowed value")
            return value
        self._check_range(value, fail)
        return value

    def _check_range(self, v: float, fail) -> None:
        if self.min is not None and (v < self.min or (self.min_open and v == self.min)):
            raise fail("below the allowed range")
        if self.max is not None and (v > self.max or (self.max_open and v == self.max)):
            raise fail("above the allowed range")


@dataclass(frozen=True)
class Schema:
    """The declared parameters of one node."""

    node: str
    description: str
    params: tuple[Param, ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        names = [p.name for p in self.params]
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise ValueError(f"schema {self.node}: duplicate parameters {sorted(dup)}")
        for p in self.params:
            p.check(p.default, f"schema {self.node}")
        # looked up by every validation: a population run validates a dozen layers and nodes
        object.__setattr__(self, "_known", {p.name: p for p in self.params})

    def __getitem__(self, name: str) -> Param:
        for p in self.params:
            if p.name == name:
                return p
        raise KeyError(name)

    def defaults(self) -> dict[str, Any]:
        """Flat ``{dotted name: default}``."""
        return {p.name: p.default for p in self.params}

    def validate(self, values: dict[str, Any], where: str) -> dict[str, Any]:
        """Defaults overlaid with ``values`` (flat or nested), every value checked.

        Raises
        ------
        ConfigError
            For an unknown key (with the nearest known names), a wrong type or
            a value out of range.
        """
        out = self.defaults()
        out.update(self.check_values(values, where))
        return out

    def check_values(self, values: dict[str, Any], where: str) -> dict[str, Any]:
        """``values`` (flat or nested) as flat ``{dotted name: value}``, every value checked and
        coerced, no defaults added: :meth:`validate` of a layer that sets a few keys.

        Raises
        ------
        ConfigError
            As :meth:`validate`.
        """
        known = self._known
        at = f"{where}: {self.node}"
        out = {}
        for key, value in flatten(values).items():
            if key not in known:
                raise ConfigError(f"{where}: unknown parameter {self.node}.{key}; "
                                  f"known: {_closest(key, known)}. Fix the spelling or remove it.")
            out[key] = known[key].check(value, at)
        return out


def flatten(values: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{'a': {'b': 1}}`` -> ``{'a.b': 1}`` (the ROS 2 parameter-file convention)."""
    if not isinstance(values, dict):
        raise ConfigError(f"expected a mapping of parameters at {prefix or 'top level'}, got {values!r}")
    out: dict[str, Any] = {}
    for k, v in values.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten(v, name + "."))
        else:
            out[name] = v
    return out


def nest(flat: dict[str, Any]) -> dict[str, Any]:
    """Inverse of :func:`flatten`."""
    out: dict[str, Any] = {}
    for key, value in flat.items():
        node = out
        *head, last = key.split(".")
        for h in head:
            node = node.setdefault(h, {})
        node[last] = value
    return out


def _closest(key: str, known) -> str:
    import difflib
    near = difflib.get_close_matches(key, list(known), n=3, cutoff=0.5)
    return ", ".join(near) if near else ", ".join(sorted(known))


def _yaml_scalar(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        text = repr(v)
        if "e" in text and "." not in text.split("e")[0]:   # YAML 1.1 floats need a dot: 5.0e-05
            mant, exp = text.split("e")
            text = f"{mant}.0e{exp}"
        return text
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_yaml_scalar(x) for x in v) + "]"
    if isinstance(v, str):
        return v if v else '""'     # a bare empty value would read back as null
    return str(v)


def render_yaml(schema: Schema) -> str:
    """A ROS 2 parameter file (``ros__parameters``) of the defaults, commented."""
    lines = [f"{schema.node}:", "  ros__parameters:"]
    opened: list[str] = []
    for p in schema.params:
        *head, last = p.name.split(".")
        common = 0
        while common < min(len(head), len(opened)) and head[common] == opened[common]:
            common += 1
        opened = opened[:common]
        for h in head[common:]:
            lines.append("    " + "  " * len(opened) + f"{h}:")
            opened.append(h)
        lines.append("    " + "  " * len(opened) + f"# {p.description}; allowed: {p.allowed()}")
        lines.append("    " + "  " * len(opened) + f"{last}: {_yaml_scalar(p.default)}")
    return "\n".join(lines) + "\n"


def markdown_table(schema: Schema) -> str:
    """The Markdown table of one schema (docs/parameters.md)."""
    rows = [f"#### `{schema.node}`: {schema.description}", "",
            *header("parameter", "default", "unit", "allowed", "description")]
    for p in schema.params:
        rows.append(row(f"`{p.name}`", f"`{_yaml_scalar(p.default)}`", p.unit or "-", p.allowed(), p.description))
    return "\n".join(rows) + "\n"
