"""The signal flow of a run, declared once.

Which block reads which signal with which lag, who publishes which topic, and in which order the
plant sums the commands: the nodes, the graph runner, the direct loop's composition, the
benchmark's critical path, the docs' tables and the tests all read it from here.

::

    sample k:  shaker        -> table_accel[k]  (or injection_v[k] at the plant input, or
                                runout_m[k] of the track)
               drive_plant   -> pes_adc, pes, track, base_accel [k]     (commands <= k-1)
               accel_pair    -> accel_a, accel_b, base_accel_meas [k]   (base_accel <= k-1)
               controllers   -> u_<name>[k] from their declared inputs (lag 0: sample k)
               drive_plant   <- sum of the commands of k, in controller-name order; advances to
                                k+1 and publishes dac_v, force, u_cmd [k]

The plant's output of k depends on the commands up to k-1 (the computation delay), so no
algebraic loop can form: a controller may read the plant's and the sensors' signals of its own
sample, but the commands and the DAC output only of earlier samples (lag >= 1).  The excitation
of k acts from k+1 on, whichever its target: the table acceleration of k, held over the sample,
and the track runout of k (``track[k+1] = l_h theta_base[k+1] + runout_m[k]``) alike.
"""
from __future__ import annotations

from dataclasses import dataclass

from .controller import ControllerSpec, Input
from .md_table import header, row
from .params import ConfigError
from .topics import TOPICS, Topic, command_topic

# the topic each signal of the fixed blocks travels on
SIGNAL_TOPIC: dict[str, str] = {s: t.name for t in TOPICS for s in t.signals}
# topics whose samples of k exist before the commands of k: readable at lag 0
SAME_SAMPLE_TOPICS = ("/drive/pes", "/drive/base_accel", "/accel_pair/base_accel")
# the true excitation is the bench's, not a sensor's: no controller reads it
HIDDEN_TOPICS = ("/shaker/table_accel", "/shaker/input_injection", "/shaker/track_runout")
# profile.target -> the signal the shaker drives for it (the plant takes each as its own input)
EXCITATIONS: dict[str, str] = {"base": "table_accel", "plant_input": "injection_v", "track": "runout_m"}
EXCITATION_SIGNALS = tuple(EXCITATIONS.values())


@dataclass(frozen=True)
class Block:
    """A node of the graph: what it reads (signal, lag) and which topics it publishes."""

    name: str
    role: str                     # source, plant, sensor, controller
    inputs: tuple[Input, ...]
    outputs: tuple[str, ...]


SHAKER = Block("shaker", "source", (), tuple(SIGNAL_TOPIC[s] for s in EXCITATION_SIGNALS))
ACCEL_PAIR = Block("accel_pair", "sensor", (Input("base_accel", 1),), ("/accel_pair/base_accel",))
BASE_BLOCKS = ("shaker", "drive_plant", "accel_pair")


def plant_block(controllers: dict[str, ControllerSpec]) -> Block:
    """The drive plant: the excitation and every active controller's command of sample k."""
    inputs = tuple(Input(s) for s in EXCITATION_SIGNALS) + tuple(Input(s.command) for s in controllers.values())
    return Block("drive_plant", "plant", inputs, ("/drive/pes", "/drive/base_accel", "/drive/actuation"))


def controller_block(spec: ControllerSpec) -> Block:
    return Block(spec.name, "controller", spec.inputs, (spec.command_topic,))


def summation_order(controllers) -> list[str]:
    """The order the plant adds the commands in (every mode adds the same floats in the same order)."""
    return sorted(controllers)


def min_lag(signal: str, commands: set[str]) -> int | None:
    """The smallest lag a controller may read ``signal`` with (None: not readable)."""
    if signal in commands:
        return 1
    topic = SIGNAL_TOPIC.get(signal)
    if topic is None or topic in HIDDEN_TOPICS:
        return None
    return 0 if topic in SAME_SAMPLE_TOPICS else 1


def readable_signals(commands: set[str]) -> dict[str, int]:
    """Every signal a controller may read, with its smallest lag."""
    names = [s for s in SIGNAL_TOPIC if min_lag(s, commands) is not None] + sorted(commands)
    return {s: min_lag(s, commands) for s in names}


def check_specs(specs: dict[str, ControllerSpec]) -> None:
    """Names, commands and inputs of every declared controller make sense together."""
    commands: dict[str, str] = {}
    for name, spec in specs.items():
        where = f"controller {name!r} ({spec.source or 'declared here'})"
        if not name.isidentifier() or name in BASE_BLOCKS or name == "bench":
            raise ConfigError(f"{where}: the name must be an identifier and not one of "
                              f"{', '.join(BASE_BLOCKS + ('bench',))}")
        if spec.command in SIGNAL_TOPIC or spec.command in commands:
            other = f"{commands[spec.command]}'s command" if spec.command in commands else "a signal of the plant or sensors"
            raise ConfigError(f"{where}: command signal {spec.command!r} is already {other}; choose another "
                              f"name (e.g. u_{name})")
        commands[spec.command] = name
        if not any(p.name == "sample_time_s" for p in spec.schema.params):
            raise ConfigError(f"{where}: its schema has no sample_time_s; declare Param('sample_time_s', 'float', "
                              "50e-6, 's', ...): the bench sets it to the base period on every node")
        if not spec.external and spec.make_core is None:
            raise ConfigError(f"{where}: no make_core (only an external node may leave it out)")
    for name, spec in specs.items():
        for inp in spec.inputs:
            check_input(spec, inp, set(commands))


def check_input(spec: ControllerSpec, inp: Input, commands: set[str]) -> None:
    where = f"controller {spec.name!r} ({spec.source or 'declared here'})"
    lag = min_lag(inp.signal, commands)
    if lag is None:
        raise ConfigError(f"{where}: reads {inp.signal!r}, which is no readable signal; readable: "
                          + ", ".join(f"{s} (lag >= {g})" for s, g in readable_signals(commands).items()))
    if isinstance(inp.lag, bool) or not isinstance(inp.lag, int) or inp.lag < lag:
        raise ConfigError(f"{where}: reads {inp.signal!r} with lag {inp.lag}; it exists only after the commands "
                          f"of the sample are in: use lag >= {lag}")
    if inp.signal == spec.command:
        raise ConfigError(f"{where}: reads its own command; keep that in the core's state")


def check_run(controllers: dict[str, ControllerSpec], known: dict[str, ControllerSpec], where: str) -> None:
    """A run's controller set (``known``: every declared controller): the required ones present,
    every input produced in the run."""
    missing = [n for n, s in known.items() if s.required and n not in controllers]
    if missing:
        raise ConfigError(f"{where}: every run needs {', '.join(missing)}; add it to the controller list")
    produced = {s.command: n for n, s in controllers.items()}
    for spec in controllers.values():
        for inp in spec.inputs:
            source = SIGNAL_TOPIC.get(inp.signal) or produced.get(inp.signal)
            if source is None:
                owner = next((n for n, s in known.items() if s.command == inp.signal), None)
                hint = f" (published by {owner}, not in this set)" if owner else ""
                raise ConfigError(f"{where}: {spec.name} reads {inp.signal!r}{hint}; add its controller to the set")


def blocks(controllers: dict[str, ControllerSpec]) -> list[Block]:
    """Every block of a run with these controllers."""
    return [SHAKER, plant_block(controllers), ACCEL_PAIR] + [controller_block(s) for s in controllers.values()]


def excitation_signal(target: str) -> str:
    """The signal the shaker drives for ``profile.target``: ``table_accel`` [rad/s^2] at the
    base, ``injection_v`` [V] at the plant input, ``runout_m`` [m] on the track."""
    if target not in EXCITATIONS:
        raise ConfigError(f"profile.target = {target!r}: not a target; one of {', '.join(EXCITATIONS)}")
    return EXCITATIONS[target]


def run_topics(target: str, controllers: dict[str, ControllerSpec]) -> list[Topic]:
    """The sample topics a run records: the fixed table (of the excitation topics, only the one the
    shaker drives for ``target``) and one command topic per active controller."""
    drives = SIGNAL_TOPIC[excitation_signal(target)]
    skip = {SIGNAL_TOPIC[s] for s in EXCITATION_SIGNALS} - {drives}
    return [t for t in TOPICS if t.name not in skip] + [command_topic(s.name, s.command) for s in controllers.values()]


def topic_of(signal: str, controllers: dict[str, ControllerSpec]) -> str:
    for s in controllers.values():
        if s.command == signal:
            return s.command_topic
    return SIGNAL_TOPIC[signal]


def consumers(controllers: dict[str, ControllerSpec]) -> dict[str, list[str]]:
    """Topic -> the nodes that subscribe to it (the bench, which records every one, left out)."""
    out: dict[str, list[str]] = {}
    for b in blocks(controllers):
        for inp in b.inputs:
            if inp.signal in EXCITATION_SIGNALS or inp.signal in SIGNAL_TOPIC or \
                    any(s.command == inp.signal for s in controllers.values()):
                topic = topic_of(inp.signal, controllers)
                if b.name not in out.setdefault(topic, []):
                    out[topic].append(b.name)
    for t in TOPICS:
        out.setdefault(t.name, [])
    return out


def producers(controllers: dict[str, ControllerSpec]) -> dict[str, str]:
    """Topic -> the node that publishes it."""
    return {topic: b.name for b in blocks(controllers) for topic in b.outputs}


def critical_path(controllers: dict[str, ControllerSpec]) -> list[str]:
    """The topics in series in one base sample when the nodes run ahead of the bench's clock: the
    plant's PES, then the command of a controller that reads it in the same sample (the others
    answer in parallel; the accelerometers send the next sample ahead; the shaker streams ahead)."""
    for s in controllers.values():
        if any(inp.lag == 0 and SIGNAL_TOPIC.get(inp.signal) == "/drive/pes" for inp in s.inputs):
            return ["/drive/pes", s.command_topic]
    return ["/drive/pes"]


def markdown_table(controllers: dict[str, ControllerSpec]) -> str:
    """The topic table of the docs: type, field, unit, rate, producer and consumers, the latter from
    this wiring with every ``controllers`` active."""
    from .topics import CONFIG_TOPIC, FAULT_TOPIC, STATUS_TOPIC, WEIGHTS_TYPE
    readers = consumers(controllers)
    rows = header("topic", "type", "field: signal [SI unit]", "rate", "producer", "consumers", "recorded")
    for t in list(TOPICS) + [command_topic(s.name, s.command) for s in controllers.values()]:
        fields = "<br>".join(f"`{f}`: {s} [{u}]" for s, (f, u) in t.signals.items())
        who = ", ".join(readers.get(t.name, []) + ["bench"])
        rows.append(row(f"`{t.name}`", f"`{t.msgtype.replace('/msg/', '/')}`", fields, "1/Ts (20 kHz)", t.producer,
                        who, t.when))
    for s in controllers.values():
        if s.snapshots:
            rows.append(row(f"`{s.weights_topic}`", f"`{WEIGHTS_TYPE.replace('/msg/', '/')}`",
                            "`position`: the state array, `name`: w0..wL",
                            f"every {s.name}.snapshot_period_s and at the last sample", s.name, "bench",
                            f"controller sets with {s.name}"))
    rows.append(row(f"`{FAULT_TOPIC}`", "`std_msgs/String`", "`data`: `<node>: <reason>`", "when a node cannot go on",
                    "any node", "bench (stops the run)", "in the run's status"))
    rows.append(row("`/clock`", "`rosgraph_msgs/Clock`", "`clock`: simulated time [s]", "every few samples", "bench",
                    "every node (`use_sim_time`)", "not recorded: replay rebuilds it from the stamps"))
    rows.append(row(f"`{CONFIG_TOPIC}`", "`std_msgs/String`", "`data`: the run's full configuration (JSON)",
                    "once, t = 0", "bench", "analysis, replay", "every run"))
    rows.append(row(f"`{STATUS_TOPIC}`", "`std_msgs/String`", "`data`: how the run ended (JSON)", "once, at the end",
                    "bench", "analysis", "every run"))
    return "\n".join(rows) + "\n"
