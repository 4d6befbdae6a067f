//! Engine correctness: the fast engine against the brute-force reference, exact rescaling,
//! conservation laws, energy bookkeeping, and no overlaps.

use granmix::edmd::init::{self, VelocityInit};
use granmix::edmd::observe::{CollisionStats, Observer};
use granmix::edmd::{Calendar, EngineOptions, NeighbourMethod, Outcome, SortedVec, TournamentTree, World};
use granmix::mixture::{Mixture, MixtureSpec};
use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;

fn world<C: Calendar>(mix: &Mixture, opts: EngineOptions, seed: u64, vel: VelocityInit) -> World<C> {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let labels = init::species_labels(mix);
    let pos = init::positions(mix, &mut rng).unwrap();
    let v = init::velocities(mix, &labels, vel, &mut rng);
    World::new(mix, labels, pos, v, opts)
}

/// The first `n` collisions as (i, j, time bits).
fn sequence<C: Calendar>(w: &mut World<C>, n: usize) -> Vec<(u32, u32, u64)> {
    let mut out = Vec::with_capacity(n);
    while out.len() < n {
        match w.step() {
            // A pair is one collision whichever of the two particles held the event.
            Outcome::Collision(r) => out.push((r.i.min(r.j), r.i.max(r.j), r.time.to_bits())),
            Outcome::Internal | Outcome::Driven(_) => {}
            Outcome::Idle => panic!("ran out of events"),
        }
    }
    out
}

/// Three sizes (three size classes), unequal masses and restitution coefficients.
fn three_sizes() -> MixtureSpec {
    MixtureSpec {
        masses: vec![1.0, 2.0, 4.0],
        diameters: vec![1.0, 1.5, 2.0],
        amounts: granmix::mixture::Amounts::Counts(vec![150, 60, 40]),
        phi: 0.2,
        particles: 250,
        alpha: vec![0.9, 0.85, 0.8, 0.85, 0.9, 0.85, 0.8, 0.85, 0.9],
        binary_names: false,
    }
}

#[test]
fn cell_engine_matches_brute_force_collision_sequence() {
    // An inelastic binary mixture with unequal sizes and masses, small enough for O(N²).
    let mix = Mixture::new(&MixtureSpec::binary(4.0, 1.5, 1.0, 0.2, 160, 0.9, 0.8, 0.85)).unwrap();
    let fast_opts = EngineOptions {
        neighbours: NeighbourMethod::Cells,
        rescale: true,
        ..Default::default()
    };
    let slow_opts = EngineOptions {
        neighbours: NeighbourMethod::AllPairs,
        rescale: true,
        ..Default::default()
    };
    let mut fast: World<TournamentTree> = world(&mix, fast_opts, 11, VelocityInit::Uniform);
    let mut slow: World<SortedVec> = world(&mix, slow_opts, 11, VelocityInit::Uniform);
    assert!(fast.uses_cells(), "the test must exercise the cell list");
    assert!(!slow.uses_cells());
    let a = sequence(&mut fast, 10_000);
    let b = sequence(&mut slow, 10_000);
    // Predictions are pure functions of the pair states, so the sequences agree exactly.
    for (k, (x, y)) in a.iter().zip(&b).enumerate() {
        assert_eq!(x, y, "collision {k} differs");
    }
}

#[test]
fn brute_force_collides_every_pair_at_contact_when_flights_cross_the_box() {
    // A dilute gas in a small box: φ = 0.02, N = 50 (box 12.6 small diameters), free paths of
    // about a box, and with all pairs no event but collisions. A prediction takes each partner
    // in the 27 images around its nearest one, which holds every image the pair can meet in
    // only while it has moved less than about a box since; until the fifty-second session a
    // longer flight missed a collision and the pair "collided" later 6 σ apart. The brute force
    // now predicts again after each flight of 0.45 (1.5 L − σ_max) (`all_pairs_horizon`). A
    // missed collision shows both as a collision away from contact and as a difference from
    // the cells, which follow a flight cell by cell.
    for (size_ratio, seed) in [(3.0, 73), (1.0, 5), (2.0, 9)] {
        let mix = Mixture::new(&MixtureSpec::binary(0.5, size_ratio, 0.3, 0.02, 50, 0.95, 0.95, 0.95)).unwrap();
        let engine = |neighbours| EngineOptions {
            neighbours,
            ..EngineOptions::default()
        };
        let mut a: World<SortedVec> = world(&mix, engine(NeighbourMethod::AllPairs), seed, VelocityInit::Uniform);
        let mut b: World = world(&mix, engine(NeighbourMethod::Cells), seed, VelocityInit::Uniform);
        assert!(b.uses_cells() && !a.uses_cells());
        for k in 0..20_000 {
            let x = sequence(&mut a, 1)[0];
            let e = contact_error(&a, &mix, x.0 as usize, x.1 as usize).abs();
            assert!(e < 1e-9, "σ1/σ2 = {size_ratio}, collision {k} at |r|/σ − 1 = {e}");
            assert_eq!(x, sequence(&mut b, 1)[0], "σ1/σ2 = {size_ratio}, collision {k}");
        }
    }
}

#[test]
fn size_class_grids_match_brute_force_for_disparate_sizes() {
    // σ1/σ2 = 3 (two size classes, big spheres in a coarse grid) and three sizes (three classes).
    let binary = MixtureSpec::binary(2.0, 3.0, 1.0, 0.15, 400, 0.9, 0.9, 0.9);
    let three = three_sizes();
    for spec in [binary, three] {
        let mix = Mixture::new(&spec).unwrap();
        let cells = EngineOptions {
            neighbours: NeighbourMethod::Cells,
            ..Default::default()
        };
        let mut fast: World<TournamentTree> = world(&mix, cells, 21, VelocityInit::Uniform);
        let slow_opts = EngineOptions {
            neighbours: NeighbourMethod::AllPairs,
            rescale: true,
            ..Default::default()
        };
        let mut slow: World<SortedVec> = world(&mix, slow_opts, 21, VelocityInit::Uniform);
        assert!(fast.uses_cells());
        let a = sequence(&mut fast, 10_000);
        let b = sequence(&mut slow, 10_000);
        for (k, (x, y)) in a.iter().zip(&b).enumerate() {
            assert_eq!(x, y, "collision {k} differs ({} species)", mix.num_species());
        }
    }
}

#[test]
fn shell_lists_match_brute_force_collision_sequence() {
    // Neighbour lists with shells of several widths, for equal and unequal sizes and a dense
    // fluid: the lists only decide which pairs are predicted, so a missed pair would show up as
    // a different collision sequence (or an overlap) against the O(N²) reference.
    let three = three_sizes();
    // None: the default shell (`default_shell`); the σ1/σ2 = 2 mixture at φ = 0.4 starts from
    // relaxed random positions (unequal sizes above φ = 0.3, `init.rs`).
    let cases = [
        (MixtureSpec::binary(4.0, 1.5, 1.0, 0.2, 160, 0.9, 0.8, 0.85), Some(0.2)),
        (MixtureSpec::binary(1.0, 1.0, 1.0, 0.45, 256, 1.0, 1.0, 1.0), Some(0.1)),
        (MixtureSpec::binary(2.0, 3.0, 1.0, 0.15, 400, 0.9, 0.9, 0.9), Some(0.1)),
        (MixtureSpec::binary(1.0, 1.0, 1.0, 0.05, 400, 0.9, 0.9, 0.9), Some(0.8)),
        (three.clone(), Some(0.25)),
        (MixtureSpec::binary(1.0, 2.0, 1.0, 0.4, 600, 0.9, 0.9, 0.9), None),
        (three, None),
    ];
    for (spec, shell) in cases {
        let mix = Mixture::new(&spec).unwrap();
        let opts = EngineOptions {
            neighbours: NeighbourMethod::Lists,
            shell,
            ..Default::default()
        };
        let slow_opts = EngineOptions {
            neighbours: NeighbourMethod::AllPairs,
            ..Default::default()
        };
        let mut fast: World<TournamentTree> = world(&mix, opts, 31, VelocityInit::Uniform);
        let mut slow: World<SortedVec> = world(&mix, slow_opts, 31, VelocityInit::Uniform);
        assert!(
            fast.uses_lists(),
            "phi {} shell {shell:?}: the test must exercise the lists",
            mix.phi()
        );
        let a = sequence(&mut fast, 10_000);
        let b = sequence(&mut slow, 10_000);
        assert!(fast.rebuilds > 1000, "lists must have been rebuilt ({})", fast.rebuilds);
        for (k, (x, y)) in a.iter().zip(&b).enumerate() {
            assert_eq!(x, y, "phi {} shell {shell:?}: collision {k} differs", mix.phi());
        }
        assert!(fast.max_overlap() < 1e-10);
    }
}

/// Collision times (bits) and species pairs of the first `n` collisions: what survives a
/// renumbering of the particles.
fn renumbered_sequence<C: Calendar>(w: &mut World<C>, n: usize) -> Vec<(u64, u32, u32)> {
    let mut out = Vec::with_capacity(n);
    let mut events = 0;
    while out.len() < n {
        // A broken renumbering can leave events that only ever go stale: fail, don't hang.
        events += 1;
        assert!(events < 100 * n, "no progress after {events} events");
        match w.step() {
            Outcome::Collision(r) => out.push((
                r.time.to_bits(),
                r.species_i.min(r.species_j),
                r.species_i.max(r.species_j),
            )),
            Outcome::Internal | Outcome::Driven(_) => {}
            Outcome::Idle => panic!("ran out of events"),
        }
    }
    out
}

/// Every particle's species, position and velocity now, as bits, in a canonical order.
fn state_multiset<C: Calendar>(w: &World<C>) -> Vec<(u16, [u64; 3], [u64; 3])> {
    let mut v: Vec<_> = (0..w.len())
        .map(|i| {
            let (x, u) = (w.position(i), w.velocity(i));
            (w.p.rec[i].species, x.map(f64::to_bits), u.map(f64::to_bits))
        })
        .collect();
    v.sort_unstable();
    v
}

/// One state for each path of the engine that keeps state across events: cells (one size,
/// inelastic and rescaled; three sizes), lists (one size; three sizes) and white noise (kick
/// times travel with the particles), with their options.
fn engine_paths() -> Vec<(Mixture, NeighbourMethod, EngineOptions)> {
    let noise = granmix::edmd::Drive::WhiteNoise {
        d: 0.5,
        rate: 0.3,
        seed: 5,
    };
    let cases = [
        (
            MixtureSpec::binary(2.0, 1.0, 1.0, 0.2, 300, 0.9, 0.9, 0.9),
            NeighbourMethod::Cells,
            granmix::edmd::Drive::None,
        ),
        (
            MixtureSpec::binary(1.0, 1.0, 1.0, 0.45, 256, 1.0, 1.0, 1.0),
            NeighbourMethod::Lists,
            granmix::edmd::Drive::None,
        ),
        (three_sizes(), NeighbourMethod::Lists, granmix::edmd::Drive::None),
        (three_sizes(), NeighbourMethod::Cells, granmix::edmd::Drive::None),
        (
            MixtureSpec::binary(4.0, 1.0, 1.0, 0.1, 300, 0.8, 0.8, 0.8),
            NeighbourMethod::Cells,
            noise,
        ),
    ];
    cases
        .into_iter()
        .map(|(spec, neighbours, drive)| {
            let opts = EngineOptions {
                neighbours,
                shell: Some(0.2),
                rescale: drive == granmix::edmd::Drive::None,
                drive,
            };
            (Mixture::new(&spec).unwrap(), neighbours, opts)
        })
        .collect()
}

#[test]
fn asking_ahead_leaves_the_dynamics_unchanged() {
    // The engine asks ahead for the next events' data from N ≈ 10⁵ on (with lists from
    // 2.5 × 10⁴), from hints of which events come next (`lookahead.rs`). Forced on at small
    // N, where its hints are often wrong (a window of ~47 entries among a few hundred),
    // through renumberings (every 997 collisions) and rescalings: the collisions and the
    // final state must be the same bits as without it, in every path of `engine_paths`; in a
    // mixture with cells also with the small spheres' plans left without the big spheres'
    // grid (the setting `autotune` chooses by timing).
    for (mix, neighbours, opts) in engine_paths() {
        let mut plain: World<TournamentTree> = world(&mix, opts, 19, VelocityInit::Uniform);
        plain.set_asking_ahead(false);
        plain.set_reorder_every(997);
        let a = sequence(&mut plain, 12_000);
        for coarse in [None, Some(false)] {
            let mut ahead: World<TournamentTree> = world(&mix, opts, 19, VelocityInit::Uniform);
            ahead.set_asking_ahead(true);
            ahead.set_coarse_plans(coarse);
            ahead.set_reorder_every(997);
            let b = sequence(&mut ahead, 12_000);
            for (k, (x, y)) in a.iter().zip(&b).enumerate() {
                assert_eq!(
                    x,
                    y,
                    "{neighbours:?}, phi {}, {coarse:?}: collision {k} differs",
                    mix.phi()
                );
            }
            assert_eq!(plain.time(), ahead.time());
            assert_eq!(
                state_multiset(&plain),
                state_multiset(&ahead),
                "{neighbours:?}, {coarse:?}: final states differ"
            );
        }
    }
}

#[test]
fn renumbering_in_space_order_leaves_the_dynamics_unchanged() {
    // Renumbering the particles (done automatically from N = 50 000 on, forced here every 997
    // collisions) relabels every structure in place: the collision times, and in the end every
    // particle's position and velocity, must be the same bits as without it. Cells, lists of
    // equal spheres (anchor slot cells), lists of three sizes (anchor cell grids), and white
    // noise (kick times travel with the particles).
    for (mix, neighbours, opts) in engine_paths() {
        let mut plain: World<TournamentTree> = world(&mix, opts, 17, VelocityInit::Uniform);
        let mut moved: World<TournamentTree> = world(&mix, opts, 17, VelocityInit::Uniform);
        assert_eq!(moved.neighbour_method(), neighbours);
        moved.set_reorder_every(997);
        let a = renumbered_sequence(&mut plain, 12_000);
        let b = renumbered_sequence(&mut moved, 12_000);
        for (k, (x, y)) in a.iter().zip(&b).enumerate() {
            assert_eq!(x, y, "{neighbours:?}, phi {}: collision {k} differs", mix.phi());
        }
        assert_eq!(plain.time(), moved.time());
        assert_eq!(
            state_multiset(&plain),
            state_multiset(&moved),
            "{neighbours:?}: final states differ"
        );
        assert!(moved.max_overlap() < 1e-10);
    }
}

#[test]
fn every_neighbour_structure_matches_brute_force_between_driving_walls() {
    // Walls at z = 0 and L (no images along z), the bottom one driving: cells and lists must
    // give the brute-force collision sequence here too, for equal sizes and for σ1/σ2 = 3 (the
    // big spheres in coarse cells, which the walls cut too).
    for size_ratio in [1.0, 3.0] {
        walls_match_brute_force(size_ratio);
    }
}

fn walls_match_brute_force(size_ratio: f64) {
    let mix = Mixture::new(&MixtureSpec::binary(2.0, size_ratio, 1.0, 0.2, 300, 0.9, 0.9, 0.9)).unwrap();
    let drive = granmix::edmd::Drive::Walls {
        wall_speed: 1.0,
        top_driving: false,
    };
    let make = |neighbours| -> EngineOptions {
        EngineOptions {
            neighbours,
            shell: Some(0.3),
            rescale: false,
            drive,
        }
    };
    let start = |opts: EngineOptions| {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(41);
        let labels = init::species_labels(&mix);
        let pos = init::positions_between_walls(&mix, &mut rng).unwrap();
        let v = init::velocities(&mix, &labels, VelocityInit::Uniform, &mut rng);
        (labels, pos, v, opts)
    };
    let (l0, p0, v0, o0) = start(make(NeighbourMethod::AllPairs));
    let mut slow: World<SortedVec> = World::new(&mix, l0, p0, v0, o0);
    let b = sequence(&mut slow, 8_000);
    for method in [NeighbourMethod::Cells, NeighbourMethod::Lists] {
        let (l1, p1, v1, o1) = start(make(method));
        let mut fast: World<TournamentTree> = World::new(&mix, l1, p1, v1, o1);
        assert_eq!(fast.neighbour_method(), method);
        let a = sequence(&mut fast, 8_000);
        for (k, (x, y)) in a.iter().zip(&b).enumerate() {
            assert_eq!(x, y, "{method:?}, σ1/σ2 = {size_ratio}: collision {k} differs");
        }
    }
}

#[test]
fn rescaling_leaves_the_collision_sequence_unchanged() {
    // α = 0.7 cools fast: over 40 collisions per particle T falls by ~e^-18, so the velocities
    // are rescaled many times. Scaling by powers of two is exact: same pairs, same real times.
    let mix = Mixture::new(&MixtureSpec::binary(2.0, 1.0, 1.0, 0.15, 300, 0.7, 0.7, 0.7)).unwrap();
    let on = EngineOptions {
        neighbours: NeighbourMethod::Cells,
        rescale: true,
        ..Default::default()
    };
    let off = EngineOptions {
        neighbours: NeighbourMethod::Cells,
        rescale: false,
        ..Default::default()
    };
    let mut a: World = world(&mix, on, 5, VelocityInit::Uniform);
    let mut b: World = world(&mix, off, 5, VelocityInit::Uniform);
    let sa = sequence(&mut a, 12_000);
    let sb = sequence(&mut b, 12_000);
    assert!(
        a.velocity_unit() < 1e-2,
        "rescaling must have happened (unit {})",
        a.velocity_unit()
    );
    assert_eq!(sa, sb);
}

#[test]
fn elastic_mixture_conserves_energy_and_momentum_without_overlaps() {
    // m1/m2 = 8, φ = 0.1, α = 1 for every pair; 10⁶ collisions.
    let mix = Mixture::new(&MixtureSpec::binary(8.0, 1.0, 1.0, 0.1, 1000, 1.0, 1.0, 1.0)).unwrap();
    let mut w: World = world(&mix, EngineOptions::default(), 3, VelocityInit::Uniform);
    let e0 = w.kinetic_energy();
    let p0 = w.momentum();
    let scale: f64 = (0..w.len())
        .map(|i| mix.species[w.p.rec[i].species as usize].mass * 1.0)
        .sum();
    for block in 1..=20u64 {
        while w.collisions < block * 50_000 {
            w.step();
        }
        assert!(
            w.max_overlap() < 1e-10,
            "overlap {} at {} collisions",
            w.max_overlap(),
            w.collisions
        );
    }
    // Energy recomputed from the velocities, not the running sums.
    w.recompute_kinetic_energy();
    let drift = (w.kinetic_energy() - e0).abs() / e0;
    assert!(drift < 1e-9, "relative energy drift {drift}");
    let p = w.momentum();
    for k in 0..3 {
        // Round-off: ~1e-16 per collision on momenta of order √(m T) ~ 1, summed over N.
        assert!(
            (p[k] - p0[k]).abs() < 1e-10 * scale,
            "momentum {k}: {} -> {}",
            p0[k],
            p[k]
        );
    }
}

#[test]
fn energy_lost_in_collisions_equals_the_drop_in_kinetic_energy() {
    let mix = Mixture::new(&MixtureSpec::binary(3.0, 2.0, 1.0, 0.2, 600, 0.8, 0.9, 0.7)).unwrap();
    let mut w: World = world(&mix, EngineOptions::default(), 9, VelocityInit::Uniform);
    let e0 = w.kinetic_energy();
    let mut stats = CollisionStats::start(&w);
    while w.collisions < 30_000 {
        if let Outcome::Collision(r) = w.step() {
            stats.on_collision(&r, &w);
        }
    }
    w.recompute_kinetic_energy();
    let lost: f64 = stats.energy_lost.iter().sum();
    let drop = e0 - w.kinetic_energy();
    assert!(drop > 0.5 * e0, "the system must have cooled substantially");
    // Round-off only: 1e-12 of the initial energy.
    assert!((lost - drop).abs() < 1e-12 * e0, "lost {lost}, drop {drop}");
    // Every unlike and like pair type dissipated.
    assert!(stats.energy_lost[0] > 0.0 && stats.energy_lost[1] > 0.0 && stats.energy_lost[3] > 0.0);
}

#[test]
fn dense_monodisperse_start_is_made_and_stays_overlap_free() {
    // φ = 0.45 is beyond random insertion: fcc lattice, melted.
    let mix = Mixture::new(&MixtureSpec::binary(1.0, 1.0, 1.0, 0.45, 500, 1.0, 1.0, 1.0)).unwrap();
    let mut w: World = world(&mix, EngineOptions::default(), 1, VelocityInit::Maxwell);
    assert!(w.max_overlap() < 1e-10);
    while w.collisions < 50_000 {
        w.step();
    }
    assert!(w.max_overlap() < 1e-10);
}

#[test]
fn dense_start_is_made_for_a_count_whose_lattice_is_too_dense() {
    // 300 spheres at φ = 0.45: the fcc lattice of 4·5³ = 500 sites has its neighbours 0.996 σ
    // apart, so the start is relaxed random positions (it was an error before).
    let mix = Mixture::new(&MixtureSpec::binary(1.0, 1.0, 1.0, 0.45, 300, 1.0, 1.0, 1.0)).unwrap();
    let mut w: World = world(&mix, EngineOptions::default(), 1, VelocityInit::Maxwell);
    assert_eq!(w.len(), 300);
    assert!(w.max_overlap() < 1e-10);
    while w.collisions < 30_000 {
        w.step();
    }
    assert!(w.max_overlap() < 1e-10);
}

/// How far from contact the pair of a collision is, |r|/σ − 1, just after it collided (the
/// positions are at the collision's time, the velocities changed).
fn contact_error<C: Calendar>(w: &World<C>, mix: &Mixture, i: usize, j: usize) -> f64 {
    let l = mix.box_length;
    let (xi, xj) = (w.position(i), w.position(j));
    let d: Vec<f64> = (0..3)
        .map(|k| {
            let dk = xj[k] - xi[k];
            dk - l * (dk / l).round()
        })
        .collect();
    let (si, sj) = (w.p.rec[i].species as usize, w.p.rec[j].species as usize);
    let sigma = 0.5 * (mix.species[si].diameter + mix.species[sj].diameter);
    (d.iter().map(|x| x * x).sum::<f64>()).sqrt() / sigma - 1.0
}

#[test]
fn dense_lists_collide_every_pair_at_contact() {
    // A missed collision shows as a pair that overlaps when it next collides ("collides at
    // once"). Lists at φ = 0.45 missed about 1.5 in 10⁶ collisions (N = 2000, elastic) when a
    // rebuild filled a second place left unknown by a stale first (`World::predict_after_
    // rebuild`): 4 × 10⁶ collisions then show ~6 such overlaps (that code showed 5 here, the
    // worst 19 % of σ deep), and none with probability ~e⁻⁶. Round-off alone puts a colliding
    // pair within ~10⁻¹⁴ σ of contact.
    let mix = Mixture::new(&MixtureSpec::binary(1.0, 1.0, 1.0, 0.45, 2000, 1.0, 1.0, 1.0)).unwrap();
    let opts = EngineOptions {
        neighbours: NeighbourMethod::Lists,
        ..EngineOptions::default()
    };
    let mut w: World = world(&mix, opts, 2, VelocityInit::Maxwell);
    let (mut worst, mut off) = (0.0f64, 0u32);
    while w.collisions < 4_000_000 {
        if let Outcome::Collision(r) = w.step() {
            let e = contact_error(&w, &mix, r.i as usize, r.j as usize).abs();
            worst = worst.max(e);
            off += (e > 1e-9) as u32;
        }
    }
    assert!(
        off == 0,
        "{off} collisions away from contact, the worst at |r|/σ − 1 = {worst:e}"
    );
}

#[test]
fn cells_and_lists_make_the_same_collisions_over_a_long_dense_run() {
    // A pair's contact time is a function of its two records alone, so the two neighbour
    // structures, which only choose the pairs to test, make the same collisions at the same
    // times, bit for bit, however long the run: the brute-force cross-checks cover 10⁴–10⁵
    // collisions, this 10⁶ at φ = 0.45 (with ~0.36 list rebuilds a collision). A missed or
    // spurious collision in either shows as the first difference (the lists' missed
    // collisions, ~1.5 in 10⁶ before the fifty-first session, docs/PERFORMANCE.md).
    let mix = Mixture::new(&MixtureSpec::binary(1.0, 1.0, 1.0, 0.45, 2000, 1.0, 1.0, 1.0)).unwrap();
    let engine = |neighbours| EngineOptions {
        neighbours,
        ..EngineOptions::default()
    };
    let mut a: World = world(&mix, engine(NeighbourMethod::Cells), 4, VelocityInit::Maxwell);
    let mut b: World = world(&mix, engine(NeighbourMethod::Lists), 4, VelocityInit::Maxwell);
    for k in 0..1_000_000 {
        let (x, y) = (sequence(&mut a, 1)[0], sequence(&mut b, 1)[0]);
        assert_eq!(x, y, "collision {k}: cells and lists differ");
    }
}

#[test]
fn large_systems_are_numbered_along_one_curve_for_every_species_and_give_positions_back_by_species() {
    // From N = 50 000 on (here 60 000) the engine numbers the particles along the Morton curve of all
    // species together (`World::new`), though the set-up gives each species' positions in a
    // block of its own. `into_positions` must still return them species by species (the
    // lattice melt of `init` relies on it), and the very positions given.
    let mix = Mixture::new(&MixtureSpec::binary(8.0, 1.0, 1.0, 0.05, 60_000, 1.0, 1.0, 1.0)).unwrap();
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(3);
    let labels = init::species_labels(&mix);
    let pos = init::positions(&mix, &mut rng).unwrap();
    let vel = init::velocities(&mix, &labels, VelocityInit::Maxwell, &mut rng);
    let w: World = World::new(&mix, labels.clone(), pos.clone(), vel, EngineOptions::default());
    let n = w.len();
    // In Morton order, ties (particles in one ordering cell) aside.
    let (l, d) = (mix.box_length, mix.max_diameter());
    let bits = granmix::edmd::ordering::key_bits(l, d);
    let keys: Vec<u64> = (0..n)
        .map(|i| granmix::edmd::ordering::morton_key(w.position(i), l, bits))
        .collect();
    assert!(keys.windows(2).all(|k| k[0] <= k[1]), "not in Morton order");
    // The species mixed: with half the particles of each, a species changes at about every
    // other particle along the curve (in blocks it would change once).
    let changes = (1..n).filter(|&i| w.p.rec[i].species != w.p.rec[i - 1].species).count();
    assert!(changes > n / 4, "{changes} changes of species along the numbering");
    let bits_of = |v: &[[f64; 3]]| {
        let mut b: Vec<[u64; 3]> = v.iter().map(|x| x.map(f64::to_bits)).collect();
        b.sort_unstable();
        b
    };
    let back = w.into_positions();
    let mut start = 0;
    for s in 0..2u32 {
        let count = labels.iter().filter(|&&x| x == s).count();
        let range = start..start + count;
        assert_eq!(
            bits_of(&back[range.clone()]),
            bits_of(&pos[range]),
            "species {s}'s positions"
        );
        start += count;
    }
}

#[test]
fn unequal_sizes_insert_at_phi_0_3() {
    for ratio in [0.25, 4.0] {
        let mix = Mixture::new(&MixtureSpec::binary(1.0, ratio, 1.0, 0.3, 1000, 1.0, 1.0, 1.0)).unwrap();
        let w: World = world(&mix, EngineOptions::default(), 2, VelocityInit::Uniform);
        assert!(w.max_overlap() <= 0.0, "size ratio {ratio}");
    }
}

#[test]
fn cells_follow_particles_hundreds_of_cells_out_of_the_box() {
    // Two spheres on a line along x with a large common velocity c and relative velocity
    // ±δ, both along x: elastic collisions every (L − 2σ)/(2δ) (the gap to the periodic
    // image), and between them each sphere flies thousands of cells. (Motion along x only keeps
    // the collisions exactly head-on: an offset across the line, even from round-off, would
    // grow tens of times per collision.) Cell coordinates are unwrapped in
    // flight and packed in 10 bits per axis (neighbours.rs), so the engine must re-reference a
    // sphere before it leaves that range; if it did not, the coordinates would wrap by 1024
    // cells, the scans would use wrong periodic images and the collisions would be missed.
    let l = 10.0;
    let spec = MixtureSpec {
        masses: vec![1.0],
        diameters: vec![1.0],
        amounts: granmix::mixture::Amounts::Counts(vec![2]),
        phi: 2.0 * std::f64::consts::PI / 6.0 / (l * l * l),
        particles: 2,
        alpha: vec![1.0],
        binary_names: false,
    };
    let mix = Mixture::new(&spec).unwrap();
    let (c, d) = ([30.0, 0.0, 0.0], 0.01);
    let pos = vec![[1.0, 5.0, 5.0], [6.0, 5.0, 5.0]];
    let vel = vec![[c[0] + d, c[1], c[2]], [c[0] - d, c[1], c[2]]];
    let opts = EngineOptions {
        neighbours: NeighbourMethod::Cells,
        rescale: false,
        ..Default::default()
    };
    let mut w: World = World::new(&mix, vec![0, 0], pos, vel, opts);
    assert!(w.uses_cells());
    assert!((w.box_length() - l).abs() < 1e-9);
    // First contact after the gap of 4 closes at 2δ, then every (L − 2)/(2δ).
    let (first, period) = (4.0 / (2.0 * d), (l - 2.0) / (2.0 * d));
    // Cells are at most L/3 wide: a flight crosses more than 2 × 1024 of them along x.
    assert!(c[0] * period > 2.0 * 1024.0 * l / 3.0);
    // About c/w · period ≈ 4 800 crossings per sphere and flight (1.9 × 10⁵ events in all); a
    // missed collision shows as a time beyond its due one, or as endless events.
    let (mut k, mut events) = (0, 0);
    while k < 20 {
        events += 1;
        assert!(events < 2_000_000, "{events} events for {k} collisions");
        match w.step() {
            Outcome::Collision(r) => {
                let expected = first + k as f64 * period;
                // Round-off only: 10⁻¹⁶ of positions up to c·period ≈ 1.2 × 10⁴ per flight,
                // over 2δ, accumulated over 20 flights: ~1.2 × 10⁻⁹ (1.1 × 10⁻⁹ seen); a
                // missed collision is late by a whole period.
                assert!(
                    (r.time - expected).abs() < 1e-8,
                    "collision {k} at {} instead of {expected}",
                    r.time
                );
                k += 1;
            }
            Outcome::Internal => {}
            other => panic!("unexpected {other:?}"),
        }
        assert!(w.time() < first + (k as f64 + 0.5) * period, "collision {k} missed");
    }
    // Elastic: the relative speed along x is exchanged, not lost.
    let dv = w.velocity(0)[0] - w.velocity(1)[0];
    assert!((dv.abs() - 2.0 * d).abs() < 1e-9, "relative velocity {dv}");
}

/// `World::min_bytes`, the lower bound that refuses runs too large for the machine before
/// their set-up, is one: at most the arrays the engine then holds, for cells, lists, one size
/// and a mixture. For one size it is nearly exact: what it leaves out is the calendar's
/// inner nodes (one 96-byte group per 56 leaves, 1.7 B per particle) and the padding of its
/// last leaf group, and with lists their spill rows and overflow lines. (Before, the lists'
/// bound was the cells' 101 B per particle at φ = 0.45 against ~200 B held: a run the memory
/// could not hold passed the check, to run out of memory in its set-up.)
#[test]
fn min_bytes_is_a_lower_bound_on_the_engines_arrays() {
    let cases = [
        (
            MixtureSpec::binary(1.0, 1.0, 1.0, 0.1, 3000, 1.0, 1.0, 1.0),
            NeighbourMethod::Cells,
        ),
        (
            MixtureSpec::binary(1.0, 1.0, 1.0, 0.2, 3000, 1.0, 1.0, 1.0),
            NeighbourMethod::Auto,
        ),
        (
            MixtureSpec::binary(1.0, 1.0, 1.0, 0.45, 2000, 1.0, 1.0, 1.0),
            NeighbourMethod::Lists,
        ),
        (
            MixtureSpec::binary(2.0, 2.0, 1.0, 0.2, 2000, 0.9, 0.9, 0.9),
            NeighbourMethod::Cells,
        ),
        (
            MixtureSpec::binary(2.0, 2.0, 1.0, 0.2, 2000, 0.9, 0.9, 0.9),
            NeighbourMethod::Lists,
        ),
    ];
    for (spec, neighbours) in cases {
        let mix = Mixture::new(&spec).unwrap();
        let opts = EngineOptions {
            neighbours,
            ..EngineOptions::default()
        };
        let bound = World::<TournamentTree>::min_bytes(&mix, &opts) as usize;
        let w: World<TournamentTree> = world(&mix, opts, 5, VelocityInit::Uniform);
        let (held, n) = (w.memory_bytes(), mix.total_particles());
        let what = format!(
            "phi = {}, {:?}: bound {bound}, held {held}",
            mix.phi(),
            w.neighbour_method()
        );
        assert!(bound <= held, "{what}");
        let inner = TournamentTree::with_len(n).memory_bytes() - 8 * n;
        if w.uses_cells() && spec.diameters[0] == spec.diameters[1] {
            assert_eq!(held - bound, inner, "{what}: not the calendar's inner nodes apart");
        }
        // Lists of one size: besides the calendar's inner nodes, only the spill rows of lists
        // longer than 12 and the slot grid's overflow lines. At φ = 0.45, 0.8 % of the lists
        // spill (docs/PERFORMANCE.md, forty-third session), into rows of 16 entries: ~0.5 B
        // per particle; 1.5 B allows three times that.
        if matches!(w.neighbour_method(), NeighbourMethod::Lists) && spec.diameters[0] == spec.diameters[1] {
            let rest = (held - bound - inner) as f64 / n as f64;
            assert!(
                rest < 1.5,
                "{what}: {rest:.2} B per particle beyond the calendar's inner nodes"
            );
        }
    }
}
