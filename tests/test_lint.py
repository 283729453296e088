"""The repository passes its linter: ``ruff check`` with ruff.toml (pyflakes, pycodestyle's errors
and warnings, isort's import order) finds nothing."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# ruff is pinned in requirements.lock and installed into the venv that runs the tests
RUFF = Path(sys.executable).with_name("ruff")


def test_ruff_finds_nothing():
    assert RUFF.is_file(), f"{RUFF} missing: ruff is in requirements.lock; run scripts/ensure-venv"
    done = subprocess.run([str(RUFF), "check", "--no-cache", "."], cwd=ROOT, capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, f"ruff check . (exit {done.returncode}):\n{done.stdout}{done.stderr}"
