//! The material model of cutting: what the cutter removes, and the force it meets, against
//! the exact geometry and the thesis's figures (7.5.1, Fig. 7.31 of 7.5.2, chapter 8's rule).

mod common;

use common::{drive, femur, foam_block, resistance, with_cutter, TS2_S};
use firmware_sim::workpiece::{CutterConfig, Material, MaterialCutting, Workpiece};
use firmware_sim::{CuttingConfig, HandConfig, RigParams, SimRig};
use knee_hal::{HandAnchor, Rig, RigOutputs};
use nalgebra::Vector3;
use std::f64::consts::PI;

const R: f64 = 0.0025;

/// The depth of the cleared material below z = 0 in the column at (x, y), m.
fn cleared_depth(w: &Workpiece, x: f64, y: f64) -> f64 {
    let g = w.grid();
    let s = g.spec();
    let i = ((x - s.origin_m[0]) / s.voxel_m) as isize;
    let j = ((y - s.origin_m[1]) / s.voxel_m) as isize;
    let top = s.dims[2] as isize - 1;
    let empty = (0..=top).rev().take_while(|&k| g.get(i, j, k) == 0).count();
    empty as f64 * s.voxel_m
}

#[test]
fn a_straight_pass_removes_the_groove_within_half_a_voxel_of_its_walls() {
    // A 20 mm pass 2 mm deep: the end mill's groove is the 5 mm slot with round ends; the
    // 6 mm ball's, centred 0.5 mm above the surface, a circular segment swept, with a cap at
    // the ends. The floor (z = −2 mm) lies on voxel faces; the centre sampling puts each cut
    // wall within half a voxel of the true one, so the volume is within (walls' area) × h/2.
    let (len, depth, y0) = (0.02, 0.002, 0.37e-3);
    for h in [0.1e-3, 0.2e-3, 0.4e-3] {
        let mut w = Workpiece::new(&foam_block([0.03, 0.02, 0.01], h), 0.0).unwrap();
        drive(&mut w, Vector3::new(-0.5 * len, y0, -depth), Vector3::new(0.5 * len, y0, -depth), 0.012, |_, _, _| {});
        let exact = depth * (len * 2.0 * R + PI * R * R);
        let walls = depth * (2.0 * len + 2.0 * PI * R);
        let err = w.removed_total_m3() - exact;
        println!(
            "end mill h {:.1} mm: removed {:.2} mm³, exact {:.2}, error {:+.2} % (bound {:.2} %)",
            h * 1e3,
            w.removed_total_m3() * 1e9,
            exact * 1e9,
            100.0 * err / exact,
            100.0 * walls * h / 2.0 / exact
        );
        assert!(err.abs() <= walls * h / 2.0, "h {h}: {err}");
        assert_eq!(w.removed_m3()[Material::Foam as usize], w.removed_total_m3());
        // A flat floor: every column within the slot (clear of its walls by a voxel) cut to
        // 2 mm, none deeper.
        for dy in [-2.0e-3, -1.0e-3, 0.0, 1.0e-3, 2.0e-3] {
            let d = cleared_depth(&w, 0.0, y0 + dy);
            assert!((d - depth).abs() < 1e-9, "h {h}: end mill floor at {dy}: {d}");
        }

        let ball = CutterConfig::Ball { diameter_m: 0.006, flutes: 2 };
        let mut w = Workpiece::new(&with_cutter(foam_block([0.03, 0.02, 0.01], h), ball), 0.0).unwrap();
        let (rb, a) = (0.003, 0.0005);
        drive(&mut w, Vector3::new(-0.5 * len, y0, a), Vector3::new(0.5 * len, y0, a), 0.012, |_, _, _| {});
        let segment = rb * rb * (a / rb).acos() - a * (rb * rb - a * a).sqrt();
        let cap_h = rb - a;
        let exact = segment * len + PI * cap_h * cap_h * (3.0 * rb - cap_h) / 3.0;
        let half_angle = (a / rb).acos();
        let walls = 2.0 * half_angle * rb * len + 2.0 * PI * rb * cap_h;
        let err = w.removed_total_m3() - exact;
        println!(
            "ball     h {:.1} mm: removed {:.2} mm³, exact {:.2}, error {:+.2} % (bound {:.2} %)",
            h * 1e3,
            w.removed_total_m3() * 1e9,
            exact * 1e9,
            100.0 * err / exact,
            100.0 * walls * h / 2.0 / exact
        );
        assert!(err.abs() <= walls * h / 2.0, "h {h}: {err}");
        // A round floor: the depth across the groove follows the ball, to a voxel.
        for dy in [-2.0e-3, -1.0e-3, 0.0, 1.0e-3, 2.0e-3] {
            let d = cleared_depth(&w, 0.0, y0 + dy);
            let want = (rb * rb - dy * dy).sqrt() - a;
            assert!((d - want).abs() <= h, "h {h}: ball floor at {dy}: {d} vs {want}");
        }
    }
}

#[test]
fn the_foam_resists_a_6_mm_s_down_cut_with_1_5_n() {
    // 7.5.1: "When the speed of the manipulator was 6 mm/sec., the down cutting resistance
    // was about 1.5N". Once the 5 mm flat end is wholly in the foam its 64 sample points all
    // read foam, and they hold the end's area exactly: 1.5 N to rounding at every voxel size.
    for h in [0.1e-3, 0.2e-3, 0.4e-3] {
        let mut w = Workpiece::new(&foam_block([0.02, 0.02, 0.01], h), 0.0).unwrap();
        let mut deep = vec![];
        drive(&mut w, Vector3::new(0.0003, 0.0007, 0.001), Vector3::new(0.0003, 0.0007, -0.003), 0.006, |w, p, v| {
            if p[2] < -0.0005 {
                deep.push(resistance(w, v));
            }
        });
        for f in &deep {
            assert!((f - 1.5).abs() < 1e-9, "h {h}: {f} N");
        }
        // Twice the speed, twice the force (eq. 4.2's K_c Ẋ at a given engagement).
        let v = Vector3::new(0.0, 0.0, -0.012);
        assert!((resistance(&w, &v) - 3.0).abs() < 1e-9);
    }
}

#[test]
fn a_cut_through_the_cortex_rises_with_contact_dips_at_break_through_and_is_faster_harder() {
    // Fig. 7.31 (7.5.2): the down-cutting resistance rises as the contact grows, drops "a
    // little" as the cutter breaks through the outer layer, and is higher at 12 mm/s than at
    // 6 mm/s. Chapter 8: under 9 N cutting the hardest tissue at working speed. The end mill
    // goes down through the top of a condyle (1.5 mm of cortex).
    let mut w6 = Workpiece::new(&femur(1.0, 0.25e-3), 0.0).unwrap();
    let trace = |w: &mut Workpiece, speed: f64| {
        let mut out = vec![];
        drive(w, Vector3::new(0.018, -0.003, 0.0008), Vector3::new(0.018, -0.003, -0.004), speed, |w, p, v| out.push((-p[2], resistance(w, v))));
        out
    };
    let slow = trace(&mut w6, 0.006);
    let mut w12 = Workpiece::new(&femur(1.0, 0.25e-3), 0.0).unwrap();
    let fast = trace(&mut w12, 0.012);
    let at = |t: &[(f64, f64)], depth: f64| t.iter().min_by(|a, b| (a.0 - depth).abs().total_cmp(&(b.0 - depth).abs())).unwrap().1;
    let (peak_i, peak) = slow.iter().enumerate().map(|(i, s)| (i, s.1)).max_by(|a, b| a.1.total_cmp(&b.1)).unwrap();
    let peak_depth = slow[peak_i].0;
    println!("6 mm/s: peak {peak:.2} N at {:.2} mm deep; after the cortex (3 mm) {:.2} N", peak_depth * 1e3, at(&slow, 0.003));
    for d in [0.0, 0.2e-3, 0.4e-3, 0.8e-3, 1.2e-3, 1.6e-3, 2.0e-3, 3.0e-3] {
        println!("  depth {:.1} mm: {:.2} N at 6 mm/s, {:.2} N at 12 mm/s", d * 1e3, at(&slow, d), at(&fast, d));
    }
    // Rises: from first contact to the peak the force never falls.
    let first = slow.iter().position(|s| s.1 > 0.0).unwrap();
    for s in slow[first..=peak_i].windows(2) {
        assert!(s[1].1 >= s[0].1 - 1e-9, "fell while the contact grew: {s:?}");
    }
    assert!(peak_depth > 0.0 && peak_depth < 0.0015 + 0.0005, "the peak lies in the cortex: {peak_depth}");
    // Dips: past the cortex it is lower than the peak, by a little (a quarter, the model's
    // cancellous/cortical ratio), not to nothing.
    let past = at(&slow, 0.003);
    assert!(past < 0.9 * peak && past > 0.5 * peak, "past the cortex {past} vs peak {peak}");
    // Faster is harder: twice the force at every depth.
    for d in [0.4e-3, 1.0e-3, 3.0e-3] {
        let (a, b) = (at(&slow, d), at(&fast, d));
        assert!(b > 1.9 * a && b < 2.1 * a, "at {d}: {a} N at 6 mm/s, {b} N at 12 mm/s");
    }
    // Under 9 N at 12 mm/s, its ripple's peaks too.
    let fast_peak = fast.iter().map(|s| s.1).fold(0.0, f64::max);
    let ripple = MaterialCutting::new(femur(1.0, 0.25e-3).workpiece).ripple_share;
    println!("12 mm/s: peak {fast_peak:.2} N, with the ripple {:.2} N", fast_peak * (1.0 + ripple));
    assert!(fast_peak * (1.0 + ripple) < 9.0, "{fast_peak}");
}

#[test]
fn the_force_does_not_depend_on_the_voxel_size() {
    // The same paths at 0.1, 0.2 and 0.4 mm: a slot 2 mm deep in foam at 12 mm/s, then a
    // ramp down at 20° into a condyle of the femur. The patches are fixed on the cutter and
    // read the interpolated material ahead of it, so in steady cutting the force is the
    // same; where the cutter meets a surface, the voxelised surface lies within h/2 of the
    // true one, which moves the force's rise by as much (at most 0.2 mm at 0.4 mm voxels).
    let slot = |h: f64| {
        let mut w = Workpiece::new(&foam_block([0.04, 0.02, 0.01], h), 0.0).unwrap();
        let mut f = vec![];
        drive(&mut w, Vector3::new(-0.015, 0.0011, -0.002), Vector3::new(0.015, 0.0011, -0.002), 0.012, |w, _, v| f.push(resistance(w, v)));
        f
    };
    let (a, b, c) = (slot(0.1e-3), slot(0.2e-3), slot(0.4e-3));
    let steady = |f: &[f64]| f[f.len() / 4..].iter().sum::<f64>() / (f.len() - f.len() / 4) as f64;
    println!("slot: {:.4} {:.4} {:.4} N", steady(&a), steady(&b), steady(&c));
    for f in [&a, &c] {
        assert!((steady(f) / steady(&b) - 1.0).abs() < 1e-3, "{} vs {}", steady(f), steady(&b));
    }
    let ramp = |h: f64| {
        // The femur at 0.6 of its size, to fit the budget at 0.1 mm (51 MB).
        let mut w = Workpiece::new(&femur(0.6, h), 0.0).unwrap();
        let mut f = vec![];
        let (from, to) = (Vector3::new(0.002, -0.0018, 0.0008), Vector3::new(0.014, -0.0018, 0.0008 - 0.012 * 20f64.to_radians().tan()));
        drive(&mut w, from, to, 0.012, |w, p, v| f.push((p[0], resistance(w, v))));
        f
    };
    let (a, b, c) = (ramp(0.1e-3), ramp(0.2e-3), ramp(0.4e-3));
    let peak = b.iter().map(|s| s.1).fold(0.0, f64::max);
    // Compared where the force is set by the material, not by where the surface was met: a
    // trace against another shifted by up to half the coarser voxel along the path.
    let worst = |x: &[(f64, f64)], y: &[(f64, f64)], shift: f64| {
        let ticks = (shift / (0.012 * TS2_S)).ceil() as usize;
        x.iter()
            .enumerate()
            .map(|(i, s)| {
                let lo = i.saturating_sub(ticks);
                let hi = (i + ticks).min(y.len() - 1);
                y[lo..=hi].iter().map(|t| (t.1 - s.1).abs()).fold(f64::INFINITY, f64::min)
            })
            .fold(0.0, f64::max)
    };
    let (ab, cb) = (worst(&a, &b, 0.1e-3), worst(&c, &b, 0.2e-3));
    println!("ramp into bone: peak {peak:.2} N; 0.1 vs 0.2 mm {:.2} %, 0.4 vs 0.2 mm {:.2} % of the peak", 100.0 * ab / peak, 100.0 * cb / peak);
    // What is left is the voxelisation of the two curved surfaces the cutter crosses, the
    // bone's and the cortex's inner one (each within h/2 of the true one; the cortex is 1.5 mm,
    // 3.75 voxels of 0.4 mm): within 3 % of the peak between 0.1 and 0.2 mm, 8 % between 0.4
    // and 0.2 mm (measured 2.1 % and 5.9 %).
    assert!(ab < 0.03 * peak && cb < 0.08 * peak, "{ab} {cb} of {peak}");
}

#[test]
fn the_force_is_smooth_at_the_inner_rate() {
    // At 12 mm/s into the femur: from one tick to the next the force changes by a small part
    // of itself, though the cutter moves through whole voxels (7.5 µm a tick, 0.25 mm voxels:
    // the voxels removed in one tick would give a force that jumps between zero and many
    // times its mean).
    let mut w = Workpiece::new(&femur(1.0, 0.25e-3), 0.0).unwrap();
    let mut f = vec![];
    let mut removed = vec![];
    drive(&mut w, Vector3::new(0.006, -0.003, -0.001), Vector3::new(0.026, -0.003, -0.002), 0.012, |w, _, v| {
        f.push(resistance(w, v));
        removed.push(w.removed_total_m3());
    });
    let peak = f.iter().cloned().fold(0.0, f64::max);
    let step = f.windows(2).map(|s| (s[1] - s[0]).abs()).fold(0.0, f64::max);
    println!("peak {peak:.2} N, largest step between ticks {step:.4} N ({:.2} %)", 100.0 * step / peak);
    assert!(step < 0.01 * peak, "{step} of {peak}");
    // The naive force from each tick's removed volume, for contrast.
    let per_tick: Vec<f64> = removed.windows(2).map(|r| r[1] - r[0]).collect();
    let busy = per_tick.iter().filter(|&&r| r > 0.0).count();
    println!("ticks that removed anything: {busy} of {}", per_tick.len());
    assert!(busy < per_tick.len() * 9 / 10, "the removal itself is lumpy at the inner rate");
}

/// A rig with the material model, the spring hand on the handle at `anchor`.
fn rig(cutting: MaterialCutting, seed: u64) -> SimRig {
    let hand = HandConfig::Spring { stiffness_n_per_m: 3000.0, damping_n_s_per_m: 20.0, force_limit_n: 40.0 };
    SimRig::new(RigParams::default(), hand, CuttingConfig::Material(Box::new(cutting)), seed, TS2_S)
}

/// Runs the rig `ticks` ticks with the spindle as given, the hand's anchor moved by `anchor(t)`.
fn run(rig: &mut SimRig, from_tick: usize, ticks: usize, spindle: bool, anchor: impl Fn(f64) -> [f64; 3], mut each: impl FnMut(&SimRig)) {
    for k in from_tick..from_tick + ticks {
        let t = k as f64 * TS2_S;
        rig.set_operator_hand(&HandAnchor { x_m: anchor(t), on_handle: true });
        rig.read(t).unwrap();
        rig.write(t, &RigOutputs { dac_codes: [0; 3], brake_on: false, cutter_on: spindle }).unwrap();
        each(rig);
    }
}

/// A foam block under the cutter's start (0.13, 0.157, 0), its top `gap` below the tip.
fn foam_under_the_cutter(gap: f64) -> MaterialCutting {
    let mut c = foam_block([0.03, 0.03, 0.01], 0.2e-3);
    c.workpiece = firmware_sim::workpiece::WorkpieceConfig::Block {
        size_m: [0.03, 0.03, 0.01],
        material: firmware_sim::workpiece::BlockMaterial::Foam,
        position_m: [0.13, 0.157, -gap],
        rotation_rad: [0.0; 3],
    };
    c
}

#[test]
fn a_stopped_spindle_cuts_nothing_and_the_material_holds_the_cutter() {
    // The hand pulls the cutter down onto the foam 1 mm below with the spindle stopped: no
    // voxel goes, and the cutter stops at the surface, held by eq. 5.46's contact.
    let mut r = rig(foam_under_the_cutter(0.001), 1);
    let foam = r.workpiece().unwrap().grid().count(Material::Foam);
    let down = |t: f64| [0.13, 0.157, -(0.006 * t).min(0.01)];
    let mut deepest: f64 = 0.0;
    run(&mut r, 0, 3200, false, down, |r| deepest = deepest.max(-0.001 - r.truth().x_m[2]));
    let t = r.truth();
    let cut = r.cut_truth();
    println!(
        "stopped: tip {:.4} mm, deepest {:.4} mm into the foam, contact force {:.2} N, hand {:.2} N",
        t.x_m[2] * 1e3,
        deepest * 1e3,
        cut.force_n[2],
        t.hand_force_n[2]
    );
    assert_eq!(r.workpiece().unwrap().grid().count(Material::Foam), foam, "nothing removed");
    assert_eq!(r.workpiece().unwrap().removed_total_m3(), 0.0);
    assert!(cut.in_contact, "held by the material");
    // The hand pulls down ~30 N; the contact holds it to within the Z axis's stiction.
    assert!(t.hand_force_n[2] < -20.0, "{:?}", t.hand_force_n);
    assert!((cut.force_n[2] + t.hand_force_n[2]).abs() < 4.0, "contact {} vs hand {}", cut.force_n[2], t.hand_force_n[2]);
    // 30 N on 5e5 N/m: 0.06 mm in, and never a tenth of a millimetre.
    assert!(deepest > 0.0 && deepest < 0.1e-3, "{deepest}");
    // Spindle on: it cuts its way down, at the speed at which the foam's resistance balances the pull.
    let z0 = r.truth().x_m[2];
    run(&mut r, 3200, 1600, true, down, |_| {});
    let went = z0 - r.truth().x_m[2];
    println!("running: {:.2} mm down in 1 s, {:.1} mm³ removed", went * 1e3, r.workpiece().unwrap().removed_total_m3() * 1e9);
    assert!(went > 1e-3 && r.workpiece().unwrap().removed_total_m3() > 0.0);
}

#[test]
fn in_the_rig_the_foam_slows_the_hand_by_its_resistance() {
    // The hand's spring drags the anchor down at 6 mm/s through the foam with the spindle
    // running: the cutter follows at 6 mm/s, and the model's force on it is the thesis's
    // 1.5 N (the mean over the ripple, which averages out over whole tooth periods).
    let mut r = rig(foam_under_the_cutter(0.0005), 1);
    let mut forces = vec![];
    let mut speeds = vec![];
    run(
        &mut r,
        0,
        1600,
        true,
        |t| [0.13, 0.157, -0.006 * t],
        |r| {
            if r.truth().time_s > 0.5 {
                forces.push(r.cut_truth().force_n[2]);
                speeds.push(r.truth().dq[2]);
            }
        },
    );
    let f = forces.iter().sum::<f64>() / forces.len() as f64;
    let v = speeds.iter().sum::<f64>() / speeds.len() as f64;
    println!("speed {:.3} mm/s, force {f:.3} N", v * 1e3);
    assert!((v + 0.006).abs() < 0.0003, "the cutter keeps up with the hand: {v}");
    // The force is 1.5 N × (speed / 6 mm/s); the ripple's samples at the tick's first plant
    // step average to within 2 % of its mean over 0.5 s.
    assert!((f / (1.5 * v / -0.006) - 1.0).abs() < 0.02, "{f}");
    // What the run's scoring reads at the end (Rig::workpiece): the grid as cut, and the
    // cutting force over every plant step that cut, its ripple's peaks included.
    let view = knee_hal::Rig::workpiece_view(&r).expect("a simulated workpiece");
    let w = r.workpiece().unwrap();
    assert_eq!(view.materials, w.grid().bytes());
    assert_eq!(view.dims, w.grid().spec().dims);
    assert_eq!(view.removed_m3, w.removed_total_m3());
    let c = view.cutting;
    println!("cutting: {:.3} s, mean {:.3} N, peak {:.3} N", c.cutting_time_s, c.mean_force_n, c.peak_force_n);
    assert!(c.cutting_time_s > 0.5 && c.cutting_time_s <= 1600.0 * TS2_S + 1e-9);
    // The mean over the whole cut (the start, slower, included) is near the steady 1.5 N, and
    // the peak is the ripple's crest, 1 + r = 1.1 times the force (and more while it starts).
    assert!((c.mean_force_n - f).abs() < 0.1 * f, "{} vs {f}", c.mean_force_n);
    assert!(c.peak_force_n > 1.05 * f && c.peak_force_n < 1.3 * f, "{}", c.peak_force_n);
}

#[test]
fn a_rig_without_a_workpiece_has_none_to_score() {
    let r = SimRig::new(RigParams::default(), HandConfig::None, CuttingConfig::eq618(10.0), 1, TS2_S);
    assert!(knee_hal::Rig::workpiece_view(&r).is_none());
}

#[test]
fn the_same_seed_cuts_the_same_and_another_seed_differently() {
    let cut = |seed| {
        let mut r = rig(foam_under_the_cutter(0.0005), seed);
        run(&mut r, 0, 800, true, |t| [0.13 + 0.01 * t, 0.157, -0.002], |_| {});
        (r.truth(), r.workpiece().unwrap().grid().bytes().to_vec())
    };
    let (a, b, c) = (cut(3), cut(3), cut(4));
    assert_eq!(a.0, b.0);
    assert!(a.1 == b.1, "the same voxels");
    assert_ne!(a.0, c.0, "the ripple's phase comes from the seed");
}

#[test]
fn a_grid_over_the_budget_is_refused_through_the_hosts_json_with_the_fix() {
    let json = r#"{"model": "material", "voxel_m": 0.0001,
        "workpiece": {"shape": "block", "size_m": [0.08, 0.08, 0.06], "position_m": [0.13, 0.157, -0.001]}}"#;
    let e = firmware_sim::sim_rig(firmware_sim::DEFAULT_RIG_TOML, r#"{"model": "none"}"#, json, 1, TS2_S).err().unwrap();
    println!("{e}");
    assert!(
        e.starts_with(
            "cutting.voxel_m = 0.0001: the workpiece's grid of 800 × 800 × 600 voxels needs 384.1 MB, over the 64 MiB budget; use cutting.voxel_m ≥ 0."
        ),
        "{e}"
    );
    let e = firmware_sim::sim_rig(firmware_sim::DEFAULT_RIG_TOML, r#"{"model": "none"}"#, &json.replace("0.0001", "0.00004"), 1, TS2_S).err().unwrap();
    assert!(e.starts_with("cutting.voxel_m = 0.00004: the voxel size must be between"), "{e}");
}
