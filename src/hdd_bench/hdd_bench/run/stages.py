"""A run's build in stages, and several builds taken stage by stage.

A build (:func:`hdd_bench.run.build.build_stages`) is a generator: before each stage it yields the
stage's name (:data:`STAGES`) and at its end it returns the run's :class:`~hdd_bench.core.RunConfig`.
:func:`run_stages` takes one build to its end; :func:`run_together` takes several, each stage of
every build before the next stage of any.

Why several together: a population task builds the runs of many drives, and a stage's code and
data (the layers' merge, scipy's matrix exponentials, LAPACK's eigenvalues) stay in the CPU's
caches while it runs for one drive after another.  Taken one build after another, each stage
finds the caches full of the stage before, and the heavy stages take about a fifth longer
(docs/performance.md).  A build does the same steps on the same floats either way, so its
RunConfig is the same to the last bit however the builds are taken.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

from hdd_bench.run.design import impulse_counts

# what a build's stages are called: ``build`` (layers merged and validated, the fixed blocks'
# cores), ``stability`` (a stability check before the run), ``design`` (the controllers' design
# hooks, each core checked); a build starts with ``build``
STAGES = ("build", "stability", "design")
FIRST_STAGE = STAGES[0]


@dataclass
class StageTimes:
    """Where one build's time went.

    Attributes
    ----------
    stages : dict
        Wall time by stage name [s] (the stages reached, the last one cut short if it raised).
    wall_s, cpu_s : float
        The build's own wall and CPU time [s], its stages together.
    impulses : list of int
        The closed-loop impulse responses it asked for and, of them, those made before
        (:func:`hdd_bench.run.design.impulse_counts`).
    """

    stages: dict = field(default_factory=dict)
    wall_s: float = 0.0
    cpu_s: float = 0.0
    impulses: list = field(default_factory=lambda: [0, 0])


class StagedBuild:
    """One build taken a stage at a time: :meth:`step` runs its next stage and times it.

    After the last step ``done`` is true and ``value`` holds the build's result, or ``error`` the
    exception it raised (an ``Exception``; an interrupt goes on up)."""

    def __init__(self, build):
        self.build = build
        self.stage = FIRST_STAGE
        self.times = StageTimes()
        self.done = False
        self.value = None
        self.error: Exception | None = None

    def step(self) -> None:
        """Run the build's next stage."""
        stage, asked = self.stage, impulse_counts()
        t0, cpu0 = time.perf_counter(), time.process_time()
        try:
            self.stage = next(self.build)
        except StopIteration as stop:
            self.done, self.value = True, stop.value
        except Exception as exc:
            self.done, self.error = True, exc
        finally:
            wall = time.perf_counter() - t0
            answered = impulse_counts()
            t = self.times
            t.stages[stage] = t.stages.get(stage, 0.0) + wall
            t.wall_s += wall
            t.cpu_s += time.process_time() - cpu0
            t.impulses[0] += answered["asked"] - asked["asked"]
            t.impulses[1] += answered["reused"] - asked["reused"]


def run_stages(build):
    """Take ``build`` (a generator of :func:`hdd_bench.run.build.build_stages`'s kind) to its end:
    its result, or the exception it raised."""
    staged = StagedBuild(build)
    while not staged.done:
        staged.step()
    if staged.error is not None:
        raise staged.error
    return staged.value


def run_together(builds) -> list[StagedBuild]:
    """Take ``builds`` stage by stage: the next stage of each live build in its order, then the
    next round, until each has returned or raised.  A build that raises ends there (its
    :attr:`StagedBuild.error`); the others go on."""
    staged = [StagedBuild(b) for b in builds]
    live = staged
    while live:
        for b in live:
            b.step()
        live = [b for b in live if not b.done]
    return staged
