"""The colcon workflow works: ``colcon build`` of src/ into a fresh workspace, then the installed
``hdd-bench`` runs from a folder outside the checkout and reads the installed config
(share/hdd_bench/config) -- and the order in which the bench looks for its config folder."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hdd_bench.core.files import campaign_file, locate_config
from hdd_common.params import ConfigError

ROOT = Path(__file__).resolve().parents[1]
COLCON = Path(sys.executable).parent / "colcon"
PACKAGES = ("hdd_common", "hdd_plant", "hdd_controllers", "hdd_shaker", "hdd_bench")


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
    """A colcon build of src/ (no --symlink-install: a copy, so the test proves the install alone
    is enough) into a fresh folder, and the environment its install/setup.sh gives."""
    if not COLCON.exists():
        pytest.fail(f"{COLCON} missing: colcon-core and colcon-ros are in requirements.lock; run scripts/ensure-venv")
    ws = tmp_path_factory.mktemp("ws")
    t0 = time.perf_counter()
    r = subprocess.run([str(COLCON), "--log-base", str(ws / "log"), "build", "--base-paths", str(ROOT / "src"),
                        "--build-base", str(ws / "build"), "--install-base", str(ws / "install")],
                       cwd=ws, capture_output=True, text=True, timeout=300, env=_clean_env())
    build_s = time.perf_counter() - t0
    assert r.returncode == 0, f"colcon build failed:\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
    print(f"colcon build of {len(PACKAGES)} packages: {build_s:.1f} s")
    yield ws, _sourced_env(ws / "install")


def _clean_env() -> dict[str, str]:
    """This environment less what would point the bench back at the checkout."""
    env = dict(os.environ)
    for name in ("HDD_BENCH_CONFIG", "PYTHONPATH", "AMENT_PREFIX_PATH", "COLCON_PREFIX_PATH"):
        env.pop(name, None)
    return env


def _sourced_env(install: Path) -> dict[str, str]:
    """The environment after ``. install/setup.sh`` (what a user does), plus the bench's
    executables first in PATH: ament_python installs them to lib/<package>, which setup.sh does
    not put on PATH (ros2 run would find them there)."""
    r = subprocess.run(["sh", "-c", f'. "{install}/setup.sh" && env -0'], capture_output=True, text=True,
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
