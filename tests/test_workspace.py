"""The colcon workflow works: ``colcon build`` of src/ and examples/ into a fresh workspace, then the
installed ``hdd-bench`` runs from a folder outside the checkout, in every mode, and reads the installed
config (share/hdd_bench/config) -- and the order in which the bench looks for its config folder;
rosdep resolves every package.xml key through config/rosdep; every console script answers --help."""
from __future__ import annotations

import ast
import importlib.metadata
import json
import os
import re
import shutil
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from packaging.requirements import Requirement

from hdd_bench.core.files import campaign_file, locate_config
from hdd_common.params import ConfigError

ROOT = Path(__file__).resolve().parents[1]
COLCON = Path(sys.executable).parent / "colcon"
PACKAGES = ("hdd_common", "hdd_plant", "hdd_controllers", "hdd_shaker", "hdd_bench")
EXAMPLES = ("compensated_ff", "peak_filter")         # examples/<name>: plugin packages in the same workspace
ROSDEP = Path(sys.executable).parent / "rosdep"


# 1. the config folder's order -------------------------------------------------------------------

def fake_prefix(base: Path, with_config: bool = True) -> Path:
    """An ament prefix holding hdd_bench: the index marker and (optionally) share/hdd_bench/config."""
    marker = base / "share" / "ament_index" / "resource_index" / "packages" / "hdd_bench"
    marker.parent.mkdir(parents=True)
    marker.write_text("")
    (base / "share" / "hdd_bench").mkdir()
    if with_config:
        (base / "share" / "hdd_bench" / "config" / "drives").mkdir(parents=True)
    return base


def outside_module(tmp_path: Path) -> Path:
    """Where files.py would be in an installed copy (no checkout above it)."""
    return tmp_path / "site-packages" / "hdd_bench" / "core" / "files.py"


def test_the_environment_variable_wins(tmp_path, monkeypatch):
    mine = tmp_path / "mine"
    mine.mkdir()
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(fake_prefix(tmp_path / "prefix")))
    monkeypatch.setenv("HDD_BENCH_CONFIG", str(mine))
    where = locate_config()
    assert (where.path, where.found_by) == (mine, "HDD_BENCH_CONFIG")


def test_an_environment_variable_naming_no_folder_is_an_error_not_a_fallback(tmp_path, monkeypatch):
    monkeypatch.setenv("HDD_BENCH_CONFIG", str(tmp_path / "typo"))
    with pytest.raises(ConfigError, match=r"HDD_BENCH_CONFIG=.*typo: no such folder; point it at .* or unset it"):
        locate_config()


def test_then_the_checkout_this_code_runs_from(tmp_path, monkeypatch):
    monkeypatch.delenv("HDD_BENCH_CONFIG", raising=False)
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(fake_prefix(tmp_path / "prefix")))
    where = locate_config()
    assert (where.path, where.found_by) == (ROOT / "config", "checkout")


def test_then_the_installed_share_folder(tmp_path, monkeypatch):
    monkeypatch.delenv("HDD_BENCH_CONFIG", raising=False)
    empty = tmp_path / "other_prefix"          # a prefix without hdd_bench is skipped
    empty.mkdir()
    prefix = fake_prefix(tmp_path / "prefix")
    monkeypatch.setenv("AMENT_PREFIX_PATH", os.pathsep.join([str(empty), str(prefix)]))
    where = locate_config(outside_module(tmp_path))
    assert (where.path, where.found_by) == (prefix / "share" / "hdd_bench" / "config", "share")
    assert "does not run from one" in where.looked_at[1]


@pytest.mark.parametrize("prefix", ["unset", "without-hdd_bench", "without-config"])
def test_no_config_folder_is_an_error_naming_where_it_looked_and_the_fix(tmp_path, monkeypatch, prefix):
    monkeypatch.delenv("HDD_BENCH_CONFIG", raising=False)
    if prefix == "unset":
        monkeypatch.delenv("AMENT_PREFIX_PATH", raising=False)
    elif prefix == "without-hdd_bench":
        monkeypatch.setenv("AMENT_PREFIX_PATH", str(tmp_path))
    else:
        monkeypatch.setenv("AMENT_PREFIX_PATH", str(fake_prefix(tmp_path / "prefix", with_config=False)))
    with pytest.raises(ConfigError) as err:
        locate_config(outside_module(tmp_path))
    msg = str(err.value)
    for phrase in ("no config folder found", "HDD_BENCH_CONFIG (not set)", "the checkout:",
                   "the installed share folder:", "Fix: set HDD_BENCH_CONFIG", "install's setup.sh"):
        assert phrase in msg, msg
    if prefix == "without-config":
        assert "share/hdd_bench/config (missing)" in msg, msg


def test_a_bare_campaign_name_is_looked_up_in_the_config_folder(tmp_path, monkeypatch):
    monkeypatch.delenv("HDD_BENCH_CONFIG", raising=False)
    monkeypatch.chdir(tmp_path)
    assert campaign_file("paper") == ROOT / "config" / "campaigns" / "paper.yaml"
    # a path stays what it was, found or not (the campaign loader reports a missing one)
    assert campaign_file("config/campaigns/paper.yaml") == Path("config/campaigns/paper.yaml")
    assert campaign_file("mine.yaml") == Path("mine.yaml")
    (tmp_path / "paper").write_text("runs: []\n")          # a file of that name here wins
    assert campaign_file("paper") == Path("paper")
    with pytest.raises(ConfigError, match=r"campaign 'nope': no such file here, nor .*nope\.yaml; .* paper"):
        campaign_file("nope")


# 2. colcon build, then the installed bench from outside the checkout ----------------------------

@pytest.fixture(scope="module")
def workspace(tmp_path_factory):
    """A colcon build of src/ and the example plugins (no --symlink-install: a copy, so the test
    proves the install alone is enough) into a fresh folder, and the environment its
    install/setup.sh gives."""
    if not COLCON.exists():
        pytest.fail(f"{COLCON} missing: colcon-core and colcon-ros are in requirements.lock; run scripts/ensure-venv")
    ws = tmp_path_factory.mktemp("ws")
    t0 = time.perf_counter()
    r = subprocess.run([str(COLCON), "--log-base", str(ws / "log"), "build", "--base-paths", str(ROOT / "src"),
                        *(str(ROOT / "examples" / name) for name in EXAMPLES),
                        "--build-base", str(ws / "build"), "--install-base", str(ws / "install")],
                       cwd=ws, capture_output=True, text=True, timeout=300, env=_clean_env())
    build_s = time.perf_counter() - t0
    assert r.returncode == 0, f"colcon build failed:\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
    print(f"colcon build of {len(PACKAGES) + len(EXAMPLES)} packages: {build_s:.1f} s")
    yield ws, _sourced_env(ws / "install")


def _clean_env() -> dict[str, str]:
    """This environment less what would point the bench back at the checkout."""
    env = dict(os.environ)
    for name in ("HDD_BENCH_CONFIG", "PYTHONPATH", "AMENT_PREFIX_PATH", "COLCON_PREFIX_PATH"):
        env.pop(name, None)
    return env


def _sourced_env(install: Path, shell: str = "sh") -> dict[str, str]:
    """The environment after ``. install/setup.sh`` (what a user does; ``shell="bash"``: ``source
    install/setup.bash``), plus the bench's executables first in PATH: ament_python installs them
    to lib/<package>, which setup.sh does not put on PATH (ros2 run would find them there)."""
    script = {"sh": "setup.sh", "bash": "setup.bash"}[shell]
    r = subprocess.run([shell, "-c", f'. "{install}/{script}" && env -0'], capture_output=True, text=True,
                       env=_clean_env(), timeout=60, check=True)
    env = dict(item.split("=", 1) for item in r.stdout.split("\0") if "=" in item)
    bins = [str(install / pkg / "lib" / pkg) for pkg in PACKAGES]
    env["PATH"] = os.pathsep.join(bins + [env.get("PATH", "")])
    return env


def _installed(ws: Path, env: dict, *args: str, cwd: Path) -> subprocess.CompletedProcess:
    exe = shutil.which(args[0], path=env["PATH"])
    assert exe and Path(exe).is_relative_to(ws / "install"), f"{args[0]} resolves to {exe}, not the install"
    return subprocess.run([exe, *args[1:]], cwd=cwd, env=env, capture_output=True, text=True, timeout=300)


def test_setup_sh_puts_the_install_on_the_paths(workspace):
    ws, env = workspace
    install = ws / "install"
    for pkg in PACKAGES:
        assert str(install / pkg) in env["AMENT_PREFIX_PATH"].split(os.pathsep), pkg
        assert any(Path(p).is_relative_to(install / pkg) for p in env["PYTHONPATH"].split(os.pathsep)), pkg
    for exe in ("hdd_bench/hdd-bench", "hdd_bench/hdd-launch", "hdd_bench/bench_node",
                "hdd_plant/drive_plant_node", "hdd_plant/accel_pair_node", "hdd_shaker/shaker_node",
                "hdd_common/controller_node", "hdd_controllers/servo_node"):
        assert os.access(install / exe.split("/")[0] / "lib" / exe, os.X_OK), exe
    # every file of config/ is installed (the glob in hdd_bench's setup.py)
    shipped = sorted(p.relative_to(ROOT / "config") for p in (ROOT / "config").rglob("*") if p.is_file())
    share = install / "hdd_bench" / "share" / "hdd_bench" / "config"
    assert sorted(p.relative_to(share) for p in share.rglob("*") if p.is_file()) == shipped


def test_the_installed_bench_runs_from_outside_the_checkout(workspace, tmp_path):
    from hdd_bench.bags.reader import read_run_bag
    ws, env = workspace
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    # the installed copy is what runs, and it reads the installed config
    r = _installed(ws, env, "hdd-bench", "config", "--json", cwd=elsewhere)
    assert r.returncode == 0, r.stderr[-2000:]
    where = json.loads(r.stdout)
    site = ws / "install" / "hdd_bench" / "lib"
    assert where["found_by"] == "share", where
    assert Path(where["config"]) == ws / "install" / "hdd_bench" / "share" / "hdd_bench" / "config", where
    assert Path(where["hdd_bench"]).is_relative_to(site), where

    out = tmp_path / "bags"
    r = _installed(ws, env, "hdd-bench", "run", "--profile", "sine100", "--controllers", "fb", "--duration", "0.05",
                   "--set", "bench.settle_s=0", "--out", str(out), "--json", cwd=elsewhere)
    assert r.returncode == 0, r.stderr[-3000:]
    metrics = json.loads(r.stdout[r.stdout.index("{"):])
    assert metrics["status"] == "ok", metrics
    bag = read_run_bag(out / "sine100_fb")
    assert bag.status["status"] == "ok" and bag.status["samples"] == 1000, bag.status   # 0.05 s at 20 kHz
    assert bag.signal("pes").size == 1000
    # the run's controller set came from the installed config, not the checkout's
    assert Path(bag.config["controller_set_source"]) == Path(where["config"]) / "controller_sets.yaml"

    # the other console scripts start from there too
    r = _installed(ws, env, "hdd-launch", "--help", cwd=elsewhere)
    assert r.returncode == 0 and "usage: hdd-launch" in r.stdout, r.stderr[-2000:]


# 3. setup.bash, the example plugins, and --mode processes from the install ---------------------

def test_setup_bash_puts_every_package_on_the_paths(workspace):
    ws, _ = workspace
    install = ws / "install"
    assert (install / "setup.sh").is_file() and (install / "setup.bash").is_file(), "colcon-bash is in requirements.lock"
    env = _sourced_env(install, shell="bash")
    for pkg in PACKAGES + EXAMPLES:
        assert str(install / pkg) in env["AMENT_PREFIX_PATH"].split(os.pathsep), pkg
        assert any(Path(p).is_relative_to(install / pkg) for p in env["PYTHONPATH"].split(os.pathsep)), pkg
    # the packages a sourced bash imports are the install's, the example plugins included
    code = ("import json, hdd_bench, hdd_common, compensated_ff, peak_filter\n"
            "from hdd_common.registry import registered\n"
            "specs = registered()\n"
            "print(json.dumps({'files': [m.__file__ for m in (hdd_bench, hdd_common, compensated_ff, peak_filter)],"
            " 'plugins': sorted(specs)}))")
    r = subprocess.run([sys.executable, "-c", code], env=env, cwd=ws, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    got = json.loads(r.stdout.strip().splitlines()[-1])
    assert all(Path(f).is_relative_to(install) for f in got["files"]), got
    assert {"comp_ff", "peak_filter"} <= set(got["plugins"]), got
    for name in EXAMPLES:       # what makes them ament packages: the index marker and package.xml
        assert (install / name / "share" / "ament_index" / "resource_index" / "packages" / name).is_file()
        assert (install / name / "share" / name / "package.xml").is_file()


def test_processes_mode_from_the_install_runs_the_installed_node_executables(workspace, tmp_path):
    from hdd_bench.bags.reader import read_run_bag
    ws, env = workspace
    install = ws / "install"
    # the commands the bench starts its node processes with, in the sourced environment
    code = ("import json\nfrom hdd_bench.run.graph.processes import node_command\n"
            "print(json.dumps({n: node_command(n) for n in ('shaker', 'drive_plant', 'accel_pair', 'servo')}))")
    r = subprocess.run([sys.executable, "-c", code], env=env, cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    assert json.loads(r.stdout.strip().splitlines()[-1]) == {
        "shaker": [str(install / "hdd_shaker" / "lib" / "hdd_shaker" / "shaker_node")],
        "drive_plant": [str(install / "hdd_plant" / "lib" / "hdd_plant" / "drive_plant_node")],
        "accel_pair": [str(install / "hdd_plant" / "lib" / "hdd_plant" / "accel_pair_node")],
        "servo": [str(install / "hdd_common" / "lib" / "hdd_common" / "controller_node"), "servo"]}

    run = ("run", "--profile", "sine100", "--controllers", "fb", "--duration", "0.05", "--set", "bench.settle_s=0",
           "--json")
    bags = {}
    for mode in ("processes", "direct"):
        r = _installed(ws, env, "hdd-bench", *run, "--mode", mode, "--out", str(tmp_path / mode), cwd=tmp_path)
        assert r.returncode == 0, r.stderr[-3000:]
        bags[mode] = read_run_bag(tmp_path / mode / "sine100_fb")
        assert bags[mode].status["status"] == "ok" and bags[mode].status["samples"] == 1000, bags[mode].status
    # the node processes compute what the fused loop does, sample for sample
    assert (bags["processes"].signal("pes") == bags["direct"].signal("pes")).all()
    assert sorted(p.name for p in (tmp_path / "processes" / "logs").iterdir()) == \
        ["accel_pair.log", "drive_plant.log", "servo.log", "shaker.log"]


# 4. every console script answers --help without starting rclpy ---------------------------------

def setup_keyword(setup_py: Path, name: str):
    """The literal value of keyword ``name`` of the ``setup()`` call in ``setup_py`` (None if absent)."""
    for node in ast.walk(ast.parse(setup_py.read_text())):
        if isinstance(node, ast.keyword) and node.arg == name:
            return ast.literal_eval(node.value)
    return None


def console_scripts() -> list[str]:
    """The console scripts of src/*/setup.py, read from their ``entry_points``."""
    return [s.split("=")[0].strip() for setup_py in sorted((ROOT / "src").glob("*/setup.py"))
            for s in (setup_keyword(setup_py, "entry_points") or {}).get("console_scripts", [])]


def test_the_console_scripts_are_the_ones_expected():
    assert sorted(console_scripts()) == sorted([
        "hdd-bench", "hdd-launch", "bench_node", "controller_node", "drive_plant_node", "accel_pair_node",
        "shaker_node", "servo_node", "iir_ff_node", "fxlms_ff_node", "disturbance_observer_node"])


@pytest.mark.parametrize("name", console_scripts())
def test_every_console_script_answers_help(name):
    exe = Path(sys.executable).parent / name
    assert exe.is_file(), f"{exe} missing: run scripts/ensure-venv"
    # a domain id rcl refuses: rclpy.init would fail (exit 2), so exit 0 means it never started
    env = {**_clean_env(), "ROS_DOMAIN_ID": "not-a-number"}
    r = subprocess.run([str(exe), "--help"], env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, (r.stdout[-1000:], r.stderr[-2000:])
    assert r.stdout.startswith(f"usage: {name} "), r.stdout[:300]
    if name.endswith("_node"):
        assert "--ros-args" in r.stdout and "Parameters:" in r.stdout, r.stdout
        named = re.findall(r"config/params/(\w+)\.yaml", r.stdout)
        if name not in ("bench_node", "controller_node"):      # a sample node: its own parameter file
            assert named and all((ROOT / "config" / "params" / f"{n}.yaml").is_file() for n in named), named


def test_a_node_without_help_does_start_rclpy_so_the_test_above_means_something():
    env = {**_clean_env(), "ROS_DOMAIN_ID": "not-a-number"}
    r = subprocess.run([str(Path(sys.executable).parent / "shaker_node")], env=env, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 2 and "ROS_DOMAIN_ID" in r.stderr, r.stderr[-2000:]


def test_controller_node_help_names_the_controller():
    r = subprocess.run([str(Path(sys.executable).parent / "controller_node"), "fxlms_ff", "--help"], env=_clean_env(),
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "fxlms_ff:" in r.stdout and "config/params/fxlms_ff.yaml" in r.stdout, r.stdout


# 5. rosdep resolves every package.xml key through the repository's rosdep files ------------------

ROSDEP_FILES = ("hdd_bench.yaml", "ros_wheels.yaml")


def package_xml_keys() -> dict[str, set[str]]:
    """Every dependency key of every package.xml of the workspace (src/ and examples/), by package."""
    keys = {}
    for xml in sorted([*ROOT.glob("src/*/package.xml"), *ROOT.glob("examples/*/package.xml")]):
        root = ET.parse(xml).getroot()
        keys[root.findtext("name")] = {e.text.strip() for e in root.iter() if e.tag.endswith("depend") and e.text}
    return keys


@pytest.fixture(scope="module")
def rosdep(tmp_path_factory):
    """``rosdep`` with only this repository's sources (a sources.list.d of one list file naming
    config/rosdep/*.yaml) and an empty ROS distribution index: offline, and nothing of the machine's."""
    if not ROSDEP.exists():
        pytest.fail(f"{ROSDEP} missing: rosdep is in requirements.lock; run scripts/ensure-venv")
    base = tmp_path_factory.mktemp("rosdep")
    (base / "sources.list.d").mkdir()
    (base / "sources.list.d" / "50-hdd-bench.list").write_text(
        "".join(f"yaml {(ROOT / 'config' / 'rosdep' / name).as_uri()}\n" for name in ROSDEP_FILES))
    (base / "index-v4.yaml").write_text("%YAML 1.1\n---\ndistributions: {}\ntype: index\nversion: 4\n")
    env = {**_clean_env(), "ROSDEP_SOURCE_PATH": str(base / "sources.list.d"), "ROS_HOME": str(base / "ros_home"),
           "ROSDISTRO_INDEX_URL": (base / "index-v4.yaml").as_uri(), "ROS_PYTHON_VERSION": "3",
           "PATH": os.pathsep.join([str(Path(sys.executable).parent), os.environ.get("PATH", "")])}   # its pip: ours
    env.pop("ROS_DISTRO", None)
    r = subprocess.run([str(ROSDEP), "update"], env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]

    def call(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run([str(ROSDEP), *args], env=env, cwd=ROOT, capture_output=True, text=True, timeout=120)
    return call


def test_rosdep_sees_every_key_of_the_manifests(rosdep):
    keys = package_xml_keys()
    outside = set().union(*keys.values()) - set(keys)        # the workspace's own packages are not rosdep keys
    r = rosdep("keys", "--from-paths", "src", "examples", "--ignore-src")
    assert r.returncode == 0, r.stderr[-2000:]
    assert set(r.stdout.split()) == outside


def test_every_key_resolves_to_an_installed_pip_distribution(rosdep):
    keys = package_xml_keys()
    outside = sorted(set().union(*keys.values()) - set(keys))
    r = rosdep("resolve", *outside, "--os=ubuntu:noble")
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    resolved = dict(re.findall(r"#ROSDEP\[(\S+)\]\n#pip\n(.+)", r.stdout))
    assert sorted(resolved) == outside, r.stdout
    for key, pips in resolved.items():       # a name that is no distribution here is a typo in the YAML
        for pip in pips.split():
            assert importlib.metadata.distribution(pip), (key, pip)
    # the Python keys name what setup.py's install_requires name
    for pkg in PACKAGES:
        wanted = {Requirement(req).name.lower() for req in setup_keyword(ROOT / "src" / pkg / "setup.py", "install_requires")}
        wanted -= {"setuptools", *PACKAGES}
        named = {pip.lower() for key in keys[pkg] if key in resolved for pip in resolved[key].split()}
        assert wanted <= named, (pkg, wanted - named)


def test_rosdep_check_finds_every_dependency_installed_here(rosdep):
    r = rosdep("check", "--from-paths", "src", "examples", "--ignore-src", "--os=ubuntu:noble")
    assert r.returncode == 0 and "All system dependencies have been satisfied" in r.stdout, r.stdout + r.stderr
