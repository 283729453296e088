"""Controller sets are data: the shipped ``config/controller_sets.yaml`` and any a campaign file
declares under ``controller_sets:``; external controllers (nodes a user starts, which import
nothing of ours) are declared under ``external_controllers:``.

::

    controller_sets:
      mine:
        description: servo + my feedforward
        controllers: [servo, my_ff]
        params: {my_ff: {gain: 0.5}}
    external_controllers:
      foreign_iir:
        description: an IIR feedforward node written elsewhere
        inputs: [{signal: base_accel_meas, lag: 0}]
        command: u_foreign
        parameters: {b: [1.0], a: [1.0]}      # name: default; the bench sets them on the node
"""
from __future__ import annotations

import difflib
import functools
from dataclasses import dataclass, field, replace
from pathlib import Path

from hdd_bench.core.files import config_dir, load_yaml
from hdd_common.controller import ControllerSpec, Input
from hdd_common.params import ConfigError, Param, Schema
from hdd_common.registry import registered
from hdd_common.wiring import check_input, check_run, check_specs

SET_KEYS = {"description", "controllers", "params", "weights_from_run"}
EXTERNAL_KEYS = {"description", "inputs", "command", "parameters", "in_loop"}


@dataclass(frozen=True)
class ControllerSet:
    """A named set of active controllers and the parameters it fixes."""

    name: str
    controllers: tuple[str, ...]
    params: dict = field(default_factory=dict, hash=False)
    description: str = ""
    weights_from_run: str | None = None     # the campaign run whose final FxLMS weights a frozen run loads
    source: str = ""


def did_you_mean(names, known) -> str:
    """``' (did you mean dob?)'``: the nearest known names to misspelt ``names``, or '' if none is near."""
    near = [m for n in names for m in difflib.get_close_matches(n, list(known), n=2, cutoff=0.6)]
    return f" (did you mean {' or '.join(dict.fromkeys(near))}?)" if near else ""


def _set(name: str, body, where: str, known: dict[str, ControllerSpec]) -> ControllerSet:
    here = f"{where}: controller set {name!r}"
    if not isinstance(body, dict):
        raise ConfigError(f"{here}: expected a mapping with 'controllers:', got {body!r}")
    extra = set(body) - SET_KEYS
    if extra:
        raise ConfigError(f"{here}: unknown key(s) {', '.join(sorted(extra))}; allowed: {', '.join(sorted(SET_KEYS))}")
    names = body.get("controllers")
    if not isinstance(names, list) or not names or not all(isinstance(n, str) for n in names):
        raise ConfigError(f"{here}: 'controllers' must be a non-empty list of controller names")
    unknown = [n for n in names if n not in known]
    if unknown:
        raise ConfigError(f"{here}: unknown controller(s) {', '.join(unknown)}{did_you_mean(unknown, known)}; "
                          f"registered: {', '.join(sorted(known))} (hdd-bench controllers lists them; a plugin registers "
                          "under the entry-point group 'hdd_bench.controllers')")
    if len(set(names)) != len(names):
        raise ConfigError(f"{here}: a controller is listed twice")
    params = body.get("params") or {}
    if not isinstance(params, dict) or not all(isinstance(v, dict) for v in params.values()):
        raise ConfigError(f"{here}: 'params' must map node names to parameters")
    check_run({n: known[n] for n in names}, known, here)
    ref = body.get("weights_from_run")
    if ref is not None and (not isinstance(ref, str) or "fxlms_ff" not in names):
        raise ConfigError(f"{here}: weights_from_run names a run id, and the set needs fxlms_ff")
    return ControllerSet(name, tuple(names), params, str(body.get("description", "")), ref, where)


def parse_sets(data, where: str, known: dict[str, ControllerSpec]) -> dict[str, ControllerSet]:
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: controller sets must be a mapping of set names")
    for name in data:
        if not isinstance(name, str) or not name.isidentifier():
            raise ConfigError(f"{where}: set name {name!r} must be an identifier (it is part of run ids)")
    return {name: _set(name, body, where, known) for name, body in data.items()}


@functools.lru_cache(maxsize=4)
def _builtin_sets(path: Path) -> dict[str, ControllerSet]:
    return parse_sets(load_yaml(path), str(path), registered())


def builtin_sets() -> dict[str, ControllerSet]:
    """The shipped sets (``config/controller_sets.yaml``)."""
    return _builtin_sets(config_dir() / "controller_sets.yaml")


def _infer_param(name: str, default, where: str) -> Param:
    kind = ("bool" if isinstance(default, bool) else "int" if isinstance(default, int) else
            "float" if isinstance(default, float) else "str" if isinstance(default, str) else
            "float_list" if isinstance(default, list) else None)
    if kind is None:
        raise ConfigError(f"{where}: parameter {name}: {default!r} is not a number, string, bool or list of numbers")
    return Param(name, kind, default, "", f"declared in {where}")


def external_specs(data, where: str) -> dict[str, ControllerSpec]:
    """Controllers a campaign declares as nodes the user starts (processes mode only)."""
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: external_controllers must map node names to declarations")
    out = {}
    for name, body in data.items():
        here = f"{where}: external controller {name!r}"
        if not isinstance(body, dict) or set(body) - EXTERNAL_KEYS or "command" not in body or "inputs" not in body:
            raise ConfigError(f"{here}: expected keys inputs, command (and description, parameters, in_loop); "
                              f"allowed: {', '.join(sorted(EXTERNAL_KEYS))}")
        inputs = []
        for i, inp in enumerate(body["inputs"] or []):
            if not isinstance(inp, dict) or "signal" not in inp or set(inp) - {"signal", "lag"}:
                raise ConfigError(f"{here}: inputs[{i}] must be {{signal: NAME, lag: N}}")
            inputs.append(Input(str(inp["signal"]), int(inp.get("lag", 0))))
        params = body.get("parameters") or {}
        schema = Schema(name, str(body.get("description", f"external node declared in {where}")), (
            Param("sample_time_s", "float", 50e-6, "s", "base sample period (set by the bench)", min=1e-6, max=1e-3),
            *(_infer_param(k, v, where) for k, v in params.items())))
        out[name] = ControllerSpec(name, schema.description, schema, tuple(inputs), str(body["command"]),
                                   in_loop=bool(body.get("in_loop", False)), external=True, source=where)
    return out


@dataclass
class Catalogue:
    """The controllers and sets a campaign can use: the registered ones, the shipped sets, and
    what the campaign file itself declares."""

    specs: dict[str, ControllerSpec]
    sets: dict[str, ControllerSet]

    @classmethod
    def load(cls, campaign: dict | None = None, where: str = "", extra: dict | None = None) -> "Catalogue":
        """``extra``: declarations to use besides the registered ones (a script's, a test's)."""
        specs = {**registered(), **(extra or {})}
        if extra:
            check_specs(specs)
        campaign = campaign or {}
        if campaign.get("external_controllers"):
            ext = external_specs(campaign["external_controllers"], where)
            clash = sorted(set(ext) & set(specs))
            if clash:
                raise ConfigError(f"{where}: external controller(s) {', '.join(clash)} have the names of registered "
                                  "ones; give the node another name")
            specs.update(ext)
            check_specs(specs)
            for s in ext.values():
                for inp in s.inputs:
                    check_input(s, inp, {x.command for x in specs.values()})
        sets = dict(builtin_sets())
        if campaign.get("controller_sets"):
            sets.update(parse_sets(campaign["controller_sets"], where, specs))
        return cls(specs, sets)

    def get(self, name: str, where: str = "") -> ControllerSet:
        if name not in self.sets:
            raise ConfigError(f"{where + ': ' if where else ''}controller set {name!r} unknown"
                              f"{did_you_mean([name], self.sets)}; known: "
                              f"{', '.join(self.sets)} (sets are declared in config/controller_sets.yaml or under "
                              "controller_sets: in a campaign file)")
        return self.sets[name]

    def specs_of(self, cset: ControllerSet) -> dict[str, ControllerSpec]:
        return {n: self.specs[n] for n in cset.controllers}

    def unnamed_set(self, names, where: str = "launcher script", name: str | None = None) -> ControllerSet:
        """The ad-hoc set of the controllers ``names`` with their own defaults, named as its run id
        writes it (``servo+iir_ff``), checked as a declared set is (:func:`parse_sets`)."""
        names = list(names)
        # parsed under a placeholder: parse_sets wants an identifier, and the unnamed set's name has '+'
        try:
            cset = parse_sets({"unnamed": {"controllers": names}}, where, self.specs)["unnamed"]
        except ConfigError as exc:
            raise ConfigError(str(exc).replace("controller set 'unnamed'", f"controllers {names}")) from None
        return replace(cset, name=name or SET_JOIN.join(names))


SET_JOIN = "+"      # between the controllers of an ad-hoc set: servo+iir_ff (its run id: sine100_servo+iir_ff)


def resolve_controllers(controllers, catalogue: Catalogue, where: str = "") -> str | list[str]:
    """What a user names as a run's controllers, checked: a named set (``fb``), or the controllers
    of an ad-hoc set, joined by ``+`` (``servo+peak_filter``) or as a list.

    Parameters
    ----------
    controllers : str or sequence of str
        A set's name, controller names joined by ``+``, or a list of controller names.
    catalogue : Catalogue
        The controllers and sets known (registered, shipped, a campaign file's).
    where : str
        Where the names came from, for the messages (``--controllers``).

    Returns
    -------
    str or list of str
        The set's name, or the controllers in the order given: what :func:`hdd_bench.run.build_run`
        and ``Bench.run`` take (a run of ``[a, b]`` has the run id ``<profile>_a+b``).

    Raises
    ------
    ConfigError
        An unknown set or controller, an empty or repeated name, controllers without the required
        ones (the servo) or one that reads a signal none of them produces; the message lists the
        known sets and controllers.
    """
    here = f"{where}: " if where else ""
    required = [n for n, s in catalogue.specs.items() if s.required]
    example = SET_JOIN.join(required + [next((n for n in catalogue.specs if n not in required), "my_ff")])
    sets = f"known sets: {', '.join(catalogue.sets)}"
    choices = (f"{sets}; or controllers joined by '{SET_JOIN}' (e.g. {example}) of: {', '.join(sorted(catalogue.specs))} "
               "(hdd-bench controllers lists both)")
    if isinstance(controllers, str) and SET_JOIN not in controllers:
        name = controllers.strip()
        if name in catalogue.sets:
            return name
        if name in catalogue.specs:
            alone = SET_JOIN.join(dict.fromkeys(required + [name]))
            raise ConfigError(f"{here}{name!r} is a controller, not a controller set: run it as {alone}; {choices}")
        raise ConfigError(f"{here}controller set {name!r} unknown{did_you_mean([name], catalogue.sets)}; {choices}")
    text = controllers if isinstance(controllers, str) else None
    names = [n.strip() for n in text.split(SET_JOIN)] if text is not None else list(controllers)
    shown = repr(text) if text is not None else str(names)
    if not names or not all(isinstance(n, str) and n for n in names):
        raise ConfigError(f"{here}controllers {shown}: expected controller names joined by '{SET_JOIN}' "
                          f"(an empty one between two '{SET_JOIN}'?); {choices}")
    unknown = [n for n in names if n not in catalogue.specs]
    if unknown:
        sets_named = [n for n in unknown if n in catalogue.sets]
        hint = f" ({', '.join(sets_named)}: a set, not a controller)" if sets_named else did_you_mean(unknown, catalogue.specs)
        raise ConfigError(f"{here}controllers {shown}: unknown controller(s) {', '.join(unknown)}{hint}; {choices}")
    try:
        catalogue.unnamed_set(names, where or "controllers")
    except ConfigError as exc:
        raise ConfigError(f"{exc}; {sets}".replace(f"controllers {names}", f"controllers {shown}")) from None
    return names
