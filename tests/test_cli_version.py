"""`knee-ctl --version` prints the installed version, which is pyproject.toml's."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from importlib.metadata import version
from pathlib import Path

import knee_ctl

ROOT = Path(__file__).resolve().parent.parent


def _declared() -> str:
    v = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]
    assert isinstance(v, str)
    return v


def test_version_is_pyprojects() -> None:
    # A stale install (pyproject bumped, package not reinstalled) fails here.
    assert knee_ctl.__version__ == version("knee-ctl") == _declared()


def test_version_command_prints_it() -> None:
    r = subprocess.run([sys.executable, "-m", "knee_ctl.cli.main", "--version"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stdout == f"knee-ctl {_declared()}\n"
