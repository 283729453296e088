"""hdd_bench's folders are its layers: each subpackage imports only the layers below it (a function's
own imports included), names its public parts in ``__all__``, and no module takes another's
private name.  The order, bottom to top, is the one docs/architecture.md draws."""
import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "src" / "hdd_bench" / "hdd_bench"
LAYERS = ["core", "bags", "analysis", "run", "plans", "studies", "reports", "campaigns", "perf", "cli"]
TOP = {"api": len(LAYERS)}        # the Python API sits beside the command line, over everything
BASE = {"__init__", "_exports"}   # the package's version and the layers' lazy exports: below every layer


def layer_of(module: str) -> int | None:
    """The rank of ``hdd_bench.<layer>...`` (None: not a module of hdd_bench's layers)."""
    parts = module.split(".")
    if parts[0] != "hdd_bench":
        return None
    if len(parts) == 1 or parts[1] in BASE:
        return -1
    if parts[1] in TOP:
        return TOP[parts[1]]
    return LAYERS.index(parts[1]) if parts[1] in LAYERS else None


def modules():
    for path in sorted(PKG.rglob("*.py")):
        rel = path.relative_to(PKG.parent).with_suffix("")
        parts = [p for p in rel.parts if p != "__init__"]
        yield ".".join(parts), path


def imports(path: Path, module: str):
    """``(imported module, names)`` of every import in the file, relative ones resolved."""
    package = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield a.name, []
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([base] if base else []))
            yield base, [a.name for a in node.names]


def test_every_module_lives_in_a_layer():
    stray = [m for m, _ in modules() if layer_of(m) is None]
    assert not stray, f"modules outside the layers {LAYERS}: {stray}"


def test_each_layer_imports_only_the_layers_below_it():
    upward = []
    for module, path in modules():
        mine = layer_of(module)
        for target, _ in imports(path, module):
            theirs = layer_of(target)
            if theirs is not None and theirs > mine:
                upward.append(f"{module} ({LAYERS[mine] if 0 <= mine < len(LAYERS) else 'base'}) imports {target}")
    assert not upward, "imports from a layer above:\n" + "\n".join(upward)


@pytest.mark.parametrize("layer", LAYERS)
def test_each_layer_names_its_public_parts(layer):
    import importlib
    package = importlib.import_module(f"hdd_bench.{layer}")
    assert isinstance(package.__all__, list) and package.__all__, layer
    for name in package.__all__:
        assert getattr(package, name) is not None, f"hdd_bench.{layer}.{name}"


def test_no_module_imports_another_modules_private_name():
    taken = []
    for module, path in modules():
        for target, names in imports(path, module):
            if target.startswith("hdd_bench") and target != module:
                taken += [f"{module} imports {target}.{n}" for n in names if n.startswith("_") and n != "__version__"]
    assert not taken, "\n".join(taken)


@pytest.mark.parametrize("layer", LAYERS)
def test_no_layer_exports_a_name_that_is_also_one_of_its_modules(layer):
    """Importing a module sets the package's attribute of that name to the module, which would
    replace an exported function of the same name the first time anything imports the module."""
    import importlib
    package = importlib.import_module(f"hdd_bench.{layer}")
    modules = {p.stem for p in (PKG / layer).glob("*.py")} | {p.name for p in (PKG / layer).iterdir() if p.is_dir()}
    assert not set(package.__all__) & modules, f"hdd_bench.{layer} exports module names: {set(package.__all__) & modules}"
