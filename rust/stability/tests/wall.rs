//! The wall along its normal (`knee_stability::wall`): the sampled spring-damper's closed-form
//! stability boundary, the growth of ρ with the stiffness, and the stiffness search.

use knee_stability::wall::{NormalAxis, Sampling, StiffnessLimit, WallLoop};
use knee_stability::{simulate, spectral_radius};

fn axis(mass_kg: f64) -> NormalAxis {
    NormalAxis { mass_kg, viscous_n_s_per_m: 0.0, strategy_stiffness_n_per_m: 0.0, strategy_damping_n_s_per_m: 0.0 }
}

fn instant(ts2_s: f64) -> Sampling {
    Sampling { ts2_s, delay_ticks: 0.0, velocity_filter_hz: None, velocity_window_samples: 1 }
}

/// A mass m under f_k = −k x_k − b (x_k − x_{k−1})/T, held over each period (no delay, no
/// filter). With the double integrator's ZOH pulse transfer T²(z + 1)/(2m(z − 1)²) the
/// characteristic polynomial is z³ + (a + c − 2) z² + (1 + a) z − c, a = kT²/2m, c = bT/2m.
/// Jury's conditions: P(1) = 2a > 0, −P(−1) = 4 > 0, |c| < 1 and 1 − c² > (1 − c)² + a(1 + c),
/// so the stiffness is bounded by k_max = (2b/T)(1 − c)/(1 + c) (→ 2b/T for light damping,
/// the b > kT/2 of a sampled wall).
fn k_max_closed_form(m: f64, b: f64, t: f64) -> f64 {
    let c = b * t / (2.0 * m);
    2.0 * b / t * (1.0 - c) / (1.0 + c)
}

#[test]
fn zero_delay_boundary_is_the_closed_form() {
    for &(m, b, t) in &[(1.0, 200.0, 625e-6), (0.45, 200.0, 625e-6), (0.45, 50.0, 100e-6), (2.0, 1000.0, 1e-3), (0.3, 20.0, 2e-3)] {
        let wall = WallLoop { axis: axis(m), sampling: instant(t) };
        let want = k_max_closed_form(m, b, t);
        let got = match wall.max_stable_stiffness(b, 4.0 * want, 400).unwrap() {
            StiffnessLimit::Below(k) => k,
            other => panic!("m {m} b {b} T {t}: {other:?}"),
        };
        assert!((got - want).abs() < 1e-6 * want, "m {m}, b {b}, T {t}: {got} vs {want}");
        assert!(wall.spectral_radius(0.99 * want, b).unwrap() < 1.0 && wall.spectral_radius(1.01 * want, b).unwrap() > 1.0);
        // The time-domain loop shrinks per sample just inside and grows just outside.
        for (k, decays) in [(0.95 * want, true), (1.05 * want, false)] {
            let g = simulate::run(&wall.params(k, b), 1e-4, 8000, 20).unwrap().growth_per_sample();
            assert_eq!(g < 1.0, decays, "m {m}, b {b}, T {t}, k {k}: growth {g} per sample");
        }
    }
    // Beyond c = 1 (b ≥ 2m/T) no stiffness is stable.
    let heavy = WallLoop { axis: axis(0.1), sampling: instant(1e-3) };
    assert_eq!(heavy.max_stable_stiffness(250.0, 1e6, 200).unwrap(), StiffnessLimit::Nowhere);
}

/// Past the best stiffness for a damping, ρ rises with k; and a delay, a filter or a longer
/// period lowers the largest stable stiffness.
#[test]
fn rho_rises_with_the_stiffness_and_the_delay_costs_stiffness() {
    let sampling = Sampling { ts2_s: 625e-6, delay_ticks: 0.0, velocity_filter_hz: Some(150.0), velocity_window_samples: 1 };
    let wall = WallLoop { axis: axis(0.45), sampling };
    let b = 200.0;
    let StiffnessLimit::Below(k_max) = wall.max_stable_stiffness(b, 2e6, 400).unwrap() else {
        panic!()
    };
    let rho: Vec<f64> = (0..=40).map(|i| wall.spectral_radius(k_max * (0.5 + 0.05 * i as f64), b).unwrap()).collect();
    assert!(rho.windows(2).all(|w| w[1] > w[0]), "{rho:?}");
    let limit = |s: Sampling| match (WallLoop { axis: axis(0.45), sampling: s }).max_stable_stiffness(b, 2e6, 400).unwrap() {
        StiffnessLimit::Below(k) => k,
        other => panic!("{other:?}"),
    };
    let delayed = limit(Sampling { delay_ticks: 1.0, ..sampling });
    let unfiltered = limit(Sampling { velocity_filter_hz: None, ..sampling });
    let fast = limit(Sampling { ts2_s: 100e-6, velocity_window_samples: 6, ..sampling });
    assert!(delayed < k_max && k_max < unfiltered, "{delayed} {k_max} {unfiltered}");
    assert!(fast > k_max, "{fast} vs {k_max}");
}

/// The strategy's stiffness and damping along n add to the wall's; the map is the radius at
/// each grid point; bad gains are named.
#[test]
fn strategy_gains_add_and_the_map_is_the_radius() {
    let a = NormalAxis { mass_kg: 0.6, viscous_n_s_per_m: 3.0, strategy_stiffness_n_per_m: 3e4, strategy_damping_n_s_per_m: 250.0 };
    let s = Sampling { ts2_s: 625e-6, delay_ticks: 0.5, velocity_filter_hz: Some(150.0), velocity_window_samples: 1 };
    let wall = WallLoop { axis: a, sampling: s };
    let p = wall.params(2e5, 200.0);
    assert_eq!((p.kp, p.kd, p.inertia, p.viscous, p.delay_ticks()), (2.3e5, 450.0, 0.6, 3.0, 0.5));
    assert_eq!(wall.spectral_radius(2e5, 200.0).unwrap(), spectral_radius(&p));
    // With the strategy's stiffness, k = 0 is stable (no free integrator).
    assert!(wall.spectral_radius(0.0, 0.0).unwrap() < 1.0);
    let (ks, bs) = ([0.0, 1e5, 4e5], [50.0, 200.0]);
    let m = wall.map_flat(&ks, &bs).unwrap();
    assert_eq!(m.len(), 6);
    assert_eq!(m[2 * 2 + 1], wall.spectral_radius(4e5, 200.0).unwrap());
    assert!(wall.spectral_radius(-1.0, 0.0).unwrap_err().0.starts_with("stiffness_n_per_m"));
    assert!(wall.spectral_radius(0.0, f64::NAN).unwrap_err().0.starts_with("damping_n_s_per_m"));
    assert!(wall.map_flat(&[f64::INFINITY], &[1.0]).unwrap_err().0.contains("grid point"));
    assert!(WallLoop { axis: axis(0.0), sampling: s }.spectral_radius(1.0, 1.0).unwrap_err().0.starts_with("inertia"));
}
