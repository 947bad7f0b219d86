"""Mesh constraints (docs/mesh.md): the load checks' refusals, the table against the exact
distance, the cache's checks, the shipped examples in lockstep, and mesh-from-slices."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from knee_ctl.config import scenario
from knee_ctl.config.scenario import ScenarioError, build_constraint
from knee_ctl.constraint import GeometryError
from knee_ctl.constraint import mesh as M
from knee_ctl.constraint.base import zones_from_phi
from knee_ctl.constraint.table_cache import TableCache
from knee_ctl.control.build import build_interpreter

ROOT = Path(__file__).resolve().parent.parent
MESHES = ROOT / "knee_ctl" / "scenarios" / "meshes"
SCENARIOS = ROOT / "knee_ctl" / "scenarios"


@pytest.fixture
def ball_stl(tmp_path: Path) -> Path:
    import trimesh

    path = tmp_path / "ball.stl"
    trimesh.creation.icosphere(subdivisions=3, radius=8.0).export(str(path))
    return path


def _spec(path: Path, side: str = "inside", width: float = 1e-3) -> dict[str, object]:
    return {"file": str(path), "sha256": M.file_sha256(path), "scale_to_m": 1e-3, "side": side, "zone2_width_m": width, "table_margin_m": 3e-3}


def test_refusals_name_the_fault(tmp_path: Path, ball_stl: Path) -> None:
    import trimesh

    ball = trimesh.load_mesh(str(ball_stl))
    holed = trimesh.Trimesh(ball.vertices, ball.faces[1:])
    holed.export(str(tmp_path / "holed.stl"))
    flipped = ball.copy()
    flipped.invert()
    flipped.export(str(tmp_path / "flipped.stl"))
    (tmp_path / "text.stl").write_text("this is not a mesh\n")
    cases = {"holed.stl": "has holes", "flipped.stl": "inside out", "text.stl": "not a readable mesh"}
    for name, words in cases.items():
        with pytest.raises(GeometryError, match=words) as e:
            M.load_mesh(tmp_path / name, 1e-3)
        assert "\n" not in str(e.value)
    with pytest.raises(GeometryError, match="mm across"):
        M.load_mesh(ball_stl, 1.0)  # metres: 16 m across
    big = trimesh.creation.icosphere(subdivisions=8, radius=8.0)  # 1.3 M faces
    big.export(str(tmp_path / "big.stl"))
    with pytest.raises(GeometryError, match=r"too large a mesh|too many faces"):
        M.load_mesh(tmp_path / "big.stl", 1e-3)


def test_a_damaged_file_is_refused_for_what_it_is_before_it_is_parsed(tmp_path: Path, ball_stl: Path) -> None:
    """A binary STL's header states its face count: a file that claims too many, or whose
    length is not its header's (truncated), is refused on the header alone; NaN vertices are
    named as such (not as holes, which the vertex merge would make of them)."""
    data = ball_stl.read_bytes()
    assert len(data) == 84 + 50 * int.from_bytes(data[80:84], "little"), "the fixture is a binary STL"
    claims = data[:80] + (2_000_000).to_bytes(4, "little") + data[84:]
    cases = {
        "claims.stl": (claims, r"too many faces \(2,000,000 in its header"),
        "cut.stl": (data[: len(data) // 2], r"damaged binary STL: its header says .* faces .* but the file has"),
    }
    nan = bytearray(data)
    nan[84 + 12 : 84 + 16] = np.float32(np.nan).tobytes()  # the first face's first vertex's x
    cases["nan.stl"] = (bytes(nan), "not finite numbers")
    for name, (content, words) in cases.items():
        (tmp_path / name).write_bytes(content)
        with pytest.raises(GeometryError, match=words) as e:
            M.load_mesh(tmp_path / name, 1e-3)
        assert "\n" not in str(e.value) and "charset" not in str(e.value)
    ply = b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 5000000\nproperty list uchar int vertex_indices\nend_header\n"
    (tmp_path / "claims.ply").write_bytes(ply)
    with pytest.raises(GeometryError, match=r"too many faces \(5,000,000"):
        M.load_mesh(tmp_path / "claims.ply", 1e-3)


@pytest.mark.slow
def test_table_against_exact_distance(tmp_path: Path, ball_stl: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("KNEE_CTL_CACHE_DIR", str(tmp_path / "cache"))
    c = M.build_mesh_constraint(_spec(ball_stl))
    rng = np.random.default_rng(3)
    pts = rng.uniform(-0.011, 0.011, (5000, 3))
    exact = M.exact_signed_distance(c.mesh, pts)
    err = np.abs(c.sdf_many(pts) - exact)
    near = np.abs(exact) < 2e-3
    assert np.percentile(err[near], 99) < 2e-5
    # The table's zones disagree with the exact ones only within one grid step of a boundary.
    zt, ze = zones_from_phi(c.table_penetration_many(pts), 1e-3), np.where(exact >= 0, 3, np.where(exact > -1e-3, 2, 1))
    assert np.array_equal(c.zones_many(pts), ze)  # the judged zones are the mesh's own
    off = zt != ze
    assert np.all((np.abs(exact[off]) < c.table.step) | (np.abs(exact[off] + 1e-3) < c.table.step))
    # The scalar query is the vector one; its normal points outward along the exact one.
    for p, e in zip(pts[:200], exact[:200], strict=True):
        q = c.query(*p)
        assert abs(q.distance_m + c.sdf_many(p[None])[0]) < 1e-12
        if abs(e) < 1.5e-3:
            radial = p / np.linalg.norm(p)
            assert np.dot(q.normal, radial) > 0.99


@pytest.mark.slow
def test_cache_is_used_and_checked(tmp_path: Path, ball_stl: Path) -> None:
    cache = tmp_path / "cache"
    mesh = M.load_mesh(ball_stl, 1e-3)
    digest = M.file_sha256(ball_stl)
    _, cached = M.table_for(mesh, digest, 3e-3, 2e-3, cache=cache)
    assert not cached
    table, cached = M.table_for(mesh, digest, 3e-3, 2e-3, cache=cache)
    assert cached
    (path,) = list(cache.glob("*.npz"))
    # A planted file under the same name, signed with this user's key: a table of another mesh
    # (a smaller ball) is refused by the fresh check against the exact distance, and rebuilt.
    other = M.load_mesh(ball_stl, 0.9e-3)
    planted = M.build_table(np.asarray(other.vertices), np.asarray(other.faces, dtype=np.int64), table.origin, table.upper, 2e-3)
    with TableCache(cache) as store:
        M._save(store, path.name, planted, path.stem, 2e-3)
    again, cached = M.table_for(mesh, digest, 3e-3, 2e-3, cache=cache)
    assert not cached and np.array_equal(again.fine, table.fine)
    path.write_bytes(b"garbage")
    assert not M.table_for(mesh, digest, 3e-3, 2e-3, cache=cache)[1]
    assert M.table_for(mesh, digest, 3e-3, 2e-3, cache=cache)[1]  # the rebuilt file replaced it


def test_scenario_refuses_a_bad_mesh(tmp_path: Path) -> None:
    text = (SCENARIOS / "pocket.toml").read_text().replace('file = "meshes/tibial_pocket.stl"', 'file = "missing.stl"')
    (tmp_path / "s.toml").write_text(text)
    with pytest.raises(ScenarioError, match=re.escape("constraint.file = 'missing.stl': cannot be read")):
        scenario.load(tmp_path / "s.toml")


@pytest.mark.slow
@pytest.mark.parametrize("name", ["pocket", "bone"])
def test_example_runs_in_lockstep(name: str, tmp_path: Path) -> None:
    out = tmp_path / name
    env = dict(os.environ)
    r = subprocess.run(
        [sys.executable, "-m", "knee_ctl.cli.main", "sim", "--scenario", str(SCENARIOS / f"{name}.toml"), "--duration", "1", "--out", str(out)], capture_output=True, text=True, env=env, timeout=600
    )
    assert r.returncode == 0, r.stderr
    import json

    summary = json.loads((out / "summary.json").read_text())
    assert [e["cause"] for e in summary["safe_state_entries"]] == ["stop"]
    assert 0.0 < summary["max_penetration_mm"] < 1.0
    assert summary["time_in_zone_s"]["zone3"] > 0.0  # the hand reached the wall


def test_shipped_meshes_are_the_scripts() -> None:
    import trimesh

    from knee_ctl.scenarios.make_meshes import bone_sdf, pocket_sdf

    for name, sdf in (("tibial_pocket.stl", pocket_sdf), ("resected_bone.stl", bone_sdf)):
        mesh = trimesh.load_mesh(str(MESHES / name))
        assert mesh.is_watertight and mesh.volume > 0
        # Every vertex lies on the primitives' surface, to the marching cubes' accuracy.
        assert np.max(np.abs(sdf(np.asarray(mesh.vertices)))) < 0.1


@pytest.mark.slow
def test_mesh_from_slices_agrees(tmp_path: Path) -> None:
    text = """
[constraint]
type = "slices"
zone2_width_mm = 1.0
[[constraint.slices]]
z_mm = -4.0
radius_mm = 8.0
[[constraint.slices]]
z_mm = 0.0
points_mm = [[-10, -3], [-7, -7], [0, -6], [7, -7], [10, -3], [8, 6], [0, 7], [-8, 6]]
[[constraint.slices]]
z_mm = 4.0
radius_mm = 8.0
[strategy]
name = "implicit-joint"
kp_free = [0.0, 0.0, 0.0]
kd_free = [2.7, 2.7, 300.0]
kp_boundary = [1350.0, 1350.0, 40000.0]
kd_boundary = [13.5, 10.8, 500.0]
"""
    (tmp_path / "slices.toml").write_text(text)
    out = tmp_path / "slices.stl"
    r = subprocess.run(
        [sys.executable, "-m", "knee_ctl.cli.main", "mesh-from-slices", str(tmp_path / "slices.toml"), "--out", str(out), "--step-mm", "0.5"], capture_output=True, text=True, timeout=600
    )
    assert r.returncode == 0, r.stderr
    slices = scenario.load(tmp_path / "slices.toml")
    meshed_text = text.split("[[constraint.slices]]")[0].replace('type = "slices"', 'type = "mesh"\nfile = "slices.stl"\ncentre_mm = [130.0, 157.0]') + text[text.index("[strategy]") :]
    (tmp_path / "meshed.toml").write_text(meshed_text)
    meshed = scenario.load(tmp_path / "meshed.toml")
    a, b = build_constraint(slices), build_constraint(meshed)
    reg = a.monitor_region()
    rng = np.random.default_rng(5)
    (cx, cy), rad = reg["centre_m"], reg["radius_m"]
    pts = np.column_stack((rng.uniform(cx - rad, cx + rad, 4000), rng.uniform(cy - rad, cy + rad, 4000), rng.uniform(reg["z_min_m"], reg["z_max_m"], 4000)))
    pa, pb = a.penetration_many(pts), b.penetration_many(pts)
    near = np.abs(pa) < 2e-3
    # The mesh is the slices' level set on a 0.5 mm grid: within a fraction of that step.
    assert np.max(np.abs(pa[near] - pb[near])) < 0.25e-3
    off = a.zones_many(pts) != b.zones_many(pts)
    assert np.all((np.abs(pa[off]) < 0.5e-3) | (np.abs(pa[off] + 1e-3) < 0.5e-3))


def test_a_run_builds_its_constraint_once(monkeypatch: pytest.MonkeyPatch) -> None:

    from knee_ctl.constraint import spec

    built: list[str] = []
    real = spec._build

    def counting(c: dict[str, object], what: str) -> object:
        built.append(str(c["type"]))
        return real(c, what)

    monkeypatch.setattr(spec, "_build", counting)
    monkeypatch.setattr(spec, "_BUILT", {})
    resolved = scenario.load(SCENARIOS / "plateau.toml")
    build_interpreter(resolved)
    build_constraint(resolved)
    assert built == ["closed-volume"]


def test_a_long_traced_contour_builds_and_a_crossing_is_found() -> None:
    from knee_ctl.constraint import PolarTable

    n = 20_000
    a = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    r = 0.02 * (1 + 0.1 * np.sin(7 * a))
    t = PolarTable.from_points(np.column_stack((r * np.cos(a), r * np.sin(a))), [0.0, 0.0], 2e-3)
    assert np.allclose(t.r_outer, 0.02 * (1 + 0.1 * np.sin(7 * np.radians(np.arange(360)))), atol=1e-5)
    # A figure of eight among thousands of points: GEOS's sweep finds where it crosses.
    eight = np.column_stack((0.02 * np.sin(a), 0.01 * np.sin(2 * a)))
    with pytest.raises(GeometryError, match=r"crosses itself near \(-?0\.0, -?0\.0\) mm"):
        PolarTable.from_points(eight, [0.005, 0.0], 1e-3)


def test_overlapping_shells_are_refused(tmp_path: Path) -> None:
    import trimesh

    a = trimesh.creation.icosphere(subdivisions=3, radius=6.0)
    b = a.copy()
    b.apply_translation([4.0, 0.0, 0.0])
    both = trimesh.util.concatenate([a, b])  # watertight and oriented, but crossing itself
    path = tmp_path / "both.stl"
    both.export(str(path))
    with pytest.raises(GeometryError, match="self-intersects or holds overlapping shells"):
        M.build_mesh_constraint(_spec(path) | {"table_margin_m": 1e-3})
