//! Direct simulation Monte Carlo of the homogeneous Enskog equation for s species (Bird's
//! no-time-counter scheme), as used by Montanero and Garzó, Granular Matter 4, 17 (2002), to
//! test the first Sonine approximation: DSMC solves the kinetic equation exactly (to its
//! statistical and time-step errors), so DSMC − theory is the Sonine error and MD − DSMC the
//! error of the Enskog equation itself.
//!
//! Rates: a particle of species i collides with species j at the Enskog rate
//! n_j χ_ij σ_ij² ∫dσ̂ Θ(σ̂·g)(σ̂·g) = n_j χ_ij π σ_ij² g (DHGD02 Eq. 3.2a with the χ_ij of
//! Eq. 3.4a; χ = 1 at φ = 0, the Boltzmann equation). In a step Δt, for each pair type,
//! M = N_i N_j χ_ij π σ_ij² g_max Δt / V candidate pairs are drawn (N_i(N_i−1)/2 for i = j) and
//! each is accepted with probability g/g_max; the impact direction then has density
//! ∝ Θ(σ̂·ĝ)(σ̂·ĝ), i.e. cos θ = √U. The collision rule is the MD one, with α_ij.
//!
//! States: HCS (after each step all velocities are rescaled by one factor to T = 1: the scaled
//! HCS, whose time step is then a fixed fraction of the mean free time — tied to the cooling),
//! Gaussian thermostat (the same scaled dynamics: DHGD02 Sec. V), white noise (every particle
//! receives a Gaussian velocity increment of variance 2DΔt per component each step, the same for
//! every species, D fixed from the Enskog estimate for T = 1).

use crate::error::{num, InputError};
use crate::mixture::check_mass_ratio;
use crate::protocol::driven::Mode;
use crate::protocol::stats::{block_sem, mean};
use crate::theory::{self, Approx, Driving, Kinetic};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, StandardNormal};
use rand_xoshiro::Xoshiro256PlusPlus;
use serde::Serialize;
use std::f64::consts::PI;

/// Run parameters.
#[derive(Clone, Debug, Serialize)]
pub struct DsmcParams {
    pub particles: usize,
    /// Time step in mean free times (Enskog collision time at T = 1).
    pub dt: f64,
    /// Collisions per particle (total / N) discarded before measuring.
    pub warmup: f64,
    /// Collisions per particle measured.
    pub collisions: f64,
    /// Samples over the measurement (every sample is one step apart at least).
    pub samples: usize,
    /// Speed histogram bins (in units of the thermal speed, up to 4).
    pub bins: usize,
    pub seed: u64,
    /// White noise only: its strength D (each step adds a velocity of variance 2DΔt per
    /// component to every particle) [default: the Enskog estimate that holds T = 1].
    pub noise: Option<f64>,
}

impl Default for DsmcParams {
    fn default() -> Self {
        DsmcParams {
            particles: 100_000,
            dt: 0.05,
            warmup: 20.0,
            collisions: 100.0,
            samples: 1000,
            bins: 40,
            seed: 2002,
            noise: None,
        }
    }
}

impl DsmcParams {
    pub fn validate(&self) -> Result<(), InputError> {
        if self.particles < 2 {
            return Err(InputError::range(
                "particles",
                self.particles,
                "at least 2 particles are needed",
            ));
        }
        // Below 1e-4 (500 times finer than the default) a run takes days; 1e-308 never ended.
        if !(self.dt.is_finite() && (1e-4..=1.0).contains(&self.dt)) {
            return Err(InputError::range("dt", num(self.dt), "1e-4 <= dt <= 1 mean free times"));
        }
        if !(self.collisions.is_finite() && self.collisions > 0.0 && self.warmup.is_finite() && self.warmup >= 0.0) {
            return Err(InputError::range(
                "collisions",
                self.collisions,
                "collisions > 0 and warmup >= 0 per particle",
            ));
        }
        if self.samples < 2 {
            return Err(InputError::range("samples", self.samples, "at least 2 samples"));
        }
        if let Some(d) = self.noise {
            if !(1e-100..=1e100).contains(&d) {
                return Err(InputError::range(
                    "noise",
                    num(d),
                    "DSMC takes a noise within 1e-100 ..= 1e100",
                ));
            }
        }
        Ok(())
    }
}

/// What a DSMC run measured, each with its standard error from block averages.
#[derive(Clone, Debug, Serialize)]
pub struct DsmcResult {
    /// T1/T2 (1 for one species).
    pub gamma: f64,
    pub gamma_sem: f64,
    /// T_i/T_s.
    pub temperature_ratios: Vec<f64>,
    pub temperature_ratios_sem: Vec<f64>,
    /// Sonine coefficients from ⟨v⁴⟩_i = (15/4)(2T_i/m_i)²(1 + c_i/2) (DHGD02 Eq. 3.8).
    pub c: Vec<f64>,
    pub c_sem: Vec<f64>,
    /// ζ* = ζ/(n v0 σ12²), ζ from the collisional energy loss rate (at T = 1 for the HCS).
    pub zeta_star: f64,
    pub zeta_star_sem: f64,
    pub particles: Vec<usize>,
    pub collisions: u64,
    pub steps: u64,
    /// The white noise's strength D (None for the HCS and the Gaussian thermostat).
    pub noise: Option<f64>,
    /// Theory (first Sonine approximation) for the same state, for comparison; None (null)
    /// where that approximation has no solution.
    pub gamma_sonine: Option<f64>,
    pub c_sonine: Option<Vec<f64>>,
    /// Speed distributions per species.
    #[serde(skip)]
    pub histograms: Vec<Vec<HistogramBin>>,
}

/// One bin of a species' speed distribution, c = v/√(2T_i/m_i) in [0, 4).
#[derive(Clone, Debug)]
pub struct HistogramBin {
    pub c: f64,
    /// Measured probability density of c, with its block-averaged standard error.
    pub measured: f64,
    pub measured_sem: f64,
    /// The first Sonine form with the measured c_i, and the Maxwellian.
    pub sonine: f64,
    pub maxwell: f64,
}

struct Species {
    mass: f64,
    /// Velocities, one per particle.
    v: Vec<[f64; 3]>,
}

/// The widest ratio of two masses DSMC takes. The time step is a fraction of the mean free
/// time at the mixture's temperature, and the light species of a large mass ratio runs far
/// colder (T_2/T ~ m2/m1 in the HCS): its collisions take ever more steps, √(m1/m2) of them
/// (10⁴ particles, 120 collisions per particle: 4 820 steps at m1/m2 = 1, 11 717 at 10²,
/// 100 571 at 10⁴). A default run took 35 s at 10⁴ and 98 s at 10⁵ (2.8 % under the Sonine γ
/// there, 1.6 of its standard errors); at 10⁸, where the theory now has a state, hours.
pub const MASS_RATIO_MAX: f64 = 1e4;

/// Run DSMC for the mixture `k` (its number densities and χ_ij set the rates).
pub fn run(k: &Kinetic, mode: Mode, p: &DsmcParams) -> Result<DsmcResult, InputError> {
    p.validate()?;
    let s = k.s;
    check_mass_ratio(
        &k.mass,
        MASS_RATIO_MAX,
        "DSMC takes mass ratios within 1e-4 ..= 1e4 (its steps per collision grow as the square root of the mass ratio: a default run takes 35 s at 1e4, 98 s at 1e5); `granmix theory` takes them to 1e50",
    )?;
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(p.seed);
    let n_tot: f64 = k.n.iter().sum();
    // Particles per species ∝ n_i, each at least 1.
    let mut counts: Vec<usize> =
        k.n.iter()
            .map(|ni| ((ni / n_tot) * p.particles as f64).round().max(1.0) as usize)
            .collect();
    let assigned: usize = counts[..s - 1].iter().sum();
    counts[s - 1] = p.particles.saturating_sub(assigned).max(1);
    let total: usize = counts.iter().sum();
    // Simulated volume: N/n. At φ = 1e-308 it was infinite and no collision ever came.
    let volume = total as f64 / n_tot;
    if !volume.is_finite() {
        return Err(InputError::range(
            "phi",
            num(k.phi),
            "DSMC takes phi = 0 (the Boltzmann limit) or a phi whose density is a finite number",
        ));
    }
    let mut sp: Vec<Species> = (0..s)
        .map(|i| {
            let sd = (1.0 / k.mass[i]).sqrt();
            let v = (0..counts[i])
                .map(|_| {
                    let mut c = [0.0; 3];
                    for x in &mut c {
                        let z: f64 = StandardNormal.sample(&mut rng);
                        *x = sd * z;
                    }
                    c
                })
                .collect();
            Species { mass: k.mass[i], v }
        })
        .collect();
    remove_momentum(&mut sp);
    rescale_to(&mut sp, 1.0);
    // Mean free time at T = 1 (mole-fraction average of the Enskog frequencies).
    let nu = k.collision_frequency(1.0);
    let dt = p.dt / nu;
    let driving = match mode {
        Mode::Hcs | Mode::Gaussian => Driving::Hcs,
        Mode::Stochastic => Driving::Stochastic,
        Mode::Wall => {
            return Err(InputError::range(
                "driving",
                "wall",
                "DSMC is homogeneous: hcs, gaussian or stochastic",
            ))
        }
    };
    // The first Sonine state, for comparison and for the noise that holds T ≈ 1. Where that
    // approximation has no solution (its c_i grow without bound, as for a light species far
    // colder than a heavy one: m1/m2 = 2.8e-3, σ1/σ2 = 2.84, x_1 = 0.95, white noise), the
    // noise comes from the Maxwellian estimate instead: it sets only the temperature the
    // steady state settles at (T ∝ D^(2/3)); γ and the c_i DSMC measures do not depend on it.
    let sonine = theory::solve(k, driving, Approx::Sonine).ok();
    let reference = match &sonine {
        Some(st) => st.clone(),
        None => theory::solve(k, driving, Approx::Maxwell)
            .map_err(|e| InputError::range("driving", format!("{driving:?}"), &format!("no theory state: {e}")))?,
    };
    let noise = if mode == Mode::Stochastic {
        let m = k.all_moments(&reference.temperatures);
        let z = k.cooling_rates(&reference.temperatures, &reference.c, &m);
        let d = z[0] * reference.temperatures[0] / (2.0 * k.mass[0]);
        // Checked for a noise given too: without loss the noise heats without end.
        if d.is_nan() || d <= 0.0 {
            return Err(InputError::range(
                "alpha",
                1,
                "white noise needs inelastic collisions for a steady state",
            ));
        }
        if let Some(given) = p.noise {
            // The noise holds T = (D/d)^(2/3), d the noise that holds T = 1, and the step, a
            // fraction dt of the mean free time at T = 1, is dt √T of the mean free time
            // there: it must stay within dt's own range (--noise 1e50 asked for ~10³⁰
            // candidates a step and aborted).
            let step = p.dt * (given / d).powf(1.0 / 3.0);
            if !(1e-4..=1.0).contains(&step) {
                return Err(InputError::range(
                    "noise",
                    num(given),
                    &format!(
                        "at dt = {} this noise's steady state would take steps of {step:.1e} of its mean free time, outside 1e-4 ..= 1: a noise within {:.1e} ..= {:.1e}",
                        p.dt,
                        d * (1e-4 / p.dt).powi(3),
                        d * (1.0 / p.dt).powi(3)
                    ),
                ));
            }
        }
        Some(p.noise.unwrap_or(d))
    } else if let Some(d) = p.noise {
        return Err(InputError::range(
            "noise",
            num(d),
            "a noise strength applies to --driving stochastic only",
        ));
    } else {
        None
    };
    let mut gmax = vec![0.0f64; s * s];
    for i in 0..s {
        for j in 0..s {
            gmax[i * s + j] = 5.0 * (2.0 / k.mass[i] + 2.0 / k.mass[j]).sqrt();
        }
    }
    // A pair type far faster than the mixture's mean free time (σ1/σ2 = 1e9 gave ~1e28) would
    // take more candidates a step than memory holds: refuse above 100 N.
    for i in 0..s {
        for j in i..s {
            let pairs = counts[i] as f64 * counts[j] as f64;
            let sig = k.sigma_ij(i, j);
            let m = pairs * k.chi[i * s + j] * PI * sig * sig * gmax[i * s + j] * dt / volume;
            if m.is_nan() || m > 100.0 * total as f64 {
                return Err(InputError::range(
                    "dt",
                    num(p.dt),
                    &format!(
                        "pair {}{} would take {m:.3e} candidate collisions a step, more than 100 per particle: its rate is far above the mixture's mean free time (sizes or masses too disparate for DSMC at this dt); a smaller dt",
                        i + 1,
                        j + 1
                    ),
                ));
            }
        }
    }
    // Fractional candidate counts carried between steps (NTC remainder).
    let mut carry = vec![0.0f64; s * s];
    // Pair types (i ≤ j) and their collision constants: μ_ji(1+α), μ_ij(1+α), (1−α²)m_ij/2.
    let types: Vec<(usize, usize)> = (0..s).flat_map(|i| (i..s).map(move |j| (i, j))).collect();
    let consts: Vec<(f64, f64, f64)> = types
        .iter()
        .map(|&(i, j)| {
            let (mi, mj, alpha) = (k.mass[i], k.mass[j], k.alpha[i * s + j]);
            (
                mj / (mi + mj) * (1.0 + alpha),
                mi / (mi + mj) * (1.0 + alpha),
                0.5 * (1.0 - alpha * alpha) * mi * mj / (mi + mj),
            )
        })
        .collect();
    let mut order: Vec<u16> = Vec::new();
    let mut collisions = 0u64;
    let mut steps = 0u64;
    let warm_target = (p.warmup * total as f64) as u64;
    let meas_target = warm_target + (p.collisions * total as f64) as u64;
    let sample_every = ((meas_target - warm_target) / p.samples as u64).max(1);
    let mut next_sample = warm_target + sample_every;
    let (mut ratios, mut cs): (Vec<Vec<f64>>, Vec<Vec<f64>>) = (vec![Vec::new(); s], vec![Vec::new(); s]);
    let mut gammas = Vec::new();
    let mut zetas = Vec::new();
    let mut zeta_dt = 0.0;
    let mut time_since = 0.0;
    // Mixture temperature (exact bookkeeping in cooling runs, measured with noise).
    let mut t_now = 1.0;
    let bins = p.bins.max(1);
    let cmax = 4.0;
    // Per sample and species, the speed histogram (for block-averaged errors per bin).
    let mut hist: Vec<Vec<Vec<f64>>> = vec![Vec::new(); s];
    while collisions < meas_target {
        // Collisions of one step. The candidates of all pair types are processed in a random
        // interleaved order: a fixed order (11, then 12, then 22) would let one species' like
        // collisions always act first and bias γ at O(Δt) (0.4 % at Δt = 0.05, seen in tests).
        let mut lost = 0.0;
        order.clear();
        for (t, &(i, j)) in types.iter().enumerate() {
            let key = i * s + j;
            let pairs = if i == j {
                counts[i] as f64 * (counts[i] as f64 - 1.0) / 2.0
            } else {
                counts[i] as f64 * counts[j] as f64
            };
            let sig = k.sigma_ij(i, j);
            let m = pairs * k.chi[key] * PI * sig * sig * gmax[key] * dt / volume + carry[key];
            let cand = m.floor() as usize;
            carry[key] = m - cand as f64;
            order.extend(std::iter::repeat_n(t as u16, cand));
        }
        order.shuffle(&mut rng);
        for &t in &order {
            let (i, j) = types[t as usize];
            let key = i * s + j;
            let (ki, kj, loss) = consts[t as usize];
            let a = rng.gen_range(0..counts[i]);
            let b = if i == j {
                let mut b = rng.gen_range(0..counts[j] - 1);
                if b >= a {
                    b += 1;
                }
                b
            } else {
                rng.gen_range(0..counts[j])
            };
            let va = sp[i].v[a];
            let vb = sp[j].v[b];
            let g = [va[0] - vb[0], va[1] - vb[1], va[2] - vb[2]];
            let gn = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt();
            if gn > gmax[key] {
                gmax[key] = gn;
            }
            if rng.gen::<f64>() * gmax[key] >= gn {
                continue;
            }
            // Impact direction: cos θ = √U about ĝ, uniform azimuth.
            let n = impact_direction(&g, gn, &mut rng);
            let sg = n[0] * g[0] + n[1] * g[1] + n[2] * g[2];
            for (c, nc) in n.iter().enumerate() {
                sp[i].v[a][c] -= ki * sg * nc;
                sp[j].v[b][c] += kj * sg * nc;
            }
            lost += loss * sg * sg;
            collisions += 1;
        }
        steps += 1;
        // ζ dt = (energy lost) / ((3/2) N T) over the step, T at the step's start; ζ ∝ √T, so
        // ζ(T = 1) = ζ(T)/√T.
        zeta_dt += lost / (1.5 * total as f64 * t_now) / t_now.sqrt();
        time_since += dt;
        match noise {
            Some(d) => {
                let sd = (2.0 * d * dt).sqrt();
                for spc in &mut sp {
                    for v in &mut spc.v {
                        for c in v.iter_mut() {
                            let z: f64 = StandardNormal.sample(&mut rng);
                            *c += sd * z;
                        }
                    }
                }
            }
            None => {
                // The energy is known exactly from the losses; back to T = 1 (one O(N) pass)
                // once it has fallen by 2 %, so the time step stays a fixed fraction of the
                // mean free time.
                t_now -= lost / (1.5 * total as f64);
                if t_now < 0.98 {
                    rescale_to(&mut sp, 1.0);
                    t_now = 1.0;
                }
            }
        }
        if collisions >= next_sample && collisions <= meas_target {
            next_sample += sample_every;
            let u = cm_velocity(&sp);
            let ts: Vec<f64> = sp.iter().map(|x| species_temperature(x, u)).collect();
            for i in 0..s {
                ratios[i].push(ts[i] / ts[s - 1]);
                let v4: f64 = sp[i]
                    .v
                    .iter()
                    .map(|v| {
                        let w = [v[0] - u[0], v[1] - u[1], v[2] - u[2]];
                        let w2 = w[0] * w[0] + w[1] * w[1] + w[2] * w[2];
                        w2 * w2
                    })
                    .sum::<f64>()
                    / counts[i] as f64;
                let th = 2.0 * ts[i] / sp[i].mass;
                cs[i].push(2.0 * (v4 / (3.75 * th * th) - 1.0));
                let mut h = vec![0.0; bins];
                let width = cmax / bins as f64;
                for v in &sp[i].v {
                    let w = [v[0] - u[0], v[1] - u[1], v[2] - u[2]];
                    let c = ((w[0] * w[0] + w[1] * w[1] + w[2] * w[2]) / th).sqrt();
                    let b = (c / cmax * bins as f64) as usize;
                    if b < bins {
                        h[b] += 1.0 / (counts[i] as f64 * width);
                    }
                }
                hist[i].push(h);
            }
            gammas.push(if s >= 2 { ts[0] / ts[1] } else { 1.0 });
            zetas.push(zeta_dt / time_since);
            if noise.is_some() {
                // With noise T fluctuates about its steady value: re-measure it.
                t_now = temperature(&sp);
            }
            zeta_dt = 0.0;
            time_since = 0.0;
        }
    }
    let (m1, m2) = (k.mass[0], k.mass[1.min(s - 1)]);
    let v0 = (2.0 * (m1 + m2) / (m1 * m2)).sqrt();
    let s12 = k.sigma_ij(0, 1.min(s - 1));
    let scale = n_tot * v0 * s12 * s12;
    let histograms = (0..s)
        .map(|i| {
            let c_i = mean(&cs[i]);
            (0..bins)
                .map(|b| {
                    let w = cmax / bins as f64;
                    let c = (b as f64 + 0.5) * w;
                    let series: Vec<f64> = hist[i].iter().map(|h| h[b]).collect();
                    let maxwell = 4.0 / PI.sqrt() * c * c * (-c * c).exp();
                    let sonine = maxwell * (1.0 + 0.25 * c_i * (c.powi(4) - 5.0 * c * c + 3.75));
                    HistogramBin {
                        c,
                        measured: mean(&series),
                        measured_sem: block_sem(&series),
                        sonine,
                        maxwell,
                    }
                })
                .collect()
        })
        .collect();
    Ok(DsmcResult {
        gamma: mean(&gammas),
        gamma_sem: block_sem(&gammas),
        temperature_ratios: ratios.iter().map(|r| mean(r)).collect(),
        temperature_ratios_sem: ratios.iter().map(|r| block_sem(r)).collect(),
        c: cs.iter().map(|c| mean(c)).collect(),
        c_sem: cs.iter().map(|c| block_sem(c)).collect(),
        zeta_star: mean(&zetas) / scale,
        zeta_star_sem: block_sem(&zetas) / scale,
        particles: counts,
        collisions,
        steps,
        noise,
        gamma_sonine: sonine.as_ref().map(|st| st.gamma),
        c_sonine: sonine.map(|st| st.c),
        histograms,
    })
}

/// A unit vector with density ∝ Θ(σ̂·ĝ)(σ̂·ĝ) on the sphere: cos θ = √U about ĝ.
fn impact_direction<R: Rng>(g: &[f64; 3], gn: f64, rng: &mut R) -> [f64; 3] {
    let e = [g[0] / gn, g[1] / gn, g[2] / gn];
    // An orthonormal pair perpendicular to e.
    let a = if e[0].abs() < 0.9 {
        [1.0, 0.0, 0.0]
    } else {
        [0.0, 1.0, 0.0]
    };
    let mut p = [
        e[1] * a[2] - e[2] * a[1],
        e[2] * a[0] - e[0] * a[2],
        e[0] * a[1] - e[1] * a[0],
    ];
    let pn = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
    for x in &mut p {
        *x /= pn;
    }
    let q = [
        e[1] * p[2] - e[2] * p[1],
        e[2] * p[0] - e[0] * p[2],
        e[0] * p[1] - e[1] * p[0],
    ];
    let ct = rng.gen::<f64>().sqrt();
    let st = (1.0 - ct * ct).max(0.0).sqrt();
    let ph = rng.gen::<f64>() * 2.0 * PI;
    let (c, s) = (ph.cos(), ph.sin());
    [0, 1, 2].map(|k| ct * e[k] + st * (c * p[k] + s * q[k]))
}

fn cm_velocity(sp: &[Species]) -> [f64; 3] {
    let mut p = [0.0; 3];
    let mut m = 0.0;
    for s in sp {
        for v in &s.v {
            for k in 0..3 {
                p[k] += s.mass * v[k];
            }
        }
        m += s.mass * s.v.len() as f64;
    }
    p.map(|x| x / m)
}

fn species_temperature(s: &Species, u: [f64; 3]) -> f64 {
    let e: f64 =
        s.v.iter()
            .map(|v| (0..3).map(|k| (v[k] - u[k]).powi(2)).sum::<f64>())
            .sum();
    s.mass * e / (3.0 * s.v.len() as f64)
}

fn temperature(sp: &[Species]) -> f64 {
    let u = cm_velocity(sp);
    let n: usize = sp.iter().map(|s| s.v.len()).sum();
    sp.iter()
        .map(|s| species_temperature(s, u) * s.v.len() as f64)
        .sum::<f64>()
        / n as f64
}

fn remove_momentum(sp: &mut [Species]) {
    let u = cm_velocity(sp);
    for s in sp.iter_mut() {
        for v in &mut s.v {
            for k in 0..3 {
                v[k] -= u[k];
            }
        }
    }
}

fn rescale_to(sp: &mut [Species], t: f64) {
    let f = (t / temperature(sp)).sqrt();
    for s in sp.iter_mut() {
        for v in &mut s.v {
            for x in v.iter_mut() {
                *x *= f;
            }
        }
    }
}
