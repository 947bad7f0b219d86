"""The resolved scenario: every field checked and in SI units, as frozen typed classes.

This is what every module takes (`cfg.rates.ts1_s`), what the run folder stores as
`scenario.json` and what the target and host processes read back from there
(:func:`knee_ctl.config.load.read_resolved`, validated on the way in). The target's parts
(:class:`TargetConfig`, the hand, the cutting model) encode to the JSON the Rust target reads.
"""

from __future__ import annotations

from typing import Any, Literal

import msgspec

from knee_ctl.arm.rig_model import IoScales, RigModel

Vec2 = tuple[float, float]
Vec3 = tuple[float, float, float]


class Frozen(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """An immutable part of the resolved scenario."""


class Rates(Frozen, frozen=True, kw_only=True):
    ts1_s: float
    ts2_s: float
    ticks_per_host: int  # ⌊Ts1/Ts2⌋
    host_delay_ticks: int
    lockstep_only: bool
    #: Ts1 a whole multiple of Ts2 (else the target wakes the host after each multiple of Ts1).
    whole_ticks: bool = True


class StrategyConfig(Frozen, tag_field="name", frozen=True, kw_only=True):
    """[strategy] in SI: joint gains N·m/rad, N·m·s/rad (N/m, N·s/m for Z)."""

    kp_free: Vec3
    kd_free: Vec3
    kp_boundary: Vec3
    kd_boundary: Vec3
    inward_factor: float
    ki: Vec3
    integral_limit: Vec3
    integral_distance_m: float
    #: "target": the law's integrator every Ts2; "host": the interpreter's, every Ts1, as feed-forward.
    integral_at: str
    # Eq. 5.32's decoupling feed-forward from the host's model of the rig.
    decoupling: bool
    friction_compensation: float
    cutting_compensation_n_s_per_m: float
    decoupling_filter_s: float
    model: RigModel  # the host's model of the rig (knee_ctl.arm.dynamics reads it)
    ts1_s: float
    effort_limit: Vec3

    @property
    def name(self) -> str:
        """The strategy's name in the scenario file (its tag)."""
        return str(type(self).__struct_config__.tag)


class ImplicitJointConfig(StrategyConfig, tag="implicit-joint", frozen=True, kw_only=True):
    pass


class ImplicitCartesianConfig(StrategyConfig, tag="implicit-cartesian", frozen=True, kw_only=True):
    """Cartesian gains, N/m and N·s/m ([normal, tangent] at the boundary), 5.3.1.2 / 7.3.2."""

    kpc_free: float
    kdc_free: float
    kpc_boundary: Vec2
    kdc_boundary: Vec2
    kp_floor: Vec2
    kd_floor: Vec2
    damping_ratio_min: float


class DampingConfig(StrategyConfig, tag="damping", frozen=True, kw_only=True):
    """K_f in (m/s)/N (eq. 5.34), Fig. 7.20's force filter in N."""

    kf_free: float
    kf_boundary: float
    force_dead_zone_n: float
    force_saturation_n: float
    normal_feedforward: bool


class DampingDecoupledConfig(DampingConfig, tag="damping-decoupled", frozen=True, kw_only=True):
    pass


class WallStrategyConfig(StrategyConfig, tag="wall", frozen=True, kw_only=True):
    """The free zone's gains everywhere, damping along the normal moving out; the target's wall holds the boundary."""

    normal_damping_n_s_per_m: float


AnyStrategy = ImplicitJointConfig | ImplicitCartesianConfig | DampingConfig | DampingDecoupledConfig | WallStrategyConfig


class HandConfig(Frozen, tag_field="model", frozen=True, kw_only=True):
    @property
    def model(self) -> str:
        return str(type(self).__struct_config__.tag)


class NoHandConfig(HandConfig, tag="none", frozen=True, kw_only=True):
    pass


class ScriptedHandConfig(HandConfig, tag="eq6.17", frozen=True, kw_only=True):
    """Eq. 6.17's hand."""

    force_n: float
    noise_n: float
    centre_m: Vec2
    boundary_radius_m: float
    start_s: float
    resample_s: float
    along_within_m: float = 0.0


class SpringHandConfig(HandConfig, tag="spring", frozen=True, kw_only=True):
    """Eq. 5.49's spring–damper hand."""

    stiffness_n_per_m: float
    damping_n_s_per_m: float
    force_limit_n: float


class MillHandConfig(HandConfig, tag="mill", frozen=True, kw_only=True):
    """The milling hand (firmware_sim/src/mill.rs), base frame, SI."""

    centre_m: Vec2
    half_size_m: Vec2
    round: bool
    bottom_half_size_m: Vec2 | None
    top_m: float
    depth_m: float
    layer_m: float
    step_over_m: float
    feed_m_per_s: float
    margin_m: float
    stiffness_n_per_m: float
    damping_n_s_per_m: float
    force_limit_n: float
    lag_m: float
    wait_s: float
    noise_n: float
    resample_s: float
    start_s: float


AnyHand = NoHandConfig | ScriptedHandConfig | SpringHandConfig | MillHandConfig


class CuttingConfig(Frozen, tag_field="model", frozen=True, kw_only=True):
    """[cutting] in SI, encoded as the simulated rig's CuttingConfig JSON (firmware_sim/src/hand.rs)."""

    @property
    def model(self) -> str:
        return str(type(self).__struct_config__.tag)


class Eq618CuttingConfig(CuttingConfig, tag="eq6.18", frozen=True, kw_only=True):
    b_n_s_per_m: float  # eq. 6.18's B


class WorkpieceConfig(Frozen, tag_field="shape", frozen=True, kw_only=True):
    """The workpiece's pose: its frame's origin in the base frame (m) and R = Rz(γ) Ry(β) Rx(α) for [α, β, γ] (rad)."""

    position_m: Vec3
    rotation_rad: Vec3


class BlockConfig(WorkpieceConfig, tag="block", frozen=True, kw_only=True):
    size_m: Vec3
    material: Literal["foam", "cortical", "cancellous"]


class FemurConfig(WorkpieceConfig, tag="femur", frozen=True, kw_only=True):
    scale: float
    cortical_thickness_m: float
    shaft_length_m: float


class TibiaConfig(WorkpieceConfig, tag="tibia", frozen=True, kw_only=True):
    scale: float
    cortical_thickness_m: float
    shaft_length_m: float


class GridConfig(Frozen, tag_field="shape", tag="grid", frozen=True, kw_only=True):
    """Voxels made by the host (a closed mesh's, config/mesh_workpiece.py): `file` holds the
    grid's bytes in the rig's layout, the box from `origin_m` (the mesh already placed: no pose
    of its own), voxels of `voxel_m`, `dims` of them along x, y, z."""

    file: str
    origin_m: Vec3
    voxel_m: float
    dims: tuple[int, int, int]


AnyWorkpiece = BlockConfig | FemurConfig | TibiaConfig | GridConfig


class DisplacementConfig(Frozen, tag_field="kind", frozen=True, kw_only=True):
    """Where the workpiece truly is, relative to its nominal pose: the rig applies it."""


class GivenDisplacementConfig(DisplacementConfig, tag="given", frozen=True, kw_only=True):
    """Turned by `rotation_rad` (a rotation vector) about the workpiece's origin, then moved by `translation_m` in the base frame."""

    rotation_rad: Vec3
    translation_m: Vec3


class DrawnDisplacementConfig(DisplacementConfig, tag="drawn", frozen=True, kw_only=True):
    """Drawn by the rig from its seed within these bounds."""

    max_rotation_rad: float
    max_translation_m: float


AnyDisplacement = GivenDisplacementConfig | DrawnDisplacementConfig


class CutterConfig(Frozen, tag_field="kind", frozen=True, kw_only=True):
    diameter_m: float
    flutes: int

    @property
    def radius_m(self) -> float:
        return 0.5 * self.diameter_m


class EndMillConfig(CutterConfig, tag="end-mill", frozen=True, kw_only=True):
    """A flat-ended cylinder of `flute_length_m` above its point, the flat end's centre."""

    flute_length_m: float


class BallConfig(CutterConfig, tag="ball", frozen=True, kw_only=True):
    """A sphere about its point."""


AnyCutter = EndMillConfig | BallConfig


class SpecificEnergies(Frozen, frozen=True, kw_only=True):
    """u per material, J/m³."""

    foam: float
    cortical: float
    cancellous: float


class MaterialCuttingConfig(CuttingConfig, tag="material", frozen=True, kw_only=True):
    """The material model: a voxel workpiece that the running cutter removes (docs/bone.md)."""

    workpiece: AnyWorkpiece
    cutter: AnyCutter
    voxel_m: float
    spindle_rpm: float
    specific_energy_j_per_m3: SpecificEnergies
    thrust_share: float
    ripple_share: float
    lookahead_m: float
    contact_stiffness_n_per_m: float
    contact_damping_n_s_per_m: float
    displacement: AnyDisplacement | None = None


AnyCutting = Eq618CuttingConfig | MaterialCuttingConfig


class PlanConfig(Frozen, frozen=True, kw_only=True):
    """How the scenario states the plan the cut is measured against (the material model's
    `plan`): "centre", the constraint the cutter's centre obeys (the cut is it grown by the
    cutter); "surface", the surface to leave, `constraint` its SI description (the one the
    centre obeys is it offset inward by the cutter, `Resolved.constraint`)."""

    stated: Literal["centre", "surface"]
    constraint: dict[str, Any] | None = None


class Bounds(Frozen, frozen=True, kw_only=True):
    """The target's CommandBounds (rust/dsp/src/tick/validate.rs)."""

    kp_max: Vec3
    kd_max: Vec3
    ki_max: Vec3
    effort_max: Vec3
    watchdog_min_s: float
    watchdog_max_s: float
    wall_stiffness_max_n_per_m: float = 0.0
    wall_damping_max_n_s_per_m: float = 0.0


class Region(Frozen, frozen=True, kw_only=True):
    """The position monitor's cylinder (2.4 layer 3)."""

    centre_m: Vec2
    radius_m: float
    z_min_m: float
    z_max_m: float


class Monitor(Frozen, frozen=True, kw_only=True):
    force_limit_n: float
    region: Region
    l1_m: float
    l2_m: float


class FrictionModel(Frozen, frozen=True, kw_only=True):
    """The target's FrictionModel (rust/dsp/src/tick/friction.rs), from [friction_compensation]."""

    coulomb_effort: Vec3
    stiction_effort: Vec3
    velocity_band: Vec3
    share: float


class TargetConfig(Frozen, frozen=True, kw_only=True):
    """The Rust target's configuration (rust/dsp/src/tick/config.rs), encoded as its JSON."""

    ts2_s: float
    ticks_per_host: int
    #: Ts1 on the target's clock when it is not a whole multiple of Ts2 (None: it is).
    ts1_s: float | None
    #: The simulated rig's computation delay, a fraction of Ts2 (0 ..= 1).
    compute_delay_ticks: float
    velocity_filter_hz: float
    velocity_window_s: float
    #: With a handpiece on the run's CAN bus: the target goes safe when no valid `handpiece`
    #: sample is fresher than this, s (None: no handpiece; peripherals.service_timeout_ms).
    handpiece_timeout_s: float | None
    bounds: Bounds
    io: IoScales  # the rig's [io], as its driver describes it
    monitor: Monitor
    #: The identified friction the target cancels in part while a command sets FRICTION (None: it refuses the bit).
    friction: FrictionModel | None = None
    #: The share of the hand's measured outward push the wall takes up at its surface ([wall]; 0 without a wall).
    wall_hand_force_share: float = 0.0


class WallSettings(Frozen, frozen=True, kw_only=True):
    """[wall], when enabled: what the host puts in every command."""

    stiffness_n_per_m: float
    damping_n_s_per_m: float
    #: The wall's model, and θ_d where it lies on the boundary, are taken where the cutter will be
    #: this much later sliding along the boundary (half a host period, s): the command holds
    #: until the next one, and the cutter slides on meanwhile.
    lead_s: float = 0.0


class InterpreterSettings(Frozen, frozen=True, kw_only=True):
    watchdog_s: float
    effort_limit: Vec3
    cutter: bool
    wall: WallSettings | None = None


class RealtimeConfig(Frozen, frozen=True, kw_only=True):
    target_fifo_priority: int | None
    target_cpu: int | None
    host_cpu: int | None
    lock_memory: bool
    spin_us: float


class PeripheralsConfig(Frozen, frozen=True, kw_only=True):
    can: str
    devices: Literal["emulated", "external"]
    deadman: tuple[tuple[float, bool], ...]
    estop: tuple[tuple[float, bool], ...]
    heartbeat_timeout_s: float
    service_timeout_s: float
    spindle_rpm: float


class RegistrationConfig(Frozen, frozen=True, kw_only=True):
    """The registration before cutting (SI): touches, the probe, and the bounds that pass."""

    landmarks: int
    surface_points: int
    probe_radius_m: float
    landmark_sigma_m: float
    noise_m: float
    fit_rms_max_m: float
    checkpoint_max_m: float
    #: A scripted bump after the first fit: the bone then lies where [cutting.displacement] puts it.
    bump_translation_m: Vec3 | None = None
    bump_rotation_rad: Vec3 | None = None
    #: "computed" (modelled touches) or "arm" (the rig's probing hand, captured by the host's rule).
    touches: str = "computed"


class Resolved(Frozen, frozen=True, kw_only=True):
    """A whole resolved scenario."""

    seed: int
    duration_s: float
    rates: Rates
    rig_toml: str
    rig: RigModel  # the host's model of the rig, as its driver describes it
    constraint: dict[str, Any]  # the constraint's SI description, for knee_ctl.constraint.spec.build_from_spec
    strategy: AnyStrategy
    hand: AnyHand
    cutting: AnyCutting
    target: TargetConfig
    interpreter: InterpreterSettings
    realtime: RealtimeConfig
    peripherals: PeripheralsConfig
    warnings: tuple[str, ...]
    #: The material model's plan (None with eq. 6.18).
    plan: PlanConfig | None = None
    #: The registration before cutting (None: the bone is where the plan assumes).
    registration: RegistrationConfig | None = None


_ENCODER = msgspec.json.Encoder()


class NativeWorld(Frozen, frozen=True, kw_only=True):
    """The world a target runs in, as the Rust side takes it in one payload (its
    `NativeWorld`): the target's configuration, the rig file's text, the simulated operator's
    hand, the cutting model and the seed."""

    target: TargetConfig
    rig_toml: str
    hand: AnyHand
    cutting: AnyCutting
    seed: int


#: The world's parts (NativeWorld's) of a rig that a rule drives alone, as the thesis's
#: reproductions and tools do: no operator's hand, eq. 6.18's cutting with no resistance, seed 1.
BARE_WORLD: dict[str, Any] = {"hand": {"model": "none"}, "cutting": {"b_n_s_per_m": 0.0}, "seed": 1}


def encode_json(obj: Any) -> str:
    """A resolved part as the JSON the Rust target and scenario.json use."""
    return _ENCODER.encode(obj).decode()
