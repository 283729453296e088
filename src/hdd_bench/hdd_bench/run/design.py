"""What the bench offers a controller's design hook before a run (:class:`DesignContext`): the
run's parameters, closed-loop impulse responses and pilot runs from the run's own cores.

The designs themselves belong to the controllers (``hdd_controllers.designs`` for the built-in
ones, a plugin's own ``design`` for others); the order is the in-loop controllers first, so that
a feedforward designed against the closed loop sees the loop it will run in.
"""
from __future__ import annotations

import numpy as np

from hdd_bench.core import RunConfig
from hdd_bench.run.direct import Cores, simulate_block
from hdd_bench.run.fused import Composition
from hdd_common.controller import DesignContext


def linearized(params: dict[str, dict]) -> dict[str, dict]:
    """The run's parameters with the converters ideal and the PES noise off (a linear loop)."""
    lin = {k: dict(v) for k, v in params.items()}
    lin["drive_plant"].update({"adc.quantize": False, "dac.quantize": False, "pes.noise_rms_m": 0.0})
    return lin


# the impulse responses made in this process, by their inputs (closed_loop_impulse), and how many
# were asked for and found there: a drive's FxLMS training run and its frozen runs share one
_IMPULSES: dict[str, np.ndarray] = {}
IMPULSE_COUNTS = {"asked": 0, "reused": 0}


def closed_loop_impulse(run: RunConfig, controllers, update_every: int, length_s: float) -> np.ndarray:
    """The PES [m] answer of the linearized loop closed by ``controllers`` to a 1 V command pulse held
    over ``update_every`` samples at the DAC input, sampled every ``update_every`` samples [m/V].

    It comes from the run's own cores (ideal converters, no noise, no excitation), so it is the
    actual closed loop of eq. (3.2) for whichever feedback controllers are named, with every delay
    and mode of the plant model.

    Simulated once per process for the same inputs (the linearized plant, the accelerometers, the
    named controllers' parameters, ``update_every``, ``length_s``): the FxLMS's secondary path of
    a population's drive is the same for its training run and its frozen runs; each caller gets
    its own copy (``IMPULSE_COUNTS`` counts those asked for and those reused).
    """
    import json
    lin = run.with_controllers(controllers, run.run_id + ".impulse", linearized(run.params))
    names = list(lin.specs)
    key = json.dumps([names, [lin.params[n] for n in names], lin.params["drive_plant"], lin.params["accel_pair"],
                      int(update_every), float(length_s)], sort_keys=True, default=repr)
    IMPULSE_COUNTS["asked"] += 1
    if key in _IMPULSES:
        IMPULSE_COUNTS["reused"] += 1
        return _IMPULSES[key].copy()
    h = _simulated_impulse(lin, update_every, length_s)
    if len(_IMPULSES) >= 64:
        _IMPULSES.pop(next(iter(_IMPULSES)))
    _IMPULSES[key] = h
    return h.copy()


def impulse_counts() -> dict[str, int]:
    """How many closed-loop impulse responses this process was asked for so far, and how many of
    them it had made already (:func:`closed_loop_impulse`)."""
    return dict(IMPULSE_COUNTS)


def _simulated_impulse(lin: RunConfig, update_every: int, length_s: float) -> np.ndarray:
    """:func:`closed_loop_impulse` of the linearized run ``lin``, simulated."""
    cores = Cores(lin)
    ts = lin.params["drive_plant"]["sample_time_s"]
    n_slow = max(2, int(round(length_s / (update_every * ts))))
    pulse = 1e-3       # V; small enough that nothing clips
    # the pulse enters at the DAC output (the plant-input path); with ideal converters that is the
    # command sum itself
    exc = np.zeros(n_slow * update_every)
    exc[:update_every] = pulse
    out = {"pes": np.zeros(exc.size)}
    simulate_block(cores, exc, "plant_input", out)
    return out["pes"][::update_every] / pulse


def pilot(run: RunConfig, controllers, seconds: float) -> dict[str, np.ndarray]:
    """The first ``seconds`` (at most the run's length) of the run's profile with ``controllers`` only."""
    cfg = run.with_controllers(controllers, run.run_id + ".pilot", {k: dict(v) for k, v in run.params.items()})
    cores = Cores(cfg)
    n = int(round(min(seconds, run.bench["duration_s"]) / run.ts))
    out = {s: np.zeros(n) for s in Composition(cfg.specs).signals}
    simulate_block(cores, cores.shaker.block(n), cfg.params["shaker"]["profile.target"], out)
    return out


class BenchDesignContext(DesignContext):
    """The bench's :class:`hdd_common.controller.DesignContext` for one run."""

    def __init__(self, run: RunConfig, weights_loader):
        self.run = run
        self.params = run.params
        self.controllers = run.controllers
        self.run_id, self.profile = run.run_id, run.profile
        self._weights_loader = weights_loader

    def defer(self, controller: str, what: str) -> None:
        self.run.pending[controller] = what

    def loop_controllers(self) -> tuple:
        # an external node has no core here, so the linearized loop cannot hold it
        return tuple(n for n, s in self.run.specs.items() if s.in_loop and not s.external)

    def load_weights(self, ref: str):
        return self._weights_loader(ref) if self._weights_loader is not None else None

    def closed_loop_impulse(self, controllers, update_every: int, length_s: float) -> np.ndarray:
        return closed_loop_impulse(self.run, controllers, update_every, length_s)

    def pilot(self, controllers, seconds: float) -> dict:
        return pilot(self.run, controllers, seconds)


def design_order(run: RunConfig) -> list[str]:
    """The loop's controllers first (a feedforward's G_out_hat is the loop it runs in), then the rest."""
    return sorted(run.specs, key=lambda n: (not run.specs[n].in_loop, list(run.specs).index(n)))
