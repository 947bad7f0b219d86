//! The wall at the inner rate (knee-dsp's `tick::wall`) as a sampled loop along its normal.
//!
//! Along the plane's normal n the cutter is an effective mass `m_n = 1/(nᵀ J M⁻¹ Jᵀ n)` (the
//! arm's operational-space inertia seen by a force along n; a force along n moves the cutter
//! along n by exactly `nᵀ J M⁻¹ Jᵀ n` per newton, whatever it does along the tangent) with a
//! normal viscous damping `b_n`. Past the plane the target adds, in the same tick and from the
//! same measured θ and filtered θ̇, the wall's `−(k δ + b v)` and the strategy's zone-III joint
//! gains seen along n (`k_s`, `b_s`). While the wall pushes (the max of the law is not
//! clipping) that is the linear sampled loop of [`crate::LoopParams`] with
//!
//! ```text
//!     M = m_n,  B = b_n,  K_p = k + k_s,  K_d = b + b_s
//! ```
//!
//! and the target's computation delay, velocity window and filter. The passivity controller
//! is not in the model: it is what keeps an unstable wall from running away, at the price of
//! the wall's stiffness (the map says which gains need it). Nor is the wall's take-up of the
//! measured hand push: a force from the sensor, not a function of δ or v, it moves where the
//! spring starts (up to its reach inside the plane), not the loop.

use crate::{try_spectral_radius, LoopParams, ParamError};

/// The arm along the wall's normal and what the strategy adds there, SI.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NormalAxis {
    /// m_n, kg (> 0).
    pub mass_kg: f64,
    /// b_n, the rig's viscous friction along n, N·s/m (≥ 0).
    pub viscous_n_s_per_m: f64,
    /// k_s, the strategy's zone-III stiffness along n, N/m (≥ 0).
    pub strategy_stiffness_n_per_m: f64,
    /// b_s, the strategy's zone-III damping along n, N·s/m (≥ 0).
    pub strategy_damping_n_s_per_m: f64,
}

/// The target's sampling of the wall.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sampling {
    /// Ts2, s.
    pub ts2_s: f64,
    /// The computation delay, ticks (whole or not).
    pub delay_ticks: f64,
    /// The velocity filter's cut-off, Hz (None: unfiltered).
    pub velocity_filter_hz: Option<f64>,
    /// The velocity difference's span, samples (≥ 1).
    pub velocity_window_samples: usize,
}

/// Where the largest stable stiffness is, at one damping.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum StiffnessLimit {
    /// Stable from the first stable stiffness scanned up to this value (N/m), unstable just above.
    Below(f64),
    /// Stable at every stiffness scanned.
    Throughout,
    /// Stable at no stiffness scanned.
    Nowhere,
}

/// The wall's loop: an axis, its sampling.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WallLoop {
    pub axis: NormalAxis,
    pub sampling: Sampling,
}

impl WallLoop {
    /// The equivalent single-joint loop at wall stiffness `k` (N/m) and damping `b` (N·s/m).
    pub fn params(&self, stiffness_n_per_m: f64, damping_n_s_per_m: f64) -> LoopParams {
        let (a, s) = (&self.axis, &self.sampling);
        LoopParams::new(
            a.mass_kg,
            a.viscous_n_s_per_m,
            stiffness_n_per_m + a.strategy_stiffness_n_per_m,
            damping_n_s_per_m + a.strategy_damping_n_s_per_m,
            s.ts2_s,
        )
        .with_delay_ticks(s.delay_ticks)
        .with_velocity_filter(s.velocity_filter_hz)
        .with_velocity_window(s.velocity_window_samples)
    }

    /// The spectral radius at (k, b); the error names a bad parameter.
    pub fn spectral_radius(&self, stiffness_n_per_m: f64, damping_n_s_per_m: f64) -> Result<f64, ParamError> {
        if !(stiffness_n_per_m.is_finite() && stiffness_n_per_m >= 0.0) {
            return Err(ParamError(format!("stiffness_n_per_m = {stiffness_n_per_m}: must be zero or positive")));
        }
        if !(damping_n_s_per_m.is_finite() && damping_n_s_per_m >= 0.0) {
            return Err(ParamError(format!("damping_n_s_per_m = {damping_n_s_per_m}: must be zero or positive")));
        }
        try_spectral_radius(&self.params(stiffness_n_per_m, damping_n_s_per_m))
    }

    /// The spectral radius over a grid, row-major `[k][b]`.
    pub fn map_flat(&self, stiffness_values: &[f64], damping_values: &[f64]) -> Result<Vec<f64>, ParamError> {
        let mut out = Vec::with_capacity(stiffness_values.len() * damping_values.len());
        for &k in stiffness_values {
            for &b in damping_values {
                out.push(self.spectral_radius(k, b).map_err(|e| ParamError(format!("grid point k = {k}, b = {b}: {e}")))?);
            }
        }
        Ok(out)
    }

    /// The largest stable stiffness at damping `b`, in `[0, stiffness_max]`: `steps + 1`
    /// stiffnesses are scanned from 0; the edge after the first stable one is bisected (to
    /// 1e-9 of `stiffness_max`). With k = 0 and no strategy stiffness the position is a free
    /// integrator (ρ = 1, not stable), so the scan starts inside the region where one exists.
    pub fn max_stable_stiffness(&self, damping_n_s_per_m: f64, stiffness_max_n_per_m: f64, steps: usize) -> Result<StiffnessLimit, ParamError> {
        if !(stiffness_max_n_per_m.is_finite() && stiffness_max_n_per_m > 0.0) {
            return Err(ParamError(format!("stiffness_max_n_per_m = {stiffness_max_n_per_m}: must be positive")));
        }
        let steps = steps.max(1);
        let stable = |k: f64| self.spectral_radius(k, damping_n_s_per_m).map(|r| r < 1.0);
        let at = |i: usize| stiffness_max_n_per_m * i as f64 / steps as f64;
        let Some(first) = (0..=steps).map(|i| stable(at(i)).map(|s| (i, s))).find(|r| r.as_ref().map_or(true, |&(_, s)| s)).transpose()?.map(|(i, _)| i) else {
            return Ok(StiffnessLimit::Nowhere);
        };
        let mut lo = at(first);
        for i in first + 1..=steps {
            let mut hi = at(i);
            if !stable(hi)? {
                while hi - lo > 1e-9 * stiffness_max_n_per_m {
                    let mid = 0.5 * (lo + hi);
                    if stable(mid)? {
                        lo = mid;
                    } else {
                        hi = mid;
                    }
                }
                return Ok(StiffnessLimit::Below(lo));
            }
            lo = hi;
        }
        Ok(StiffnessLimit::Throughout)
    }
}
