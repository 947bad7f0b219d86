//! What cutting costs the rig's tick (removal, the reading ahead of the cutter, the plant's
//! sub-steps under the force): the 5 mm end mill at 12 mm/s milling a foam block in a raster,
//! 2 mm and 8 mm deep, at 0.2 and 0.1 mm voxels, against the same tick with no workpiece, the
//! rigs stepped in turn in one run so that they share the machine's load. Timings are
//! printed, not asserted (the VM stalls):
//!
//!   cargo test --release -p firmware-sim --test bench_cutting -- --ignored --nocapture

use firmware_sim::bench_cutting::{block, race, raster, TS2_S};
use firmware_sim::{CuttingConfig, Workpiece};
use nalgebra::Vector3;
use std::time::Instant;

const SPEED: f64 = 0.012;

fn percentile(sorted: &[f64], p: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

#[test]
#[ignore = "a benchmark: run with --ignored --nocapture"]
fn cutting_tick_cost() {
    let ticks = (0.23 / SPEED / TS2_S) as usize;
    println!("{ticks} ticks of Ts2 (10 plant steps each), the hand's anchor on a raster at 12 mm/s, each rig stepped in turn with a rig without a workpiece:");
    println!("{:<20} {:>8} {:>8} {:>9} {:>10} {:>10} {:>9} {:>12}", "", "p50 µs", "p99 µs", "max µs", "+p50 µs", "+p99 µs", "grid MB", "removed mm³");
    for (name, voxel_m, depth_m) in
        [("0.2 mm, 2 mm deep", 0.2e-3, 0.002), ("0.1 mm, 2 mm deep", 0.1e-3, 0.002), ("0.2 mm, 8 mm deep", 0.2e-3, 0.008), ("0.1 mm, 8 mm deep", 0.1e-3, 0.008)]
    {
        let r = race(voxel_m, depth_m, SPEED, ticks).unwrap();
        let mut times = [r.bare_us, r.cutting_us];
        for t in &mut times {
            t.sort_by(f64::total_cmp);
        }
        let (b50, b99) = (percentile(&times[0], 0.5), percentile(&times[0], 0.99));
        let (p50, p99) = (percentile(&times[1], 0.5), percentile(&times[1], 0.99));
        let mb = r.grid_bytes as f64 / 1e6;
        println!("{:<20} {b50:>8.1} {b99:>8.1} {:>9.1}", "  (no workpiece)", times[0][ticks - 1]);
        println!(
            "{name:<20} {p50:>8.1} {p99:>8.1} {:>9.1} {:>10.1} {:>10.1} {mb:>9.1} {:>12.0}",
            times[1][ticks - 1],
            p50 - b50,
            p99 - b99,
            r.removed_m3 * 1e9
        );
    }
}

#[test]
#[ignore = "a benchmark: run with --ignored --nocapture"]
fn voxelising_cost() {
    // The largest box the budget must hold at 0.2 mm (80 × 80 × 60 mm), and the bones.
    for (name, workpiece) in [
        ("foam block 80 × 80 × 60 mm", r#"{"shape": "block", "size_m": [0.08, 0.08, 0.06], "position_m": [0.13, 0.157, 0.0]}"#),
        ("femur, 30 mm of shaft", r#"{"shape": "femur", "cortical_thickness_m": 0.002, "position_m": [0.13, 0.157, 0.0]}"#),
        ("tibia, 30 mm of shaft", r#"{"shape": "tibia", "cortical_thickness_m": 0.002, "position_m": [0.13, 0.157, 0.0]}"#),
    ] {
        let json = format!(r#"{{"model": "material", "workpiece": {workpiece}}}"#);
        let cutting: CuttingConfig = serde_json::from_str(&json).unwrap();
        let start = Instant::now();
        let r = firmware_sim::bench_cutting::rig(cutting);
        let w = r.workpiece().unwrap();
        let spec = w.grid().spec();
        println!("{name:<28} at 0.2 mm: {:?} voxels, {:.1} MB, built in {:.2} s", spec.dims, spec.bytes() as f64 / 1e6, start.elapsed().as_secs_f64());
    }
}

#[test]
#[ignore = "a benchmark: run with --ignored --nocapture"]
fn workpiece_tick_alone() {
    // The removal and the reading ahead of the cutter without the plant: the cutter moved
    // along the same raster at exactly 12 mm/s, 2 mm deep, `Workpiece::tick` timed alone.
    let ticks = (0.23 / SPEED / TS2_S) as usize;
    println!("{ticks} ticks of the workpiece alone, the cutter on the raster at 12 mm/s, 2 mm deep:");
    for voxel_m in [0.2e-3, 0.1e-3] {
        let CuttingConfig::Material(m) = block(voxel_m, 0.002).unwrap() else {
            unreachable!()
        };
        let mut w = Workpiece::new(&m, 0.0).unwrap();
        let mut times = Vec::with_capacity(ticks);
        let mut last = Vector3::new(0.13, 0.157, 0.0);
        for k in 0..ticks {
            let [x, y] = raster(k as f64 * TS2_S * SPEED);
            let p = Vector3::new(x, y, 0.0);
            let v = (p - last) / TS2_S;
            let start = Instant::now();
            w.tick(&p, &v, true);
            times.push(start.elapsed().as_secs_f64() * 1e6);
            last = p;
        }
        times.sort_by(f64::total_cmp);
        println!(
            "  {:.1} mm voxels: p50 {:.1} µs, p99 {:.1} µs, max {:.1} µs; {:.0} mm³ removed",
            voxel_m * 1e3,
            percentile(&times, 0.5),
            percentile(&times, 0.99),
            times[ticks - 1],
            w.removed_total_m3() * 1e9
        );
    }
}
