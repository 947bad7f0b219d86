"""The workpiece in the recording: its mesh on /scene/bone, re-meshed only where the cutter
changed it, at 5 Hz of target time, and at the end coloured by the cut's deviation; the cutting
force and removal rate on /knee/cutting. Read back from 7.5.1's groove in lockstep."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import jsonschema
import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st

from knee_ctl.config.scenario import load
from knee_ctl.processes.lockstep import run_sim
from knee_ctl.recording import channels as ch
from knee_ctl.recording.bone import BLOCK, FINAL_ID, BoneMesh, _changed
from knee_ctl.recording.mcap_reader import read_recording
from knee_ctl.run_folder.cut import Grid
from knee_ctl.run_folder.cut_mesh import surface
from knee_ctl.run_folder.workpiece import read_workpiece

SCENARIO = Path(str(resources.files("knee_ctl").joinpath("scenarios/cut_groove.toml")))


def merged(verts_tris: list[tuple[np.ndarray, np.ndarray]]) -> trimesh.Trimesh:
    verts = np.vstack([v for v, _ in verts_tris])
    offsets = np.cumsum([0] + [len(v) for v, _ in verts_tris[:-1]])
    tris = np.vstack([t + o for (_, t), o in zip(verts_tris, offsets, strict=True)])
    mesh = trimesh.Trimesh(vertices=np.round(verts * 1e7) / 1e7, faces=tris, process=True)  # merges the blocks' shared vertices
    return mesh


def assert_same_surface(bone: BoneMesh, g: Grid) -> None:
    """The blocks' meshes hold the surface marching cubes finds on the whole grid: the same
    vertices (each on a voxel edge the surface crosses), closed, the same volume (a cell whose
    faces are ambiguous may be split the other way, to a share of a voxel)."""
    _, tris, verts = surface(g)
    whole = merged([(verts, tris)])
    blocks = merged([(v, t) for v, t, _ in bone.meshes.values()])
    assert {tuple(p) for p in np.round(blocks.vertices * 1e7).astype(int).tolist()} == {tuple(p) for p in np.round(whole.vertices * 1e7).astype(int).tolist()}
    assert blocks.is_watertight and whole.is_watertight
    assert blocks.volume == pytest.approx(whole.volume, abs=0.05 * g.voxel_m**3 * max(1, len(tris) // 50))


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), cuts=st.integers(1, 4))
def test_re_meshing_the_changed_blocks_gives_the_whole_grids_surface(seed, cuts):
    """However the grid is cut, the blocks kept and re-meshed hold the surface that marching
    cubes finds on the whole grid, and only blocks near a change are re-meshed."""
    rng = np.random.default_rng(seed)
    m = np.ones((21, 18, 12), dtype=np.uint8)
    m[:, :, 8:] = 0
    m[:10] = 3
    g = Grid(m, np.array([0.1, 0.15, -0.002]), 0.4e-3)
    bone = BoneMesh(m, g.origin_m, g.voxel_m)
    assert_same_surface(bone, g)
    now = m.copy()
    for _ in range(cuts):
        c = rng.integers(0, np.array(m.shape), size=3)
        r = int(rng.integers(1, 4))
        now[max(c[0] - r, 0) : c[0] + r, max(c[1] - r, 0) : c[1] + r, max(c[2] - r, 0) :] = 0
        before = bone.remeshed
        changed = np.argwhere(now != bone.padded[1:-1, 1:-1, 1:-1])
        bone.update(now)
        # A changed voxel is a corner of 2³ cells: at most 2³ blocks each.
        u = changed + 1
        blocks = {tuple(b) for b in np.unique(np.vstack([(u - np.array(o)) // BLOCK for o in np.ndindex(2, 2, 2)]), axis=0)}
        assert bone.remeshed - before <= len(blocks)
        assert_same_surface(bone, Grid(now.copy(), g.origin_m, g.voxel_m))


@settings(max_examples=40, deadline=None)
@given(n=st.integers(1, 70), changes=st.lists(st.tuples(st.integers(0, 69), st.integers(0, 255)), max_size=12))
def test_the_changed_voxels_are_found_word_by_word_and_in_the_tail(n, changes):
    """The word-wise comparison finds every changed voxel, in the last partial word too."""
    rng = np.random.default_rng(n)
    was = rng.integers(0, 4, size=n).astype(np.uint8)
    now = was.copy()
    for i, v in changes:
        now[i % n] = v
    assert np.array_equal(_changed(was, now), np.flatnonzero(was != now))


def test_the_tiles_meshes_built_at_once_are_those_built_one_by_one():
    """Many tiles' meshes gathered by one pass over the blocks are each tile's own."""
    m = np.ones((70, 70, 40), dtype=np.uint8)
    m[20:30, 10:25, 30:] = 0
    m[:35] = 3
    bone = BoneMesh(m, np.zeros(3), 0.2e-3)
    tiles = bone.tiles()
    assert len(tiles) >= 8
    at_once = bone._tile_meshes(tiles)
    for t in tiles:
        one = bone.tile_mesh(t)
        assert one is not None and all(np.array_equal(a, b) for a, b in zip(at_once[t], one, strict=True))


@pytest.fixture(scope="module")
def groove(tmp_path_factory):
    out = tmp_path_factory.mktemp("groove_bone")
    resolved = load(SCENARIO)
    summary = run_sim(resolved, resolved.duration_s, out)
    return out, summary, read_recording(out / "run.mcap")


@pytest.mark.slow
def test_the_bone_is_in_the_scene_from_the_start_and_changes_at_5_hz(groove):
    out, _summary, rec = groove
    bone = rec.topics[ch.BONE_TOPIC]
    epoch = rec.epoch_ns
    times_s = (np.array(bone.log_times) - epoch) / 1e9
    first = bone.messages[0]
    assert times_s[0] == 0.0 and len(first.entities) > 10
    # Its first mesh is the block's surface: every triangle corner on it.
    initial, _final, _ = read_workpiece(out / "workpiece.npz")
    lo, hi = initial.origin_m, initial.origin_m + np.array(initial.materials.shape) * initial.voxel_m
    pts = np.array([[p.x, p.y, p.z] for e in first.entities for p in e.triangles[0].points])
    assert np.all(pts >= lo - 1e-9) and np.all(pts <= hi + 1e-9)
    # While the cutter cuts (the groove's 4-7 s), an update every 0.2 s of target time, each
    # with a few tiles (the blocks the cutter changed), not the whole bone.
    during = (times_s > 4.0) & (times_s < 7.0)
    gaps = np.diff(times_s[during])
    assert len(gaps) >= 14 and np.all(gaps <= 0.2 + 1e-9)
    sizes = [len(m.entities) for m, d in zip(bone.messages, during, strict=True) if d]
    assert min(sizes) < len(first.entities) / 4


@pytest.mark.slow
def test_the_last_bone_is_the_final_surface_coloured_by_the_cuts_deviation(groove):
    out, summary, rec = groove
    last = rec.topics[ch.BONE_TOPIC].messages[-1]
    (entity,) = last.entities
    assert entity.id == FINAL_ID
    shown = {d.id for d in last.deletions}
    assert shown and all(i.startswith("bone/") for i in shown)
    tri = entity.triangles[0]
    _, final, _ = read_workpiece(out / "workpiece.npz")
    _, tris, verts = surface(final)
    assert len(tri.points) == len(verts) and len(tri.indices) == tris.size
    rgb = np.array([[c.r, c.g, c.b] for c in tri.colors])
    grey = np.all(np.isclose(rgb, 200 / 255), axis=1)
    # The cut surface is coloured (not grey) on as many vertices as the summary has faces.
    c = summary["cut"]
    assert (~grey).sum() == round(c["cut_surface_mm2"] / c["measure"]["voxel_mm"] ** 2)


@pytest.mark.slow
def test_the_cutting_force_and_removal_rate_are_channels(groove):
    out, summary, rec = groove
    msgs = rec.messages(ch.CUTTING_TOPIC)
    assert len(msgs) == summary["host_cycles"]
    validator = jsonschema.Draft202012Validator(ch.CUTTING_SCHEMA)
    for m in msgs[::50]:
        validator.validate(m)
    with np.load(out / "cutting.npz") as d:
        data = d["data"]
    assert np.allclose([m["cutting_force_magnitude_n"] for m in msgs], data[:, 4])
    assert np.allclose([m["removal_rate_mm3_per_s"] for m in msgs], data[:, 5] * 1e9)
    assert msgs[-1]["removed_mm3"] == pytest.approx(summary["cut"]["removed_mm3"], rel=0.01)


@pytest.mark.slow
def test_the_bone_in_lockstep_is_a_function_of_the_scenario_and_seed(groove, tmp_path):
    """Another run of the same scenario records the same bone at the same target times."""
    _out, _, rec = groove
    resolved = load(SCENARIO)
    run_sim(resolved, 3.0, tmp_path)
    again = read_recording(tmp_path / "run.mcap").topics[ch.BONE_TOPIC]
    first = rec.topics[ch.BONE_TOPIC]
    t0, t1 = rec.epoch_ns, read_recording(tmp_path / "run.mcap").epoch_ns
    n = len(again.log_times) - 1  # the last is that run's final bone
    assert n >= 2
    assert [ns - t1 for ns in again.log_times[:n]] == [ns - t0 for ns in first.log_times[:n]]
    for a, b in zip(again.messages[:n], first.messages[:n], strict=True):
        assert [e.id for e in a.entities] == [e.id for e in b.entities]
        assert [len(e.triangles[0].points) for e in a.entities] == [len(e.triangles[0].points) for e in b.entities]


@pytest.mark.slow
def test_the_bone_as_a_viewer_holds_it_is_the_grids_surface(groove, tmp_path):
    """Mid-run, the tiles held (entities applied, deletions taken) are the surface of the grid
    the rig had then, to the update before; at the end, the final surface alone."""
    from knee_ctl.recording.picture import bone_at, draw_bone

    out, _, rec = groove
    end = bone_at(rec, 1e9)
    assert list(end) == [FINAL_ID]
    _, final, _ = read_workpiece(out / "workpiece.npz")
    _, tris, _ = surface(final)
    counts = draw_bone(out / "run.mcap", tmp_path / "bone.png", 6.0, ((130.0, 178.0), (150.0, 164.0), (-3.0, 2.5)))
    assert counts[f"{(rec.topics[ch.BONE_TOPIC].log_times[-1] - rec.epoch_ns) / 1e9:.2f}"] == len(tris)
    initial, _, _ = read_workpiece(out / "workpiece.npz")
    _, tris0, _ = surface(initial)
    assert len(tris0) < counts["6.00"] <= len(tris)  # the groove's walls, part cut
    assert (tmp_path / "bone.png").stat().st_size > 30_000
