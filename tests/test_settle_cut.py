"""The real-time run's cut once the target's final line is in (run_folder.workpiece.settle_cut):
the host's measure stands; a workpiece.npz the target wrote after the host stopped waiting is
measured; a target that could not write one is named with its own reason."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from knee_ctl.config.scenario import load
from knee_ctl.run_folder.workpiece import FILE_NAME, settle_cut, write_workpiece

GROOVE = Path(__file__).parent.parent / "knee_ctl" / "scenarios" / "cut_groove.toml"
TIMEOUT = {"error": f"the target did not write {FILE_NAME} within 60 s of its final state"}


def _workpiece(path: Path) -> Path:
    """A foam block along the groove with a slot cut into it from its end, as a run leaves it."""
    h = 0.5e-3
    origin = np.array([0.133, 0.147, -0.008])
    initial = np.ones((110, 40, 20), dtype=np.uint8)
    final = initial.copy()
    final[:60, 15:25, 12:] = 0  # 30 mm of a 5 mm slot, 4 mm deep
    stats = {"origin_m": origin.tolist(), "voxel_m": h, "peak_force_n": 1.9, "mean_force_n": 0.6, "cutting_time_s": 5.0, "removed_m3": 0.0}
    return write_workpiece(path, {**stats, "materials": initial}, {**stats, "materials": final})


def test_the_hosts_measure_stands():
    cut = {"removed_mm3": 12.0, "coverage": 0.5}
    assert settle_cut(cut, {"workpiece": "/nowhere/workpiece.npz"}, load(GROOVE)) is cut


def test_a_file_the_target_wrote_late_is_measured(tmp_path):
    path = _workpiece(tmp_path / FILE_NAME)
    cut = settle_cut(TIMEOUT, {"workpiece": str(path)}, load(GROOVE))
    assert cut is not None and "error" not in cut, cut
    assert cut["removed_mm3"] == 60 * 10 * 8 * 0.5**3
    assert cut["peak_cutting_force_n"] == 1.9 and cut["measure"]["compensation"] == "end-mill"


def test_a_target_that_could_not_write_it_is_named():
    cut = settle_cut(TIMEOUT, {"workpiece": None, "workpiece_error": "/ro/workpiece.npz: [Errno 30] Read-only file system"}, load(GROOVE))
    assert cut == {"error": f"the target could not write {FILE_NAME}: /ro/workpiece.npz: [Errno 30] Read-only file system"}


def test_no_file_leaves_the_hosts_reason():
    assert settle_cut(TIMEOUT, {"workpiece": "/nowhere/workpiece.npz"}, load(GROOVE)) is TIMEOUT
