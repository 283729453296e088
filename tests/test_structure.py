"""The project's structure holds: no import cycles, the stated layering (hdd_common below
everything, no ROS in the cores), and every controller declaration agrees with what runs -- the
live node graph's subscriptions and publishers, the inputs a core really uses, the
``hdd-bench controllers`` listing -- and a bad declaration is refused with the fix named."""
from __future__ import annotations

import ast
import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from hdd_common.controller import ControllerSpec, Input
from hdd_common.params import ConfigError, Param, Schema

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src"
PACKAGES = ("hdd_common", "hdd_plant", "hdd_controllers", "hdd_shaker", "hdd_bench")
CORE_PACKAGES = ("hdd_plant", "hdd_controllers", "hdd_shaker")
COMMON_ROS_MODULES = ("hdd_common.ros_node", "hdd_common.controller_node", "hdd_common.rclpy_compat")
ROS_TOP_LEVEL = {"rclpy", "rcl_interfaces", "builtin_interfaces", "rosidl_runtime_py", "rosidl_parser",
                 "rosidl_runtime_c", "rpyutils", "rosbag2_py", "launch", "launch_ros", "ament_index_python",
                 "rmw", "rcutils", "type_description_interfaces", "service_msgs", "unique_identifier_msgs"}
BUILTIN_CONTROLLERS = ("servo", "iir_ff", "fxlms_ff", "disturbance_observer")


# 1. imports ------------------------------------------------------------------------------------

def project_modules() -> dict[str, Path]:
    """Dotted name -> file of every module of the five packages (``pkg`` for ``pkg/__init__.py``)."""
    out = {}
    for pkg in PACKAGES:
        base = SRC / pkg
        for path in sorted((base / pkg).rglob("*.py")):
            parts = list(path.relative_to(base).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = path
    return out


MODULES = project_modules()


@dataclasses.dataclass(frozen=True)
class Imp:
    target: str          # the imported module's dotted name (a project module, or an outside one)
    line: int
    module_level: bool   # executed when the module is imported (not inside a function body)


def _is_package(module: str) -> bool:
    return MODULES.get(module, Path()).name == "__init__.py"


def _resolve_relative(module: str, level: int, name: str | None) -> str:
    parts = module.split(".")
    package = parts if _is_package(module) else parts[:-1]
    if level - 1 > len(package) - 1:
        raise AssertionError(f"{module}: relative import beyond the top-level package")
    base = package[:len(package) - (level - 1)]
    return ".".join(base + ([name] if name else []))


def _owning_module(name: str) -> str:
    """The longest prefix of ``name`` that is a project module (``name`` itself when outside)."""
    parts = name.split(".")
    for i in range(len(parts), 0, -1):
        candidate = ".".join(parts[:i])
        if candidate in MODULES:
            return candidate
    return name


class _ImportCollector(ast.NodeVisitor):
    def __init__(self, module: str):
        self.module = module
        self.depth = 0        # function bodies entered
        self.found: list[Imp] = []

    def _add(self, target: str, node) -> None:
        self.found.append(Imp(target, node.lineno, self.depth == 0))

    def visit_FunctionDef(self, node):
        for d in node.decorator_list + node.args.defaults + node.args.kw_defaults:
            if d is not None:
                self.visit(d)      # evaluated at definition time
        self.depth += 1
        for stmt in node.body:
            self.visit(stmt)
        self.depth -= 1

    visit_AsyncFunctionDef = visit_FunctionDef

    def visit_Lambda(self, node):
        self.depth += 1
        self.generic_visit(node)
        self.depth -= 1

    # Python imports a module's parent packages first; those implicit edges are left out (an
    # ``__init__`` that imports its package's modules would make every module a "cycle" with it)
    def visit_Import(self, node):
        for alias in node.names:
            self._add(alias.name, node)

    def visit_ImportFrom(self, node):
        base = _resolve_relative(self.module, node.level, node.module) if node.level else node.module
        for alias in node.names:
            sub = f"{base}.{alias.name}"
            # ``from . import x`` / ``from pkg import mod``: that module; ``from pkg.mod import name``: pkg.mod
            self._add(sub if sub in MODULES else base, node)

    def visit_Call(self, node):
        # importlib.import_module("literal") is an import too
        f = node.func
        name = f.attr if isinstance(f, ast.Attribute) else f.id if isinstance(f, ast.Name) else ""
        if name in ("import_module", "__import__") and node.args and isinstance(node.args[0], ast.Constant) \
                and isinstance(node.args[0].value, str) and not node.args[0].value.startswith("."):
            self._add(node.args[0].value, node)
        self.generic_visit(node)


def imports_of(module: str) -> list[Imp]:
    path = MODULES[module]
    collector = _ImportCollector(module)
    collector.visit(ast.parse(path.read_text(), filename=str(path)))
    return collector.found


IMPORTS = {m: imports_of(m) for m in MODULES}


def project_graph(module_level_only: bool = False) -> dict[str, dict[str, int]]:
    """module -> {imported project module: first line}."""
    graph: dict[str, dict[str, int]] = {m: {} for m in MODULES}
    for m, imps in IMPORTS.items():
        for imp in imps:
            if module_level_only and not imp.module_level:
                continue
            target = _owning_module(imp.target)
            if target not in MODULES or target == m:
                continue
            graph[m].setdefault(target, imp.line)
    return graph


def find_cycles(graph: dict[str, dict[str, int]]) -> list[list[str]]:
    """Every elementary cycle reached by a DFS (one per back edge found), each as a path a -> ... -> a."""
    WHITE, GREY, BLACK = 0, 1, 2
    color = {m: WHITE for m in graph}
    stack: list[str] = []
    cycles = []

    def visit(m):
        color[m] = GREY
        stack.append(m)
        for n in sorted(graph[m]):
            if color[n] == GREY:
                cycles.append(stack[stack.index(n):] + [n])
            elif color[n] == WHITE:
                visit(n)
        stack.pop()
        color[m] = BLACK

    for m in sorted(graph):
        if color[m] == WHITE:
            visit(m)
    return cycles


def _describe(cycle, graph) -> str:
    return " -> ".join(f"{a} (line {graph[a][b]})" for a, b in zip(cycle, cycle[1:])) + f" -> {cycle[-1]}"


def test_the_import_graph_has_every_module_and_no_cycle():
    # the collector sees what it should: relative, nested and `from . import module` imports
    assert {"hdd_common.wiring", "hdd_bench.run.graph.runner", "hdd_controllers.plugins", "hdd_plant.drive_plant_node",
            "hdd_shaker.shaker_node"} <= set(MODULES)
    graph = project_graph()
    assert {"hdd_controllers.designs", "hdd_controllers.schema"} <= set(graph["hdd_controllers.plugins"])
    assert "hdd_common.controller_node" in graph["hdd_bench.run.graph.runner"]
    nested = {i.target for i in IMPORTS["hdd_common.ros_node"] if not i.module_level}
    assert "std_msgs.msg" in nested
    cycles = find_cycles(graph)
    assert not cycles, "import cycles among the project's modules:\n  " + \
        "\n  ".join(_describe(c, graph) for c in cycles)


def test_hdd_common_imports_no_other_project_package():
    bad = [f"{m}:{i.line} imports {i.target}" for m, imps in IMPORTS.items() if m.split(".")[0] == "hdd_common"
           for i in imps if i.target.split(".")[0] in PACKAGES and i.target.split(".")[0] != "hdd_common"]
    assert not bad, "hdd_common must not depend on the packages above it:\n  " + "\n  ".join(bad)


def is_ros(module: str) -> bool:
    parts = module.split(".")
    top = parts[0]
    return (top in ROS_TOP_LEVEL or top.endswith(("_msgs", "_srvs", "_interfaces"))
            or top.startswith("rosidl") or (len(parts) > 1 and parts[1] in ("msg", "srv", "action")))


def core_modules() -> list[str]:
    out = []
    for m in MODULES:
        pkg, last = m.split(".")[0], m.split(".")[-1]
        if pkg in CORE_PACKAGES and not last.endswith("_node"):
            out.append(m)
        elif pkg == "hdd_common" and m not in COMMON_ROS_MODULES:
            out.append(m)
    return sorted(out)


def test_no_ros_in_the_cores():
    cores = core_modules()
    assert {"hdd_common.wiring", "hdd_common.registry", "hdd_plant.drive", "hdd_controllers.plugins",
            "hdd_shaker.shaker"} <= set(cores)
    assert "hdd_plant.drive_plant_node" not in cores and "hdd_common.ros_node" not in cores
    # what a core imports when it is imported: directly, and through the project modules it imports
    level = project_graph(module_level_only=True)
    bad = []
    for m in cores:
        for i in IMPORTS[m]:
            if i.module_level and is_ros(i.target):
                bad.append(f"{m}:{i.line} imports {i.target} at module level")
        seen, todo = set(), [(m, [m])]
        while todo:
            cur, path = todo.pop()
            for n in sorted(level[cur]):
                if n in seen:
                    continue
                seen.add(n)
                ros = sorted({i.target for i in IMPORTS[n] if i.module_level and is_ros(i.target)})
                if ros:
                    bad.append(f"{m} imports {' -> '.join(path[1:] + [n])} at module level, which imports "
                               f"{', '.join(ros)}")
                todo.append((n, path + [n]))
    assert not bad, "no ROS in the cores:\n  " + "\n  ".join(bad)
    # and the node modules do use ROS (the rule's complement, so the detector is not blind): the
    # node base imports it, a node reaches it through the base, the graph runner imports it itself
    assert any(is_ros(i.target) and i.module_level for i in IMPORTS["hdd_common.ros_node"])
    assert "hdd_common.ros_node" in level["hdd_plant.drive_plant_node"]
    assert any(is_ros(i.target) and i.module_level for i in IMPORTS["hdd_bench.run.graph.runner"])


# 2. the wiring's declaration against the live graph ---------------------------------------------

def _participant(node) -> bytes:
    """The GUID prefix of the node's DDS participant: every node of one rclpy context shares it,
    so endpoints with another belong to some other process in the domain (a stale one)."""
    from std_msgs.msg import String
    topic = f"/structure_probe_{os.getpid()}"
    pub = node.create_publisher(String, topic, 1)
    try:
        (info,) = node.get_publishers_info_by_topic(topic)
        return bytes(info.endpoint_gid)[:12]
    finally:
        node.destroy_publisher(pub)


def _endpoints(node, topic: str, kind: str, participant: bytes) -> list[str]:
    """The names of the nodes of ``participant`` that subscribe to (publish) ``topic``, one entry each."""
    infos = node.get_subscriptions_info_by_topic(topic) if kind == "sub" else node.get_publishers_info_by_topic(topic)
    return sorted(i.node_name for i in infos if bytes(i.endpoint_gid)[:12] == participant)


@pytest.mark.parametrize("profile", ["sine100", "runout"])    # a table motion, a track motion
def test_the_live_graph_is_the_declared_wiring(tmp_path, profile):
    from hdd_bench.run.build import build_run
    from hdd_bench.run.graph.runner import GraphRunner
    from hdd_common.topics import TOPICS
    from hdd_common.wiring import consumers, producers, run_topics, topic_of

    captured = {}

    class Inspecting(GraphRunner):
        # graph.run calls this once every node is configured and active and the run topics are
        # matched, before the first /clock: the moment to read the graph
        def _wait_matched(self, topics, nodes, readers, timeout: float = 30.0):
            super()._wait_matched(topics, nodes, readers, timeout)
            names = {t.name for t in TOPICS} | {t.name for t in topics} | \
                {f"/{n}/command" for n in self.nodes if n not in ("shaker", "drive_plant", "accel_pair")}
            me = _participant(self.bench)
            captured["subs"] = {t: _endpoints(self.bench, t, "sub", me) for t in names}
            captured["pubs"] = {t: _endpoints(self.bench, t, "pub", me) for t in names}
            captured["nodes"] = sorted(self.nodes)

    cfg = build_run(profile, "fxlmsdob", bench={"duration_s": 0.02, "settle_s": 0.0},
                    layers=[("t", {"fxlms_ff": {"mode": "adapt"}})])
    with Inspecting("single", tmp_path / "logs") as graph:
        res = graph.run(cfg, tmp_path / cfg.run_id)
    assert res.status == "ok", res.status
    # every registered controller's node exists in single mode; only the run's are configured
    assert set(cfg.controllers) < set(captured["nodes"])
    topics = run_topics(cfg.params["shaker"]["profile.target"], cfg.specs)
    readers, writers = consumers(cfg.specs), producers(cfg.specs)
    problems = []
    for t in topics:
        want_subs = sorted(set(readers[t.name]) | {"bench"})
        got = captured["subs"][t.name]
        if sorted(set(got)) != want_subs:
            problems.append(f"{t.name}: subscribed by {sorted(set(got))}, declared {want_subs}")
        # one subscription per node, a controller's one per lag it reads the topic with
        want_count = {n: len({i.lag for i in cfg.specs[n].inputs if topic_of(i.signal, cfg.specs) == t.name})
                      if n in cfg.specs else 1 for n in want_subs}
        got_count = {n: got.count(n) for n in want_subs}
        if got_count != want_count:
            problems.append(f"{t.name}: subscriptions per node {got_count}, declared {want_count}")
        got_pubs = captured["pubs"][t.name]
        if got_pubs != [writers[t.name]]:
            problems.append(f"{t.name}: published by {got_pubs}, declared [{writers[t.name]!r}]")
    # the topics the run does not use carry nothing (the other excitation, idle controllers' commands)
    for name in sorted(set(captured["subs"]) - {t.name for t in topics}):
        if captured["subs"][name] or captured["pubs"][name]:
            problems.append(f"{name}: not a topic of this run, yet subscribed by {captured['subs'][name]} "
                            f"and published by {captured['pubs'][name]}")
    assert not problems, "the live graph disagrees with hdd_common.wiring:\n  " + "\n  ".join(problems)


# 3. a built-in controller's declared inputs are what its core uses ------------------------------

@pytest.fixture(scope="module")
def direct_bags(tmp_path_factory):
    from hdd_bench.bags.reader import read_run_bag
    from hdd_bench.run.build import build_run
    from hdd_bench.run.direct import run_direct
    tmp = tmp_path_factory.mktemp("direct")
    out = {}
    for cset, layers in (("fxlmsdob", [("t", {"fxlms_ff": {"mode": "adapt"}})]), ("iir", [])):
        cfg = build_run("sine100", cset, bench={"duration_s": 0.05, "settle_s": 0.0}, layers=layers)
        res = run_direct(cfg, tmp / cfg.run_id)
        assert res.status == "ok", res.status
        out[cset] = (cfg, read_run_bag(tmp / cfg.run_id))
    return out


def _replay_core(spec: ControllerSpec, params: dict, bag) -> np.ndarray:
    core = spec.make_core(params)
    signals = {inp.signal: np.asarray(bag.signal(inp.signal), dtype=float) for inp in spec.inputs}
    n = len(bag.signal(spec.command))
    out = np.empty(n)
    for k in range(n):
        args = [float(signals[i.signal][k - i.lag]) if k - i.lag >= 0 else 0.0 for i in spec.inputs]
        out[k] = float(core.step(*args))
    return out


@pytest.mark.parametrize("cset", ["fxlmsdob", "iir"])
def test_a_core_fed_only_its_declared_inputs_gives_the_recorded_command(direct_bags, cset):
    from hdd_common.registry import registered
    cfg, bag = direct_bags[cset]
    assert bag.config["controllers"] == list(cfg.controllers)
    if cset == "fxlmsdob":
        assert bag.config["params"]["fxlms_ff"]["mode"] == "adapt"
    for name in bag.config["controllers"]:
        spec = registered()[name]
        recorded = np.asarray(bag.signal(spec.command), dtype=float)
        assert recorded.size == cfg.samples and np.any(recorded != 0.0), f"{name}: nothing to compare"
        replayed = _replay_core(spec, bag.config["params"][name], bag)
        differ = np.flatnonzero(replayed.view(np.uint64) != recorded.view(np.uint64))
        assert differ.size == 0, (
            f"{cset}: {name} fed only {[(i.signal, i.lag) for i in spec.inputs]} gives another "
            f"{spec.command}: {differ.size} of {recorded.size} samples differ, the first at k={differ[0]} "
            f"({replayed[differ[0]]!r} vs recorded {recorded[differ[0]]!r})")


# 4. the listing -------------------------------------------------------------------------------

def _cli(*args):
    env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    r = subprocess.run([str(Path(sys.executable).parent / "hdd-bench"), "controllers", *args],
                       capture_output=True, text=True, timeout=120, env=env, cwd=ROOT)
    assert r.returncode == 0, r.stderr[-2000:]
    return r.stdout


def test_the_controllers_listing_is_the_declarations_and_the_sets_file():
    from hdd_controllers import plugins
    declared = {v.name: v for v in vars(plugins).values() if isinstance(v, ControllerSpec)}
    assert sorted(declared) == sorted(BUILTIN_CONTROLLERS)
    listing = json.loads(_cli("--json"))
    ctrl = listing["controllers"]
    built_in = sorted(n for n, c in ctrl.items() if "(hdd_controllers " in c["source"])
    assert built_in == sorted(BUILTIN_CONTROLLERS), {n: c["source"] for n, c in ctrl.items()}
    for name, spec in declared.items():
        c = ctrl[name]
        assert c["inputs"] == [{"signal": i.signal, "lag": i.lag} for i in spec.inputs], name
        assert c["command"] == spec.command and c["command_topic"] == f"/{name}/command", name
        assert c["description"] == spec.description, name
        assert c["compiled"] is (spec.kernel_step is not None), name
        assert (c["in_loop"], c["required"], c["external"]) == (spec.in_loop, spec.required, spec.external), name
        assert c["designed_by_bench"] is (spec.design is not None), name
        assert c["parameters"] == [p.name for p in spec.schema.params], name
        assert c["source"].startswith(f"entry point hdd_bench.controllers:{name} "), c["source"]

    sets_file = ROOT / "config" / "controller_sets.yaml"
    shipped = yaml.safe_load(sets_file.read_text())
    sets = listing["controller_sets"]
    assert set(shipped) <= set(sets)
    for name, body in shipped.items():
        s = sets[name]
        assert s["controllers"] == body["controllers"], name
        assert s["params"] == (body.get("params") or {}), name
        assert s["description"] == body.get("description", ""), name
        assert s["weights_from_run"] == body.get("weights_from_run"), name
        assert Path(s["source"]).resolve() == sets_file.resolve(), (name, s["source"])
        assert set(s["controllers"]) <= set(ctrl), name

    text = _cli()
    lines = text.splitlines()
    for name, spec in declared.items():
        row = next((ln for ln in lines if ln.split() and ln.split()[0] == name), None)
        assert row is not None, f"{name} not listed:\n{text}"
        assert f"-> {spec.command} on /{name}/command" in row, row
        for i in spec.inputs:
            assert f"{i.signal}[k-{i.lag}]" in row if i.lag else f"{i.signal}[k]" in row, row
    for name, body in shipped.items():
        row = next((ln for ln in lines if ln.split() and ln.split()[0] == name), None)
        assert row is not None, f"set {name} not listed:\n{text}"
        assert " + ".join(body["controllers"]) in row and str(sets_file) in row, row


# 5. bad declarations --------------------------------------------------------------------------

SCHEMA = Schema("bad", "a test declaration", (
    Param("sample_time_s", "float", 50e-6, "s", "base sample period", min=1e-6, max=1e-3),))


def bad_spec(name="bad", inputs=(Input("base_accel_meas"),), command="u_bad"):
    return ControllerSpec(name, "a test declaration", dataclasses.replace(SCHEMA, node=name), tuple(inputs), command,
                          make_core=lambda params: None)


def _refusal(spec) -> str:
    from hdd_common.registry import registered
    from hdd_common.wiring import check_specs
    with pytest.raises(ConfigError) as err:
        check_specs({**registered(), spec.name: spec})
    return str(err.value)


def test_a_good_declaration_passes():
    from hdd_common.registry import registered
    from hdd_common.wiring import check_specs
    check_specs({**registered(), "bad": bad_spec(inputs=(Input("pes_adc"), Input("u_servo", 1), Input("dac_v", 1)))})


@pytest.mark.parametrize("spec, fix", [
    (bad_spec(inputs=(Input("head_velocity"),)), ["reads 'head_velocity', which is no readable signal",
                                                 "readable: ", "pes_adc (lag >= 0)", "u_servo (lag >= 1)"]),
    (bad_spec(inputs=(Input("u_servo", 0),)), ["reads 'u_servo' with lag 0", "use lag >= 1"]),
    (bad_spec(inputs=(Input("dac_v"),)), ["reads 'dac_v' with lag 0", "use lag >= 1"]),
    (bad_spec(inputs=(Input("table_accel"),)), ["reads 'table_accel', which is no readable signal"]),
    (bad_spec(command="pes"), ["command signal 'pes' is already", "choose another name (e.g. u_bad)"]),
    (bad_spec(command="u_servo"), ["command signal 'u_servo' is already servo's", "choose another name"]),
    (bad_spec(name="drive_plant"), ["the name must be an identifier and not one of",
                                    "shaker, drive_plant, accel_pair, bench"]),
    (bad_spec(name="bench"), ["the name must be an identifier and not one of"]),
    (bad_spec(inputs=(Input("u_bad", 1),)), ["reads its own command; keep that in the core's state"]),
], ids=["unknown-signal", "u_servo-lag-0", "dac_v-lag-0", "hidden-excitation", "command-is-pes",
        "command-is-u_servo", "name-drive_plant", "name-bench", "own-command"])
def test_a_bad_declaration_is_refused_naming_the_controller_and_the_fix(spec, fix):
    msg = _refusal(spec)
    assert f"controller {spec.name!r}" in msg, msg
    for phrase in fix:
        assert phrase in msg, f"{phrase!r} not in: {msg}"


def test_a_set_whose_controller_reads_a_command_nobody_in_it_publishes_is_refused():
    from hdd_common.controller import ControllerSpec, Input
    from hdd_common.params import ConfigError, Param, Schema
    from hdd_common.registry import registered
    from hdd_common.wiring import check_run
    known = dict(registered())
    x = ControllerSpec("x", "reads the IIR's command", Schema("x", "x", (Param("sample_time_s", "float", 50e-6, "s", "Ts"),)),
                       (Input("u_iir", 1),), "u_x", make_core=lambda p: None)
    known["x"] = x
    with pytest.raises(ConfigError, match=r"x reads 'u_iir' \(published by iir_ff, not in this set\); add its controller"):
        check_run({"servo": known["servo"], "x": x}, known, "campaign c.yaml: set mine")
