//! The milling hand: a surgeon who "can approach the bone slowly and cut it through little by
//! little" (7.6). It covers a planned region in passes, layer by layer, each layer a raster
//! whose lines push past the region's edge by a margin, so that the constraint, not the hand,
//! stops the cutter. The hand is a spring (eq. 5.49's K_E2, B_E2) to a point that moves along
//! the path at the feed; the point waits while the cutter lags behind it by more than
//! `lag_m` along the path, so that hard material slows the hand as it slows a surgeon.

use crate::params;
use nalgebra::Vector3;
use rand::Rng;
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};

/// The most waypoints a milling path may have (a 100 × 100 mm region at 0.5 mm step-over and
/// 0.5 mm layers over 50 mm is 2 × 200 × 100 = 40,000).
pub const MAX_WAYPOINTS: usize = 100_000;
/// The working bounds the hand is checked against: layers of 0.5–2 mm (the thesis's "little
/// by little"), a feed of 1–20 mm/s (7.5's working feed is 6–12 mm/s).
pub const LAYER_M: (f64, f64) = (0.5e-3, 2.0e-3);
pub const FEED_M_PER_S: (f64, f64) = (1.0e-3, 20.0e-3);

/// The milling hand's configuration (SI, base frame).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MillConfig {
    /// The region's centre in the horizontal plane.
    pub centre_m: [f64; 2],
    /// The region's half-sizes in x and y: a box, or with `round` the ellipse inscribed in it.
    pub half_size_m: [f64; 2],
    #[serde(default)]
    pub round: bool,
    /// The half-sizes at the last layer, interpolated linearly between (a cone's taper); the
    /// same as `half_size_m` when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bottom_half_size_m: Option<[f64; 2]>,
    /// The height the first layer starts from (the material's top) and the depth below it
    /// that the last layer reaches.
    pub top_m: f64,
    pub depth_m: f64,
    /// Each layer's depth, 0.5–2 mm (the last may be shallower).
    pub layer_m: f64,
    /// The distance between raster lines; under the cutter's diameter (checked by the rig).
    pub step_over_m: f64,
    pub feed_m_per_s: f64,
    /// How far past the region's edge each line's end and the first and last lines lie.
    pub margin_m: f64,
    pub stiffness_n_per_m: f64,
    pub damping_n_s_per_m: f64,
    pub force_limit_n: f64,
    /// The path's point waits while the cutter is more than this behind it along the path...
    pub lag_m: f64,
    /// ...for at most this long at a time: a cutter that stays behind is held by the
    /// constraint (the raster's corners past a curved boundary), not slowed by the material,
    /// and the hand moves on.
    #[serde(default = "default_wait")]
    pub wait_s: f64,
    /// Each axis's noise is `noise_n` × a uniform draw in (−1, 1), redrawn every `resample_s`.
    pub noise_n: f64,
    pub resample_s: f64,
    pub start_s: f64,
}

fn default_wait() -> f64 {
    1.0
}

impl MillConfig {
    pub fn validate(&self) -> Result<(), String> {
        let fields = [
            ("hand.centre_m[0]", self.centre_m[0]),
            ("hand.centre_m[1]", self.centre_m[1]),
            ("hand.half_size_m[0]", self.half_size_m[0]),
            ("hand.half_size_m[1]", self.half_size_m[1]),
            ("hand.top_m", self.top_m),
            ("hand.depth_m", self.depth_m),
            ("hand.layer_m", self.layer_m),
            ("hand.step_over_m", self.step_over_m),
            ("hand.feed_m_per_s", self.feed_m_per_s),
            ("hand.margin_m", self.margin_m),
            ("hand.stiffness_n_per_m", self.stiffness_n_per_m),
            ("hand.damping_n_s_per_m", self.damping_n_s_per_m),
            ("hand.force_limit_n", self.force_limit_n),
            ("hand.lag_m", self.lag_m),
            ("hand.wait_s", self.wait_s),
            ("hand.noise_n", self.noise_n),
            ("hand.resample_s", self.resample_s),
            ("hand.start_s", self.start_s),
        ];
        for (name, v) in fields {
            params::finite(name, v)?;
        }
        let positive = [
            ("hand.half_size_m", self.half_size_m[0].min(self.half_size_m[1])),
            ("hand.depth_m", self.depth_m),
            ("hand.step_over_m", self.step_over_m),
            ("hand.stiffness_n_per_m", self.stiffness_n_per_m),
            ("hand.force_limit_n", self.force_limit_n),
            ("hand.resample_s", self.resample_s),
        ];
        for (name, v) in positive {
            params::positive(name, v)?;
        }
        for (name, v) in [
            ("hand.wait_s", self.wait_s),
            ("hand.margin_m", self.margin_m),
            ("hand.damping_n_s_per_m", self.damping_n_s_per_m),
            ("hand.noise_n", self.noise_n),
            ("hand.start_s", self.start_s),
        ] {
            params::non_negative(name, v)?;
        }
        if let Some([bx, by]) = self.bottom_half_size_m {
            if !(bx.is_finite() && by.is_finite() && bx > 0.0 && by > 0.0) {
                return Err(format!("hand.bottom_half_size_m = [{bx}, {by}]: must be positive"));
            }
        }
        if !(LAYER_M.0..=LAYER_M.1).contains(&self.layer_m) {
            return Err(format!("hand.layer_m = {}: must be 0.0005-0.002 m (layers of 0.5-2 mm)", self.layer_m));
        }
        if !(FEED_M_PER_S.0..=FEED_M_PER_S.1).contains(&self.feed_m_per_s) {
            return Err(format!("hand.feed_m_per_s = {}: must be 0.001-0.02 m/s (7.5's working feed is 6-12 mm/s)", self.feed_m_per_s));
        }
        if self.lag_m <= self.margin_m {
            return Err(format!(
                "hand.lag_m = {}: must exceed hand.margin_m = {} (else the hand waits forever where the constraint holds the cutter short of a line's end)",
                self.lag_m, self.margin_m
            ));
        }
        let n = self.waypoint_count();
        if n > MAX_WAYPOINTS {
            return Err(format!(
                "hand.step_over_m = {}: the path would have {n} waypoints, over {MAX_WAYPOINTS}; use a larger step-over or layer, or a smaller region",
                self.step_over_m
            ));
        }
        Ok(())
    }

    fn layers(&self) -> usize {
        (self.depth_m / self.layer_m - 1e-9).ceil().max(1.0) as usize
    }

    /// The raster's lines across y, from one edge to the other, the first and last
    /// `margin_m` past them, at most `step_over_m` apart.
    fn rows(&self) -> usize {
        let widest = self.half_size_m[1].max(self.bottom_half_size_m.map_or(0.0, |b| b[1]));
        let span = 2.0 * (widest + self.margin_m);
        (span / self.step_over_m - 1e-9).ceil().max(1.0) as usize + 1
    }

    fn waypoint_count(&self) -> usize {
        let (layers, rows) = (self.layers() as f64, self.rows() as f64);
        // Two points a line, and the approach above the first.
        (layers * rows * 2.0 + 1.0).min(1e12) as usize
    }

    /// The path (base frame, m): above the first line's start at `top_m`, then each layer's
    /// raster, back and forth, the next layer beginning where the last ended.
    pub fn path(&self) -> Vec<Vector3<f64>> {
        let (layers, rows) = (self.layers(), self.rows());
        let [cx, cy] = self.centre_m;
        let bottom = self.bottom_half_size_m.unwrap_or(self.half_size_m);
        let mut out = Vec::with_capacity(self.waypoint_count());
        let mut forward = true;
        for k in 0..layers {
            let z = self.top_m - (self.layer_m * (k + 1) as f64).min(self.depth_m);
            // This layer's region: the top's, tapering to the bottom's by depth.
            let s = if layers > 1 { k as f64 / (layers - 1) as f64 } else { 0.0 };
            let half = |a: usize| self.half_size_m[a] + s * (bottom[a] - self.half_size_m[a]) + self.margin_m;
            let (hx, hy) = (half(0), half(1));
            let dy = 2.0 * hy / (rows - 1) as f64;
            for j in 0..rows {
                let j = if k % 2 == 0 { j } else { rows - 1 - j };
                let y = -hy + j as f64 * dy;
                // The line's half-length: the box's, or the grown ellipse's at this y.
                let w = if self.round { hx * (1.0 - (y / hy).powi(2)).max(0.0).sqrt() } else { hx };
                let (a, b) = if forward { (cx - w, cx + w) } else { (cx + w, cx - w) };
                if out.is_empty() {
                    out.push(Vector3::new(a, cy + y, self.top_m));
                }
                out.push(Vector3::new(a, cy + y, z));
                out.push(Vector3::new(b, cy + y, z));
                forward = !forward;
            }
        }
        out
    }

    /// The path's length from its first point, m (the time it takes at the feed is this over
    /// `feed_m_per_s`, plus the approach from the cutter's start).
    pub fn path_length_m(&self) -> f64 {
        self.path().windows(2).map(|w| (w[1] - w[0]).norm()).sum()
    }
}

/// A rigid motion of the milling path in the base frame, x ↦ R x + t: the plan's placement by
/// a registration, which the surgeon follows on the navigation display (docs/registration.md).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Placement {
    /// R, row by row: a rotation (orthonormal, determinant +1).
    pub rotation: [[f64; 3]; 3],
    pub translation_m: [f64; 3],
}

impl Placement {
    /// The most a placement may move the path: a registration corrects millimetres and
    /// degrees, not a different bone.
    pub const MAX_TRANSLATION_M: f64 = 0.05;

    pub fn validate(&self) -> Result<(), String> {
        let r = nalgebra::Matrix3::from_fn(|i, j| self.rotation[i][j]);
        if !r.iter().chain(self.translation_m.iter()).all(|v| v.is_finite()) {
            return Err("placement: rotation and translation_m must be finite numbers".into());
        }
        let off = (r.transpose() * r - nalgebra::Matrix3::identity()).abs().max();
        if off > 1e-6 || r.determinant() < 0.0 {
            return Err(format!(
                "placement.rotation: not a rotation (RᵀR is {off:.2e} off the identity, det {:.6}); give an orthonormal matrix, determinant +1",
                r.determinant()
            ));
        }
        let t = Vector3::from(self.translation_m).norm();
        if t > Self::MAX_TRANSLATION_M {
            return Err(format!("placement.translation_m: {t} m, over {} m; a registration moves the plan by millimetres", Self::MAX_TRANSLATION_M));
        }
        Ok(())
    }

    pub fn apply(&self, p: &Vector3<f64>) -> Vector3<f64> {
        nalgebra::Matrix3::from_fn(|i, j| self.rotation[i][j]) * p + Vector3::from(self.translation_m)
    }
}

/// The milling hand's state. The path is made at construction: the tick allocates nothing.
pub struct MillHand {
    config: MillConfig,
    path: Vec<Vector3<f64>>,
    /// The cutter's position when the hand took the handle: the path's approach starts there.
    origin: Option<Vector3<f64>>,
    /// The point's segment (0: origin → path[0]; i: path[i − 1] → path[i]) and its distance along it.
    segment: usize,
    along_m: f64,
    last_t_s: f64,
    /// How long the point has waited for the cutter this time.
    waited_s: f64,
    noise: Vector3<f64>,
    next_draw_s: f64,
}

impl MillHand {
    pub fn new(config: MillConfig) -> MillHand {
        let path = config.path();
        MillHand { config, path, origin: None, segment: 0, along_m: 0.0, last_t_s: 0.0, waited_s: 0.0, noise: Vector3::zeros(), next_draw_s: f64::NEG_INFINITY }
    }

    /// The path moved rigidly by `placement` (validated here): the raster follows the plan
    /// where the registration put it. The hand starts its pass again from wherever the cutter
    /// then is, as a surgeon starts over on a plan that moved (and as after the arm's touches,
    /// in whose gaps the hand may already have taken the handle).
    pub fn place(&mut self, placement: &Placement) -> Result<(), String> {
        placement.validate()?;
        self.path = self.config.path().iter().map(|p| placement.apply(p)).collect();
        self.origin = None;
        self.segment = 0;
        self.along_m = 0.0;
        self.waited_s = 0.0;
        Ok(())
    }

    /// The path the hand follows (base frame, m), placed if it was.
    pub fn path(&self) -> &[Vector3<f64>] {
        &self.path
    }

    fn ends(&self, segment: usize) -> (Vector3<f64>, Vector3<f64>) {
        let from = if segment == 0 {
            self.origin.unwrap_or(self.path[0])
        } else {
            self.path[segment - 1]
        };
        (from, self.path[segment])
    }

    /// The point the spring pulls the cutter toward, and whether the path is done.
    pub fn target(&self) -> (Vector3<f64>, bool) {
        if self.segment >= self.path.len() {
            return (self.path[self.path.len() - 1], true);
        }
        let (a, b) = self.ends(self.segment);
        let d = b - a;
        let len = d.norm();
        if len < 1e-12 {
            return (b, false);
        }
        (a + d * (self.along_m / len).min(1.0), false)
    }

    /// The hand's force (N, base frame) on the cutter at `x` moving at `v`, at `t_s`.
    pub fn force(&mut self, t_s: f64, x: &Vector3<f64>, v: &Vector3<f64>, rng: &mut Pcg64) -> Vector3<f64> {
        let c = &self.config;
        if t_s < c.start_s || self.path.is_empty() {
            return Vector3::zeros();
        }
        if self.origin.is_none() {
            self.origin = Some(*x);
            self.last_t_s = t_s;
        }
        if t_s >= self.next_draw_s {
            self.noise = Vector3::from_fn(|_, _| c.noise_n * (2.0 * rng.random::<f64>() - 1.0));
            self.next_draw_s = t_s + c.resample_s;
        }
        // The point advances at the feed unless the cutter lags behind it along the path (for
        // at most wait_s at a time).
        let dt = (t_s - self.last_t_s).max(0.0);
        let mut step = c.feed_m_per_s * dt;
        self.last_t_s = t_s;
        while step > 0.0 && self.segment < self.path.len() {
            let (a, b) = self.ends(self.segment);
            let d = b - a;
            let len = d.norm();
            let p = if len < 1e-12 { b } else { a + d * (self.along_m / len) };
            let lag = if len < 1e-12 { 0.0 } else { (p - x).dot(&d) / len };
            if lag <= c.lag_m {
                self.waited_s = 0.0;
            } else if self.waited_s < c.wait_s {
                self.waited_s += dt;
                break;
            }
            let left = len - self.along_m;
            if step < left {
                self.along_m += step;
                step = 0.0;
            } else {
                step -= left.max(0.0);
                self.segment += 1;
                self.along_m = 0.0;
            }
        }
        let (p, _) = self.target();
        let f = -c.stiffness_n_per_m * (x - p) - c.damping_n_s_per_m * v;
        let n = f.norm();
        let f = if n > c.force_limit_n { f * (c.force_limit_n / n) } else { f };
        f + self.noise
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config() -> MillConfig {
        MillConfig {
            centre_m: [0.15, 0.157],
            half_size_m: [0.01, 0.005],
            round: false,
            bottom_half_size_m: None,
            top_m: 0.0,
            depth_m: 0.003,
            layer_m: 0.002,
            step_over_m: 0.004,
            feed_m_per_s: 0.008,
            margin_m: 0.001,
            stiffness_n_per_m: 2000.0,
            damping_n_s_per_m: 0.0,
            force_limit_n: 15.0,
            lag_m: 0.004,
            wait_s: 10.0,
            noise_n: 0.0,
            resample_s: 0.005,
            start_s: 0.0,
        }
    }

    #[test]
    fn the_path_covers_the_region_in_layers_with_lines_past_its_edge() {
        let c = config();
        let p = c.path();
        // Two layers (2 mm, then the last 1 mm to 3 mm), lines 12 mm across y in 4 rows 4 mm apart.
        assert_eq!(p.len(), 2 * 4 * 2 + 1);
        assert!((p[0] - Vector3::new(0.139, 0.151, 0.0)).norm() < 1e-12, "{}", p[0]);
        let zs: Vec<f64> = p.iter().map(|q| q[2]).collect();
        assert!(zs[1..9].iter().all(|z| (z + 0.002).abs() < 1e-12) && zs[9..].iter().all(|z| (z + 0.003).abs() < 1e-12), "{zs:?}");
        for q in &p {
            assert!((q[0] - 0.15).abs() <= 0.011 + 1e-12 && (q[1] - 0.157).abs() <= 0.006 + 1e-12, "{q}");
        }
        // Each line's ends lie the margin past the box; neighbouring lines are under the step-over apart.
        assert!((p[1][0] - 0.139).abs() < 1e-12 && (p[2][0] - 0.161).abs() < 1e-12);
        for w in p[1..].windows(2) {
            assert!((w[1][1] - w[0][1]).abs() <= c.step_over_m + 1e-12);
        }
        // The second layer goes back the way the first came: it starts where the first ended.
        assert_eq!((p[8][0], p[8][1]), (p[9][0], p[9][1]));
        // Round: the lines end on the ellipse grown by the margin.
        let r = MillConfig { round: true, half_size_m: [0.01, 0.01], ..c };
        for q in r.path() {
            let (dx, dy) = (q[0] - 0.15, q[1] - 0.157);
            assert!(dx.hypot(dy) <= 0.011 + 1e-9, "{q}");
        }
        // A taper: the last layer's lines within its smaller disc grown by the margin.
        let cone = MillConfig { bottom_half_size_m: Some([0.004, 0.004]), ..r };
        let p = cone.path();
        assert_eq!(p.len(), r.path().len());
        for q in p.iter().filter(|q| (q[2] + 0.003).abs() < 1e-12) {
            assert!((q[0] - 0.15).hypot(q[1] - 0.157) <= 0.005 + 1e-9, "{q}");
        }
    }

    #[test]
    fn the_hand_pulls_along_the_path_at_the_feed_and_waits_when_the_cutter_lags() {
        let mut h = MillHand::new(config());
        let mut rng = Pcg64::new(1, 1);
        let x0 = config().path()[0];
        assert_eq!(h.force(0.0, &x0, &Vector3::zeros(), &mut rng), Vector3::zeros(), "at the path's start: no pull");
        // The cutter held at the first line's start: the point goes down at 8 mm/s, then waits 4 mm ahead.
        let f = h.force(0.1, &x0, &Vector3::zeros(), &mut rng);
        assert!((f - Vector3::new(0.0, 0.0, -1.6)).norm() < 1e-9, "0.8 mm down at 2000 N/m: {f}");
        let f = h.force(0.2, &x0, &Vector3::zeros(), &mut rng);
        assert!((f[2] + 3.2).abs() < 1e-9, "{f}");
        // Past the segment's end (2 mm) it turns along the line; 4 mm along it, it waits for the cutter.
        for i in 3..40 {
            h.force(i as f64 * 0.1, &x0, &Vector3::zeros(), &mut rng);
        }
        let (p, done) = h.target();
        assert!(!done && p[0] > 0.143 && p[0] <= 0.143 + 0.0008 + 1e-9 && (p[2] + 0.002).abs() < 1e-12, "{p}");
        // The cutter catches up: the point goes on.
        let x = Vector3::new(0.142, 0.151, -0.002);
        h.force(4.0, &x, &Vector3::zeros(), &mut rng);
        h.force(4.1, &x, &Vector3::zeros(), &mut rng);
        assert!(h.target().0[0] > 0.1435, "{}", h.target().0);
        // Held back for longer than wait_s (by a constraint, not the material), the point moves on.
        let mut h2 = MillHand::new(MillConfig { wait_s: 0.5, ..config() });
        let stuck = x0;
        let mut t = 0.0;
        while t < 3.0 {
            h2.force(t, &stuck, &Vector3::zeros(), &mut rng);
            t += 0.01;
        }
        let p2 = h2.target().0;
        assert!((p2 - stuck).norm() > 0.006, "it moved on: {p2}");
        // The force is limited, and noise is seeded.
        let far = Vector3::new(0.3, 0.151, -0.002);
        assert!((h.force(4.2, &far, &Vector3::zeros(), &mut rng).norm() - 15.0).abs() < 1e-9);
        let noisy = MillConfig { noise_n: 1.0, ..config() };
        let draw = |seed| {
            let mut h = MillHand::new(noisy.clone());
            let mut rng = Pcg64::new(seed, 1);
            h.force(0.0, &x0, &Vector3::zeros(), &mut rng)
        };
        assert_eq!(draw(3), draw(3));
        assert_ne!(draw(3), draw(4));
        assert!(draw(3).iter().all(|v| v.abs() <= 1.0));
    }

    #[test]
    fn the_hand_follows_its_path_to_the_end() {
        // A cutter that goes where it is pulled: the point reaches the path's end in its length over the feed.
        let c = config();
        let mut h = MillHand::new(c.clone());
        let mut rng = Pcg64::new(1, 1);
        let mut x = c.path()[0];
        let dt = 1e-3;
        let mut t = 0.0;
        while !h.target().1 && t < 100.0 {
            let f = h.force(t, &x, &Vector3::zeros(), &mut rng);
            x += f * (0.004 * dt); // modified damping: v = K_f F
            t += dt;
        }
        let expect = c.path_length_m() / c.feed_m_per_s;
        assert!(h.target().1 && (t - expect).abs() < 0.05 * expect, "{t} s, path {expect} s");
    }

    #[test]
    fn a_placed_path_is_the_path_moved_rigidly_and_the_hand_starts_it_over() {
        let c = config();
        let (s, k) = (0.05f64.sin(), 0.05f64.cos());
        let p = Placement { rotation: [[k, -s, 0.0], [s, k, 0.0], [0.0, 0.0, 1.0]], translation_m: [0.003, -0.002, 0.004] };
        let mut h = MillHand::new(c.clone());
        h.place(&p).unwrap();
        assert_eq!(h.path().len(), c.path().len());
        for (a, b) in c.path().iter().zip(h.path()) {
            let want = Vector3::new(k * a[0] - s * a[1] + 0.003, s * a[0] + k * a[1] - 0.002, a[2] + 0.004);
            assert!((b - want).norm() < 1e-12, "{b} vs {want}");
        }
        // The hand's target is on the placed path.
        assert!((h.target().0 - h.path()[0]).norm() < 1e-12);
        // Placed again along its pass, it starts over from where the cutter then is.
        let mut rng = Pcg64::new(1, 1);
        let x = c.path()[0];
        for i in 0..200 {
            h.force(i as f64 * 0.01, &x, &Vector3::zeros(), &mut rng);
        }
        assert!(h.segment > 0 || h.along_m > 0.0);
        let moved = Placement { translation_m: [0.001, 0.0, 0.0], ..p };
        h.place(&moved).unwrap();
        assert!(h.origin.is_none() && h.segment == 0 && h.along_m == 0.0);
        assert!((h.path()[0] - moved.apply(&c.path()[0])).norm() < 1e-12);
        let shear = Placement { rotation: [[1.0, 0.1, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], ..p };
        assert!(MillHand::new(c.clone()).place(&shear).unwrap_err().starts_with("placement.rotation: not a rotation"));
        let mirror = Placement { rotation: [[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], ..p };
        assert!(MillHand::new(c.clone()).place(&mirror).unwrap_err().starts_with("placement.rotation"));
        let far = Placement { translation_m: [0.1, 0.0, 0.0], ..p };
        assert!(MillHand::new(c).place(&far).unwrap_err().starts_with("placement.translation_m"));
    }

    #[test]
    fn bad_fields_are_named() {
        let bad = |f: fn(&mut MillConfig), field: &str| {
            let mut c = config();
            f(&mut c);
            let e = c.validate().unwrap_err();
            assert!(e.starts_with(field), "{e}");
        };
        assert!(config().validate().is_ok());
        bad(|c| c.layer_m = 0.003, "hand.layer_m = 0.003: must be 0.0005-0.002 m");
        bad(|c| c.feed_m_per_s = 0.05, "hand.feed_m_per_s");
        bad(|c| c.lag_m = 0.001, "hand.lag_m");
        bad(|c| c.step_over_m = 0.0, "hand.step_over_m");
        bad(|c| c.step_over_m = 1e-7, "hand.step_over_m");
        bad(|c| c.top_m = f64::NAN, "hand.top_m = NaN: must be a finite number");
        bad(|c| c.half_size_m[1] = -1.0, "hand.half_size_m");
        bad(|c| c.noise_n = -1.0, "hand.noise_n");
        bad(|c| c.wait_s = -1.0, "hand.wait_s");
        bad(|c| c.bottom_half_size_m = Some([0.0, 0.01]), "hand.bottom_half_size_m");
        let parsed: MillConfig = serde_json::from_str(&serde_json::to_string(&config()).unwrap()).unwrap();
        assert_eq!(parsed, config());
    }
}
