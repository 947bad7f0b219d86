//! The workpieces built here: 7.5.1's foam block and a procedural bone (a distal femur or a
//! proximal tibia) made of ellipsoids, elliptic cylinders and boxes, with a cortical shell of
//! a given thickness over a cancellous interior. Each is defined in its own frame and placed
//! in the base frame by its pose; the grid is the base-frame box around it.
//!
//! The bones are shapes of the right size and kind, not anatomy: what the cutting force needs
//! is a convex, curved surface, a shell that the cutter breaks through, and a softer interior.

use super::grid::{Grid, GridSpec};
use super::material::Material;
use nalgebra::{Matrix3, Rotation3, Vector3};
use serde::{Deserialize, Serialize};

/// A workpiece's pose in the base frame: its frame's origin, and its rotation
/// R = Rz(γ) Ry(β) Rx(α) for `rotation_rad` = [α, β, γ] (about the base's x, then y, then z).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    pub position_m: [f64; 3],
    pub rotation_rad: [f64; 3],
}

impl Pose {
    pub fn rotation(&self) -> Matrix3<f64> {
        let [a, b, g] = self.rotation_rad;
        *Rotation3::from_euler_angles(a, b, g).matrix()
    }

    /// A base-frame point in the workpiece's frame.
    pub fn to_local(&self, r_t: &Matrix3<f64>, p: &Vector3<f64>) -> Vector3<f64> {
        r_t * (p - Vector3::from(self.position_m))
    }
}

/// The material of a block.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BlockMaterial {
    Foam,
    Cortical,
    Cancellous,
}

impl BlockMaterial {
    fn material(self) -> Material {
        match self {
            BlockMaterial::Foam => Material::Foam,
            BlockMaterial::Cortical => Material::Cortical,
            BlockMaterial::Cancellous => Material::Cancellous,
        }
    }
}

fn foam() -> BlockMaterial {
    BlockMaterial::Foam
}
fn one() -> f64 {
    1.0
}
fn shaft_default() -> f64 {
    0.03
}

/// The largest size of a pose's entries: metres of position, radians of rotation.
pub const POSE_MAX: f64 = 10.0;
/// A block's largest side, m.
pub const BLOCK_SIDE_MAX_M: f64 = 0.5;
/// A bone's scale (1: an adult human's size).
pub const SCALE: (f64, f64) = (0.3, 3.0);
/// A bone's thickest cortex at scale 1, m (it scales with the bone).
pub const CORTICAL_MAX_M: f64 = 0.01;
/// A bone's longest shaft, m.
pub const SHAFT_MAX_M: f64 = 0.3;

/// The workpiece a scenario cuts.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "shape", rename_all = "kebab-case", deny_unknown_fields)]
pub enum WorkpieceConfig {
    /// A block of one material (7.5.1's foam), `size_m` along its x, y, z; its frame's origin
    /// is the centre of its top face (the block lies below it).
    Block {
        size_m: [f64; 3],
        #[serde(default = "foam")]
        material: BlockMaterial,
        position_m: [f64; 3],
        #[serde(default)]
        rotation_rad: [f64; 3],
    },
    /// A distal femur, the knee's end up: two condyles over a metaphysis and a shaft that runs
    /// down −z. Its frame's origin lies between the condyles at their highest point; x runs
    /// across the condyles (medial–lateral), y front to back. `scale` 1 is an adult human's
    /// size (76 mm across the condyles).
    Femur {
        #[serde(default = "one")]
        scale: f64,
        cortical_thickness_m: f64,
        #[serde(default = "shaft_default")]
        shaft_length_m: f64,
        position_m: [f64; 3],
        #[serde(default)]
        rotation_rad: [f64; 3],
    },
    /// A proximal tibia, the plateau up: a rounded plateau with the intercondylar eminence on
    /// a tapering metaphysis and a shaft down −z. Its frame's origin is the plateau's centre
    /// at its surface (the eminence rises 3 mm above it at scale 1); x medial–lateral
    /// (74 mm wide at scale 1), y front to back.
    Tibia {
        #[serde(default = "one")]
        scale: f64,
        cortical_thickness_m: f64,
        #[serde(default = "shaft_default")]
        shaft_length_m: f64,
        position_m: [f64; 3],
        #[serde(default)]
        rotation_rad: [f64; 3],
    },
    /// Voxels made elsewhere (the host's voxelisation of a closed mesh): `file` holds the
    /// grid's bytes in its layout (nx·ny·nz material codes, voxel (i, j, k) at (i·ny + j)·nz + k),
    /// the box from `origin_m` in the base frame, voxels of `voxel_m` (the cutting's own).
    Grid {
        file: String,
        origin_m: [f64; 3],
        voxel_m: f64,
        dims: [usize; 3],
    },
}

/// A grid's pose: placed by its origin, never turned (the voxeliser applied the rotation).
const NO_ROTATION: [f64; 3] = [0.0; 3];

impl WorkpieceConfig {
    pub fn pose(&self) -> Pose {
        let (p, r) = match self {
            WorkpieceConfig::Block { position_m, rotation_rad, .. } => (position_m, rotation_rad),
            WorkpieceConfig::Femur { position_m, rotation_rad, .. } => (position_m, rotation_rad),
            WorkpieceConfig::Tibia { position_m, rotation_rad, .. } => (position_m, rotation_rad),
            WorkpieceConfig::Grid { origin_m, .. } => (origin_m, &NO_ROTATION),
        };
        Pose { position_m: *p, rotation_rad: *r }
    }

    pub fn validate(&self) -> Result<(), String> {
        let pose = self.pose();
        for a in 0..3 {
            for (name, v) in [("position_m", pose.position_m[a]), ("rotation_rad", pose.rotation_rad[a])] {
                if !v.is_finite() || v.abs() > POSE_MAX {
                    return Err(format!("cutting.workpiece.{name}[{a}] = {v}: must be a finite number of metres (radians), at most 10 in size"));
                }
            }
        }
        match self {
            WorkpieceConfig::Block { size_m, .. } => {
                for (a, &s) in size_m.iter().enumerate() {
                    if !(s.is_finite() && s > 0.0 && s <= BLOCK_SIDE_MAX_M) {
                        return Err(format!("cutting.workpiece.size_m[{a}] = {s}: must be a positive length up to {BLOCK_SIDE_MAX_M} m"));
                    }
                }
                Ok(())
            }
            WorkpieceConfig::Femur { scale, cortical_thickness_m, shaft_length_m, .. }
            | WorkpieceConfig::Tibia { scale, cortical_thickness_m, shaft_length_m, .. } => {
                if !(scale.is_finite() && (SCALE.0..=SCALE.1).contains(scale)) {
                    return Err(format!("cutting.workpiece.scale = {scale}: must be between {} and {} (1 is an adult human's size)", SCALE.0, SCALE.1));
                }
                if !(cortical_thickness_m.is_finite() && *cortical_thickness_m > 0.0 && *cortical_thickness_m <= CORTICAL_MAX_M * scale) {
                    return Err(format!(
                        "cutting.workpiece.cortical_thickness_m = {cortical_thickness_m}: must be positive and at most {} m (10 mm times the scale)",
                        CORTICAL_MAX_M * scale
                    ));
                }
                if !(shaft_length_m.is_finite() && (0.0..=SHAFT_MAX_M).contains(shaft_length_m)) {
                    return Err(format!("cutting.workpiece.shaft_length_m = {shaft_length_m}: must be between 0 and {SHAFT_MAX_M} m"));
                }
                Ok(())
            }
            WorkpieceConfig::Grid { file, dims, .. } => {
                if file.is_empty() {
                    return Err("cutting.workpiece.file: give the file of the grid's bytes".into());
                }
                if dims.contains(&0) {
                    return Err(format!("cutting.workpiece.dims = {dims:?}: every side needs at least one voxel"));
                }
                Ok(())
            }
        }
    }

    /// The shape as a solid in its own frame.
    fn solid(&self) -> Solid {
        match *self {
            WorkpieceConfig::Block { size_m, .. } => {
                let half = Vector3::from(size_m) * 0.5;
                Solid { add: vec![Primitive::Box { centre: Vector3::new(0.0, 0.0, -half[2]), half }], subtract: vec![] }
            }
            WorkpieceConfig::Femur { scale, shaft_length_m, .. } => femur(scale, shaft_length_m),
            WorkpieceConfig::Tibia { scale, shaft_length_m, .. } => tibia(scale, shaft_length_m),
            WorkpieceConfig::Grid { voxel_m, dims, .. } => {
                let half = Vector3::new(dims[0] as f64, dims[1] as f64, dims[2] as f64) * (0.5 * voxel_m);
                Solid { add: vec![Primitive::Box { centre: half, half }], subtract: vec![] }
            }
        }
    }

    /// The box in the base frame that holds the workpiece: its solid's box, turned by the
    /// pose and boxed again.
    pub fn base_bounds(&self) -> (Vector3<f64>, Vector3<f64>) {
        let (lo, hi) = self.solid().bounds();
        let pose = self.pose();
        let r = pose.rotation();
        let t = Vector3::from(pose.position_m);
        let mut blo = Vector3::repeat(f64::INFINITY);
        let mut bhi = Vector3::repeat(f64::NEG_INFINITY);
        for c in 0..8 {
            let corner = Vector3::new(if c & 1 == 0 { lo[0] } else { hi[0] }, if c & 2 == 0 { lo[1] } else { hi[1] }, if c & 4 == 0 { lo[2] } else { hi[2] });
            let p = r * corner + t;
            blo = blo.inf(&p);
            bhi = bhi.sup(&p);
        }
        (blo, bhi)
    }

    /// The grid over the workpiece's base-frame box at `voxel_m` (errors: the voxel size out
    /// of range, or the memory over the budget, naming `cutting.voxel_m`).
    pub fn grid_spec(&self, voxel_m: f64) -> Result<GridSpec, String> {
        if let WorkpieceConfig::Grid { origin_m, voxel_m: h, dims, .. } = *self {
            if h != voxel_m {
                return Err(format!("cutting.workpiece.voxel_m = {h}: the grid's voxels must be the cutting's ({voxel_m} m)"));
            }
            let spec = GridSpec { origin_m, voxel_m, dims };
            let (lo, hi) = self.base_bounds();
            // The budget and the voxel size's bounds, as for a shape (the same lines).
            GridSpec::covering(&lo, &hi.add_scalar(-0.25 * voxel_m), voxel_m, "cutting.voxel_m")?;
            return Ok(spec);
        }
        let (lo, hi) = self.base_bounds();
        GridSpec::covering(&lo, &hi, voxel_m, "cutting.voxel_m")
    }

    /// The voxelised workpiece: each voxel holds the material at its centre (a grid's: its
    /// file's bytes, checked for size and codes; errors name `cutting.workpiece.file`).
    pub fn voxelise(&self, spec: GridSpec) -> Result<Grid, String> {
        if let WorkpieceConfig::Grid { file, .. } = self {
            let bytes = std::fs::read(file).map_err(|e| format!("cutting.workpiece.file = {file:?}: {e}; give the grid's bytes the host wrote"))?;
            return Grid::from_bytes(spec, bytes).map_err(|e| format!("cutting.workpiece.file = {file:?}: {e}"));
        }
        Ok(self.voxelise_shape(spec))
    }

    fn voxelise_shape(&self, spec: GridSpec) -> Grid {
        let solid = self.solid();
        let pose = self.pose();
        let r_t = pose.rotation().transpose();
        match *self {
            WorkpieceConfig::Block { material, .. } => {
                let code = material.material().code();
                // The box's distance is exact: a block whose ball lies wholly out or in is one.
                Grid::filled_by_blocks(
                    spec,
                    |c, radius| {
                        let d = solid.distance(&pose.to_local(&r_t, c));
                        if d > radius {
                            Some(0)
                        } else if d < -radius {
                            Some(code)
                        } else {
                            None
                        }
                    },
                    |p| if solid.distance(&pose.to_local(&r_t, p)) < 0.0 { code } else { 0 },
                )
            }
            WorkpieceConfig::Femur { cortical_thickness_m: t, .. } | WorkpieceConfig::Tibia { cortical_thickness_m: t, .. } => {
                let shell = |d: f64| {
                    if d >= 0.0 {
                        Material::Empty
                    } else if d >= -t {
                        Material::Cortical
                    } else {
                        Material::Cancellous
                    }
                };
                // A block whose ball lies outside the solid is empty, and one whose ball lies
                // deeper than the shell is cancellous, by the bound (never larger in size than
                // the true distance, and inside the solid never below the distance the shell is
                // classed by): its voxels need no evaluation.
                Grid::filled_by_blocks(
                    spec,
                    |c, radius| {
                        let d = solid.distance_bound(&pose.to_local(&r_t, c));
                        if d > radius {
                            Some(Material::Empty.code())
                        } else if d + radius < -t {
                            Some(Material::Cancellous.code())
                        } else {
                            None
                        }
                    },
                    |p| shell(solid.distance(&pose.to_local(&r_t, p))).code(),
                )
            }
            WorkpieceConfig::Grid { .. } => unreachable!("a grid's voxels are read, not made"),
        }
    }
}

/// A solid primitive in the workpiece's frame with its signed distance (negative inside).
#[derive(Clone, Copy, Debug)]
enum Primitive {
    Box {
        centre: Vector3<f64>,
        half: Vector3<f64>,
    },
    Ellipsoid {
        centre: Vector3<f64>,
        radii: Vector3<f64>,
    },
    /// An elliptic cylinder along z.
    Cylinder {
        centre: Vector3<f64>,
        radii: [f64; 2],
        half_height: f64,
    },
}

/// The distance to an ellipse (radii r, at the origin) of a 2- or 3-D point p, approximated
/// as k0 (k0 − 1) / k1 with k0 = |p/r|, k1 = |p/r²|: exact on a circle or sphere, within a
/// few percent near the surface of the ellipsoids used here.
fn ellipsoid_distance(p: &[f64], r: &[f64]) -> f64 {
    let (mut k0, mut k1) = (0.0, 0.0);
    for (x, r) in p.iter().zip(r) {
        k0 += (x / r) * (x / r);
        k1 += (x / (r * r)) * (x / (r * r));
    }
    let (k0, k1) = (k0.sqrt(), k1.sqrt());
    if k1 == 0.0 {
        return -r.iter().cloned().fold(f64::INFINITY, f64::min);
    }
    k0 * (k0 - 1.0) / k1
}

impl Primitive {
    fn distance(&self, p: &Vector3<f64>) -> f64 {
        match *self {
            Primitive::Box { centre, half } => {
                let q = (p - centre).abs() - half;
                q.sup(&Vector3::zeros()).norm() + q.max().min(0.0)
            }
            Primitive::Ellipsoid { centre, radii } => {
                let d = p - centre;
                ellipsoid_distance(d.as_slice(), radii.as_slice())
            }
            Primitive::Cylinder { centre, radii, half_height } => {
                let d = p - centre;
                let radial = ellipsoid_distance(&[d[0], d[1]], &radii);
                let axial = d[2].abs() - half_height;
                (radial.max(0.0).powi(2) + axial.max(0.0).powi(2)).sqrt() + radial.max(axial).min(0.0)
            }
        }
    }

    /// A signed distance that is never larger in size than the true one (1-Lipschitz, the
    /// same sign): the ellipse's |p/r| − 1 times its smallest radius. Inside, it is never
    /// below [`Primitive::distance`] (k0 (k0 − 1)/k1 ≤ (k0 − 1) r_min for k0 < 1, as
    /// k0/k1 ≥ r_min), so a point it puts deeper than the shell is.
    fn distance_bound(&self, p: &Vector3<f64>) -> f64 {
        match *self {
            Primitive::Box { .. } => self.distance(p),
            Primitive::Ellipsoid { centre, radii } => ((p - centre).component_div(&radii).norm() - 1.0) * radii.min(),
            Primitive::Cylinder { centre, radii, half_height } => {
                let d = p - centre;
                let radial = (((d[0] / radii[0]).powi(2) + (d[1] / radii[1]).powi(2)).sqrt() - 1.0) * radii[0].min(radii[1]);
                let axial = d[2].abs() - half_height;
                (radial.max(0.0).powi(2) + axial.max(0.0).powi(2)).sqrt() + radial.max(axial).min(0.0)
            }
        }
    }

    fn bounds(&self) -> (Vector3<f64>, Vector3<f64>) {
        let (c, half) = match *self {
            Primitive::Box { centre, half } => (centre, half),
            Primitive::Ellipsoid { centre, radii } => (centre, radii),
            Primitive::Cylinder { centre, radii, half_height } => (centre, Vector3::new(radii[0], radii[1], half_height)),
        };
        (c - half, c + half)
    }
}

/// A union of primitives less another union.
struct Solid {
    add: Vec<Primitive>,
    subtract: Vec<Primitive>,
}

impl Solid {
    /// Signed distance (negative inside): exact for the block; for the bones the union's
    /// minimum, which near the outer surface is the distance to it.
    fn distance(&self, p: &Vector3<f64>) -> f64 {
        let mut d = self.add.iter().map(|s| s.distance(p)).fold(f64::INFINITY, f64::min);
        for s in &self.subtract {
            d = d.max(-s.distance(p));
        }
        d
    }

    /// As [`Solid::distance`] from the primitives' bounds: never larger in size than the
    /// true distance, so a ball of that radius about p holds no point of the solid's surface.
    fn distance_bound(&self, p: &Vector3<f64>) -> f64 {
        let mut d = self.add.iter().map(|s| s.distance_bound(p)).fold(f64::INFINITY, f64::min);
        for s in &self.subtract {
            d = d.max(-s.distance_bound(p));
        }
        d
    }

    fn bounds(&self) -> (Vector3<f64>, Vector3<f64>) {
        let mut lo = Vector3::repeat(f64::INFINITY);
        let mut hi = Vector3::repeat(f64::NEG_INFINITY);
        for s in &self.add {
            let (a, b) = s.bounds();
            lo = lo.inf(&a);
            hi = hi.sup(&b);
        }
        (lo, hi)
    }
}

fn mm(s: f64, x: f64, y: f64, z: f64) -> Vector3<f64> {
    Vector3::new(x, y, z) * (s * 1e-3)
}

/// The distal femur at `s` times an adult's size (dimensions in mm at s = 1): condyles
/// 13 × 27 × 22 (half-axes) 36 mm apart, their tops at z = 0; a metaphysis 72 × 52 × 48; a
/// shaft 28 across; a notch 10 wide between the condyles at the back.
fn femur(s: f64, shaft_length_m: f64) -> Solid {
    let shaft_top = -34.0 * s * 1e-3;
    Solid {
        add: vec![
            Primitive::Ellipsoid { centre: mm(s, -18.0, -3.0, -22.0), radii: mm(s, 13.0, 27.0, 22.0) },
            Primitive::Ellipsoid { centre: mm(s, 18.0, -3.0, -22.0), radii: mm(s, 13.0, 27.0, 22.0) },
            Primitive::Ellipsoid { centre: mm(s, 0.0, 0.0, -34.0), radii: mm(s, 36.0, 26.0, 24.0) },
            Primitive::Cylinder {
                centre: Vector3::new(0.0, 0.0, shaft_top - 0.5 * shaft_length_m),
                radii: [14.0 * s * 1e-3, 14.0 * s * 1e-3],
                half_height: 0.5 * shaft_length_m,
            },
        ],
        subtract: vec![Primitive::Box { centre: mm(s, 0.0, -16.0, -7.0), half: mm(s, 5.0, 14.0, 8.0) }],
    }
}

/// The proximal tibia at `s` times an adult's size (mm at s = 1): a plateau 74 × 48 with a
/// rounded top at z = 0 and a 4 mm dome over its rim, the eminence 3 mm above it, a
/// metaphysis 60 × 44 × 52, a tuberosity at the front, a shaft 26 across.
fn tibia(s: f64, shaft_length_m: f64) -> Solid {
    let shaft_top = -30.0 * s * 1e-3;
    Solid {
        add: vec![
            Primitive::Ellipsoid { centre: mm(s, 0.0, 0.0, -4.0), radii: mm(s, 37.0, 24.0, 4.0) },
            Primitive::Cylinder { centre: mm(s, 0.0, 0.0, -10.0), radii: [37.0 * s * 1e-3, 24.0 * s * 1e-3], half_height: 6.0 * s * 1e-3 },
            Primitive::Ellipsoid { centre: mm(s, 0.0, 0.0, -2.0), radii: mm(s, 5.0, 9.0, 5.0) },
            Primitive::Ellipsoid { centre: mm(s, 0.0, 0.0, -20.0), radii: mm(s, 30.0, 22.0, 26.0) },
            Primitive::Ellipsoid { centre: mm(s, 0.0, 18.0, -26.0), radii: mm(s, 10.0, 8.0, 14.0) },
            Primitive::Cylinder {
                centre: Vector3::new(0.0, 0.0, shaft_top - 0.5 * shaft_length_m),
                radii: [13.0 * s * 1e-3, 13.0 * s * 1e-3],
                half_height: 0.5 * shaft_length_m,
            },
        ],
        subtract: vec![],
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_grid_made_elsewhere_is_read_from_its_file_and_checked() {
        let dir = std::env::temp_dir().join(format!("knee-grid-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("grid.raw");
        let dims = [5usize, 4, 3];
        let bytes: Vec<u8> = (0..60).map(|n| (n % 4) as u8).collect();
        std::fs::write(&file, &bytes).unwrap();
        let w = WorkpieceConfig::Grid { file: file.to_string_lossy().into_owned(), origin_m: [0.1, 0.15, -0.01], voxel_m: 0.5e-3, dims };
        w.validate().unwrap();
        let spec = w.grid_spec(0.5e-3).unwrap();
        assert_eq!((spec.dims, spec.origin_m), (dims, [0.1, 0.15, -0.01]));
        assert_eq!(w.voxelise(spec).unwrap().bytes(), &bytes[..]);
        std::fs::write(&file, &bytes[..59]).unwrap();
        let e = w.voxelise(spec).err().expect("refused");
        assert!(e.starts_with("cutting.workpiece.file") && e.contains("59 bytes"), "{e}");
        assert!(w.grid_spec(0.4e-3).unwrap_err().starts_with("cutting.workpiece.voxel_m"));
        let huge = WorkpieceConfig::Grid { file: "x".into(), origin_m: [0.0; 3], voxel_m: 0.1e-3, dims: [800, 800, 600] };
        assert!(huge.grid_spec(0.1e-3).unwrap_err().contains("over the 64 MiB budget"));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    use super::*;

    fn femur_config(rotation_rad: [f64; 3]) -> WorkpieceConfig {
        WorkpieceConfig::Femur { scale: 1.0, cortical_thickness_m: 0.002, shaft_length_m: 0.01, position_m: [0.13, 0.157, -0.01], rotation_rad }
    }

    #[test]
    fn the_block_fills_its_box_below_its_origin() {
        let w = WorkpieceConfig::Block { size_m: [0.02, 0.01, 0.004], material: BlockMaterial::Foam, position_m: [0.1, 0.2, -0.001], rotation_rad: [0.0; 3] };
        let (lo, hi) = w.base_bounds();
        assert!((lo - Vector3::new(0.09, 0.195, -0.005)).norm() < 1e-12 && (hi - Vector3::new(0.11, 0.205, -0.001)).norm() < 1e-12, "{lo} {hi}");
        let g = w.voxelise(w.grid_spec(0.5e-3).unwrap()).unwrap();
        assert_eq!(g.spec().dims, [40, 20, 8]);
        assert_eq!(g.count(Material::Foam), 40 * 20 * 8);
        // Turned a quarter about z: the same voxels, now 10 × 20 mm.
        let w = WorkpieceConfig::Block {
            size_m: [0.02, 0.01, 0.004],
            material: BlockMaterial::Foam,
            position_m: [0.1, 0.2, -0.001],
            rotation_rad: [0.0, 0.0, core::f64::consts::FRAC_PI_2],
        };
        let g = w.voxelise(w.grid_spec(0.5e-3).unwrap()).unwrap();
        assert_eq!(g.spec().dims, [20, 40, 8]);
        assert_eq!(g.count(Material::Foam), 40 * 20 * 8);
    }

    #[test]
    fn the_femur_has_a_cortical_shell_of_the_given_thickness_over_cancellous_bone() {
        let w = femur_config([0.0; 3]);
        let h = 0.25e-3;
        let g = w.voxelise(w.grid_spec(h).unwrap()).unwrap();
        let (cortical, cancellous) = (g.volume_m3(Material::Cortical), g.volume_m3(Material::Cancellous));
        assert!(cortical > 0.0 && cancellous > cortical, "{cortical} {cancellous}");
        // Down a column through the lateral condyle's top: empty, then 2 mm of cortex, then
        // cancellous bone.
        let x = Vector3::new(0.13 + 0.018, 0.157 - 0.003, 0.0);
        let spec = *g.spec();
        let i = ((x[0] - spec.origin_m[0]) / h) as isize;
        let j = ((x[1] - spec.origin_m[1]) / h) as isize;
        let column: Vec<u8> = (0..spec.dims[2] as isize).rev().map(|k| g.get(i, j, k)).collect();
        let first_bone = column.iter().position(|&m| m != 0).unwrap();
        let shell = column[first_bone..].iter().take_while(|&&m| m == Material::Cortical.code()).count();
        assert!((shell as f64 * h - 0.002).abs() <= 1.5 * h, "shell {} mm", shell as f64 * h * 1e3);
        assert_eq!(column[first_bone + shell], Material::Cancellous.code());
        // The top of the condyle lies at the pose's z (−10 mm), to a voxel.
        let top_z = spec.origin_m[2] + (spec.dims[2] - first_bone) as f64 * h;
        assert!((top_z + 0.01).abs() <= h, "{top_z}");
    }

    #[test]
    fn the_block_skip_agrees_with_voxel_by_voxel() {
        let w =
            WorkpieceConfig::Tibia { scale: 0.5, cortical_thickness_m: 0.0015, shaft_length_m: 0.005, position_m: [0.0; 3], rotation_rad: [0.3, -0.2, 0.5] };
        let spec = w.grid_spec(0.4e-3).unwrap();
        let fast = w.voxelise(spec).unwrap();
        let solid = w.solid();
        let pose = w.pose();
        let r_t = pose.rotation().transpose();
        let slow = Grid::filled(spec, |p| {
            let d = solid.distance(&pose.to_local(&r_t, p));
            if d >= 0.0 {
                0
            } else if d >= -0.0015 {
                2
            } else {
                3
            }
        });
        let differ = fast.bytes().iter().zip(slow.bytes()).filter(|(a, b)| a != b).count();
        assert_eq!(differ, 0, "voxels that differ");
    }

    #[test]
    fn bad_workpieces_are_named() {
        let bad = WorkpieceConfig::Block { size_m: [0.02, -0.01, 0.004], material: BlockMaterial::Foam, position_m: [0.0; 3], rotation_rad: [0.0; 3] };
        assert!(bad.validate().unwrap_err().starts_with("cutting.workpiece.size_m[1]"));
        let bad = WorkpieceConfig::Femur { scale: 1.0, cortical_thickness_m: 0.0, shaft_length_m: 0.01, position_m: [0.0; 3], rotation_rad: [0.0; 3] };
        assert!(bad.validate().unwrap_err().starts_with("cutting.workpiece.cortical_thickness_m"));
        let bad = femur_config([f64::NAN, 0.0, 0.0]);
        assert!(bad.validate().unwrap_err().starts_with("cutting.workpiece.rotation_rad[0]"));
    }
}
