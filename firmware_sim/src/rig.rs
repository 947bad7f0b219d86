//! The simulated rig behind the [`knee_hal::Rig`] trait.

use crate::hand::{CuttingConfig, Hand, HandConfig};
use crate::params::RigParams;
use crate::plant::{Load, Plant};
use crate::sensors;
use crate::workpiece::Workpiece;
use knee_hal::{CuttingStats, GroundTruth, HandAnchor, IoConfig, Rig, RigFault, RigInputs, RigOutputs, WorkpiecePose, WorkpieceView};
use nalgebra::Vector3;
use rand::Rng;
use rand_distr::StandardNormal;
use rand_pcg::Pcg64;

/// The longest stretch of time one `read` integrates; a longer gap (a stalled process) is
/// cut short so the simulation cannot freeze its caller.
const MAX_CATCH_UP_S: f64 = 1.0;

/// What the simulation knows and a real rig would not tell: for tests and plots.
pub type RigTruth = GroundTruth;

/// What the cutting model does at the moment: for tests, plots and the run's summary.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CutTruth {
    /// The cutting model's force on the cutter at the last plant step's start, N (base frame):
    /// eq. 6.18's, or the material's (cutting, with its ripple, or the stopped cutter's contact).
    pub force_n: [f64; 3],
    /// The material removed per second now, m³/s (the material model's reading ahead of the
    /// cutter; 0 for eq. 6.18).
    pub removal_rate_m3_per_s: f64,
    /// The material removed so far, m³ (0 for eq. 6.18).
    pub removed_m3: f64,
    /// Whether the stopped cutter is held by the material's contact.
    pub in_contact: bool,
}

/// The material's cutting force over the run: accumulated in every plant step in which the
/// running cutter met material.
#[derive(Clone, Copy, Debug, Default)]
struct CuttingTally {
    peak_n: f64,
    impulse_n_s: f64,
    time_s: f64,
}

impl CuttingTally {
    fn add(&mut self, force_n: f64, step_s: f64) {
        self.peak_n = self.peak_n.max(force_n);
        self.impulse_n_s += force_n * step_s;
        self.time_s += step_s;
    }

    fn stats(&self) -> CuttingStats {
        let mean_force_n = if self.time_s > 0.0 { self.impulse_n_s / self.time_s } else { 0.0 };
        CuttingStats { peak_force_n: self.peak_n, mean_force_n, cutting_time_s: self.time_s }
    }
}

pub struct SimRig {
    params: RigParams,
    plant: Plant,
    hand: Hand,
    cutting: CuttingConfig,
    /// The material model's workpiece (None for eq. 6.18).
    workpiece: Option<Workpiece>,
    hand_rng: Pcg64,
    cut_rng: Pcg64,
    noise_rng: Pcg64,
    step_s: f64,
    steps_done: u64,
    outputs: RigOutputs,
    hand_force: Vector3<f64>,
    cut_force: Vector3<f64>,
    tally: CuttingTally,
}

impl SimRig {
    /// A rig whose plant integrates in steps of `tick_s / substeps_per_tick`. The material
    /// model's workpiece is voxelised here, its memory touched before the first tick.
    ///
    /// Panics on a cutting model that fails [`CuttingConfig::validate`] (the host's input is
    /// validated where it is read, `files.rs`); [`SimRig::try_new`] returns the error instead.
    pub fn new(params: RigParams, hand: HandConfig, cutting: CuttingConfig, seed: u64, tick_s: f64) -> SimRig {
        SimRig::try_new(params, hand, cutting, seed, tick_s).unwrap_or_else(|e| panic!("{e}"))
    }

    /// As [`SimRig::new`], with the cutting model's error (naming its field) instead of a panic.
    pub fn try_new(params: RigParams, hand: HandConfig, cutting: CuttingConfig, seed: u64, tick_s: f64) -> Result<SimRig, String> {
        cutting.validate()?;
        hand.validate()?;
        if let (HandConfig::Mill(m), CuttingConfig::Material(c)) = (&hand, &cutting) {
            let d = c.cutter.diameter_m();
            if m.step_over_m >= d {
                return Err(format!(
                    "hand.step_over_m = {}: must be under the cutter's diameter ({d} m), or the raster leaves ridges uncut between its lines",
                    m.step_over_m
                ));
            }
        }
        let plant = Plant::new(&params);
        let step_s = tick_s / params.plant.substeps_per_tick as f64;
        // Independent streams, so adding noise to one never changes the others.
        let mut cut_rng = Pcg64::new(seed as u128, 0xc07);
        let workpiece = match &cutting {
            CuttingConfig::Eq618 { .. } => None,
            // Where the workpiece truly is: drawn from a stream of its own, so that a drawn
            // displacement changes no other draw.
            CuttingConfig::Material(m) => {
                Some(Workpiece::new(&m.true_world(&mut Pcg64::new(seed as u128, 0x2e915)), cut_rng.random::<f64>() * core::f64::consts::TAU)?)
            }
        };
        Ok(SimRig {
            plant,
            hand: Hand::new(hand),
            cutting,
            workpiece,
            hand_rng: Pcg64::new(seed as u128, 0xa11d),
            cut_rng,
            noise_rng: Pcg64::new(seed as u128, 0x9015e),
            step_s,
            steps_done: 0,
            outputs: RigOutputs::SAFE,
            hand_force: Vector3::zeros(),
            cut_force: Vector3::zeros(),
            tally: CuttingTally::default(),
            params,
        })
    }

    /// The simulated hand (the milling hand's progress along its path, for tests).
    pub fn hand(&self) -> &Hand {
        &self.hand
    }

    /// The material model's workpiece (None for eq. 6.18): the grid as cut so far.
    pub fn workpiece(&self) -> Option<&Workpiece> {
        self.workpiece.as_ref()
    }

    /// The workpiece, to take the grid's changed blocks.
    pub fn workpiece_mut(&mut self) -> Option<&mut Workpiece> {
        self.workpiece.as_mut()
    }

    /// What the cutting model does now.
    pub fn cut_truth(&self) -> CutTruth {
        let v = self.plant.jacobian(&self.plant.q) * self.plant.dq;
        let (removal_rate_m3_per_s, removed_m3, in_contact) = match &self.workpiece {
            Some(w) => (w.removal_rate(&v), w.removed_total_m3(), w.contact().is_some()),
            None => (0.0, 0.0, false),
        };
        CutTruth { force_n: self.cut_force.into(), removal_rate_m3_per_s, removed_m3, in_contact }
    }

    pub fn params(&self) -> &RigParams {
        &self.params
    }

    pub fn time_s(&self) -> f64 {
        self.steps_done as f64 * self.step_s
    }

    pub fn truth(&self) -> RigTruth {
        let cut = self.cut_truth();
        RigTruth {
            time_s: self.time_s(),
            q: self.plant.q.into(),
            dq: self.plant.dq.into(),
            x_m: self.plant.forward(&self.plant.q).into(),
            hand_force_n: self.hand_force.into(),
            cutting_force_n: cut.force_n,
            removal_rate_m3_per_s: cut.removal_rate_m3_per_s,
            removed_m3: cut.removed_m3,
        }
    }

    /// Integrates the plant up to `time_s` under the outputs last written. The workpiece
    /// removes material and reads the material in front of the cutter at each tick's first
    /// plant step (every `substeps_per_tick` steps, so at Ts2 however the calls fall).
    fn advance_to(&mut self, time_s: f64) {
        let target = (time_s / self.step_s).round().max(0.0) as u64;
        let limit = self.steps_done + (MAX_CATCH_UP_S / self.step_s) as u64;
        let target = target.min(limit);
        let io = &self.params.io;
        let effort = Vector3::from_fn(|j, _| io.effort_of_code(j, self.outputs.dac_codes[j]));
        // Amplifiers are disabled while the brake is on.
        let effort = if self.outputs.brake_on { Vector3::zeros() } else { effort };
        let substeps = self.params.plant.substeps_per_tick as u64;
        while self.steps_done < target {
            let t = self.time_s();
            let x = self.plant.forward(&self.plant.q);
            let v = self.plant.jacobian(&self.plant.q) * self.plant.dq;
            self.hand_force = self.hand.force(t, &x, &v, &mut self.hand_rng);
            // `cutting`: the running cutter meets material (the stopped one's contact is not cutting).
            let (load, cutting) = match (&self.cutting, &mut self.workpiece) {
                (_, Some(w)) => {
                    if self.steps_done.is_multiple_of(substeps) {
                        w.tick(&x, &v, self.outputs.cutter_on);
                    }
                    (w.load(t), self.outputs.cutter_on && !w.facets().is_empty())
                }
                (CuttingConfig::Eq618 { b_n_s_per_m }, None) if self.outputs.cutter_on && *b_n_s_per_m > 0.0 => {
                    (Load::viscous(b_n_s_per_m * self.cut_rng.random::<f64>()), false)
                }
                _ => (Load::NONE, false),
            };
            self.cut_force = load.force(&x, &v);
            if cutting {
                self.tally.add(self.cut_force.norm(), self.step_s);
            }
            self.plant.step(self.step_s, &effort, &self.hand_force, &load, self.outputs.brake_on);
            self.steps_done += 1;
        }
    }
}

/// The simulated arm has no faults of its own (the fault-injection rig adds them) and nothing
/// to configure: its lifecycle is the brakes.
impl Rig for SimRig {
    fn io(&self) -> &IoConfig {
        &self.params.io
    }

    fn deactivate(&mut self) -> Result<(), RigFault> {
        self.outputs = RigOutputs::SAFE;
        Ok(())
    }

    fn read(&mut self, time_s: f64) -> Result<RigInputs, RigFault> {
        self.advance_to(time_s);
        let io = &self.params.io;
        let sigma = self.params.sensor.force_noise_gw;
        let mut noise = Vector3::zeros();
        if sigma > 0.0 {
            for v in noise.iter_mut() {
                let n: f64 = self.noise_rng.sample(StandardNormal);
                *v = n * sigma;
            }
        }
        let q = self.plant.q;
        Ok(RigInputs { encoder_counts: sensors::encoder_counts(io, &q), adc_codes: sensors::force_adc_codes(io, q[0] + q[1], &self.hand_force, &noise) })
    }

    /// The outputs take effect at `time_s`: the plant runs on the previous ones until then
    /// (the target's computation delay), rounded to the plant's sub-step.
    fn write(&mut self, time_s: f64, outputs: &RigOutputs) -> Result<(), RigFault> {
        self.advance_to(time_s);
        self.outputs = *outputs;
        Ok(())
    }

    /// The spring hand's anchor (eq. 5.49), validated by the target before it gets here.
    fn set_operator_hand(&mut self, hand: &HandAnchor) {
        self.hand.set_anchor(hand);
    }

    /// The probing hand's next touch, checked here (its errors name the field).
    fn set_probe(&mut self, touch_json: &str) -> Result<(), String> {
        let touch: crate::probe::ProbeConfig = serde_json::from_str(touch_json).map_err(|e| format!("probe: {e}"))?;
        touch.validate()?;
        self.hand.set_probe(touch);
        Ok(())
    }

    /// The milling hand's path moved by a registration's placement (JSON), checked here.
    fn place_hand(&mut self, placement_json: &str) -> Result<(), String> {
        let p: crate::mill::Placement = serde_json::from_str(placement_json).map_err(|e| format!("placement: {e}"))?;
        self.hand.place_mill(&p)
    }

    fn probe_state(&self) -> Option<(bool, bool)> {
        self.hand.probe().map(|p| (p.done(), p.met()))
    }

    fn ground_truth(&self) -> Option<GroundTruth> {
        Some(self.truth())
    }

    /// The material model's grid as cut so far, and the cutting force's figures.
    fn workpiece_view(&self) -> Option<WorkpieceView<'_>> {
        let w = self.workpiece.as_ref()?;
        let spec = w.grid().spec();
        Some(WorkpieceView {
            origin_m: spec.origin_m,
            voxel_m: spec.voxel_m,
            dims: spec.dims,
            materials: w.grid().bytes(),
            removed_m3: w.removed_total_m3(),
            cutting: self.tally.stats(),
            pose: w.pose().map(|p| WorkpiecePose { position_m: p.position_m, rotation_rad: p.rotation_rad }),
        })
    }

    /// The grid's changed 8³ blocks, a few at a time (the rest stay marked for the next call).
    fn take_workpiece_blocks(&mut self, blocks: &mut [[u32; 3]], voxels: &mut [[u8; knee_hal::WORKPIECE_BLOCK_VOXELS]]) -> Option<usize> {
        let grid = self.workpiece.as_mut()?.grid_mut();
        let n = blocks.len().min(voxels.len());
        let n = grid.take_changed_blocks_upto(&mut blocks[..n]);
        for (b, v) in blocks[..n].iter().zip(voxels.iter_mut()) {
            grid.copy_block(*b, v);
        }
        Some(n)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_world() {
        let hand = HandConfig::Eq617 {
            force_n: 10.0,
            noise_n: 10.0,
            centre_m: [0.13, 0.157],
            boundary_radius_m: 0.02,
            start_s: 0.0,
            resample_s: 0.001,
            along_within_m: 0.0,
        };
        let run = |seed| {
            let mut rig = SimRig::new(RigParams::default(), hand.clone(), CuttingConfig::default(), seed, 625e-6);
            rig.write(0.0, &RigOutputs { dac_codes: [0; 3], brake_on: false, cutter_on: false }).unwrap();
            let mut last = RigInputs::default();
            for k in 1..2000 {
                last = rig.read(k as f64 * 625e-6).unwrap();
            }
            (last, rig.truth())
        };
        assert_eq!(run(7), run(7));
        assert_ne!(run(7).1, run(8).1);
    }

    #[test]
    fn hand_force_reaches_the_adc_through_the_calibration() {
        // A 10 N push along +x at θ1 + θ2 = 90°: the sensor sees it along its −y axis.
        let io = RigParams::default().io;
        let codes = sensors::force_adc_codes(&io, core::f64::consts::FRAC_PI_2, &Vector3::new(10.0, 0.0, 0.0), &Vector3::zeros());
        let f_gw = 10.0 / knee_hal::GRAM_WEIGHT_N;
        // V = K⁻¹(F¹ − v) with F¹ = (0, −f): V_y ≈ −f/1.75.
        assert!((codes[1] as f64 + f_gw / 1.750).abs() < 3.0, "{codes:?}");
        assert!(codes[0].abs() < 30, "{codes:?}");
    }
}
