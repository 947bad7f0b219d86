"""Makes the shipped example meshes from primitives (no data downloaded): the exact signed
distance of each shape, written down from its primitives, through marching cubes (scikit-image)
into a binary STL in millimetres. Run: python -m knee_ctl.scenarios.make_meshes [--out DIR]

- tibial_pocket.stl: a unicondylar tibial pocket, a rounded rectangle 30 × 20 mm (corner radius
  5 mm) cut 4 mm below the start height, its floor's walls filleted (1.5 mm); an access column
  over it up to 6 mm above the start. The region to cut (side = "inside").
- resected_bone.stl: a bone-like solid, a shaft (radius 10 mm) widening into two condyles, with
  a planned resection plane 8 mm from the origin along +z. The bone is kept (side = "outside").
- tibial_plateau.ply: a proximal tibia to mill (`[cutting.workpiece] kind = "mesh"`): the
  tibial contour (plateau.toml's points, × 1.3: 73 mm wide) as a flat plateau at z = 0 with a
  rounded rim (2 mm), tapering over 25 mm into a round shaft (radius 14 mm) down to z = −40 mm.
  Lofted rings rather than marching cubes: 1,920 triangles, 37 kB.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent / "meshes"

# The pocket (mm): the rounded rectangle's half-sizes and corner radius, floor, top, fillet.
POCKET_HALF = (15.0, 10.0)
POCKET_CORNER = 5.0
POCKET_FLOOR = -4.0
POCKET_TOP = 6.0
POCKET_FILLET = 1.5
#: The resection plane's height in the bone's frame (mm).
RESECTION_Z = 8.0
STEP_MM = 0.4


def rounded_rect_2d(x: np.ndarray, y: np.ndarray, half: tuple[float, float], corner: float) -> np.ndarray:
    """The exact 2D signed distance to a rounded rectangle centred on the origin."""
    qx, qy = np.abs(x) - (half[0] - corner), np.abs(y) - (half[1] - corner)
    out = np.hypot(np.maximum(qx, 0.0), np.maximum(qy, 0.0)) + np.minimum(np.maximum(qx, qy), 0.0) - corner
    return out


def extrude(d2: np.ndarray, z: np.ndarray, z0: float, z1: float) -> np.ndarray:
    """The exact signed distance to a 2D shape (distance d2) extruded from z0 to z1."""
    wz = np.abs(z - (z0 + z1) / 2) - (z1 - z0) / 2
    out = np.hypot(np.maximum(d2, 0.0), np.maximum(wz, 0.0)) + np.minimum(np.maximum(d2, wz), 0.0)
    return out


def pocket_sdf(p: np.ndarray) -> np.ndarray:
    """The pocket: the rounded-rectangle prism shrunk by the fillet, then grown by it again
    (a Minkowski sum with a ball), which rounds its floor's edges; exact, the shape is convex."""
    r = POCKET_FILLET
    d2 = rounded_rect_2d(p[..., 0], p[..., 1], (POCKET_HALF[0] - r, POCKET_HALF[1] - r), POCKET_CORNER - r)
    out: np.ndarray = extrude(d2, p[..., 2], POCKET_FLOOR + r, POCKET_TOP - r) - r
    return out


def _smooth_union(a: np.ndarray, b: np.ndarray, k: float) -> np.ndarray:
    h = np.clip(0.5 + 0.5 * (b - a) / k, 0.0, 1.0)
    out: np.ndarray = b * (1 - h) + a * h - k * h * (1 - h)
    return out


def bone_sdf(p: np.ndarray) -> np.ndarray:
    """A bone's end: a shaft along +z widening, by a smooth union, into two condyles (ellipsoids,
    distance approximated by scaling), resected by the plane z = RESECTION_Z (bone above it)."""
    x, y, z = p[..., 0], p[..., 1], p[..., 2]
    shaft = extrude(np.hypot(x, y) - 10.0, z, 0.0, 30.0)
    condyles = None
    for cx in (-9.0, 9.0):
        radii = np.array([11.0, 14.0, 10.0])
        q = np.stack((x - cx, y, z - 12.0), axis=-1) / radii
        e = (np.linalg.norm(q, axis=-1) - 1.0) * radii.min()
        condyles = e if condyles is None else np.minimum(condyles, e)
    assert condyles is not None
    bone = _smooth_union(shaft, condyles, 4.0)
    out: np.ndarray = np.maximum(bone, RESECTION_Z - z)
    return out


def mesh_of(sdf: Callable[[np.ndarray], np.ndarray], lo: tuple[float, float, float], hi: tuple[float, float, float], step: float = STEP_MM) -> object:
    """Marching cubes of sdf's zero level over a box (mm), outward-facing and watertight."""
    import trimesh
    from skimage import measure

    # Nodes off the shapes' planes (0.37 of a step), so no node is exactly on the surface.
    axes = [np.arange(lo[i] - 1.63 * step, hi[i] + 2 * step, step) for i in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
    verts, faces, _, _ = measure.marching_cubes(sdf(grid), level=0.0, spacing=(step, step, step), gradient_direction="ascent")
    mesh = trimesh.Trimesh(verts + np.array([a[0] for a in axes]), faces, process=True)
    if mesh.volume < 0:
        mesh.invert()
    assert mesh.is_watertight and mesh.is_winding_consistent, "marching cubes left a hole"
    return mesh


#: The tibial contour (plateau.toml's points, mm) and the plateau mesh's profile (mm).
TIBIAL_POINTS = ((-28, -4), (-22, -14), (-10, -18), (0, -12), (10, -18), (22, -14), (28, -4), (24, 8), (12, 14), (0, 12), (-12, 14), (-24, 8))
PLATEAU_SCALE = 1.3
PLATEAU_RIM = 2.0
PLATEAU_TAPER = 25.0
PLATEAU_SHAFT_RADIUS = 14.0
PLATEAU_DEPTH = 40.0


def tibial_plateau(sections: int = 64) -> object:
    """The lofted plateau: rings of `sections` points, each the contour's polar radius (a periodic
    spline through its points' radii, star-shaped about the origin) blended into the shaft's
    circle, capped by fans at the top and bottom."""
    import trimesh
    from scipy.interpolate import CubicSpline

    pts = np.array(TIBIAL_POINTS, dtype=float) * PLATEAU_SCALE
    ang, rad = np.arctan2(pts[:, 1], pts[:, 0]), np.hypot(pts[:, 0], pts[:, 1])
    order = np.argsort(ang)
    ang, rad = ang[order], rad[order]
    spline = CubicSpline(np.r_[ang, ang[0] + 2 * np.pi], np.r_[rad, rad[0]], bc_type="periodic")
    theta = np.linspace(-np.pi, np.pi, sections, endpoint=False)
    contour = spline(theta)
    rings = []
    rim = np.linspace(0.0, np.pi / 2, 5)  # the rim's quarter circle, from the top face down
    depths = list(PLATEAU_RIM * (1 - np.cos(rim)))
    inset = list(PLATEAU_RIM * (1 - np.sin(rim)))
    for d in np.linspace(PLATEAU_RIM, PLATEAU_RIM + PLATEAU_TAPER, 9)[1:]:
        depths.append(float(d))
        inset.append(0.0)
    depths += [PLATEAU_DEPTH - 5.0, PLATEAU_DEPTH]
    inset += [0.0, 0.0]
    for d, i in zip(depths, inset, strict=True):
        b = float(np.clip((d - PLATEAU_RIM) / PLATEAU_TAPER, 0.0, 1.0))
        b = 0.5 - 0.5 * np.cos(np.pi * b)  # a smooth taper
        r = (1 - b) * contour + b * PLATEAU_SHAFT_RADIUS - i
        rings.append(np.column_stack((r * np.cos(theta), r * np.sin(theta), np.full(sections, -d))))
    verts = np.vstack([*rings, [[0.0, 0.0, 0.0], [0.0, 0.0, -PLATEAU_DEPTH]]])
    top, bottom = len(verts) - 2, len(verts) - 1
    faces = []
    for k in range(len(rings) - 1):
        for j in range(sections):
            a, b2 = k * sections + j, k * sections + (j + 1) % sections
            faces += [(a, a + sections, b2), (b2, a + sections, b2 + sections)]
    last = (len(rings) - 1) * sections
    for j in range(sections):
        faces += [(top, j, (j + 1) % sections), (bottom, last + (j + 1) % sections, last + j)]
    mesh = trimesh.Trimesh(verts, np.array(faces), process=True)
    if mesh.volume < 0:
        mesh.invert()
    assert mesh.is_watertight and mesh.is_winding_consistent, "the loft left a hole"
    return mesh


def make(out: Path = HERE) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    shapes = {
        "tibial_pocket.stl": (pocket_sdf, (-POCKET_HALF[0], -POCKET_HALF[1], POCKET_FLOOR), (POCKET_HALF[0], POCKET_HALF[1], POCKET_TOP)),
        "resected_bone.stl": (bone_sdf, (-21.0, -15.0, RESECTION_Z), (21.0, 15.0, 30.0)),
    }
    written = []
    for name, (sdf, lo, hi) in shapes.items():
        mesh = mesh_of(sdf, lo, hi)
        path = out / name
        mesh.export(str(path))  # type: ignore[attr-defined]
        written.append(path)
    path = out / "tibial_plateau.ply"
    tibial_plateau().export(str(path))  # type: ignore[attr-defined]
    return [*written, path]


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    ap.add_argument("--out", type=Path, default=HERE, help="folder for the STL files (default: knee_ctl/scenarios/meshes)")
    for path in make(ap.parse_args(argv).out):
        print(path)


if __name__ == "__main__":
    main()
