"""The stability check before a run: from the closed loop's poles where the controllers declare
linear models, else from the linearized loop's impulse response.

With every in-loop controller modelled (``ControllerSpec.linear_model``), the loop of the run's
modelled controllers is built (:class:`hdd_bench.analysis.LinearLoop`) and its poles must lie
inside |z| = 1; a refusal names the pole, the controller whose removal makes the loop stable, and
the key that runs it anyway.  A loop with an in-loop controller that declares no model is
simulated instead: its impulse response must decay over the second half of
``bench.stability_horizon_s`` (or be dead by then), which a stable loop does however slowly it
rings (a 0.5 Hz-wide resonance loses half its envelope in 0.45 s).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hdd_bench.core import RunConfig
from hdd_bench.run.design import closed_loop_impulse

# an impulse response counts as dead once its tail is this far below its peak
DEAD_RATIO = 1e-3
# ... and as decaying when the tail's envelope is below this fraction of the middle one
DECAY_RATIO = 0.9


@dataclass(frozen=True)
class ImpulseCheck:
    """What the impulse check saw: the largest |response| over the last tenth of the horizon
    over the largest overall (``tail_ratio``) and over the largest around its middle
    (``decay_ratio``), and the horizon [s]."""

    stable: bool
    tail_ratio: float
    decay_ratio: float
    horizon_s: float

    def words(self) -> str:
        return (f"impulse response over {self.horizon_s:g} s: tail/peak {self.tail_ratio:.2g}, "
                f"tail/middle {self.decay_ratio:.2g}")


def impulse_check(run: RunConfig, controllers, horizon_s: float) -> ImpulseCheck:
    """Whether the run's loop with ``controllers``, linearized, is stable by its impulse response
    (:func:`hdd_bench.run.design.closed_loop_impulse`): dead (tail/peak < 1e-3) or decaying
    (the envelope of the last tenth below 0.9 of that around the middle)."""
    h = np.abs(closed_loop_impulse(run, controllers, 1, horizon_s))
    n = h.size
    peak = float(np.max(h)) if n else 0.0
    tail = float(np.max(h[int(0.9 * n):])) if n else 0.0
    middle = float(np.max(h[int(0.45 * n):max(int(0.55 * n), int(0.45 * n) + 1)])) if n else 0.0
    tail_ratio = tail / peak if peak > 0 else 0.0
    decay_ratio = tail / middle if middle > 0 else 0.0
    stable = bool(np.isfinite(tail_ratio) and (tail_ratio < DEAD_RATIO or decay_ratio < DECAY_RATIO))
    return ImpulseCheck(stable, tail_ratio, decay_ratio, horizon_s)


def linear_loop_decays(run: RunConfig, controllers, seconds: float = 1.0) -> tuple[bool, float]:
    """Whether the run's loop with ``controllers``, linearized, is stable by its impulse response
    over ``seconds`` (:func:`impulse_check`): ``(stable, tail/peak)``."""
    check = impulse_check(run, controllers, seconds)
    return check.stable, check.tail_ratio


@dataclass(frozen=True)
class PoleCheck:
    """The closed loop's pole of largest |z| and, when it is unstable, the controller that makes it so."""

    stable: bool
    pole: complex
    radius: float
    freq_hz: float
    controllers: tuple[str, ...]
    culprit: str | None = None

    def words(self) -> str:
        return f"closed-loop pole at |z| = {self.radius:.6f}, {self.freq_hz:.1f} Hz"


def modelled_controllers(run: RunConfig) -> list[str]:
    """The run's controllers the pole check can hold: declared models, parameters complete."""
    return [n for n, s in run.specs.items()
            if s.linear_model is not None and not s.external and n not in run.pending]


def pole_check(run: RunConfig, controllers) -> PoleCheck:
    """The poles of the run's linear loop with ``controllers`` (every one modelled)."""
    from hdd_bench.analysis import LinearLoop
    from hdd_bench.run.direct import FixedBlocks
    from hdd_plant.drive import DrivePlant
    specs = {n: run.specs[n] for n in controllers}
    # the run's plant, discretized once for its build's checks and its run (FixedBlocks)
    plant = FixedBlocks.template(DrivePlant, run.params["drive_plant"])
    loop = LinearLoop(run.params, specs, plant=plant)
    z, radius, f = loop.worst_pole()
    culprit = None
    if radius >= 1.0:
        for name in controllers:
            if run.specs[name].required:
                continue
            rest = {n: s for n, s in specs.items() if n != name}
            if LinearLoop(run.params, rest, plant=plant).stable:
                culprit = name
                break
    return PoleCheck(radius < 1.0, z, radius, f, tuple(controllers), culprit)
