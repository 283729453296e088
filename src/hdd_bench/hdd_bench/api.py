"""The Python API for launcher scripts: the objects ``hdd-launch``, ``hdd-bench run`` and
``hdd-bench campaign`` are built on.

::

    from hdd_bench.api import Bench

    with Bench(mode="processes", out="bags/mine") as bench:       # starts the node graph
        fb = bench.run("sine100", "fb")                           # a named controller set
        ff = bench.run("sine100", ["servo", "iir_ff"])            # or the controllers themselves
        print(fb.metrics["pes_amp_um"], ff.reduction_pct, ff.bag)

- :class:`Bench` runs runs in one execution mode (``direct``, ``single``, ``processes``, or
  ``external``: on nodes started elsewhere in ``$ROS_DOMAIN_ID``), switching the controllers
  between runs the way ros2_control's manager does (configure, activate, deactivate, clean up),
  and returns each run's :class:`RunOutcome` (metrics, bag path, status);
- :class:`NodeSet` keeps a node set up for benches in other processes, one campaign at a time;
- :func:`run_campaign` runs a campaign file (on a :class:`Bench` of yours, or its own);
- :func:`replay` publishes a bag back onto the graph with its ``/clock``;
- :func:`controllers` and :func:`controller_sets` say what is installed and declared.

Every run is validated before it starts: a bad name or value raises :class:`ConfigError` with the
field and the fix.
"""
from __future__ import annotations

from pathlib import Path

from hdd_common.params import ConfigError
from hdd_common.registry import registered

from .campaign import run_campaign
from .controller_sets import builtin_sets
from .session import Bench, NodeSet, RunOutcome

__all__ = ["Bench", "NodeSet", "RunOutcome", "run_campaign", "replay", "controllers", "controller_sets",
           "ConfigError"]


def controllers() -> dict:
    """Every registered controller's declaration, by name (``hdd-bench controllers``)."""
    return dict(registered())


def controller_sets() -> dict:
    """The shipped controller sets (``config/controller_sets.yaml``), by name."""
    return dict(builtin_sets())


def replay(bag: Path | str, rate: float = 1.0, loop: bool = False, wait_subscribers: int = 0, log=None,
           lossless: bool | None = None, window: int = 5000) -> int:
    """Publish a run bag onto the graph with ``/clock`` from its stamps; returns the messages sent.

    ``lossless`` (default: on when ``wait_subscribers`` is given) slows the pace to the slowest
    reliable reader; a reader that fell behind raises ``hdd_bench.replay.ReplayIncomplete``
    naming the topic, the reader and how many messages it may have missed."""
    from .replay import replay as _replay
    return _replay(Path(bag), rate=rate, loop=loop, wait_subscribers=wait_subscribers, log=log or (lambda _t: None),
                   lossless=lossless, window=window)
