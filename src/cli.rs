//! Command-line interface (clap derive). The binary in `main.rs` only parses and dispatches.

use crate::edmd::init::VelocityInit;
use crate::edmd::NeighbourMethod;
use crate::protocol::driven::Mode;
use crate::theory::{Approx, Driving};
use clap::{Args, Parser, Subcommand};
use std::path::PathBuf;

#[derive(Debug, Parser)]
#[command(
    name = "granmix",
    version,
    about = "Kinetic temperatures of granular mixtures: event-driven MD and Enskog theory"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
#[allow(clippy::large_enum_variant)] // parsed once; boxing buys nothing
pub enum Command {
    /// Event-driven MD: the paper's HCS protocol (Sec. IV), or a driven steady state (--driving).
    Simulate(SimulateArgs),
    /// Enskog kinetic theory of the temperature ratios (Sonine or Maxwellian approximation).
    Theory(TheoryArgs),
    /// Reproduce Figs. 1–7 of the paper: CSV data, SVG and PNG plots, and REPORT.md.
    Reproduce(ReproduceArgs),
    /// Run a parameter sweep from a TOML file: parallel, resumable, shardable.
    Sweep(SweepArgs),
    /// DSMC of the homogeneous Enskog equation: the exact Enskog γ and c_i.
    Dsmc(DsmcArgs),
    /// Engine throughput: collisions per second of one thread.
    Bench(BenchArgs),
}

/// The mixture, in the paper's binary parametrisation or from a TOML file.
#[derive(Debug, Clone, Default, Args)]
pub struct MixtureArgs {
    /// TOML configuration file (schema in README.md); flags override its values.
    #[arg(long, value_name = "FILE.toml")]
    pub config: Option<PathBuf>,
    /// m1/m2 [default: 8]
    #[arg(long, allow_negative_numbers = true)]
    pub mass_ratio: Option<f64>,
    /// σ1/σ2 [default: 1]
    #[arg(long, allow_negative_numbers = true)]
    pub size_ratio: Option<f64>,
    /// φ1/φ2 [default: 1]
    #[arg(long, allow_negative_numbers = true)]
    pub phi_ratio: Option<f64>,
    /// Total solid volume fraction φ, 0 < φ < 0.5 [default: 0.1]
    #[arg(long, allow_negative_numbers = true)]
    pub phi: Option<f64>,
    /// Restitution coefficient of every pair, 0 < α ≤ 1 [default: 0.8]
    #[arg(long, allow_negative_numbers = true)]
    pub alpha: Option<f64>,
    /// α11 (overrides --alpha for 1–1 collisions)
    #[arg(long, allow_negative_numbers = true)]
    pub alpha11: Option<f64>,
    /// α22
    #[arg(long, allow_negative_numbers = true)]
    pub alpha22: Option<f64>,
    /// α12
    #[arg(long, allow_negative_numbers = true)]
    pub alpha12: Option<f64>,
    /// Total number of particles N [default: 1000]
    #[arg(short = 'n', long)]
    pub particles: Option<usize>,
}

#[derive(Debug, Clone, Default, Args)]
pub struct SimulateArgs {
    #[command(flatten)]
    pub mixture: MixtureArgs,
    /// Base random seed [default: 2002]; the same seed gives the same result, bit for bit.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Independent replicas, averaged [default: 3]
    #[arg(long)]
    pub replicas: Option<usize>,
    /// Write one time-series CSV per replica and summary.json into this folder.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Print the summary as JSON on standard output.
    #[arg(long)]
    pub json: bool,
    /// Phase one length in collisions per particle [default: 10]
    #[arg(long, allow_negative_numbers = true)]
    pub haff_collisions: Option<f64>,
    /// Samples of ln(T/T0) in phase one [default: 1000]
    #[arg(long)]
    pub haff_samples: Option<usize>,
    /// Longest γ window in collisions per particle [default: 200]
    #[arg(long, allow_negative_numbers = true)]
    pub gamma_collisions: Option<f64>,
    /// Samples of γ in the window [default: 50000]
    #[arg(long)]
    pub gamma_samples: Option<usize>,
    /// Largest relative departure of ln(T/T0) from the Haff fit [default: 0.05]
    #[arg(long, allow_negative_numbers = true)]
    pub haff_tolerance: Option<f64>,
    /// Neighbour structure: cell grids, neighbour lists with a shell, or brute force
    /// [default: auto = cells below φ = 0.32, lists from there on; for unequal sizes from
    /// φ = 0.25 to 0.30 by the size ratio (README.md)]
    #[arg(long, value_enum)]
    pub neighbours: Option<NeighbourMethod>,
    /// Neighbour-list shell width relative to the smallest diameter, the same for every sphere,
    /// > 0 [default: 0.08/φ within 0.1–0.5, times 1 + min(r − 1, 0.5) for a size ratio r > 1]
    #[arg(long)]
    pub shell: Option<f64>,
    /// Initial velocity distribution [default: uniform]
    #[arg(long, value_enum)]
    pub velocities: Option<VelocityInit>,
    /// The state: free cooling (the paper's protocol), Gaussian or white-noise thermostat, or a
    /// vibrating wall [default: hcs]
    #[arg(long, value_enum)]
    pub driving: Option<Mode>,
    /// White noise: strength D of the random acceleration, ⟨ξξ⟩ = 2D δ(t−t') [default: from --target-temperature]
    #[arg(long, allow_negative_numbers = true)]
    pub noise: Option<f64>,
    /// White noise: temperature that fixes D through Enskog theory [default: 1]
    #[arg(long, allow_negative_numbers = true)]
    pub target_temperature: Option<f64>,
    /// White noise: mean time between kicks of a particle, in mean free times [default: 0.3]
    #[arg(long, allow_negative_numbers = true)]
    pub kick_interval: Option<f64>,
    /// Wall: speed v_w of the sawtooth driving wall at z = 0 [default: 1]
    #[arg(long, allow_negative_numbers = true)]
    pub wall_speed: Option<f64>,
    /// Wall: the wall at z = L is elastic or also driving [default: elastic]
    #[arg(long, value_enum)]
    pub top_wall: Option<TopWall>,
    /// Wall: number of z bins of the profiles [default: 20]
    #[arg(long)]
    pub bins: Option<usize>,
}

/// The wall at z = L in wall-driven runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum TopWall {
    Elastic,
    Driving,
}

#[derive(Debug, Clone, Args)]
pub struct BenchArgs {
    /// Collisions per particle timed in each segment.
    #[arg(long, default_value_t = 50.0)]
    pub collisions: f64,
    /// System sizes N, comma separated [default: 1000], e.g. --sizes 1000,32000,1000000
    #[arg(long, value_delimiter = ',')]
    pub sizes: Vec<usize>,
    /// Collisions per particle run before timing (after the set-up)
    #[arg(long, default_value_t = 5.0)]
    pub warmup: f64,
    /// Timed segments per state (consecutive, same run): the median is reported, and the best
    #[arg(long, default_value_t = 3)]
    pub repeat: usize,
    /// Only the states whose name contains this text (or any of several, comma separated),
    /// e.g. --case "phi=0.45" or --case "phi=0.2,binary"
    #[arg(long)]
    pub case: Option<String>,
    /// Neighbour structure [default: the engine's choice for each state]
    #[arg(long, value_enum)]
    pub neighbours: Option<NeighbourMethod>,
    /// Shell width of the neighbour lists relative to the smallest diameter [default: the
    /// engine's choice]
    #[arg(long)]
    pub shell: Option<f64>,
    /// Print {"results": [...]} as JSON.
    #[arg(long)]
    pub json: bool,
    /// Time every state and size in turn, one segment of each per round, in one process,
    /// every segment of `--collisions` per particle of the largest N: ratios between states
    /// and between sizes then hold while the shared machine's speed drifts. Peak memory is
    /// not reported per state (all are alive at once).
    #[arg(long)]
    pub alternate: bool,
    /// Skip timing the memory's latency before and after the run, and with --alternate
    /// before each round (~0.3 s each on a quiet machine; recorded as
    /// `machine.load_latency_ns` in the JSON and a line of the table's head: the figures at
    /// N = 10⁶ follow it).
    #[arg(long)]
    pub no_memory_probe: bool,
}

#[derive(Debug, Clone, Args)]
pub struct TheoryArgs {
    #[command(flatten)]
    pub mixture: MixtureArgs,
    /// The state: homogeneous cooling, Gaussian or stochastic (white-noise) thermostat.
    #[arg(long, value_enum, default_value = "hcs")]
    pub driving: Driving,
    /// First Sonine approximation or Maxwellians (c_i = 0).
    #[arg(long, value_enum, default_value = "sonine")]
    pub approx: Approx,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
    /// Sweep one parameter: NAME=FROM:TO:STEPS, NAME one of mass-ratio, size-ratio, phi-ratio,
    /// phi, alpha; prints a CSV table.
    #[arg(long, value_name = "NAME=FROM:TO:STEPS")]
    pub sweep: Option<String>,
    /// Geometric instead of linear spacing for --sweep.
    #[arg(long)]
    pub log: bool,
}

#[derive(Debug, Clone, Args)]
pub struct SweepArgs {
    /// The sweep file (schema in README.md).
    #[arg(value_name = "FILE.toml")]
    pub file: PathBuf,
    /// Run only the K-th of N deterministic shares of the tasks (e.g. a SLURM array index).
    #[arg(long, value_name = "K/N")]
    pub shard: Option<String>,
    /// Join the shard files into the sweep's output instead of running anything.
    #[arg(long, conflicts_with = "shard")]
    pub merge: bool,
}

#[derive(Debug, Clone, Args)]
pub struct ReproduceArgs {
    /// Figures to make: fig1 … fig7, or all.
    #[arg(value_name = "FIGURE", default_values_t = vec!["all".to_string()])]
    pub figures: Vec<String>,
    /// Output folder.
    #[arg(long, value_name = "DIR", default_value = "reproduction")]
    pub out: PathBuf,
    /// Fewer points, replicas and samples (what the tests use).
    #[arg(long)]
    pub quick: bool,
}

#[derive(Debug, Clone, Args)]
pub struct DsmcArgs {
    /// The mixture; -n/--particles is the number of DSMC particles [default: 100000].
    #[command(flatten)]
    pub mixture: MixtureArgs,
    /// The state.
    #[arg(long, value_enum, default_value = "hcs")]
    pub driving: Mode,
    /// Random seed [default: 2002]
    #[arg(long)]
    pub seed: Option<u64>,
    /// Time step in mean free times [default: 0.05]
    #[arg(long, allow_negative_numbers = true)]
    pub dt: Option<f64>,
    /// Collisions per particle measured [default: 100]
    #[arg(long, allow_negative_numbers = true)]
    pub collisions: Option<f64>,
    /// Collisions per particle discarded first [default: 20]
    #[arg(long, allow_negative_numbers = true)]
    pub warmup: Option<f64>,
    /// White noise: its strength D, ⟨ξξ⟩ = 2D δ(t−t') [default: the Enskog estimate for T = 1]
    #[arg(long, allow_negative_numbers = true)]
    pub noise: Option<f64>,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
    /// Write the velocity histograms (CSV) and summary.json into this folder.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
}
