"""The Python API for launcher scripts: the objects ``hdd-launch``, ``hdd-bench run`` and
``hdd-bench campaign`` are built on.

::

    from hdd_bench.api import Bench

    with Bench(mode="processes", out="bags/mine") as bench:       # starts the node graph
        fb = bench.run("sine100", "fb")                           # a named controller set
        ff = bench.run("sine100", ["servo", "iir_ff"])            # or the controllers themselves
        print(fb.metrics["pes_amp_um"], ff.reduction_pct, ff.bag)

    run = read_run(ff.bag)                                        # the run's samples as arrays
    print(run.t_s[-1], run["pes"].std(), run["u_iir"][:5], run.status.ok)

- :class:`Bench` runs runs in one execution mode (``direct``, ``single``, ``processes``, or
  ``external``: on nodes started elsewhere in ``$ROS_DOMAIN_ID``), switching the controllers
  between runs the way ros2_control's manager does (configure, activate, deactivate, clean up),
  and returns each run's :class:`RunOutcome` (metrics, bag path, status);
- :class:`NodeSet` keeps a node set up for benches in other processes, one campaign at a time;
- :func:`run_campaign` runs a campaign file (on a :class:`Bench` of yours, or its own);
- :func:`read_run` reads a run's bag as named numpy arrays (:class:`RunData`: ``run["pes"]``,
  one time axis ``run.t_s`` [s], the configuration, the :class:`RunStatus`, the weights
  snapshots), chunk by chunk, every signal or those ``signals=`` names;
- :func:`replay` publishes a bag back onto the graph with its ``/clock``;
- :func:`controllers` and :func:`controller_sets` say what is installed and declared;
- :func:`linear_loop` gives any set's linear loop (L, S, T, poles, margins as python-control
  objects and arrays), from the controllers' declared linear models.

A run that fails does not raise: :meth:`Bench.run` returns its :class:`RunOutcome` with ``ok``
False, ``status`` the message (``failed: my_ff: raised ValueError: ... (t=0.002000 s)``) and
``run_status`` the same as data (:class:`RunStatus`: state, reason, node, t_s, cause, restarts,
DAC saturation), and :func:`run_campaign` records it in the bag and ``summary.json`` and goes on.
What raises, always with a message that names the thing and the fix:

- :class:`ConfigError`: the run (or campaign) is refused before anything runs: a bad name or
  value, a controller that fails in the stability check before the run (``... failed: my_ff:
  raised ValueError: ... (t=0.002000 s)``), a run id whose bag exists already (a bag is never
  overwritten: give another ``run_id``, remove the bag or use another ``out``), an output folder
  the bench cannot use or another bench holds;
- :class:`BagError`: a bag that cannot be read as a bench run (:func:`read_run`, :func:`replay`):
  a foreign or corrupt file, or a bag whose writer was killed (``hdd-bench recover`` rebuilds it);
- :class:`GraphError`, :class:`DomainError` (graph modes): the node graph could not be started
  or reached (a node that does not come up, no free ROS domain);
- :class:`ReplayRefused`, :class:`ReplayIncomplete` (:func:`replay`): a matched reader it cannot
  vouch for in lossless mode, named before anything is sent; a reader that missed messages, with
  the bound where there is one.

Ctrl-C finalizes the bag being written and raises KeyboardInterrupt.
"""
from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from hdd_bench.bags import BagError, RunData, RunStatus, read_run
from hdd_bench.campaigns import run_campaign
from hdd_bench.core import builtin_sets
from hdd_bench.run import Bench, NodeSet, RunOutcome
from hdd_bench.run.graph import DomainError, GraphError
from hdd_common.params import ConfigError
from hdd_common.registry import registered

if TYPE_CHECKING:
    # served by __getattr__ below when first asked for: their module loads rclpy
    from hdd_bench.run import ReplayIncomplete, ReplayRefused

__all__ = ["Bench", "NodeSet", "RunOutcome", "RunStatus", "RunData", "read_run", "linear_loop", "run_campaign", "replay",
           "controllers", "controller_sets", "ConfigError", "BagError", "GraphError", "DomainError", "ReplayRefused",
           "ReplayIncomplete"]


def __getattr__(name: str):
    # its module loads rclpy, which a direct-mode script does without
    if name in ("ReplayRefused", "ReplayIncomplete"):
        import hdd_bench.run
        return getattr(hdd_bench.run, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def controllers() -> dict:
    """Every registered controller's declaration, by name (``hdd-bench controllers``)."""
    return dict(registered())


def linear_loop(controllers="fb", profile: str = "sine100", *, drive: str | None = None,
                params: dict | None = None, campaign: Path | str | None = None, extra: dict | None = None):
    """The linear loop of a controller set, from its controllers' declared linear models
    (``hdd-bench loop --controllers``): a :class:`hdd_bench.analysis.LinearLoop`.

    ``controllers`` is a set's name, ``servo+my_ff`` or a list; ``profile`` the run's (design hooks
    may read it); ``params`` ``{node: {parameter: value}}`` on top of the drive; ``campaign`` a
    campaign file whose sets to know; ``extra`` declarations not registered (``{name: spec}``).
    The result has ``loop_gain(f)``, ``sensitivity(f)``, ``complementary(f)``, ``response(f,
    source)``, ``poles``, ``margins()``, ``control_systems()`` (``L``, ``S``, ``T``, the closed
    loop and the plant's paths as python-control state spaces) and ``export(path)`` (``.npz`` or
    ``.csv``).  A controller whose parameters a campaign completes just before its run (frozen FxLMS
    weights from a training run) needs them given in ``params``."""
    from hdd_bench.analysis import LinearLoop
    from hdd_bench.core import Catalogue, campaign_file, load_yaml
    from hdd_bench.run import build_run
    where = campaign_file(str(campaign)) if campaign else None
    catalogue = Catalogue.load(load_yaml(where) if where else None, str(where or ""), extra=extra)
    cfg = build_run(profile, controllers, drive=drive, layers=[("params=", params)] if params else [],
                    catalogue=catalogue, weights_loader=lambda ref: None)
    if cfg.pending:
        raise ConfigError(f"{', '.join(cfg.pending)}: the parameters are completed only just before a campaign's "
                          f"run ({'; '.join(cfg.pending.values())}); give them in params= to analyse the loop")
    return LinearLoop(cfg.params, cfg.specs)


def controller_sets() -> dict:
    """The shipped controller sets (``config/controller_sets.yaml``), by name."""
    return dict(builtin_sets())


def replay(bag: Path | str, rate: float = 1.0, loop: bool = False, wait_subscribers: int = 0, log=None,
           lossless: bool | None = None, window: int | None = None, decimate: int = 1, max_rate: float | None = None,
           reader_depth: int | str | None = None, allow_lossy_readers: bool = False):
    """Publish a run bag onto the graph with ``/clock`` from its stamps, as ``hdd-bench replay`` does
    with the same options; returns a ``hdd_bench.run.replay.ReplaySummary`` (``published``: the
    messages sent; the rate reached; which readers are known to have got every message).

    ``decimate`` sends every n-th message of each sample topic, ``max_rate`` [messages per wall
    second] caps each sample topic's rate by a decimation.  ``lossless`` (default: on when
    ``wait_subscribers`` is given) slows the pace to the slowest reliable reader, and raises
    ``hdd_bench.run.replay.ReplayRefused`` before sending anything when a reader cannot be vouched for
    (best-effort, or a queue shallower than what it is sent; Fast DDS does not report a reader's
    depth, ``reader_depth`` says it: a number or ``"all"``), unless ``allow_lossy_readers``.  A
    reader that fell behind raises ``hdd_bench.run.replay.ReplayIncomplete`` naming the topic, the
    reader and how many messages it may have missed."""
    from hdd_bench.run import replay_bag
    return replay_bag(Path(bag), rate=rate, loop=loop, wait_subscribers=wait_subscribers, log=log or (lambda _t: None),
                      lossless=lossless, window=window, decimate=decimate, max_rate=max_rate,
                      reader_depth=reader_depth, allow_lossy_readers=allow_lossy_readers)
