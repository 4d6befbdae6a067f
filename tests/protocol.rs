//! The measurement protocol's sampling (paper Sec. IV): how many samples a window holds.

use granmix::edmd::init::VelocityInit;
use granmix::edmd::EngineOptions;
use granmix::mixture::{Mixture, MixtureSpec};
use granmix::protocol::driven::{self, DriveParams, Mode};
use granmix::protocol::hcs::{self, HcsProtocol};

#[test]
fn a_window_shorter_than_its_samples_is_sampled_after_every_collision() {
    // N = 100 with the paper's protocol: 10 + 200 collisions per particle, i.e. 1000 + 20 000
    // collisions, against 1000 + 50 000 samples. Until the fifty-second session a repeated
    // sample target ended phase two after one collision (2 samples, "full window"). Elastic,
    // so the Haff check cannot stop the window: both counts are exact.
    let mix = Mixture::new(&MixtureSpec::binary(8.0, 1.0, 1.0, 0.1, 100, 1.0, 1.0, 1.0)).unwrap();
    let p = HcsProtocol::default();
    let r = hcs::run(&mix, &p, VelocityInit::Uniform, EngineOptions::default(), 5, None).unwrap();
    assert_eq!(r.collisions, 21_000);
    assert_eq!(r.samples, 20_000, "one γ sample per collision of the window");
    let phase1 = r.series.iter().filter(|s| s.phase == 1).count();
    assert_eq!(phase1, 1000, "one Haff sample per collision of phase one");
    // Every sample is of a distinct state: collisions per particle strictly increase.
    assert!(r
        .series
        .windows(2)
        .all(|w| w[1].collisions_per_particle > w[0].collisions_per_particle));
    // A longer window keeps the requested number, equally spaced.
    let mix = Mixture::new(&MixtureSpec::binary(8.0, 1.0, 1.0, 0.1, 1000, 1.0, 1.0, 1.0)).unwrap();
    let p = HcsProtocol {
        gamma_collisions: 20.0,
        gamma_samples: 5000,
        ..HcsProtocol::default()
    };
    let r = hcs::run(&mix, &p, VelocityInit::Uniform, EngineOptions::default(), 5, None).unwrap();
    assert_eq!((r.collisions, r.samples), (30_000, 5000));
}

#[test]
fn a_driven_window_shorter_than_its_samples_is_sampled_after_every_collision() {
    // White noise, N = 100: 20 collisions per particle (2000) against 5000 samples.
    let mix = Mixture::new(&MixtureSpec::binary(2.0, 1.0, 1.0, 0.05, 100, 0.9, 0.9, 0.9)).unwrap();
    let p = HcsProtocol {
        gamma_collisions: 20.0,
        gamma_samples: 5000,
        ..HcsProtocol::default()
    };
    let run = |mix: &Mixture, mode: Mode| {
        let (d, v, e) = (DriveParams::default(), VelocityInit::Maxwell, EngineOptions::default());
        driven::run(mix, mode, &d, &p, v, e, 3, None).unwrap()
    };
    for mode in [Mode::Stochastic, Mode::Wall] {
        assert_eq!(run(&mix, mode).samples, 2000, "{mode:?}");
    }
    // N = 8: a warm-up window of 10 collisions per particle is 80 collisions against 100
    // samples. Until the fifty-third session the repeated targets were sampled again, and
    // the steady-state test saw duplicates as independent data.
    let mix = Mixture::new(&MixtureSpec::binary(2.0, 1.0, 1.0, 0.05, 8, 0.9, 0.9, 0.9)).unwrap();
    let r = run(&mix, Mode::Stochastic);
    let warm: Vec<f64> = r
        .series
        .iter()
        .filter(|s| s.phase == 1)
        .map(|s| s.collisions_per_particle)
        .collect();
    assert!(
        warm.len() >= 160,
        "two windows of 80 collisions at least: {}",
        warm.len()
    );
    assert!(
        warm.windows(2).all(|w| w[1] > w[0]),
        "every warm-up sample is of a distinct state"
    );
    assert_eq!(r.samples, 160, "20 collisions per particle of N = 8");
}

#[test]
fn inelastic_collapse_is_detected_and_nothing_after_it_is_sampled() {
    // α = 0.2, the Fig. 1 mixture otherwise: within a few collisions per particle a handful
    // of spheres collide without end while the clock stands still (McNamara and Young 1994).
    // Until the fifty-second session the run went on and reported the frozen γ (7.5–8.0
    // "± 0.0000") as a measurement.
    let mix = Mixture::new(&MixtureSpec::binary(8.0, 1.0, 1.0, 0.1, 1000, 0.2, 0.2, 0.2)).unwrap();
    let mut w = hcs::initial_world(&mix, VelocityInit::Uniform, EngineOptions::default(), 5).unwrap();
    let run = |w: &mut granmix::edmd::World, c: u64| {
        while w.collisions < c {
            w.step();
        }
        w.time()
    };
    // The collapse itself, seen directly: 10⁴ collisions more advance the clock by less than
    // a millionth of the 2 × 10⁴/(N ν(T)) the Enskog collision frequency gives them.
    let t1 = run(&mut w, 5_000);
    let t2 = run(&mut w, 15_000);
    let enskog = 2.0 * 10_000.0 / (1000.0 * driven::collision_frequency(&mix, w.temperature()));
    assert!(t2 - t1 < 1e-6 * enskog, "clock advanced {} against {enskog}", t2 - t1);
    let r = hcs::run(
        &mix,
        &HcsProtocol::default(),
        VelocityInit::Uniform,
        EngineOptions::default(),
        5,
        None,
    )
    .unwrap();
    let at = r.collapsed_at_collisions_per_particle.expect("collapse detected");
    assert!(r.stopped_early && at < 5.0, "collapsed from {at}");
    assert!(r.series.iter().all(|s| s.collisions_per_particle <= at));
    assert!(r.collisions < 20_000, "the run stops at the collapse: {}", r.collisions);

    // A driven state fell into the same collapse and its frozen T passed for a steady state
    // (γ 7.61 "± 0.0000"): now it is an error naming α.
    for mode in [Mode::Stochastic, Mode::Wall] {
        let e = driven::run(
            &mix,
            mode,
            &DriveParams::default(),
            &HcsProtocol::default(),
            VelocityInit::Maxwell,
            EngineOptions::default(),
            5,
            None,
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("alpha = 0.2") && e.contains("inelastic collapse"),
            "{mode:?}: {e}"
        );
    }

    // No false alarm in the paper's states, whose clusters raise the collision rate by a few
    // times at most: Fig. 1's α = 0.8, and α = 0.5 at φ = 0.2, each over the full protocol.
    for (alpha, phi) in [(0.8, 0.1), (0.5, 0.2)] {
        let mix = Mixture::new(&MixtureSpec::binary(8.0, 1.0, 1.0, phi, 1000, alpha, alpha, alpha)).unwrap();
        for seed in 0..2 {
            let r = hcs::run(
                &mix,
                &HcsProtocol::default(),
                VelocityInit::Uniform,
                EngineOptions::default(),
                seed,
                None,
            )
            .unwrap();
            assert!(
                r.collapsed_at_collisions_per_particle.is_none(),
                "alpha {alpha}, phi {phi}, seed {seed}"
            );
        }
    }
}

#[test]
fn replicas_without_gamma_samples_are_left_out_of_the_mean() {
    // One replica cools normally, the other leaves the Haff line at once (a tolerance no
    // cooling meets) and takes no γ sample: its γ is NaN. Until the fifty-fourth session the
    // summary averaged it in, and one such replica of three left γ NaN (null in JSON).
    let mix = Mixture::new(&MixtureSpec::binary(2.0, 1.0, 1.0, 0.1, 300, 0.9, 0.9, 0.9)).unwrap();
    let run = |haff_tolerance: f64| {
        let p = HcsProtocol {
            haff_samples: 50,
            gamma_collisions: 5.0,
            gamma_samples: 200,
            haff_tolerance,
            ..HcsProtocol::default()
        };
        hcs::run(&mix, &p, VelocityInit::Uniform, EngineOptions::default(), 11, None).unwrap()
    };
    let (sampled, unsampled) = (run(HcsProtocol::default().haff_tolerance), run(1e-9));
    assert!(sampled.samples > 0 && sampled.gamma_mean.is_finite());
    assert!(unsampled.samples == 0 && unsampled.gamma_mean.is_nan());
    let s = hcs::summarise(&[sampled.clone(), unsampled]);
    assert_eq!((s.replicas, s.replicas_sampled), (2, 1));
    assert_eq!(s.gamma_mean, sampled.gamma_mean);
    assert_eq!(s.gamma_sem, sampled.gamma_sem);
    assert_eq!(s.stopped_early, 1);
}
