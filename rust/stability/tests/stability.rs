//! The sampled loop's spectral radius against closed forms, the continuous limit, a
//! time-domain simulation of the same loop, and the thesis's Figs. 6.10–6.11.

use knee_stability::{closed_loop_matrix, eigenvalues, is_stable, map_flat, map_with, max_stable_ts2, plant, simulate, spectral_radius, LoopParams};

/// Joint 2 of the thesis's arm (Table 6.1): (m_p2 + m_2/3) l2² = (0.51 + 0.072/3) · 0.157².
const M2: f64 = 0.013_162;
/// 7.3.1's boundary gains: 10000 and 80 controller units at 0.135 N·m each.
const KP: f64 = 1350.0;
const KD: f64 = 10.8;

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

/// e^{AT} and ∫e^{As}ds·b by a 60-term Taylor series of the augmented 3×3 matrix (an
/// independent route to the same ZOH pair).
fn zoh_by_series(m: f64, b: f64, t: f64) -> ([[f64; 2]; 2], [f64; 2]) {
    let a = [[0.0, 1.0, 0.0], [0.0, -b / m, 1.0 / m], [0.0, 0.0, 0.0]];
    let mut term = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    let mut sum = term;
    for n in 1..60 {
        let mut next = [[0.0; 3]; 3];
        for i in 0..3 {
            for j in 0..3 {
                for k in 0..3 {
                    next[i][j] += term[i][k] * a[k][j] * t / n as f64;
                }
            }
        }
        term = next;
        for i in 0..3 {
            for j in 0..3 {
                sum[i][j] += term[i][j];
            }
        }
    }
    ([[sum[0][0], sum[0][1]], [sum[1][0], sum[1][1]]], [sum[0][2], sum[1][2]])
}

#[test]
fn zoh_matches_the_series_and_the_double_integrator() {
    for &(m, b, t) in &[(0.0132, 0.0, 625e-6), (0.0132, 1.86, 625e-6), (0.023, 1.86, 5e-3), (1.5, 40.0, 1e-3), (0.0132, 1e-9, 1e-3), (0.0132, 0.2, 1e-3)] {
        let (phi, gamma) = plant::zoh(m, b, t);
        let (phi_s, gamma_s) = zoh_by_series(m, b, t);
        for i in 0..2 {
            for j in 0..2 {
                assert!(close(phi[i][j], phi_s[i][j], 1e-13 * (1.0 + phi_s[i][j].abs())), "Φ[{i}][{j}] at B = {b}: {} vs {}", phi[i][j], phi_s[i][j]);
            }
            assert!(close(gamma[i], gamma_s[i], 1e-12 * gamma_s[i].abs()), "Γ[{i}] at B = {b}: {} vs {}", gamma[i], gamma_s[i]);
        }
    }
    let (phi, gamma) = plant::zoh(0.5, 0.0, 0.01);
    assert_eq!(phi, [[1.0, 0.01], [0.0, 1.0]]);
    assert!(close(gamma[0], 0.01 * 0.01 / 1.0, 1e-18) && close(gamma[1], 0.02, 1e-18));
    // φ₂'s series and closed form meet at the switch-over.
    let x: f64 = 0.01 - 1e-15;
    assert!(close(plant::phi2(x), (x + (-x).exp_m1()) / (x * x), 1e-13));
}

#[test]
fn state_matrix_shapes() {
    let p = LoopParams::new(M2, 0.0, KP, KD, 625e-6);
    assert_eq!(closed_loop_matrix(&p).unwrap().nrows(), 4);
    assert_eq!(closed_loop_matrix(&p.with_delay(0)).unwrap().nrows(), 3);
    assert_eq!(closed_loop_matrix(&p.with_delay(3).with_velocity_filter(Some(150.0))).unwrap().ncols(), 7);
    assert_eq!(eigenvalues(&p).unwrap().len(), 4);
}

/// K_d = 0, B = 0, no delay: the sampled spring-mass is unstable. A_cl on [θ, θ̇] is
/// [[1 − g/2, T], [−K_p T/M, 1]] with g = K_p T²/M (θ_{k−1} is not used: eigenvalue 0), whose
/// determinant 1 + g/2 is the squared modulus of its complex pair (0 < g < 16):
/// ρ = √(1 + K_p T²/2M) > 1. Without any gain it is marginal: a double eigenvalue at 1.
#[test]
fn proportional_only_is_unstable_in_closed_form() {
    for &(kp, t) in &[(1350.0, 625e-6), (1350.0, 5e-3), (10.0, 1e-3), (0.1, 1e-4)] {
        let p = LoopParams::new(M2, 0.0, kp, 0.0, t).with_delay(0);
        let g = kp * t * t / M2;
        assert!(g < 16.0);
        let want = (1.0 + g / 2.0).sqrt();
        let got = spectral_radius(&p);
        assert!(close(got, want, 1e-12 * want), "Kp {kp}, T {t}: {got} vs {want}");
        assert!(!is_stable(&p));
        // The DSP's delay makes it worse still.
        assert!(spectral_radius(&p.with_delay(1)) > got);
    }
    let free = LoopParams::new(M2, 0.0, 0.0, 0.0, 1e-3).with_delay(0);
    assert!(close(spectral_radius(&free), 1.0, 1e-7));
    assert!(!is_stable(&free));
}

/// As Ts2 → 0 the sampled loop tends to the continuous one: ρ ≈ e^{Re(s) T} with s the
/// slowest closed-loop pole of M s² + (B + K_d) s + K_p.
#[test]
fn small_period_tends_to_the_continuous_poles() {
    for &(b, kp, kd) in &[(0.0, KP, KD), (1.86, 200.0, 1.0), (0.0, 50.0, 0.2)] {
        let c = b + kd;
        let disc = c * c - 4.0 * M2 * kp;
        let re = if disc >= 0.0 { (-c + disc.sqrt()) / (2.0 * M2) } else { -c / (2.0 * M2) };
        for &t in &[1e-5, 2e-6] {
            let rho = spectral_radius(&LoopParams::new(M2, b, kp, kd, t));
            let want = (re * t).exp();
            // 1 − ρ to within a few per cent (the delay and the difference add O(T) to it).
            assert!(close(1.0 - rho, 1.0 - want, 0.05 * (1.0 - want)), "B {b} Kp {kp} Kd {kd} T {t}: ρ {rho} vs {want}");
        }
    }
}

#[test]
fn stability_is_lost_as_ts2_grows() {
    for &(m, b, kp, kd) in &[(M2, 0.0, KP, KD), (0.023, 1.86, 1350.0, 2.0), (0.05, 0.0, 200.0, 5.0)] {
        let base = LoopParams::new(m, b, kp, kd, 1.0);
        let ts: Vec<f64> = (1..=200).map(|i| i as f64 * 50e-6).collect(); // 50 µs … 10 ms
        let rho: Vec<f64> = ts.iter().map(|&t| spectral_radius(&LoopParams { ts2: t, ..base })).collect();
        assert!(rho[0] < 1.0, "stable at 50 µs ({})", rho[0]);
        let first_unstable = rho.iter().position(|&r| r >= 1.0).expect("unstable somewhere below 10 ms");
        assert!(rho[first_unstable..].iter().all(|&r| r >= 1.0), "stays unstable beyond {} s", ts[first_unstable]);
        let t_max = max_stable_ts2(&base, 10e-3, 200).unwrap().unwrap();
        assert!(t_max > ts[first_unstable - 1] - 1e-12 && t_max < ts[first_unstable]);
        assert!(close(spectral_radius(&LoopParams { ts2: t_max, ..base }), 1.0, 1e-6));
    }
}

/// Runs the time-domain loop and checks it against the spectral radius.
fn check_against_simulation(p: &LoopParams) {
    let rho = spectral_radius(p);
    // A perturbed state that excites every mode: θ, θ̇, θ_{k−1}, (w), queued torques.
    let mut z0 = vec![1e-3, 0.3];
    z0.extend((0..p.velocity_window_samples).map(|i| -2e-3 + 7e-4 * i as f64));
    if p.velocity_filter_hz.is_some() {
        z0.push(-0.2);
    }
    z0.extend((0..p.queue_len()).map(|i| 0.05 * (i as f64 + 1.0)));
    let traj = simulate::run_from(p, &z0, 2000, 20).unwrap();
    let g = traj.growth_per_sample();
    assert!(close(g, rho, 5e-4 * rho.max(0.05)), "{p:?}: simulated growth {g} vs spectral radius {rho}");
    if (rho - 1.0).abs() > 5e-3 {
        assert_eq!(traj.final_ratio() < 1.0, rho < 1.0, "{p:?}: decays {} vs ρ {rho}", traj.final_ratio());
    }
}

#[test]
fn agrees_with_the_time_domain_simulation() {
    let mut checked = 0;
    for &b in &[0.0, 1.86] {
        for &ts2 in &[250e-6, 625e-6, 1e-3, 2e-3, 5e-3] {
            for &kp in &[100.0, KP] {
                for &kd in &[2.7, KD] {
                    for &(delay, filter) in &[(1usize, None), (0, None), (1, Some(150.0)), (2, Some(400.0))] {
                        let p = LoopParams::new(M2, b, kp, kd, ts2).with_delay(delay).with_velocity_filter(filter);
                        check_against_simulation(&p);
                        checked += 1;
                    }
                }
            }
        }
    }
    assert_eq!(checked, 160);
}

/// A velocity difference over N samples (knee-dsp's velocity window: 6 samples at 100 µs for
/// its 625 µs default): the matrix against the time-domain loop.
#[test]
fn velocity_window_agrees_with_the_time_domain_simulation() {
    for &win in &[2usize, 3, 6] {
        for &(ts2, delay, filter) in &[(100e-6, 0.0, Some(150.0)), (625e-6, 0.5, None), (100e-6, 1.0, Some(400.0))] {
            let p = LoopParams::new(M2, 0.0, KP, KD, ts2).with_delay_ticks(delay).with_velocity_filter(filter).with_velocity_window(win);
            assert_eq!(p.state_len(), 2 + win + usize::from(filter.is_some()) + p.queue_len());
            check_against_simulation(&p);
        }
    }
    // One sample is the backward difference; a window outside 1 ..= 63 is refused by name.
    let p = LoopParams::new(M2, 0.0, KP, KD, 625e-6);
    assert_eq!(spectral_radius(&p.with_velocity_window(1)), spectral_radius(&p));
    assert!(p.with_velocity_window(0).validate().unwrap_err().0.starts_with("velocity_window_samples"));
    assert!(p.with_velocity_window(64).validate().is_err());
}

/// A fractional delay (the part of a tick the computation takes before the DAC): the matrix
/// against the time-domain loop, whose switch falls on a sub-step (20 per sample: fractions
/// in twentieths are exact).
#[test]
fn fractional_delay_agrees_with_the_time_domain_simulation() {
    for &b in &[0.0, 1.86] {
        for &ts2 in &[625e-6, 2e-3, 5e-3] {
            for &delay in &[0.25, 0.5, 0.95, 1.5] {
                for &filter in &[None, Some(150.0)] {
                    check_against_simulation(&LoopParams::new(M2, b, KP, KD, ts2).with_delay_ticks(delay).with_velocity_filter(filter));
                }
            }
        }
    }
}

/// The fraction's ends: ρ is continuous in the delay, from the instant law (0) to the DSP's
/// whole tick (1), and grows with it at Fig. 6.10's Ts2 = 2 ms.
#[test]
fn fractional_delay_joins_the_whole_delays() {
    let p = LoopParams::new(M2, 0.0, KP, KD, 2e-3);
    let at = |d: f64| spectral_radius(&p.with_delay_ticks(d));
    assert!(close(at(1e-9), spectral_radius(&p.with_delay(0)), 1e-6), "{} vs {}", at(1e-9), spectral_radius(&p.with_delay(0)));
    assert!(close(at(1.0 - 1e-9), spectral_radius(&p.with_delay(1)), 1e-6));
    assert!(close(at(1.0), spectral_radius(&p.with_delay(1)), 1e-12));
    let rhos: Vec<f64> = (0..=10).map(|i| at(i as f64 / 10.0)).collect();
    assert!(rhos.windows(2).all(|w| w[1] > w[0]), "{rhos:?}");
    assert!(p.with_delay_ticks(-0.5).validate().is_err() && p.with_delay_ticks(f64::NAN).validate().is_err());
}

/// Fig. 6.11's message: with the thesis's arm, Ts2 = 0.625 ms is stable and Ts2 = 5 ms is
/// not (joint 2, the boundary gains of 7.3.1, the DSP's one-sample delay).
#[test]
fn fig_6_11_joint_2() {
    let p = |ts2: f64| LoopParams::new(M2, 0.0, KP, KD, ts2);
    let fast = spectral_radius(&p(625e-6));
    let fig_6_10 = spectral_radius(&p(2e-3));
    let slow = spectral_radius(&p(5e-3));
    let t_max = max_stable_ts2(&p(1.0), 10e-3, 400).unwrap().unwrap();
    let t_max_filtered = max_stable_ts2(&p(1.0).with_velocity_filter(Some(150.0)), 10e-3, 400).unwrap().unwrap();
    let t_max_no_delay = max_stable_ts2(&p(1.0).with_delay(0), 10e-3, 400).unwrap().unwrap();
    println!("joint 2 (M = {M2} kg·m², Kp = {KP}, Kd = {KD}): ρ(0.625 ms) = {fast:.5}, ρ(2 ms) = {fig_6_10:.4}, ρ(5 ms) = {slow:.4}");
    println!(
        "stable up to Ts2 = {:.4} ms (one-sample delay), {:.4} ms with the 150 Hz filter, {:.4} ms without delay",
        t_max * 1e3,
        t_max_filtered * 1e3,
        t_max_no_delay * 1e3
    );
    assert!(fast < 1.0, "0.625 ms must be stable: ρ = {fast}");
    assert!(slow > 1.0, "5 ms must be unstable: ρ = {slow}");
    // Beyond the thesis's claim, this model's: with these gains the DSP's loop (difference +
    // one-sample delay) is already unstable at Fig. 6.4's 1 ms and Fig. 6.10's 2 ms, which the
    // thesis shows stable; without the delay it holds to 1.92 ms. (Fig. 6.3's simulation gains
    // are given only as a figure; 7.3.1's are used here.) With the 150 Hz filter and the delay
    // the limit falls to 0.668 ms, 7 % above 625 µs. knee-ctl's simulated rig applies the
    // torque within the tick (d = 0): with its 150 Hz filter that loop holds to 1.77 ms.
    assert!(fig_6_10 > 1.0 && spectral_radius(&p(1e-3)) > 1.0);
    assert!(t_max_no_delay > 1.9e-3 && t_max_no_delay < 1.95e-3);
    assert!(t_max_filtered > 625e-6 && t_max_filtered < 0.7e-3);
    let knee_ctl = max_stable_ts2(&p(1.0).with_delay(0).with_velocity_filter(Some(150.0)), 10e-3, 400).unwrap().unwrap();
    assert!(knee_ctl > 1.75e-3 && knee_ctl < 1.8e-3, "{knee_ctl}");
    check_against_simulation(&p(625e-6));
    check_against_simulation(&p(5e-3));
}

#[test]
fn map_is_the_radius_over_the_grid() {
    let ts = [625e-6, 2e-3, 5e-3];
    let kp = [0.0, 500.0, KP];
    let kd = [1.0, KD];
    let dsp = LoopParams::new(M2, 0.0, 0.0, 0.0, 1.0); // one sample of delay, no velocity filter
    let m = map_with(&dsp, &ts, &kp, &kd, false).unwrap();
    assert_eq!((m.len(), m[0].len(), m[0][0].len()), (3, 3, 2));
    for (i, &t) in ts.iter().enumerate() {
        for (j, &p) in kp.iter().enumerate() {
            for (l, &d) in kd.iter().enumerate() {
                assert_eq!(m[i][j][l], spectral_radius(&LoopParams::new(M2, 0.0, p, d, t)));
            }
        }
    }
    let bad = map_with(&dsp, &[-1e-3, 1e-3], &[KP], &[KD], false).unwrap();
    assert!(bad[0][0][0].is_nan() && bad[1][0][0].is_finite());
    let err = map_with(&dsp, &[1e-3, f64::NAN], &[KP], &[KD], true).unwrap_err();
    assert!(err.0.contains("ts2"), "{err}");
    assert!(map_with(&LoopParams::new(-1.0, 0.0, 0.0, 0.0, 1.0), &[1e-3], &[KP], &[KD], true).unwrap_err().0.contains("inertia"));
    let filtered = map_with(&LoopParams::new(M2, 0.0, 0.0, 0.0, 1.0).with_velocity_filter(Some(150.0)), &ts, &kp, &kd, true).unwrap();
    assert_ne!(filtered, m);
    // Flattened row-major, as the binding hands it to numpy.
    let flat = map_flat(&dsp, &ts, &kp, &kd).unwrap();
    assert_eq!(flat.len(), 3 * 3 * 2);
    assert_eq!(flat[(2 * 3 + 1) * 2 + 1], m[2][1][1]);
    assert!(map_flat(&dsp, &[1e-3, f64::NAN], &[KP], &[KD]).is_err(), "strict: an invalid point is an error");
}

#[test]
fn invalid_parameters_are_named() {
    let ok = LoopParams::new(M2, 0.0, KP, KD, 1e-3);
    for (p, name) in [
        (LoopParams { inertia: 0.0, ..ok }, "inertia"),
        (LoopParams { viscous: -1.0, ..ok }, "viscous"),
        (LoopParams { kp: f64::INFINITY, ..ok }, "kp"),
        (LoopParams { kd: -0.1, ..ok }, "kd"),
        (LoopParams { ts2: 0.0, ..ok }, "ts2"),
        (ok.with_velocity_filter(Some(0.0)), "velocity_filter_hz"),
        (ok.with_delay(65), "delay_samples"),
    ] {
        assert!(p.validate().unwrap_err().0.starts_with(name), "{name}");
        assert!(spectral_radius(&p).is_nan() && !is_stable(&p));
    }
}

/// The numpy reference (`knee_ctl/tools/stability_reference.py`, `spectral_radius`) at four points,
/// printed with repr(): the two implementations build the same matrix (the eigenvalue
/// solvers, LAPACK and faer, differ in the last digits: 1e-11 at the 6×6 point).
#[test]
fn agrees_with_the_python_reference() {
    for &(m, b, kp, kd, ts2, delay, filter, python) in &[
        (0.013162, 0.0, 1350.0, 10.8, 625e-6, 1usize, None, 0.9164768064460752),
        (0.013162, 1.86, 100.0, 2.7, 2e-3, 0, None, 0.9543522986900339),
        (0.032023, 0.0, 1350.0, 13.5, 625e-6, 1, Some(150.0), 0.9329164207701437),
        (0.013162, 0.0, 1350.0, 10.8, 5e-3, 2, Some(400.0), 1.964337817921527),
    ] {
        let r = spectral_radius(&LoopParams::new(m, b, kp, kd, ts2).with_delay(delay).with_velocity_filter(filter));
        assert!(close(r, python, 1e-9 * python), "{r} vs numpy {python}");
    }
}
