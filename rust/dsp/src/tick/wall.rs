//! The wall at the inner rate: a unilateral spring-damper against the host's local boundary
//! model (a point with its outward normal, and the boundary's bend along the slide: a circle,
//! or a plane), rendered every tick, with a time-domain passivity observer and controller
//! (Hannaford and Ryu, 2002) that keeps the contact passive whatever the hand does.
//!
//! The host moves the model every Ts1 as the cutter moves (the nearest boundary point, its
//! normal and the curvature either side of it); the target pushes back along the normal at
//! every Ts2, so the wall's stiffness no longer waits for the host. With the cutter at x, the
//! penetration δ past the model and the normal n at the cutter come from
//! [`WallModel::local`] (for a plane through p, δ = n·(x − p)). With F the hand's force as the
//! sensor measures it (eq. 7.2, 7.5) and F_out = max(0, n·F) its outward part, the wall's force
//! along n is
//!
//!   f = −max(0, u + k δ + b n·ẋ)   where u + k δ > 0 (or δ > 0), and 0 otherwise,
//!   u = min(s F_out, k r)   (r = WALL_TAKE_UP_REACH_M_MAX),
//!
//! never pulling the cutter back toward the wall (the max). The share s of the measured push is
//! eq. 5.39's feed-forward −Jᵀ F_n at the inner rate: a spring alone holds a push F only
//! F/k past the plane (0.1 mm at 20 N against 200 kN/m, near the stiffest the stability map
//! allows at 625 µs), while with s = 1
//! the spring's rest point moves u/k inward, so a steady push is held with the cutter on
//! the plane and the spring only meets what the push does faster than a tick. The stiffness
//! the loop sees is still k: the measured force enters as a force, not through δ. The joints
//! get τ = Jᵀ f n (eq. 5.31's transpose of the Jacobian of eq. 6.4).
//!
//! The other pushes the target knows are its own: the host's law and the friction
//! compensation. While the wall pushes (f < 0), their outward part along n is taken up too
//! ([`without_outward_push`]): joint-space damping, for one, pushes a cutter sliding at
//! 200 mm/s out into the wall by some 20 N through its cross-coupling.
//!
//! The observer sums the energy flowing into the wall, E ← E − f (n·ẋ) Ts2 (its eq. 7 for a
//! one-port). Sampled and delayed, a stiff wall can return more than it took; when E would go
//! below zero the controller adds the damping α = −E / ((n·ẋ)² Ts2) along n for that tick,
//! dissipating exactly the excess (its eq. 10), so E stays at or above zero.

use crate::tick::limits::WALL_TAKE_UP_REACH_M_MAX;
use nalgebra::{Matrix3, Vector3};

/// The arm's geometry the wall needs: the links of eq. 6.1.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Links {
    pub l1_m: f64,
    pub l2_m: f64,
}

impl Links {
    /// Eq. 6.1's cutter position in the base frame and eq. 6.4's Jacobian (ẋ = J θ̇), from one
    /// set of sines and cosines.
    #[inline]
    pub fn kinematics(&self, q: &Vector3<f64>) -> (Vector3<f64>, Matrix3<f64>) {
        let ((s1, c1), (s12, c12)) = (q[0].sin_cos(), (q[0] + q[1]).sin_cos());
        let (x, y) = (self.l1_m * c1 + self.l2_m * c12, self.l1_m * s1 + self.l2_m * s12);
        (Vector3::new(x, y, q[2]), Matrix3::new(-y, -self.l2_m * s12, 0.0, x, self.l2_m * c12, 0.0, 0.0, 0.0, 1.0))
    }
}

/// The local boundary model and the wall's gains, as a command carries them.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WallModel {
    pub point_m: Vector3<f64>,
    /// Unit, outward (toward where the cutter must not go).
    pub normal: Vector3<f64>,
    /// Unit, normal to `normal`: the direction the boundary bends along (zero for a plane).
    pub tangent: Vector3<f64>,
    /// κ, 1/m: > 0 bending toward the cutter (the inside of a circle), 0 a plane.
    pub curvature_per_m: f64,
    pub stiffness_n_per_m: f64,
    pub damping_n_s_per_m: f64,
    /// The share s of the hand's measured outward force taken up at the plane, 0 ..= 1.
    pub hand_force_share: f64,
}

impl WallModel {
    /// The cutter's penetration δ past the boundary and the boundary's outward normal there.
    /// A plane: δ = n·(x − p) and n. Bent: the circle through p with normal n and curvature κ
    /// in the plane of n and t (swept along n × t). With a = t·(x − p), w = n·(x − p) and
    /// h = √(κ²a² + (1 + κw)²), its distance and normal are
    ///
    ///   δ = (κ (a² + w²) + 2w) / (1 + h),   n_x = (κ a t + (1 + κ w) n) / h,
    ///
    /// the circle's signed distance (|x − c| − 1/κ for κ > 0, 1/|κ| − |x − c| for κ < 0) written
    /// so that κ → 0 is the plane. Beyond the circle's centre along n (1 + κw ≤ 0) the circle
    /// no longer says which way is out, so the model is the plane there: for κ > 0 that is more
    /// than a radius inside (no push), for κ < 0 more than a radius past, pushed back along −n.
    #[inline]
    pub fn local(&self, x: &Vector3<f64>) -> (f64, Vector3<f64>) {
        let k = self.curvature_per_m;
        let d = x - self.point_m;
        let w = self.normal.dot(&d);
        if k == 0.0 || 1.0 + k * w <= 0.0 {
            return (w, self.normal);
        }
        let a = self.tangent.dot(&d);
        let h = ((k * a).powi(2) + (1.0 + k * w).powi(2)).sqrt();
        let depth = (k * (a * a + w * w) + 2.0 * w) / (1.0 + h);
        (depth, (self.tangent * (k * a) + self.normal * (1.0 + k * w)) / h)
    }
}

/// What the wall did this tick.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct WallOutput {
    /// The joints' share of the wall's force, N·m and N.
    pub tau: Vector3<f64>,
    /// The force along the normal, N (≤ 0).
    pub force_n: f64,
    /// The observer's energy after this tick, J.
    pub energy_j: f64,
    /// The boundary's outward normal at the cutter this tick, along which the wall pushed.
    pub normal: Vector3<f64>,
}

/// The observer's state across ticks.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PassivityObserver {
    /// Energy the wall has absorbed, J (≥ 0 with the controller on).
    pub energy_j: f64,
    /// With the controller off the observer only watches (for the check that shows it is needed).
    pub controller_off: bool,
}

impl PassivityObserver {
    /// One tick of the wall with the cutter at `x` (eq. 6.1), the Jacobian `jac` (eq. 6.4),
    /// joint velocity `dq` and the measured hand force `hand_n` (base frame), Ts2 = `dt`.
    #[inline]
    pub fn tick(&mut self, wall: &WallModel, x: &Vector3<f64>, jac: &Matrix3<f64>, dq: &Vector3<f64>, hand_n: &Vector3<f64>, dt: f64) -> WallOutput {
        let (depth, n) = wall.local(x);
        let v_n = n.dot(&(jac * dq));
        let take_up = (wall.hand_force_share * n.dot(hand_n).max(0.0)).min(wall.stiffness_n_per_m * WALL_TAKE_UP_REACH_M_MAX);
        let push = take_up + wall.stiffness_n_per_m * depth;
        let mut f = if push > 0.0 || depth > 0.0 {
            -(push + wall.damping_n_s_per_m * v_n).max(0.0)
        } else {
            0.0
        };
        // Energy into the wall this tick: −f·v (a wall pushing back on a cutter moving in
        // takes energy; one pushing it out gives energy back).
        let mut energy = self.energy_j - f * v_n * dt;
        if energy < 0.0 && !self.controller_off && v_n.abs() > f64::EPSILON {
            let alpha = -energy / (v_n * v_n * dt);
            f -= alpha * v_n;
            energy = 0.0;
        }
        self.energy_j = energy;
        WallOutput { tau: jac.transpose() * (n * f), force_n: f, energy_j: energy, normal: n }
    }

    /// Off the wall (the command has no wall): the stored energy is kept for the next contact.
    pub fn idle(&self) -> WallOutput {
        WallOutput { energy_j: self.energy_j, ..WallOutput::default() }
    }
}

/// The joint effort `tau` without its outward push along the wall's normal `n`: while the
/// wall holds the cutter, the law's own push out into it (the strategy's gains pulling toward a
/// set-point out there, joint-space damping's cross-coupling at speed, the friction
/// compensation) is taken up at the plane as the hand's measured push is, so the spring only
/// meets what no one knew ahead. Only the outward part goes: pushes back in, and everything
/// along the boundary, stay. The force is F = J⁻ᵀ τ (eq. 5.31); at a singular arm `tau` stays.
#[inline]
pub fn without_outward_push(jac: &Matrix3<f64>, n: &Vector3<f64>, tau: &Vector3<f64>) -> Vector3<f64> {
    // Near the stretched arm J⁻ᵀ τ, and the torque that takes its outward part away, blow up:
    // at θ2 = 0.02 rad 0.1 N·m becomes 12 N·m. |det J| over the product of J's column lengths
    // (the sine of the angle between them; about l1 |sin θ2| / |x| for eq. 6.4) bounds the
    // blow-up scale-free: below 0.1 the law is left whole. The thesis's circle sits at 0.64.
    const CONDITION_MIN: f64 = 0.1;
    let columns: f64 = (0..3).map(|i| jac.column(i).norm()).product();
    let condition = jac.determinant().abs() / columns;
    if condition.is_nan() || condition < CONDITION_MIN {
        return *tau;
    }
    let Some(force) = jac.transpose().lu().solve(tau) else {
        return *tau;
    };
    let outward = n.dot(&force);
    if outward > 0.0 {
        tau - jac.transpose() * (n * outward)
    } else {
        *tau
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const LINKS: Links = Links { l1_m: 0.13, l2_m: 0.157 };

    /// The observer's tick with the arm at `q` (its kinematics from `LINKS`).
    fn tick_at(po: &mut PassivityObserver, wall: &WallModel, q: &Vector3<f64>, dq: &Vector3<f64>, dt: f64) -> WallOutput {
        let (x, jac) = LINKS.kinematics(q);
        po.tick(wall, &x, &jac, dq, &Vector3::zeros(), dt)
    }

    fn plane_at(x: &Vector3<f64>, k: f64, b: f64) -> WallModel {
        WallModel {
            point_m: *x,
            normal: Vector3::new(1.0, 0.0, 0.0),
            tangent: Vector3::zeros(),
            curvature_per_m: 0.0,
            stiffness_n_per_m: k,
            damping_n_s_per_m: b,
            hand_force_share: 0.0,
        }
    }

    #[test]
    fn the_jacobian_is_the_derivative_of_the_forward_kinematics() {
        let q = Vector3::new(0.4, 1.1, 0.01);
        let h = 1e-7;
        let (_, j) = LINKS.kinematics(&q);
        let forward = |q: Vector3<f64>| LINKS.kinematics(&q).0;
        for c in 0..3 {
            let mut dq = Vector3::zeros();
            dq[c] = h;
            let d = (forward(q + dq) - forward(q - dq)) / (2.0 * h);
            assert!((d - j.column(c)).norm() < 1e-6, "column {c}: {d} vs {}", j.column(c));
        }
    }

    #[test]
    fn the_wall_pushes_back_along_its_normal_only_past_the_plane() {
        let q = Vector3::new(0.4, 1.1, 0.0);
        let x = LINKS.kinematics(&q).0;
        let mut po = PassivityObserver::default();
        // 1 mm inside the free side: nothing.
        let free = tick_at(&mut po, &plane_at(&(x + Vector3::new(0.001, 0.0, 0.0)), 1e5, 0.0), &q, &Vector3::zeros(), 1e-3);
        assert_eq!((free.force_n, free.tau), (0.0, Vector3::zeros()));
        // 0.1 mm past it, at rest: k δ = 10 N back along −n, and τ = Jᵀ f n.
        let past = tick_at(&mut po, &plane_at(&(x - Vector3::new(1e-4, 0.0, 0.0)), 1e5, 0.0), &q, &Vector3::zeros(), 1e-3);
        assert!((past.force_n + 10.0).abs() < 1e-9, "{}", past.force_n);
        let expect = LINKS.kinematics(&q).1.transpose() * Vector3::new(-10.0, 0.0, 0.0);
        assert!((past.tau - expect).norm() < 1e-9);
    }

    /// Eq. 5.39 at the inner rate: a steady outward push is held with the cutter on the plane
    /// (the spring's rest point moved F/k in), in proportion to the share; an inward pull, or a
    /// push along the plane, is none of the wall's business.
    #[test]
    fn the_wall_takes_up_its_share_of_the_measured_push_at_the_plane() {
        let q = Vector3::new(0.4, 1.1, 0.0);
        let (x, jac) = LINKS.kinematics(&q);
        let at = |share: f64, depth: f64, hand: Vector3<f64>| {
            let wall = WallModel { hand_force_share: share, ..plane_at(&(x - Vector3::new(depth, 0.0, 0.0)), 2e5, 0.0) };
            PassivityObserver::default().tick(&wall, &x, &jac, &Vector3::zeros(), &hand, 1e-3).force_n
        };
        let out = Vector3::new(20.0, 5.0, 0.0); // 20 N outward, 5 N along the plane
        assert!((at(1.0, 0.0, out) + 20.0).abs() < 1e-9, "the whole push, on the plane");
        assert!((at(0.5, 0.0, out) + 10.0).abs() < 1e-9, "half of it at s = 0.5");
        // 0.05 mm short of the plane the spring's rest point (0.1 mm in at 20 N) is passed:
        // 20 N − k·0.05 mm = 10 N.
        assert!((at(1.0, -5e-5, out) + 10.0).abs() < 1e-9);
        assert_eq!(at(1.0, -2e-4, out), 0.0, "beyond F/k inside, the wall is not there");
        assert_eq!(at(1.0, 0.0, Vector3::new(-20.0, 5.0, 0.0)), 0.0, "a pull inward is not resisted");
        assert!((at(0.0, 1e-4, out) + 20.0).abs() < 1e-9, "without the share, the spring alone: k δ");
        // The reach: k r = 60 N at 200 kN/m, so a 100 N push moves the rest point r in, no more.
        assert!((at(1.0, 0.0, Vector3::new(100.0, 0.0, 0.0)) + 2e5 * WALL_TAKE_UP_REACH_M_MAX).abs() < 1e-9);
        assert_eq!(at(1.0, -WALL_TAKE_UP_REACH_M_MAX - 1e-6, Vector3::new(100.0, 0.0, 0.0)), 0.0);
        // k = 0: no reach, no take-up anywhere (a soft wall does not cancel pushes across the workspace).
        let soft = WallModel { hand_force_share: 1.0, ..plane_at(&(x + Vector3::new(0.01, 0.0, 0.0)), 0.0, 0.0) };
        assert_eq!(PassivityObserver::default().tick(&soft, &x, &jac, &Vector3::zeros(), &out, 1e-3).force_n, 0.0);
    }

    /// A bent model is the circle itself, on either side: points on it are at δ = 0 with the
    /// radial normal; δ is the signed distance to it; κ = 0 is the plane.
    #[test]
    fn a_bent_model_is_the_circle_of_its_curvature() {
        let (n, t) = (Vector3::new(0.0, 1.0, 0.0), Vector3::new(1.0, 0.0, 0.0));
        let p = Vector3::new(0.1, 0.2, 0.0);
        let r = 0.02;
        for (kappa, centre) in [(1.0 / r, p - n * r), (-1.0 / r, p + n * r)] {
            let m = WallModel { curvature_per_m: kappa, tangent: t, normal: n, point_m: p, ..plane_at(&p, 1e5, 0.0) };
            for angle in [-1.2f64, -0.6, -0.1, 0.0, 0.3, 1.2] {
                // The outward normal at the circle's point at this angle from p (its near half):
                // away from the centre inside a circle (κ > 0), toward it outside one (κ < 0).
                let out = t * angle.sin() + n * angle.cos();
                let on = centre + out * (kappa.signum() * r);
                for off in [-1e-3, 0.0, 2e-4] {
                    let (depth, normal) = m.local(&(on + out * off));
                    assert!((depth - off).abs() < 1e-12, "κ {kappa}, angle {angle}, off {off}: δ {depth}");
                    assert!((normal - out).norm() < 1e-9, "κ {kappa}, angle {angle}: n {normal}");
                }
            }
        }
        // Beyond the centre along n the model is the plane: inside a circle (κ > 0) more than a
        // radius in, no push; outside one (κ < 0) more than a radius past, pushed back along −n.
        for (kappa, w) in [(1.0 / r, -1.5 * r), (1.0 / r, -2.5 * r), (-1.0 / r, 1.5 * r), (-1.0 / r, 2.5 * r)] {
            let m = WallModel { curvature_per_m: kappa, tangent: t, normal: n, point_m: p, ..plane_at(&p, 1e5, 0.0) };
            for a in [0.0, 0.3 * r, 3.0 * r] {
                let (depth, normal) = m.local(&(p + n * w + t * a));
                assert!((depth - w).abs() < 1e-12 && normal == n, "κ {kappa}, w {w}, a {a}: {depth} {normal}");
            }
        }
        let plane = WallModel { tangent: t, normal: n, point_m: p, ..plane_at(&p, 1e5, 0.0) };
        let x = p + Vector3::new(0.05, 3e-4, 0.01);
        let (depth, normal) = plane.local(&x);
        assert!((depth - 3e-4).abs() < 1e-15 && normal == n, "{depth} {normal}");
    }

    #[test]
    fn only_the_outward_push_of_the_law_is_taken_up() {
        let q = Vector3::new(0.3, 1.4, 0.0);
        let (_, jac) = LINKS.kinematics(&q);
        let n = Vector3::new(0.6, 0.8, 0.0);
        let t = Vector3::new(-0.8, 0.6, 0.0);
        let force = |tau: &Vector3<f64>| jac.transpose().lu().solve(tau).unwrap();
        // 5 N out and 3 N along: the 5 N go, the 3 N stay.
        let tau = jac.transpose() * (n * 5.0 + t * 3.0);
        let f = force(&without_outward_push(&jac, &n, &tau));
        assert!((f - t * 3.0).norm() < 1e-9, "{f}");
        // A push back in is left alone.
        let tau = jac.transpose() * (n * -5.0 + t * 3.0);
        assert_eq!(without_outward_push(&jac, &n, &tau), tau);
        // At and near a singular arm (θ2 = 0) nothing is changed, and the largest change it
        // makes just above the cut-off stays within 15 times the torque.
        let tau = Vector3::new(1.0, 0.5, 0.0);
        for q2 in [0.0, 1e-5, 0.02, 0.1] {
            let (_, singular) = LINKS.kinematics(&Vector3::new(0.3, q2, 0.0));
            assert_eq!(without_outward_push(&singular, &n, &tau), tau, "θ2 = {q2}");
        }
        for q2 in [0.2f64, 0.4, 1.0] {
            let (_, jac) = LINKS.kinematics(&Vector3::new(0.3, q2, 0.0));
            for angle in 0..24 {
                let a = angle as f64 * std::f64::consts::PI / 12.0;
                let n = Vector3::new(a.cos(), a.sin(), 0.0);
                for tau in [Vector3::new(0.1, 0.0, 0.0), Vector3::new(0.0, 0.1, 0.0), Vector3::new(0.1, -0.1, 0.0)] {
                    let changed = (without_outward_push(&jac, &n, &tau) - tau).norm();
                    assert!(changed <= 15.0 * tau.norm(), "θ2 {q2}, n at {a:.2}: {changed} for {}", tau.norm());
                }
            }
        }
    }

    #[test]
    fn the_wall_never_pulls_the_cutter_back_in() {
        let q = Vector3::new(0.4, 1.1, 0.0);
        let x = LINKS.kinematics(&q).0;
        // Just past the wall but leaving it fast: damping would pull; the max stops it.
        let jac = LINKS.kinematics(&q).1;
        let dq = jac.try_inverse().unwrap() * Vector3::new(-0.5, 0.0, 0.0);
        let out = tick_at(&mut PassivityObserver::default(), &plane_at(&(x - Vector3::new(1e-5, 0.0, 0.0)), 1e5, 500.0), &q, &dq, 1e-3);
        assert_eq!(out.force_n, 0.0);
    }

    /// A cutter that enters the wall and leaves it, the wall's force lagging the position by a
    /// tick as a sampled loop's does: without the controller the wall gives back more than it
    /// took (E < 0); with it, E never goes below zero.
    #[test]
    fn the_observer_catches_a_sampled_wall_giving_energy_and_the_controller_stops_it() {
        let q0 = Vector3::new(0.4, 1.1, 0.0);
        let x0 = LINKS.kinematics(&q0).0;
        let jac = LINKS.kinematics(&q0).1;
        let wall = plane_at(&x0, 2e5, 0.0);
        let dt = 1e-3;
        let run = |controller_off: bool| {
            let mut po = PassivityObserver { energy_j: 0.0, controller_off };
            let mut min_e = f64::INFINITY;
            let mut held = Vector3::zeros(); // last tick's joint position: a one-tick delay
            for i in 0..200 {
                let t = i as f64 * dt;
                let depth = 1e-3 * (std::f64::consts::PI * t / 0.2).sin(); // in and out in 0.2 s
                let v = 1e-3 * std::f64::consts::PI / 0.2 * (std::f64::consts::PI * t / 0.2).cos();
                let q = q0 + jac.try_inverse().unwrap() * Vector3::new(depth, 0.0, 0.0);
                let dq = jac.try_inverse().unwrap() * Vector3::new(v, 0.0, 0.0);
                let out = tick_at(&mut po, &wall, if i == 0 { &q } else { &held }, &dq, dt);
                held = q;
                min_e = min_e.min(out.energy_j);
            }
            min_e
        };
        assert!(run(true) < -1e-6, "with the controller off the delayed wall must show as active");
        assert!(run(false) >= 0.0, "the controller must keep the energy at or above zero");
    }
}
