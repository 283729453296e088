"""Python's garbage collector while a population runs: its youngest generation collected less often.

CPython collects its youngest generation after every 700 new container objects, by default.  A
population task keeps the objects of up to 16 runs' builds alive over many thousands of such
allocations (:data:`hdd_bench.campaigns.population.store_tasks.BUILD_AHEAD`), so most of them
outlive two young collections and reach the oldest generation, which then fills and is collected
whole: 0.11-0.2 s each time in a worker that holds the numeric stack and Dask, twice or three
times in a two-worker benchmark population of 8 s; the main process's, with the scheduler in it,
held the first task back by 0.14 s.  Collected after every 50 000, the objects die of their
reference counts first and none reaches the oldest generation: a worker collects nothing whole
during a population, and its collections after its first task took 0.09-0.30 s, not 0.35-0.40
(docs/performance.md).  Reference cycles are still collected, 50 000 allocations later at most.
"""
from __future__ import annotations

import contextlib
import gc

# the collector's thresholds while a population runs: the youngest generation's raised, the
# older two as CPython has them
POPULATION_THRESHOLDS = (50_000, 10, 10)


def set_population_collector() -> tuple[int, int, int]:
    """Set the collector's thresholds to :data:`POPULATION_THRESHOLDS`, unless its youngest one is
    higher already (a caller's choice); returns the thresholds before.

    A population's task sets them in its worker and leaves them (a worker that runs a
    population's tasks is the population's): put back between tasks, they let the collections a
    task had put off fall between tasks, and a worker still collected its oldest generation whole
    once in 8 s (0.16-0.18 s)."""
    before = gc.get_threshold()
    if before[0] < POPULATION_THRESHOLDS[0]:
        gc.set_threshold(*POPULATION_THRESHOLDS)
    return before


@contextlib.contextmanager
def population_collector():
    """Within the block, the collector runs as :func:`set_population_collector` sets it; after it,
    as before (the process that starts a population is the user's)."""
    before = set_population_collector()
    try:
        yield
    finally:
        gc.set_threshold(*before)
