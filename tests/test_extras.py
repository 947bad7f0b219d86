"""A headless install: the run, the sim and their folders need no extra; a command that needs
one names it; pyproject.toml's metadata says what the code imports."""

from __future__ import annotations

import json
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from knee_ctl.extras import MODULE_EXTRA

ROOT = Path(__file__).resolve().parent.parent
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]


def _without(modules: list[str], argv: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    """The command line as an install without `modules` runs it (each import of them fails)."""
    probe = f"import sys\nfor m in {modules!r}:\n    sys.modules[m] = None\nfrom knee_ctl.cli.main import main\nsys.exit(main({argv!r}))\n"
    return subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=300, cwd=cwd)


@pytest.mark.slow
def test_a_sim_without_plots_is_whole_but_its_picture(tmp_path):
    r = _without(["matplotlib"], ["sim", "--duration", "0.05", "--out", str(tmp_path / "run")], tmp_path)
    assert r.returncode == 0, r.stderr
    assert "xy.png needs the [plots] extra" in r.stderr and "pip install 'knee-ctl[plots]'" in r.stderr, r.stderr
    assert json.loads((tmp_path / "run" / "summary.json").read_text())["ticks"] > 0 and not (tmp_path / "run" / "xy.png").exists()
    r = _without(["matplotlib"], ["plot", str(tmp_path / "run")], tmp_path)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 1 and len(lines) == 1 and "knee-ctl plot: needs the [plots] extra" in lines[0], r.stderr


def test_a_mesh_scenario_without_the_mesh_extra_names_it(tmp_path):
    r = _without(["trimesh", "igl"], ["sim", "--duration", "0.05", "--scenario", str(ROOT / "knee_ctl" / "scenarios" / "pocket.toml"), "--out", str(tmp_path / "run")], tmp_path)
    assert r.returncode == 1 and "knee-ctl sim: this scenario needs the [mesh] extra" in r.stderr and "knee-ctl[mesh]" in r.stderr, r.stderr


def _names(requirements: list[str]) -> set[str]:
    return {re.split(r"[\[<>=!~ ;]", q, maxsplit=1)[0].lower() for q in requirements}


#: The package that brings each module of MODULE_EXTRA.
PACKAGE = {
    "trimesh": "trimesh",
    "rtree": "rtree",
    "igl": "libigl",
    "skimage": "scikit-image",
    "platformdirs": "platformdirs",
    "matplotlib": "matplotlib",
    "argcomplete": "argcomplete",
    "dask": "dask",
    "distributed": "dask",
}


@pytest.mark.parametrize("module", sorted(MODULE_EXTRA))
def test_each_extras_module_is_in_its_extra_and_not_in_the_core(module):
    extra = MODULE_EXTRA[module]
    assert PACKAGE[module] in _names(PYPROJECT["optional-dependencies"][extra]), f"{PACKAGE[module]} is not in [{extra}]"
    assert PACKAGE[module] not in _names(PYPROJECT["dependencies"]), f"{PACKAGE[module]} is a core dependency, though [{extra}] brings it"
    # make demo and make test install everything
    assert f'"{PACKAGE[module]}' in (ROOT / "Makefile").read_text(), f"the Makefile does not install {PACKAGE[module]}"


def test_scipy_is_a_core_dependency():
    """identify, reproduce and the cut's measure import scipy (and scikit-image needs it)."""
    assert "scipy" in _names(PYPROJECT["dependencies"])


def test_the_core_imports_no_extra():
    """`knee_ctl.processes.lockstep` (the sim) and the recorder import without any extra."""
    mods = sorted(set(MODULE_EXTRA))
    probe = f"import sys\nfor m in {mods!r}:\n    sys.modules[m] = None\nimport knee_ctl.processes.lockstep, knee_ctl.processes.recorder, knee_ctl.processes.launcher, knee_ctl.cli.main\n"
    r = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
