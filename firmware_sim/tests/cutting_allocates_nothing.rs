//! The rig's tick with the material model — removal, the reading ahead of the cutter, the
//! stopped cutter's contact, the plant's sub-steps under the force — allocates nothing, nor does
//! taking the workpiece's changed blocks between ticks; and a
//! grid over the memory budget is refused before anything large is allocated.

use firmware_sim::{CuttingConfig, HandConfig, MaterialCutting, RigParams, SimRig};
use knee_hal::{HandAnchor, Rig, RigOutputs};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};

struct Counting;
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);
static LARGEST: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    /// Set on the thread under test: the harness's own threads allocate when they like.
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}

// SAFETY: every call is passed on to the system allocator unchanged; counting touches an atomic only.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.with(Cell::get) {
            ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
            LARGEST.fetch_max(layout.size(), Ordering::SeqCst);
        }
        // SAFETY: the caller's layout goes to the system allocator, as GlobalAlloc requires.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from System.alloc with this layout (every allocation goes there).
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if COUNTING.with(Cell::get) {
            ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
            LARGEST.fetch_max(new_size, Ordering::SeqCst);
        }
        // SAFETY: `ptr` came from System.alloc with `layout`; the caller gives a valid new size.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

const TS2_S: f64 = 625e-6;

fn counted<T>(f: impl FnOnce() -> T) -> (T, usize, usize) {
    ALLOCATIONS.store(0, Ordering::SeqCst);
    LARGEST.store(0, Ordering::SeqCst);
    COUNTING.with(|c| c.set(true));
    let out = f();
    COUNTING.with(|c| c.set(false));
    (out, ALLOCATIONS.load(Ordering::SeqCst), LARGEST.load(Ordering::SeqCst))
}

#[test]
fn cutting_ticks_allocate_nothing() {
    // Foam and a femur, each with the end mill and the ball: the cutter pulled through the
    // material by the hand with the spindle running, then stopped against it, then running.
    let workpieces = [
        r#"{"shape": "block", "size_m": [0.03, 0.03, 0.01], "position_m": [0.13, 0.157, 0.001]}"#,
        r#"{"shape": "femur", "scale": 0.6, "cortical_thickness_m": 0.0015, "shaft_length_m": 0.0, "position_m": [0.12, 0.157, 0.0005]}"#,
    ];
    let cutters = [r#"{"kind": "end-mill", "diameter_m": 0.005, "flute_length_m": 0.013}"#, r#"{"kind": "ball", "diameter_m": 0.006}"#];
    for workpiece in workpieces {
        for cutter in cutters {
            let json = format!(r#"{{"model": "material", "voxel_m": 0.0003, "workpiece": {workpiece}, "cutter": {cutter}}}"#);
            let cutting: CuttingConfig = serde_json::from_str(&json).unwrap();
            let hand = HandConfig::Spring { stiffness_n_per_m: 3000.0, damping_n_s_per_m: 20.0, force_limit_n: 40.0 };
            let mut rig = SimRig::new(RigParams::default(), hand, cutting, 1, TS2_S);
            // The workpiece's changes as a target takes them between ticks (every 0.2 s), into
            // a sample made before the loop.
            let mut blocks = vec![[0u32; 3]; 64];
            let mut voxels = vec![[0u8; knee_hal::WORKPIECE_BLOCK_VOXELS]; 64];
            let mut taken = 0;
            let (removed, n, _) = counted(|| {
                for k in 0..4000usize {
                    let t = k as f64 * TS2_S;
                    // Across and down through the material at 6 mm/s; the spindle stopped
                    // for the middle second.
                    let anchor = [0.13 + 0.006 * t, 0.157, -0.002 - 0.001 * t];
                    rig.set_operator_hand(&HandAnchor { x_m: anchor, on_handle: true });
                    rig.read(t).unwrap();
                    let spindle = !(1600..2400).contains(&k);
                    rig.write(t, &RigOutputs { dac_codes: [0; 3], brake_on: false, cutter_on: spindle }).unwrap();
                    std::hint::black_box(rig.cut_truth());
                    if k % 320 == 319 {
                        while let Some(n) = rig.take_workpiece_blocks(&mut blocks, &mut voxels) {
                            taken += n;
                            if n < blocks.len() {
                                break;
                            }
                        }
                    }
                }
                rig.workpiece().unwrap().removed_total_m3()
            });
            assert!(removed > 1e-9, "{workpiece} {cutter}: it cut ({removed} m³)");
            assert_eq!(n, 0, "{workpiece} {cutter}: {n} allocations in the ticks and the taking of their changes");
            assert!(taken > 0, "{workpiece} {cutter}: changed blocks were taken");
        }
    }
}

#[test]
fn the_milling_hands_ticks_allocate_nothing() {
    // Its path is made with the rig: the ticks that follow it, past its waits, allocate nothing.
    let json =
        r#"{"model": "material", "voxel_m": 0.0003, "workpiece": {"shape": "block", "size_m": [0.03, 0.03, 0.01], "position_m": [0.14, 0.157, -0.0005]}}"#;
    let cutting: CuttingConfig = serde_json::from_str(json).unwrap();
    let hand = r#"{"model": "mill", "centre_m": [0.14, 0.157], "half_size_m": [0.005, 0.003], "top_m": -0.0005, "depth_m": 0.002,
        "layer_m": 0.001, "step_over_m": 0.003, "feed_m_per_s": 0.01, "margin_m": 0.0005, "stiffness_n_per_m": 5000.0,
        "damping_n_s_per_m": 10.0, "force_limit_n": 20.0, "lag_m": 0.002, "wait_s": 0.2, "noise_n": 0.5, "resample_s": 0.005, "start_s": 0.0}"#;
    let hand: HandConfig = serde_json::from_str(hand).unwrap();
    let mut rig = SimRig::new(RigParams::default(), hand, cutting, 1, TS2_S);
    let (removed, n, _) = counted(|| {
        for k in 0..8000usize {
            let t = k as f64 * TS2_S;
            rig.read(t).unwrap();
            rig.write(t, &RigOutputs { dac_codes: [0; 3], brake_on: false, cutter_on: true }).unwrap();
        }
        rig.workpiece().unwrap().removed_total_m3()
    });
    assert!(removed > 1e-9, "it cut ({removed} m³)");
    assert_eq!(n, 0, "{n} allocations in the ticks");
}

#[test]
fn a_grid_over_the_budget_is_refused_before_it_is_allocated() {
    let mut c = MaterialCutting::new(serde_json::from_str(r#"{"shape": "block", "size_m": [0.08, 0.08, 0.06], "position_m": [0.0, 0.0, 0.0]}"#).unwrap());
    c.voxel_m = 0.1e-3;
    let cutting = CuttingConfig::Material(Box::new(c));
    let (made, _, largest) = counted(|| SimRig::try_new(RigParams::default(), HandConfig::None, cutting, 1, TS2_S).err());
    let e = made.expect("refused");
    assert!(e.contains("over the 64 MiB budget"), "{e}");
    assert!(largest < 1 << 20, "the refusal allocated {largest} bytes at once");
}
