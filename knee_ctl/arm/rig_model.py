"""The host's model of the rig: what a rig's driver describes of the robot (``Rig`` registry's
``describe``, `rust/hal/src/registry.rs`), as one typed schema.

The simulated arm's driver serialises its `RigParams` (`firmware_sim/src/params.rs`); a driver
for a real robot returns the same shape. Decoding is strict both ways: a field the Rust side
gives that this schema does not name, or one it names that the Rust side does not give, is
refused (`tests/test_rig_model.py` decodes every registered arm driver's description), so the
two languages cannot drift apart. Units are SI, as the field names say; the force sensor's
scales are the thesis's gram-weight per ADC code (Appendix B), named so.
"""

from __future__ import annotations

import msgspec

Pair = tuple[float, float]
Triple = tuple[float, float, float]


class ArmModel(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """The two rotary links (Table 6.1, eqs. 6.12-6.16)."""

    l1_m: float
    l2_m: float
    link_mass_kg: Pair
    point_mass_kg: Pair
    viscous_nm_s_per_rad: Pair
    coulomb_nm: Pair
    stiction_nm: Pair
    brake_nm: Pair
    q0_rad: Pair


class ZAxisModel(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """The Z ball screw."""

    moving_mass_kg: float
    viscous_n_s_per_m: float
    coulomb_n: float
    stiction_n: float
    brake_n: float
    z0_m: float


class ForceScales(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """The force sensor's calibration (Appendix B, eqs. B.1-B.6), gram-weight per ADC code."""

    k_xy_gw_per_code: tuple[Pair, Pair]
    offset_xy_gw: Pair
    k_z_gw_per_code: float
    offset_z_gw: float
    z_coupling: float


class IoScales(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """The rig's raw I/O: encoders, DAC and ADC (the target's emulation, docs/dpm.md)."""

    encoder_counts_per_unit: Triple
    dac_bits: int
    dac_full_scale_v: float
    effort_per_volt: Triple
    adc_bits: int
    force: ForceScales


class SensorModel(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    force_noise_gw: float


class PlantModel(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    substeps_per_tick: int


class RigModel(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """A three-axis rig as the host knows it: arm, Z axis, I/O scales, sensor and plant."""

    name: str
    arm: ArmModel
    z_axis: ZAxisModel
    io: IoScales
    sensor: SensorModel
    plant: PlantModel

    @property
    def q0(self) -> Triple:
        """The start configuration [θ1, θ2, z] (rad, rad, m)."""
        return (self.arm.q0_rad[0], self.arm.q0_rad[1], self.z_axis.z0_m)


_DECODER = msgspec.json.Decoder(RigModel)


def decode_rig(description: str) -> RigModel:
    """A driver's description (JSON) as the typed model; msgspec.ValidationError names a field
    missing, extra or of the wrong type."""
    return _DECODER.decode(description)
