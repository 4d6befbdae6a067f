//! The kinetic theory against exact limits, published one-component results, and a Monte Carlo
//! evaluation of the collision integrals from their definition.

use granmix::theory::moments::moments;
use granmix::theory::{solve, Approx, Driving, Kinetic};
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, StandardNormal};
use rand_xoshiro::Xoshiro256PlusPlus;
use std::f64::consts::PI;

mod common;

fn binary(mass_ratio: f64, size_ratio: f64, x1: f64, phi: f64, alpha: f64) -> Kinetic {
    Kinetic::new(
        vec![mass_ratio, 1.0],
        vec![size_ratio, 1.0],
        &[x1, 1.0 - x1],
        phi,
        vec![alpha; 4],
    )
}

const DRIVINGS: [Driving; 3] = [Driving::Hcs, Driving::Gaussian, Driving::Stochastic];

#[test]
fn identical_species_have_equal_temperatures() {
    for &alpha in &[0.2, 0.6, 0.9, 1.0] {
        for &phi in &[0.0, 0.1, 0.4] {
            for &x1 in &[0.05, 0.5, 0.9] {
                for d in DRIVINGS {
                    let st = solve(&binary(1.0, 1.0, x1, phi, alpha), d, Approx::Sonine).unwrap();
                    assert!(
                        (st.gamma - 1.0).abs() < 1e-10,
                        "α {alpha} φ {phi} x1 {x1} {d:?}: γ = {}",
                        st.gamma
                    );
                    assert!((st.c[0] - st.c[1]).abs() < 1e-10);
                }
            }
        }
    }
}

#[test]
fn elastic_collisions_give_equipartition_and_maxwellians() {
    for &(m, s) in &[(8.0, 1.0), (0.1, 3.0), (50.0, 0.25)] {
        let st = solve(&binary(m, s, 0.4, 0.3, 1.0), Driving::Hcs, Approx::Sonine).unwrap();
        assert!((st.gamma - 1.0).abs() < 1e-10, "γ = {}", st.gamma);
        assert!(st.c.iter().all(|c| c.abs() < 1e-10), "c = {:?}", st.c);
        assert!(st.zeta_star.abs() < 1e-12);
    }
}

/// van Noije and Ernst, Granular Matter 1, 57 (1998), in the paper's normalisation c = 2a₂.
fn vne_hcs(a: f64) -> f64 {
    32.0 * (1.0 - a) * (1.0 - 2.0 * a * a) / (81.0 - 17.0 * a + 30.0 * a * a * (1.0 - a))
}
fn vne_white_noise(a: f64) -> f64 {
    32.0 * (1.0 - a) * (1.0 - 2.0 * a * a) / (241.0 - 177.0 * a + 30.0 * a * a * (1.0 - a))
}

#[test]
fn one_component_limits_of_van_noije_and_ernst() {
    for &alpha in &[0.2, 0.5, 0.8, 0.95] {
        for &phi in &[0.0, 0.25] {
            let k = Kinetic::new(vec![1.0], vec![1.0], &[1.0], phi, vec![alpha]);
            let hcs = solve(&k, Driving::Hcs, Approx::Sonine).unwrap();
            // The same linearisation as theirs: equal up to round-off.
            assert!((hcs.c[0] - vne_hcs(alpha)).abs() < 1e-12, "α {alpha}: c = {}", hcs.c[0]);
            let wn = solve(&k, Driving::Stochastic, Approx::Sonine).unwrap();
            assert!(
                (wn.c[0] - vne_white_noise(alpha)).abs() < 1e-12,
                "α {alpha}: c = {}",
                wn.c[0]
            );
            // Cooling rate ζ = ζ_M (1 + 3c/32), ζ_M = (4√π/3) n σ² χ (1−α²) √(T/m).
            let chi = k.chi[0];
            let zeta_m = 4.0 * PI.sqrt() / 3.0 * k.n[0] * chi * (1.0 - alpha * alpha);
            let zeta = zeta_m * (1.0 + 3.0 * hcs.c[0] / 32.0);
            // ζ* = ζ/(n v0 σ²) with v0 = √(4T/m) = 2 for m = T = 1.
            let got = hcs.zeta_star * k.n[0] * 2.0;
            assert!(
                (got - zeta).abs() < 1e-12 * zeta,
                "α {alpha}: ζ = {got}, expected {zeta}"
            );
        }
    }
}

#[test]
fn relabelling_the_species_inverts_gamma() {
    for d in DRIVINGS {
        let a = solve(&binary(4.0, 2.0, 0.3, 0.2, 0.7), d, Approx::Sonine).unwrap();
        let b = Kinetic::new(vec![1.0, 4.0], vec![1.0, 2.0], &[0.7, 0.3], 0.2, vec![0.7; 4]);
        let b = solve(&b, d, Approx::Sonine).unwrap();
        assert!(
            (a.gamma * b.gamma - 1.0).abs() < 1e-10,
            "{d:?}: {} × {}",
            a.gamma,
            b.gamma
        );
    }
}

#[test]
fn extreme_mass_ratios_reach_the_heavy_particle_limit() {
    // As m1/m2 → ∞ at fixed x, φ, α, γ m2/m1 and the c_i tend to limits, with corrections
    // ∝ m2/m1 (γ m2/m1 moved by 1.1e-5 from 1e6 to 1e8 with white noise and by 1.1e-7 from
    // 1e8 to 1e10, by 2e-7 and 2e-9 in the HCS), so below 1.2e-9 from 1e10 on. A scan that
    // stopped at γ = 1.6e5 found no root from m1/m2 ~ 1e6 on, and from 1e10 on one where the
    // moments had lost their digits (γ = 3.6e-4 at 1e10, with c_1 = 0). The relabelled
    // mixture (m1/m2 = 1e-k, species swapped) must give 1/γ.
    for d in [Driving::Hcs, Driving::Stochastic] {
        let limit = |m: f64| solve(&binary(m, 1.0, 0.5, 0.1, 0.9), d, Approx::Sonine).unwrap();
        let reference = limit(1e10);
        for k in [12, 14, 30, 45] {
            let m = 10f64.powi(k);
            let st = limit(m);
            let scaled = st.gamma / m;
            assert!(
                (scaled / (reference.gamma / 1e10) - 1.0).abs() < 1e-8,
                "{d:?} m1/m2 = 1e{k}: γ m2/m1 = {scaled}, at 1e10 {}",
                reference.gamma / 1e10
            );
            for i in 0..2 {
                assert!(
                    (st.c[i] - reference.c[i]).abs() < 1e-7,
                    "{d:?} 1e{k}: c = {:?}, at 1e10 {:?}",
                    st.c,
                    reference.c
                );
            }
            let swapped = Kinetic::new(vec![1.0, m], vec![1.0, 1.0], &[0.5, 0.5], 0.1, vec![0.9; 4]);
            let swapped = solve(&swapped, d, Approx::Sonine).unwrap();
            assert!(
                (st.gamma * swapped.gamma - 1.0).abs() < 1e-9,
                "{d:?} 1e{k}: {} × {}",
                st.gamma,
                swapped.gamma
            );
        }
    }
}

#[test]
fn the_state_depends_on_the_mass_ratios_alone() {
    // Masses given in any unit (m1 = 8e60, m2 = 1e60 is m1/m2 = 8). The moments' powers of
    // m_i/(2T_i) leave the range of doubles for masses far from 1: without the rescaling in
    // `solve`, m1 = 1e60, m2 = 1 gave c_1 = −1.68 for −0.025, and before the fifty-fourth
    // session the state below had no solution in units of 1e60.
    for d in DRIVINGS {
        let state = |unit: f64| {
            let k = Kinetic::new(vec![8.0 * unit, unit], vec![2.0, 1.0], &[0.3, 0.7], 0.2, vec![0.7; 4]);
            solve(&k, d, Approx::Sonine).unwrap()
        };
        let a = state(1.0);
        for unit in [1e-100, 1e-60, 1e60, 1e100] {
            let b = state(unit);
            let close = |x: f64, y: f64| (x - y).abs() <= 1e-10 * x.abs().max(1e-3);
            assert!(
                close(a.gamma, b.gamma) && close(a.zeta_star, b.zeta_star) && (0..2).all(|i| close(a.c[i], b.c[i])),
                "{d:?} masses in units of {unit}: γ {} ζ* {} c {:?}, against {} {} {:?}",
                b.gamma,
                b.zeta_star,
                b.c,
                a.gamma,
                a.zeta_star,
                a.c
            );
        }
    }
}

#[test]
fn equal_sizes_make_gamma_independent_of_density() {
    for d in DRIVINGS {
        let g0 = solve(&binary(8.0, 1.0, 0.5, 0.0, 0.8), d, Approx::Sonine)
            .unwrap()
            .gamma;
        for &phi in &[0.1, 0.3, 0.5] {
            let g = solve(&binary(8.0, 1.0, 0.5, phi, 0.8), d, Approx::Sonine)
                .unwrap()
                .gamma;
            assert!((g - g0).abs() < 1e-10 * g0, "{d:?} φ {phi}: {g} vs {g0}");
        }
        // With unequal sizes it does depend on φ (the χ_ij differ).
        let a = solve(&binary(8.0, 2.0, 0.5, 0.0, 0.8), d, Approx::Sonine)
            .unwrap()
            .gamma;
        let b = solve(&binary(8.0, 2.0, 0.5, 0.3, 0.8), d, Approx::Sonine)
            .unwrap()
            .gamma;
        assert!((a - b).abs() > 1e-3);
    }
}

#[test]
fn three_species_with_two_identical_reduce_to_two() {
    for d in DRIVINGS {
        let two = Kinetic::new(
            vec![5.0, 1.0],
            vec![1.5, 1.0],
            &[0.4, 0.6],
            0.2,
            vec![0.7, 0.8, 0.8, 0.9],
        );
        let two = solve(&two, d, Approx::Sonine).unwrap();
        // Species 2 of the binary split into two identical species (weights 0.25 + 0.35).
        let alpha = vec![0.7, 0.8, 0.8, 0.8, 0.9, 0.9, 0.8, 0.9, 0.9];
        let three = Kinetic::new(vec![5.0, 1.0, 1.0], vec![1.5, 1.0, 1.0], &[0.4, 0.25, 0.35], 0.2, alpha);
        let three = solve(&three, d, Approx::Sonine).unwrap();
        assert!(
            (three.temperature_ratios[0] - two.gamma).abs() < 1e-9,
            "{d:?}: {:?} vs {}",
            three.temperature_ratios,
            two.gamma
        );
        assert!((three.temperature_ratios[1] - 1.0).abs() < 1e-9);
        assert!((three.c[1] - three.c[2]).abs() < 1e-9 && (three.c[0] - two.c[0]).abs() < 1e-9);
    }
}

#[test]
fn qualitative_statements_of_the_paper() {
    // Figs. 2 and 5: the heavier species is hotter, the more so the heavier; and (Sec. V) the
    // mass dependence is "considerably stronger in the driven state".
    let hcs = |m: f64| {
        solve(&binary(m, 1.0, 0.5, 0.0, 0.8), Driving::Hcs, Approx::Sonine)
            .unwrap()
            .gamma
    };
    let wn = |m: f64| {
        solve(&binary(m, 1.0, 0.5, 0.0, 0.8), Driving::Stochastic, Approx::Sonine)
            .unwrap()
            .gamma
    };
    assert!(1.0 < hcs(2.0) && hcs(2.0) < hcs(8.0));
    assert!(wn(8.0) - 1.0 > 1.5 * (hcs(8.0) - 1.0), "{} vs {}", wn(8.0), hcs(8.0));
}

/// Monte Carlo estimate of (I_0, I_ci, I_cj) for ψ(v) = |v|^p from the definition
/// I_ψ = (n_i n_j)⁻¹ ∫dv₁dv₂ f_i f_j ∫dσ̂ Θ(σ̂·g)(σ̂·g)[ψ(v₁') − ψ(v₁)], with
/// f = f_M [1 + c S(v)], S = (a²v⁴ − 5av² + 15/4)/4: the c-parts are Maxwellian averages
/// weighted by S(v₁) and S(v₂). Returns means and standard errors.
fn mc_moments(a: f64, b: f64, mu: f64, alpha: f64, p: i32, samples: usize, seed: u64) -> [(f64, f64); 3] {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let (sa, sb) = ((0.5 / a).sqrt(), (0.5 / b).sqrt());
    let mut acc = [[0.0f64; 2]; 3];
    let psi = |v: [f64; 3]| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).powi(p / 2);
    for _ in 0..samples {
        let mut v1 = [0.0; 3];
        let mut v2 = [0.0; 3];
        for k in 0..3 {
            let z1: f64 = StandardNormal.sample(&mut rng);
            let z2: f64 = StandardNormal.sample(&mut rng);
            v1[k] = sa * z1;
            v2[k] = sb * z2;
        }
        // σ̂ uniform on the sphere: ∫dσ̂ h = 4π E[h].
        let z: f64 = rng.gen_range(-1.0..1.0);
        let ph: f64 = rng.gen_range(0.0..2.0 * PI);
        let r = (1.0 - z * z).sqrt();
        let n = [r * ph.cos(), r * ph.sin(), z];
        let g = [v1[0] - v2[0], v1[1] - v2[1], v1[2] - v2[2]];
        let gn = n[0] * g[0] + n[1] * g[1] + n[2] * g[2];
        let x = if gn > 0.0 {
            let d = mu * (1.0 + alpha) * gn;
            let v1p = [v1[0] - d * n[0], v1[1] - d * n[1], v1[2] - d * n[2]];
            4.0 * PI * gn * (psi(v1p) - psi(v1))
        } else {
            0.0
        };
        let s = |aa: f64, v: [f64; 3]| {
            let v2 = v[0] * v[0] + v[1] * v[1] + v[2] * v[2];
            0.25 * (aa * aa * v2 * v2 - 5.0 * aa * v2 + 3.75)
        };
        let vals = [x, x * s(a, v1), x * s(b, v2)];
        for k in 0..3 {
            acc[k][0] += vals[k];
            acc[k][1] += vals[k] * vals[k];
        }
    }
    let nf = samples as f64;
    acc.map(|[s1, s2]| {
        let m = s1 / nf;
        (m, ((s2 / nf - m * m) / (nf - 1.0)).sqrt())
    })
}

#[test]
fn collision_moments_agree_with_monte_carlo() {
    // Unlike pairs with unequal temperatures: (a_i, a_j, μ_ji, α).
    // m1/m2 = 8 with T1/T2 = 2; m1/m2 = 0.3 with T1/T2 = 0.6; m1/m2 = 2.5 with T1/T2 = 1.7.
    let cases = [
        (8.0 / (2.0 * 2.0), 1.0 / 2.0, 1.0 / 9.0, 0.6),
        (0.3 / (2.0 * 0.6), 1.0 / 2.0, 1.0 / 1.3, 0.8),
        (2.5 / (2.0 * 1.7), 1.0 / 2.0, 1.0 / 3.5, 0.8),
    ];
    for (k, &(a, b, mu, alpha)) in cases.iter().enumerate() {
        let m = moments(a, b, mu, alpha);
        for (p, exact) in [(2, [m.i2_0, m.i2_ci, m.i2_cj]), (4, [m.i4_0, m.i4_ci, m.i4_cj])] {
            let mc = mc_moments(a, b, mu, alpha, p, 4_000_000, 10 + k as u64);
            for (q, ((est, se), ex)) in mc.iter().zip(exact).enumerate() {
                let z = (est - ex) / se;
                // 4 standard errors: a false alarm has probability 6e-5 per comparison.
                assert!(
                    z.abs() < 4.0,
                    "case {k}, v^{p} part {q}: MC {est} ± {se}, formula {ex} ({z:.1} σ)"
                );
            }
            // The comparison must have teeth: the leading moment resolved to better than 2 %, so an
            // error of a few percent in a formula would show.
            assert!(mc[0].1 < 0.02 * exact[0].abs(), "case {k} v^{p}: MC too noisy");
        }
    }
}

#[test]
fn solves_across_the_whole_parameter_range() {
    // Issue range: m1/m2 1e-2…1e2, σ1/σ2 1/4…4 at φ ≤ 0.5, φ1/φ2 1e-2…1e2, α 0.2…1.
    let mut n = 0;
    for &m in &[0.01, 0.3, 1.0, 7.0, 100.0] {
        for &sz in &[0.25f64, 1.0, 4.0] {
            for &pr in &[0.01, 1.0, 100.0] {
                for &phi in &[0.0, 0.25, 0.5] {
                    for &alpha in &[0.2, 0.7, 1.0] {
                        let x1 = pr / sz.powi(3);
                        let k = Kinetic::new(vec![m, 1.0], vec![sz, 1.0], &[x1, 1.0], phi, vec![alpha; 4]);
                        for d in [Driving::Hcs, Driving::Stochastic] {
                            for ap in [Approx::Sonine, Approx::Maxwell] {
                                let st = solve(&k, d, ap)
                                    .unwrap_or_else(|e| panic!("m {m} σ {sz} φ1/φ2 {pr} φ {phi} α {alpha} {d:?}: {e}"));
                                assert!(st.gamma.is_finite() && st.gamma > 0.0);
                                n += 1;
                            }
                        }
                    }
                }
            }
        }
    }
    assert_eq!(n, 5 * 3 * 3 * 3 * 3 * 4);
}

#[test]
fn many_species_are_solved_where_the_relaxation_stalls() {
    for (name, k, d) in common::stalled_states() {
        for ap in [Approx::Sonine, Approx::Maxwell] {
            let st = solve(&k, d, ap).unwrap_or_else(|e| panic!("{name} {ap:?}: {e}"));
            // The state's own condition (Eq. 2.8 or 5.3), to round-off of the Newton polish.
            let w: Vec<f64> = (0..3)
                .map(|i| match d {
                    Driving::Stochastic => st.zeta_star_species[i] * st.temperatures[i] / k.mass[i],
                    _ => st.zeta_star_species[i],
                })
                .collect();
            for i in 0..2 {
                assert!((w[i] / w[2] - 1.0).abs() < 1e-8, "{name} {ap:?}: {w:?}");
            }
        }
    }
}
