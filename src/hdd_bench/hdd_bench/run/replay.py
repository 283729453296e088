"""Replay a run bag onto the ROS graph: every recorded message as it was recorded (the CDR
bytes themselves), in log-time order, with ``/clock`` set from the stamps, so a node or tool
with ``use_sim_time`` sees the run again.

The pace is ``rate`` times real time in simulated seconds; the replay reports the rate it reached,
which for a 20 kHz run to a reader in another process is well below real time: every message is
published on its own, from Python (docs/performance.md has the figure).
``decimate`` (every n-th message of each sample topic, ``/clock`` following) and ``max_rate`` (a
per-topic maximum of messages per wall second, turned into a decimation) send fewer, which is what
a live plot needs.

Who gets every message
----------------------
Topics are reliable and volatile, and each publisher keeps the last ``window`` messages (by
default a whole pass of its topic, 5000 to 20 000 messages, so within a pass of up to a second
at 20 kHz the publisher never has to drop a message a reader has not acknowledged).  A
reliable reader acknowledges a message when it enters the reader's own queue, not when its
callback takes it, so the publishers' acknowledgements only say what has not reached a reader's
queue yet.  A reader's callback gets every message of a topic when:

- it is reliable and was matched before the first message (``wait_subscribers``; the replay also
  gives discovery a moment, and names the readers that matched later), and
- its queue never overwrites a message its callback has not taken: history KEEP_ALL, or KEEP_LAST
  with a depth of at least the messages the replay sends on that topic in all (its count in the
  bag over the decimation; with ``loop`` no depth is enough).  The publishers' window does not
  lower that depth: an acknowledged message can wait in a reader's queue for as long as its
  callback lags, while the next ones arrive.

Fast DDS does not share a reader's history in discovery (rclpy reports it as UNKNOWN), so the
replay takes such a reader's depth from ``reader_depth`` when the user gives it, and otherwise
cannot count the reader as deep enough.  Before publishing, the replay looks up every matched
reader's QoS and names each that it cannot vouch for, with what to set.  A ``/clock`` reader it
cannot vouch for is neither named nor refused: a sim-time clock needs the latest stamp (rclpy's and
rclcpp's own ``/clock`` readers keep one, best-effort).

- ``lossless`` (the default with ``wait_subscribers``): before a message would push one that is
  not yet acknowledged out of a publisher's history, the replay waits until every matched reliable
  reader has acknowledged everything sent on that topic, so the pace slows to the slowest reader.
  With a reader it cannot vouch for it refuses to start (:class:`ReplayRefused`), unless
  ``allow_lossy_readers``; then it is lossless only for the others.  A reader that acknowledges
  nothing for ``wait_timeout_s`` ends the replay with :class:`ReplayIncomplete` naming it.
- paced (``lossless=False``): the pace is kept; each message pushed out of a history before it
  was known to be acknowledged is counted, and the replay ends with :class:`ReplayIncomplete`
  naming the topic, its readers and that count.  The count is an upper bound of what a reader
  the replay vouches for missed (only the publisher can lose such a reader's messages); for the
  others the replay says it cannot tell, and gives no number.
"""
from __future__ import annotations

import math
import os
import tempfile
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from hdd_bench.bags import BagError, bag_topics, read_run_bag
from hdd_common.ros_node import close_context, localhost_env
from hdd_common.topics import clock_cdr, msgtype_class

MIN_AUTO_WINDOW = 5000         # the least a publisher keeps by default [messages]
MAX_AUTO_WINDOW = 20_000       # the most it keeps by default (a whole pass of 1 s at 20 kHz; memory)
ALL = math.inf                 # the depth of a KEEP_ALL history
VIEWER_DEPTH = 10              # ROS's default depth: most nodes, viewers and `ros2 topic echo` keep it
DISCOVERY_MIN_S = 1.0          # before the first message: discovery's time to find the readers there are
DISCOVERY_QUIET_S = 0.3        # ... and to stop finding more
DISCOVERY_MAX_S = 5.0          # ... at most (a reader that never matches is named, not waited for)
PACED_GRACE_S = 0.5            # paced: how long a topic at its window waits for acknowledgements
PACED_GRACE_SLOW_S = 3.5       # the same under a profile of the user's (Fast DDS's own beat: 3 s)
PACED_PROBE_S = 0.02           # paced, a topic behind: one short look every `window` messages
SHORT_OF_RATE = 0.95           # a reached rate below this fraction of the asked one is said to fall short
_UNKNOWN_NODE = "_NODE_NAME_UNKNOWN_"


class ReplayIncomplete(RuntimeError):
    """A matched reliable reader did not get every message; ``str()`` names the topics, readers
    and counts, ``published`` is what was sent, ``shortfalls`` the per-topic details and
    ``summary`` the :class:`ReplaySummary` (None when the replay stopped mid-pass)."""

    def __init__(self, message: str, published: int, shortfalls: list[dict], summary=None):
        super().__init__(message)
        self.published = published
        self.shortfalls = shortfalls
        self.summary = summary


class ReplayRefused(RuntimeError):
    """Lossless was asked for and a matched reader cannot be vouched for; nothing was sent.
    ``readers`` holds one dict per reader and problem (name, topics, qos, problem, fix)."""

    def __init__(self, message: str, readers: list[dict]):
        super().__init__(message)
        self.readers = readers


@dataclass(frozen=True)
class ReaderQoS:
    """A reader's QoS as discovery reports it, by rclpy's policy names (``RELIABLE``,
    ``BEST_EFFORT``; ``KEEP_LAST``, ``KEEP_ALL``, ``UNKNOWN``; ``VOLATILE``, ``TRANSIENT_LOCAL``)."""
    reliability: str
    history: str
    depth: int
    durability: str

    def text(self, declared_depth: float | None = None) -> str:
        if self.history == "KEEP_ALL":
            history = "KEEP_ALL"
        elif self.history == "KEEP_LAST":
            history = f"KEEP_LAST depth {self.depth}"
        elif declared_depth is not None:
            history = "KEEP_ALL" if declared_depth == ALL else f"depth {declared_depth:g}"
            history += " (as --reader-depth says; not reported)"
        else:
            history = "history not reported"
        return f"{self.reliability}, {history}, {self.durability}"


def reader_depth(qos: ReaderQoS, declared: float | None) -> float | None:
    """How many unread messages a reader's queue holds [messages] (``ALL``: KEEP_ALL), from its
    QoS, else from ``declared`` (the user's word); None: not known."""
    if qos.history == "KEEP_ALL":
        return ALL
    if qos.history == "KEEP_LAST":
        return qos.depth
    return declared


def reader_shortfall(qos: ReaderQoS, needed: int | None, declared: float | None = None) -> str | None:
    """Why a reader with ``qos`` may not hand its callback every one of the ``needed`` messages
    the replay sends on a topic, in words; None when it will (the replay pacing by
    acknowledgements).  ``needed`` None: no end (``loop``); ``declared``: the depth the user says
    readers keep whose history discovery does not report."""
    if qos.durability == "TRANSIENT_LOCAL":
        return ("requests durability TRANSIENT_LOCAL, which the replay's VOLATILE publishers do not offer, "
                "so it gets nothing")
    if qos.reliability == "BEST_EFFORT":
        return "best-effort: it acknowledges nothing, so what it drops is neither resent nor seen"
    if qos.reliability != "RELIABLE":
        return f"reliability {qos.reliability}: not known to acknowledge"
    depth = reader_depth(qos, declared)
    if needed is None:
        if depth == ALL:
            return None
        return ("with --loop the messages never end, and its queue "
                + ("is not reported" if depth is None else f"holds {depth:g}")
                + ": once its callback lags that far, the queue overwrites what it has not taken")
    if needed <= 1:
        return None       # any queue holds one message
    if depth is None:
        return (f"its history is not reported (Fast DDS does not share it); a KEEP_LAST queue shallower than "
                f"the {needed} messages sent here overwrites what its callback has not taken yet, "
                "acknowledged as it arrived")
    if depth >= needed:
        return None
    return (f"its queue holds {depth:g} of the {needed} messages sent here and overwrites what its callback "
            "has not taken yet, acknowledged as it arrived")


def reader_fix(qos: ReaderQoS, count: int, needed: int | None, declared: float | None = None,
               sample_topic: bool = True) -> str:
    """What to set so that a reader :func:`reader_shortfall` names gets every message: its QoS,
    the replay's ``--reader-depth``, or fewer messages (``--decimate``, ``--max-rate``).
    ``count``: the topic's messages in the bag."""
    if qos.durability == "TRANSIENT_LOCAL":
        return "give it durability VOLATILE"
    if needed is None:
        return ("give it reliability RELIABLE and history KEEP_ALL, and say so with --reader-depth all; "
                "or replay without --loop")
    keep = f"history KEEP_ALL (or KEEP_LAST depth >= {needed})"
    depth = reader_depth(qos, declared)
    if qos.reliability != "RELIABLE":
        fix = f"give it reliability RELIABLE and {keep}"
    elif depth is None:
        fix = f"if it keeps {keep}, say so with --reader-depth all (or {needed})"
        if sample_topic:
            fix += (f"; at ROS's default depth {VIEWER_DEPTH}, --decimate {math.ceil(count / VIEWER_DEPTH)} "
                    f"--reader-depth {VIEWER_DEPTH} sends it what that queue holds")
    else:
        fix = f"give it {keep}"
        if sample_topic and depth >= 1:
            every = math.ceil(count / depth)
            fix += f", or send fewer: --decimate {every} ({math.ceil(count / every)} messages)"
    if sample_topic:
        fix += "; for a live view, --max-rate HZ (a rate its callback keeps up with; not checked)"
    return fix


def decimation(count: int, span_ns: int, decimate: int = 1, max_rate: float | None = None,
               rate: float = 1.0) -> int:
    """Every how many messages of a sample topic the replay sends: ``decimate``, or more where
    ``max_rate`` [messages per wall second] asks it, for ``count`` messages over ``span_ns`` [ns]
    of simulated time replayed at ``rate`` times real time."""
    every = decimate
    if max_rate and count > 1 and span_ns > 0:
        per_wall_s = (count - 1) / (span_ns * 1e-9) * rate
        every = max(every, math.ceil(per_wall_s / max_rate - 1e-9))     # (a whole ratio is not rounded up)
    return every


@dataclass
class _Stream:
    """One publisher: its decimation and its acknowledgement bookkeeping (counts are messages
    sent on this topic)."""
    topic: str
    pub: object
    count: int = 0              # messages of the topic in the bag (one pass)
    every: int = 1              # the replay sends every `every`-th of them
    window: int = MIN_AUTO_WINDOW  # messages its publisher keeps
    sample: bool = False        # a sample topic (decimated, its readers judged)
    index: int = 0              # messages of the topic met in this pass
    sent: int = 0
    acked: int = 0              # every message before this one is known acknowledged
    dropped: int = 0            # pushed out of the history before known acknowledged
    warned: bool = False
    behind: bool = False        # the last look at the boundary found unacknowledged messages
    lagged: bool = False        # a full look (PACED_GRACE_S) failed once: later looks are short
    tail: int = 0               # unacknowledged when the replay ended
    readers: dict = field(default_factory=dict)   # endpoint gid -> 'namespace/node' (None: not yet known)
    qos: dict = field(default_factory=dict)       # endpoint gid -> ReaderQoS
    current: set = field(default_factory=set)     # endpoint gids discovery shows now
    at_start: set = field(default_factory=set)    # endpoint gids discovery showed when the first message went
    known: set = field(default_factory=set)       # ... and every one it had shown before (some since gone)
    vouched: set = field(default_factory=set)     # ... of those, the readers the replay vouches for

    @property
    def per_pass(self) -> int:
        return -(-self.count // self.every)


@dataclass
class ReplaySummary:
    """What a replay did: messages sent (one pass, ``/clock`` not counted), the simulated span of
    what it sent [s], the wall time it took [s] and how much of that it waited for readers [s],
    the rate asked, the decimation per sample topic, and who is known to have got everything."""
    path: Path
    published: int
    sim_s: float
    wall_s: float
    waited_s: float
    asked_rate: float
    decimated: dict[str, int]
    lossless: bool                    # lossless mode, and every matched reader vouched for
    complete: list[str]               # readers known to have got every message sent to them
    unsure: list[str]                 # readers, topics and why the replay cannot tell
    late: list[str]                   # readers matched after the first message
    behind: list[str] = field(default_factory=list)   # readers that may have missed some (counted)

    @property
    def reached_rate(self) -> float | None:
        """Simulated seconds per wall second reached (None: one instant only)."""
        return self.sim_s / self.wall_s if self.sim_s > 0 and self.wall_s > 0 else None

    def rate_text(self) -> str:
        """``of 0.4 s in 12.3 s: 0.033x real time (asked 1x; ...)``."""
        reached = self.reached_rate
        if reached is None:
            return f"in {self.wall_s:.3g} s (one instant of simulated time; asked {self.asked_rate:g}x)"
        text = f"of {self.sim_s:.3g} s in {self.wall_s:.3g} s: {reached:.2g}x real time (asked {self.asked_rate:g}x"
        if reached < SHORT_OF_RATE * self.asked_rate:
            why = []
            if self.waited_s >= 0.1 * self.wall_s:
                why.append(f"{self.waited_s:.3g} s of it waiting for readers to acknowledge")
            n = max(1, self.published)
            took, needs = 1e6 * (self.wall_s - self.waited_s) / n, 1e6 * self.sim_s / self.asked_rate / n
            if took > needs:
                why.append(f"publishing here takes {took:.0f} us a message, {self.asked_rate:g}x needs {needs:.0f} us; "
                           "--decimate or --max-rate send fewer")
            text += "; fell short" + (": " + ", and ".join(why) if why else "")
        return text + ")"

    def lines(self, verb: str = "replayed") -> list[str]:
        """The summary the command line prints."""
        out = [f"{verb} {self.published} messages from {self.path} {self.rate_text()}"]
        if any(n > 1 for n in self.decimated.values()):
            out.append("decimated: " + ", ".join(f"{t} every {n}" for t, n in sorted(self.decimated.items())))
        if self.lossless:
            out.append("lossless: every message reached the queue of every matched reader, which keeps all it "
                       f"is sent: {', '.join(self.complete)}")
        elif self.complete:
            out.append("every message sent reached the queue, which keeps all it is sent, of: "
                       + ", ".join(self.complete))
        if self.behind:
            out.append(f"may have missed messages (counted above): {', '.join(self.behind)}")
        if self.unsure:
            out.append("not known to be complete (the replay cannot tell how many messages these missed, "
                       "so it gives no number):")
            out += [f"  {u}" for u in self.unsure]
        if self.late:
            out.append("matched after the first message (missed what was sent before):")
            out += [f"  {u}" for u in self.late]
        if not (self.complete or self.behind or self.unsure or self.late):
            out.append("no reader was matched: nobody received these messages")
        return out

    def __str__(self) -> str:
        return "\n".join(self.lines())


# Fast DDS asks its readers for acknowledgements with a heartbeat every 3 s by default, so
# waiting for "all acknowledged" would take up to 3 s each time; the replay's writers beat every
# 10 ms instead (loopback traffic of a few bytes).  Only when the user has no Fast DDS profile of
# their own, and only where this process has not started Fast DDS yet (the CLI); otherwise
# acknowledgements come as slowly as the heartbeats in force: lossless waits longer, and paced
# mode counts more messages as possibly missed (still an upper bound), never less safe.
_WRITER_PROFILE = """<?xml version="1.0" encoding="UTF-8" ?>
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_writer profile_name="hdd_replay_writer" is_default_profile="true">
    <times><heartbeatPeriod><sec>0</sec><nanosec>10000000</nanosec></heartbeatPeriod></times>
  </data_writer>
</profiles>
"""
_PROFILE_VARS = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")


@contextmanager
def _prompt_heartbeats():
    """Yields whether the replay's 10 ms heartbeats can be in force (Fast DDS, no profile of the
    user's); in a process that started Fast DDS before, they are not, unseen."""
    if any(os.environ.get(v) for v in _PROFILE_VARS) or \
            os.environ.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp") not in ("", "rmw_fastrtps_cpp",
                                                                           "rmw_fastrtps_dynamic_cpp"):
        yield False
        return
    fd, name = tempfile.mkstemp(prefix="hdd_replay_", suffix=".xml")
    try:
        with os.fdopen(fd, "w") as f:
            f.write(_WRITER_PROFILE)
        os.environ[_PROFILE_VARS[0]] = name
        yield True
    finally:
        os.environ.pop(_PROFILE_VARS[0], None)
        os.unlink(name)


def _message_class(msgtype: str):
    """The message class of a bag's type string; a :class:`BagError` naming a type not installed."""
    try:
        return msgtype_class(msgtype)
    except (ImportError, AttributeError):
        raise BagError(f"message type {msgtype} is not installed here; cannot publish it") from None


@dataclass(frozen=True)
class _Options:
    rate: float
    loop: bool
    wait_subscribers: int
    wait_timeout_s: float
    lossless: bool
    window: int | None
    decimate: int
    max_rate: float | None
    reader_depth: float | None
    allow_lossy_readers: bool


def _check_options(rate, window, decimate, max_rate, reader_depth, wait_subscribers) -> float | None:
    """Refuse a bad option with the fix (ValueError); returns ``reader_depth`` as a number."""
    if not rate > 0:
        raise ValueError(f"--rate {rate}: give a positive factor of real time, e.g. 1 or 0.1")
    if window is not None and not window >= 1:
        raise ValueError(f"--window {window}: give a positive number of messages per topic")
    if not (isinstance(decimate, int) and decimate >= 1):
        raise ValueError(f"--decimate {decimate}: give a whole number >= 1 (1: every message)")
    if max_rate is not None and not max_rate > 0:
        raise ValueError(f"--max-rate {max_rate}: give a positive number of messages per second per topic")
    if wait_subscribers < 0:
        raise ValueError(f"--wait-subscribers {wait_subscribers}: give a number of subscribers >= 0")
    if reader_depth is None:
        return None
    if reader_depth in ("all", ALL):
        return ALL
    if isinstance(reader_depth, int) and reader_depth >= 1:
        return reader_depth
    raise ValueError(f"--reader-depth {reader_depth}: give the readers' depth (a whole number >= 1) or 'all' "
                     "(KEEP_ALL)")


class _Replay:
    """One replay on ``node`` of the bag open in ``reader``: publishers, readers, passes."""

    def __init__(self, node, reader, sample_names: set[str], opts: _Options, grace_s: float, log):
        from rclpy.duration import Duration
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        from rosgraph_msgs.msg import Clock
        self.node, self.reader, self.o, self.log = node, reader, opts, log
        self.Duration = Duration
        span = reader.duration
        self.streams = {}
        for c in reader.connections:
            sample = c.topic in sample_names
            every = decimation(c.msgcount, span, opts.decimate, opts.max_rate, opts.rate) if sample else 1
            self.streams[c.id] = _Stream(c.topic, None, count=c.msgcount, every=every, sample=sample)
        self.samples = [s for s in self.streams.values() if s.sample]
        self.clock = _Stream("/clock", None, count=self._clock_count())
        self.everything = list(self.streams.values()) + [self.clock]
        types = {c.id: _message_class(c.msgtype) for c in reader.connections}
        for key, s in [*self.streams.items(), (None, self.clock)]:
            s.window = opts.window or min(max(s.per_pass, MIN_AUTO_WINDOW), MAX_AUTO_WINDOW)
            qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=s.window, reliability=ReliabilityPolicy.RELIABLE)
            s.pub = node.create_publisher(types[key] if key is not None else Clock, s.topic, qos)
        self.grace = Duration(seconds=grace_s)
        self.probe = Duration(seconds=PACED_PROBE_S)
        self.now = Duration(seconds=0)
        self.stalled = 0.0
        self.unsure: list[dict] = []

    # --- readers -------------------------------------------------------------------------------

    def note_readers(self, s: _Stream) -> None:
        """Remember the matched readers of ``s.topic`` by endpoint, each by the best name rclpy has
        for it (``namespace/node``; a node's name arrives a moment after its endpoint) and QoS."""
        s.current = set()
        for info in self.node.get_subscriptions_info_by_topic(s.topic):
            gid = tuple(info.endpoint_gid)
            s.current.add(gid)
            if info.node_name and info.node_name != _UNKNOWN_NODE:
                s.readers[gid] = f"{info.node_namespace.rstrip('/')}/{info.node_name}"
            else:
                s.readers.setdefault(gid, None)
            q = info.qos_profile
            s.qos[gid] = ReaderQoS(q.reliability.name, q.history.name, q.depth, q.durability.name)

    def describe(self, s: _Stream, gids=None) -> str:
        """The readers ``gids`` of ``s`` (default: every reliable one) by name."""
        self.note_readers(s)
        if gids is None:
            gids = [g for g, q in s.qos.items() if q.reliability == "RELIABLE"]
        names = sorted({s.readers[g] for g in gids if s.readers.get(g)})
        nameless = sum(1 for g in gids if not s.readers.get(g))
        if nameless:
            names.append(f"{nameless} reader(s) whose node rclpy did not name")
        return ", ".join(names) or "a reader that has since gone"

    def _graph(self) -> tuple:
        state = []
        for s in self.everything:
            self.note_readers(s)
            state.append((s.pub.get_subscription_count(), tuple(sorted((g, s.readers[g]) for g in s.readers))))
        return tuple(state)

    @staticmethod
    def _all_matched(s: _Stream) -> bool:
        """Every reader discovery shows on ``s.topic`` is matched (a TRANSIENT_LOCAL reader never
        matches the replay's VOLATILE publishers)."""
        return s.pub.get_subscription_count() >= sum(1 for g in s.current if s.qos[g].durability != "TRANSIENT_LOCAL")

    def _settled(self) -> bool:
        """Every reader discovery shows is matched and named."""
        return all(self._all_matched(s) and all(s.readers[g] for g in s.current) for s in self.everything)

    def wait_for_readers(self, started: float) -> None:
        """Hold the start until ``wait_subscribers`` readers have matched every sample topic, and
        until discovery has shown the readers there are (at most ``DISCOVERY_MAX_S``)."""
        n = self.o.wait_subscribers
        if n:
            deadline = time.monotonic() + self.o.wait_timeout_s
            while short := [s.topic for s in self.samples if s.pub.get_subscription_count() < n]:
                if time.monotonic() > deadline:
                    raise BagError(f"replay: no {n} subscriber(s) on {', '.join(short)} "
                                   f"after {self.o.wait_timeout_s:.0f} s")
                time.sleep(0.02)
        seen, quiet_since = None, time.monotonic()
        while True:
            state, t = self._graph(), time.monotonic()
            if state != seen:
                seen, quiet_since = state, t
            if t - started >= DISCOVERY_MAX_S or (t - started >= DISCOVERY_MIN_S
                                                  and t - quiet_since >= DISCOVERY_QUIET_S and self._settled()):
                return
            time.sleep(0.02)

    def check_readers(self) -> None:
        """Look up every reader's QoS, name those the replay cannot vouch for with what to set, and
        refuse a lossless replay with any (unless ``allow_lossy_readers``)."""
        groups: dict[tuple, dict] = {}
        found: dict[str, set] = {}
        for s in self.everything:
            self.note_readers(s)
            s.at_start, s.known = set(s.current), set(s.readers)
            needed = None if self.o.loop else s.per_pass
            matched = self._all_matched(s)
            for gid in s.current:
                qos = s.qos[gid]
                name = s.readers.get(gid) or "a reader whose node rclpy did not name"
                found.setdefault(f"{name}, {qos.text(self.o.reader_depth)},", set()).add(s.topic)
                problem = reader_shortfall(qos, needed, self.o.reader_depth)
                if problem is None and matched:
                    s.vouched.add(gid)
                    continue
                if s is self.clock:
                    continue        # a sim-time clock needs the latest stamp: not a reason to refuse
                if problem is None:
                    # (which of the topic's readers is the unmatched one, rclpy does not say)
                    problem = (f"discovery had not matched every reader of the topic after {DISCOVERY_MAX_S:g} s: "
                               "it may miss what is sent before it matches")
                    fix = "replay again, or hold the start with --wait-subscribers N (N: all its readers)"
                else:
                    fix = reader_fix(qos, s.count, needed, self.o.reader_depth, s.sample)
                g = groups.setdefault((name, qos, problem, fix), {"reader": name, "qos": qos.text(self.o.reader_depth),
                                                                  "problem": problem, "fix": fix, "topics": []})
                g["topics"].append(s.topic)
        if found:
            self.log(f"replay: {len(found)} reader(s) matched (QoS as discovery reports it):\n"
                     + "\n".join(f"  {r} on {_topic_list(t)}" for r, t in sorted(found.items())))
        else:
            self.log("replay: no reader matched yet (one that starts later misses what was sent before it matched)")
        self.unsure = list(groups.values())
        if not self.unsure:
            return
        text = "\n".join(f"  {g['reader']} on {_topic_list(g['topics'])}, {g['qos']}:\n"
                         f"    {g['problem']}\n    fix: {g['fix']}" for g in self.unsure)
        if self.o.lossless and not self.o.allow_lossy_readers:
            raise ReplayRefused(
                f"replay refused: lossless{' (the default with --wait-subscribers)' if self.o.wait_subscribers else ''}"
                f" cannot be kept for {len(self.unsure)} reader(s); nothing was sent:\n{text}\n"
                "  to replay anyway, lossless for the other readers only: --allow-lossy-readers", self.unsure)
        self.log(f"replay: cannot vouch that these readers get every message:\n{text}")

    def _clock_count(self) -> int:
        """How many /clock messages a pass sends, at most: one per sample instant (the sample
        topics share their instants when decimated alike) and one per other message."""
        per_pass = [s.per_pass for s in self.samples]
        aligned = len({(s.count, s.every) for s in self.samples}) <= 1
        instants = max(per_pass, default=0) if aligned else sum(per_pass)
        return instants + sum(s.count for s in self.streams.values() if not s.sample)

    # --- publishing ----------------------------------------------------------------------------

    def mode_text(self) -> str:
        windows = sorted({s.window for s in self.samples} or {self.clock.window})
        w = f"{windows[0]}" if len(windows) == 1 else f"{windows[0]}-{windows[-1]}"
        if not self.o.lossless:
            return (f"paced (a reader more than {w} messages behind in acknowledging loses some; "
                    "the replay then says so)")
        if self.unsure:
            return (f"lossless only for the readers it vouches for (--allow-lossy-readers; waits for the slowest "
                    f"reliable reader every {w} messages per topic)")
        return f"lossless (waits for the slowest reliable reader every {w} messages per topic)"

    def send(self, s: _Stream, msg) -> None:
        if s.sent - s.acked >= s.window:
            # the next message pushes s.acked out of the history: is it acknowledged?
            t = time.monotonic()
            if self.o.lossless:
                self._wait_lossless(s)
            else:
                self._look_paced(s)
            self.stalled += time.monotonic() - t
        elif s.sent % max(1, s.window // 8) == 0 and s.sent > s.acked and s.pub.wait_for_all_acked(self.now):
            s.acked = s.sent
        s.pub.publish(msg)
        s.sent += 1

    def _wait_lossless(self, s: _Stream) -> None:
        if not s.pub.wait_for_all_acked(self.Duration(seconds=self.o.wait_timeout_s)):
            lagging = [{"topic": s.topic, "readers": self.describe(s), "unacknowledged_max": s.sent - s.acked,
                        "sent": s.sent}]
            raise ReplayIncomplete(
                f"replay stopped: {self.describe(s)} on {s.topic} had not acknowledged all of the last "
                f"{s.sent - s.acked} messages within {self.o.wait_timeout_s:g} s "
                f"({s.sent} sent on that topic); those readers miss the rest of the bag",
                sum(x.sent for x in self.streams.values()), lagging)
        s.acked = s.sent

    def _look_paced(self, s: _Stream) -> None:
        # "all acknowledged" is seen only while nothing new is sent, so a look pauses: at a full
        # window, long enough for a reader that keeps up to show it (50 heartbeats), but that at
        # most once per topic, so a slow reader does not set the pace; after that, and while
        # behind, a short look every window messages sees a reader that caught up again
        if not s.behind:
            wait = self.probe if s.lagged else self.grace
        else:
            wait = self.probe if (s.sent - s.acked) % s.window == 0 else self.now
        if s.pub.wait_for_all_acked(wait):
            s.acked, s.behind = s.sent, False
            return
        s.behind = s.lagged = True
        s.dropped += 1
        if not s.warned:
            self.log(f"replay: a reader of {s.topic} ({self.describe(s)}) is more than {s.window} messages "
                     "behind in acknowledging; it may be losing messages (try --lossless or a lower --rate)")
            s.warned = True

    def one_pass(self) -> tuple[int, float, float, float]:
        """Send the bag once; returns (messages sent, simulated span sent [s], wall time [s],
        of it waiting for readers [s])."""
        t0_wall = t0_sim = last = None
        self.stalled = 0.0
        count = 0
        for s in self.streams.values():
            s.index = 0
        for conn, stamp, data in self.reader.messages():
            s = self.streams[conn.id]
            s.index += 1
            if (s.index - 1) % s.every:
                continue
            if t0_sim is None:
                t0_sim, t0_wall = stamp, time.monotonic()
            # time spent waiting for readers moves the schedule on, it is not made up in a burst
            ahead = t0_wall + self.stalled + (stamp - t0_sim) * 1e-9 / self.o.rate - time.monotonic()
            if ahead > 0.002:
                time.sleep(ahead)
            if stamp != last:
                self.send(self.clock, clock_cdr(stamp))      # the CDR, as the recorded topics go
                last = stamp
            self.send(s, bytes(data))
            count += 1
        if t0_sim is None:
            return 0, 0.0, 0.0, 0.0
        return count, (last - t0_sim) * 1e-9, time.monotonic() - t0_wall, self.stalled

    def publish(self, path: Path) -> tuple[int, float, float, float]:
        topics = ", ".join(sorted({s.topic for s in self.streams.values()}))
        self.log(f"replaying {path} ({topics}) at {self.o.rate:g}x, {self.mode_text()}")
        if any(s.every > 1 for s in self.samples):
            self.log("replay: decimated to " + ", ".join(f"{s.topic} every {s.every} ({s.per_pass} of {s.count})"
                                                        for s in self.samples))
        first = None
        n = 0
        while True:
            this = self.one_pass()
            first = first or this
            n += 1
            if not self.o.loop:
                return first
            rate = f": {this[1] / this[2]:.2g}x real time" if this[1] > 0 and this[2] > 0 else ""
            self.log(f"replay: pass {n}: {this[0]} messages of {this[1]:.3g} s in {this[2]:.3g} s{rate}")

    # --- the end -------------------------------------------------------------------------------

    def finish(self, path: Path, counts: tuple[int, float, float, float]) -> ReplaySummary:
        """Wait for the last acknowledgements, then say who is known to have got everything; raise
        :class:`ReplayIncomplete` where a reader the replay vouches for may have missed some."""
        for s in self.everything:
            # reliable delivery ends with the publisher: wait until every reader has acknowledged
            self.note_readers(s)
            if not s.pub.wait_for_all_acked(self.Duration(seconds=self.o.wait_timeout_s)):
                s.tail = s.sent - s.acked
            else:
                s.acked, s.tail = s.sent, 0
        summary = self._summary(path, counts)
        short = [s for s in self.everything if (s.dropped or s.tail) and s.vouched]
        if short:
            shortfalls = [{"topic": s.topic, "readers": self.describe(s, s.vouched), "sent": s.sent,
                           "dropped_max": s.dropped, "unacknowledged_at_end_max": min(s.tail, s.window)}
                          for s in short]
            raise ReplayIncomplete(_shortfall_text(shortfalls, self.o.wait_timeout_s, summary), counts[0],
                                   shortfalls, summary)
        return summary

    def _summary(self, path: Path, counts) -> ReplaySummary:
        complete, short, late = {}, {}, {}
        for s in self.everything:
            for g in s.vouched:
                name = s.readers.get(g) or "a reader rclpy did not name"
                complete.setdefault(name, []).append(s.topic)
                if s.dropped or s.tail:
                    short.setdefault(name, []).append(s.topic)     # named with its count by ReplayIncomplete
            for g in set(s.readers) - s.known:
                late.setdefault(s.readers.get(g) or "a reader rclpy did not name", []).append(s.topic)
        complete = [f"{r} ({_topic_count(t)})" for r, t in sorted(complete.items()) if r not in short]
        unsure = [f"{g['reader']} on {_topic_count(g['topics'])}, {g['qos']}: {g['problem']}" for g in self.unsure]
        lossless = self.o.lossless and bool(complete) and not (short or unsure or late)
        return ReplaySummary(path, counts[0], counts[1], counts[2], counts[3], self.o.rate,
                             {s.topic: s.every for s in self.samples}, lossless, complete, unsure,
                             [f"{r} ({_topic_count(t)})" for r, t in sorted(late.items())],
                             [f"{r} ({_topic_count(t)})" for r, t in sorted(short.items())])


def _topic_list(topics) -> str:
    topics = sorted(topics)
    return ", ".join(topics) if len(topics) <= 3 else f"{len(topics)} topics ({', '.join(topics)})"


def _topic_count(topics) -> str:
    topics = sorted(set(topics))
    return topics[0] if len(topics) == 1 else f"{len(topics)} topics"


def _shortfall_text(shortfalls: list[dict], wait_timeout_s: float, summary: ReplaySummary) -> str:
    lines = []
    for f in shortfalls:
        parts = []
        if f["dropped_max"]:
            parts.append(f"may have missed up to {f['dropped_max']} of {f['sent']} messages (dropped before "
                         "all were acknowledged)")
        if f["unacknowledged_at_end_max"]:
            parts.append(f"up to {f['unacknowledged_at_end_max']} still unacknowledged "
                         f"{wait_timeout_s:g} s after the end")
        lines.append(f"  {f['topic']}: reader(s) {f['readers']}: {'; '.join(parts)}")
    text = (f"replay incomplete: {len(shortfalls)} topic(s) had a reader that fell behind\n" + "\n".join(lines)
            + "\n  (replay with --lossless, or a lower --rate, to deliver everything)")
    rest = summary.lines(verb="sent")[1:]
    return text + ("\n" + "\n".join(rest) if rest else "")


def replay_bag(path: Path | str, rate: float = 1.0, loop: bool = False, wait_subscribers: int = 0,
           wait_timeout_s: float = 30.0, log=print, lossless: bool | None = None,
           window: int | None = None, decimate: int = 1, max_rate: float | None = None,
           reader_depth: int | str | None = None, allow_lossy_readers: bool = False) -> ReplaySummary:
    """Publish the bag at ``path``; returns the :class:`ReplaySummary` of the (first) pass.

    Parameters
    ----------
    rate : simulated seconds per wall second asked for.
    loop : start again at the end until interrupted.
    wait_subscribers : hold the start until this many readers have matched every sample topic.
    wait_timeout_s : [s] how long to wait for them, and for acknowledgements.
    lossless : pace by the slowest reader's acknowledgements (default: ``bool(wait_subscribers)``).
    window : messages each publisher keeps for readers that lag (None: a whole pass of its topic,
        ``MIN_AUTO_WINDOW`` to ``MAX_AUTO_WINDOW``).
    decimate : send every n-th message of each sample topic (``/clock`` following).
    max_rate : [messages per wall second] the most each sample topic may send, at ``rate``; turned
        into a decimation (the larger of the two wins).
    reader_depth : the queue depth of readers whose history discovery does not report (Fast DDS
        reports none): a number, or ``"all"`` for KEEP_ALL.  The replay takes the user's word.
    allow_lossy_readers : with ``lossless``, replay even with readers it cannot vouch for.

    Raises
    ------
    ReplayRefused
        ``lossless`` with a reader it cannot vouch for; nothing was sent.
    ReplayIncomplete
        a reader it vouches for fell behind (paced) or stopped acknowledging (lossless).
    ValueError
        a bad option, with the fix.
    """
    declared = _check_options(rate, window, decimate, max_rate, reader_depth, wait_subscribers)
    opts = _Options(rate, loop, wait_subscribers, wait_timeout_s, bool(wait_subscribers) if lossless is None
                    else lossless, window, decimate, max_rate, declared, allow_lossy_readers)
    path = Path(path)
    bag = read_run_bag(path, topics=set())          # refuses a foreign or broken bag with its reason
    sample_names = set(bag_topics(bag.config))
    localhost_env()
    import rclpy
    from rosbags.rosbag2 import Reader

    from hdd_bench.run.graph.domain import install_stop_signals
    install_stop_signals()
    context = rclpy.Context()
    with _prompt_heartbeats() as prompt:
        rclpy.init(context=context, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    started = time.monotonic()
    node = rclpy.create_node("hdd_replay", context=context)
    try:
        with Reader(path) as reader:
            r = _Replay(node, reader, sample_names, opts, PACED_GRACE_S if prompt else PACED_GRACE_SLOW_S, log)
            r.wait_for_readers(started)
            r.check_readers()
            counts = r.publish(path)
            return r.finish(path, counts)
    finally:
        close_context(context, [node])
