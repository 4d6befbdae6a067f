//! DSMC of the homogeneous Enskog equation against exact limits, van Noije–Ernst and the
//! first Sonine theory.

use granmix::dsmc::{self, DsmcParams};
use granmix::protocol::driven::Mode;
use granmix::theory::{solve, Approx, Driving, Kinetic};

mod common;

fn params(n: usize, collisions: f64, seed: u64) -> DsmcParams {
    DsmcParams {
        particles: n,
        collisions,
        warmup: 10.0,
        samples: 400,
        seed,
        ..Default::default()
    }
}

fn binary(m: f64, phi: f64, alpha: f64) -> Kinetic {
    Kinetic::new(vec![m, 1.0], vec![1.0, 1.0], &[0.5, 0.5], phi, vec![alpha; 4])
}

#[test]
fn identical_species_have_equal_temperatures() {
    let r = dsmc::run(&binary(1.0, 0.1, 0.7), Mode::Hcs, &params(20_000, 50.0, 1)).unwrap();
    assert!(
        (r.gamma - 1.0).abs() < 3.0 * r.gamma_sem,
        "γ = {} ± {}",
        r.gamma,
        r.gamma_sem
    );
}

#[test]
fn elastic_collisions_give_maxwellians_at_equal_temperatures() {
    // Energy exchange between unlike masses is slow (γ fluctuations decorrelate over several
    // collisions per particle), so the run is long for its block errors to be reliable.
    let r = dsmc::run(&binary(4.0, 0.0, 1.0), Mode::Hcs, &params(10_000, 200.0, 2)).unwrap();
    assert!(
        (r.gamma - 1.0).abs() < 3.0 * r.gamma_sem,
        "γ = {} ± {}",
        r.gamma,
        r.gamma_sem
    );
    for i in 0..2 {
        assert!(r.c[i].abs() < 3.0 * r.c_sem[i], "c_{i} = {} ± {}", r.c[i], r.c_sem[i]);
    }
}

#[test]
fn one_component_sonine_coefficients_match_van_noije_and_ernst() {
    // c = 2a₂ (DHGD02 normalisation). Tolerance: 3 standard errors plus the error of the first
    // Sonine formula itself, |Δc| ≤ 0.004 at α = 0.8: the second Sonine approximation and DSMC
    // move a₂ by less than 0.002 there (Brilliantov and Pöschel, Europhys. Lett. 74, 424 (2006),
    // Fig. 1; Montanero and Santos, Granular Matter 2, 53 (2000)).
    let a: f64 = 0.8;
    let hcs = 32.0 * (1.0 - a) * (1.0 - 2.0 * a * a) / (81.0 - 17.0 * a + 30.0 * a * a * (1.0 - a));
    let wn = 32.0 * (1.0 - a) * (1.0 - 2.0 * a * a) / (241.0 - 177.0 * a + 30.0 * a * a * (1.0 - a));
    let k = Kinetic::new(vec![1.0], vec![1.0], &[1.0], 0.0, vec![a]);
    for (mode, expected) in [(Mode::Hcs, hcs), (Mode::Stochastic, wn)] {
        let r = dsmc::run(&k, mode, &params(40_000, 80.0, 3)).unwrap();
        let tol = 3.0 * r.c_sem[0] + 0.004;
        assert!(
            (r.c[0] - expected).abs() < tol,
            "{mode:?}: c = {} ± {}, vNE {expected}",
            r.c[0],
            r.c_sem[0]
        );
        assert!(r.c_sem[0] < 0.003, "{mode:?}: too noisy to test ({})", r.c_sem[0]);
    }
}

#[test]
fn mixture_gamma_agrees_with_the_sonine_theory_within_one_percent() {
    // Montanero and Garzó (2002) report agreement at this level; statistical error here ~0.1 %.
    for mode in [Mode::Hcs, Mode::Stochastic] {
        for m in [2.0, 8.0] {
            for phi in [0.0, 0.2] {
                let k = binary(m, phi, 0.8);
                let r = dsmc::run(&k, mode, &params(20_000, 60.0, 4)).unwrap();
                let d = if mode == Mode::Hcs {
                    Driving::Hcs
                } else {
                    Driving::Stochastic
                };
                let th = solve(&k, d, Approx::Sonine).unwrap().gamma;
                assert!(
                    (r.gamma / th - 1.0).abs() < 0.01,
                    "{mode:?} m {m} φ {phi}: DSMC {} ± {}, theory {th}",
                    r.gamma,
                    r.gamma_sem
                );
                assert!(r.gamma_sem < 0.003 * th);
            }
        }
    }
}

#[test]
fn the_default_time_step_error_is_below_the_statistical_error() {
    // γ with the default Δt (0.05 mean free times) and with Δt/5 agree within 3 combined
    // standard errors, at the large mass ratio where γ is most sensitive.
    let k = binary(8.0, 0.0, 0.8);
    let a = dsmc::run(&k, Mode::Hcs, &params(40_000, 60.0, 5)).unwrap();
    let b = dsmc::run(
        &k,
        Mode::Hcs,
        &DsmcParams {
            dt: 0.01,
            ..params(40_000, 60.0, 6)
        },
    )
    .unwrap();
    let se = (a.gamma_sem.powi(2) + b.gamma_sem.powi(2)).sqrt();
    assert!(
        (a.gamma - b.gamma).abs() < 3.0 * se,
        "Δt 0.05: {} ± {}, Δt 0.01: {} ± {}",
        a.gamma,
        a.gamma_sem,
        b.gamma,
        b.gamma_sem
    );
}

#[test]
fn many_species_states_the_relaxation_stalled_on_are_solved_at_the_enskog_state() {
    // The solver's root must be the state the kinetic equation itself relaxes to. Tolerance:
    // 4 standard errors plus 5 %, the first Sonine approximation's largest error against DSMC
    // over 77 random states with |c_i| up to 1.4 (docs/THEORY.md; here 0.2 % and 1.3 %, with
    // |c_i| ≤ 0.54); another root of the balance would be off by far more.
    for (name, k, d) in common::stalled_states().into_iter().take(2) {
        let mode = if d == Driving::Hcs { Mode::Hcs } else { Mode::Stochastic };
        let st = solve(&k, d, Approx::Sonine).unwrap();
        let r = dsmc::run(&k, mode, &params(20_000, 50.0, 3)).unwrap();
        for i in 0..2 {
            let (t, m, e) = (
                st.temperature_ratios[i],
                r.temperature_ratios[i],
                r.temperature_ratios_sem[i],
            );
            assert!(
                (t - m).abs() < 4.0 * e + 0.05 * m,
                "{name} T{}/T3: Sonine {t}, DSMC {m} ± {e}",
                i + 1
            );
        }
    }
}

#[test]
fn white_noise_runs_where_the_first_sonine_approximation_has_no_state_and_gamma_does_not_depend_on_the_noise() {
    // A light, large, numerous species 1 (m1/m2 = 2.77e-3, σ1/σ2 = 2.84, x_1 = 0.95, φ = 0.23,
    // α11 0.18, α12 0.40, α22 0.58): the first Sonine white-noise balance has no root (DSMC
    // measures c_1 ≈ 3.4), the Maxwellian one has. DSMC took its noise from the Sonine state
    // and refused this one; it now takes it from the Maxwellian estimate.
    let k = Kinetic::new(
        vec![2.77e-3, 1.0],
        vec![2.84, 1.0],
        &[0.95, 0.05],
        0.23,
        vec![0.18, 0.40, 0.40, 0.58],
    );
    assert!(solve(&k, Driving::Stochastic, Approx::Sonine).is_err());
    let run = |noise: Option<f64>, dt: f64, seed: u64| {
        let p = DsmcParams {
            noise,
            dt,
            warmup: 40.0,
            ..params(10_000, 60.0, seed)
        };
        dsmc::run(&k, Mode::Stochastic, &p).unwrap()
    };
    let a = run(None, 0.05, 6);
    assert!(a.gamma_sonine.is_none() && a.c_sonine.is_none());
    assert!(
        a.c[0] > 1.0,
        "c_1 = {}: the Sonine expansion in c_i should fail here",
        a.c[0]
    );
    // The noise fixes only the temperature: with collision rates ∝ √T the white-noise steady
    // state scales as T ∝ D^(2/3) at a fixed distribution. Eight times the noise at half the
    // time step (the same step in mean free times at four times the temperature) must give
    // the same γ and c_1, within 4 block standard errors of their difference: over six seeds
    // these runs spread 1.25 (γ) and 1.4 (c_1) times their block errors, so ~3 true standard
    // errors. c_2, of the heavy 5 %, is left out: it spread 3.8 times its block errors (its
    // speeds change by ~m1/m2 a collision, and decorrelate over longer than the blocks).
    let b = run(Some(8.0 * a.noise.unwrap()), 0.025, 7);
    let apart = |x: f64, y: f64, ex: f64, ey: f64| (x - y).abs() / (ex * ex + ey * ey).sqrt();
    let g = apart(a.gamma, b.gamma, a.gamma_sem, b.gamma_sem);
    assert!(
        g < 4.0,
        "γ {} ± {} against {} ± {}",
        a.gamma,
        a.gamma_sem,
        b.gamma,
        b.gamma_sem
    );
    let c = apart(a.c[0], b.c[0], a.c_sem[0], b.c_sem[0]);
    assert!(
        c < 4.0,
        "c_1 {} ± {} against {} ± {}",
        a.c[0],
        a.c_sem[0],
        b.c[0],
        b.c_sem[0]
    );
}
