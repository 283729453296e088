"""Parameter sweeps in campaign files: a run entry's ``sweep:`` turns each of its runs into one
run per point, every point validated before the first run starts.

::

    runs:
      - profiles: [sine100]
        controllers: [dob]
        sweep:                                   # <node>.<parameter>: [values]
          disturbance_observer.q_cutoff_hz: [1500, 3000, 5000]
          shaker.profile.amplitude_g: [0.5, 1.0]
        sweep_mode: grid                         # grid (default): every combination; zip: element-wise
        sweep_max_points: 1000                   # a larger sweep is refused unless this is raised

A key is any schema key of the run's nodes: ``bench``, ``shaker``, ``drive_plant``,
``accel_pair``, or a controller every set of the entry has.  The grid runs the combinations in
the order written (the first key varies slowest); zip pairs the lists, which must be as long as
each other.  The swept values go on top of the set's, the campaign defaults' and the entry's
parameters.  Each point's run id names its values (:func:`hdd_bench.core.run_id_of`):
``sine100_dob~q_cutoff_hz=1500,profile.amplitude_g=0.5``.
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

from hdd_bench.core import BASE_NODES, Catalogue, ControllerSet, all_schemas, did_you_mean, sweep_value_text
from hdd_common.params import ConfigError

SWEEP_KEYS = {"sweep", "sweep_mode", "sweep_max_points"}
MODES = ("grid", "zip")
MAX_POINTS = 1000         # a sweep larger than this is most likely a typo (a bag is 17.5 MB per simulated second)


@dataclass(frozen=True)
class Sweep:
    """The points of one run entry's sweep.

    ``keys`` are the full keys (``node.param``) in the order written, ``id_keys`` the same keys
    as run ids write them (the parameter's name, or ``node.param`` where that name alone would
    not say which node's), ``points`` each point's values, checked and coerced by the schemas.
    """

    keys: tuple[str, ...]
    id_keys: tuple[str, ...]
    points: tuple[tuple, ...]
    mode: str = "grid"

    def id_point(self, point: tuple) -> tuple[tuple[str, object], ...]:
        """``((id key, value), ...)``: what the point's run id says."""
        return tuple(zip(self.id_keys, point))

    def values(self, point: tuple) -> dict:
        """``{full key: value}`` of a point."""
        return dict(zip(self.keys, point))

    def layer(self, point: tuple) -> dict[str, dict]:
        """The point's parameters as a layer ``{node: {param: value}}``, the bench's left out
        (they go with the run's bench options, which come last)."""
        out: dict[str, dict] = {}
        for key, value in zip(self.keys, point):
            node, param = key.split(".", 1)
            if node != "bench":
                out.setdefault(node, {})[param] = value
        return out

    def bench(self, point: tuple) -> dict:
        """The point's ``bench.*`` values ``{param: value}``."""
        return {k.split(".", 1)[1]: v for k, v in zip(self.keys, point) if k.startswith("bench.")}

    def text(self, point: tuple) -> str:
        return ", ".join(f"{k} = {sweep_value_text(v)}" for k, v in zip(self.keys, point))


def parse_sweep(entry: dict, where: str, catalogue: Catalogue, sets: list[ControllerSet]) -> Sweep | None:
    """The sweep of a campaign run entry (None without ``sweep:``), refused with the key and the
    fix: an unknown node or key, a controller some set of the entry lacks, a value the key's
    schema refuses, an empty list, zip lists of unequal length, more points than
    ``sweep_max_points``.

    Parameters
    ----------
    entry : dict
        The run entry as the campaign file has it.
    where : str
        ``<file>: runs[i]``, for the messages.
    catalogue : Catalogue
        The campaign's controllers and sets.
    sets : list of ControllerSet
        The entry's controller sets.
    """
    if "sweep" not in entry:
        stray = sorted(SWEEP_KEYS & set(entry))
        if stray:
            raise ConfigError(f"{where}: {', '.join(stray)} without 'sweep:'; add sweep: {{node.param: [values]}} "
                              "or remove it")
        return None
    body = entry["sweep"]
    here = f"{where}: sweep"
    if not isinstance(body, dict) or not body:
        raise ConfigError(f"{here}: expected a mapping of <node>.<parameter> to a list of values, e.g. "
                          f"sweep: {{disturbance_observer.q_cutoff_hz: [1500, 3000]}}; got {body!r}")
    mode = entry.get("sweep_mode", "grid")
    if mode not in MODES:
        raise ConfigError(f"{where}: sweep_mode = {mode!r}: expected grid (every combination) or zip (the lists "
                          "element-wise)")
    limit = entry.get("sweep_max_points", MAX_POINTS)
    if isinstance(limit, bool) or not isinstance(limit, int) or limit < 1:
        raise ConfigError(f"{where}: sweep_max_points = {limit!r}: expected a whole number >= 1")
    schemas = all_schemas(catalogue.specs)
    in_entry = ["bench", *BASE_NODES, *dict.fromkeys(c for s in sets for c in s.controllers)]
    keys, lists = [], []
    for key, values in body.items():
        node, param = _split_key(key, here, schemas, in_entry, sets)
        if not isinstance(values, list):
            raise ConfigError(f"{here}: {key}: expected a list of values, got {values!r}; write {key}: [{values!r}] "
                              "for one value, or put a fixed value under params:")
        if not values:
            raise ConfigError(f"{here}: {key}: an empty list; give at least one value")
        p = schemas[node][param]
        checked = [p.check(v, f"{here}: {node}") for v in values]
        try:
            texts = [sweep_value_text(v) for v in checked]
        except ConfigError as exc:
            hint = " (name a drive configuration by its name, e.g. literal)" if key == "bench.drive" else ""
            raise ConfigError(f"{here}: {key}: {exc}{hint}") from None
        dup = next((t for i, t in enumerate(texts) if t in texts[:i]), None)
        if dup is not None:
            raise ConfigError(f"{here}: {key}: the value {dup} is listed twice; each point runs once")
        keys.append(f"{node}.{param}")
        lists.append(checked)
    lengths = [len(v) for v in lists]
    if mode == "zip" and len(set(lengths)) > 1:
        raise ConfigError(f"{here}: sweep_mode zip pairs the lists element-wise, but they have "
                          f"{', '.join(f'{k}: {n}' for k, n in zip(keys, lengths))} values; give every list the same "
                          "length, or use sweep_mode: grid for every combination")
    n = lengths[0] if mode == "zip" else math.prod(lengths)
    if n > limit:
        shape = " x ".join(str(x) for x in lengths)
        raise ConfigError(f"{here}: {n} points ({mode} of {shape}) per profile and set, more than sweep_max_points = "
                          f"{limit}; raise sweep_max_points: {n} if you mean it (a bag is about 17.5 MB per simulated "
                          "second), or sweep fewer values")
    points = tuple(zip(*lists)) if mode == "zip" else tuple(itertools.product(*lists))
    return Sweep(tuple(keys), id_keys(keys, {n: schemas[n] for n in in_entry}), points, mode)


def _split_key(key, here: str, schemas: dict, in_entry: list[str], sets: list[ControllerSet]) -> tuple[str, str]:
    if not isinstance(key, str) or "." not in key:
        raise ConfigError(f"{here}: key {key!r}: expected <node>.<parameter>, e.g. disturbance_observer.q_cutoff_hz or "
                          "shaker.profile.amplitude_g")
    node, param = key.split(".", 1)
    if node not in schemas:
        raise ConfigError(f"{here}: {key}: unknown node {node!r}{did_you_mean([node], in_entry)}; the nodes of this "
                          f"entry's runs: {', '.join(in_entry)}")
    missing = [s.name for s in sets if node not in ("bench", *BASE_NODES) and node not in s.controllers]
    if missing:
        have = "; ".join(f"{s.name}: {', '.join(s.controllers)}" for s in sets if s.name in missing)
        raise ConfigError(f"{here}: {key}: controller set {missing[0]} has no {node} ({have}); a sweep sets its keys "
                          f"in every set of the entry: put {', '.join(missing)} in a run entry of its own")
    known = [p.name for p in schemas[node].params]
    if param not in known:
        raise ConfigError(f"{here}: {key}: unknown parameter {param!r} of {node}{did_you_mean([param], known)}; "
                          f"its parameters: {', '.join(known)} (docs/parameters.md)")
    if node in BASE_NODES and param == "seed":
        raise ConfigError(f"{here}: {key}: the bench seeds every node from bench.seed; sweep bench.seed instead")
    if node != "bench" and param == "sample_time_s":
        raise ConfigError(f"{here}: {key}: every node runs at the base period; sweep bench.sample_time_s instead")
    return node, param


def id_keys(keys: list[str], schemas: dict) -> tuple[str, ...]:
    """The swept keys as run ids write them: the parameter's name (``q_cutoff_hz``), or
    ``node.param`` where another swept key, or another node of the runs, has a parameter of that
    name (``bench.seed``, ``drive_plant.adc.bits``), so that the id alone says which key it is."""
    params = [k.split(".", 1)[1] for k in keys]
    owners = {name: [n for n, s in schemas.items() if any(p.name == name for p in s.params)] for name in params}
    return tuple(k if params.count(p) > 1 or len(owners[p]) > 1 else p for k, p in zip(keys, params))
