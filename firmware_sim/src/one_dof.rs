//! The one-link manipulator of chapter 4 (Fig. 4.6, eq. 4.80) behind the [`knee_hal::Rig`] trait.
//!
//! One revolute joint carries a link of length L; the identified model (4.80) is
//!
//!   T = J θ̈ + B θ̇ + τ_f sgn θ̇,   J = 0.023 kg·m², B = 1.86 N·m·s/rad, τ_f = 0.32 N·m,
//!
//! with T the motor's torque at the joint in N·m (see `rigs/thesis_1dof.toml` for why it is N·m
//! and not DAC units) and a static friction τ_s = 0.41 N·m (Fig. 4.9) while the joint is still.
//! The "constant guiding force" of 4.2.2 is a mass m at the tip: it pushes the link toward
//! +θ with m g L cos θ (`model = "gravity"`: the link swings in a vertical plane, θ = 0
//! horizontal, θ > 0 downward, the link's own weight balanced as 4.80 has no gravity term) or
//! with m g L at every angle (`model = "constant"`: the analysis's idealisation), and, with
//! `adds_inertia`, its m L² adds to J while it is attached. It can be attached at `on_s`,
//! detached at `off_s`, or detached when |θ̇| first reaches `release_speed_rad_s` (the V₀ of
//! eqs. 4.18–4.26); switching times and the release speed are met exactly (the RK4 step is
//! split there). The equation of motion, with the motor torque T = K·V from the DAC code:
//!
//!   (J + m L² [attached, adds_inertia]) θ̈ = T + τ_load(θ) − B θ̇ + f,
//!
//! f being Coulomb friction while sliding and whatever holds the joint still (up to τ_s)
//! while stuck, as in `plant.rs`; `friction = false` removes both (B stays).
//!
//! Raw I/O is that of the 3-DOF rig: joint 0 is the link (encoder counts at the `[io]` scale,
//! 200,000 counts/rev in the thesis file; DAC code → volts → N·m through `effort_per_volt[0]`);
//! joints 1 and 2 read 0 counts and their DAC codes are ignored. The link carries the force
//! sensor of 4.2.3: the bridges see the load's force at the tip through the calibration of
//! `sensors.rs`, in a sensor frame turned by θ (the target's θ1 + θ2 with θ2 = 0). The base
//! frame is x along the link at θ = 0, y the way the tip moves for increasing θ at θ = 0 (so
//! gravity is +y); the tip is at L (cos θ, sin θ). The sensor reads the load's applied force
//! (its weight), not its inertial reaction: the analysis's F_s with M = J + m L².

use crate::params::{finite, non_negative, positive};
use crate::params::{PlantParams, SensorParams};
use crate::rig::RigTruth;
use crate::sensors;
use knee_hal::{GroundTruth, IoConfig, Rig, RigFault, RigInputs, RigOutputs};
use nalgebra::Vector3;
use rand::Rng;
use rand_distr::StandardNormal;
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};

/// The thesis's one-link rig, as shipped in `firmware_sim/rigs/thesis_1dof.toml`.
pub const THESIS_1DOF_TOML: &str = include_str!("../rigs/thesis_1dof.toml");

/// Joint 0's encoder scale with `ideal_io = true`, counts/rad (1e-12 rad per count).
pub const IDEAL_COUNTS_PER_RAD: f64 = 1e12;
/// DAC width with `ideal_io = true` (the largest `IoConfig` accepts): 1.6e-6 N·m per code
/// on the thesis's ±13.5 N·m chain.
pub const IDEAL_DAC_BITS: u32 = 24;

/// Below this speed the joint may stick, rad/s.
const STICK_SPEED: f64 = 1e-5;
/// The longest stretch one `read` integrates (as `SimRig`).
const MAX_CATCH_UP_S: f64 = 1.0;

/// The rig file of the one-link manipulator. Errors name the field.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OneDofParams {
    pub name: String,
    /// true: joint 0's encoder at [`IDEAL_COUNTS_PER_RAD`] and a [`IDEAL_DAC_BITS`]-bit DAC
    /// (same full scale and chain gain), through [`OneDofParams::io`].
    #[serde(default)]
    pub ideal_io: bool,
    pub link: LinkParams,
    pub load: LoadParams,
    /// The raw I/O scales as written; the rig and the target use [`OneDofParams::io`].
    pub io: IoConfig,
    pub sensor: SensorParams,
    pub plant: PlantParams,
}

/// The link and its motor: eq. 4.80 and Fig. 4.9.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinkParams {
    /// L, m (120 mm).
    pub length_m: f64,
    /// J of eq. 4.80, kg·m², at the joint.
    pub inertia_kg_m2: f64,
    /// B of eq. 4.80, N·m·s/rad.
    pub viscous_nm_s_per_rad: f64,
    /// τ_f of eq. 4.80, N·m.
    pub coulomb_nm: f64,
    /// τ_s, the break-away torque (Fig. 4.9), N·m; at least `coulomb_nm`.
    pub stiction_nm: f64,
    /// false: no Coulomb friction and no stiction (B stays), as the analysis of 4.1 assumes.
    pub friction: bool,
    /// Holding torque of the brake, N·m (added to both friction levels; the amplifier is off).
    pub brake_nm: f64,
    pub q0_rad: f64,
    pub dq0_rad_s: f64,
}

/// How the hanging mass pushes the link.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LoadModel {
    /// m g L cos θ: the weight of a point mass at the tip, θ = 0 horizontal, θ > 0 downward.
    Gravity,
    /// m g L at every angle: a constant tangential force m g at the tip.
    Constant,
}

/// The mass of Fig. 4.6 at the link's tip.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LoadParams {
    /// m, kg (0: no load).
    pub mass_kg: f64,
    pub g_m_s2: f64,
    pub model: LoadModel,
    /// The point mass's m L² adds to J while it is attached (angular momentum is conserved
    /// when it attaches; the link keeps its speed when it leaves).
    pub adds_inertia: bool,
    /// Attached from this time, s.
    pub on_s: f64,
    /// Detached from this time, s (none: never).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub off_s: Option<f64>,
    /// Detached when |θ̇| first reaches this, rad/s (none: never).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub release_speed_rad_s: Option<f64>,
}

impl Default for OneDofParams {
    fn default() -> Self {
        OneDofParams::from_toml(THESIS_1DOF_TOML).expect("the shipped one-link rig file is valid")
    }
}

impl OneDofParams {
    /// Parses and validates a one-link rig file. Errors name the field.
    pub fn from_toml(text: &str) -> Result<OneDofParams, String> {
        // `driver` chose this parser (knee_hal::registry); the rest is the link's.
        let table = knee_hal::registry::without_driver(text)?;
        let params: OneDofParams = table.try_into().map_err(|e| format!("rig file: {e}"))?;
        params.validate()?;
        Ok(params)
    }

    /// The raw I/O scales the rig produces and the target must convert with: `[io]`, with
    /// joint 0's encoder and the DAC made fine when `ideal_io` is set.
    pub fn io(&self) -> IoConfig {
        let mut io = self.io.clone();
        if self.ideal_io {
            io.encoder_counts_per_unit[0] = IDEAL_COUNTS_PER_RAD;
            io.dac_bits = IDEAL_DAC_BITS;
        }
        io
    }

    /// The load's torque on the joint while attached, N·m (m g L cos θ or m g L).
    pub fn load_torque_nm(&self, theta_rad: f64) -> f64 {
        let l = &self.load;
        let mgl = l.mass_kg * l.g_m_s2 * self.link.length_m;
        match l.model {
            LoadModel::Gravity => mgl * theta_rad.cos(),
            LoadModel::Constant => mgl,
        }
    }

    /// The load's force at the tip while attached, N, in the rig's base frame.
    pub fn load_force_n(&self, theta_rad: f64) -> Vector3<f64> {
        let l = &self.load;
        let mg = l.mass_kg * l.g_m_s2;
        match l.model {
            LoadModel::Gravity => Vector3::new(0.0, mg, 0.0),
            LoadModel::Constant => {
                let (s, c) = theta_rad.sin_cos();
                Vector3::new(-mg * s, mg * c, 0.0)
            }
        }
    }

    /// The joint's inertia, kg·m², with the load attached or not.
    pub fn inertia_kg_m2(&self, load_attached: bool) -> f64 {
        let extra = if load_attached && self.load.adds_inertia {
            self.load.mass_kg * self.link.length_m * self.link.length_m
        } else {
            0.0
        };
        self.link.inertia_kg_m2 + extra
    }

    pub fn validate(&self) -> Result<(), String> {
        let k = &self.link;
        positive("link.length_m", k.length_m)?;
        positive("link.inertia_kg_m2", k.inertia_kg_m2)?;
        non_negative("link.viscous_nm_s_per_rad", k.viscous_nm_s_per_rad)?;
        non_negative("link.coulomb_nm", k.coulomb_nm)?;
        non_negative("link.brake_nm", k.brake_nm)?;
        finite("link.q0_rad", k.q0_rad)?;
        finite("link.dq0_rad_s", k.dq0_rad_s)?;
        if !(k.stiction_nm.is_finite() && k.stiction_nm >= k.coulomb_nm) {
            return Err(format!(
                "link.stiction_nm = {}: must be at least link.coulomb_nm = {} (break-away exceeds sliding friction)",
                k.stiction_nm, k.coulomb_nm
            ));
        }
        let l = &self.load;
        non_negative("load.mass_kg", l.mass_kg)?;
        non_negative("load.g_m_s2", l.g_m_s2)?;
        non_negative("load.on_s", l.on_s)?;
        if let Some(off) = l.off_s {
            if !(off.is_finite() && off >= l.on_s) {
                return Err(format!("load.off_s = {off}: must be a finite time at or after load.on_s = {}", l.on_s));
            }
        }
        if let Some(v) = l.release_speed_rad_s {
            positive("load.release_speed_rad_s", v)?;
        }
        non_negative("sensor.force_noise_gw", self.sensor.force_noise_gw)?;
        if self.plant.substeps_per_tick == 0 || self.plant.substeps_per_tick > 1000 {
            return Err("plant.substeps_per_tick: must be between 1 and 1000 (10 or more recommended)".into());
        }
        self.io.validate()?;
        self.io().validate()
    }
}

/// When and how the load left the link by `release_speed_rad_s` or `off_s`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LoadRelease {
    pub time_s: f64,
    pub theta_rad: f64,
    pub dtheta_rad_s: f64,
}

/// Everything the one-link simulation knows, for tests, drivers and plots.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OneDofDetail {
    pub time_s: f64,
    pub theta_rad: f64,
    pub dtheta_rad_s: f64,
    /// The motor's torque in force (DAC code through the chain; 0 with the brake on), N·m.
    pub motor_torque_nm: f64,
    pub load_attached: bool,
    /// The load's torque now (0 when detached), N·m.
    pub load_torque_nm: f64,
    /// J plus the load's m L² while attached, kg·m².
    pub inertia_kg_m2: f64,
    /// The joint is held by static friction (or the brake).
    pub stuck: bool,
    /// ½ J θ̇² plus the attached load's potential energy (−m g L sin θ or −m g L θ), J.
    pub energy_j: f64,
    /// The first detachment, if any.
    pub release: Option<LoadRelease>,
}

/// The simulated one-link manipulator.
pub struct OneDofRig {
    params: OneDofParams,
    io: IoConfig,
    noise_rng: Pcg64,
    step_s: f64,
    steps_done: u64,
    theta: f64,
    dtheta: f64,
    /// Latched by `release_speed_rad_s`.
    released_by_speed: bool,
    /// Attachment in the last segment integrated (for the momentum of an attachment).
    attached_last: bool,
    stuck: bool,
    release: Option<LoadRelease>,
    outputs: RigOutputs,
}

impl OneDofRig {
    /// A rig whose physics integrates in RK4 steps of `tick_s / substeps_per_tick`.
    pub fn new(params: OneDofParams, seed: u64, tick_s: f64) -> OneDofRig {
        let step_s = tick_s / params.plant.substeps_per_tick as f64;
        let mut rig = OneDofRig {
            io: params.io(),
            // The same stream as SimRig's bridge noise.
            noise_rng: Pcg64::new(seed as u128, 0x9015e),
            step_s,
            steps_done: 0,
            theta: params.link.q0_rad,
            dtheta: params.link.dq0_rad_s,
            released_by_speed: false,
            attached_last: false,
            stuck: false,
            release: None,
            outputs: RigOutputs::SAFE,
            params,
        };
        rig.attached_last = rig.attached_at(0.0);
        rig
    }

    /// The I/O scales in effect ([`OneDofParams::io`]): give these to the target.
    pub fn time_s(&self) -> f64 {
        self.steps_done as f64 * self.step_s
    }

    /// The ground truth in the 3-DOF rig's shape: q = [θ, 0, 0], the tip position and the
    /// load's force at the tip (base frame).
    pub fn truth(&self) -> RigTruth {
        let t = self.time_s();
        let l = self.params.link.length_m;
        let (s, c) = self.theta.sin_cos();
        RigTruth {
            time_s: t,
            q: [self.theta, 0.0, 0.0],
            dq: [self.dtheta, 0.0, 0.0],
            x_m: [l * c, l * s, 0.0],
            hand_force_n: self.load_force(t).into(),
            ..RigTruth::default()
        }
    }

    /// The one-link state in full.
    pub fn detail(&self) -> OneDofDetail {
        let t = self.time_s();
        let attached = self.attached_at(t);
        let j = self.params.inertia_kg_m2(attached);
        let l = &self.params.load;
        let mgl = l.mass_kg * l.g_m_s2 * self.params.link.length_m;
        let potential = if !attached {
            0.0
        } else {
            match l.model {
                LoadModel::Gravity => -mgl * self.theta.sin(),
                LoadModel::Constant => -mgl * self.theta,
            }
        };
        OneDofDetail {
            time_s: t,
            theta_rad: self.theta,
            dtheta_rad_s: self.dtheta,
            motor_torque_nm: self.motor_torque(),
            load_attached: attached,
            load_torque_nm: if attached { self.params.load_torque_nm(self.theta) } else { 0.0 },
            inertia_kg_m2: j,
            stuck: self.stuck,
            energy_j: 0.5 * j * self.dtheta * self.dtheta + potential,
            release: self.release,
        }
    }

    /// Whether the load is on the link at `t` (by the schedule and the speed latch).
    fn attached_at(&self, t: f64) -> bool {
        let l = &self.params.load;
        l.mass_kg > 0.0 && !self.released_by_speed && t >= l.on_s && l.off_s.is_none_or(|off| t < off)
    }

    fn load_force(&self, t: f64) -> Vector3<f64> {
        if self.attached_at(t) {
            self.params.load_force_n(self.theta)
        } else {
            Vector3::zeros()
        }
    }

    /// The motor's torque from the DAC code in force; the amplifier is off with the brake on.
    fn motor_torque(&self) -> f64 {
        if self.outputs.brake_on {
            0.0
        } else {
            let code = self.outputs.dac_codes[0].clamp(self.io.dac_min_code(), self.io.dac_max_code());
            self.io.effort_of_code(0, code)
        }
    }

    /// Integrates up to `time_s` under the outputs last written.
    fn advance_to(&mut self, time_s: f64) {
        let target = (time_s / self.step_s).round().max(0.0) as u64;
        let target = target.min(self.steps_done + (MAX_CATCH_UP_S / self.step_s) as u64);
        let tau = self.motor_torque();
        let brake = self.outputs.brake_on;
        while self.steps_done < target {
            let t0 = self.time_s();
            let t1 = (self.steps_done + 1) as f64 * self.step_s;
            // Split the step at the load's switching times inside it (off_s ≥ on_s).
            let cuts = [Some(self.params.load.on_s), self.params.load.off_s];
            let mut t = t0;
            for c in cuts.into_iter().flatten() {
                if c > t && c < t1 {
                    self.segment(t, c - t, tau, brake);
                    t = c;
                }
            }
            self.segment(t, t1 - t, tau, brake);
            self.steps_done += 1;
        }
    }

    /// One stretch `[t, t + h]` with the load's attachment constant, except for a release
    /// by speed inside it, where the stretch is split.
    fn segment(&mut self, t: f64, h: f64, tau: f64, brake: bool) {
        if h <= 0.0 {
            return;
        }
        let attached = self.attached_at(t + 0.5 * h);
        if attached != self.attached_last {
            if attached {
                // A mass caught by a moving link: angular momentum is conserved.
                self.dtheta *= self.params.inertia_kg_m2(false) / self.params.inertia_kg_m2(true);
            } else if self.release.is_none() {
                self.release = Some(LoadRelease { time_s: t, theta_rad: self.theta, dtheta_rad_s: self.dtheta });
            }
            self.attached_last = attached;
        }
        let v_release = if attached { self.params.load.release_speed_rad_s } else { None };
        if let Some(v) = v_release {
            if self.dtheta.abs() >= v {
                self.detach_by_speed(t);
                return self.segment(t, h, tau, brake);
            }
        }
        let mode = self.mode(attached, tau, brake);
        let Some(friction) = mode else {
            self.stuck = true;
            return;
        };
        self.stuck = false;
        let (q0, dq0) = (self.theta, self.dtheta);
        let (q1, dq1) = self.rk4(q0, dq0, h, attached, tau, friction);
        if let Some(v) = v_release.filter(|&v| dq1.abs() >= v) {
            // Find where in the step |θ̇| reaches v (bisection on the RK4 map's step), go there,
            // detach, and integrate the rest of the step without the load.
            let (mut lo, mut hi) = (0.0, h);
            for _ in 0..60 {
                let mid = 0.5 * (lo + hi);
                if self.rk4(q0, dq0, mid, attached, tau, friction).1.abs() >= v {
                    hi = mid
                } else {
                    lo = mid
                }
            }
            let (q, dq) = self.rk4(q0, dq0, hi, attached, tau, friction);
            self.theta = q;
            self.dtheta = dq;
            self.detach_by_speed(t + hi);
            return self.segment(t + hi, h - hi, tau, brake);
        }
        self.theta = q1;
        self.dtheta = dq1;
        // With friction, a velocity that passed through zero stops there; the next step
        // decides whether the joint sticks or breaks away the other way.
        if friction != 0.0 && dq0 != 0.0 && dq0 * dq1 <= 0.0 {
            self.dtheta = 0.0;
        }
    }

    fn detach_by_speed(&mut self, t: f64) {
        self.released_by_speed = true;
        self.attached_last = false;
        if self.release.is_none() {
            self.release = Some(LoadRelease { time_s: t, theta_rad: self.theta, dtheta_rad_s: self.dtheta });
        }
    }

    /// The friction torque to hold through the step, or None if the joint sticks.
    fn mode(&mut self, attached: bool, tau: f64, brake: bool) -> Option<f64> {
        let k = &self.params.link;
        let (mut coulomb, mut stiction) = if k.friction { (k.coulomb_nm, k.stiction_nm) } else { (0.0, 0.0) };
        if brake {
            coulomb += k.brake_nm;
            stiction += k.brake_nm;
        }
        if coulomb == 0.0 && stiction == 0.0 {
            return Some(0.0); // frictionless: the plain ODE, no sticking
        }
        if self.dtheta.abs() > STICK_SPEED {
            return Some(-coulomb * self.dtheta.signum());
        }
        self.dtheta = 0.0;
        let drive = tau + if attached { self.params.load_torque_nm(self.theta) } else { 0.0 };
        if drive.abs() <= stiction {
            None
        } else {
            Some(-coulomb * drive.signum())
        }
    }

    /// θ̈ under motor torque `tau`, the load if attached, B and a held friction torque.
    #[inline]
    fn accel(&self, q: f64, dq: f64, attached: bool, tau: f64, friction: f64) -> f64 {
        let p = &self.params;
        let load = if attached { p.load_torque_nm(q) } else { 0.0 };
        (tau + load - p.link.viscous_nm_s_per_rad * dq + friction) / p.inertia_kg_m2(attached)
    }

    fn rk4(&self, q: f64, dq: f64, h: f64, attached: bool, tau: f64, friction: f64) -> (f64, f64) {
        let f = |q: f64, dq: f64| self.accel(q, dq, attached, tau, friction);
        let (k1v, k1a) = (dq, f(q, dq));
        let (k2v, k2a) = (dq + 0.5 * h * k1a, f(q + 0.5 * h * k1v, dq + 0.5 * h * k1a));
        let (k3v, k3a) = (dq + 0.5 * h * k2a, f(q + 0.5 * h * k2v, dq + 0.5 * h * k2a));
        let (k4v, k4a) = (dq + h * k3a, f(q + h * k3v, dq + h * k3a));
        (q + h / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v), dq + h / 6.0 * (k1a + 2.0 * k2a + 2.0 * k3a + k4a))
    }
}

/// Chapter 4's rig has no operator: its load is the rig file's (the default hook ignores the hand).
impl Rig for OneDofRig {
    fn io(&self) -> &IoConfig {
        &self.io
    }

    fn deactivate(&mut self) -> Result<(), RigFault> {
        self.outputs = RigOutputs::SAFE;
        Ok(())
    }

    fn ground_truth(&self) -> Option<GroundTruth> {
        Some(self.truth())
    }

    fn read(&mut self, time_s: f64) -> Result<RigInputs, RigFault> {
        self.advance_to(time_s);
        let sigma = self.params.sensor.force_noise_gw;
        let mut noise = Vector3::zeros();
        if sigma > 0.0 {
            for v in noise.iter_mut() {
                let n: f64 = self.noise_rng.sample(StandardNormal);
                *v = n * sigma;
            }
        }
        let force = self.load_force(self.time_s());
        Ok(RigInputs {
            encoder_counts: sensors::encoder_counts(&self.io, &Vector3::new(self.theta, 0.0, 0.0)),
            adc_codes: sensors::force_adc_codes(&self.io, self.theta, &force, &noise),
        })
    }

    /// The outputs take effect at `time_s`: the plant runs on the previous ones until then
    /// (the target's computation delay), rounded to the plant's sub-step.
    fn write(&mut self, time_s: f64, outputs: &RigOutputs) -> Result<(), RigFault> {
        self.advance_to(time_s);
        self.outputs = *outputs;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use knee_hal::GRAM_WEIGHT_N;

    const TICK: f64 = 200e-6;

    fn servo(code: i32) -> RigOutputs {
        RigOutputs { dac_codes: [code, 0, 0], brake_on: false, cutter_on: false }
    }

    /// The thesis rig with friction, B and the load taken away, and no bridge noise.
    fn bare() -> OneDofParams {
        let mut p = OneDofParams::default();
        p.link.friction = false;
        p.link.viscous_nm_s_per_rad = 0.0;
        p.load.mass_kg = 0.0;
        p.sensor.force_noise_gw = 0.0;
        p
    }

    fn run(rig: &mut OneDofRig, until_s: f64) -> RigInputs {
        let n = (until_s / TICK).round() as u64;
        let k0 = (rig.time_s() / TICK).round() as u64;
        let mut last = RigInputs::default();
        for k in k0 + 1..=n {
            last = rig.read(k as f64 * TICK).unwrap();
        }
        last
    }

    #[test]
    fn shipped_rig_file_parses_with_the_thesis_values() {
        let p = OneDofParams::default();
        assert_eq!(p.link.length_m, 0.12);
        assert_eq!((p.link.inertia_kg_m2, p.link.viscous_nm_s_per_rad, p.link.coulomb_nm), (0.023, 1.86, 0.32));
        assert_eq!(p.io.encoder_counts_per_unit[0], 200_000.0 / core::f64::consts::TAU);
        assert_eq!(p.io(), p.io, "ideal_io is off in the thesis file");
        // 10 DAC codes' worth of volts per controller unit: 0.135 N·m per unit (4.71).
        let unit = p.io.effort_per_volt[0] * 0.1;
        assert!((unit - 0.135).abs() < 1e-12);
    }

    #[test]
    fn unknown_and_bad_fields_are_named() {
        let bad = THESIS_1DOF_TOML.replace("length_m = 0.12", "length_mm = 120");
        let e = OneDofParams::from_toml(&bad).unwrap_err();
        assert!(e.contains("length_mm"), "{e}");
        let bad = THESIS_1DOF_TOML.replace("stiction_nm = 0.41", "stiction_nm = 0.2");
        assert!(OneDofParams::from_toml(&bad).unwrap_err().contains("link.stiction_nm"));
        let bad = THESIS_1DOF_TOML.replace("mass_kg = 1.0", "mass_kg = -1.0");
        assert!(OneDofParams::from_toml(&bad).unwrap_err().contains("load.mass_kg"));
        let bad = THESIS_1DOF_TOML.replace("# off_s = 1.0", "off_s = -1.0");
        assert!(OneDofParams::from_toml(&bad).unwrap_err().contains("load.off_s"));
        let bad = THESIS_1DOF_TOML.replace("# release_speed_rad_s = 0.5", "release_speed_rad_s = 0.0");
        assert!(OneDofParams::from_toml(&bad).unwrap_err().contains("load.release_speed_rad_s"));
        let bad = THESIS_1DOF_TOML.replace("model = \"gravity\"", "model = \"spring\"");
        assert!(OneDofParams::from_toml(&bad).unwrap_err().contains("spring"));
        let bad = THESIS_1DOF_TOML.replace("dac_bits = 12", "dac_bits = 30");
        assert!(OneDofParams::from_toml(&bad).unwrap_err().contains("io.dac_bits"));
    }

    #[test]
    fn ideal_io_makes_quantisation_negligible() {
        let text = THESIS_1DOF_TOML.replace("ideal_io = false", "ideal_io = true");
        let p = OneDofParams::from_toml(&text).unwrap();
        let io = p.io();
        assert_eq!(io.encoder_counts_per_unit[0], IDEAL_COUNTS_PER_RAD);
        assert_eq!(io.dac_bits, IDEAL_DAC_BITS);
        assert!(io.effort_of_code(0, 1) < 2e-6, "{}", io.effort_of_code(0, 1));
        // The full scale is the thesis's ±100 controller units = ±13.5 N·m either way.
        assert!((io.max_effort(0) - 13.5).abs() < 1e-4 && (p.io.max_effort(0) - 13.5).abs() < 1e-2);
        let rig = OneDofRig::new(p, 1, TICK);
        assert_eq!(rig.io(), &io);
    }

    #[test]
    fn energy_is_conserved_without_friction_b_or_torque() {
        let mut p = bare();
        p.link.dq0_rad_s = 3.0;
        let mut rig = OneDofRig::new(p.clone(), 1, TICK);
        rig.write(0.0, &servo(0)).unwrap();
        let e0 = rig.detail().energy_j;
        run(&mut rig, 1.0);
        assert!((rig.detail().dtheta_rad_s - 3.0).abs() < 1e-12);
        assert!((rig.detail().theta_rad - 3.0).abs() < 1e-9, "{}", rig.detail().theta_rad);
        // With the hanging mass swinging (gravity, m L² inertia): ½ J θ̇² − m g L sin θ.
        p.load.mass_kg = 1.0;
        p.link.dq0_rad_s = 0.0;
        let mut rig = OneDofRig::new(p, 1, TICK);
        rig.write(0.0, &servo(0)).unwrap();
        let e0b = rig.detail().energy_j;
        assert_eq!(e0b, 0.0);
        let mut swing = 0.0f64;
        for k in 1..=10_000 {
            rig.read(k as f64 * TICK).unwrap();
            swing = swing.max(rig.detail().theta_rad);
            assert!(rig.detail().energy_j.abs() < 1e-9, "energy drifted to {}", rig.detail().energy_j);
        }
        // A pendulum released horizontal swings through to the other horizontal, θ = π.
        assert!((swing - core::f64::consts::PI).abs() < 1e-3, "{swing}");
        assert!(e0 > 0.0);
    }

    #[test]
    fn viscous_and_coulomb_friction_dissipate_and_stop_the_link() {
        let mut p = OneDofParams::default();
        p.load.mass_kg = 0.0;
        p.link.dq0_rad_s = 5.0;
        let mut rig = OneDofRig::new(p.clone(), 1, TICK);
        rig.write(0.0, &servo(0)).unwrap();
        let mut last = rig.detail().energy_j;
        for k in 1..=5000 {
            rig.read(k as f64 * TICK).unwrap();
            let e = rig.detail().energy_j;
            assert!(e <= last + 1e-15, "energy rose {last} -> {e}");
            last = e;
        }
        let d = rig.detail();
        assert_eq!(d.dtheta_rad_s, 0.0);
        assert!(d.stuck);
        // J θ̈ = −B θ̇ − τ_f: θ_stop = (J/B)(v0 − (τ_f/B) ln(1 + B v0/τ_f)).
        let (j, b, tf, v0): (f64, f64, f64, f64) = (0.023, 1.86, 0.32, 5.0);
        let stop = j / b * (v0 - tf / b * (1.0 + b * v0 / tf).ln());
        assert!((d.theta_rad - stop).abs() < 1e-5, "{} vs {stop}", d.theta_rad);
    }

    #[test]
    fn stiction_holds_below_break_away_and_slips_above() {
        let mut p = OneDofParams::default();
        p.load.mass_kg = 0.0;
        let io = p.io();
        let per_code = io.effort_of_code(0, 1);
        let below = (0.40 / per_code).floor() as i32; // 0.40 N·m < τ_s = 0.41
        let above = (0.42 / per_code).ceil() as i32;
        let mut rig = OneDofRig::new(p, 1, TICK);
        rig.write(0.0, &servo(below)).unwrap();
        run(&mut rig, 0.5);
        assert_eq!(rig.detail().theta_rad, 0.0, "0.40 N·m must not break 0.41 N·m of stiction");
        assert!(rig.detail().stuck);
        rig.write(0.5, &servo(above)).unwrap();
        run(&mut rig, 0.6);
        assert!(rig.detail().theta_rad > 1e-4, "0.42 N·m must break away");
        // Once sliding, the terminal speed is (T − τ_f)/B: Coulomb, not stiction.
        run(&mut rig, 1.5);
        let t = io.effort_of_code(0, above);
        assert!((rig.detail().dtheta_rad_s - (t - 0.32) / 1.86).abs() < 1e-9);
    }

    #[test]
    fn the_hanging_mass_gives_m_g_l() {
        // Held by the brake: the load's torque is m g L cos θ at θ = 0, which 3 N·m holds.
        let p = OneDofParams::default();
        let mut rig = OneDofRig::new(p.clone(), 1, TICK);
        run(&mut rig, 0.1);
        let d = rig.detail();
        let mgl = 1.0 * 9.80665 * 0.12;
        assert!(d.load_attached && d.stuck && d.theta_rad == 0.0);
        assert!((d.load_torque_nm - mgl).abs() < 1e-12);
        assert!((d.inertia_kg_m2 - (0.023 + 0.0144)).abs() < 1e-12);
        // Released (servo on, zero torque, friction): the link runs at (m g L − τ_f)/B
        // under the constant model.
        let mut c = p.clone();
        c.load.model = LoadModel::Constant;
        let mut rig = OneDofRig::new(c, 1, TICK);
        rig.write(0.0, &servo(0)).unwrap();
        run(&mut rig, 1.0);
        let v = rig.detail().dtheta_rad_s;
        assert!((v - (mgl - 0.32) / 1.86).abs() < 1e-9, "{v}");
        // And a motor torque of −m g L holds it still (frictionless; the DAC's residual
        // quantum is below 3.3 mN·m, so the drift over 0.1 s is tiny).
        let mut h = bare();
        h.load.mass_kg = 1.0;
        h.load.model = LoadModel::Constant;
        let code = (-mgl / h.io().effort_of_code(0, 1)).round() as i32;
        let residual = mgl + h.io().effort_of_code(0, code);
        let mut rig = OneDofRig::new(h, 1, TICK);
        rig.write(0.0, &servo(code)).unwrap();
        run(&mut rig, 0.1);
        let expect = 0.5 * residual / (0.023 + 0.0144) * 0.1f64.powi(2);
        assert!((rig.detail().theta_rad - expect).abs() < 1e-12, "{} vs {expect}", rig.detail().theta_rad);
    }

    #[test]
    fn the_load_switches_at_its_times_and_releases_at_its_speed() {
        let mut p = bare();
        p.load.mass_kg = 1.0;
        p.load.model = LoadModel::Constant;
        p.load.on_s = 0.01003; // not on the step grid: the step is split there
        p.load.off_s = Some(0.05);
        let mgl = 9.80665 * 0.12;
        let j = 0.023 + 0.0144;
        let mut rig = OneDofRig::new(p.clone(), 1, TICK);
        rig.write(0.0, &servo(0)).unwrap();
        run(&mut rig, 0.1);
        let d = rig.detail();
        let v = mgl / j * (0.05 - 0.01003);
        assert!((d.dtheta_rad_s - v).abs() < 1e-9, "{} vs {v}", d.dtheta_rad_s);
        let r = d.release.unwrap();
        assert!((r.time_s - 0.05).abs() < 1e-12 && !d.load_attached);
        // Released by speed: exactly at V0, and the link then coasts at V0.
        p.load.on_s = 0.0;
        p.load.off_s = None;
        p.load.release_speed_rad_s = Some(0.7);
        let mut rig = OneDofRig::new(p, 1, TICK);
        rig.write(0.0, &servo(0)).unwrap();
        run(&mut rig, 0.2);
        let d = rig.detail();
        let r = d.release.unwrap();
        assert!((r.dtheta_rad_s - 0.7).abs() < 1e-12, "{r:?}");
        assert!((r.time_s - 0.7 * j / mgl).abs() < 1e-9, "{r:?}");
        assert!((d.dtheta_rad_s - 0.7).abs() < 1e-12 && !d.load_attached);
    }

    #[test]
    fn read_write_round_trip_through_the_raw_io() {
        let p = bare();
        let io = p.io();
        let mut rig = OneDofRig::new(p, 1, TICK);
        // Joints 1 and 2's codes are ignored; joint 0's code is K V in N·m.
        rig.write(0.0, &RigOutputs { dac_codes: [100, 2047, -2048], brake_on: false, cutter_on: true }).unwrap();
        let inputs = run(&mut rig, 0.05);
        let torque = io.effort_of_code(0, 100);
        assert!((torque - 100.0 * 10.0 / 2048.0 * 1.35).abs() < 1e-12);
        let theta = 0.5 * torque / 0.023 * 0.05f64.powi(2);
        assert!((rig.detail().theta_rad - theta).abs() < 1e-12);
        assert_eq!(inputs.encoder_counts, [(theta * io.encoder_counts_per_unit[0]).floor() as i64, 0, 0]);
        assert_eq!(inputs.encoder_counts[0], 1_140);
        // With the brake on the amplifier is off and the brake stops the link.
        rig.write(0.05, &RigOutputs { dac_codes: [100, 0, 0], brake_on: true, cutter_on: false }).unwrap();
        run(&mut rig, 0.2);
        assert_eq!(rig.detail().dtheta_rad_s, 0.0);
        assert_eq!(rig.detail().motor_torque_nm, 0.0);
    }

    #[test]
    fn the_load_reaches_the_adc_through_the_calibration() {
        // Gravity on the link at θ = 0: the sensor's y axis (tangential) sees m g.
        let mut p = OneDofParams::default();
        p.sensor.force_noise_gw = 0.0;
        let mut rig = OneDofRig::new(p.clone(), 1, TICK);
        let codes = run(&mut rig, 0.01).adc_codes;
        let f_gw = 9.80665 / GRAM_WEIGHT_N; // 1000 gw
        let c = &p.io.force;
        // The target's B.4: F¹ = K V + v (sensor frame), then rotated by θ = 0.
        let f1x = c.k_xy_gw_per_code[0][0] * codes[0] as f64 + c.k_xy_gw_per_code[0][1] * codes[1] as f64 + c.offset_xy_gw[0];
        let f1y = c.k_xy_gw_per_code[1][0] * codes[0] as f64 + c.k_xy_gw_per_code[1][1] * codes[1] as f64 + c.offset_xy_gw[1];
        assert!(f1x.abs() < 2.0 && (f1y - f_gw).abs() < 2.0, "{f1x} {f1y}");
        let fz = c.k_z_gw_per_code * codes[2] as f64 + c.offset_z_gw - c.z_coupling * f1x;
        assert!(fz.abs() < 1.0, "{fz}");
        // No load: the bridges read only their offsets (≈ 0 gw after calibration).
        p.load.mass_kg = 0.0;
        let mut rig = OneDofRig::new(p, 1, TICK);
        let codes = run(&mut rig, 0.01).adc_codes;
        assert!(codes[0].abs() <= 1 && codes[1].abs() <= 1, "{codes:?}");
    }

    #[test]
    fn same_seed_same_run() {
        let run_seed = |seed| {
            let mut rig = OneDofRig::new(OneDofParams::default(), seed, TICK);
            let mut inputs = Vec::new();
            for k in 1..=3000u64 {
                if k == 5 {
                    rig.write(k as f64 * TICK, &servo(-20)).unwrap();
                }
                inputs.push(rig.read(k as f64 * TICK).unwrap());
            }
            (inputs, rig.truth(), rig.detail())
        };
        assert_eq!(run_seed(7), run_seed(7));
        assert_ne!(run_seed(7).0, run_seed(8).0, "the bridge noise follows the seed");
        assert_eq!(run_seed(7).1, run_seed(8).1, "the physics does not");
    }

    #[test]
    fn truth_has_the_3dof_shape() {
        let mut rig = OneDofRig::new(OneDofParams::default(), 3, TICK);
        rig.write(0.0, &servo(0)).unwrap();
        run(&mut rig, 0.05);
        let t = rig.truth();
        let d = rig.detail();
        assert_eq!(t.q, [d.theta_rad, 0.0, 0.0]);
        assert!((t.x_m[0] - 0.12 * d.theta_rad.cos()).abs() < 1e-15 && (t.x_m[1] - 0.12 * d.theta_rad.sin()).abs() < 1e-15);
        assert_eq!(t.hand_force_n, [0.0, 9.80665, 0.0]);
        assert!((t.time_s - 0.05).abs() < 1e-12);
    }
}

#[cfg(test)]
mod split_rate_tests {
    //! The chapter-4 loop driven through the raw I/O as the target would (PD every tick on
    //! the encoder's θ and a count-difference θ̇, X_d reset every Δt), against eq. 4.33's
    //! general form (V_f = ψF/(1 − φ)) and eq. 4.46 (F/K_p).
    use super::*;

    /// (ticks of Δt) → (V at the last Δt instant, θ − boundary at the end).
    fn drive(tick_s: f64, ticks_per_dt: u64, kp: f64, kd: f64, zone3: Option<f64>, seconds: f64) -> (f64, f64) {
        let text = THESIS_1DOF_TOML.replace("ideal_io = false", "ideal_io = true");
        let mut p = OneDofParams::from_toml(&text).unwrap();
        p.link.friction = false;
        p.load.model = LoadModel::Constant;
        p.sensor.force_noise_gw = 0.0;
        let io = p.io();
        let mut rig = OneDofRig::new(p, 1, tick_s);
        let cpu = io.encoder_counts_per_unit[0];
        let per_code = io.effort_of_code(0, 1);
        let (mut theta_d, mut last_counts, mut v_at_dt) = (0.0, 0i64, 0.0);
        let n = (seconds / tick_s).round() as u64;
        for k in 0..=n {
            let inputs = rig.read(k as f64 * tick_s).unwrap();
            let counts = inputs.encoder_counts[0];
            let theta = counts as f64 / cpu;
            let dtheta = if k == 0 { 0.0 } else { (counts - last_counts) as f64 / cpu / tick_s };
            last_counts = counts;
            if k % ticks_per_dt == 0 {
                theta_d = zone3.unwrap_or(theta);
                v_at_dt = rig.detail().dtheta_rad_s;
            }
            let tau = kp * (theta_d - theta) - kd * dtheta;
            let code = (tau / per_code).round() as i32;
            rig.write(k as f64 * tick_s, &RigOutputs { dac_codes: [code, 0, 0], brake_on: false, cutter_on: false }).unwrap();
        }
        (v_at_dt, rig.detail().theta_rad - zone3.unwrap_or(0.0))
    }

    fn vf_closed_form(m: f64, kp: f64, c: f64, dt: f64, f: f64) -> f64 {
        let a = c / (2.0 * m);
        let b = (4.0 * m * kp - c * c).sqrt() / (2.0 * m);
        let e = (-a * dt).exp();
        let phi = e * ((b * dt).cos() - a / b * (b * dt).sin());
        let psi = e * (b * dt).sin() / (m * b);
        psi * f / (1.0 - phi)
    }

    #[test]
    fn the_rig_meets_the_closed_forms_through_the_raw_io() {
        let (m, f) = (0.023 + 0.0144, 9.80665 * 0.12);
        let (kp, kd) = (0.135 * 4000.0, 0.135 * 5.0);
        let expect = vf_closed_form(m, kp, 1.86 + kd, 2e-3, f);
        for (tick, per_dt, tol) in [(200e-6, 10, 0.025), (50e-6, 40, 0.006), (10e-6, 200, 0.0015)] {
            let (v, _) = drive(tick, per_dt, kp, kd, None, 0.3);
            let err = (v / expect - 1.0).abs();
            eprintln!("tick {tick:e}: V_f {v:.6} vs {expect:.6} ({:.3} %)", 100.0 * err);
            assert!(err < tol, "tick {tick}: {v} vs {expect}");
        }
        let (kp3, kd3) = (0.135 * 4000.0, 0.135 * 50.0);
        let (_, e) = drive(200e-6, 10, kp3, kd3, Some(0.3), 1.0);
        eprintln!("zone III error {e:.6e} vs {:.6e}", f / kp3);
        assert!((e / (f / kp3) - 1.0).abs() < 1e-4, "{e}");
    }
}
