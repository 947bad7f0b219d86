//! The milling hand in the rig: it covers its region layer by layer with the spindle running,
//! and hard material slows it.

mod common;

use common::TS2_S;
use firmware_sim::workpiece::{BlockMaterial, Material, MaterialCutting, WorkpieceConfig};
use firmware_sim::{CuttingConfig, HandConfig, MillConfig, RigParams, SimRig};
use knee_hal::{Rig, RigOutputs};

/// A 12 × 8 mm region 1 mm deep in a block whose top lies 0.5 mm below the cutter's start
/// (0.13, 0.157, 0), no constraint: nothing stops the hand but the material.
fn mill() -> MillConfig {
    MillConfig {
        centre_m: [0.142, 0.157],
        half_size_m: [0.006, 0.004],
        round: false,
        bottom_half_size_m: None,
        top_m: -0.0005,
        depth_m: 0.001,
        layer_m: 0.001,
        step_over_m: 0.004,
        feed_m_per_s: 0.008,
        margin_m: 0.0,
        stiffness_n_per_m: 5000.0,
        damping_n_s_per_m: 10.0,
        force_limit_n: 20.0,
        lag_m: 0.002,
        wait_s: 1.0,
        noise_n: 0.5,
        resample_s: 0.005,
        start_s: 0.0,
    }
}

fn block(material: BlockMaterial) -> MaterialCutting {
    let mut c =
        MaterialCutting::new(WorkpieceConfig::Block { size_m: [0.04, 0.03, 0.01], material, position_m: [0.145, 0.157, -0.0005], rotation_rad: [0.0; 3] });
    c.voxel_m = 0.25e-3;
    c
}

/// Runs the rig with the amplifiers off and the spindle running for `duration_s`; the time at
/// which `volume_m3` had been removed (infinite if never).
fn run(r: &mut SimRig, duration_s: f64, volume_m3: f64) -> f64 {
    let mut reached = f64::INFINITY;
    for k in 0..(duration_s / TS2_S) as usize {
        let t = k as f64 * TS2_S;
        r.read(t).unwrap();
        r.write(t, &RigOutputs { dac_codes: [0; 3], brake_on: false, cutter_on: true }).unwrap();
        if reached.is_infinite() && r.workpiece().unwrap().removed_total_m3() >= volume_m3 {
            reached = t;
        }
    }
    reached
}

#[test]
fn the_milling_hand_clears_its_region_and_hard_material_slows_it() {
    let cut = |material, volume_m3| {
        let mut r = SimRig::new(RigParams::default(), HandConfig::Mill(mill()), CuttingConfig::Material(Box::new(block(material))), 1, TS2_S);
        let t = run(&mut r, 12.0, volume_m3);
        (r, t)
    };
    let (foam, _) = cut(BlockMaterial::Foam, f64::INFINITY);
    let w = foam.workpiece().unwrap();
    let g = w.grid();
    let spec = g.spec();
    // The top layer of the region (its centre's reach, the box): every column cleared 0.25 mm below the top.
    let (mut cleared, mut columns) = (0, 0);
    for i in 0..spec.dims[0] {
        for j in 0..spec.dims[1] {
            let c = spec.centre(i, j, 0);
            if (c[0] - 0.142).abs() < 0.006 && (c[1] - 0.157).abs() < 0.004 {
                let k = ((-0.00075 - spec.origin_m[2]) / spec.voxel_m) as isize;
                columns += 1;
                cleared += usize::from(g.get(i as isize, j as isize, k) == 0);
            }
        }
    }
    let path_s = mill().path_length_m() / 0.008;
    let removed = w.removed_total_m3();
    println!("foam: {cleared}/{columns} columns cleared, {:.1} mm³ removed (path {path_s:.2} s at the feed)", removed * 1e9);
    assert_eq!(cleared, columns, "the raster leaves no ridge: its step-over is under the cutter's diameter");
    assert!(g.count(Material::Foam) > 0);
    // The time to remove 90 % of it, in foam and in cortical bone.
    let (_, t_foam) = cut(BlockMaterial::Foam, 0.9 * removed);
    let (_, t_bone) = cut(BlockMaterial::Cortical, 0.9 * removed);
    println!("90 % removed: foam {t_foam:.2} s, cortical bone {t_bone:.2} s");
    assert!(t_foam > 0.5 * path_s && t_foam < 12.0);
    assert!(t_bone > 1.05 * t_foam, "the hard material slows the hand: {t_bone} vs {t_foam} s");
}

#[test]
fn the_milling_hand_reads_from_the_hosts_json_and_its_step_over_must_be_under_the_cutter() {
    let json = serde_json::to_string(&HandConfig::Mill(mill())).unwrap();
    assert!(json.contains("\"model\":\"mill\""), "{json}");
    let back: HandConfig = serde_json::from_str(&json).unwrap();
    assert_eq!(back, HandConfig::Mill(mill()));
    let e = serde_json::from_str::<HandConfig>(&json.replace("lag_m", "lag_mm")).unwrap_err().to_string();
    assert!(e.contains("lag_mm"), "{e}");
    let wide = MillConfig { step_over_m: 0.005, ..mill() };
    let e =
        SimRig::try_new(RigParams::default(), HandConfig::Mill(wide), CuttingConfig::Material(Box::new(block(BlockMaterial::Foam))), 1, TS2_S).err().unwrap();
    assert!(e.starts_with("hand.step_over_m = 0.005: must be under the cutter's diameter"), "{e}");
}
