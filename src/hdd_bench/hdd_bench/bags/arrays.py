"""A run's samples as named numpy arrays: :func:`read_run` gives a :class:`RunData`.

::

    from hdd_bench.api import read_run

    run = read_run("bags/sine100_servo+iir_ff")            # a run bag's directory
    pes, t = run["pes"], run.t_s                          # [m], [s]: one time axis for every signal
    run.status.ok, run.config["params"]["servo"], run.ts
    run = read_run(bag, signals=["pes", "u_iir"])         # decodes the topics of these alone

The signals are the wiring's names (:mod:`hdd_common.topics`): the fixed table's (``pes_adc``,
``pes``, ``track``, ``base_accel``, ``accel_a``, ``accel_b``, ``base_accel_meas``, ``dac_v``,
``force``, ``u_cmd``, the excitation ``table_accel`` or ``injection_v``, and any the table
gains) and each controller's command (``u_servo``, ``u_iir``, ...), named as its declaration,
recorded in the bag, names it.  The bag is read chunk by chunk
(:func:`hdd_bench.bags.reader.read_run_bag`): what is held is the arrays, not a Python object per
message: a minute at 20 kHz is 9.6 MB of float64 a signal, as the analysis reads it.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hdd_bench.bags.format import BagError, bag_topics, unfinished_mcap
from hdd_bench.bags.reader import RunBag, read_run_bag
from hdd_bench.bags.status import RunStatus
from hdd_common.topics import CONFIG_TOPIC, Topic


class NoSignal(BagError, KeyError):
    """A signal the run's data does not hold: a :class:`BagError` that is also the ``KeyError``
    a mapping raises."""

    __str__ = BagError.__str__       # the message, not KeyError's quoted repr of it


@dataclass(frozen=True, eq=False)
class RunData:
    """One run's samples as arrays, with its configuration and how it ended.

    Attributes
    ----------
    path : Path
        The bag directory.
    signals : dict of str to ndarray
        Each signal read, by its wiring name, float64 in SI units (:attr:`units`), one value per
        sample: ``signals[name][k]`` was taken at ``t_s[k]``.
    t_s : ndarray
        Simulated time of each sample [s], shared by every signal: ``k * ts`` from the messages'
        header stamps (every sample topic of a run has the same stamps; a bag whose topics do
        not is refused).
    stamps_ns : ndarray
        The same stamps as int64 [ns], exact.
    config : dict
        The run's configuration as the bag records it: ``run_id``, ``profile``,
        ``controller_set``, ``controllers``, ``params`` (every node's parameters, ``bench``
        among them), ``controller_declarations``, ``topics``, ``config_hash``, ``version``.
    status : RunStatus
        How the run ended, as data (``status.ok``, ``status.reason``, ``status.t_s``, ...).
    status_record : dict
        The bag's status record as written (``status`` string, ``samples``, ``sim_time_s``,
        ``wall_s``, ``warnings``, ...).
    weights : dict of str to (ndarray, ndarray)
        By controller name, the snapshots of each controller that records them on
        ``/<name>/weights`` (``fxlms_ff``): ``(k, w)``, the sample index of each snapshot (int64)
        and the weights, ``w[i]`` taken at sample ``k[i]`` (snapshot x weight, in the
        controller's units: V/(rad/s^2) for the FxLMS taps).  Empty when none does.
    units : dict of str to str
        The SI unit of each signal read (``m``, ``V``, ``rad/s^2``, ...).
    """

    path: Path
    signals: dict[str, np.ndarray]
    t_s: np.ndarray
    stamps_ns: np.ndarray
    config: dict
    status: RunStatus
    status_record: dict = field(default_factory=dict)
    weights: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    units: dict[str, str] = field(default_factory=dict)

    def __getitem__(self, name: str) -> np.ndarray:
        """The samples of signal ``name``; raises :class:`NoSignal` (a ``KeyError``) naming those read."""
        try:
            return self.signals[name]
        except KeyError:
            raise NoSignal(f"{self.path}: no signal {name!r} read; read: {', '.join(self.signals) or 'none'}") from None

    def __contains__(self, name: object) -> bool:
        return name in self.signals

    @property
    def run_id(self) -> str:
        return self.config["run_id"]

    @property
    def profile(self) -> str:
        return self.config.get("profile", "")

    @property
    def controllers(self) -> tuple[str, ...]:
        return tuple(self.config.get("controllers", ()))

    @property
    def ts(self) -> float:
        """The base sample period [s] (``bench.sample_time_s``)."""
        return float(self.config["params"]["bench"]["sample_time_s"])

    @property
    def samples(self) -> int:
        return int(self.t_s.size)


def recorded_signals(config: dict) -> dict[str, Topic]:
    """The signals a run's bag holds, by name, each with its topic, in the table's order and then
    the controllers' (``config``: the bag's configuration)."""
    topics = bag_topics(config)
    recorded = config.get("topics")
    names = [t for t in recorded if t in topics] if isinstance(recorded, list) else list(topics)
    return {sig: topics[t] for t in names for sig in topics[t].signals}


def read_run(bag: Path | str, signals=None) -> RunData:
    """Read a bench run's bag as named arrays.

    Parameters
    ----------
    bag : path
        The run's bag directory (``OUT/<run id>``), or the ``.mcap`` file in it.
    signals : iterable of str, optional
        The signals to decode (default: every one the bag holds); only the chunks of their
        topics are read and decoded (``signals=["pes"]``: those of ``/drive/pes``).  The
        configuration, the status and the weights snapshots are read whatever it says.

    Returns
    -------
    RunData

    Raises
    ------
    BagError
        The path is not a bench run's bag (a foreign MCAP or rosbag2 bag, a file cut short or
        corrupt), with the reason; a bag whose writer was killed before it was closed (no
        ``metadata.yaml``), with the hint to run ``hdd-bench recover`` on it; a name in
        ``signals`` that the bag does not hold (:class:`NoSignal`), naming those it does.
    """
    path = _bag_directory(Path(bag))
    wanted = None
    if signals is not None:
        if isinstance(signals, str):
            signals = [signals]
        asked = list(dict.fromkeys(signals))
        head = read_run_bag(path, topics=set())          # the configuration first: which topics hold them
        known = recorded_signals(head.config)
        unknown = [s for s in asked if s not in known]
        if unknown:
            raise NoSignal(f"{path}: no signal {', '.join(map(repr, unknown))} in this bag; it holds "
                           f"{', '.join(known)}")
        # any controller's snapshots (a topic the bag does not hold is not looked for)
        weights = {f"/{n}/weights" for n in head.config.get("controllers", ())}
        wanted = asked
        rb = read_run_bag(path, topics={known[s].name for s in asked} | weights)
    else:
        rb = read_run_bag(path)
    return _run_data(rb, wanted)


def _bag_directory(path: Path) -> Path:
    """The bag directory a path names; refuses a foreign MCAP file or directory, and the MCAP of
    a bag whose writer was killed, before rosbags is asked (which would say less)."""
    if path.is_file() and path.suffix == ".mcap":
        if (path.parent / "metadata.yaml").exists():
            return path.parent
        if not _holds_config(path):
            raise BagError(f"{path}: not a run bag the bench wrote (no complete {CONFIG_TOPIC} message in it)")
        raise BagError(f"{path}: the MCAP of a bag whose writer stopped before closing it (no metadata.yaml beside "
                       f"it); `hdd-bench recover {path.parent}` rebuilds the bag from its complete chunks")
    mcap = unfinished_mcap(path)
    if mcap is not None and not _holds_config(mcap):
        raise BagError(f"{path}: not a run bag the bench wrote (no metadata.yaml, and its MCAP {mcap.name} holds no "
                       f"complete {CONFIG_TOPIC} message)")
    return path      # read_run_bag names what else is wrong (and the recover hint for a killed writer's)


def _holds_config(mcap: Path) -> bool:
    """Whether an MCAP file's complete chunks hold a bench configuration message."""
    from hdd_bench.bags.mcap_bulk import McapFormatError, stream_mcap
    try:
        return any(len(part.log_times) for part in stream_mcap(mcap, {CONFIG_TOPIC}))
    except (McapFormatError, OSError):
        return False


def _run_data(rb: RunBag, wanted: list[str] | None) -> RunData:
    known = recorded_signals(rb.config)
    names = [s for s in (wanted if wanted is not None else known) if s in rb.signals]
    ts_ns = int(round(float(rb.ts) * 1e9))
    stamps = _shared_stamps(rb, {known[s].name for s in names})
    if stamps is None:           # no sample topic read: the sample index of the status record's count
        stamps = np.arange(int(rb.status.get("samples", 0) or 0), dtype=np.int64) * ts_ns
    weights = {}
    for topic, (st, w) in rb.snapshots.items():
        k = np.rint(st / ts_ns).astype(np.int64)      # a snapshot taken at sample k is stamped k Ts
        weights[topic.strip("/").split("/")[0]] = (k, w)
    return RunData(rb.path, {s: rb.signals[s] for s in names}, stamps / 1e9, stamps, rb.config, rb.run_status,
                   dict(rb.status), weights, {s: known[s].signals[s][1] for s in names})


def _shared_stamps(rb: RunBag, topics: set[str]) -> np.ndarray | None:
    """The stamps every one of ``topics`` holds (None if none was read); a bag whose sample topics
    were stamped differently is refused, for its signals would not share one time axis."""
    first = None
    for name in (t for t in rb.stamps_ns if t in topics):
        st = rb.stamps_ns[name]
        if first is None:
            first = (name, st)
        elif st is not first[1] and not np.array_equal(st, first[1]):
            raise BagError(f"{rb.path}: topics {first[0]} ({first[1].size} samples) and {name} ({st.size}) hold "
                           "samples at different stamps; not one run's samples, as the bench writes them")
    return None if first is None else first[1]
