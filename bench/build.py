"""``knee-ctl bench build``: building a constraint. A `points` constraint through the scenario
(resolve, then the interpreter: built once per run) for 10²…10⁵ points; a mesh constraint's
signed-distance table for meshes of 10,000 and 200,000 faces, cold and from the cache, with its
size; the table's accuracy against the exact mesh distance at random points; the cost of the
cached table's checks and of the end-of-run measure from the exact distance."""

from __future__ import annotations

import math
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from knee_ctl.config import scenario
from knee_ctl.config.input_bounds import TOML_MAX_ARRAY
from knee_ctl.constraint.frame import Placed
from knee_ctl.constraint.mesh import MeshConstraint
from knee_ctl.control.build import build_interpreter


def _points_build(n: int) -> float:
    a = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
    r = 20.0 * (1 + 0.15 * np.sin(5 * a))
    pts = np.round(np.column_stack((r * np.cos(a), r * np.sin(a))), 6).tolist()
    doc = {
        "constraint": {"type": "points", "points_mm": pts, "zone2_width_mm": 2.0},
        "strategy": {"name": "implicit-joint", "kp_free": [0.0, 0.0, 0.0], "kd_free": [2.7, 2.7, 300.0], "kp_boundary": [1350.0, 1350.0, 40000.0], "kd_boundary": [13.5, 10.8, 500.0]},
    }
    t = time.perf_counter()
    resolved = scenario.resolve(doc, Path.cwd())
    build_interpreter(resolved)
    return time.perf_counter() - t


def _mesh_build(faces: int, radius_mm: float, cache: Path) -> tuple[dict[str, Any], Any]:
    import trimesh

    from knee_ctl.constraint import mesh as M

    k = max(3, round(math.sqrt(faces / 4)))  # a UV sphere of count [k, k] has about 4k² faces
    sphere = trimesh.creation.uv_sphere(radius=radius_mm, count=[k, k])
    path = cache / f"sphere_{faces}.stl"
    sphere.export(str(path))
    digest = M.file_sha256(path)
    out: dict[str, Any] = {}
    for label in ("cold_s", "cached_s"):
        t = time.perf_counter()
        mesh = M.load_mesh(path, 1e-3)
        table, cached = M.table_for(mesh, digest, 3e-3 + M.BAND_M, M.BAND_M, cache=cache / "tables")
        out[label] = round(time.perf_counter() - t, 3)
        assert cached == (label == "cached_s")
    out.update(faces=len(mesh.faces), radius_mm=radius_mm, table_mb=round(table.nbytes / 1e6, 2), bricks=len(table.fine), fine_step_mm=table.step * 1e3)
    # The cached start's fresh check alone: VERIFY_NODES nodes against libigl's exact distance.
    v, f = np.asarray(mesh.vertices, dtype=float), np.asarray(mesh.faces, dtype=np.int64)
    out["verify_s"] = _median(lambda: M.verify(table, v, f, M.VERIFY_NODES), 3)
    return out, M.MeshConstraint(mesh, table, 1e-3, "inside")


def _median(work: Any, times: int) -> float:
    spent = []
    for _ in range(times):
        t = time.perf_counter()
        work()
        spent.append(time.perf_counter() - t)
    return round(float(np.median(spent)), 4)


def trust(seconds: float = 10.0) -> dict[str, Any]:
    """The pocket's table from the cache, with its checks (the HMAC, VERIFY_NODES nodes against
    the exact distance) and, as the baseline in the same run, without the fresh check; and the
    end-of-run measure of a `seconds` lockstep run's ticks from the mesh's exact distance (what
    summary.json reports), against the same measure from the table."""
    from knee_ctl.constraint import mesh as M
    from knee_ctl.processes.lockstep import simulate
    from knee_ctl.run_folder.write import measure

    here = Path(__file__).resolve().parent.parent / "knee_ctl" / "scenarios"
    resolved = scenario.load(here / "pocket.toml")
    spec = dict(resolved.constraint)
    M.build_mesh_constraint(spec)  # the cache holds the table from here on
    checked = _median(lambda: M.build_mesh_constraint(spec), 5)
    nodes, M.VERIFY_NODES = M.VERIFY_NODES, 0
    try:
        unverified = _median(lambda: M.build_mesh_constraint(spec), 5)
    finally:
        M.VERIFY_NODES = nodes
    tel, _, interp = simulate(resolved, seconds)
    placed = interp.constraint
    assert isinstance(placed, Placed)  # a mesh constraint is placed in its frame
    inner, to_local = placed.inner, placed.to_local
    assert isinstance(inner, MeshConstraint)
    table_penetration_many = inner.table_penetration_many

    class TableJudge:  # the former measure: the table's own distance
        zone2_width_m = placed.zone2_width_m

        def penetration_many(self, xyz: np.ndarray) -> np.ndarray:
            out: np.ndarray = table_penetration_many(to_local(xyz))
            return out

        def zones_many(self, xyz: np.ndarray) -> np.ndarray:
            from knee_ctl.constraint.base import zones_from_phi

            return zones_from_phi(self.penetration_many(xyz), self.zone2_width_m)

    exact = measure(tel, placed, interp.arm)
    table = measure(tel, TableJudge(), interp.arm)  # type: ignore[arg-type]
    return {
        "verify_nodes": nodes,
        "pocket_cached_start_s": checked,
        "pocket_cached_start_without_fresh_check_s": unverified,
        "measure_ticks": len(tel),
        "measure_exact_s": _median(lambda: measure(tel, placed, interp.arm), 3),
        "measure_table_s": _median(lambda: measure(tel, TableJudge(), interp.arm), 3),  # type: ignore[arg-type]
        "max_penetration_mm": {"exact": round(float(exact.penetration_m.max()) * 1e3, 4), "table": round(float(table.penetration_m.max()) * 1e3, 4)},
        "largest_exact_vs_table_mm_within_2mm": round(float(np.max(np.abs(exact.penetration_m - table.penetration_m)[np.abs(exact.penetration_m) < 2e-3])) * 1e3, 4),
    }


def pocket() -> Any:
    """The pocket example's mesh constraint, in its own frame."""
    here = Path(__file__).resolve().parent.parent / "knee_ctl" / "scenarios"
    c = scenario.build_constraint(scenario.load(here / "pocket.toml"))
    return c.inner if hasattr(c, "inner") else c


def accuracy(n: int, inner: Any) -> dict[str, Any]:
    """A mesh constraint's table against the exact distance (libigl) at n random points: half
    through the box, half within about 2 mm of the surface."""
    import igl

    rng = np.random.default_rng(11)
    lo, hi = inner.mesh.bounds
    box = rng.uniform(lo - 3e-3, hi + 3e-3, (n // 2, 3))
    surf = np.asarray(inner.mesh.sample(n - n // 2, seed=12)) + rng.uniform(-2e-3, 2e-3, (n - n // 2, 1)) * rng.normal(size=(n - n // 2, 3)) / math.sqrt(3)
    pts = np.vstack((box, surf))
    v, f = np.asarray(inner.mesh.vertices), np.asarray(inner.mesh.faces, dtype=np.int64)
    exact, _, closest, _ = igl.signed_distance(pts, v, f, sign_type=igl.SignedDistanceType.SIGNED_DISTANCE_TYPE_PSEUDONORMAL)
    table = inner.sdf_many(pts)
    err = np.abs(table - exact)
    near = np.abs(exact) < 2e-3
    # The exact normal: from the nearest surface point, outward (away from the inside).
    away = pts - closest
    length = np.linalg.norm(away, axis=1)
    ok = near & (length > 1e-6)
    n_exact = np.sign(exact[ok])[:, None] * away[ok] / length[ok, None]
    n_table = np.array([inner.query(*p).normal for p in pts[ok].tolist()])
    angle = np.degrees(np.arccos(np.clip(np.sum(n_exact * n_table, axis=1), -1.0, 1.0)))
    width = inner.zone2_width_m
    decides = (np.abs(exact) < 5e-4) | (np.abs(exact + width) < 5e-4)
    zt = inner.zones_many(pts)
    ze = np.where(exact >= 0, 3, np.where(exact > -width, 2, 1))
    off = zt != ze
    step = inner.table.step
    within = (np.abs(exact[off]) < step) | (np.abs(exact[off] + width) < step)
    return {
        "points": int(n),
        "within_2mm": int(near.sum()),
        "max_error_mm_within_2mm": round(float(err[near].max()) * 1e3, 5),
        "p99_error_mm_within_2mm": round(float(np.percentile(err[near], 99)) * 1e3, 5),
        "max_error_mm_all": round(float(err.max()) * 1e3, 5),
        # Where the zone is decided: within 0.5 mm of the zone II/III or the zone I/II boundary.
        "max_error_mm_near_zone_boundaries": round(float(err[decides].max()) * 1e3, 5),
        "normal_angle_deg_within_2mm": {"max": round(float(angle.max()), 3), "p99": round(float(np.percentile(angle, 99)), 3), "p50": round(float(np.percentile(angle, 50)), 3)},
        "zone_disagreements": int(off.sum()),
        "zone_disagreements_within_one_step": int(within.sum()),
        "fine_step_mm": step * 1e3,
    }


def run(out: Path, quick: bool = False) -> dict[str, Any]:
    # Up to the most points a scenario's array may hold (config.input_bounds): 10⁵ is refused.
    sizes = (100, 1000) if quick else (100, 1000, TOML_MAX_ARRAY)
    _points_build(12)  # the first build imports GEOS and the rest: not a size's cost
    res: dict[str, Any] = {"points_build_s": {str(n): round(_points_build(n), 3) for n in sizes}, "mesh": {}}
    radius = 3.0 if quick else 10.0
    with tempfile.TemporaryDirectory() as tmp:
        for faces in (10_000,) if quick else (10_000, 200_000):
            res["mesh"][str(faces)], sphere = _mesh_build(faces, radius, Path(tmp))
            if faces == 10_000:
                small = sphere
    # Quick: the small sphere's table just built; else the pocket example's (from its cache).
    res["accuracy"] = dict(accuracy(10_000, small), mesh="sphere") if quick else dict(accuracy(100_000, pocket()), mesh="tibial_pocket.stl")
    res["trust"] = trust(1.0 if quick else 10.0)
    return res
