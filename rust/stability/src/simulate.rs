//! The same sampled loop in the time domain, written step by step and independently of the
//! closed-loop matrix: the continuous plant `M θ̈ + B θ̇ = τ` integrated by RK4 with the torque
//! held between samples, the backward difference, the filter and the delay queue as a DSP
//! would run them. Used to check [`crate::spectral_radius`].

use crate::{LoopParams, ParamError};
use std::collections::VecDeque;

/// The result of [`run`].
#[derive(Clone, Debug)]
pub struct Trajectory {
    /// `ln ‖z_k‖` for k = 0 ..= samples (the state renormalised every sample so nothing
    /// overflows or underflows; the loop is linear, so this is exact).
    pub log_norm: Vec<f64>,
}

impl Trajectory {
    /// The growth factor per sample: the least-squares slope of `ln ‖z_k‖` over the last
    /// half, ≈ the spectral radius once the dominant mode leads (the fit averages out the
    /// wobble of a complex pair's norm, which the end points alone would not).
    pub fn growth_per_sample(&self) -> f64 {
        let n = self.log_norm.len() - 1;
        let ys = &self.log_norm[n / 2..];
        let len = ys.len() as f64;
        let k_mean = (ys.len() - 1) as f64 / 2.0;
        let y_mean = ys.iter().sum::<f64>() / len;
        let (mut num, mut den) = (0.0, 0.0);
        for (i, y) in ys.iter().enumerate() {
            let kc = i as f64 - k_mean;
            num += kc * (y - y_mean);
            den += kc * kc;
        }
        (num / den).exp()
    }

    /// ‖z_N‖ / ‖z_0‖.
    pub fn final_ratio(&self) -> f64 {
        (self.log_norm[self.log_norm.len() - 1] - self.log_norm[0]).exp()
    }
}

struct LoopState {
    theta: f64,
    omega: f64,
    /// θ_{k−1} … θ_{k−N}, newest first.
    theta_prev: VecDeque<f64>,
    w_prev: f64,
    queue: VecDeque<f64>,
}

impl LoopState {
    fn norm(&self) -> f64 {
        let mut s = self.theta * self.theta + self.omega * self.omega + self.w_prev * self.w_prev;
        for q in self.theta_prev.iter().chain(&self.queue) {
            s += q * q;
        }
        s.sqrt()
    }

    fn scale(&mut self, f: f64) {
        self.theta *= f;
        self.omega *= f;
        self.w_prev *= f;
        for q in self.theta_prev.iter_mut().chain(self.queue.iter_mut()) {
            *q *= f;
        }
    }
}

/// Runs `samples` periods of the sampled loop from θ = `theta0` (rad) at rest (θ_{−1} … θ_{−N}
/// = θ₀, filter and queued torques zero), integrating the plant with `substeps` RK4 steps per
/// period.
pub fn run(p: &LoopParams, theta0: f64, samples: usize, substeps: usize) -> Result<Trajectory, ParamError> {
    let mut z0 = vec![0.0; p.state_len()];
    z0[0] = theta0;
    for v in &mut z0[2..2 + p.velocity_window_samples] {
        *v = theta0;
    }
    run_from(p, &z0, samples, substeps)
}

/// As [`run`], from the state `z0` in the crate's order: `[θ, θ̇, θ_{k−1} … θ_{k−N}, (w_{k−1}
/// with the filter), q_0 … q_{d−1}]` (rad, rad/s, rad, rad/s, N·m).
pub fn run_from(p: &LoopParams, z0: &[f64], samples: usize, substeps: usize) -> Result<Trajectory, ParamError> {
    p.validate()?;
    if z0.len() != p.state_len() || z0.iter().any(|v| !v.is_finite()) || z0.iter().all(|&v| v == 0.0) {
        return Err(ParamError(format!("z0: give {} finite values, not all zero", p.state_len())));
    }
    let alpha = p.filter_alpha();
    let filt = usize::from(alpha.is_some());
    let win = p.velocity_window_samples;
    let mut s = LoopState {
        theta: z0[0],
        omega: z0[1],
        theta_prev: z0[2..2 + win].iter().copied().collect(),
        w_prev: if filt == 1 { z0[2 + win] } else { 0.0 },
        queue: z0[2 + win + filt..].iter().copied().collect::<VecDeque<f64>>(),
    };
    let h = p.ts2 / substeps.max(1) as f64;
    let accel = |omega: f64, tau: f64| (tau - p.viscous * omega) / p.inertia;
    let mut log_norm = Vec::with_capacity(samples + 1);
    let mut log_scale = 0.0;
    log_norm.push(s.norm().ln());
    for _ in 0..samples {
        // The DSP samples θ, estimates θ̇, computes τ ...
        let oldest = *s.theta_prev.back().expect("the window holds N ≥ 1 positions");
        let v = (s.theta - oldest) / (win as f64 * p.ts2);
        let w = match alpha {
            Some(a) => s.w_prev + a * (v - s.w_prev),
            None => v,
        };
        let tau = -p.kp * s.theta - p.kd * w;
        // ... and the DAC holds the torque computed d samples ago (τ itself when d = 0); with
        // a fraction f, the one before it for the first f of the sample.
        s.queue.push_back(tau);
        let early = if p.delay_fraction > 0.0 { s.queue.pop_front() } else { None };
        let late = *s.queue.front().expect("queue holds the late torque");
        if p.delay_fraction == 0.0 {
            s.queue.pop_front();
        }
        s.theta_prev.pop_back();
        s.theta_prev.push_front(s.theta);
        s.w_prev = w;
        let n_sub = substeps.max(1);
        // The switch from the early to the late torque falls on a sub-step boundary.
        let switch = (p.delay_fraction * n_sub as f64).round() as usize;
        for i in 0..n_sub {
            let u = match early {
                Some(e) if i < switch => e,
                _ => late,
            };
            let (x, y) = (s.theta, s.omega);
            let (k1x, k1v) = (y, accel(y, u));
            let (k2x, k2v) = (y + 0.5 * h * k1v, accel(y + 0.5 * h * k1v, u));
            let (k3x, k3v) = (y + 0.5 * h * k2v, accel(y + 0.5 * h * k2v, u));
            let (k4x, k4v) = (y + h * k3v, accel(y + h * k3v, u));
            s.theta = x + h / 6.0 * (k1x + 2.0 * k2x + 2.0 * k3x + k4x);
            s.omega = y + h / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v);
        }
        let n = s.norm();
        if !(n.is_finite() && n > 0.0) {
            return Err(ParamError(format!("state norm became {n}; the loop diverged beyond f64")));
        }
        log_scale += n.ln();
        s.scale(1.0 / n);
        log_norm.push(log_scale);
    }
    Ok(Trajectory { log_norm })
}
