"""How a run ended, as data: :class:`RunStatus`, the causes it names, and the reading of the
human ``status`` string every status record holds (:func:`parse_status`, the one place that
reads it), for records written before they held ``run_status``.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field

from hdd_bench.core import BASE_NODES

# what ended a run that is not ok: RunStatus.cause
CAUSES = {
    "controller": "a controller raised, or its command was not a finite number (node: the controller)",
    "diverged": "the PES ran away (bench.pes_limit_m), or a controller's own state did (node: that controller)",
    "dac_saturation": "the DAC clipped and bench.dac_saturation is fail",
    "node_stopped": "a node's process ended (node: that node)",
    "stalled": "no new sample for bench.stall_timeout_s (node: the node(s) the lockstep waits on)",
    "graph": "the node graph could not do what the run needs (a service unanswered, a parameter or a QoS "
             "refused, a sample out of order)",
    "disk_full": "the disk filled",
    "interrupted": "Ctrl-C or SIGTERM",
    "unfinished": "the bench stopped while writing the bag (recovered, or not finalized)",
    "worker_died": "the Dask worker running it died (a population)",
    "unreadable": "the bag could not be read (summary.json only)",
    "other": "anything else; the reason says what",
}
_TIME = r"t=(?P<t>[-+0-9.eE]+) s"
_CAUSE_PREFIXES = (("diverged", "diverged"), ("disk full", "disk_full"), ("interrupted", "interrupted"),
                   ("DAC saturated", "dac_saturation"), ("the bench stopped while writing", "unfinished"),
                   ("bag not finalized", "unfinished"), ("unreadable bag", "unreadable"),
                   ("topics not connected", "graph"))


@dataclass(frozen=True)
class RunStatus:
    """How a run ended, as data: the run's ``status`` string in fields.

    Attributes
    ----------
    state : {'ok', 'failed', 'not_run'}
        ``not_run``: the run could not start (its training run failed, the campaign stopped).
    reason : str
        What failed, in the status string's words ('' when ok): for a controller's fault its
        reason alone (``raised ValueError: ...``), without the name and the time.
    node : str or None
        The controller or node that failed, when known (several stalled ones: ``"servo, iir_ff"``).
    t_s : float or None
        Simulated time of the sample that failed the run [s], when known.
    cause : str or None
        One of :data:`CAUSES` (None when ok or not run).
    restarts : dict
        ``{node: why}`` of the nodes started afresh before the run (the record's ``node_restarts``).
    dac_saturated_samples : int
        Samples whose command lay beyond the DAC's range.
    """

    state: str
    reason: str = ""
    node: str | None = None
    t_s: float | None = None
    cause: str | None = None
    restarts: dict = field(default_factory=dict, hash=False)
    dac_saturated_samples: int = 0

    @property
    def ok(self) -> bool:
        return self.state == "ok"

    def to_json(self) -> dict:
        return {"state": self.state, "reason": self.reason, "node": self.node, "t_s": self.t_s, "cause": self.cause,
                "restarts": dict(self.restarts), "dac_saturated_samples": self.dac_saturated_samples}

    @classmethod
    def from_json(cls, data: dict) -> "RunStatus":
        return cls(str(data["state"]), str(data.get("reason", "")), data.get("node"), data.get("t_s"),
                   data.get("cause"), dict(data.get("restarts") or {}), int(data.get("dac_saturated_samples") or 0))

    @classmethod
    def of_record(cls, record: dict, controllers=()) -> "RunStatus":
        """The status record's ``run_status``, or, in a record written before it had one, the same
        derived from its ``status`` string (``controllers``: the run's, which the string names)."""
        if isinstance(record.get("run_status"), dict):
            return cls.from_json(record["run_status"])
        state, reason, node, t_s, cause = parse_status(str(record.get("status", "?")), controllers)
        return cls(state, reason, node, t_s, cause, dict(record.get("node_restarts") or {}),
                   int(record.get("dac_saturated_samples") or 0))


def with_run_status(record: dict, controllers=()) -> dict:
    """A status record with its ``run_status`` (derived from the rest when it has none)."""
    return {**record, "run_status": RunStatus.of_record(record, controllers).to_json()}


def parse_status(text: str, controllers=()) -> tuple[str, str, str | None, float | None, str | None]:
    """``(state, reason, node, t_s, cause)`` of a run's status string (:class:`RunStatus`'s fields).

    The strings have these forms: ``ok``; ``failed: not run: <why>``; ``failed: <node>: <reason>
    (t=<t> s)`` (a node's fault; a controller's own when ``<node>`` is one of ``controllers``);
    ``failed: <node>: <reason>`` (the graph); ``failed: <nodes> stopped|stalled at t=<t> s ...``;
    and ``failed: <what> ... at t=<t> s ...`` (diverged, disk full, interrupted, ...).
    """
    if text == "ok":
        return "ok", "", None, None, None
    if not text.startswith("failed: "):
        return "failed", text, None, _first_time(text), "other"
    body = text[len("failed: "):]
    if body.startswith("not run: "):
        return "not_run", body[len("not run: "):], None, None, None
    named = re.match(r"(?P<node>\w+): (?P<rest>.*)\Z", body, re.S)
    node = None
    if named and named["node"] in (*controllers, *BASE_NODES):
        node, body = named["node"], named["rest"]
    tail = re.search(r" \(" + _TIME + r"\)\Z", body)
    t_s = float(tail["t"]) if tail else _first_time(body)
    reason = body[:tail.start()] if tail else body
    return "failed", reason, node or _acting_node(reason), t_s, _cause(reason, node, controllers, tail is not None)


def _first_time(text: str) -> float | None:
    m = re.search(r"\b" + _TIME, text)
    return float(m["t"]) if m else None


def _acting_node(reason: str) -> str | None:
    """The nodes a ``<nodes> stopped|stalled at t=`` reason names (None for 'a node')."""
    m = re.match(r"(?P<who>[\w, ]+?) (stopped|stalled) at t=", reason)
    return m["who"] if m and m["who"] != "a node" else None


def _cause(reason: str, node: str | None, controllers, at_sample: bool) -> str:
    for prefix, cause in _CAUSE_PREFIXES:
        if reason.startswith(prefix):
            return cause
    acting = re.match(r"[\w, ]+? (stopped|stalled) at t=", reason)
    if acting:
        return "node_stopped" if acting[1] == "stopped" else "stalled"
    if re.match(r"worker .* died", reason):
        return "worker_died"
    if re.match(r"/[\w/]+: ", reason):
        return "graph"            # a topic's sample out of order, named by the node or the recorder
    if node is not None:
        return "controller" if at_sample and node in controllers else "graph"
    return "other"
