"""The rig takes a grid made elsewhere: the host's voxelisation of a closed mesh (a shipped one),
written in the rig's layout, read by the simulated rig from its file (``shape = "grid"`` in the
cutting JSON) and checked for size and codes, each refusal one line naming the field."""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

from knee_ctl import _native
from knee_ctl.config.mesh_workpiece import load_workpiece_mesh, voxelise
from knee_ctl.config.resolved import encode_json
from knee_ctl.config.scenario import load, native_world

SCENARIOS = Path(str(resources.files("knee_ctl").joinpath("scenarios")))


def _cutting(grid_file: Path, g, voxel_m: float) -> str:
    groove = load(SCENARIOS / "cut_groove.toml")
    c = json.loads(encode_json(groove.cutting))
    c["voxel_m"] = voxel_m
    c["workpiece"] = {"shape": "grid", "file": str(grid_file), "origin_m": [float(v) for v in g.origin_m], "voxel_m": voxel_m, "dims": list(g.materials.shape)}
    return json.dumps(c)


def test_the_rig_holds_the_voxels_of_a_shipped_mesh_as_the_host_made_them(tmp_path):
    h = 0.4e-3
    g = voxelise(load_workpiece_mesh(SCENARIOS / "meshes" / "resected_bone.stl", 1e-3), h, 1.5e-3)
    assert set(np.unique(g.materials).tolist()) == {0, 2, 3}
    f = tmp_path / "workpiece.raw"
    f.write_bytes(g.to_bytes())
    cutting = _cutting(f, g, h)
    _native.check_cutting(cutting)
    w = _native.workpiece_initial(cutting)
    assert np.array_equal(w["materials"], g.materials) and np.allclose(w["origin_m"], g.origin_m)
    # The simulated rig itself (the lockstep's, as the target builds it).
    groove = load(SCENARIOS / "cut_groove.toml")
    world = json.loads(native_world(groove))
    rig = _native.Lockstep(json.dumps({**world, "cutting": json.loads(cutting)}), 1)
    held = rig.workpiece()
    assert held is not None and np.array_equal(held["materials"], g.materials) and held["removed_m3"] == 0.0


def test_a_grid_file_that_does_not_fit_is_refused_in_one_line(tmp_path):
    h = 0.4e-3
    g = voxelise(load_workpiece_mesh(SCENARIOS / "meshes" / "tibial_pocket.stl", 1e-3), h, 1.0e-3)
    f = tmp_path / "workpiece.raw"
    f.write_bytes(g.to_bytes()[:-1])
    with pytest.raises(_native.ConfigError) as e:
        _native.workpiece_initial(_cutting(f, g, h))
    line = str(e.value)
    assert "\n" not in line and line.startswith("cutting.workpiece.file = ") and "bytes for a" in line
    bad = bytearray(g.to_bytes())
    bad[0] = 9
    f.write_bytes(bytes(bad))
    with pytest.raises(_native.ConfigError, match=r"cutting\.workpiece\.file"):
        _native.workpiece_initial(_cutting(f, g, h))
