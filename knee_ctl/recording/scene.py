"""The 3D scene in the base frame (``foxglove.SceneUpdate``) and the joints' frames
(``foxglove.FrameTransforms``), built from a state row.

The arm is drawn as solid parts hung on the joints' /tf frames (the URDF's): the Z column's
carriage, the upper arm (a box of length l1 from the shoulder, the elbow joint at its end) and
the forearm (a box of length l2 from the elbow), so that a viewer moves them as the frames move
(eq. 6.1: the elbow at l1·(cos θ1, sin θ1), the cutter at the forward kinematics); the cutter as
a sphere on its own frame; the constraint's zone II/III boundary and zone I/II surface as the outlines of
horizontal slices through its monitor region, stacked; the position monitor's region (2.4
layer 3) as its cylinder; the region cut so far as the voxels the cutter centre passed
through while the spindle was on.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import shapely
from foxglove.messages import (
    Color,
    CubePrimitive,
    CylinderPrimitive,
    Duration,
    FrameTransform,
    FrameTransforms,
    LinePrimitive,
    LinePrimitiveLineType,
    Point3,
    Pose,
    Quaternion,
    SceneEntity,
    SceneUpdate,
    SpherePrimitive,
    Timestamp,
    Vector3,
)

from knee_ctl.arm.kinematics import Arm
from knee_ctl.config.resolved import Resolved
from knee_ctl.constraint import Constraint
from knee_ctl.constraint.base import ZONE_BOUNDARY
from knee_ctl.recording.channels import BASE_FRAME
from knee_ctl.wire.messages import COL, STATE

#: Slices of the constraint drawn between its monitor region's floor and top.
SLICES = 9
#: Edge of a voxel of the region cut so far, m.
CUT_VOXEL_M = 1e-3
#: The cutter's drawn diameter, m (a 6 mm burr).
CUTTER_DIAMETER_M = 6e-3
#: The cutter's /tf frame (the URDF's tool link), on which the scene hangs its sphere.
CUTTER_FRAME = "cutter"
#: How far a drawn outline may stray from the slice's own polyline, m: a hundredth of the
#: boundary line's width.
DRAW_TOLERANCE_M = 1.5e-5

CUTTER_ID, BOUNDARY_ID, ZONE2_ID, MONITOR_ID, CUT_ID = "cutter", "boundary", "zone2", "monitor_region", "cut"
#: The arm's parts: (entity id, the /tf frame it hangs on).
CARRIAGE_ID, UPPER_ARM_ID, FOREARM_ID = "carriage", "upper_arm", "forearm"
#: The links' cross-section (width, height) and the joints' diameter, m: drawn, not the rig's.
LINK_SECTION_M = (0.03, 0.02)
JOINT_DIAMETER_M = 0.04

_RED = Color(r=0.85, g=0.15, b=0.15, a=1.0)
_AMBER = Color(r=0.95, g=0.65, b=0.1, a=0.8)
_GREY = Color(r=0.5, g=0.55, b=0.6, a=1.0)
_BLUE = Color(r=0.2, g=0.45, b=0.9, a=1.0)
_MONITOR = Color(r=0.3, g=0.7, b=0.9, a=0.12)
_CUT = Color(r=0.9, g=0.85, b=0.7, a=0.9)


def timestamp(ns: int) -> Timestamp:
    return Timestamp(sec=ns // 1_000_000_000, nsec=ns % 1_000_000_000)


def _pose(x: float = 0.0, y: float = 0.0, z: float = 0.0, yaw: float = 0.0) -> Pose:
    return Pose(position=Vector3(x=x, y=y, z=z), orientation=Quaternion(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)))


def drawn(line: np.ndarray) -> np.ndarray:
    """A slice's polyline as drawn: its own vertices, those the eye cannot miss (Douglas–Peucker
    within DRAW_TOLERANCE_M; a traced contour's densified curve has hundreds of thousands)."""
    pts = np.asarray(line, dtype=float)[:, :2]
    if len(pts) <= 2:
        return pts
    kept = shapely.simplify(shapely.LineString(pts), DRAW_TOLERANCE_M, preserve_topology=False)
    return np.asarray(shapely.get_coordinates(kept))


def _outlines(constraint: Constraint) -> tuple[list[Point3], list[Point3]]:
    """The zone II/III boundary's and the zone I/II surface's slices, as line-list points."""
    reg = constraint.monitor_region()
    boundary: list[Point3] = []
    zone2: list[Point3] = []
    for z in np.linspace(reg["z_min_m"], reg["z_max_m"], SLICES):
        zf = float(z)
        for label, line in constraint.outline(zf):
            pts = drawn(line).tolist()
            segs = boundary if label == ZONE_BOUNDARY else zone2
            for (ax, ay), (bx, by) in itertools.pairwise(pts):
                segs += [Point3(x=ax, y=ay, z=zf), Point3(x=bx, y=by, z=zf)]
    return boundary, zone2


class Scene:
    """The scene's geometry for one run: the static parts built once, the cut region grown
    from the states it is shown."""

    def __init__(self, resolved: Resolved, arm: Arm, constraint: Constraint):
        self.arm = arm
        self.constraint = constraint
        self.boundary, self.zone2 = _outlines(constraint)
        m = resolved.target.monitor.region
        self.monitor = (float(m.centre_m[0]), float(m.centre_m[1]), float(m.radius_m), float(m.z_min_m), float(m.z_max_m))
        self.cut: set[tuple[int, int, int]] = set()

    def set_constraint(self, constraint: Constraint) -> None:
        """A constraint swapped in during the run (drawn in the live view): its boundary and
        zone I/II surface replace the old ones in the static entities from now on."""
        self.constraint = constraint
        self.boundary, self.zone2 = _outlines(constraint)

    @staticmethod
    def cut_voxels(rows: np.ndarray, xyz: np.ndarray) -> tuple[np.ndarray, list[tuple[int, int, int]]]:
        """The voxels the cutter passed through where the spindle was driven in `rows` (`xyz`:
        their cutter positions): the row at which each is entered, and the voxel. Ticks in a
        row mostly share one: only the changes are kept (the region is a set)."""
        at = np.nonzero((rows[:, COL["flags"]].astype(np.int64) & STATE["CUTTER_ON"]) != 0)[0]
        voxels = np.floor(xyz[at] / CUT_VOXEL_M).astype(np.int64)
        changed = np.ones(len(at), dtype=bool)
        changed[1:] = np.any(voxels[1:] != voxels[:-1], axis=1)
        return at[changed], list(map(tuple, voxels[changed].tolist()))

    def arm_entities(self, row: np.ndarray, ns: int) -> list[SceneEntity]:
        """What moves: the cutter, hung on its /tf frame (a viewer places it, and the arm's parts,
        where the joints' frames put them; see ``link_entities``)."""
        d = CUTTER_DIAMETER_M
        return [SceneEntity(timestamp=timestamp(ns), frame_id=CUTTER_FRAME, id=CUTTER_ID, spheres=[SpherePrimitive(pose=_pose(0.0, 0.0, 0.0), size=Vector3(x=d, y=d, z=d), color=_BLUE)])]

    def link_entities(self, ns: int) -> list[SceneEntity]:
        """The arm's parts, each fixed in its joint's /tf frame: the carriage on the Z column,
        the upper arm from the shoulder (θ1) to the elbow, the forearm from the elbow (θ2) to
        the cutter. Fixed in their frames, they are sent with the static parts."""
        t, forever = timestamp(ns), Duration(sec=0, nsec=0)
        w, h = LINK_SECTION_M
        j = JOINT_DIAMETER_M
        joint = CylinderPrimitive(pose=_pose(0.0, 0.0, 0.0), size=Vector3(x=j, y=j, z=1.5 * h), bottom_scale=1.0, top_scale=1.0, color=_GREY)

        def link(length: float) -> CubePrimitive:
            return CubePrimitive(pose=_pose(length / 2, 0.0, 0.0), size=Vector3(x=length, y=w, z=h), color=_GREY)

        return [
            SceneEntity(timestamp=t, frame_id="carriage", id=CARRIAGE_ID, lifetime=forever, cylinders=[joint]),
            SceneEntity(timestamp=t, frame_id="shoulder", id=UPPER_ARM_ID, lifetime=forever, cubes=[link(self.arm.l1_m)]),
            SceneEntity(timestamp=t, frame_id="elbow", id=FOREARM_ID, lifetime=forever, cubes=[link(self.arm.l2_m)], cylinders=[joint]),
        ]

    def static_entities(self, ns: int) -> list[SceneEntity]:
        """The arm's parts, the boundary, the zone II surface, the monitor region: the same all
        run long (the parts in their frames), re-sent now and then so a viewer that seeks has them."""
        t, forever = timestamp(ns), Duration(sec=0, nsec=0)
        cx, cy, r, z0, z1 = self.monitor
        return [
            *self.link_entities(ns),
            SceneEntity(
                timestamp=t, frame_id=BASE_FRAME, id=BOUNDARY_ID, lifetime=forever, lines=[LinePrimitive(type=LinePrimitiveLineType.LineList, thickness=0.0015, points=self.boundary, color=_RED)]
            ),
            SceneEntity(timestamp=t, frame_id=BASE_FRAME, id=ZONE2_ID, lifetime=forever, lines=[LinePrimitive(type=LinePrimitiveLineType.LineList, thickness=0.001, points=self.zone2, color=_AMBER)]),
            SceneEntity(
                timestamp=t,
                frame_id=BASE_FRAME,
                id=MONITOR_ID,
                lifetime=forever,
                cylinders=[CylinderPrimitive(pose=_pose(cx, cy, (z0 + z1) / 2), size=Vector3(x=2 * r, y=2 * r, z=z1 - z0), bottom_scale=1.0, top_scale=1.0, color=_MONITOR)],
            ),
        ]

    def cut_entity(self, ns: int) -> SceneEntity:
        v = CUT_VOXEL_M
        cubes = [CubePrimitive(pose=_pose((i + 0.5) * v, (j + 0.5) * v, (k + 0.5) * v), size=Vector3(x=v, y=v, z=v), color=_CUT) for i, j, k in sorted(self.cut)]
        return SceneEntity(timestamp=timestamp(ns), frame_id=BASE_FRAME, id=CUT_ID, cubes=cubes)

    def update(self, row: np.ndarray, ns: int, static: bool, cut: bool) -> SceneUpdate:
        entities = self.arm_entities(row, ns)
        if static:
            entities += self.static_entities(ns)
        if cut:
            entities.append(self.cut_entity(ns))
        return SceneUpdate(entities=entities)

    def transforms(self, row: np.ndarray, ns: int) -> FrameTransforms:
        """The URDF's frames (knee_ctl.recording.urdf): base → carriage (the Z screw), carriage →
        shoulder (θ1 about z), shoulder → elbow (l1 along x, then θ2), elbow → cutter (l2 along x)."""
        q = row[COL["q0"] : COL["q0"] + 3]
        t = timestamp(ns)

        def tf(parent: str, child: str, x: float, z: float, yaw: float) -> FrameTransform:
            return FrameTransform(
                timestamp=t,
                parent_frame_id=parent,
                child_frame_id=child,
                translation=Vector3(x=x, y=0.0, z=z),
                rotation=Quaternion(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)),
            )

        return FrameTransforms(
            transforms=[
                tf(BASE_FRAME, "carriage", 0.0, float(q[2]), 0.0),
                tf("carriage", "shoulder", 0.0, 0.0, float(q[0])),
                tf("shoulder", "elbow", self.arm.l1_m, 0.0, float(q[1])),
                tf("elbow", CUTTER_FRAME, self.arm.l2_m, 0.0, 0.0),
            ]
        )
