"""Every package declares what it imports: each third-party module a package's code imports is
named by its setup.py ``install_requires`` (pip, ensure-venv) and by its package.xml
``exec_depend`` (rosdep, a ROS workspace), so neither install finds a module missing at run time."""
from __future__ import annotations

import ast
import re
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("hdd_common", "hdd_plant", "hdd_controllers", "hdd_shaker", "hdd_bench")

# imported module (the longest matching dotted prefix wins) -> (what setup.py install_requires
# names, or None where ROS provides it outside pip's metadata; the package.xml keys).  A module
# missing here fails the test: add it with both names, then declare it.
DISTRIBUTIONS: dict[str, tuple[str | None, tuple[str, ...]]] = {
    "numpy": ("numpy", ("python3-numpy",)),
    "scipy": ("scipy", ("python3-scipy",)),
    "numba": ("numba", ("python3-numba",)),
    "llvmlite": ("llvmlite", ("python3-llvmlite",)),
    "yaml": ("PyYAML", ("python3-yaml",)),
    "matplotlib": ("matplotlib", ("python3-matplotlib",)),
    "rosbags": ("rosbags", ("python3-rosbags-pip",)),
    "mcap": ("mcap", ("python3-mcap-pip",)),
    "lz4": ("lz4", ("python3-lz4",)),
    "zstandard": ("zstandard", ("python3-zstandard",)),
    "control": ("control", ("python3-control-pip",)),
    "markdown_it": ("markdown-it-py", ("python3-markdown-it",)),
    "dask": ("dask", ("python3-dask",)),
    "websockets": ("websockets", ("python3-websockets",)),
    "fsspec": ("fsspec", ("python3-fsspec",)),
    "dask.distributed": ("dask[distributed]", ("python3-dask", "python3-distributed")),
    **{ros: (None, (ros,)) for ros in (
        "rclpy", "ament_index_python", "std_msgs", "geometry_msgs", "sensor_msgs", "rosgraph_msgs",
        "lifecycle_msgs", "rcl_interfaces", "builtin_interfaces")},
    **{pkg: (pkg, (pkg,)) for pkg in PACKAGES},
}


def imported_modules(package_dir: Path, name: str) -> dict[str, str]:
    """Outside module -> first ``file:line`` importing it, over the package's .py files (imports
    inside functions too, and ``importlib.import_module("literal")``)."""
    found: dict[str, str] = {}
    for path in sorted((package_dir / name).rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            for module in _modules_of(node):
                top = module.split(".")[0]
                if top != name and top not in sys.stdlib_module_names:
                    found.setdefault(module, f"{path.relative_to(package_dir)}:{node.lineno}")
    return found


def _modules_of(node: ast.AST) -> list[str]:
    if isinstance(node, ast.Import):
        return [a.name for a in node.names]
    if isinstance(node, ast.ImportFrom):
        return [node.module] if node.module and not node.level else []
    if isinstance(node, ast.Call) and getattr(node.func, "attr", getattr(node.func, "id", "")) == "import_module" \
            and node.args and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str):
        return [node.args[0].value]
    return []


def distribution(module: str) -> tuple[str | None, tuple[str, ...]] | None:
    """The table's entry for ``module``: its longest listed dotted prefix."""
    parts = module.split(".")
    for i in range(len(parts), 0, -1):
        entry = DISTRIBUTIONS.get(".".join(parts[:i]))
        if entry:
            return entry
    return None


def install_requires(setup_py: Path) -> list[Requirement]:
    """The literal ``install_requires`` list of the ``setup()`` call in ``setup_py``."""
    for node in ast.walk(ast.parse(setup_py.read_text(), filename=str(setup_py))):
        if isinstance(node, ast.Call) and getattr(node.func, "id", "") == "setup":
            for kw in node.keywords:
                if kw.arg == "install_requires":
                    return [Requirement(r) for r in ast.literal_eval(kw.value)]
    return []


def exec_depends(package_xml: Path) -> set[str]:
    """The package.xml keys a run needs: exec_depend and depend (format 3: build and exec)."""
    root = ET.parse(package_xml).getroot()
    return {e.text.strip() for tag in ("exec_depend", "depend") for e in root.iter(tag) if e.text}


def _pip_declared(wanted: str, declared: list[Requirement]) -> bool:
    want = Requirement(wanted)
    return any(canonicalize_name(r.name) == canonicalize_name(want.name) and want.extras <= r.extras
               for r in declared)


def undeclared(package_dir: Path, name: str) -> list[str]:
    """One line per import that the package's setup.py or package.xml does not declare, with the fix."""
    requires, depends = install_requires(package_dir / "setup.py"), exec_depends(package_dir / "package.xml")
    problems = []
    for module, where in sorted(imported_modules(package_dir, name).items()):
        entry = distribution(module)
        if entry is None:
            problems.append(f"{name}: {where} imports {module}, which tests/test_dependencies.py DISTRIBUTIONS "
                            "does not know; add its pip and package.xml names there and declare both")
            continue
        pip, keys = entry
        if pip and not _pip_declared(pip, requires):
            problems.append(f"{name}: {where} imports {module}; add {pip!r} to install_requires in setup.py")
        for key in keys:
            if key not in depends:
                problems.append(f"{name}: {where} imports {module}; add <exec_depend>{key}</exec_depend> "
                                "to package.xml")
    return problems


@pytest.mark.parametrize("name", PACKAGES)
def test_every_import_is_declared(name):
    problems = undeclared(ROOT / "src" / name, name)
    assert not problems, "undeclared dependencies:\n  " + "\n  ".join(problems)


def test_the_scan_sees_imports_inside_functions_and_submodules():
    found = imported_modules(ROOT / "src" / "hdd_bench", "hdd_bench")
    assert {"dask.distributed", "lz4.frame", "zstandard", "rosbags.rosbag2", "sensor_msgs.msg"} <= set(found), found
    assert "numba" in imported_modules(ROOT / "src" / "hdd_common", "hdd_common")


def _package(tmp_path: Path, code: str, requires: list[str], depends: list[str]) -> Path:
    """A minimal ament_python package ``demo`` in tmp_path."""
    (tmp_path / "demo").mkdir()
    (tmp_path / "demo" / "__init__.py").write_text(code)
    (tmp_path / "setup.py").write_text(f"from setuptools import setup\nsetup(name='demo', install_requires={requires!r})\n")
    (tmp_path / "package.xml").write_text(
        "<package format='3'><name>demo</name>"
        + "".join(f"<exec_depend>{d}</exec_depend>" for d in depends) + "</package>")
    return tmp_path


@pytest.mark.parametrize("code, requires, depends, fix", [
    ("import numba\n", [], ["python3-numba"], "add 'numba' to install_requires"),
    ("def f():\n    import numba\n", ["numba"], [], "add <exec_depend>python3-numba</exec_depend>"),
    ("from dask.distributed import Client\n", ["dask"], ["python3-dask", "python3-distributed"],
     "add 'dask[distributed]' to install_requires"),
    ("import sensor_msgs.msg\n", [], [], "add <exec_depend>sensor_msgs</exec_depend>"),
    ("import requests\n", ["requests"], [], "DISTRIBUTIONS does not know"),
], ids=["pip", "package.xml", "extra", "ros", "unknown"])
def test_an_undeclared_import_is_found_with_the_fix(tmp_path, code, requires, depends, fix):
    problems = undeclared(_package(tmp_path, code, requires, depends), "demo")
    assert len(problems) == 1 and fix in problems[0], problems
    assert re.search(r"demo/__init__\.py:\d+ imports", problems[0]), problems


def test_a_declared_import_passes(tmp_path):
    pkg = _package(tmp_path, "import yaml\nimport rclpy\n", ["PyYAML>=6"], ["python3-yaml", "rclpy"])
    assert undeclared(pkg, "demo") == []
