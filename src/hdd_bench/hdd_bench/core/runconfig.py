"""A run's configuration, validated and complete: what the runners take and the bag records."""
from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field

from hdd_bench import __version__
from hdd_common.controller import ControllerSpec

BASE_NODES = ("shaker", "drive_plant", "accel_pair")


def config_hash(obj) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True).encode()).hexdigest()[:16]


@dataclass
class RunConfig:
    """Everything a run needs; ``to_json`` is what the bag stores.

    ``specs`` are the declarations of the run's controllers, in the set's order (the servo first
    in the built-in sets); ``set_source`` says where the controller set was declared.
    """

    run_id: str
    profile: str
    controller_set: str
    params: dict[str, dict]
    specs: dict[str, ControllerSpec] = field(default_factory=dict)
    set_source: str = ""
    # controllers whose parameters are completed just before the run (weights of a campaign run)
    pending: dict[str, str] = field(default_factory=dict)

    @property
    def bench(self) -> dict:
        return self.params["bench"]

    @property
    def controllers(self) -> tuple[str, ...]:
        return tuple(self.specs)

    @property
    def ts(self) -> float:
        return self.bench["sample_time_s"]

    @property
    def samples(self) -> int:
        return int(round(self.bench["duration_s"] / self.ts))

    def with_controllers(self, names, run_id: str | None = None, params: dict | None = None) -> "RunConfig":
        """The same run with only ``names`` of its controllers (a pilot, a linearized loop)."""
        return RunConfig(run_id or self.run_id, self.profile, self.controller_set,
                         params if params is not None else self.params,
                         {n: self.specs[n] for n in names}, self.set_source,
                         {n: w for n, w in self.pending.items() if n in names})

    def to_json(self) -> dict:
        body = {"run_id": self.run_id, "profile": self.profile, "controller_set": self.controller_set,
                "controllers": list(self.controllers), "version": __version__,
                "controller_declarations": {n: declaration(s) for n, s in self.specs.items()},
                "controller_set_source": self.set_source,
                "params": {n: self.params[n] for n in ("bench",) + BASE_NODES + self.controllers if n in self.params}}
        # weights loaded from another run are that run's result, not this run's configuration:
        # the hash names their source, so resuming a campaign recognises the run before it loads them
        # (the view shares the values it does not change: a deep copy of the parameters cost more
        # than the hash; docs/performance.md)
        view = {k: v for k, v in body.items() if k != "controller_set_source"}
        view["params"] = dict(body["params"])
        ff = view["params"].get("fxlms_ff")
        if ff and ff.get("weights_from"):
            view["params"]["fxlms_ff"] = {**ff, "weights": f"from {ff['weights_from']}"}
        view["controller_declarations"] = {n: {k: v for k, v in d.items() if k != "source"}
                                           for n, d in body["controller_declarations"].items()}
        body["config_hash"] = config_hash(view)
        return body


def declaration(spec: ControllerSpec) -> dict:
    """What a bag records of a controller's declaration (enough to read the bag without the plugin)."""
    return {"inputs": [[i.signal, i.lag] for i in spec.inputs], "command": spec.command,
            "command_topic": spec.command_topic, "compiled": spec.compiled, "external": spec.external,
            "in_loop": spec.in_loop, "snapshots": spec.snapshots, "source": spec.source}
