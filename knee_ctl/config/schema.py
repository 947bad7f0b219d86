"""The scenario file's schema: one frozen class per TOML table, in the file's own units.

Each field is declared once, here: its type, unit (in its name, and in `unit` for the
reference), default and bounds. The loader's checks (:mod:`knee_ctl.config.check`), the
scenario reference (`docs/scenario.md`) and the JSON Schema for TOML editors
(`knee-ctl schema`) are all read from these declarations. Bounds that depend on another field
(Ts2 below Ts1, θ̇'s filter below Nyquist, …) are checked when the scenario is resolved
(:mod:`knee_ctl.config.resolve`).
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

import msgspec
from msgspec import Meta

from knee_ctl import _native
from knee_ctl.config import target_limits
from knee_ctl.config.input_bounds import CONSTRAINT_MAX_SLICES


def field(description: str, unit: str = "", *, message: str | None = None, check: dict[str, Any] | None = None, default_text: str | None = None, **bounds: float) -> Meta:
    """A field's description, unit and bounds. `message` replaces the generic one for any bad
    value of the field; `check` names a check of its own (see `knee_ctl.config.check`);
    `default_text` is the reference's default where it is not one value."""
    extra: dict[str, Any] = {"unit": unit}
    limits_: dict[str, Any] = dict(bounds)
    if message is not None:
        extra["message"] = message
    if check is not None:
        extra["check"] = check
    if default_text is not None:
        extra["default_text"] = default_text
    return Meta(description=description, extra=extra, **limits_)


class Table(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """A TOML table: immutable, unknown keys refused."""


NonNeg = Annotated[float, Meta(ge=0.0)]
Vec3 = tuple[float, float, float]
Gains3 = tuple[NonNeg, NonNeg, NonNeg]
Gains2 = tuple[NonNeg, NonNeg]
Angle = Annotated[float, Meta(ge=-360.0, le=360.0)]


# --- top level, [rates], [rig] ---------------------------------------------------------------


class Rates(Table, frozen=True, kw_only=True):
    ts1_ms: Annotated[
        float, field("Ts1, the host's period; when not a whole multiple of Ts2, the target wakes the host at the first tick after each multiple of Ts1 on its own clock", "ms", gt=0.0)
    ] = 5.0
    ts2_us: Annotated[float, field("Ts2, the target's period, shorter than Ts1", "µs", ge=target_limits.TS2_S_MIN * 1e6, le=target_limits.TS2_S_MAX * 1e6)] = 625.0
    host_delay_ticks: Annotated[int, field("lockstep: the tick of the host period at which the command lands (1 = as in the real-time run); at most ⌊Ts1/Ts2⌋", "ticks", ge=1)] = 1
    allow_equal_rates: Annotated[bool, field("permit Ts2 = Ts1 (one inner tick per host period) for the lockstep study of Fig. 6.11, which goes unstable; `knee-ctl run` refuses it", "bool")] = False


class Rig(Table, frozen=True, kw_only=True):
    file: Annotated[
        str, field('`"thesis"` (`firmware_sim/rigs/thesis_3dof.toml`) or the path of a rig TOML (relative to the scenario file)', message='give "thesis" or the path of a rig TOML file')
    ] = "thesis"


# --- [constraint] ----------------------------------------------------------------------------

ZRange = Annotated[tuple[float, float], field("floor and ceiling relative to the start height", "mm")]
RadiusMm = Annotated[float, field("the zone II/III boundary's radius", "mm", gt=0.0)]
OffsetMm = Annotated[Vec3, field("the shape's offset from the constraint's centre", "mm")]
Points2 = Annotated[
    tuple[tuple[float, ...], ...],
    field(
        "≥ 4 `[x, y]` pairs relative to the centre, densified by the B-spline of 5.1–5.2 (a ray from the centre may cross the curve several times: 5.1.1 note 1)",
        "mm",
        check={"points": [2], "least": 1},
    ),
]
Points23 = Annotated[tuple[tuple[float, ...], ...], field("≥ 2 `[x, y]` or `[x, y, z]` path points relative to the centre", "mm", check={"points": [2, 3], "least": 2})]
Z_RANGE_DEFAULT = (-25.0, 25.0)


class Slice(Table, frozen=True, kw_only=True):
    """One `[[constraint.slices]]`: a closed curve at a height."""

    z_mm: Annotated[float, field("the slice's height relative to the start height (increasing, equally spaced)", "mm")]
    radius_mm: Annotated[float, field("a circular slice's radius (instead of points_mm)", "mm", gt=0.0)] | None = None
    points_mm: Points2 | None = None


class PartBase(Table, tag_field="kind", frozen=True, kw_only=True):
    """One `[[constraint.parts]]` of a composite: a solid primitive (mm) in the constraint's frame."""

    offset_mm: OffsetMm = (0.0, 0.0, 0.0)


class ColumnPart(PartBase, tag="column", frozen=True, kw_only=True):
    radius_mm: RadiusMm
    z_range_mm: ZRange = Z_RANGE_DEFAULT


class ConePart(PartBase, tag="cone", frozen=True, kw_only=True):
    radius_top_mm: Annotated[float, field("the cone's radius at the top of z_range_mm", "mm", gt=0.0)]
    radius_bottom_mm: Annotated[float, field("the cone's radius at the bottom of z_range_mm", "mm", ge=0.0)] = 0.0
    z_range_mm: ZRange = Z_RANGE_DEFAULT


Facing = Annotated[Literal["down", "up"], field('`"down"` (a bowl) or `"up"`')]
HemisphereZ = Annotated[float, field("the hemisphere's centre height", "mm")]


class HemispherePart(PartBase, tag="hemisphere", frozen=True, kw_only=True):
    radius_mm: RadiusMm
    facing: Facing = "down"
    z_mm: HemisphereZ = 0.0


class BallPart(PartBase, tag="ball", frozen=True, kw_only=True):
    radius_mm: RadiusMm


Part = ColumnPart | ConePart | HemispherePart | BallPart


class ConstraintBase(Table, tag_field="type", frozen=True, kw_only=True):
    """[constraint]: any type, in its own frame (origin at `centre_mm` and the start height,
    rotated by `rotation_deg`)."""

    zone2_width_mm: Annotated[float, field("D, the width of zone II inside the boundary (5.1.1)", "mm", gt=0.0)]
    centre_mm: Annotated[
        Literal["start"] | tuple[float, float],
        field(
            "the origin of the constraint's frame (and the polar tables' centre): `\"start\"` (the cutter's first position) or `[x, y]` in the base frame; its z is the start height",
            "mm",
            message='give "start" or a list of 2 numbers [x, y] in mm',
        ),
    ] = "start"
    rotation_deg: Annotated[tuple[Angle, Angle, Angle], field("the frame's rotation about x, y, z (R = R_z R_y R_x; 5.1.1 note 3)", "deg", message="give angles in degrees between -360 and 360")] = (
        0.0,
        0.0,
        0.0,
    )
    delta_r_mm: Annotated[float, field("Δr: inside the boundary by less than this, the desired position snaps onto it (5.2.1)", "mm", ge=0.0)] = 0.2


class Circle(ConstraintBase, tag="circle", frozen=True, kw_only=True):
    """The circle of Fig. 7.12 (a closed volume, 5.1.1)."""

    radius_mm: RadiusMm
    z_range_mm: ZRange = Z_RANGE_DEFAULT


class Polygon(ConstraintBase, tag="points", frozen=True, kw_only=True):
    """A closed B-spline curve through points, extruded over z_range_mm (5.1.1)."""

    points_mm: Points2
    z_range_mm: ZRange = Z_RANGE_DEFAULT


class Slices(ConstraintBase, tag="slices", frozen=True, kw_only=True):
    """Closed curves at several heights, interpolated between them (5.1.1)."""

    slices: Annotated[
        tuple[Slice, ...],
        field(
            "≥ 2 `[[constraint.slices]]`, each with `z_mm` and `points_mm` or `radius_mm`",
            message=f"give at least two (at most {CONSTRAINT_MAX_SLICES}) [[constraint.slices]] tables, each with z_mm and points_mm (or radius_mm)",
            min_length=2,
            max_length=CONSTRAINT_MAX_SLICES,
        ),
    ]


class Trajectory(ConstraintBase, tag="trajectory", frozen=True, kw_only=True):
    """A groove along a path (5.1.2)."""

    points_mm: Points23
    width_mm: Annotated[float, field("the groove's width (its walls are width/2 from the path)", "mm", gt=0.0)]
    length_limit_mm: Annotated[float, field("the path is cut at this length", "mm", gt=0.0, default_text="none")] | None = None
    smooth: Annotated[bool, field("densify the path with the open B-spline (5.1.2), or keep the polyline", "bool")] = True


class Point(ConstraintBase, tag="point", frozen=True, kw_only=True):
    """A point held by position control, in a free region (2.5)."""

    point_mm: Annotated[Vec3, field("the point, relative to the centre", "mm")] = (0.0, 0.0, 0.0)
    capture_radius_mm: Annotated[float, field("the distance within which the robot holds the point (position control)", "mm", gt=0.0)] = 1.0
    free_radius_mm: Annotated[float, field("the free region about the point (the monitor's)", "mm", gt=0.0)] = 30.0


class Dome(ConstraintBase, tag="dome", frozen=True, kw_only=True):
    """A column less a hemisphere standing on its floor (Figs. 7.29–7.30)."""

    radius_mm: RadiusMm
    z_range_mm: ZRange = Z_RANGE_DEFAULT
    dome_radius_mm: Annotated[float, field("the hemisphere left standing on the column's floor (smaller than radius_mm)", "mm", gt=0.0)]


class Composite(ConstraintBase, tag="composite", frozen=True, kw_only=True):
    """A union, intersection or difference (the first part less the rest) of solid primitives."""

    op: Annotated[Literal["union", "intersection", "difference"], field("how the parts combine")]
    parts: Annotated[
        tuple[Part, ...],
        field(
            "≥ 2 `[[constraint.parts]]`, each a `kind` with that kind's fields",
            message="give at least two [[constraint.parts]] tables, each with a kind (column, cone, hemisphere, ball) and its sizes",
            min_length=2,
        ),
    ]


class Column(ConstraintBase, tag="column", frozen=True, kw_only=True):
    offset_mm: OffsetMm = (0.0, 0.0, 0.0)
    radius_mm: RadiusMm
    z_range_mm: ZRange = Z_RANGE_DEFAULT


class Cone(ConstraintBase, tag="cone", frozen=True, kw_only=True):
    """Fig. 7.28's cone."""

    offset_mm: OffsetMm = (0.0, 0.0, 0.0)
    radius_top_mm: Annotated[float, field("the cone's radius at the top of z_range_mm", "mm", gt=0.0)]
    radius_bottom_mm: Annotated[float, field("the cone's radius at the bottom of z_range_mm", "mm", ge=0.0)] = 0.0
    z_range_mm: ZRange = Z_RANGE_DEFAULT


class Hemisphere(ConstraintBase, tag="hemisphere", frozen=True, kw_only=True):
    offset_mm: OffsetMm = (0.0, 0.0, 0.0)
    radius_mm: RadiusMm
    facing: Facing = "down"
    z_mm: HemisphereZ = 0.0


class Mesh(ConstraintBase, tag="mesh", frozen=True, kw_only=True):
    """A triangle mesh (STL, OBJ, PLY) through a signed-distance table (docs/mesh.md): checked
    at load (watertight, consistently oriented, bounded), tabled once, cached on disk."""

    file: Annotated[str, field("the mesh file: an STL, OBJ or PLY path (relative to the scenario file)", message="give the path of an STL, OBJ or PLY file")]
    units: Annotated[Literal["mm", "m"], field('the mesh\'s length unit: `"mm"` or `"m"`')] = "mm"
    side: Annotated[Literal["inside", "outside"], field('`"inside"`: the region to cut is the mesh\'s inside; `"outside"`: the region kept free is the mesh itself (zone III inside it)')] = "inside"
    zone2_width_mm: Annotated[float, field("D, the width of zone II inside the boundary (5.1.1); the table is fine within max(2 mm, D) of the surface", "mm", gt=0.0, le=10.0)]


Constraint = Circle | Polygon | Slices | Trajectory | Point | Column | Cone | Hemisphere | Dome | Composite | Mesh
CONSTRAINT_TYPES = ("circle", "points", "slices", "trajectory", "point", "column", "cone", "hemisphere", "dome", "composite", "mesh")
PART_KINDS = ("column", "cone", "hemisphere", "ball")


# --- [strategy] ------------------------------------------------------------------------------

JointGains = Annotated[Gains3, field("per joint [joint 1, joint 2, Z]", "N·m/rad or N·m·s/rad (N/m, N·s/m for Z)")]


class StrategyBase(Table, tag_field="name", frozen=True, kw_only=True):
    """[strategy]: the force-control law and its gains (5.3–5.4). With units = "controller" every
    gain is in the thesis's DAC units (0.135 N·m each on joints 1–2, eq. 4.71)."""

    units: Annotated[Literal["si", "controller"], field('`"si"` or `"controller"` for every gain of the table')] = "si"
    kp_free: Annotated[Gains3, field("K_p in zone I, per joint", "N·m/rad (N/m for Z)")]
    kd_free: Annotated[Gains3, field("K_d in zone I, per joint", "N·m·s/rad (N·s/m for Z)")]
    kp_boundary: Annotated[Gains3, field("K_p in zone III (and at the zone II/III boundary), per joint", "N·m/rad (N/m for Z)")]
    kd_boundary: Annotated[Gains3, field("K_d in zone III (and at the zone II/III boundary), per joint", "N·m·s/rad (N·s/m for Z)")]
    inward_factor: Annotated[float, field("zone II gains moving back in, relative to moving out (Fig. 5.7)", "0–1", ge=0.0, le=1.0)] = 0.5
    ki: Annotated[Gains3, field("integral gain, zone III only", "N·m/(rad·s) per joint")] = (0.0, 0.0, 0.0)
    integral_limit: Annotated[Gains3, field("clamp of the integral term's output", "N·m, N·m, N")] = (0.5, 0.5, 5.0)
    integral_distance_mm: Annotated[float, field("integral action only this far into zone III (5.3.1.2 note, Fig. 6.9)", "mm", ge=0.0)] = 0.2
    integral_at: Annotated[
        Literal["target", "host"],
        field(
            'where the integral runs: `"target"`, the law\'s integrator every Ts2; `"host"`, summed by the interpreter every Ts1 '
            "from the state it saw and sent as feed-forward (the slow-rate integral of Fig. 6.9)"
        ),
    ] = "target"
    decoupling: Annotated[
        bool,
        field("add eq. 5.32's feed-forward τ_ff = M*θ̈_d + h* + f* from the host's model of the rig (`knee_ctl/arm/dynamics.py`), every Ts1", "bool", default_text="false (true for damping-decoupled)"),
    ] = False
    friction_compensation: Annotated[float, field("decoupling: the fraction of the rig's friction (viscous and Coulomb) that f* cancels", "0–1", ge=0.0, le=1.0)] = 1.0
    cutting_compensation_n_s_per_m: Annotated[float, field("decoupling: the mean cutting resistance f* cancels (B/2 for eq. 6.18's B × RAND)", "N·s/m", ge=0.0, le=1000.0)] = 0.0
    decoupling_filter_ms: Annotated[float, field("decoupling: θ̇_d is low-passed with this time constant before M*θ̈_d is formed (0 = a plain one-cycle difference)", "ms", ge=0.0, le=1000.0)] = 20.0


class ImplicitJoint(StrategyBase, tag="implicit-joint", frozen=True, kw_only=True):
    """Implicit force control with independent joint gains (5.3.1.1)."""


class ImplicitCartesian(StrategyBase, tag="implicit-cartesian", frozen=True, kw_only=True):
    """Implicit force control with Cartesian gains, [normal, tangent] at the boundary (5.3.1.2, 7.3.2)."""

    kpc_free: Annotated[float, field("Cartesian K_pc in zone I", "N/m", ge=0.0)] = 0.0
    kdc_free: Annotated[float, field("Cartesian K_dc in zone I", "N·s/m", ge=0.0)] = 100.0
    kpc_boundary: Annotated[Gains2, field("`[normal, tangent]` K_pc in zone III (7.3.2's Fig. 7.19)", "N/m")] = (16200.0, 13.5)
    kdc_boundary: Annotated[Gains2, field("`[normal, tangent]` K_dc in zone III (7.3.2's Fig. 7.19)", "N·s/m")] = (675.0, 337.5)
    kp_floor: Annotated[Gains2, field("no joint has both gains below these (7.3.2): K_p", "per joint 1–2")] = (50.0, 50.0)
    kd_floor: Annotated[Gains2, field("no joint has both gains below these (7.3.2): K_d", "per joint 1–2")] = (1.0, 1.0)
    damping_ratio_min: Annotated[float, field("the tangential K_dc at least this fraction of the normal one (7.3.2)", "0–1", ge=0.0, le=1.0)] = 0.5


#: Fig. 7.20's force filter defaults, in newtons (converted to gw with units = "controller").
FORCE_DEAD_ZONE_N = 0.3
FORCE_SATURATION_N = 15.0


class Damping(StrategyBase, tag="damping", frozen=True, kw_only=True):
    """Modified damping (5.4): the hand's force sets the desired velocity."""

    kf_free: Annotated[float, field("K_f of eq. 5.34 in zone I; (mm/s)/gw in controller units (6.2.2)", "(m/s)/N", ge=0.0)] = 0.002
    kf_boundary: Annotated[float, field("K_f of eq. 5.34 in zones II–III; (mm/s)/gw in controller units (6.2.2)", "(m/s)/N", ge=0.0)] = 0.001
    force_dead_zone: Annotated[float, field("Fig. 7.20's dead zone on the hand force (gw in controller units)", "N", ge=0.0, default_text=f"{FORCE_DEAD_ZONE_N:g} N")] | None = None
    force_saturation: Annotated[float, field("Fig. 7.20's saturation of the hand force (gw in controller units)", "N", gt=0.0, default_text=f"{FORCE_SATURATION_N:g} N")] | None = None
    normal_feedforward: Annotated[bool, field("cancel the normal force by θ̇_d2 (eq. 5.41), or leave it to position control", "bool")] = True


class DampingDecoupled(Damping, tag="damping-decoupled", frozen=True, kw_only=True):
    """Modified damping with eq. 5.32's decoupling feed-forward (Fig. 6.17); decoupling is always on."""

    decoupling: Annotated[bool, field('always true: modified damping with decoupling (use name = "damping" without it)', "bool")] = True


class WallStrategy(StrategyBase, tag="wall", frozen=True, kw_only=True):
    """Beyond the thesis: the free zone's gains everywhere, and the boundary held by the wall the
    target renders at the inner rate ([wall], always on with this strategy)."""

    kp_boundary: Annotated[Gains3, field("not used: the wall holds the boundary", "N·m/rad (N/m for Z)")] = (0.0, 0.0, 0.0)
    kd_boundary: Annotated[Gains3, field("not used: the wall holds the boundary", "N·m·s/rad (N·s/m for Z)")] = (0.0, 0.0, 0.0)
    normal_damping_n_s_per_m: Annotated[
        float, field("damping along the boundary's normal only, rising through zone II moving out (none moving in or along it), so the cutter meets the wall slowly", "N·s/m", ge=0.0, le=5000.0)
    ] = 500.0


Strategy = ImplicitJoint | ImplicitCartesian | Damping | DampingDecoupled | WallStrategy
STRATEGY_NAMES = ("implicit-joint", "implicit-cartesian", "damping", "damping-decoupled", "wall")


# --- [hand], [cutting] -----------------------------------------------------------------------


class HandBase(Table, tag_field="model", frozen=True, kw_only=True):
    """[hand]: the simulated operator's hand."""


class NoHand(HandBase, tag="none", frozen=True, kw_only=True):
    """No hand on the handle."""


class ScriptedHand(HandBase, tag="eq6.17", frozen=True, kw_only=True):
    """Eq. 6.17's scripted hand: toward the boundary, then along it with a random outward push."""

    force_n: Annotated[float, field("the push toward the boundary, then along it", "N", ge=0.0, le=200.0)] = 10.0
    noise_n: Annotated[float, field("the largest random outward push (× RAND)", "N", ge=0.0, le=200.0)] = 10.0
    start_s: Annotated[float, field("the hand takes the handle", "s", ge=0.0)] = 0.2
    resample_s: Annotated[float, field("RAND is redrawn this often", "s", gt=0.0)] = 0.005
    centre_mm: Annotated[tuple[float, float], field("the centre it circles (base frame)", "mm", default_text="the constraint's")] | None = None
    boundary_radius_mm: Annotated[float, field("the radius where it turns along the boundary", "mm", gt=0.0, default_text="the circle's, column's or dome's")] | None = None
    along_within_mm: Annotated[float, field("it turns along the boundary this far inside that radius (0: at it, as eq. 6.17 reads; a wall holds the cutter a hair inside)", "mm", ge=0.0)] = 0.0


#: The spring hand of eq. 5.49 that `knee-ctl run --live` uses when the scenario has none:
#: 1000 N/m pulls through the joints' stiction (≈ 3 N at the cutter) within 3 mm; the force
#: limit stays below the target's default safe level (safety.force_limit_n = 25 N).
SPRING_STIFFNESS_N_PER_M = 1000.0
SPRING_DAMPING_N_S_PER_M = 5.0
SPRING_FORCE_LIMIT_N = 15.0


class SpringHand(HandBase, tag="spring", frozen=True, kw_only=True):
    """Eq. 5.49: a spring–damper toward the hand position X_E2, which the live view's mouse (or a
    script) sets at run time over the `hand` service."""

    stiffness_n_per_m: Annotated[float, field("K_E2 of eq. 5.49", "N/m", gt=0.0, le=1e5)] = SPRING_STIFFNESS_N_PER_M
    damping_n_s_per_m: Annotated[float, field("the damper, on the cutter's velocity", "N·s/m", ge=0.0, le=1e4)] = SPRING_DAMPING_N_S_PER_M
    force_limit_n: Annotated[float, field("the hand's force is at most this (warned about at or above safety.force_limit_n)", "N", gt=0.0, le=200.0)] = SPRING_FORCE_LIMIT_N


class SpringHandEq549(SpringHand, tag="eq5.49", frozen=True, kw_only=True):
    """`model = "eq5.49"`: the same spring hand by its equation's number."""


Positive2 = tuple[Annotated[float, Meta(gt=0.0)], Annotated[float, Meta(gt=0.0)]]


class MillHand(HandBase, tag="mill", frozen=True, kw_only=True):
    """The milling hand (firmware_sim/src/mill.rs): a surgeon who cuts "little by little" (7.6),
    in passes over a region, layer by layer, each a raster whose lines push past the region's
    edge by a margin so that the constraint stops the cutter; a spring to a point that moves
    along the path at the feed and waits while the cutter lags behind it."""

    half_size_mm: Annotated[Positive2, field("the region's half-sizes in x and y (base frame): a box, or with round the ellipse in it", "mm")]
    depth_mm: Annotated[float, field("the depth below top_mm that the last layer reaches", "mm", gt=0.0, le=100.0)]
    centre_mm: Annotated[tuple[float, float], field("the region's centre (base frame)", "mm", default_text="the constraint's")] | None = None
    round: Annotated[bool, field("the region is the ellipse inscribed in the box (a disc when the half-sizes are equal)")] = False
    bottom_half_size_mm: Annotated[Positive2, field("the half-sizes at the last layer, linear between (a cone's taper)", "mm", default_text="half_size_mm")] | None = None
    top_mm: Annotated[float, field("where the first layer starts, relative to the start height (the material's top)", "mm", ge=-100.0, le=100.0)] = 0.0
    layer_mm: Annotated[float, field("each layer's depth (the last may be shallower)", "mm", ge=0.5, le=2.0)] = 1.0
    step_over_mm: Annotated[float, field("the raster's lines' spacing; under the cutter's diameter", "mm", gt=0.0, le=20.0)] = 3.0
    feed_mm_s: Annotated[float, field("the path's speed (7.5's working feed is 6–12 mm/s)", "mm/s", ge=1.0, le=20.0)] = 8.0
    margin_mm: Annotated[float, field("how far past the region's edge the lines reach: the constraint stops the cutter", "mm", ge=0.0, le=20.0)] = 1.0
    stiffness_n_per_m: Annotated[float, field("the spring to the path's point", "N/m", gt=0.0, le=1e5)] = 2000.0
    damping_n_s_per_m: Annotated[float, field("the damper, on the cutter's velocity", "N·s/m", ge=0.0, le=1e4)] = 5.0
    force_limit_n: Annotated[float, field("the spring's force is at most this", "N", gt=0.0, le=200.0)] = 15.0
    lag_mm: Annotated[float, field("the path's point waits while the cutter is this far behind it along the path; above margin_mm", "mm", gt=0.0, le=50.0)] = 3.0
    wait_s: Annotated[float, field("it waits at most this long at a time (a cutter that stays behind is held by the constraint, not slowed by the material)", "s", ge=0.0, le=60.0)] = 1.0
    noise_n: Annotated[float, field("each axis's noise is this × a uniform draw in (−1, 1)", "N", ge=0.0, le=50.0)] = 0.5
    resample_s: Annotated[float, field("the noise is redrawn this often", "s", gt=0.0)] = 0.005
    start_s: Annotated[float, field("the hand takes the handle", "s", ge=0.0)] = 0.2


Hand = NoHand | ScriptedHand | SpringHand | SpringHandEq549 | MillHand
HAND_MODELS = ("none", "eq6.17", "spring", "eq5.49", "mill")


#: The material model's bounds and defaults, from the simulated rig (firmware_sim/src/workpiece/),
#: so that the schema refuses, naming its own field, what the rig would refuse.
_CUT: dict[str, Any] = _native.CUTTING_LIMITS
_CUT_DEFAULTS: dict[str, Any] = _CUT["defaults"]
_CUTTER_DEFAULTS: dict[str, Any] = _CUT_DEFAULTS["cutter"]
_ENERGY_DEFAULTS: dict[str, float] = _CUT_DEFAULTS["specific_energy_j_per_m3"]


def _mm(key: str) -> dict[str, float]:
    """A length bound of the rig's, (low, high) in m, as the schema's mm bounds."""
    lo, hi = _CUT[key]
    return {"ge": lo * 1e3, "le": hi * 1e3}


def _bounds(name: str, scale: float = 1.0) -> dict[str, float]:
    lo, hi = _CUT["fields"][name]
    return {"ge": lo * scale, "le": hi * scale}


PoseRange = Annotated[float, Meta(ge=-_CUT["pose_max"] * 1e3, le=_CUT["pose_max"] * 1e3)]


class WorkpieceBase(Table, tag_field="kind", frozen=True, kw_only=True):
    """[cutting.workpiece]: the material the cutter removes, placed in the base frame (R = R_z R_y R_x)."""

    position_mm: Annotated[
        tuple[PoseRange, PoseRange, PoseRange],
        field(
            "the workpiece frame's origin in the base frame (block: the centre of its top face; femur: between the condyles at their tops; tibia: the plateau's centre; mesh: its file's origin)", "mm"
        ),
    ]
    rotation_deg: Annotated[tuple[Angle, Angle, Angle], field("the workpiece's rotation about x, y, z (R = R_z R_y R_x)", "deg", message="give angles in degrees between -360 and 360")] = (
        0.0,
        0.0,
        0.0,
    )


class BlockWorkpiece(WorkpieceBase, tag="block", frozen=True, kw_only=True):
    """7.5.1's block of one material (high-density polystyrene foam by default), lying below its frame's origin."""

    size_mm: Annotated[
        tuple[
            Annotated[float, Meta(gt=0.0, le=_CUT["block_side_max_m"] * 1e3)],
            Annotated[float, Meta(gt=0.0, le=_CUT["block_side_max_m"] * 1e3)],
            Annotated[float, Meta(gt=0.0, le=_CUT["block_side_max_m"] * 1e3)],
        ],
        field("the block's size along its x, y, z", "mm"),
    ]
    material: Annotated[Literal["foam", "cortical", "cancellous"], field("the block's material")] = "foam"


BoneScale = Annotated[float, field("the bone's size relative to an adult human's", "1 = adult", ge=_CUT["scale"][0], le=_CUT["scale"][1])]
CorticalMm = Annotated[float, field("the cortical shell's thickness over the cancellous interior (at most 10 mm times the scale)", "mm", gt=0.0, le=_CUT["cortical_max_m"] * 1e3 * _CUT["scale"][1])]
ShaftMm = Annotated[float, field("the shaft's length below the metaphysis", "mm", ge=0.0, le=_CUT["shaft_max_m"] * 1e3)]


class FemurWorkpiece(WorkpieceBase, tag="femur", frozen=True, kw_only=True):
    """A procedural distal femur, the knee's end up: two condyles over a metaphysis and a shaft (docs/bone.md)."""

    scale: BoneScale = 1.0
    cortical_thickness_mm: CorticalMm = 1.5
    shaft_length_mm: ShaftMm = 30.0


class TibiaWorkpiece(WorkpieceBase, tag="tibia", frozen=True, kw_only=True):
    """A procedural proximal tibia, the plateau up: a rounded plateau, the eminence, a metaphysis and a shaft (docs/bone.md)."""

    scale: BoneScale = 1.0
    cortical_thickness_mm: CorticalMm = 1.5
    shaft_length_mm: ShaftMm = 30.0


class MeshWorkpiece(WorkpieceBase, tag="mesh", frozen=True, kw_only=True):
    """Any closed triangle mesh (STL, OBJ, PLY) placed by the pose from its file's frame, voxelised before the first tick: a cortical shell over cancellous bone, or one material (docs/bone.md)."""

    file: Annotated[str, field("the mesh file: an STL, OBJ or PLY path (relative to the scenario file); closed (watertight)", message="give the path of an STL, OBJ or PLY file")]
    units: Annotated[Literal["mm", "m"], field('the mesh\'s length unit: `"mm"` or `"m"`')] = "mm"
    material: Annotated[
        Literal["bone", "foam", "cortical", "cancellous"],
        field('`"bone"`: a cortical shell of `shell_thickness_mm` over a cancellous interior; or the whole of one material'),
    ] = "bone"
    shell_thickness_mm: Annotated[float, field("the cortical shell's thickness below the mesh's surface (bone only)", "mm", gt=0.0, le=_CUT["cortical_max_m"] * 1e3 * _CUT["scale"][1])] = 1.5


Workpiece = BlockWorkpiece | FemurWorkpiece | TibiaWorkpiece | MeshWorkpiece
WORKPIECE_KINDS = ("block", "femur", "tibia", "mesh")

DiameterMm = Annotated[float, field("the cutter's diameter", "mm", default_text="`5` (end-mill), `6` (ball)", **_mm("diameter_m"))]
Flutes = Annotated[int, field("the cutting edges: the tooth-passing ripple is at rpm × flutes / 60", "integer", ge=_CUT["flutes"][0], le=_CUT["flutes"][1])]
Rpm = Annotated[float, field("the spindle's speed while it runs (the thesis's drill: 16,000 rpm without load, 7.5)", "rpm", **_bounds("spindle_rpm"))]


class CutterBase(Table, tag_field="kind", frozen=True, kw_only=True):
    """[cutting.cutter]: the cutter along the arm's z axis, its point at the cutter position."""

    flutes: Flutes = int(_CUTTER_DEFAULTS["flutes"])
    rpm: Rpm = float(_CUT_DEFAULTS["spindle_rpm"])


class EndMill(CutterBase, tag="end-mill", frozen=True, kw_only=True):
    """The thesis's flat-ended end mill (7.5, 5 mm): a cylinder of the flute length above its flat end; the point is the flat end's centre."""

    diameter_mm: DiameterMm = float(_CUTTER_DEFAULTS["diameter_m"]) * 1e3
    flute_length_mm: Annotated[float, field("the flutes' length above the flat end (the shank above them is not modelled)", "mm", **_mm("flute_length_m"))] = (
        float(_CUTTER_DEFAULTS["flute_length_m"]) * 1e3
    )


class BallCutter(CutterBase, tag="ball", frozen=True, kw_only=True):
    """A ball-ended burr: a sphere about the point."""

    diameter_mm: DiameterMm = 6.0


Cutter = EndMill | BallCutter
CUTTER_KINDS = ("end-mill", "ball")

EnergyJmm3 = Annotated[float, Meta(gt=0.0, le=_CUT["specific_energy_max_j_per_m3"] * 1e-9)]


class Materials(Table, frozen=True, kw_only=True):
    """[cutting.materials]: each material's specific cutting energy u (the force is u × removal rate ÷ edge speed; docs/bone.md gives the sources)."""

    foam_j_per_mm3: Annotated[EnergyJmm3, field("high-density polystyrene foam's u (calibrated to 7.5.1's 1.5 N at 6 mm/s)", "J/mm³")] = _ENERGY_DEFAULTS["foam"] * 1e-9
    cortical_j_per_mm3: Annotated[EnergyJmm3, field("cortical bone's u (set by chapter 8's 9 N rule)", "J/mm³")] = _ENERGY_DEFAULTS["cortical"] * 1e-9
    cancellous_j_per_mm3: Annotated[EnergyJmm3, field("cancellous bone's u (an estimate: 0.75 of cortical)", "J/mm³")] = _ENERGY_DEFAULTS["cancellous"] * 1e-9


class CuttingBase(Table, tag_field="model", frozen=True, kw_only=True):
    """[cutting]: the cutting model of the simulated rig; `model` may be left out for eq. 6.18."""


class Eq618Cutting(CuttingBase, tag="eq6.18", frozen=True, kw_only=True):
    """Eq. 6.18, the thesis's simulation model: −B × RAND × Ẋ while the spindle runs, material or not."""

    b_n_s_per_m: Annotated[float, field("B of eq. 6.18, the cutting resistance while the spindle runs (the thesis's Fig. 6.6 uses 10)", "N·s/m", ge=0.0)] = 0.0


class MaterialCutting(CuttingBase, tag="material", frozen=True, kw_only=True):
    """A workpiece of voxels that the running cutter removes, with a mechanistic cutting force from the material engaged (docs/bone.md)."""

    workpiece: Annotated[Workpiece, field("the material the cutter removes: the `[cutting.workpiece]` table")]
    cutter: Annotated[Cutter, field("the cutter: the `[cutting.cutter]` table", default_text="the thesis's 5 mm end mill")] = EndMill()
    materials: Annotated[Materials, field("the materials' specific cutting energies: the `[cutting.materials]` table", default_text="the defaults below")] = Materials()
    plan: Annotated[
        Literal["centre", "surface"],
        field(
            "how [constraint] states the plan the cut is measured against: `\"centre\"`, the thesis's, for the cutter's centre (the cut is the constraint grown by the cutter); "
            '`"surface"`, the surface to leave (the cutter\'s centre obeys it offset inward by the cutter: circle, column, trajectory and dome)'
        ),
    ] = "centre"
    voxel_mm: Annotated[float, field("the grid's voxel edge (the grid must fit 64 MiB)", "mm", **_mm("voxel_m"))] = float(_CUT_DEFAULTS["voxel_m"]) * 1e3
    thrust_share: Annotated[float, field("κ: the flutes' force along the cutter's axis as a share of their cutting force, + out of the cut (an estimate)", "", **_bounds("thrust_share"))] = float(
        _CUT_DEFAULTS["thrust_share"]
    )
    ripple_share: Annotated[float, field("r: the tooth-passing ripple's amplitude as a share of the cutting force (an estimate)", "", **_bounds("ripple_share"))] = float(_CUT_DEFAULTS["ripple_share"])
    lookahead_mm: Annotated[float, field("λ: how far in front of the cutter's surface the material is read (more where the voxels are coarse)", "mm", **_bounds("lookahead_m", 1e3))] = (
        float(_CUT_DEFAULTS["lookahead_m"]) * 1e3
    )
    contact_stiffness_n_per_m: Annotated[float, field("K_E1 of eq. 5.46: the stopped cutter's contact with uncut material (an estimate)", "N/m", **_bounds("contact_stiffness_n_per_m"))] = float(
        _CUT_DEFAULTS["contact_stiffness_n_per_m"]
    )
    contact_damping_n_s_per_m: Annotated[float, field("the stopped cutter's contact damping (an estimate)", "N·s/m", **_bounds("contact_damping_n_s_per_m"))] = float(
        _CUT_DEFAULTS["contact_damping_n_s_per_m"]
    )
    displacement: Annotated[Displacement, field("where the workpiece truly is: the `[cutting.displacement]` table", default_text="none: where the plan assumes")] | None = None


class DisplacementBase(Table, tag_field="kind", frozen=True, kw_only=True):
    """[cutting.displacement]: where the workpiece truly is; its [cutting.workpiece] pose is the nominal one, the plan's (docs/registration.md)."""


DisplacementDeg = Annotated[float, Meta(ge=-20.0, le=20.0)]
DisplacementMm = Annotated[float, Meta(ge=-20.0, le=20.0)]


class GivenDisplacement(DisplacementBase, tag="given", frozen=True, kw_only=True):
    """This displacement: turned about the workpiece's own origin by a rotation vector, then moved in the base frame."""

    rotation_deg: Annotated[tuple[DisplacementDeg, DisplacementDeg, DisplacementDeg], field("the rotation vector (its direction the axis, its size the angle; at most 20 in size)", "deg")] = (
        0.0,
        0.0,
        0.0,
    )
    translation_mm: Annotated[tuple[DisplacementMm, DisplacementMm, DisplacementMm], field("the move in the base frame (at most 20 in size)", "mm")] = (0.0, 0.0, 0.0)


class DrawnDisplacement(DisplacementBase, tag="drawn", frozen=True, kw_only=True):
    """Drawn from the run's seed by the rig: each part's direction uniform on the sphere, its size uniform up to its bound."""

    max_rotation_deg: Annotated[float, field("the largest rotation about the workpiece's origin", "deg", ge=0.0, le=20.0)] = 5.0
    max_translation_mm: Annotated[float, field("the largest move", "mm", ge=0.0, le=20.0)] = 5.0


Displacement = GivenDisplacement | DrawnDisplacement


Cutting = Eq618Cutting | MaterialCutting
CUTTING_MODELS = ("eq6.18", "material")
#: Tables whose tag may be left out, and the kind it then is: `[cutting]` without `model` is
#: eq. 6.18, as every scenario before the material model wrote it.
DEFAULT_TAGS: dict[str, tuple[str, str]] = {"cutting": ("model", "eq6.18")}


# --- [target], [safety], [peripherals], [realtime] -------------------------------------------


class Target(Table, frozen=True, kw_only=True):
    watchdog_ms: Annotated[float, field("no fresh command for this long: safe state", "ms", ge=target_limits.WATCHDOG_S_MIN * 1e3, le=target_limits.WATCHDOG_S_MAX * 1e3)] = 30.0
    velocity_filter_hz: Annotated[float, field("cut-off of θ̇'s first-order filter (below half the inner rate)", "Hz", gt=0.0)] = 150.0
    velocity_window_us: Annotated[
        float, field(f"θ̇ is the count difference over this span, then the filter (Ts2 to {target_limits.VELOCITY_WINDOW_TICKS_MAX}·Ts2)", "µs", le=target_limits.VELOCITY_WINDOW_S_MAX * 1e6)
    ] = 625.0
    effort_limit: Annotated[Gains3, field("the law's saturation per joint (at most what the DAC can command)", "N·m, N·m, N")] = (8.0, 8.0, 60.0)
    cutter: Annotated[bool, field("power the cutter while armed", "bool")] = True
    compute_delay_ticks: Annotated[
        float,
        field(
            "the simulated rig's computation delay: the part of Ts2 from a tick's read to its outputs taking effect "
            "(0: at once, as the thesis's simulation; 1: at the next tick); `knee-ctl stability` uses the same",
            "ticks",
            ge=0.0,
            le=1.0,
        ),
    ] = 0.0


class Safety(Table, frozen=True, kw_only=True):
    """The target's own checks (thesis 2.4, layers 1 and 3) and the gain bounds of eqs. 4.50/4.51."""

    force_limit_n: Annotated[float, field("hand force above this: cutter off, safe state (2.4 layer 1)", "N", gt=0.0, le=200.0)] = 25.0
    monitor_margin_mm: Annotated[float, field("the independent position monitor's region reaches this far beyond the constraint (2.4 layer 3)", "mm", gt=0.0, le=100.0)] = 3.0
    gain_bounds: Annotated[Literal["warn", "refuse", "ignore"], field("eqs. 4.50/4.51 on the boundary gains")] = "warn"
    resonance_hz: Annotated[float, field("the mechanism's lowest resonance, for eq. 4.51", "Hz", gt=0.0)] = 120.0
    coupled_stability: Annotated[Literal["warn", "refuse", "ignore"], field("zone III's gains against the coupled arm's sampled loop at every boundary configuration within reach (docs/tools.md)")] = (
        "warn"
    )


Script = Annotated[
    tuple[tuple[NonNeg, bool], ...],
    field(
        "the emulated switch's script: [time_s, pressed] changes in time order",
        "[[time_s, pressed], …]",
        message="give a list of [time_s, pressed] pairs in time order, e.g. [[0.0, true], [2.0, false]]",
    ),
]


class Peripherals(Table, frozen=True, kw_only=True):
    """The handpiece over CAN (2.4, layer 2) and, for the simulated rig, its emulated devices."""

    can: Annotated[str, field('`"virtual"` (a private in-process bus), `"none"`, or `INTERFACE:CHANNEL`', message='give "none", "virtual" or INTERFACE:CHANNEL')] = "virtual"
    devices: Annotated[Literal["emulated", "external"], field("emulated handle, spindle and e-stop in the handpiece process, or external ones")] = "emulated"
    deadman: Script = ((0.0, True),)
    estop: Script = ()
    heartbeat_timeout_ms: Annotated[float, field("a device silent for this long is lost: safe state (`heartbeat`)", "ms", ge=20.0, le=2000.0)] = 100.0
    service_timeout_ms: Annotated[float, field("the target goes safe (`handpiece`) when the handpiece process has published nothing valid for this long", "ms", ge=10.0, le=1000.0)] = 50.0
    spindle_rpm: Annotated[float, field("the spindle speed commanded while cutting", "rpm", ge=0.0, le=24000.0)] = 12000.0


Cpu = Annotated[
    Literal["auto", "none"] | Annotated[int, Meta(ge=0)], field('`"auto"` (target on the last CPU, host on the first), `"none"`, or a CPU number', message='give "auto", "none" or a CPU number')
]


class Realtime(Table, frozen=True, kw_only=True):
    """How the target and host processes ask the OS for real-time service; each request falls back with a
    warning when the OS refuses it."""

    target_fifo_priority: Annotated[int, field("SCHED_FIFO priority of the target loop; 0 for the normal scheduler", "0–99", ge=0, le=99)] = 80
    target_cpu: Cpu = "auto"
    host_cpu: Cpu = "auto"
    lock_memory: Annotated[bool, field("mlockall in the target", "bool")] = True
    spin_us: Annotated[float, field("sleep to this long before each deadline, then spin (below 0.9·Ts2)", "µs", ge=0.0)] = 50.0


# --- [wall] ----------------------------------------------------------------------------------


class Wall(Table, frozen=True, kw_only=True):
    """[wall]: a unilateral wall the target renders at the inner rate against the host's local
    model of the boundary (the nearest boundary point and its normal, moved every Ts1), with a
    passivity observer keeping the contact passive. It adds to any strategy's law; the
    thesis's strategies run without it."""

    enabled: Annotated[bool, field("render the wall every Ts2", "bool")] = False
    stiffness_n_per_m: Annotated[float, field("the wall's stiffness along the boundary's normal", "N/m", ge=0.0, le=target_limits.WALL_STIFFNESS_N_PER_M_MAX)] = 2.0e5
    damping_n_s_per_m: Annotated[float, field("the wall's damping along the normal (never pulling the cutter back in)", "N·s/m", ge=0.0, le=target_limits.WALL_DAMPING_N_S_PER_M_MAX)] = 200.0
    hand_force_share: Annotated[
        float,
        field(
            "the share of the hand's measured outward push the wall takes up at its surface (eq. 5.39 at the inner rate): 1 holds a steady push on the surface, 0 leaves it to the spring (F/k past)",
            "0–1",
            ge=0.0,
            le=target_limits.WALL_HAND_FORCE_SHARE_MAX,
        ),
    ] = 1.0


# --- [friction_compensation] ----------------------------------------------------------------

Positive3 = tuple[Annotated[float, Meta(gt=0.0)], Annotated[float, Meta(gt=0.0)], Annotated[float, Meta(gt=0.0)]]


class FrictionCompensation(Table, frozen=True, kw_only=True):
    """[friction_compensation]: beyond the thesis, a free zone that feels free. In zone I the
    target cancels a share of the rig's identified joint friction (sliding, and stiction by the
    hand's force at the sensor), leaving the rest to stop a joint the hand lets go of. With
    [wall] it does so in every zone: the wall holds the boundary, so friction need not, and the
    cutter slides along the wall as freely as in zone I.
    `knee-ctl identify --friction` measures the model and prints this table."""

    enabled: Annotated[bool, field("cancel part of the joints' friction in zone I (in every zone with [wall])", "bool")] = False
    share: Annotated[float, field("the share of the model cancelled; below 1, so a joint the hand lets go of still stops", "0–1", ge=0.0, le=target_limits.FRICTION_SHARE_MAX)] = 0.85
    coulomb_effort: Annotated[Gains3 | None, field("the joints' sliding friction, from `knee-ctl identify --friction`", "N·m, N·m, N")] = None
    stiction_effort: Annotated[Gains3 | None, field("the joints' break-away level (at least the sliding one), from `knee-ctl identify --friction`", "N·m, N·m, N")] = None
    velocity_band: Annotated[Positive3, field("below this speed a joint counts as still (stiction by the hand's force), above it as sliding", "rad/s, rad/s, m/s")] = (0.05, 0.05, 0.01)


# --- the file --------------------------------------------------------------------------------


class Registration(Table, frozen=True, kw_only=True):
    """[registration]: before cutting, touch the bone, fit the plan to it, check it (docs/registration.md); the cutter is armed only if it passes. Needs the material model with a femur or tibia."""

    touches: Annotated[
        Literal["computed", "arm"],
        field('`"computed"`: each touch modelled from the bone where it is; `"arm"`: made by the rig\'s probing hand, captured by the host\'s contact rule (a ball cutter of radius probe_radius_mm)'),
    ] = "computed"
    landmarks: Annotated[int, field("landmarks touched first, paired with the plan's", "integer", ge=3, le=6)] = 4
    surface_points: Annotated[int, field("surface points touched after them, for ICP", "integer", ge=6, le=40)] = 20
    probe_radius_mm: Annotated[float, field("the probe's ball tip: its centre is what the encoders give", "mm", ge=0.25, le=5.0)] = 1.0
    landmark_sigma_mm: Annotated[float, field("how far from a landmark the eye finds it (one standard deviation, along the surface)", "mm", ge=0.0, le=5.0)] = 1.0
    noise_mm: Annotated[float, field("added noise on each touch, per axis (one standard deviation), beyond the encoders' counts", "mm", ge=0.0, le=1.0)] = 0.0
    fit_rms_max_mm: Annotated[float, field("the largest RMS of the surface points off the fitted bone that passes", "mm", gt=0.0, le=1.0)] = 0.3
    checkpoint_max_mm: Annotated[float, field("the largest distance of the checkpoint from where the fit puts it that passes", "mm", gt=0.0, le=1.0)] = 1.0
    bump_translation_mm: (
        Annotated[
            tuple[DisplacementMm, DisplacementMm, DisplacementMm],
            field("a scripted bump (a loose clamp): the bone moves by this after the first fit, before its checkpoint", "mm", default_text="none"),
        ]
        | None
    ) = None
    bump_rotation_deg: Annotated[tuple[DisplacementDeg, DisplacementDeg, DisplacementDeg], field("the bump's rotation vector about the bone's origin", "deg", default_text="none")] | None = None


class Scenario(Table, frozen=True, kw_only=True):
    """A scenario file. TOML, SI units unless a field's name says otherwise."""

    seed: Annotated[int, field("seeds the hand's and sensors' random draws; same seed, same lockstep run", "integer", ge=0, le=2**63 - 1)] = 1
    duration_s: Annotated[float, field("run length (the CLI's `--duration` overrides it)", "s", gt=0.0)] = 10.0
    rates: Rates = Rates()
    rig: Rig = Rig()
    constraint: Constraint
    strategy: Strategy
    hand: Hand = NoHand()
    cutting: Cutting = Eq618Cutting()
    target: Target = Target()
    safety: Safety = Safety()
    peripherals: Peripherals = Peripherals()
    realtime: Realtime = Realtime()
    wall: Wall = Wall()
    friction_compensation: FrictionCompensation = FrictionCompensation()
    registration: Registration | None = None  # none: the bone is where the plan assumes
