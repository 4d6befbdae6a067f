//! Driven steady states in MD (the paper treats them in theory only, Sec. V and the Appendix):
//! white-noise thermostat, Gaussian thermostat, and the vibrating wall.
//!
//! Steady states are detected, not assumed: the run proceeds in windows of `window` collisions
//! per particle, and is steady once the mean temperature of a window agrees with that of the
//! window before within 3 combined standard errors (block averages). Then γ, T and every T_i
//! are sampled `samples` times over `collisions` collisions per particle, with standard errors
//! from block averaging.
//!
//! The Gaussian thermostat, a force λ(t) m v with one λ for every particle, holds T fixed: for
//! hard spheres it leaves every path straight and only changes the speed along it, by the same
//! factor for all particles. Its trajectory is therefore the free-cooling trajectory seen with
//! the clock dt_G = dt √(T(t)/T0) and velocities scaled by √(T0/T(t)) (DHGD02 Sec. V: "identical
//! to the HCS in scaled variables"). granmix integrates exactly that: the same collision sequence
//! as the HCS run of the same seed, T ≡ T0, and the thermostat's clock integrated over the
//! samples (T changes by ~0.1 % between samples, so the clock is good to ~10⁻⁴).

use super::hcs::{self, HcsProtocol, RunResult, Sample};
use super::stats::{block_sem, mean};
use crate::edmd::init::VelocityInit;
use crate::edmd::{Drive, EngineOptions, Outcome, World};
use crate::error::{num, InputError};
use crate::mixture::{check_scale, Mixture};
use crate::theory::{self, Approx, Driving, Kinetic};
use serde::Serialize;
use std::f64::consts::PI;
use std::sync::atomic::AtomicU64;

/// The four states `simulate --driving` offers.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, serde::Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Mode {
    /// Free cooling with the paper's protocol.
    Hcs,
    /// Gaussian thermostat (T held fixed).
    Gaussian,
    /// White-noise thermostat, equal acceleration covariance for every species.
    Stochastic,
    /// Vibrating wall at z = 0, periodic in x and y.
    Wall,
}

/// The parameters of the driven states.
#[derive(Clone, Debug, Serialize)]
pub struct DriveParams {
    /// Noise strength D (⟨ξξ⟩ = 2D δ(t−t')); None: chosen from the target temperature.
    pub noise: Option<f64>,
    /// Target temperature for choosing D (Enskog estimate D = ζ_1T_1/2m_1 at T = target).
    pub target_temperature: f64,
    /// Mean time between kicks of a particle, in mean free times (Enskog collision time).
    pub kick_interval: f64,
    /// Wall speed v_w, in units of √(T0/m2).
    pub wall_speed: f64,
    pub top_driving: bool,
    /// z bins of the wall profiles.
    pub bins: usize,
    /// Steady-state test window, in collisions per particle.
    pub window: f64,
    /// Give up if not steady after this many collisions per particle.
    pub max_warmup: f64,
}

impl Default for DriveParams {
    fn default() -> Self {
        DriveParams {
            noise: None,
            target_temperature: 1.0,
            kick_interval: 0.3,
            wall_speed: 1.0,
            top_driving: false,
            bins: 20,
            window: 10.0,
            max_warmup: 1000.0,
        }
    }
}

impl DriveParams {
    pub fn validate(&self) -> Result<(), InputError> {
        let pos = |name: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(InputError::range(name, num(v), "must be a finite number > 0"))
            }
        };
        let scale = |name: &str, v: f64| pos(name, v).and_then(|_| check_scale(name, v));
        if let Some(d) = self.noise {
            scale("noise", d)?;
        }
        scale("target-temperature", self.target_temperature)?;
        pos("kick-interval", self.kick_interval)?;
        if self.kick_interval < 1e-3 {
            return Err(InputError::range(
                "kick-interval",
                num(self.kick_interval),
                "at least 1e-3 mean free times (at most 1000 kicks per particle between collisions)",
            ));
        }
        scale("wall-speed", self.wall_speed)?;
        // A sphere leaving a wall 10²⁰ times faster than the thermal speed of the start (1)
        // crosses the box in less than the clock's round-off: the run stood still (10¹⁶ ran).
        if self.wall_speed > 1e10 {
            return Err(InputError::range(
                "wall-speed",
                num(self.wall_speed),
                "at most 1e10 (in units of the starting thermal speed, 1)",
            ));
        }
        pos("window", self.window)?;
        if self.bins < 3 {
            return Err(InputError::range("bins", self.bins, "at least 3 bins"));
        }
        Ok(())
    }
}

/// What a driven run measured.
#[derive(Clone, Debug, Serialize)]
pub struct DrivenResult {
    pub seed: u64,
    pub gamma_mean: f64,
    pub gamma_sem: f64,
    pub samples: usize,
    pub temperature: f64,
    pub temperature_sem: f64,
    pub species_temperatures: Vec<f64>,
    pub species_temperatures_sem: Vec<f64>,
    /// T_i/T_s over the window and their standard errors, as `RunResult::temperature_ratios`.
    pub temperature_ratios: Vec<f64>,
    pub temperature_ratios_sem: Vec<f64>,
    /// Collisions per particle at which the steady state was detected.
    pub steady_at_collisions_per_particle: f64,
    pub collisions: u64,
    pub events: u64,
    /// Wall time of the set-up (as `RunResult::setup_seconds`).
    pub setup_seconds: f64,
    /// Noise strength used (white noise) and kicks per particle per unit time.
    pub noise: Option<f64>,
    pub kick_rate: Option<f64>,
    /// Over the measuring window: energy put in (kicks or walls), lost in collisions, and the
    /// change of kinetic energy, per particle.
    pub energy_input: f64,
    pub energy_lost: f64,
    pub energy_change: f64,
    /// Wall runs: γ and φ in the bulk (the middle half of the box), and the white-noise Enskog γ
    /// at the bulk density and composition (the large-v_w limit of the appendix, Eq. 5.3).
    pub bulk_gamma: Option<f64>,
    pub bulk_gamma_sem: Option<f64>,
    pub bulk_phi: Option<f64>,
    pub bulk_gamma_theory: Option<f64>,
    /// Wall runs: z profiles.
    #[serde(skip)]
    pub profile: Vec<ProfileBin>,
    #[serde(skip)]
    pub series: Vec<Sample>,
}

/// One z bin of a wall run, time-averaged.
#[derive(Clone, Debug)]
pub struct ProfileBin {
    pub z: f64,
    /// Number density per species.
    pub density: Vec<f64>,
    /// Temperature per species (m⟨v²⟩/3).
    pub temperature: Vec<f64>,
}

/// Enskog collision frequency per particle at temperature `t` (see `Kinetic::collision_frequency`).
pub fn collision_frequency(mix: &Mixture, t: f64) -> f64 {
    kinetic(mix).collision_frequency(t)
}

fn kinetic(mix: &Mixture) -> Kinetic {
    let s = mix.num_species();
    let x: Vec<f64> = mix.species.iter().map(|sp| sp.count as f64).collect();
    let alpha: Vec<f64> = (0..s * s).map(|k| mix.alpha_ij(k / s, k % s)).collect();
    Kinetic::new(
        mix.species.iter().map(|sp| sp.mass).collect(),
        mix.species.iter().map(|sp| sp.diameter).collect(),
        &x,
        mix.phi(),
        alpha,
    )
}

/// The white-noise strength that gives temperature `t` in Enskog theory: D = ζ_i T_i/(2m_i)
/// (DHGD02 after Eq. 5.2), the same for every species in the steady state.
pub fn noise_for_temperature(mix: &Mixture, t: f64) -> Result<f64, InputError> {
    let k = kinetic(mix);
    // Where the first Sonine approximation has no white-noise state (its c_i grow without
    // bound), the Maxwellian estimate sets the noise: it fixes only the temperature the run
    // settles at, not γ (the steady state scales as T ∝ D^(2/3)), as in `dsmc::run`.
    let st = theory::solve(&k, Driving::Stochastic, Approx::Sonine)
        .or_else(|_| theory::solve(&k, Driving::Stochastic, Approx::Maxwell))
        .map_err(|e| InputError::range("target-temperature", t, &format!("no white-noise state: {e}")))?;
    let m = k.all_moments(&st.temperatures);
    let z = k.cooling_rates(&st.temperatures, &st.c, &m);
    // At T = 1: D = ζ_1 T_1/(2 m_1); ζ ∝ √T, so D ∝ T^{3/2}.
    let d = z[0] * st.temperatures[0] / (2.0 * k.mass[0]) * t.powf(1.5);
    if !(d.is_finite() && d > 0.0) {
        return Err(InputError::range(
            "target-temperature",
            t,
            "needs inelastic collisions (alpha < 1) to fix the noise",
        ));
    }
    Ok(d)
}

fn sample(world: &World, n: usize, t0: f64, phase: u8, time: f64, t_scale: f64) -> Sample {
    let s = world.pairs.s;
    let ts: Vec<f64> = (0..s).map(|k| world.temperature_species(k) * t_scale).collect();
    let t = world.temperature() * t_scale;
    Sample {
        collisions_per_particle: world.collisions as f64 / n as f64,
        time,
        temperature: t,
        gamma: if s >= 2 { ts[0] / ts[1] } else { 1.0 },
        species_temperature: ts,
        ln_t_over_t0: (t / t0).ln(),
        phase,
    }
}

/// Energy bookkeeping over a window.
#[derive(Default)]
struct Energy {
    input: f64,
    lost: f64,
}

/// Step to `target` collisions, keeping the energy balance.
fn run_to(world: &mut World, target: u64, energy: &mut Energy) -> bool {
    while world.collisions < target {
        match world.step() {
            Outcome::Collision(rec) => {
                energy.lost += rec.energy_lost;
            }
            Outcome::Driven(d) => energy.input += d.energy,
            Outcome::Internal => {}
            Outcome::Idle => return false,
        }
    }
    true
}

/// Run one driven replica (`Mode::Stochastic` or `Mode::Wall`). `progress` counts collisions
/// done (for a progress display), as in `hcs::run`.
#[allow(clippy::too_many_arguments)]
pub fn run(
    mix: &Mixture,
    mode: Mode,
    params: &DriveParams,
    protocol: &HcsProtocol,
    velocities: VelocityInit,
    engine: EngineOptions,
    seed: u64,
    progress: Option<&AtomicU64>,
) -> Result<DrivenResult, InputError> {
    let mut tick = hcs::progress_counter(progress);
    let n = mix.total_particles();
    let s = mix.num_species();
    let (drive, noise, rate) = match mode {
        Mode::Stochastic => {
            // Kick rate from the mean free time at the temperature the noise gives. A noise set
            // by hand holds T = (D/D(1))^{2/3} (D ∝ T^{3/2}); until the fifty-third session the
            // rate came from the target temperature, and --noise 1e-6 gave ~10⁴ kicks a
            // collision. Elastic collisions hold no temperature: the target stands in.
            let (d, t_est) = match params.noise {
                Some(d) if !mix.is_elastic() => {
                    let held = noise_for_temperature(mix, 1.0).map(|d1| (d / d1).powf(2.0 / 3.0));
                    (d, held.unwrap_or(params.target_temperature))
                }
                // Not from noise_for_temperature: at α = 1 its ζ is round-off, of either sign.
                Some(d) => (d, params.target_temperature),
                None => (
                    noise_for_temperature(mix, params.target_temperature)?,
                    params.target_temperature,
                ),
            };
            let rate = collision_frequency(mix, t_est) / params.kick_interval;
            (
                Drive::WhiteNoise {
                    d,
                    rate,
                    seed: hcs::replica_seed(seed, 7),
                },
                Some(d),
                Some(rate),
            )
        }
        Mode::Wall => (
            Drive::Walls {
                wall_speed: params.wall_speed,
                top_driving: params.top_driving,
            },
            None,
            None,
        ),
        Mode::Hcs | Mode::Gaussian => unreachable!("cooling states run through hcs::run"),
    };
    let engine = EngineOptions {
        drive,
        rescale: false,
        ..engine
    };
    let setup = std::time::Instant::now();
    let mut world = hcs::initial_world(mix, velocities, engine, seed)?;
    let setup_seconds = setup.elapsed().as_secs_f64();
    let t0 = world.temperature();
    let elastic = mix.is_elastic();
    let mut energy = Energy::default();
    let mut series = Vec::new();
    // A collapse freezes T, which would pass for a steady state: watch for it throughout.
    let mut watch = hcs::CollapseWatch::new(mix, &world);
    let collapsed = |at: f64| {
        let s = mix.num_species();
        let alpha = (0..s * s).map(|k| mix.alpha_ij(k / s, k % s)).fold(1.0, f64::min);
        InputError::Collapse { alpha, at }
    };
    // Warm-up: windows until T is stationary.
    let per_window = 100usize;
    let win = (params.window * n as f64).ceil() as u64;
    let mut prev: Option<(f64, f64)> = None;
    let steady_at;
    loop {
        let start = world.collisions;
        let mut temps = Vec::with_capacity(per_window);
        for k in 1..=per_window as u64 {
            // At most one sample per collision, as in the measurement below: with fewer than
            // 100 collisions a window (N < 10) a target would repeat and duplicate a sample.
            let target = start + k * win / per_window as u64;
            if target <= world.collisions {
                continue;
            }
            if !run_to(&mut world, target, &mut energy) {
                return Err(InputError::InitialState(
                    "the system ran out of events during warm-up".into(),
                ));
            }
            if !elastic {
                if let Some(at) = watch.check(&world) {
                    return Err(collapsed(at));
                }
            }
            let smp = sample(&world, n, t0, 1, world.time(), 1.0);
            // With elastic collisions nothing balances the heating and T grows for ever: test
            // γ for stationarity instead.
            temps.push(if elastic { smp.gamma } else { smp.temperature });
            series.push(smp);
            tick(world.collisions);
        }
        let cur = (mean(&temps), block_sem(&temps));
        if let Some(p) = prev {
            if (cur.0 - p.0).abs() < 3.0 * (cur.1 * cur.1 + p.1 * p.1).sqrt() {
                steady_at = world.collisions as f64 / n as f64;
                break;
            }
        }
        prev = Some(cur);
        if world.collisions as f64 / n as f64 > params.max_warmup {
            return Err(InputError::range(
                "max-warmup",
                params.max_warmup,
                "no steady state within this many collisions per particle: raise it or change the driving",
            ));
        }
    }
    // Measurement.
    let c0 = world.collisions;
    let e0 = world.kinetic_energy();
    energy = Energy::default();
    let l = mix.box_length;
    let bins = params.bins;
    let mut hist_n = vec![vec![0.0; s]; bins];
    let mut hist_e = vec![vec![0.0; s]; bins];
    let mut profile_samples = 0usize;
    // Samples actually taken: at most one per collision of the window.
    let window_collisions = (protocol.gamma_collisions * n as f64).ceil() as usize;
    let profile_every = (protocol.gamma_samples.min(window_collisions) / 500).max(1);
    let first = series.len();
    for k in 1..=protocol.gamma_samples {
        let target =
            c0 + (k as f64 * protocol.gamma_collisions * n as f64 / protocol.gamma_samples as f64).ceil() as u64;
        // At most one sample per collision (as in `hcs::run`): a repeated target is skipped.
        if target <= world.collisions {
            continue;
        }
        if !run_to(&mut world, target, &mut energy) {
            break;
        }
        if !elastic {
            if let Some(at) = watch.check(&world) {
                return Err(collapsed(at));
            }
        }
        series.push(sample(&world, n, t0, 2, world.time(), 1.0));
        tick(world.collisions);
        if mode == Mode::Wall && (series.len() - first) % profile_every == 0 {
            profile_samples += 1;
            for i in 0..n {
                let z = world.position(i)[2];
                let b = ((z / l * bins as f64) as usize).min(bins - 1);
                let sp = world.p.rec[i].species as usize;
                let v = world.velocity(i);
                hist_n[b][sp] += 1.0;
                hist_e[b][sp] += world.pairs.mass[sp] * (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
            }
        }
    }
    let meas = &series[first..];
    let col = |f: &dyn Fn(&Sample) -> f64| meas.iter().map(f).collect::<Vec<f64>>();
    let gam = col(&|x| x.gamma);
    let tt = col(&|x| x.temperature);
    let ts: Vec<Vec<f64>> = (0..s).map(|k| col(&|x| x.species_temperature[k])).collect();
    let energy_change = world.kinetic_energy() - e0;
    let (temperature_ratios, temperature_ratios_sem) = hcs::temperature_ratios(meas, s);
    let mut res = DrivenResult {
        seed,
        gamma_mean: mean(&gam),
        gamma_sem: block_sem(&gam),
        samples: gam.len(),
        temperature: mean(&tt),
        temperature_sem: block_sem(&tt),
        species_temperatures: ts.iter().map(|v| mean(v)).collect(),
        species_temperatures_sem: ts.iter().map(|v| block_sem(v)).collect(),
        temperature_ratios,
        temperature_ratios_sem,
        steady_at_collisions_per_particle: steady_at,
        collisions: world.collisions,
        events: world.events_processed,
        setup_seconds,
        noise,
        kick_rate: rate,
        energy_input: energy.input / n as f64,
        energy_lost: energy.lost / n as f64,
        energy_change: energy_change / n as f64,
        bulk_gamma: None,
        bulk_gamma_sem: None,
        bulk_phi: None,
        bulk_gamma_theory: None,
        profile: Vec::new(),
        series,
    };
    if mode == Mode::Wall && profile_samples > 0 {
        let vol = l * l * l / bins as f64;
        res.profile = (0..bins)
            .map(|b| ProfileBin {
                z: (b as f64 + 0.5) * l / bins as f64,
                density: (0..s)
                    .map(|sp| hist_n[b][sp] / (profile_samples as f64 * vol))
                    .collect(),
                temperature: (0..s)
                    .map(|sp| {
                        if hist_n[b][sp] > 0.0 {
                            hist_e[b][sp] / (3.0 * hist_n[b][sp])
                        } else {
                            f64::NAN
                        }
                    })
                    .collect(),
            })
            .collect();
        // Bulk: the middle half of the box.
        let bulk: Vec<usize> = (0..bins)
            .filter(|&b| (b as f64 + 0.5) / bins as f64 > 0.25 && (b as f64 + 0.5) / (bins as f64) < 0.75)
            .collect();
        let nsum: Vec<f64> = (0..s).map(|sp| bulk.iter().map(|&b| hist_n[b][sp]).sum()).collect();
        let esum: Vec<f64> = (0..s).map(|sp| bulk.iter().map(|&b| hist_e[b][sp]).sum()).collect();
        if s >= 2 && nsum[0] > 0.0 && nsum[1] > 0.0 {
            res.bulk_gamma = Some((esum[0] / nsum[0]) / (esum[1] / nsum[1]));
            let bulk_vol = vol * bulk.len() as f64 * profile_samples as f64;
            let phi: f64 = (0..s)
                .map(|sp| PI / 6.0 * mix.species[sp].diameter.powi(3) * nsum[sp] / bulk_vol)
                .sum();
            res.bulk_phi = Some(phi);
            let alpha: Vec<f64> = (0..s * s).map(|k| mix.alpha_ij(k / s, k % s)).collect();
            let k = Kinetic::new(
                mix.species.iter().map(|sp| sp.mass).collect(),
                mix.species.iter().map(|sp| sp.diameter).collect(),
                &nsum,
                phi.min(0.5),
                alpha,
            );
            // The appendix's large-v_w estimate (Eqs. A11–A12, giving 5.3); README.md says why
            // a wall of negligible amplitude need not approach it.
            res.bulk_gamma_theory = theory::solve(&k, Driving::Stochastic, Approx::Sonine)
                .ok()
                .map(|st| st.gamma);
            // Standard error of the bulk γ from per-sample bulk values is not kept; use the
            // relative error of the whole-box γ as an estimate.
            res.bulk_gamma_sem = res.bulk_gamma.map(|g| g * res.gamma_sem / res.gamma_mean);
        }
    }
    Ok(res)
}

/// The Gaussian thermostat: the HCS run of the same seed, seen on the thermostat's clock with
/// T ≡ T0. Returns the HCS result with its series converted (time → thermostat time, T → T0).
pub fn run_gaussian(
    mix: &Mixture,
    protocol: &HcsProtocol,
    velocities: VelocityInit,
    engine: EngineOptions,
    seed: u64,
    progress: Option<&AtomicU64>,
) -> Result<RunResult, InputError> {
    let mut r = hcs::run(mix, protocol, velocities, engine, seed, progress)?;
    // dt_G = dt √(T(t)/T0): integrate over the samples (T changes only at collisions; the
    // trapezoid rule on the sampled √T is accurate to the sample spacing).
    let t0 = 1.0;
    let mut tg = 0.0;
    let (mut last_t, mut last_sqrt) = (0.0, 1.0);
    for smp in &mut r.series {
        let sq = (smp.temperature / t0).sqrt();
        tg += 0.5 * (sq + last_sqrt) * (smp.time - last_t);
        last_t = smp.time;
        last_sqrt = sq;
        let f = t0 / smp.temperature;
        smp.time = tg;
        for ti in &mut smp.species_temperature {
            *ti *= f;
        }
        smp.temperature = t0;
        smp.ln_t_over_t0 = 0.0;
    }
    Ok(r)
}
