//! The homogeneous-cooling-state measurement protocol of the paper (Sec. IV).
//!
//! Phase one (the first `haff_collisions` = 10 collisions per particle): ln(T/T0) is sampled
//! `haff_samples` = 1000 times, equally spaced in collisions, and a straight line is fitted
//! against collisions per particle (Haff's law: in the HCS, d ln T / d(collisions per particle)
//! is constant). Phase two: γ = T1/T2 is sampled `gamma_samples` = 50 000 times over up to
//! `gamma_collisions` = 200 more collisions per particle; sampling stops early when the measured
//! ln(T/T0) departs from the fitted line by more than `haff_tolerance` = 5 % of the line's value.
//! With α = 1 for every pair nothing cools, the check has nothing to test, and γ is sampled over
//! the full window. Both phases sample at most once per collision: a window holding fewer
//! collisions than samples is sampled after each of its collisions.
//!
//! "Collisions per particle" is the total number of collisions divided by N (the paper's
//! convention: 10 per particle = 10 000 collisions for N = 1000).

use super::stats::{block_sem, linear_fit, mean, std_dev};
use crate::edmd::init::{self, VelocityInit};
use crate::edmd::observe::{CollisionStats, Observer};
use crate::edmd::{EngineOptions, Outcome, World};
use crate::error::InputError;
use crate::mixture::Mixture;
use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;
use serde::Serialize;
use std::sync::atomic::{AtomicU64, Ordering};

/// The protocol's numbers; the defaults are the paper's.
#[derive(Clone, Debug, Serialize)]
pub struct HcsProtocol {
    pub haff_collisions: f64,
    pub haff_samples: usize,
    pub gamma_collisions: f64,
    pub gamma_samples: usize,
    pub haff_tolerance: f64,
}

impl Default for HcsProtocol {
    fn default() -> Self {
        HcsProtocol {
            haff_collisions: 10.0,
            haff_samples: 1000,
            gamma_collisions: 200.0,
            gamma_samples: 50_000,
            haff_tolerance: 0.05,
        }
    }
}

impl HcsProtocol {
    pub fn validate(&self) -> Result<(), InputError> {
        if !(self.haff_collisions.is_finite() && self.haff_collisions > 0.0) {
            return Err(InputError::range(
                "haff-collisions",
                self.haff_collisions,
                "must be > 0 (collisions per particle)",
            ));
        }
        if self.haff_samples < 2 {
            return Err(InputError::range(
                "haff-samples",
                self.haff_samples,
                "at least 2 samples are needed for the fit",
            ));
        }
        if !(self.gamma_collisions.is_finite() && self.gamma_collisions > 0.0) {
            return Err(InputError::range(
                "gamma-collisions",
                self.gamma_collisions,
                "must be > 0 (collisions per particle)",
            ));
        }
        if self.gamma_samples < 2 {
            return Err(InputError::range(
                "gamma-samples",
                self.gamma_samples,
                "at least 2 samples are needed",
            ));
        }
        if !(self.haff_tolerance.is_finite() && self.haff_tolerance > 0.0) {
            return Err(InputError::range(
                "haff-tolerance",
                self.haff_tolerance,
                "must be > 0 (a fraction, e.g. 0.05)",
            ));
        }
        Ok(())
    }
}

/// One sample of the time series.
#[derive(Clone, Debug)]
pub struct Sample {
    pub collisions_per_particle: f64,
    pub time: f64,
    pub temperature: f64,
    pub species_temperature: Vec<f64>,
    /// T1/T2 (1 for a single species).
    pub gamma: f64,
    pub ln_t_over_t0: f64,
    /// 1 for the Haff-fit phase, 2 for the γ-sampling phase.
    pub phase: u8,
}

/// T_i/T_s, the last species' temperature the reference, over `window`'s samples: the mean of
/// each and its block-averaged standard error.
pub(crate) fn temperature_ratios(window: &[Sample], s: usize) -> (Vec<f64>, Vec<f64>) {
    (0..s)
        .map(|k| {
            let r: Vec<f64> = window
                .iter()
                .map(|x| x.species_temperature[k] / x.species_temperature[s - 1])
                .collect();
            (mean(&r), block_sem(&r))
        })
        .unzip()
}

/// Everything one replica measured.
#[derive(Clone, Debug, Serialize)]
pub struct RunResult {
    pub seed: u64,
    pub gamma_mean: f64,
    pub gamma_sem: f64,
    pub samples: usize,
    /// Fitted d ln(T/T0) / d(collisions per particle) of phase one.
    pub haff_slope: f64,
    pub haff_intercept: f64,
    /// False when every α = 1: there is no cooling to check.
    pub haff_checked: bool,
    pub stopped_early: bool,
    /// Collisions per particle at which the Haff check stopped sampling.
    pub stopped_at_collisions_per_particle: Option<f64>,
    /// Collisions per particle from which the run was in inelastic collapse (`CollapseWatch`):
    /// it stopped there, and the samples after it were dropped.
    pub collapsed_at_collisions_per_particle: Option<f64>,
    pub collisions: u64,
    pub events: u64,
    /// Wall time of the set-up (positions, velocities, the engine; a dense start's melt):
    /// not in the protocol's collisions.
    pub setup_seconds: f64,
    /// Mean over the γ window of T_i / T_s (the last species), for every species, and its
    /// block-averaged standard error.
    pub temperature_ratios: Vec<f64>,
    pub temperature_ratios_sem: Vec<f64>,
    /// P/(nT) over the γ window (time-weighted for a cooling state).
    pub compressibility: f64,
    /// Collisions per unordered pair type (11, 12, …, 22, …) over the whole run.
    pub collisions_by_pair: Vec<u64>,
    /// Energy lost per unordered pair type over the whole run (units of the initial total energy).
    pub energy_lost_by_pair: Vec<f64>,
    #[serde(skip)]
    pub series: Vec<Sample>,
}

/// Inelastic collapse (McNamara and Young, Phys. Rev. E 50, R28 (1994)): with a constant α
/// small enough, a few particles collide infinitely often in a finite time. EDMD follows that
/// sequence until its clock no longer advances, and T, γ freeze at whatever they were. It is
/// seen when a span of N collisions took less than a thousandth of the time the Enskog
/// collision frequency ν(T) gives them, 2/ν (each collision is two particles' collision);
/// clusters of the HCS raise the collision rate by factors of a few, not by 10³. The span
/// before may have collapsed in part, so the run is taken as collapsed from that span's start.
pub struct CollapseWatch {
    /// ν at T = 1 (ν ∝ √T).
    nu_unit: f64,
    n: u64,
    span_start: (u64, f64),
    previous_start: u64,
}

impl CollapseWatch {
    pub fn new(mix: &Mixture, world: &World) -> Self {
        CollapseWatch {
            nu_unit: super::driven::collision_frequency(mix, 1.0),
            n: world.len() as u64,
            span_start: (world.collisions, world.time()),
            previous_start: world.collisions,
        }
    }

    /// After a span of at least N collisions: `Some(collisions per particle at the previous
    /// span's start)` if this one collapsed; then a new span starts.
    pub fn check(&mut self, world: &World) -> Option<f64> {
        let (c0, t0) = self.span_start;
        let dc = world.collisions - c0;
        if dc < self.n {
            return None;
        }
        let from = self.previous_start;
        self.previous_start = c0;
        self.span_start = (world.collisions, world.time());
        let expected = 2.0 * dc as f64 / (self.n as f64 * self.nu_unit * world.temperature().sqrt());
        (world.time() - t0 < 1e-3 * expected).then(|| from as f64 / self.n as f64)
    }
}

/// A function to call with a replica's collisions so far, which adds what is new to
/// `progress` (shared by the replicas, read by a progress display).
pub fn progress_counter(progress: Option<&AtomicU64>) -> impl FnMut(u64) + '_ {
    let mut done = 0u64;
    move |c: u64| {
        if let Some(p) = progress {
            p.fetch_add(c - done, Ordering::Relaxed);
        }
        done = c;
    }
}

/// Seed of replica r from the base seed (SplitMix64 finaliser: neighbouring bases give
/// unrelated streams).
pub fn replica_seed(base: u64, r: usize) -> u64 {
    let mut z = base.wrapping_add((r as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15));
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Build the initial world of a run.
pub fn initial_world(
    mix: &Mixture,
    velocities: VelocityInit,
    engine: EngineOptions,
    seed: u64,
) -> Result<World, InputError> {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let labels = init::species_labels(mix);
    let pos = if engine.drive.has_walls() {
        init::positions_between_walls(mix, &mut rng)?
    } else {
        init::positions_for(mix, &mut rng, engine.neighbours)?
    };
    let vel = init::velocities(mix, &labels, velocities, &mut rng);
    Ok(World::new(mix, labels, pos, vel, engine))
}

fn sample(world: &World, n: usize, t0: f64, phase: u8) -> Sample {
    let s = world.pairs.s;
    let ts: Vec<f64> = (0..s).map(|k| world.temperature_species(k)).collect();
    let t = world.temperature();
    Sample {
        collisions_per_particle: world.collisions as f64 / n as f64,
        time: world.time(),
        temperature: t,
        gamma: if s >= 2 { ts[0] / ts[1] } else { 1.0 },
        species_temperature: ts,
        ln_t_over_t0: (t / t0).ln(),
        phase,
    }
}

/// Step until `target` collisions; false if the system ran out of events.
fn run_to(world: &mut World, target: u64, obs: &mut CollisionStats) -> bool {
    while world.collisions < target {
        match world.step() {
            Outcome::Collision(rec) => obs.on_collision(&rec, world),
            Outcome::Internal | Outcome::Driven(_) => {}
            Outcome::Idle => return false,
        }
    }
    true
}

/// Run the protocol on one replica. `progress` counts collisions done (for a progress bar).
pub fn run(
    mix: &Mixture,
    protocol: &HcsProtocol,
    velocities: VelocityInit,
    engine: EngineOptions,
    seed: u64,
    progress: Option<&AtomicU64>,
) -> Result<RunResult, InputError> {
    let setup = std::time::Instant::now();
    let mut world = initial_world(mix, velocities, engine, seed)?;
    let setup_seconds = setup.elapsed().as_secs_f64();
    let n = world.len();
    let s = mix.num_species();
    let t0 = world.temperature();
    let e0 = world.kinetic_energy();
    let cooling = !mix.is_elastic();
    let mut all = CollisionStats::start(&world);
    let mut series = Vec::with_capacity(protocol.haff_samples + protocol.gamma_samples);
    let mut tick = progress_counter(progress);

    let mut watch = CollapseWatch::new(mix, &world);
    let mut collapsed = None;

    // Phase one: the Haff fit.
    let haff_end = (protocol.haff_collisions * n as f64).ceil() as u64;
    for k in 1..=protocol.haff_samples {
        let target = (k as f64 * protocol.haff_collisions * n as f64 / protocol.haff_samples as f64).ceil() as u64;
        // At most one sample per collision: with fewer collisions than samples, targets repeat.
        if target <= world.collisions {
            continue;
        }
        if !run_to(&mut world, target, &mut all) {
            break;
        }
        series.push(sample(&world, n, t0, 1));
        tick(world.collisions);
        if cooling && collapsed.is_none() {
            if let Some(from) = watch.check(&world) {
                collapsed = Some(from);
                series.retain(|x| x.collisions_per_particle <= from);
                break;
            }
        }
    }
    let xs: Vec<f64> = series.iter().map(|s| s.collisions_per_particle).collect();
    let ys: Vec<f64> = series.iter().map(|s| s.ln_t_over_t0).collect();
    let (intercept, slope) = if xs.len() >= 2 {
        linear_fit(&xs, &ys)
    } else {
        (f64::NAN, f64::NAN)
    };
    if collapsed.is_none() {
        run_to(&mut world, haff_end, &mut all);
    }

    // Phase two: γ sampling under the Haff check.
    let mut window = CollisionStats::start(&world);
    let mut stopped_at = None;
    let first_gamma = series.len();
    let gamma_samples = if collapsed.is_some() { 0 } else { protocol.gamma_samples };
    for k in 1..=gamma_samples {
        let target =
            haff_end + (k as f64 * protocol.gamma_collisions * n as f64 / protocol.gamma_samples as f64).ceil() as u64;
        // A repeated target (fewer collisions in the window than samples) would sample the same
        // state again: skip it, so a short window is sampled after every collision.
        if target <= world.collisions {
            continue;
        }
        let ok = run_to(&mut world, target, &mut window);
        // The whole-run statistics see the window's collisions too.
        let smp = sample(&world, n, t0, 2);
        if cooling {
            let expected = intercept + slope * smp.collisions_per_particle;
            if (smp.ln_t_over_t0 - expected).abs() > protocol.haff_tolerance * expected.abs() {
                stopped_at = Some(smp.collisions_per_particle);
                break;
            }
        }
        series.push(smp);
        tick(world.collisions);
        if cooling {
            if let Some(from) = watch.check(&world) {
                collapsed = Some(from);
                let keep = first_gamma + series[first_gamma..].partition_point(|x| x.collisions_per_particle <= from);
                series.truncate(keep);
                break;
            }
        }
        if !ok {
            break;
        }
    }
    let gammas: Vec<f64> = series[first_gamma..].iter().map(|s| s.gamma).collect();
    let (ratios, ratios_sem) = temperature_ratios(&series[first_gamma..], s);
    // Merge the window into the whole-run counts.
    let mut collisions_by_pair = Vec::new();
    let mut energy_lost_by_pair = Vec::new();
    for a in 0..s {
        for b in a..s {
            let k = a * s + b;
            collisions_by_pair.push(all.count[k] + window.count[k]);
            energy_lost_by_pair.push((all.energy_lost[k] + window.energy_lost[k]) / e0);
        }
    }
    Ok(RunResult {
        seed,
        gamma_mean: mean(&gammas),
        gamma_sem: block_sem(&gammas),
        samples: gammas.len(),
        haff_slope: slope,
        haff_intercept: intercept,
        haff_checked: cooling,
        stopped_early: stopped_at.is_some() || collapsed.is_some(),
        stopped_at_collisions_per_particle: stopped_at,
        collapsed_at_collisions_per_particle: collapsed,
        collisions: world.collisions,
        events: world.events_processed,
        setup_seconds,
        temperature_ratios: ratios,
        temperature_ratios_sem: ratios_sem,
        // A collapse's endless collisions at a standing clock make the collisional pressure
        // meaningless: none is reported then.
        compressibility: if collapsed.is_some() {
            f64::NAN
        } else {
            window.compressibility()
        },
        collisions_by_pair,
        energy_lost_by_pair,
        series,
    })
}

/// Replicas averaged: γ over the replicas that took samples (a replica that collapsed or left
/// the Haff line before its first sample has none, and made the mean NaN, null in JSON, before).
#[derive(Clone, Debug, Serialize)]
pub struct Summary {
    pub gamma_mean: f64,
    /// Standard deviation of the replica means.
    pub gamma_std: f64,
    /// Standard error of `gamma_mean` from the replicas' own standard errors.
    pub gamma_sem: f64,
    pub replicas: usize,
    /// Replicas with at least one γ sample: those `gamma_mean` averages.
    pub replicas_sampled: usize,
    pub stopped_early: usize,
    /// Replicas that fell into inelastic collapse (counted in `stopped_early` too).
    pub collapsed: usize,
    pub collisions: u64,
}

pub fn summarise(runs: &[RunResult]) -> Summary {
    let sampled: Vec<&RunResult> = runs.iter().filter(|r| r.samples > 0).collect();
    let g: Vec<f64> = sampled.iter().map(|r| r.gamma_mean).collect();
    let sem = (sampled.iter().map(|r| r.gamma_sem * r.gamma_sem).sum::<f64>()).sqrt() / sampled.len() as f64;
    Summary {
        gamma_mean: mean(&g),
        gamma_std: std_dev(&g),
        gamma_sem: sem,
        replicas: runs.len(),
        replicas_sampled: sampled.len(),
        stopped_early: runs.iter().filter(|r| r.stopped_early).count(),
        collapsed: runs
            .iter()
            .filter(|r| r.collapsed_at_collisions_per_particle.is_some())
            .count(),
        collisions: runs.iter().map(|r| r.collisions).sum(),
    }
}
