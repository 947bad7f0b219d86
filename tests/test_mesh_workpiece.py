"""A workpiece from a closed mesh: voxelised into the rig's grid layout with a cortical shell
over a cancellous interior, checked against closed-form volumes; a mesh that is not closed is
refused in one line naming cutting.workpiece.file."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh
from hypothesis import example, given, settings
from hypothesis import strategies as st

from knee_ctl.config.mesh_workpiece import CANCELLOUS, CORTICAL, load_workpiece_mesh, voxelise
from knee_ctl.constraint.mesh import exact_signed_distance
from knee_ctl.constraint.polar_table import GeometryError


def test_a_sphere_voxelises_to_its_volume_and_its_shell():
    r, t, h = 10e-3, 1.5e-3, 0.2e-3
    mesh = trimesh.creation.icosphere(subdivisions=5, radius=r)
    mesh.apply_translation([0.13, 0.157, -0.01])
    g = voxelise(mesh, h, t)
    solid = g.materials != 0
    assert set(np.unique(g.materials)) == {0, CORTICAL, CANCELLOUS}
    assert solid.sum() * h**3 == pytest.approx(mesh.volume, rel=0.01)
    shell = (g.materials == CORTICAL).sum() * h**3
    assert shell == pytest.approx(4 / 3 * math.pi * (r**3 - (r - t) ** 3), rel=0.06)
    # An empty voxel all round; the centre of the grid's material is the sphere's.
    assert not solid[0].any() and not solid[-1].any() and not solid[:, :, 0].any() and not solid[:, :, -1].any()
    centre = g.origin_m + (np.argwhere(solid).mean(axis=0) + 0.5) * h
    assert np.allclose(centre, [0.13, 0.157, -0.01], atol=h / 4)
    assert len(g.to_bytes()) == g.materials.size and g.to_bytes()[: g.materials.shape[2]] == bytes(g.materials[0, 0, :])


@settings(max_examples=8, deadline=None)
@example(size=(0.015625, 0.015625, 0.005), angle=1.5e-05, h=0.0002)  # centres within 10 nm of a face
@given(
    size=st.tuples(st.floats(3e-3, 20e-3), st.floats(3e-3, 20e-3), st.floats(3e-3, 10e-3)),
    angle=st.floats(0.0, math.pi),
    h=st.sampled_from([0.2e-3, 0.3e-3, 0.5e-3]),
)
def test_a_rotated_box_voxelises_to_its_volume(size, angle, h):
    """Every voxel centre inside the box and none outside, to the voxels on its surface."""
    box = trimesh.creation.box(extents=size)
    box.apply_transform(trimesh.transformations.rotation_matrix(angle, [0.3, 0.2, 1.0]))
    box.apply_translation([0.12, 0.15, 0.0])
    g = voxelise(box, h, 1e-3)
    solid = g.materials != 0
    # The volume to the voxels on its surface: at most half a voxel's depth over its area.
    assert abs(solid.sum() * h**3 - box.volume) <= box.area * h / 2
    # 2,000 voxels drawn at random, against the box's exact signed distance at their centres
    # (but for a centre on a face, as an unrotated box's may be). The distance is libigl's with
    # the pseudonormal sign, the constraints' own: trimesh's signs a centre 7 nm above a face
    # tilted by 1.5e-5 rad as inside.
    rng = np.random.default_rng(0)
    idx = np.column_stack([rng.integers(0, n, 2000) for n in solid.shape])
    sd = exact_signed_distance(box, g.origin_m + (idx + 0.5) * h)  # < 0 inside
    clear = np.abs(sd) > 1e-9
    assert np.array_equal(solid[tuple(idx[clear].T)], sd[clear] < 0)


def test_a_mesh_that_is_not_closed_is_refused_naming_the_field(tmp_path):
    mesh = trimesh.creation.icosphere(subdivisions=2, radius=10.0)
    mesh.update_faces(np.arange(len(mesh.faces)) != 0)  # a hole of one triangle
    path = tmp_path / "open.stl"
    mesh.export(path)
    with pytest.raises(GeometryError) as e:
        load_workpiece_mesh(path, 1e-3)
    line = str(e.value)
    assert "\n" not in line and line.startswith("cutting.workpiece.file = ") and "not watertight" in line and "close the surface" in line


def test_a_closed_mesh_file_loads_in_metres_and_voxelises(tmp_path):
    mesh = trimesh.creation.cylinder(radius=8.0, height=12.0, sections=64)
    path = tmp_path / "bone.ply"
    mesh.export(path)
    loaded = load_workpiece_mesh(path, 1e-3)
    g = voxelise(loaded, 0.25e-3, 1.0e-3)
    assert (g.materials != 0).sum() * 0.25e-3**3 == pytest.approx(loaded.volume, rel=0.02)
