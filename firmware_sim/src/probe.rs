//! The probing hand: a surgeon touching the bone with the cutter's tip, spindle stopped, one
//! point at a time, before the cut (docs/registration.md). It carries the cutter over the bone
//! at a safe height to a start point `clearance_m` out from its aim, then comes in slowly along
//! the approach direction until the stiff contact of uncut material stops the arm (the hand
//! feels it: its push reaches `push_n`), holds there for `dwell_s`, and draws back to the start
//! point. A touch whose point travels `beyond_m` past its aim without meeting anything gives up.
//! The hand is a spring (eq. 5.49's K_E2, B_E2) to a point that moves along this path, its push
//! limited to `push_n` on the approach and to `carry_force_n` while it carries; its tremor is
//! `noise_n` × a uniform draw in (−1, 1) per axis, redrawn every `resample_s`.

use crate::params::{finite, non_negative, positive};
use nalgebra::Vector3;
use rand::Rng;
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};

/// The approach's working bounds: 1–20 mm/s, and a push of 1–20 N (under the monitor's 25 N).
pub const APPROACH_M_PER_S: (f64, f64) = (1.0e-3, 20.0e-3);
pub const PUSH_N: (f64, f64) = (1.0, 20.0);

/// The cutter is at a point of the path within this of it...
const SETTLED_M: f64 = 0.5e-3;
/// ...or, held short by friction, the hand goes on after this long.
const WAIT_S: f64 = 1.0;

/// One touch (SI, base frame): where the cutter's centre is aimed and the direction it comes in
/// along (into the bone; unit).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProbeConfig {
    /// The cutter's centre where the plan (or the eye) says it meets the bone.
    pub aim_m: [f64; 3],
    /// The approach direction, into the bone.
    pub direction: [f64; 3],
    /// The start point lies this far out from the aim, against the direction.
    pub clearance_m: f64,
    /// The approach gives up this far past the aim.
    pub beyond_m: f64,
    /// Carried between touches at this height or higher, base frame.
    pub safe_z_m: f64,
    pub approach_m_per_s: f64,
    pub carry_m_per_s: f64,
    pub push_n: f64,
    pub carry_force_n: f64,
    pub stiffness_n_per_m: f64,
    pub damping_n_s_per_m: f64,
    /// Waits this long at the start point before coming in (the arm settles).
    pub settle_s: f64,
    /// Holds the touch this long once it feels the bone.
    pub dwell_s: f64,
    pub noise_n: f64,
    pub resample_s: f64,
}

impl ProbeConfig {
    pub fn validate(&self) -> Result<(), String> {
        let mut fields = vec![
            ("probe.clearance_m", self.clearance_m),
            ("probe.beyond_m", self.beyond_m),
            ("probe.safe_z_m", self.safe_z_m),
            ("probe.approach_m_per_s", self.approach_m_per_s),
            ("probe.carry_m_per_s", self.carry_m_per_s),
            ("probe.push_n", self.push_n),
            ("probe.carry_force_n", self.carry_force_n),
            ("probe.stiffness_n_per_m", self.stiffness_n_per_m),
            ("probe.damping_n_s_per_m", self.damping_n_s_per_m),
            ("probe.settle_s", self.settle_s),
            ("probe.dwell_s", self.dwell_s),
            ("probe.noise_n", self.noise_n),
            ("probe.resample_s", self.resample_s),
        ];
        for i in 0..3 {
            fields.push(("probe.aim_m", self.aim_m[i]));
            fields.push(("probe.direction", self.direction[i]));
        }
        for (name, v) in fields {
            finite(name, v)?;
        }
        let n = Vector3::from(self.direction).norm();
        if (n - 1.0).abs() > 1e-6 {
            return Err(format!("probe.direction: must be a unit vector, its length is {n}"));
        }
        let (lo, hi) = APPROACH_M_PER_S;
        if !(lo..=hi).contains(&self.approach_m_per_s) {
            return Err(format!(
                "probe.approach_m_per_s = {}: must be between {lo} and {hi} m/s (slow: the bone, not the hand, stops the arm)",
                self.approach_m_per_s
            ));
        }
        let (lo, hi) = PUSH_N;
        if !(lo..=hi).contains(&self.push_n) {
            return Err(format!("probe.push_n = {}: must be between {lo} and {hi} N", self.push_n));
        }
        for (name, v) in [
            ("probe.clearance_m", self.clearance_m),
            ("probe.beyond_m", self.beyond_m),
            ("probe.carry_m_per_s", self.carry_m_per_s),
            ("probe.carry_force_n", self.carry_force_n),
            ("probe.stiffness_n_per_m", self.stiffness_n_per_m),
            ("probe.resample_s", self.resample_s),
        ] {
            positive(name, v)?;
        }
        for (name, v) in [
            ("probe.damping_n_s_per_m", self.damping_n_s_per_m),
            ("probe.settle_s", self.settle_s),
            ("probe.dwell_s", self.dwell_s),
            ("probe.noise_n", self.noise_n),
        ] {
            non_negative(name, v)?;
        }
        Ok(())
    }

    fn direction(&self) -> Vector3<f64> {
        Vector3::from(self.direction)
    }

    /// Where the approach starts: `clearance_m` out from the aim.
    pub fn start_m(&self) -> Vector3<f64> {
        Vector3::from(self.aim_m) - self.direction() * self.clearance_m
    }
}

/// Where the touch is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Phase {
    /// Carried to the start point through the waypoints (up, over, down).
    Carry,
    Settle,
    Approach,
    /// Pushing against what stopped it.
    Dwell,
    /// Drawn back to the start point.
    Retract,
    Done,
}

/// One touch in progress: the moving point the hand's spring pulls toward.
pub struct ProbeHand {
    config: ProbeConfig,
    phase: Phase,
    /// The spring's point, and the waypoints still ahead of it while carrying.
    point: Vector3<f64>,
    waypoints: Vec<Vector3<f64>>,
    since_s: f64,
    last_t_s: f64,
    started: bool,
    /// The approach met something (it dwelt), or gave up.
    met: bool,
    noise: Vector3<f64>,
    next_draw_s: f64,
}

impl ProbeHand {
    /// A touch, starting from wherever the cutter is when the hand first acts.
    pub fn new(config: ProbeConfig) -> ProbeHand {
        ProbeHand {
            config,
            phase: Phase::Carry,
            point: Vector3::zeros(),
            waypoints: Vec::new(),
            since_s: 0.0,
            last_t_s: 0.0,
            started: false,
            met: false,
            noise: Vector3::zeros(),
            next_draw_s: f64::NEG_INFINITY,
        }
    }

    pub fn phase(&self) -> Phase {
        self.phase
    }

    pub fn done(&self) -> bool {
        self.phase == Phase::Done
    }

    /// The approach was stopped by something before it gave up.
    pub fn met(&self) -> bool {
        self.met
    }

    /// Moves the point toward `to` by at most `step`; returns what is left of the step.
    fn toward(&mut self, to: &Vector3<f64>, step: f64) -> f64 {
        let d = to - self.point;
        let len = d.norm();
        if len <= step {
            self.point = *to;
            step - len
        } else {
            self.point += d * (step / len);
            0.0
        }
    }

    /// The hand's force (N, base frame) on the cutter at `x` (m) moving at `v` (m/s) at `t_s`.
    pub fn force(&mut self, t_s: f64, x: &Vector3<f64>, v: &Vector3<f64>, rng: &mut Pcg64) -> Vector3<f64> {
        let c = self.config.clone();
        if self.phase == Phase::Done {
            return Vector3::zeros();
        }
        if !self.started {
            // Up from where the cutter is, over to above the start point, down to it.
            self.started = true;
            self.point = *x;
            self.last_t_s = t_s;
            let start = c.start_m();
            let z = c.safe_z_m.max(x[2]).max(start[2]);
            self.waypoints = vec![Vector3::new(x[0], x[1], z), Vector3::new(start[0], start[1], z), start];
        }
        if t_s >= self.next_draw_s {
            self.noise = Vector3::from_fn(|_, _| c.noise_n * (2.0 * rng.random::<f64>() - 1.0));
            self.next_draw_s = t_s + c.resample_s;
        }
        let dt = (t_s - self.last_t_s).max(0.0);
        self.last_t_s = t_s;
        let limit = match self.phase {
            Phase::Approach | Phase::Dwell => c.push_n,
            _ => c.carry_force_n,
        };
        match self.phase {
            Phase::Carry => {
                // Each corner of the path waits for the cutter (the force limit scales the
                // whole pull, so a lagging axis would cut the corner), for at most WAIT_S.
                let to = self.waypoints[0];
                if self.point != to {
                    self.toward(&to, c.carry_m_per_s * dt);
                    self.since_s = t_s;
                } else if (x - to).norm() < SETTLED_M || t_s - self.since_s >= WAIT_S {
                    self.waypoints.remove(0);
                }
                if self.waypoints.is_empty() {
                    self.phase = Phase::Settle;
                    self.since_s = t_s;
                }
            }
            Phase::Settle => {
                // The cutter lags the point while carried: the approach starts once it is there
                // (friction may hold it short: then after a while regardless).
                let there = (x - c.start_m()).norm() < SETTLED_M;
                if (there && t_s - self.since_s >= c.settle_s) || t_s - self.since_s >= c.settle_s + WAIT_S {
                    self.phase = Phase::Approach;
                }
            }
            Phase::Approach => {
                // The hand feels the bone when its spring's pull (without the tremor) reaches
                // the push it may give: the point waits there while it dwells.
                let pull = c.stiffness_n_per_m * (self.point - x) - c.damping_n_s_per_m * v;
                if pull.dot(&c.direction()) >= c.push_n {
                    self.phase = Phase::Dwell;
                    self.met = true;
                    self.since_s = t_s;
                } else {
                    let end = Vector3::from(c.aim_m) + c.direction() * c.beyond_m;
                    self.toward(&end, c.approach_m_per_s * dt);
                    if self.point == end {
                        self.phase = Phase::Retract;
                    }
                }
            }
            Phase::Dwell => {
                if t_s - self.since_s >= c.dwell_s {
                    // Drawn back from where the cutter is, not from the point ahead of it.
                    self.point = *x;
                    self.phase = Phase::Retract;
                }
            }
            Phase::Retract => {
                let back = self.point == c.start_m();
                self.toward(&c.start_m(), c.carry_m_per_s * dt);
                if !back && self.point == c.start_m() {
                    self.since_s = t_s;
                }
                if self.point == c.start_m() && ((x - c.start_m()).norm() < SETTLED_M || t_s - self.since_s >= WAIT_S) {
                    self.phase = Phase::Done;
                }
            }
            Phase::Done => {}
        }
        let f = c.stiffness_n_per_m * (self.point - x) - c.damping_n_s_per_m * v;
        let n = f.norm();
        let f = if n > limit { f * (limit / n) } else { f };
        f + self.noise
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(crate) fn touch() -> ProbeConfig {
        ProbeConfig {
            aim_m: [0.13, 0.157, -0.01],
            direction: [0.0, 0.0, -1.0],
            clearance_m: 0.01,
            beyond_m: 0.02,
            safe_z_m: 0.0,
            approach_m_per_s: 5e-3,
            carry_m_per_s: 20e-3,
            push_n: 10.0,
            carry_force_n: 15.0,
            stiffness_n_per_m: 2000.0,
            damping_n_s_per_m: 5.0,
            settle_s: 0.2,
            dwell_s: 0.3,
            noise_n: 0.0,
            resample_s: 0.005,
        }
    }

    #[test]
    fn a_touch_that_meets_a_wall_dwells_at_the_push_then_draws_back() {
        // The cutter is held at rest by a wall 1 mm past the aim: once carried to the start,
        // the point comes in, the pull reaches the push and the hand dwells, then draws back.
        let mut h = ProbeHand::new(touch());
        let mut rng = Pcg64::new(1, 1);
        let wall_z = -0.011;
        let mut x = Vector3::new(0.13, 0.157, 0.0);
        let dt = 625e-6 / 8.0;
        let mut pushed = 0.0f64;
        let mut t = 0.0;
        while !h.done() && t < 20.0 {
            let f = h.force(t, &x, &Vector3::zeros(), &mut rng);
            // A massless cutter under a stiff damper: it follows the force, but not past the wall.
            x += f * (dt / 200.0);
            if x[2] < wall_z {
                x[2] = wall_z;
            }
            if h.phase() == Phase::Dwell {
                pushed = pushed.max(-f[2]);
            }
            t += dt;
        }
        assert!(h.done() && h.met(), "phase {:?} at {t}", h.phase());
        assert!((pushed - 10.0).abs() < 1e-9, "the push at the wall: {pushed}");
        assert!((x - touch().start_m()).norm() < 0.5e-3, "drawn back to the start: {x}");
    }

    #[test]
    fn a_touch_on_nothing_gives_up_beyond_its_aim() {
        let mut h = ProbeHand::new(touch());
        let mut rng = Pcg64::new(1, 1);
        let mut x = Vector3::new(0.13, 0.157, 0.0);
        let dt = 625e-6 / 8.0;
        let mut deepest = 0.0f64;
        let mut t = 0.0;
        while !h.done() && t < 30.0 {
            let f = h.force(t, &x, &Vector3::zeros(), &mut rng);
            x += f * (dt / 200.0);
            deepest = deepest.min(x[2]);
            t += dt;
        }
        assert!(h.done() && !h.met());
        assert!(deepest < -0.029, "it went {deepest} m deep, past the aim by beyond_m");
    }

    #[test]
    fn a_probe_config_is_checked_and_named() {
        assert!(touch().validate().is_ok());
        let e = ProbeConfig { direction: [0.0, 0.0, -2.0], ..touch() }.validate().unwrap_err();
        assert!(e.starts_with("probe.direction"), "{e}");
        let e = ProbeConfig { approach_m_per_s: 0.1, ..touch() }.validate().unwrap_err();
        assert!(e.starts_with("probe.approach_m_per_s = 0.1"), "{e}");
        let e = ProbeConfig { push_n: f64::NAN, ..touch() }.validate().unwrap_err();
        assert!(e.starts_with("probe.push_n"), "{e}");
    }
}
