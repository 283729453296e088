"""The generated parts of the documentation: parameter tables from the schemas, the topic and
node tables and the node-graph picture from the wiring.

Each part sits in a Markdown file between ``<!-- NAME:begin ... -->`` and ``<!-- NAME:end -->``
markers; ``hdd-bench params --docs`` rewrites every marked block of the README and of ``docs/``,
and a test fails when one has drifted from the code.
"""
from __future__ import annotations

from pathlib import Path

from hdd_common.md_table import header, row
from hdd_common.params import ConfigError

REGENERATE = "hdd-bench params --docs"

# the distributions of this repository: the generated tables show their controllers only, whatever
# else a user has installed
PROJECT_DISTRIBUTIONS = ("hdd_controllers", "hdd-compensated-ff", "hdd-peak-filter")
PACKAGE = {"shaker": "hdd_shaker", "drive_plant": "hdd_plant", "accel_pair": "hdd_plant"}


def project_specs() -> dict:
    """The registered controllers this repository ships (built-ins and the example plugin)."""
    from hdd_common.registry import registered
    return {n: s for n, s in registered().items() if any(f"({d} " in s.source for d in PROJECT_DISTRIBUTIONS)}


def _package(name: str, spec) -> str:
    if spec is None:
        return PACKAGE[name]
    return spec.source.split("(")[-1].split()[0] if "(" in spec.source else spec.source


def node_table(specs: dict) -> str:
    """The node graph as the wiring declares it, every controller of ``specs`` active."""
    from hdd_common.wiring import EXCITATION_SIGNALS, blocks
    rows = header("node (how to start it alone)", "package", "reads (signal [sample])", "publishes")
    for b in blocks(specs):
        spec = specs.get(b.name)
        pkg = _package(b.name, spec)
        start = f"`{b.name}_node`" if spec is None or pkg == "hdd_controllers" else f"`controller_node {b.name}`"
        ins = ", ".join(f"{i.signal} [k{'-' + str(i.lag) if i.lag else ''}]" for i in b.inputs
                        if b.name != "drive_plant" or i.signal in EXCITATION_SIGNALS) or "`/clock`"
        if b.name == "drive_plant":
            ins += ", the command of every active controller [k], `/clock`"
        if b.name == "shaker":
            ins = "`/clock` (streams `run.window` samples ahead)"
        outs = ", ".join(f"`{t}`" for t in b.outputs)
        if spec is not None and spec.snapshots:
            outs += f", `{spec.weights_topic}`"
        rows.append(row(f"`{b.name}` ({start})", pkg, ins, outs))
    rows.append(row("`bench` (`bench_node`, or inside `hdd-bench` / `hdd-launch`)", "hdd_bench",
                    "every sample topic, the snapshot topics, `/bench/faults`",
                    "`/clock`, parameters and lifecycle transitions of every node"))
    return "\n".join(rows) + "\n"


def mermaid_graph(specs: dict) -> str:
    """The node graph as a Mermaid flowchart (GitHub and most Markdown viewers draw it): one box per
    node, one arrow per signal a node reads, labelled with the signal and the sample it reads."""
    from hdd_common.wiring import blocks, producers, topic_of
    bs = blocks(specs)
    made_by = producers(specs)
    lines = ["```mermaid", "flowchart LR"]
    for b in bs:
        shape = ("([", "])") if b.role == "source" else ("[[", "]]") if b.role == "plant" else ("[", "]")
        lines.append(f"  {b.name}{shape[0]}\"{b.name}<br/><small>{_package(b.name, specs.get(b.name))}</small>\"{shape[1]}")
    edges: dict[tuple[str, str], list[str]] = {}
    for b in bs:
        for inp in b.inputs:
            src = made_by[topic_of(inp.signal, specs)]
            edges.setdefault((src, b.name), []).append(f"{inp.signal}[k{'-' + str(inp.lag) if inp.lag else ''}]")
    for (src, dst), signals in edges.items():
        lines.append(f"  {src} -->|\"{', '.join(signals)}\"| {dst}")
    # the bench's clock paces the two nodes that lead each sample; every node gets its lifecycle calls
    lines += ["  bench{{\"bench<br/><small>hdd_bench</small>\"}}",
              "  bench -.->|\"/clock\"| shaker",
              "  bench -.->|\"/clock\"| drive_plant",
              "```"]
    return "\n".join(lines) + "\n"


def _excitation(shaker: dict) -> str:
    """What a profile's shaker parameters excite, in words and units."""
    kind = shaker["profile.kind"]
    if kind == "sine" and shaker["profile.target"] == "base" and shaker["profile.amplitude_g"] == 0:
        return "no disturbance: the table stands still (the loop on its converters and noise alone)"
    if kind == "runout":
        amps = ", ".join(f"{a * 1e6:g}" for a in shaker["profile.runout_amplitudes_m"])
        return (f"track runout at {shaker['profile.spindle_hz']:g} Hz (the spindle) and its harmonics, "
                f"{amps} um 0-to-peak; the table stands still")
    if shaker["profile.target"] == "plant_input":
        where = f"{shaker['profile.amplitude_v']:g} V at the plant input"
    else:
        where = f"{shaker['profile.amplitude_g']:g} G"
    grid = (f"{shaker['profile.points']} frequencies, {shaker['profile.f_start_hz']:g}-{shaker['profile.f_stop_hz']:g} Hz "
            f"log grid, >= {shaker['profile.dwell_s']:g} s and {shaker['profile.min_cycles']} cycles each")
    return {
        "sine": f"sine, {shaker['profile.freq_hz']:g} Hz, {where}",
        "multisine": "sines at " + ", ".join(f"{f:g} Hz {a:g} G" for f, a in zip(shaker["profile.freqs_hz"],
                                                                               shaker["profile.amplitudes_g"])),
        "stepped": f"stepped sines, {where}, {grid}",
        "sweep": f"log sweep {shaker['profile.f_start_hz']:g}-{shaker['profile.f_stop_hz']:g} Hz in "
                 f"{shaker['profile.sweep_s']:g} s, {where}",
        "random_uniform": f"uniform random, {shaker['profile.rms_g']:g} G RMS, held {shaker['profile.hold_s'] * 1e3:g} ms",
        "random_band": f"band-limited random {shaker['profile.band_hz'][0]:g}-{shaker['profile.band_hz'][1]:g} Hz, "
                       f"{shaker['profile.rms_g']:g} G RMS",
        "shock": f"half-sine shock, {shaker['profile.peak_g']:g} G peak, {shaker['profile.pulse_s'] * 1e3:g} ms, "
                 f"at t = {shaker['profile.start_s']:g} s",
        "quiet_then_sine": f"{shaker['profile.quiet_s']:g} s quiet, then a {shaker['profile.freq_hz']:g} Hz sine, {where}",
    }[kind]


def profile_table() -> str:
    """The named profiles, from the shaker's profile presets and defaults as a run resolves them."""
    from hdd_bench.run import build_run
    from hdd_shaker.schema import PROFILES
    rows = header("profile", "excitation", "run length [s]", "analysed from [s]")
    for name in PROFILES:
        cfg = build_run(name, "fb")
        rows.append(row(f"`{name}`", _excitation(cfg.params["shaker"]), f"{cfg.samples * cfg.ts:g}",
                        f"{cfg.bench['settle_s']:g}"))
    return "\n".join(rows) + "\n"


def controller_set_table() -> str:
    """The controller sets of ``config/controller_sets.yaml``: controllers, what each fixes, weights."""
    from hdd_bench.core import builtin_sets
    rows = header("set", "what it is", "controllers", "parameters it sets", "frozen weights from")
    for name, cs in builtin_sets().items():
        fixed = "; ".join(f"`{node}.{k}` = {v:g}" if isinstance(v, float) else f"`{node}.{k}` = {v}"
                          for node, values in cs.params.items() for k, v in values.items()) or "-"
        rows.append(row(f"`{name}`", cs.description, ", ".join(cs.controllers), fixed,
                        f"`{cs.weights_from_run}` (same tag)" if cs.weights_from_run else "-"))
    return "\n".join(rows) + "\n"


def generated_blocks() -> dict[str, str]:
    """Every generated block by name: ``params`` (one table per node's schema), ``topics``,
    ``nodes``, ``graph``, ``profiles`` and ``controller_sets``."""
    from hdd_bench.core import all_schemas
    from hdd_common.params import markdown_table
    from hdd_common.wiring import markdown_table as topic_table
    specs = project_specs()
    return {"params": "\n".join(markdown_table(s) for s in all_schemas(specs).values()), "topics": topic_table(specs),
            "nodes": node_table(specs), "graph": mermaid_graph(specs), "profiles": profile_table(),
            "controller_sets": controller_set_table()}


def _markers(name: str) -> tuple[str, str]:
    return f"<!-- {name}:begin (generated: {REGENERATE}) -->", f"<!-- {name}:end -->"


def blocks_in(text: str) -> list[str]:
    """The names of the generated blocks ``text`` holds."""
    names = []
    for chunk in text.split("<!-- ")[1:]:
        head = chunk.split(" ", 1)[0]
        if head.endswith(":begin"):
            names.append(head[: -len(":begin")])
    return names


def replace_block(text: str, name: str, body: str) -> str:
    """``text`` with the generated block ``name`` set to ``body``."""
    begin, end = _markers(name)
    if begin not in text or end not in text:
        raise ConfigError(f"no generated block {name!r} ({begin} ... {end})")
    head, rest = text.split(begin, 1)
    _, tail = rest.split(end, 1)
    return f"{head}{begin}\n{body}{end}{tail}"


def regenerate(text: str, generated: dict[str, str]) -> str:
    """``text`` with every generated block it holds brought up to date."""
    for name in blocks_in(text):
        if name not in generated:
            raise ConfigError(f"generated block {name!r} is unknown; known: {', '.join(generated)}")
        text = replace_block(text, name, generated[name])
    return text


def doc_files(root: Path) -> list[Path]:
    """The README and every Markdown file under ``docs/``."""
    return [root / "README.md"] + sorted((root / "docs").glob("*.md"))


def write_docs(root: Path) -> list[Path]:
    """Rewrite the generated blocks of every doc file under ``root``; returns the files changed."""
    generated = generated_blocks()
    changed = []
    for path in doc_files(root):
        text = path.read_text()
        new = regenerate(text, generated)
        if new != text:
            path.write_text(new)
            changed.append(path)
    return changed
