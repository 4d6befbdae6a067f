//! Driven steady states in MD: white noise, Gaussian thermostat, vibrating wall.

use granmix::edmd::init::VelocityInit;
use granmix::edmd::{Drive, EngineOptions, Outcome};
use granmix::mixture::{Mixture, MixtureSpec};
use granmix::protocol::driven::{self, DriveParams, Mode};
use granmix::protocol::hcs::{self, HcsProtocol};
use granmix::protocol::stats::mean;
use granmix::theory::{self, Approx, Driving};

fn protocol(collisions: f64, samples: usize) -> HcsProtocol {
    HcsProtocol {
        gamma_collisions: collisions,
        gamma_samples: samples,
        ..Default::default()
    }
}

fn white_noise(mix: &Mixture, params: &DriveParams, seeds: std::ops::Range<u64>) -> (f64, f64) {
    let runs: Vec<_> = seeds
        .map(|s| {
            driven::run(
                mix,
                Mode::Stochastic,
                params,
                &protocol(100.0, 5000),
                VelocityInit::Maxwell,
                EngineOptions::default(),
                s,
                None,
            )
            .unwrap()
        })
        .collect();
    let g = mean(&runs.iter().map(|r| r.gamma_mean).collect::<Vec<_>>());
    let se = (runs.iter().map(|r| r.gamma_sem.powi(2)).sum::<f64>()).sqrt() / runs.len() as f64;
    (g, se)
}

fn binary(m: f64, phi: f64, alpha: f64) -> Mixture {
    Mixture::new(&MixtureSpec::binary(m, 1.0, 1.0, phi, 1000, alpha, alpha, alpha)).unwrap()
}

#[test]
fn white_noise_with_elastic_collisions_keeps_equipartition() {
    // With α = 1 the noise heats without bound; equal acceleration covariance heats the heavy
    // species faster (dT_i/dt = 2 m_i D), which collisions equalise at a rate ~ν. With D = 1e-4
    // the residual γ − 1 ~ 2(m1−m2)D/(T ν) ≈ 4e-4, ten times below the standard error.
    let mix = binary(2.0, 0.05, 1.0);
    let params = DriveParams {
        noise: Some(1e-4),
        ..Default::default()
    };
    let (g, se) = white_noise(&mix, &params, 0..2);
    assert!((g - 1.0).abs() < 3.0 * se, "gamma {g} ± {se}");
}

#[test]
fn white_noise_gamma_agrees_with_the_stochastic_sonine_theory() {
    // α = 0.8, φ = 0.03 (dilute: the Enskog equation is accurate there), m1/m2 = 2, 4, 8.
    // Tolerance 3 % (the issue's); the statistical error of 2 × 100 collisions per particle is
    // ~0.4 %, so this tests the theory, not the noise.
    for m in [2.0, 4.0, 8.0] {
        let mix = binary(m, 0.03, 0.8);
        let (g, se) = white_noise(&mix, &DriveParams::default(), 10..12);
        let k = theory::kinetic_from_spec(&MixtureSpec::binary(m, 1.0, 1.0, mix.phi(), 1000, 0.8, 0.8, 0.8)).unwrap();
        let th = theory::solve(&k, Driving::Stochastic, Approx::Sonine).unwrap().gamma;
        assert!(se < 0.01 * g, "too noisy to test: {se}");
        assert!((g / th - 1.0).abs() < 0.03, "m1/m2 = {m}: MD {g} ± {se}, theory {th}");
    }
}

#[test]
fn white_noise_gamma_converges_as_the_kick_interval_shrinks() {
    // Kicks every 3, 1 and 0.3 mean free times: the γ's agree within 3 combined standard errors
    // (no trend is left at the default of 0.3).
    let mix = binary(4.0, 0.03, 0.8);
    let res: Vec<(f64, f64)> = [3.0, 1.0, 0.3]
        .iter()
        .map(|&ki| {
            white_noise(
                &mix,
                &DriveParams {
                    kick_interval: ki,
                    ..Default::default()
                },
                20..22,
            )
        })
        .collect();
    for w in res.windows(2) {
        let ((a, sa), (b, sb)) = (w[0], w[1]);
        assert!((a - b).abs() < 3.0 * (sa * sa + sb * sb).sqrt(), "{res:?}");
    }
}

#[test]
fn gaussian_thermostat_gives_the_hcs_gamma_at_constant_temperature() {
    let mix = binary(8.0, 0.1, 0.8);
    let p = protocol(60.0, 6000);
    let opts = EngineOptions::default();
    let h = hcs::run(&mix, &p, VelocityInit::Uniform, opts, 5, None).unwrap();
    let g = driven::run_gaussian(&mix, &p, VelocityInit::Uniform, opts, 5, None).unwrap();
    // The same collision sequence (DHGD02 Sec. V): the same γ, sample by sample.
    assert_eq!(h.gamma_mean, g.gamma_mean);
    assert!(h
        .series
        .iter()
        .zip(&g.series)
        .all(|(a, b)| (a.gamma - b.gamma).abs() < 1e-12 * a.gamma));
    // T is held: every sample at T0 = 1, while the HCS cooled by orders of magnitude.
    assert!(g.series.iter().all(|s| s.temperature == 1.0));
    assert!(h.series.last().unwrap().temperature < 1e-3);
    // A steady state on the thermostat's clock: collisions per particle grow linearly in time
    // (equal rates in the two halves of the γ window within 2 %, ~10 × their noise).
    let w: Vec<_> = g.series.iter().filter(|s| s.phase == 2).collect();
    let mid = w.len() / 2;
    let rate =
        |a: &hcs::Sample, b: &hcs::Sample| (b.collisions_per_particle - a.collisions_per_particle) / (b.time - a.time);
    let (r1, r2) = (rate(w[0], w[mid]), rate(w[mid], w[w.len() - 1]));
    assert!((r1 / r2 - 1.0).abs() < 0.02, "rates {r1} and {r2}");
}

#[test]
fn wall_driven_run_is_steady_closed_and_balances_energy() {
    let mix = binary(4.0, 0.05, 0.8);
    let params = DriveParams::default();
    let r = driven::run(
        &mix,
        Mode::Wall,
        &params,
        &protocol(100.0, 5000),
        VelocityInit::Maxwell,
        EngineOptions::default(),
        3,
        None,
    )
    .unwrap();
    // Energy bookkeeping is exact: input − loss = change, to round-off.
    let bal = r.energy_input - r.energy_lost - r.energy_change;
    assert!(bal.abs() < 1e-9 * r.energy_input, "imbalance {bal}");
    // Steady: over the window the kinetic energy changed by less than 2 % of what the walls put
    // in (the window holds ~30 energy turnovers; fluctuations of E are ~3 % of E).
    assert!(
        r.energy_change.abs() < 0.02 * r.energy_input,
        "change {} vs input {}",
        r.energy_change,
        r.energy_input
    );
    assert!(r.profile.len() == params.bins && r.bulk_gamma.is_some());

    // No particle ever leaves the box between the walls.
    let opts = EngineOptions {
        drive: Drive::Walls {
            wall_speed: 1.0,
            top_driving: true,
        },
        ..Default::default()
    };
    let mut w = hcs::initial_world(&mix, VelocityInit::Maxwell, opts, 8).unwrap();
    let l = w.box_length();
    let mut walls = 0;
    for block in 1..=40u64 {
        while w.collisions < block * 2000 {
            if let Outcome::Driven(d) = w.step() {
                walls += d.wall as u64;
            }
        }
        for i in 0..w.len() {
            let z = w.position(i)[2];
            let r = 0.5 * mix.species[w.p.rec[i].species as usize].diameter;
            assert!(
                z >= r * (1.0 - 1e-9) && z <= l - r * (1.0 - 1e-9),
                "particle {i} at z = {z}"
            );
        }
        assert!(w.max_overlap() < 1e-10);
    }
    assert!(walls > 1000);
}

#[test]
fn a_noise_set_by_hand_kicks_at_the_rate_of_the_temperature_it_holds() {
    // The noise that holds T = 0.01 kicks at ν(0.01)/kick_interval, as if that temperature had
    // been asked for. Until the fifty-third session the rate came from the default target
    // temperature (T = 1): ten times too often here (ν ∝ √T), and --noise 1e-6 took 16 times as
    // long as it needed. The steady temperature is the one the noise was made for, within the
    // Sonine approximation's error at φ = 0.05 (≲ 2 %) and 4 standard errors.
    let mix = binary(4.0, 0.05, 0.8);
    let d = driven::noise_for_temperature(&mix, 0.01).unwrap();
    let params = DriveParams {
        noise: Some(d),
        ..Default::default()
    };
    let r = driven::run(
        &mix,
        Mode::Stochastic,
        &params,
        &protocol(20.0, 2000),
        VelocityInit::Maxwell,
        EngineOptions::default(),
        1,
        None,
    )
    .unwrap();
    let want = driven::collision_frequency(&mix, 0.01) / params.kick_interval;
    let rate = r.kick_rate.unwrap();
    assert!((rate / want - 1.0).abs() < 1e-9, "kick rate {rate} against {want}");
    assert!(
        (r.temperature - 0.01).abs() < 0.02 * 0.01 + 4.0 * r.temperature_sem,
        "T = {} ± {}",
        r.temperature,
        r.temperature_sem
    );
}
