//! The workpiece where it truly is: its nominal pose displaced (given, or drawn from the rig's
//! seed), voxelised there, and reported through the rig's workpiece hook for scoring.

use firmware_sim::workpiece::{Displacement, MaterialCutting, WorkpieceConfig};
use firmware_sim::{CuttingConfig, HandConfig, RigParams, SimRig};
use knee_hal::Rig;

const TS2_S: f64 = 625e-6;

fn tibia(displacement: Option<Displacement>) -> MaterialCutting {
    let w = WorkpieceConfig::Tibia {
        scale: 0.5,
        cortical_thickness_m: 0.0015,
        shaft_length_m: 0.005,
        position_m: [0.15, 0.157, -0.01],
        rotation_rad: [0.0, 0.0, 0.2],
    };
    MaterialCutting { displacement, voxel_m: 0.4e-3, ..MaterialCutting::new(w) }
}

fn rig(m: MaterialCutting, seed: u64) -> SimRig {
    SimRig::new(RigParams::default(), HandConfig::None, CuttingConfig::Material(Box::new(m)), seed, TS2_S)
}

#[test]
fn without_a_displacement_the_workpiece_is_where_the_plan_assumes() {
    let r = rig(tibia(None), 1);
    let p = r.workpiece_view().unwrap().pose.unwrap();
    assert_eq!(p.position_m, [0.15, 0.157, -0.01]);
    assert!((p.rotation_rad[2] - 0.2).abs() < 1e-15);
}

#[test]
fn a_given_displacement_moves_the_voxels() {
    let d = Displacement::Given { rotation_rad: [0.0, 0.0, 0.0], translation_m: [0.004, 0.0, 0.0] };
    let (a, b) = (rig(tibia(None), 1), rig(tibia(Some(d)), 1));
    let (va, vb) = (a.workpiece_view().unwrap(), b.workpiece_view().unwrap());
    assert!((vb.pose.unwrap().position_m[0] - 0.154).abs() < 1e-12);
    // The same bone 4 mm along x: 10 voxels of 0.4 mm; its box moved with it.
    assert!((vb.origin_m[0] - va.origin_m[0] - 0.004).abs() < 1e-9);
    assert_eq!(va.materials, vb.materials);
}

#[test]
fn a_drawn_displacement_follows_the_seed_within_its_bounds() {
    let d = Displacement::Drawn { max_rotation_rad: 5f64.to_radians(), max_translation_m: 0.005 };
    let pose = |seed| rig(tibia(Some(d.clone())), seed).workpiece_view().unwrap().pose.unwrap();
    let (p1, p1b, p2) = (pose(1), pose(1), pose(2));
    assert_eq!(p1, p1b);
    assert_ne!(p1, p2);
    for p in [p1, p2] {
        let moved = ((p.position_m[0] - 0.15).powi(2) + (p.position_m[1] - 0.157).powi(2) + (p.position_m[2] + 0.01).powi(2)).sqrt();
        assert!(moved <= 0.005 + 1e-12, "{moved}");
    }
}

#[test]
fn an_unresolved_displacement_is_refused_by_the_workpiece() {
    let d = Displacement::Given { rotation_rad: [0.0; 3], translation_m: [0.001, 0.0, 0.0] };
    let err = firmware_sim::workpiece::Workpiece::new(&tibia(Some(d)), 0.0).err().unwrap();
    assert!(err.starts_with("cutting.displacement: the workpiece's true pose is not resolved"), "{err}");
}
