//! Run configuration: the TOML schema, the command-line overrides, and validation into a
//! `SimConfig`. Precedence: command line > config file > built-in default (the Fig. 1 case,
//! α = 0.8).
//!
//! The TOML schema (every key optional; unknown keys are rejected):
//!
//! ```toml
//! seed = 1              # base seed; replica r uses a seed derived from it
//! replicas = 3
//!
//! [mixture]
//! phi = 0.1             # total volume fraction, 0 < phi < 0.5
//! particles = 1000      # total N (with phi shares)
//! # Binary shorthand (the paper's parametrisation; species 2 has m = σ = 1):
//! mass_ratio = 8.0      # m1/m2
//! size_ratio = 1.0      # σ1/σ2
//! phi_ratio = 1.0       # φ1/φ2
//! alpha = 0.8           # every pair; alpha11, alpha22, alpha12 override single pairs
//! # Or any number of species (instead of the shorthand):
//! # [[mixture.species]]
//! # mass = 8.0
//! # diameter = 1.0
//! # phi = 0.05          # partial volume fraction φ_i (then particles = total N) ...
//! # count = 500         # ... or a particle count (then phi = total φ); one kind for all species
//! # alpha_matrix = [[0.8, 0.8], [0.8, 0.8]]   # symmetric, s × s (or alpha for all pairs)
//!
//! [protocol]            # the paper's HCS protocol (Sec. IV)
//! haff_collisions = 10.0
//! haff_samples = 1000
//! gamma_collisions = 200.0
//! gamma_samples = 50000
//! haff_tolerance = 0.05
//!
//! [engine]
//! neighbours = "auto"   # or "cells", "lists", "all-pairs"
//! shell = 0.2           # neighbour-list shell / smallest diameter [default: 0.08/φ within 0.1–0.5, ×1.5 for unequal sizes]
//! velocities = "uniform" # or "maxwell"
//! rescale = true
//! ```

use crate::cli::{MixtureArgs, SimulateArgs, TopWall};
use crate::edmd::init::VelocityInit;
use crate::edmd::{EngineOptions, NeighbourMethod};
use crate::error::InputError;
use crate::mixture::{check_mass_ratio, Amounts, Mixture, MixtureSpec};
use crate::protocol::driven::{self, DriveParams, Mode};
use crate::protocol::hcs::HcsProtocol;
use serde::Deserialize;
use std::path::{Path, PathBuf};

#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FileConfig {
    pub seed: Option<u64>,
    pub replicas: Option<usize>,
    pub mixture: Option<MixtureToml>,
    pub protocol: Option<ProtocolToml>,
    pub engine: Option<EngineToml>,
    pub drive: Option<DriveToml>,
}

#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DriveToml {
    pub mode: Option<Mode>,
    pub noise: Option<f64>,
    pub target_temperature: Option<f64>,
    pub kick_interval: Option<f64>,
    pub wall_speed: Option<f64>,
    pub top_wall: Option<TopWall>,
    pub bins: Option<usize>,
    pub window: Option<f64>,
    pub max_warmup: Option<f64>,
}

#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MixtureToml {
    pub phi: Option<f64>,
    pub particles: Option<usize>,
    pub mass_ratio: Option<f64>,
    pub size_ratio: Option<f64>,
    pub phi_ratio: Option<f64>,
    pub alpha: Option<f64>,
    pub alpha11: Option<f64>,
    pub alpha22: Option<f64>,
    pub alpha12: Option<f64>,
    pub alpha_matrix: Option<Vec<Vec<f64>>>,
    pub species: Option<Vec<SpeciesToml>>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SpeciesToml {
    pub mass: f64,
    pub diameter: f64,
    pub phi: Option<f64>,
    pub count: Option<usize>,
}

#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProtocolToml {
    pub haff_collisions: Option<f64>,
    pub haff_samples: Option<usize>,
    pub gamma_collisions: Option<f64>,
    pub gamma_samples: Option<usize>,
    pub haff_tolerance: Option<f64>,
}

#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EngineToml {
    pub neighbours: Option<NeighbourMethod>,
    pub shell: Option<f64>,
    pub velocities: Option<VelocityInit>,
    pub rescale: Option<bool>,
}

/// The neighbour-list shell width, if given, must be a positive number.
pub fn check_shell(shell: Option<f64>) -> Result<(), InputError> {
    match shell {
        Some(sh) if !(sh > 0.0 && sh.is_finite()) => Err(InputError::range(
            "shell",
            sh,
            "a positive number (shell width / smallest diameter)",
        )),
        _ => Ok(()),
    }
}

/// A validated `simulate` run.
#[derive(Clone, Debug)]
pub struct SimConfig {
    pub mixture: Mixture,
    pub protocol: HcsProtocol,
    pub engine: EngineOptions,
    pub velocities: VelocityInit,
    pub seed: u64,
    pub replicas: usize,
    pub mode: Mode,
    pub drive: DriveParams,
    /// Why the engine differs from what was asked for (`memory::fit_neighbours`), if it does.
    pub memory_note: Option<String>,
}

impl SimConfig {
    /// True for the steady driven states (white noise, walls); false for the cooling ones.
    pub fn is_steady(&self) -> bool {
        matches!(self.mode, Mode::Stochastic | Mode::Wall)
    }

    /// One replica of a cooling state: the HCS protocol, or the Gaussian thermostat (the same
    /// trajectory on the thermostat's clock). `progress` counts collisions (HCS only).
    pub fn run_cooling(
        &self,
        seed: u64,
        progress: Option<&std::sync::atomic::AtomicU64>,
    ) -> Result<crate::protocol::hcs::RunResult, InputError> {
        if self.mode == Mode::Gaussian {
            driven::run_gaussian(
                &self.mixture,
                &self.protocol,
                self.velocities,
                self.engine,
                seed,
                progress,
            )
        } else {
            crate::protocol::hcs::run(
                &self.mixture,
                &self.protocol,
                self.velocities,
                self.engine,
                seed,
                progress,
            )
        }
    }

    /// One replica of a steady driven state.
    pub fn run_steady(
        &self,
        seed: u64,
        progress: Option<&std::sync::atomic::AtomicU64>,
    ) -> Result<driven::DrivenResult, InputError> {
        driven::run(
            &self.mixture,
            self.mode,
            &self.drive,
            &self.protocol,
            self.velocities,
            self.engine,
            seed,
            progress,
        )
    }
}

pub const DEFAULT_SEED: u64 = 2002;

/// Read and parse a TOML config file; errors are one line with the line number.
pub fn read_file(path: &Path) -> Result<FileConfig, InputError> {
    read_toml(path)
}

/// Read and parse any TOML file into `T`; errors are one line, with the line number.
pub fn read_toml<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T, InputError> {
    let err = |message: String| InputError::Config {
        path: path.display().to_string(),
        message,
    };
    let text = std::fs::read_to_string(path).map_err(|e| err(e.to_string()))?;
    toml::from_str::<T>(&text).map_err(|e| {
        let msg = e.message().replace('\n', " ");
        // Line of the span's start: one more than the line breaks before it.
        match e.span().map(|s| {
            text.as_bytes()[..s.start.min(text.len())]
                .iter()
                .filter(|&&b| b == b'\n')
                .count()
                + 1
        }) {
            Some(l) => err(format!("line {l}: {msg}")),
            None => err(msg),
        }
    })
}

/// The MD mixture from the file's [mixture] table and the command line.
pub fn resolve_mixture(file: &FileConfig, args: &MixtureArgs) -> Result<Mixture, InputError> {
    Mixture::new(&resolve_spec(file, args)?)
}

/// The mixture spec (not yet validated) from the file's [mixture] table and the command line.
pub fn resolve_spec(file: &FileConfig, args: &MixtureArgs) -> Result<MixtureSpec, InputError> {
    let empty = MixtureToml::default();
    let m = file.mixture.as_ref().unwrap_or(&empty);
    let phi = args.phi.or(m.phi).unwrap_or(0.1);
    let particles = args.particles.or(m.particles).unwrap_or(1000);
    let shorthand_given = args.mass_ratio.is_some()
        || args.size_ratio.is_some()
        || args.phi_ratio.is_some()
        || m.mass_ratio.is_some()
        || m.size_ratio.is_some()
        || m.phi_ratio.is_some();
    let spec = if let Some(species) = &m.species {
        if shorthand_given {
            return Err(InputError::range(
                "mixture.species",
                format!("{} species", species.len()),
                "give either [[mixture.species]] or mass_ratio/size_ratio/phi_ratio, not both",
            ));
        }
        let s = species.len();
        if s > 1 << 16 {
            return Err(InputError::range(
                "mixture.species",
                format!("{s} species"),
                "at most 65536 species (a particle record keeps its species in 16 bits)",
            ));
        }
        let counts: Option<Vec<usize>> = species.iter().map(|sp| sp.count).collect();
        let phis: Option<Vec<f64>> = species.iter().map(|sp| sp.phi).collect();
        let (amounts, phi) = match (counts, phis) {
            (Some(c), None) => (Amounts::Counts(c), phi),
            (None, Some(p)) => {
                let total: f64 = p.iter().sum();
                (Amounts::PhiShares(p), total)
            }
            _ => {
                return Err(InputError::range(
                    "mixture.species",
                    "mixed or missing amounts",
                    "every species needs exactly one of `count` or `phi`, the same kind for all",
                ))
            }
        };
        let alpha = alpha_matrix(s, m, args)?;
        MixtureSpec {
            masses: species.iter().map(|sp| sp.mass).collect(),
            diameters: species.iter().map(|sp| sp.diameter).collect(),
            amounts,
            phi,
            particles,
            alpha,
            binary_names: false,
        }
    } else {
        let alpha = alpha_matrix(2, m, args)?;
        MixtureSpec::binary(
            args.mass_ratio.or(m.mass_ratio).unwrap_or(8.0),
            args.size_ratio.or(m.size_ratio).unwrap_or(1.0),
            args.phi_ratio.or(m.phi_ratio).unwrap_or(1.0),
            phi,
            particles,
            alpha[0],
            alpha[3],
            alpha[1],
        )
    };
    Ok(spec)
}

/// The s × s restitution matrix: `alpha` for every pair, then single-pair overrides.
fn alpha_matrix(s: usize, m: &MixtureToml, args: &MixtureArgs) -> Result<Vec<f64>, InputError> {
    // Each value is checked under the name it was given by (`Mixture::new` checks the matrix
    // again, naming pairs by their place in it).
    let check = |name: &str, v: f64| {
        if v > 0.0 && v <= 1.0 {
            Ok(())
        } else {
            Err(InputError::range(
                name,
                v,
                "restitution coefficients must satisfy 0 < alpha <= 1",
            ))
        }
    };
    let base = args.alpha.or(m.alpha).unwrap_or(0.8);
    check("alpha", base)?;
    let mut a = vec![base; s * s];
    if let Some(mat) = &m.alpha_matrix {
        if args.alpha.is_some() || m.alpha.is_some() {
            return Err(InputError::range(
                "alpha_matrix",
                "given with alpha",
                "give either alpha or alpha_matrix, not both",
            ));
        }
        if mat.len() != s || mat.iter().any(|row| row.len() != s) {
            return Err(InputError::range(
                "alpha_matrix",
                format!("{} rows", mat.len()),
                &format!("must be {s} x {s}"),
            ));
        }
        for i in 0..s {
            for j in 0..s {
                a[i * s + j] = mat[i][j];
            }
        }
    }
    let overrides = [
        (0, 0, args.alpha11.or(m.alpha11), "alpha11"),
        (1, 1, args.alpha22.or(m.alpha22), "alpha22"),
        (0, 1, args.alpha12.or(m.alpha12), "alpha12"),
    ];
    for (i, j, v, name) in overrides {
        if let Some(v) = v {
            if s < 2 && (i == 1 || j == 1) {
                return Err(InputError::range(name, v, "needs at least two species"));
            }
            check(name, v)?;
            a[i * s + j] = v;
            a[j * s + i] = v;
        }
    }
    Ok(a)
}

/// Resolve `simulate`'s arguments (and config file) into a validated run.
pub fn resolve_simulate(args: &SimulateArgs) -> Result<SimConfig, InputError> {
    let file = match &args.mixture.config {
        Some(p) => read_file(p)?,
        None => FileConfig::default(),
    };
    resolve_simulate_from(&file, args)
}

/// The same from an already parsed file (sweeps parse theirs once).
pub fn resolve_simulate_from(file: &FileConfig, args: &SimulateArgs) -> Result<SimConfig, InputError> {
    let mixture = resolve_mixture(file, &args.mixture)?;
    let defaults = HcsProtocol::default();
    let p = file.protocol.clone().unwrap_or_default();
    let protocol = HcsProtocol {
        haff_collisions: args
            .haff_collisions
            .or(p.haff_collisions)
            .unwrap_or(defaults.haff_collisions),
        haff_samples: args.haff_samples.or(p.haff_samples).unwrap_or(defaults.haff_samples),
        gamma_collisions: args
            .gamma_collisions
            .or(p.gamma_collisions)
            .unwrap_or(defaults.gamma_collisions),
        gamma_samples: args.gamma_samples.or(p.gamma_samples).unwrap_or(defaults.gamma_samples),
        haff_tolerance: args
            .haff_tolerance
            .or(p.haff_tolerance)
            .unwrap_or(defaults.haff_tolerance),
    };
    protocol.validate()?;
    let e = file.engine.clone().unwrap_or_default();
    let engine = EngineOptions {
        neighbours: args
            .neighbours
            .or(e.neighbours)
            .unwrap_or(EngineOptions::default().neighbours),
        shell: args.shell.or(e.shell),
        rescale: e.rescale.unwrap_or(true),
        drive: crate::edmd::Drive::None,
    };
    check_shell(engine.shell)?;
    let velocities = args.velocities.or(e.velocities).unwrap_or(VelocityInit::Uniform);
    let replicas = args.replicas.or(file.replicas).unwrap_or(3);
    if replicas == 0 {
        return Err(InputError::range("replicas", 0, "at least 1 replica"));
    }
    // Replicas run in parallel, one per thread of the pool.
    let at_once = replicas.min(rayon::current_num_threads());
    let available = crate::memory::available_memory();
    let (engine, memory_note) = crate::memory::fit_neighbours(&mixture, &engine, at_once, available);
    crate::memory::check_engine_memory(&mixture, &engine, at_once, available)?;
    let d = file.drive.clone().unwrap_or_default();
    let dd = DriveParams::default();
    let mode = args.driving.or(d.mode).unwrap_or(Mode::Hcs);
    let drive = DriveParams {
        noise: args.noise.or(d.noise),
        target_temperature: args
            .target_temperature
            .or(d.target_temperature)
            .unwrap_or(dd.target_temperature),
        kick_interval: args.kick_interval.or(d.kick_interval).unwrap_or(dd.kick_interval),
        wall_speed: args.wall_speed.or(d.wall_speed).unwrap_or(dd.wall_speed),
        top_driving: args
            .top_wall
            .or(d.top_wall)
            .map_or(dd.top_driving, |t| t == TopWall::Driving),
        bins: args.bins.or(d.bins).unwrap_or(dd.bins),
        window: d.window.unwrap_or(dd.window),
        max_warmup: d.max_warmup.unwrap_or(dd.max_warmup),
    };
    drive.validate()?;
    check_driven_masses(&mixture, mode)?;
    if mode == Mode::Stochastic && drive.noise.is_none() && mixture.is_elastic() {
        return Err(InputError::range(
            "alpha",
            1,
            "white noise with elastic collisions has no steady temperature to aim at: give --noise D",
        ));
    }
    // φ as computed from the counts and box carries round-off (0.30000000000000004 for 0.3).
    if mode == Mode::Wall && mixture.phi() > 0.3 + 1e-9 {
        return Err(InputError::range(
            "phi",
            (mixture.phi() * 1e12).round() / 1e12,
            "wall runs are supported up to phi = 0.3",
        ));
    }
    Ok(SimConfig {
        mixture,
        protocol,
        engine,
        velocities,
        seed: args.seed.or(file.seed).unwrap_or(DEFAULT_SEED),
        replicas,
        mode,
        drive,
        memory_note,
    })
}

/// Where a run writes, if anywhere.
pub fn output_dir(args: &SimulateArgs) -> Option<PathBuf> {
    args.out.clone()
}

/// The widest mass ratio of a driven run (white noise or walls). White noise kicks every
/// particle at the rate of the mean free time at equal species temperatures, and the light
/// species of a large mass ratio runs far colder, colliding far less often: at N = 200 one
/// collision per particle took 0.04 s at m1/m2 = 10², 0.4 s at 10⁴, 27 s at 10⁸ and more
/// than 2 minutes at 10¹⁰ (nearly all of it kicks). Wall runs at α = 0.95 fell into
/// inelastic collapse at 10⁴ and beyond, and hung from 10⁴⁰ on.
pub const DRIVEN_MASS_RATIO_MAX: f64 = 1e4;

fn check_driven_masses(mixture: &Mixture, mode: Mode) -> Result<(), InputError> {
    if !matches!(mode, Mode::Stochastic | Mode::Wall) {
        return Ok(());
    }
    let m: Vec<f64> = mixture.species.iter().map(|sp| sp.mass).collect();
    check_mass_ratio(
        &m,
        DRIVEN_MASS_RATIO_MAX,
        "driven runs (white noise, walls) take mass ratios within 1e-4 ..= 1e4: beyond, white noise spends its time on kicks of the colder light species (27 s a collision per particle of 200 spheres at 1e8) and wall runs fell into inelastic collapse; the cooling state takes them to 1e200",
    )
}
