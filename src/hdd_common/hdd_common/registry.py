"""The controllers installed in this Python environment, found through the entry-point group
``hdd_bench.controllers`` (the built-in ones are registered the same way, by ``hdd_controllers``)."""
from __future__ import annotations

import copyreg
import functools
import importlib.metadata

from .controller import ControllerSpec
from .params import ConfigError
from .wiring import check_specs

ENTRY_POINT_GROUP = "hdd_bench.controllers"


def spec_from_entry_point(ep) -> ControllerSpec:
    try:
        spec = ep.load()
    except Exception as exc:   # a broken plugin must not take the bench down: it is named instead
        raise ConfigError(f"controller plugin {ep.name!r} ({ep.value}): cannot be loaded: "
                          f"{type(exc).__name__}: {exc}") from None
    if callable(spec) and not isinstance(spec, ControllerSpec):
        spec = spec()
    if not isinstance(spec, ControllerSpec):
        raise ConfigError(f"controller plugin {ep.name!r} ({ep.value}) is a {type(spec).__name__}, "
                          "not a hdd_common.controller.ControllerSpec")
    if spec.name != ep.name:
        raise ConfigError(f"controller plugin {ep.value}: declares name {spec.name!r} but is registered as "
                          f"{ep.name!r}; use the same name in the entry point")
    dist = getattr(ep, "dist", None)
    where = f"{dist.name} {dist.version}" if dist is not None else ep.value
    return ControllerSpec(**{**spec.__dict__, "source": f"entry point {ENTRY_POINT_GROUP}:{ep.name} ({where})",
                             "locator": ep.value})


@functools.lru_cache(maxsize=1)
def registered() -> dict[str, ControllerSpec]:
    """Every installed controller, by name (read once per process from the entry points)."""
    out: dict[str, ControllerSpec] = {}
    for ep in sorted(importlib.metadata.entry_points(group=ENTRY_POINT_GROUP), key=lambda e: e.name):
        if ep.name in out:
            continue       # the same distribution seen twice on sys.path
        out[ep.name] = spec_from_entry_point(ep)
    check_specs(out)
    return out


def controller(name: str, extra: dict[str, ControllerSpec] | None = None) -> ControllerSpec:
    """The declaration of controller ``name`` (``extra``: controllers a campaign file declares)."""
    table = {**registered(), **(extra or {})}
    if name not in table:
        raise ConfigError(f"controller {name!r} is not registered; registered: {', '.join(sorted(table))} "
                          f"(a plugin registers under the entry-point group {ENTRY_POINT_GROUP!r}; "
                          "pip install -e its package)")
    return table[name]


def load_spec(ref: str) -> ControllerSpec:
    """A registered controller's name, or ``module:ATTR`` of a declaration (a ControllerSpec, or a
    function returning one): what ``controller_node`` takes, so a declaration can run before it is
    registered."""
    if ":" not in ref:
        return controller(ref)
    import importlib
    module, _, attr = ref.partition(":")
    try:
        spec = getattr(importlib.import_module(module), attr)
    except (ImportError, AttributeError) as exc:
        raise ConfigError(f"controller {ref!r}: cannot be imported ({type(exc).__name__}: {exc})") from None
    if callable(spec) and not isinstance(spec, ControllerSpec):
        spec = spec()
    if not isinstance(spec, ControllerSpec):
        raise ConfigError(f"controller {ref!r} is a {type(spec).__name__}, not a ControllerSpec")
    return ControllerSpec(**{**spec.__dict__, "source": spec.source or f"module {ref}", "locator": ref})


@functools.lru_cache(maxsize=None)
def _loaded(ref: str) -> ControllerSpec | None:
    """``load_spec(ref)`` once per process, or None where it cannot be loaded here."""
    try:
        return load_spec(ref)
    except ConfigError:
        return None


def loads_as_locator(spec: ControllerSpec) -> bool:
    """Whether ``spec.locator`` loads a declaration equal to ``spec`` (so it can stand for it)."""
    return _loaded(spec.locator) == spec


def _pickle_spec(spec: ControllerSpec):
    """A declaration is pickled as its locator when it has one and that locator loads this very
    declaration, so another process (a Dask worker) imports it, as a node process does.  Pickled
    whole, its compiled steps would travel as code: numba pickles a dispatcher's function by
    value, and a population's scheduler and each worker rebuilt them for every run.  A declaration changed after loading (another
    ``make_core`` by ``dataclasses.replace``) is not what its locator loads: it goes whole."""
    if spec.locator and loads_as_locator(spec):
        return spec_by_locator, (spec.locator, spec.source)
    return spec.__reduce_ex__(2)


# registered here, where declarations are loaded, rather than as ControllerSpec.__reduce__ (the
# declaration's module does not import the registry); pickle and cloudpickle both consult it
copyreg.pickle(ControllerSpec, _pickle_spec)


@functools.lru_cache(maxsize=None)
def spec_by_locator(ref: str, source: str) -> ControllerSpec:
    """The declaration ``ref`` (``module:ATTR`` or a registered name) loads, with ``source`` as
    where it was declared: what a pickled :class:`ControllerSpec` becomes in another process, the
    same object for every run that process is given."""
    # not loadable here: load_spec raises the ConfigError that names the declaration and why
    spec = _loaded(ref) or load_spec(ref)
    return spec if spec.source == source else ControllerSpec(**{**spec.__dict__, "source": source})
