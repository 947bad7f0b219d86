//! The workpiece: the material the cutter removes, in the simulated rig (thesis 7.5).
//!
//! A voxel grid of materials ([`grid`]) over the workpiece's box ([`shapes`]: 7.5.1's foam
//! block, a procedural femur or tibia; or a host's voxelisation of a mesh, through
//! [`Grid::from_bytes`]), the cutter that removes it ([`cutter`]) and the force the material
//! puts on the cutter ([`force`]). The target sees none of it: only the encoders, the force
//! sensors, and the arm's motion under the force.
//!
//! Once a tick (Ts2; [`Workpiece::tick`]) the running cutter removes what it swept since the
//! last tick and the patches in front of it read the material; the force of that reading is
//! then applied in each of the plant's sub-steps with the velocity of that sub-step
//! ([`Workpiece::load`]). A tick, not a sub-step: at 12 mm/s the cutter moves 7.5 µm a tick,
//! under 4 % of a 0.2 mm voxel, so removing ten times as often would change no voxel sooner
//! by more than a tick, at ten times the cost; and the reading ahead of the cutter changes
//! smoothly, so the force's velocity (which changes within a tick) is what the sub-steps need.

pub mod cutter;
pub mod displacement;
pub mod force;
pub mod grid;
pub mod material;
pub mod shapes;

pub use cutter::{CutterConfig, Shape};
pub use displacement::Displacement;
pub use force::{Contact, Facet};
pub use grid::{Grid, GridSpec, MEMORY_BUDGET_BYTES};
pub use material::{Material, SpecificEnergies, MATERIALS};
pub use shapes::{BlockMaterial, WorkpieceConfig};

use crate::plant::Load;
use force::Sampler;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

fn thesis_cutter() -> CutterConfig {
    CutterConfig::THESIS
}
fn default_voxel() -> f64 {
    grid::VOXEL_DEFAULT_M
}
fn default_rpm() -> f64 {
    16_000.0
}
fn default_thrust() -> f64 {
    0.25
}
fn default_ripple() -> f64 {
    0.1
}
fn default_lookahead() -> f64 {
    0.3e-3
}
fn default_stiffness() -> f64 {
    5e5
}
fn default_damping() -> f64 {
    1000.0
}

/// The force model's fields' bounds, (field, low, high, unit), in the order `validate_cutting`
/// reads them. The host's scenario schema takes them from [`limits_json`].
pub const FIELD_BOUNDS: [(&str, f64, f64, &str); 6] = [
    ("spindle_rpm", 100.0, 100_000.0, "rpm"),
    ("thrust_share", -1.0, 1.0, ""),
    ("ripple_share", 0.0, 0.9, ""),
    ("lookahead_m", 0.0, 2e-3, "m"),
    ("contact_stiffness_n_per_m", 1e3, 1e7, "N/m"),
    ("contact_damping_n_s_per_m", 0.0, 1e5, "N·s/m"),
];

/// What the workpiece's grid would take, computed without making it: for a host that checks a
/// scenario and names its own fields.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct GridPlan {
    /// The workpiece's box in the base frame, m.
    pub lo_m: [f64; 3],
    pub hi_m: [f64; 3],
    pub voxel_m: f64,
    pub dims: [usize; 3],
    /// Voxels and change bits, bytes.
    pub bytes: u64,
    pub budget_bytes: usize,
    /// The finest voxel whose grid over the box fits the budget (None: none does).
    pub finest_voxel_m: Option<f64>,
}

/// Every bound the material model checks, and its defaults, as JSON: what the host's scenario
/// schema reads, so that both languages check one table.
pub fn limits_json() -> serde_json::Value {
    let defaults =
        MaterialCutting::new(WorkpieceConfig::Block { size_m: [0.01; 3], material: BlockMaterial::Foam, position_m: [0.0; 3], rotation_rad: [0.0; 3] });
    let mut defaults = serde_json::to_value(defaults).expect("the defaults serialise");
    defaults.as_object_mut().expect("an object").remove("workpiece");
    let fields: serde_json::Map<String, serde_json::Value> =
        FIELD_BOUNDS.iter().map(|(name, lo, hi, _)| (name.to_string(), serde_json::json!([lo, hi]))).collect();
    serde_json::json!({
        "voxel_m": [grid::VOXEL_MIN_M, grid::VOXEL_MAX_M],
        "memory_budget_bytes": MEMORY_BUDGET_BYTES,
        "diameter_m": cutter::DIAMETER_M,
        "flute_length_m": cutter::FLUTE_LENGTH_M,
        "flutes": cutter::FLUTES,
        "specific_energy_max_j_per_m3": material::ENERGY_MAX_J_PER_M3,
        "pose_max": shapes::POSE_MAX,
        "block_side_max_m": shapes::BLOCK_SIDE_MAX_M,
        "scale": shapes::SCALE,
        "cortical_max_m": shapes::CORTICAL_MAX_M,
        "shaft_max_m": shapes::SHAFT_MAX_M,
        "fields": fields,
        "defaults": defaults,
    })
}

/// The material model of cutting: what a scenario says of the workpiece, the cutter and the
/// force. SI units; the defaults are the thesis's where it gives them.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MaterialCutting {
    pub workpiece: WorkpieceConfig,
    /// The thesis's 5 mm end mill by default.
    #[serde(default = "thesis_cutter")]
    pub cutter: CutterConfig,
    /// The voxel edge, m: 0.2 mm by default, 0.05–1 mm.
    #[serde(default = "default_voxel")]
    pub voxel_m: f64,
    /// The spindle's speed while it runs, rpm: the thesis's drill reaches 16,000 without load
    /// (7.5), and the calibration of `material.rs` is at that speed.
    #[serde(default = "default_rpm")]
    pub spindle_rpm: f64,
    #[serde(default)]
    pub specific_energy_j_per_m3: SpecificEnergies,
    /// κ: the flutes' force along the cutter's axis as a share of their cutting force,
    /// positive out of the cut (+z). An estimate: the helix sets its size and sign (a
    /// down-cut helix pushes the cutter out, an up-cut one pulls it in); the thesis gives
    /// neither. 0.25 by default.
    #[serde(default = "default_thrust")]
    pub thrust_share: f64,
    /// r: the tooth-passing ripple's amplitude as a share of the cutting force. An estimate
    /// (0.1): 7.5.1 blames the cutter's vibration for its 0.5 mm error on foam but gives no
    /// force.
    #[serde(default = "default_ripple")]
    pub ripple_share: f64,
    /// λ: how far in front of the cutter's surface the material is read, m (0.3 mm; more
    /// where the voxels are coarse, see `force.rs`).
    #[serde(default = "default_lookahead")]
    pub lookahead_m: f64,
    /// K_E1 of eq. 5.46: the stopped cutter's contact stiffness, N/m. An estimate: 5e5 N/m
    /// lets a 20 N push in by 0.04 mm.
    #[serde(default = "default_stiffness")]
    pub contact_stiffness_n_per_m: f64,
    /// The contact's damping, N·s/m (an estimate: near critical for the arm's 0.6–1.5 kg).
    #[serde(default = "default_damping")]
    pub contact_damping_n_s_per_m: f64,
    /// Where the workpiece truly is: `workpiece`'s pose is the nominal one (the plan's), and
    /// this displacement (given, or drawn from the rig's seed) moves it. None: it is where the
    /// plan assumes.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub displacement: Option<Displacement>,
}

impl MaterialCutting {
    /// The thesis's cutter at the defaults on `workpiece`.
    pub fn new(workpiece: WorkpieceConfig) -> MaterialCutting {
        MaterialCutting {
            workpiece,
            cutter: CutterConfig::THESIS,
            voxel_m: default_voxel(),
            spindle_rpm: default_rpm(),
            specific_energy_j_per_m3: SpecificEnergies::default(),
            thrust_share: default_thrust(),
            ripple_share: default_ripple(),
            lookahead_m: default_lookahead(),
            contact_stiffness_n_per_m: default_stiffness(),
            contact_damping_n_s_per_m: default_damping(),
            displacement: None,
        }
    }

    /// The world as it truly is: the workpiece at its displaced pose (drawn from `rng` if the
    /// displacement is drawn), with no displacement left to apply.
    pub fn true_world<R: rand::Rng>(&self, rng: &mut R) -> MaterialCutting {
        let mut m = self.clone();
        if let Some(d) = m.displacement.take() {
            let (r, t) = d.resolve(rng);
            m.workpiece = displacement::with_pose(&self.workpiece, displacement::displaced_pose(self.workpiece.pose(), r, t));
        }
        m
    }

    /// Every field checked, and the grid's memory against the budget before anything is
    /// allocated. Errors name the field (`cutting.…`) and the fix.
    pub fn validate(&self) -> Result<(), String> {
        if self.displacement.is_some() && matches!(self.workpiece, WorkpieceConfig::Grid { .. }) {
            return Err("cutting.displacement: a grid workpiece (a voxelised mesh) lies where its voxels were made; displace a block, femur or tibia, or leave the displacement out".into());
        }
        self.workpiece.validate()?;
        if let Some(d) = &self.displacement {
            d.validate()?;
        }
        self.cutter.validate()?;
        self.workpiece.grid_spec(self.voxel_m)?;
        self.validate_cutting()
    }

    /// What the workpiece's grid would take at `voxel_m`, without making it (the workpiece's
    /// own fields are checked first).
    pub fn grid_plan(&self) -> Result<GridPlan, String> {
        self.workpiece.validate()?;
        let (lo, hi) = self.workpiece.base_bounds();
        let spec = GridSpec::over(&lo, &hi, self.voxel_m).ok_or_else(|| format!("cutting.voxel_m = {}: must be a positive length", self.voxel_m))?;
        Ok(GridPlan {
            lo_m: lo.into(),
            hi_m: hi.into(),
            voxel_m: self.voxel_m,
            dims: spec.dims,
            bytes: spec.bytes().min(u64::MAX as u128) as u64,
            budget_bytes: MEMORY_BUDGET_BYTES,
            finest_voxel_m: grid::finest_voxel_within_budget(&lo, &hi),
        })
    }

    /// The fields other than the workpiece's.
    fn validate_cutting(&self) -> Result<(), String> {
        self.cutter.validate()?;
        self.specific_energy_j_per_m3.validate()?;
        let values = [self.spindle_rpm, self.thrust_share, self.ripple_share, self.lookahead_m, self.contact_stiffness_n_per_m, self.contact_damping_n_s_per_m];
        for ((name, lo, hi, unit), v) in FIELD_BOUNDS.into_iter().zip(values) {
            if !(v.is_finite() && (lo..=hi).contains(&v)) {
                return Err(format!("cutting.{name} = {v}: must be between {lo} and {hi} {unit}").trim_end().to_string());
            }
        }
        Ok(())
    }

    /// The cutting edges' speed v_c = π D n / 60, m/s.
    pub fn edge_speed_m_per_s(&self) -> f64 {
        core::f64::consts::PI * self.cutter.diameter_m() * self.spindle_rpm / 60.0
    }

    /// The tooth-passing frequency n z / 60, Hz (two flutes at 16,000 rpm: 533 Hz).
    pub fn tooth_hz(&self) -> f64 {
        self.spindle_rpm * self.cutter.flutes() as f64 / 60.0
    }
}

/// The workpiece in the rig, with the cutter and what the tick last read.
pub struct Workpiece {
    grid: Grid,
    shape: Shape,
    sampler: Sampler,
    energy: [f64; MATERIALS],
    inv_edge_speed_s_per_m: f64,
    tooth_rad_per_s: f64,
    ripple: f64,
    ripple_phase: f64,
    stiffness: f64,
    damping: f64,
    lookahead_m: f64,
    /// Where the running cutter last removed material; None while the spindle is stopped.
    last_cut: Option<Vector3<f64>>,
    removed: [u64; MATERIALS],
    facets: Vec<Facet>,
    engaged: usize,
    contact: Option<Contact>,
    /// The pose the workpiece was voxelised at (its true one); None for voxels made elsewhere.
    pose: Option<shapes::Pose>,
}

impl Workpiece {
    /// The workpiece `config` describes, voxelised (every byte written before this returns).
    /// `ripple_phase` is the tooth-passing ripple's phase ψ (rad; the rig draws it from its seed).
    pub fn new(config: &MaterialCutting, ripple_phase: f64) -> Result<Workpiece, String> {
        config.validate()?;
        if config.displacement.is_some() {
            return Err("cutting.displacement: the workpiece's true pose is not resolved; make it with MaterialCutting::true_world first".to_string());
        }
        let spec = config.workpiece.grid_spec(config.voxel_m)?;
        let mut w = Workpiece::with_grid(config.workpiece.voxelise(spec)?, config, ripple_phase);
        w.pose = Some(config.workpiece.pose());
        Ok(w)
    }

    /// A workpiece of voxels made elsewhere (the host's voxelisation of a closed mesh, through
    /// [`Grid::from_bytes`]), with the cutter and force of `config` (whose `workpiece` is not
    /// used).
    pub fn from_grid(grid: Grid, config: &MaterialCutting, ripple_phase: f64) -> Result<Workpiece, String> {
        config.validate_cutting()?;
        Ok(Workpiece::with_grid(grid, config, ripple_phase))
    }

    fn with_grid(grid: Grid, config: &MaterialCutting, ripple_phase: f64) -> Workpiece {
        let shape = Shape::of(&config.cutter);
        let sampler = Sampler::new(shape, config.lookahead_m, config.thrust_share);
        let facets = vec![Facet::default(); sampler.max_facets()];
        Workpiece {
            grid,
            shape,
            sampler,
            energy: config.specific_energy_j_per_m3.table(),
            inv_edge_speed_s_per_m: 1.0 / config.edge_speed_m_per_s(),
            tooth_rad_per_s: core::f64::consts::TAU * config.tooth_hz(),
            ripple: config.ripple_share,
            ripple_phase,
            stiffness: config.contact_stiffness_n_per_m,
            damping: config.contact_damping_n_s_per_m,
            lookahead_m: config.lookahead_m,
            last_cut: None,
            removed: [0; MATERIALS],
            facets,
            engaged: 0,
            contact: None,
            pose: None,
        }
    }

    /// The pose the workpiece was voxelised at: where it truly is (None for voxels made
    /// elsewhere).
    pub fn pose(&self) -> Option<shapes::Pose> {
        self.pose
    }

    /// One tick with the cutter at `at` (base frame, m) moving at `v` (m/s): while the
    /// spindle runs, removes what the cutter swept since the last tick and reads the material
    /// in front of it;
    /// stopped, reads its contact with the material instead. Allocates nothing.
    pub fn tick(&mut self, at: &Vector3<f64>, v: &Vector3<f64>, spindle_on: bool) {
        if !self.near(at) {
            // Clear of the workpiece: nothing to remove or read (the next sweep starts here).
            self.last_cut = spindle_on.then_some(*at);
            self.engaged = 0;
            self.contact = None;
            return;
        }
        if spindle_on {
            cutter::sweep(&mut self.grid, &self.shape, self.last_cut.as_ref(), at, &mut self.removed);
            self.last_cut = Some(*at);
            // Below 0.1 mm/s the direction means little: every patch is read.
            let speed = v.norm();
            let dir = if speed > 1e-4 { v / speed } else { Vector3::zeros() };
            self.engaged = self.sampler.engagement(&self.grid, at, &dir, &self.energy, &mut self.facets);
            self.contact = None;
        } else {
            self.last_cut = None;
            self.engaged = 0;
            self.contact = self.sampler.contact(&self.grid, at, self.stiffness, self.damping);
        }
    }

    /// Whether the cutter at `at`, with the reach of its reading ahead, meets the grid's box.
    fn near(&self, at: &Vector3<f64>) -> bool {
        let spec = self.grid.spec();
        let reach = self.lookahead_m.max(2.0 * spec.voxel_m) + spec.voxel_m;
        let r = self.shape.radius() + reach;
        let (below, above) = self.shape.z_extent();
        let (lo, hi) = (Vector3::from(spec.origin_m), spec.upper_m());
        let (clo, chi) = (Vector3::new(at[0] - r, at[1] - r, at[2] - below - reach), Vector3::new(at[0] + r, at[1] + r, at[2] + above + reach));
        (0..3).all(|a| clo[a] <= hi[a] && chi[a] >= lo[a])
    }

    /// The tooth-passing ripple's factor at `t_s`: 1 + r cos(2π f_t t + ψ).
    pub fn ripple(&self, t_s: f64) -> f64 {
        1.0 + self.ripple * (self.tooth_rad_per_s * t_s + self.ripple_phase).cos()
    }

    /// The material's force for a plant step starting at `t_s`, from the last tick's reading.
    pub fn load(&self, t_s: f64) -> Load<'_> {
        let scale = if self.engaged > 0 {
            self.ripple(t_s) * self.inv_edge_speed_s_per_m
        } else {
            0.0
        };
        Load { b_cut: 0.0, facets: &self.facets[..self.engaged], cut_scale: scale, contact: self.contact }
    }

    /// The patches of the cutter that the last tick found material in front of.
    pub fn facets(&self) -> &[Facet] {
        &self.facets[..self.engaged]
    }

    /// The contact the last tick found (spindle stopped).
    pub fn contact(&self) -> Option<&Contact> {
        self.contact.as_ref()
    }

    /// The mean cutting force (no ripple) of the last tick's reading on a cutter moving at v, N.
    pub fn mean_cutting_force(&self, v: &Vector3<f64>) -> Vector3<f64> {
        force::cutting_force(self.facets(), self.inv_edge_speed_s_per_m, v)
    }

    /// The removal rate of the last tick's reading at v, m³/s.
    pub fn removal_rate(&self, v: &Vector3<f64>) -> f64 {
        force::removal_rate(self.facets(), v)
    }

    pub fn grid(&self) -> &Grid {
        &self.grid
    }

    /// The grid, to take its changed blocks.
    pub fn grid_mut(&mut self) -> &mut Grid {
        &mut self.grid
    }

    pub fn shape(&self) -> &Shape {
        &self.shape
    }

    /// The volume removed so far, m³, by material code.
    pub fn removed_m3(&self) -> [f64; MATERIALS] {
        let v = self.grid.spec().voxel_m.powi(3);
        self.removed.map(|n| n as f64 * v)
    }

    /// The volume removed so far, all materials, m³.
    pub fn removed_total_m3(&self) -> f64 {
        self.removed_m3().iter().sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn foam_block() -> WorkpieceConfig {
        WorkpieceConfig::Block { size_m: [0.02, 0.02, 0.01], material: BlockMaterial::Foam, position_m: [0.0; 3], rotation_rad: [0.0; 3] }
    }

    #[test]
    fn the_thesis_cutter_passes_its_teeth_at_533_hz_and_bad_fields_are_named() {
        let c = MaterialCutting::new(foam_block());
        assert!((c.tooth_hz() - 533.333).abs() < 1e-3);
        assert!(c.validate().is_ok());
        let mut bad = c.clone();
        bad.spindle_rpm = 0.0;
        assert!(bad.validate().unwrap_err().starts_with("cutting.spindle_rpm = 0: "));
        let mut bad = c.clone();
        bad.voxel_m = 2e-3;
        assert!(bad.validate().unwrap_err().starts_with("cutting.voxel_m = 0.002: "));
        let mut bad = c;
        bad.ripple_share = f64::NAN;
        assert!(bad.validate().unwrap_err().starts_with("cutting.ripple_share"));
    }
}
