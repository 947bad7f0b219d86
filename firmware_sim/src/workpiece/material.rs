//! The materials a voxel holds, one byte each, and what the force model needs of them: the
//! specific cutting energy u (J/m³ = N/m²), the work of removing a unit volume.
//!
//! The thesis gives forces, not energies: 7.5.1's 1.5 N of down-cutting resistance in foam at
//! 6 mm/s, and chapter 8's design rule of under 9 N when cutting the hardest tissue. Each u
//! below is the energy that gives such a force with the force model of `force.rs`,
//! F = u · Q / v_c (Q the removal rate, v_c the cutting edges' speed), for the thesis's 5 mm
//! end mill at 16,000 rpm cutting down with its whole flat end (the engaged area πD²/4).

use serde::{Deserialize, Serialize};

/// A voxel's material code. The codes are what a host-made voxelisation must hold.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum Material {
    Empty = 0,
    /// High-density polystyrene foam (7.5.1).
    Foam = 1,
    /// Cortical bone: the outer shell ("the outer skin" of 7.5.2).
    Cortical = 2,
    /// Cancellous (trabecular) bone: the interior.
    Cancellous = 3,
}

/// How many material codes there are (0..MATERIALS).
pub const MATERIALS: usize = 4;

impl Material {
    pub const ALL: [Material; MATERIALS] = [Material::Empty, Material::Foam, Material::Cortical, Material::Cancellous];

    pub fn from_code(code: u8) -> Option<Material> {
        Material::ALL.get(code as usize).copied()
    }

    pub fn code(self) -> u8 {
        self as u8
    }

    pub fn name(self) -> &'static str {
        match self {
            Material::Empty => "empty",
            Material::Foam => "foam",
            Material::Cortical => "cortical",
            Material::Cancellous => "cancellous",
        }
    }
}

/// The calibration cutter: the thesis's 5 mm end mill (7.5) at the drill's 16,000 rpm.
const CAL_DIAMETER_M: f64 = 0.005;
const CAL_RPM: f64 = 16_000.0;

/// The specific energy that gives a resistance of `force_n` to the calibration cutter moving
/// down at `speed_m_per_s` with its whole flat end in the material:
/// u = F v_c / (A v), A = πD²/4, v_c = πD n/60, so u = 4 F n / (60 D v).
const fn calibrated(force_n: f64, speed_m_per_s: f64) -> f64 {
    4.0 * force_n * CAL_RPM / (60.0 * CAL_DIAMETER_M * speed_m_per_s)
}

/// Foam: 1.5 N at 6 mm/s (thesis 7.5.1: "the down cutting resistance was about 1.5N"),
/// 53.3 MJ/m³.
pub const FOAM_J_PER_M3: f64 = calibrated(1.5, 0.006);

/// Cortical bone: 7.5 N at 12 mm/s, 133 MJ/m³. Set by the thesis's design rule (chapter 8:
/// below 9 N "when cutting the hardest tissue (bone)"), with room for the tooth-passing
/// ripple: the mean at the top of the working feed (12 mm/s) is 7.5 N, its peaks 8.25 N at
/// the default ripple. At 6 mm/s this is 3.75 N, 2.5 times the foam's 1.5 N (7.5.2: "much
/// higher than those of polystyrene foams"). An estimate: Fig. 7.31 gives the bone's forces only
/// as plots, and none of them is matched. The literature's orthogonal
/// cutting studies of cortical bone find the specific energy falling as the depth of cut
/// grows (the size effect, e.g. Wiggins & Malkin 1978); none is matched here either.
pub const CORTICAL_J_PER_M3: f64 = calibrated(7.5, 0.012);

/// Cancellous bone: 0.75 of cortical, 100 MJ/m³. An estimate set by 7.5.2's "the cutting
/// resistance drops a little bit when the cutter is cutting through the outer layer": a
/// quarter less past the cortex. Cancellous bone's apparent density is a fraction of cortical
/// bone's, so a softer interior is likely for human bone; the ratio is the least certain
/// number of the model.
pub const CANCELLOUS_J_PER_M3: f64 = 0.75 * CORTICAL_J_PER_M3;

/// The largest specific energy a scenario may give, J/m³ (100 J/mm³).
pub const ENERGY_MAX_J_PER_M3: f64 = 1e11;

/// The specific cutting energy of each material, J/m³ (defaults above; a scenario may
/// override any of them).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SpecificEnergies {
    #[serde(default = "default_foam")]
    pub foam: f64,
    #[serde(default = "default_cortical")]
    pub cortical: f64,
    #[serde(default = "default_cancellous")]
    pub cancellous: f64,
}

fn default_foam() -> f64 {
    FOAM_J_PER_M3
}
fn default_cortical() -> f64 {
    CORTICAL_J_PER_M3
}
fn default_cancellous() -> f64 {
    CANCELLOUS_J_PER_M3
}

impl Default for SpecificEnergies {
    fn default() -> Self {
        SpecificEnergies { foam: FOAM_J_PER_M3, cortical: CORTICAL_J_PER_M3, cancellous: CANCELLOUS_J_PER_M3 }
    }
}

impl SpecificEnergies {
    /// u by material code (empty: 0).
    pub fn table(&self) -> [f64; MATERIALS] {
        [0.0, self.foam, self.cortical, self.cancellous]
    }

    pub fn validate(&self) -> Result<(), String> {
        for (name, u) in [("foam", self.foam), ("cortical", self.cortical), ("cancellous", self.cancellous)] {
            if !(u.is_finite() && u > 0.0 && u <= ENERGY_MAX_J_PER_M3) {
                return Err(format!("cutting.specific_energy_j_per_m3.{name} = {u}: must be a positive energy per volume up to 1e11 J/m³ (100 J/mm³)"));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_calibration_gives_the_thesis_forces_back() {
        // F = u A v / v_c for the 5 mm flat end moving down.
        let area = core::f64::consts::PI * 0.0025 * 0.0025;
        let v_c = core::f64::consts::PI * 0.005 * 16_000.0 / 60.0;
        let force = |u: f64, v: f64| u * area * v / v_c;
        assert!((force(FOAM_J_PER_M3, 0.006) - 1.5).abs() < 1e-12);
        assert!((force(CORTICAL_J_PER_M3, 0.012) - 7.5).abs() < 1e-12);
        assert!((FOAM_J_PER_M3 - 53.333e6).abs() < 1e3, "{FOAM_J_PER_M3}");
        for m in Material::ALL {
            assert_eq!(Material::from_code(m.code()), Some(m));
        }
        assert_eq!(Material::from_code(4), None);
    }
}
