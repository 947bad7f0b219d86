"""[cutting.workpiece] kind = "mesh": a closed mesh placed by its pose, voxelised before the first
tick into the file the rig reads (its volume and its shell the mesh's), kept in the cache only
once proven (a forged file is refused and the grid made again), and every bad input refused in
one line naming the field and the fix."""

from __future__ import annotations

import contextlib
import io
import json
import logging
import math
import os
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st

from knee_ctl import _native
from knee_ctl.cli.main import main
from knee_ctl.config import resolved as r
from knee_ctl.config.mesh_workpiece import CANCELLOUS, CORTICAL, FOAM, layout, place
from knee_ctl.config.resolved import encode_json
from knee_ctl.config.scenario import ScenarioError, load
from knee_ctl.config.workpiece_cache import MeshWorkpiece, materialise, verify
from knee_ctl.constraint.mesh import exact_signed_distance
from knee_ctl.constraint.table_cache import TableCache

SCENARIOS = Path(str(resources.files("knee_ctl").joinpath("scenarios")))
PLATEAU = SCENARIOS / "meshes" / "tibial_plateau.ply"
#: bone_mesh.toml's pose: the plateau's centre 0.5 mm below the start height, 18 mm to its +x.
POSITION_MM = [148.0, 157.0, -0.5]


@pytest.fixture(autouse=True)
def cache(tmp_path, monkeypatch) -> Path:
    folder = tmp_path / "cache"
    monkeypatch.setenv("KNEE_CTL_CACHE_DIR", str(folder))
    return folder


def mesh_cutting(voxel_mm: float = 0.5, **workpiece) -> dict:
    w = {"kind": "mesh", "file": str(PLATEAU), "position_mm": POSITION_MM, **workpiece}
    return {"cutting": {"model": "material", "voxel_mm": voxel_mm, "workpiece": w}}


def _grid(res) -> tuple[r.GridConfig, np.ndarray]:
    w = res.cutting.workpiece
    assert isinstance(w, r.GridConfig)
    return w, np.fromfile(w.file, dtype=np.uint8).reshape(w.dims)


@pytest.mark.slow
def test_the_shipped_mesh_voxelises_to_its_volume_and_its_shell_in_the_rigs_file():
    res = load(SCENARIOS / "bone_mesh.toml")
    w, materials = _grid(res)
    h = w.voxel_m
    mesh = place(PLATEAU, 1e-3, tuple(x * 1e-3 for x in POSITION_MM), (0.0, 0.0, 0.0))
    solid = materials != 0
    # The volume: within 1 % of trimesh's (measured 0.5 % at 0.2 mm voxels).
    assert solid.sum() * h**3 == pytest.approx(mesh.volume, rel=0.01)
    assert set(np.unique(materials).tolist()) == {0, CORTICAL, CANCELLOUS}

    # Points: the plateau's centre 0.5 mm down is cortex, 5 mm down cancellous; 0.2 mm above it (the grid ends a voxel above),
    # and 34 mm to the +x 10 mm down (under the rim, 36.6 mm out, where the metaphysis has tapered), nothing.
    def at(p_mm):
        ijk = np.floor((np.array(p_mm) * 1e-3 - np.array(w.origin_m)) / h).astype(int)
        return int(materials[tuple(ijk)])

    top = POSITION_MM[2]
    assert at([148.0, 157.0, top - 0.5]) == CORTICAL and at([148.0, 157.0, top - 5.0]) == CANCELLOUS
    assert at([148.0, 157.0, top + 0.2]) == 0 and at([148.0 + 34.0, 157.0, top - 10.0]) == 0 and at([148.0 + 34.0, 157.0, top - 1.0]) != 0
    # The shell where it should be, at every voxel clear of its depth by a voxel's diagonal
    # (the cache's check, here over 20,000 voxels drawn from a fixed seed, none disagreeing).
    placed = MeshWorkpiece(mesh, h, 1.5e-3, CANCELLOUS, np.array(w.origin_m), w.dims)
    bad, judged = verify(materials, placed, 20_000, np.random.default_rng(1))
    assert bad == 0 and judged > 19_000
    # The shell's volume is the area times its depth, to a voxel's depth over the area.
    shell = (materials == CORTICAL).sum() * h**3
    assert abs(shell - mesh.area * 1.5e-3) < mesh.area * h
    # The rig holds the same voxels (its own reading of the file, as the lockstep builds it).
    initial = _native.workpiece_initial(encode_json(res.cutting))
    assert np.array_equal(initial["materials"], materials) and np.allclose(initial["origin_m"], w.origin_m)


@settings(max_examples=6, deadline=None)
@given(rotation=st.tuples(*(st.floats(-180.0, 180.0) for _ in range(3))), shift=st.tuples(st.floats(-20.0, 20.0), st.floats(-20.0, 20.0), st.floats(-20.0, 20.0)))
def test_any_pose_voxelises_to_the_mesh_there(rotation, shift):
    """Turned and moved anywhere within reach, the grid holds the mesh's volume, and voxels
    drawn at random agree with the exact signed distance at their centres."""
    position = [POSITION_MM[0] + 40.0 + shift[0], POSITION_MM[1] + 40.0 + shift[1], shift[2]]
    over = mesh_cutting(0.5, position_mm=position, rotation_deg=list(rotation), material="foam")
    res = load(None, over)
    w, materials = _grid(res)
    mesh = place(PLATEAU, 1e-3, tuple(x * 1e-3 for x in position), tuple(math.radians(a) for a in rotation))
    assert set(np.unique(materials).tolist()) == {0, FOAM}
    assert abs((materials != 0).sum() * w.voxel_m**3 - mesh.volume) <= mesh.area * w.voxel_m / 2
    rng = np.random.default_rng(0)
    idx = np.column_stack([rng.integers(0, n, 3000) for n in w.dims])
    sd = exact_signed_distance(mesh, np.array(w.origin_m) + (idx + 0.5) * w.voxel_m)
    clear = np.abs(sd) > 1e-3 * w.voxel_m
    assert np.array_equal(materials[tuple(idx[clear].T)] != 0, sd[clear] < 0)


def test_a_second_resolution_takes_the_grid_from_the_cache(cache):
    mesh = place(PLATEAU, 1e-3, tuple(x * 1e-3 for x in POSITION_MM), (0.0, 0.0, 0.0))
    origin, dims = layout(mesh.bounds[0], mesh.bounds[1], 0.5e-3)
    w = MeshWorkpiece(mesh, 0.5e-3, 1.5e-3, CANCELLOUS, origin, dims)
    first, path, hit = materialise(w, cache)
    assert not hit and path.parent == cache and path.read_bytes() == first.to_bytes()
    again, path2, hit2 = materialise(w, cache)
    assert hit2 and path2 == path and np.array_equal(again.materials, first.materials)
    # Another pose is another grid.
    moved = place(PLATEAU, 1e-3, tuple(x * 1e-3 for x in POSITION_MM), (0.0, 0.0, 0.1))
    o2, d2 = layout(moved.bounds[0], moved.bounds[1], 0.5e-3)
    assert MeshWorkpiece(moved, 0.5e-3, 1.5e-3, CANCELLOUS, o2, d2).key != w.key


@pytest.mark.parametrize("forgery", ["unsigned", "signed-wrong-voxels", "signed-other-header", "link"])
def test_a_forged_cache_file_is_refused_and_the_grid_made_again(cache, forgery, caplog, tmp_path):
    mesh = place(PLATEAU, 1e-3, tuple(x * 1e-3 for x in POSITION_MM), (0.0, 0.0, 0.0))
    origin, dims = layout(mesh.bounds[0], mesh.bounds[1], 0.5e-3)
    w = MeshWorkpiece(mesh, 0.5e-3, 1.5e-3, CANCELLOUS, origin, dims)
    truth, _, _ = materialise(w, cache)
    name = f"workpiece-{w.key}.bin"
    all_cortex = np.where(truth.materials != 0, CORTICAL, 0).astype(np.uint8)  # the shell all through: no cancellous interior
    forged = np.zeros_like(truth.materials)
    forged[tuple(s // 4 for s in dims)] = CORTICAL  # a grid all but empty
    from knee_ctl.config import workpiece_cache as wc
    from knee_ctl.config.mesh_workpiece import VoxelGrid

    os.unlink(cache / name)
    if forgery == "unsigned":  # a planted file: the right layout, no HMAC under this user's key
        (cache / name).write_bytes(wc.payload(w, VoxelGrid(forged, origin, 0.5e-3)))
    elif forgery == "link":
        other = tmp_path / "elsewhere.bin"
        other.write_bytes(b"x")
        os.symlink(other, cache / name)
    else:  # authentic bytes that are not this mesh's voxels (a bug, or another build): the check against the mesh catches them
        with TableCache(cache) as store:
            if forgery == "signed-wrong-voxels":
                store.write(name, wc.payload(w, VoxelGrid(all_cortex, origin, 0.5e-3)))
            else:
                head = dict(w.header(), dims=[1, 1, 1])
                store.write(name, json.dumps(head).encode() + b"\n" + b"\0")
    with caplog.at_level(logging.WARNING, logger="knee_ctl"):
        grid, path, hit = materialise(w, cache)
    assert not hit and np.array_equal(grid.materials, truth.materials) and path.read_bytes() == truth.to_bytes()
    said = " ".join(rec.getMessage() for rec in caplog.records)
    assert f"mesh workpiece {cache / name}" in said and "not used, made again and replaced" in said, said
    assert {"unsigned": "HMAC", "signed-wrong-voxels": "disagree with the mesh", "signed-other-header": "header names another", "link": "symbolic link"}[forgery] in said, said
    assert materialise(w, cache)[2], "the replaced file is used next time"


def _open_mesh(tmp_path: Path) -> Path:
    m = trimesh.creation.icosphere(subdivisions=2, radius=10.0)
    m.update_faces(np.arange(len(m.faces)) != 0)
    p = tmp_path / "open.stl"
    m.export(p)
    return p


def _slab(tmp_path: Path) -> Path:
    p = tmp_path / "slab.stl"
    trimesh.creation.box(extents=(30.0, 20.0, 4.0)).export(p)
    return p


def _too_large_a_file(tmp_path: Path) -> Path:
    p = tmp_path / "huge.ply"
    with p.open("wb") as f:  # sparse: the size is refused from fstat before a byte is read
        f.truncate(200_000_001)
    return p


def _too_many_faces(tmp_path: Path) -> Path:
    p = tmp_path / "huge.stl"
    p.write_bytes(b"\0" * 80 + (2_000_000).to_bytes(4, "little"))
    return p


@pytest.mark.parametrize(
    ("make", "over", "field", "fix"),
    [
        (_open_mesh, {}, "cutting.workpiece.file = ", "not watertight; close the surface"),
        (lambda t: t / "missing.stl", {}, "cutting.workpiece.file = ", "cannot be read (No such file or directory); check the path"),
        (lambda t: t / "bone.step", {}, "cutting.workpiece.file = ", "export the mesh as one of them"),
        (_too_many_faces, {}, "cutting.workpiece.file = ", "too many faces (2,000,000 in its header, at most 1,000,000); simplify the mesh"),
        (_too_large_a_file, {}, "cutting.workpiece.file = ", "200 MB is too large a mesh (at most 1,000,000 faces); simplify it"),
        (lambda t: PLATEAU, {"units": "m"}, "cutting.workpiece.file = ", "larger than 400 mm; check `units`"),
        (lambda t: PLATEAU, {"position_mm": [600.0, 0.0, 0.0]}, "cutting.workpiece.position_mm = [600.0, 0.0, 0.0]", "outside the arm's reach (27–287 mm from the base); move it within reach"),
        (
            _slab,
            {"shell_thickness_mm": 2.5},
            "cutting.workpiece.shell_thickness_mm = 2.5: the mesh is at most 1.75 mm deep",
            'so the shell fills it; make the shell thinner than that, or set material = "cortical"',
        ),
        (lambda t: PLATEAU, {"shell_thickness_mm": 0.0}, "cutting.workpiece.shell_thickness_mm = 0.0", "must be positive"),
        (lambda t: PLATEAU, {"material": "steel"}, "cutting.workpiece.material = 'steel'", "must be one of bone, cancellous, cortical, foam"),
        (lambda t: PLATEAU, {"voxel_mm": 0.05}, "cutting.voxel_mm = 0.05: the workpiece's grid of", "over the 64 MiB budget; use cutting.voxel_mm ≥ 0.1"),
    ],
)
def test_each_bad_mesh_workpiece_is_refused_in_one_line_naming_its_field(tmp_path, make, over, field, fix):
    over = dict(over)
    voxel = over.pop("voxel_mm", 0.5)
    with pytest.raises(ScenarioError) as e:
        load(None, mesh_cutting(voxel, file=str(make(tmp_path)), **over))
    msg = str(e.value)
    assert "\n" not in msg and field in msg and fix in msg, msg


def test_a_mesh_workpiece_refuses_a_displacement_and_registration():
    over = mesh_cutting(0.5)
    over["cutting"]["displacement"] = {"kind": "given", "rotation_deg": [0.0, 0.0, 1.0], "translation_mm": [0.0, 0.0, 0.0]}
    with pytest.raises(ScenarioError, match=r"^cutting\.displacement: a grid workpiece \(a voxelised mesh\)"):
        load(None, over)
    with pytest.raises(ScenarioError, match=r'^registration: needs a bone to touch; .*kind = "femur" or "tibia"'):
        load(None, {**mesh_cutting(0.5), "registration": {}})


def test_knee_ctl_sim_refuses_an_open_mesh_with_exit_2_and_one_line(tmp_path):
    text = (SCENARIOS / "bone_mesh.toml").read_text().replace('file = "meshes/tibial_plateau.ply"', f'file = "{_open_mesh(tmp_path)}"')
    f = tmp_path / "open.toml"
    f.write_text(text)
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main(["sim", "--scenario", str(f), "--out", str(tmp_path / "run")])
    lines = [ln for ln in err.getvalue().splitlines() if ln.strip()]
    assert code == 2 and len(lines) == 1 and "cutting.workpiece.file = " in lines[0] and "close the surface" in lines[0], err.getvalue()
    assert not (tmp_path / "run" / "summary.json").exists()


@pytest.mark.slow
def test_the_registration_study_refuses_a_mesh_workpiece_with_exit_2(tmp_path):
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main(["registration-study", "--scenario", str(SCENARIOS / "bone_mesh.toml"), "--out", str(tmp_path / "study")])
    assert code == 2 and "a femur or tibia workpiece (the bone to register)" in err.getvalue(), err.getvalue()


def test_a_cache_folder_open_to_others_refuses_the_run_and_one_that_cannot_be_made_is_warned_of(cache, monkeypatch, tmp_path, caplog):
    cache.mkdir(mode=0o700)
    cache.chmod(0o777)
    with pytest.raises(ScenarioError, match=r"^mesh table cache .*: writable by group or others \(mode 0777\); run `chmod go-w"):
        load(None, mesh_cutting(0.5))
    blocked = tmp_path / "a file"
    blocked.write_bytes(b"")
    monkeypatch.setenv("KNEE_CTL_CACHE_DIR", str(blocked / "cache"))  # under a file: no folder can be made
    with caplog.at_level(logging.WARNING, logger="knee_ctl"):
        w, materials = _grid(load(None, mesh_cutting(0.5)))
    assert "the grid is made for this run and not kept" in " ".join(r.getMessage() for r in caplog.records)
    assert not Path(w.file).is_relative_to(blocked) and materials.any()


@pytest.mark.parametrize("suffix", ["stl", "obj"])
def test_the_same_mesh_as_stl_or_obj_or_in_metres_is_the_same_grid(tmp_path, suffix):
    """The loader's formats and units: the shipped PLY written again as STL or OBJ, and in
    metres, voxelises to the same bytes."""
    ply = load(None, mesh_cutting(0.5))
    mesh = trimesh.load_mesh(PLATEAU, process=False)
    other = tmp_path / f"plateau.{suffix}"
    mesh.export(other)
    metres = tmp_path / f"plateau_m.{suffix}"
    mesh.copy().apply_scale(1e-3).export(metres)
    for res in (load(None, mesh_cutting(0.5, file=str(other))), load(None, mesh_cutting(0.5, file=str(metres), units="m"))):
        w, materials = _grid(res)
        assert w.dims == ply.cutting.workpiece.dims and np.allclose(w.origin_m, ply.cutting.workpiece.origin_m)
        # The same voxels but where a centre lies within float rounding of the surface.
        assert np.count_nonzero(materials != _grid(ply)[1]) <= 0.0001 * materials.size


@settings(max_examples=6, deadline=None)
@given(share=st.floats(0.01, 0.5), seed=st.integers(0, 2**32 - 1))
def test_voxels_forged_anywhere_are_found_by_the_check_against_the_mesh(share, seed):
    """A share of at least 1 % of the voxels changed (to empty, cortex or cancellous bone, at
    random) escapes 8,192 voxels drawn afresh with probability at most 0.99^8192 ≈ 1e-36."""
    mesh = place(PLATEAU, 1e-3, tuple(x * 1e-3 for x in POSITION_MM), (0.0, 0.0, 0.0))
    origin, dims = layout(mesh.bounds[0], mesh.bounds[1], 0.5e-3)
    w = MeshWorkpiece(mesh, 0.5e-3, 1.5e-3, CANCELLOUS, origin, dims)
    truth = _truth(w)
    assert verify(truth, w)[0] == 0
    rng = np.random.default_rng(seed)
    forged = truth.copy().reshape(-1)
    at = rng.choice(forged.size, int(share * forged.size), replace=False)
    other = np.array([[CORTICAL, CANCELLOUS], [0, 0], [0, CANCELLOUS], [0, CORTICAL]], dtype=np.uint8)  # by code: the two others
    forged[at] = other[forged[at], rng.integers(0, 2, len(at))]
    assert np.count_nonzero(forged != truth.reshape(-1)) == len(at)
    assert verify(forged.reshape(dims), w)[0] > 0


_TRUTH: dict[str, np.ndarray] = {}


def _truth(w: MeshWorkpiece) -> np.ndarray:
    from knee_ctl.config.mesh_workpiece import voxelise

    if w.key not in _TRUTH:
        _TRUTH[w.key] = voxelise(w.mesh, w.voxel_m, w.cortical_m).materials
    return _TRUTH[w.key]
