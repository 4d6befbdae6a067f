//! Parameter sweeps: the Cartesian product of parameter lists × replicas, for `simulate` or
//! `theory`, run in parallel, appended to a CSV as each task finishes (so an interrupted sweep
//! resumes where it stopped), shardable for cluster job arrays, and mergeable.
//!
//! A task is one (point, replica). Its seed depends only on the base seed, the point index and
//! the replica, so a task gives the same row whichever machine, shard or session runs it. When
//! a sweep completes, its CSV is rewritten sorted by (point, replica): interrupted-and-resumed,
//! uninterrupted and sharded-then-merged sweeps give the same file.
//!
//! Sweep file (TOML): the `simulate` schema (`seed`, `replicas`, `[mixture]`, `[protocol]`,
//! `[engine]`) plus
//! ```toml
//! kind = "simulate"            # or "theory"
//! output = "results.csv"       # default: the sweep file with extension .csv
//! driving = "hcs"              # theory only: hcs | gaussian | stochastic
//! approx = "sonine"            # theory only: sonine | maxwell
//! [grid]                       # one or more of the names below, each a list or a range
//! mass_ratio = [1.0, 2.0, 4.0]
//! alpha = { from = 0.6, to = 1.0, steps = 5 }     # `log = true` for geometric spacing
//! ```
//! Grid names: mass_ratio, size_ratio, phi_ratio, phi, alpha, particles.

use crate::cli::{MixtureArgs, SimulateArgs};
use crate::config::{self, FileConfig, MixtureToml};
use crate::error::InputError;
use crate::protocol::hcs::{self, RunResult};
use crate::theory::{self, Approx, Driving};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use rayon::prelude::*;
use serde::Deserialize;
use std::collections::{BTreeMap, BTreeSet};
use std::fs;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// Parameters a grid may vary, in the order they appear in the CSV.
pub const GRID_NAMES: [&str; 6] = ["mass_ratio", "size_ratio", "phi_ratio", "phi", "alpha", "particles"];

#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SweepKind {
    Simulate,
    Theory,
}

#[derive(Clone, Debug, Deserialize)]
#[serde(untagged)]
pub enum GridValues {
    List(Vec<f64>),
    Range(RangeSpec),
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RangeSpec {
    pub from: f64,
    pub to: f64,
    pub steps: usize,
    #[serde(default)]
    pub log: bool,
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepFile {
    pub kind: SweepKind,
    pub output: Option<PathBuf>,
    pub seed: Option<u64>,
    pub replicas: Option<usize>,
    pub driving: Option<Driving>,
    pub approx: Option<Approx>,
    pub mixture: Option<MixtureToml>,
    pub protocol: Option<config::ProtocolToml>,
    pub engine: Option<config::EngineToml>,
    /// simulate only: the driven state (`mode = "stochastic"`, …), as in simulate's config.
    pub drive: Option<config::DriveToml>,
    pub grid: BTreeMap<String, GridValues>,
}

/// A validated sweep.
#[derive(Clone, Debug)]
pub struct Sweep {
    pub kind: SweepKind,
    pub output: PathBuf,
    pub base: FileConfig,
    pub seed: u64,
    pub replicas: usize,
    pub driving: Driving,
    pub approx: Approx,
    /// (name, values) in `GRID_NAMES` order.
    pub grid: Vec<(String, Vec<f64>)>,
}

/// One unit of work.
#[derive(Clone, Debug, PartialEq)]
pub struct Task {
    pub point: usize,
    pub replica: usize,
    pub params: Vec<f64>,
}

fn bad(param: &str, value: impl std::fmt::Display, allowed: &str) -> InputError {
    InputError::range(param, value, allowed)
}

impl Sweep {
    /// Read and validate a sweep file.
    pub fn from_file(path: &Path) -> Result<Self, InputError> {
        let file: SweepFile = config::read_toml(path)?;
        let output = file.output.clone().unwrap_or_else(|| path.with_extension("csv"));
        Self::from_parts(file, output)
    }

    pub fn from_parts(file: SweepFile, output: PathBuf) -> Result<Self, InputError> {
        if file.grid.is_empty() {
            return Err(bad("grid", "empty", "give at least one parameter list under [grid]"));
        }
        let mut grid = Vec::new();
        for name in file.grid.keys() {
            if !GRID_NAMES.contains(&name.as_str()) {
                return Err(bad("grid", name, &format!("parameters are {}", GRID_NAMES.join(", "))));
            }
        }
        for name in GRID_NAMES {
            if let Some(v) = file.grid.get(name) {
                let values = match v {
                    GridValues::List(l) => l.clone(),
                    GridValues::Range(r) => {
                        if r.steps == 0 || !r.from.is_finite() || !r.to.is_finite() {
                            return Err(bad(&format!("grid.{name}"), r.steps, "steps >= 1 and finite from, to"));
                        }
                        if r.log && (r.from <= 0.0 || r.to <= 0.0) {
                            return Err(bad(
                                &format!("grid.{name}"),
                                r.from,
                                "log spacing needs from > 0 and to > 0",
                            ));
                        }
                        (0..r.steps)
                            .map(|k| {
                                let f = if r.steps == 1 {
                                    0.0
                                } else {
                                    k as f64 / (r.steps - 1) as f64
                                };
                                if r.log {
                                    (r.from.ln() + f * (r.to.ln() - r.from.ln())).exp()
                                } else {
                                    r.from + f * (r.to - r.from)
                                }
                            })
                            .collect()
                    }
                };
                if values.is_empty() {
                    return Err(bad(&format!("grid.{name}"), "[]", "at least one value"));
                }
                if name == "particles" && values.iter().any(|v| v.fract() != 0.0 || *v < 2.0) {
                    return Err(bad("grid.particles", format!("{values:?}"), "whole numbers >= 2"));
                }
                grid.push((name.to_string(), values));
            }
        }
        if file.kind == SweepKind::Theory && (file.protocol.is_some() || file.engine.is_some()) {
            return Err(bad(
                "protocol",
                "given",
                "[protocol] and [engine] apply to kind = \"simulate\" only",
            ));
        }
        let replicas = match file.kind {
            SweepKind::Theory => 1,
            SweepKind::Simulate => file.replicas.unwrap_or(3),
        };
        if replicas == 0 {
            return Err(bad("replicas", 0, "at least 1 replica"));
        }
        let sweep = Sweep {
            kind: file.kind,
            output,
            base: FileConfig {
                seed: None,
                replicas: None,
                mixture: file.mixture,
                protocol: file.protocol,
                engine: file.engine,
                drive: file.drive,
            },
            seed: file.seed.unwrap_or(config::DEFAULT_SEED),
            replicas,
            driving: file.driving.unwrap_or(Driving::Hcs),
            approx: file.approx.unwrap_or(Approx::Sonine),
            grid,
        };
        // Validate every point now, so a bad value is reported before any work starts.
        for t in sweep.tasks().iter().filter(|t| t.replica == 0) {
            sweep.check_point(&t.params)?;
        }
        Ok(sweep)
    }

    pub fn num_points(&self) -> usize {
        self.grid.iter().map(|(_, v)| v.len()).product()
    }

    /// All tasks, point-major; point indices run over the grid with the last name fastest.
    pub fn tasks(&self) -> Vec<Task> {
        let mut out = Vec::new();
        for p in 0..self.num_points() {
            let mut rem = p;
            let mut params = vec![0.0; self.grid.len()];
            for (k, (_, vals)) in self.grid.iter().enumerate().rev() {
                params[k] = vals[rem % vals.len()];
                rem /= vals.len();
            }
            for r in 0..self.replicas {
                out.push(Task {
                    point: p,
                    replica: r,
                    params: params.clone(),
                });
            }
        }
        out
    }

    fn mixture_args(&self, params: &[f64]) -> MixtureArgs {
        let mut a = MixtureArgs::default();
        for ((name, _), &v) in self.grid.iter().zip(params) {
            match name.as_str() {
                "mass_ratio" => a.mass_ratio = Some(v),
                "size_ratio" => a.size_ratio = Some(v),
                "phi_ratio" => a.phi_ratio = Some(v),
                "phi" => a.phi = Some(v),
                "alpha" => a.alpha = Some(v),
                "particles" => a.particles = Some(v as usize),
                _ => unreachable!("grid names are validated"),
            }
        }
        a
    }

    fn simulate_args(&self, params: &[f64]) -> SimulateArgs {
        SimulateArgs {
            mixture: self.mixture_args(params),
            replicas: Some(1),
            ..Default::default()
        }
    }

    fn check_point(&self, params: &[f64]) -> Result<(), InputError> {
        match self.kind {
            SweepKind::Simulate => config::resolve_simulate_from(&self.base, &self.simulate_args(params)).map(|_| ()),
            SweepKind::Theory => {
                theory::kinetic_from_spec(&config::resolve_spec(&self.base, &self.mixture_args(params))?).map(|_| ())
            }
        }
    }

    /// A text that changes whenever anything that affects the results changes.
    pub fn definition(&self) -> String {
        format!(
            "kind = {:?}\nseed = {}\nreplicas = {}\ndriving = {:?}\napprox = {:?}\ngrid = {:?}\nbase = {:?}\n",
            self.kind, self.seed, self.replicas, self.driving, self.approx, self.grid, self.base
        )
    }

    /// Seed of a task: a function of the base seed, the point and the replica only.
    pub fn task_seed(&self, t: &Task) -> u64 {
        hcs::replica_seed(hcs::replica_seed(self.seed, t.point), t.replica)
    }

    fn num_species(&self) -> usize {
        self.base
            .mixture
            .as_ref()
            .and_then(|m| m.species.as_ref())
            .map_or(2, |s| s.len())
    }

    /// The CSV header.
    pub fn header(&self) -> Vec<String> {
        let mut h = vec!["point".to_string(), "replica".to_string()];
        h.extend(self.grid.iter().map(|(n, _)| n.clone()));
        match self.kind {
            SweepKind::Simulate => h.extend(
                [
                    "seed",
                    "gamma_mean",
                    "gamma_sem",
                    "samples",
                    "haff_slope",
                    "stopped_early",
                    "stopped_at",
                    "collisions",
                    "compressibility",
                ]
                .map(String::from),
            ),
            SweepKind::Theory => {
                h.extend(["gamma", "zeta_star"].map(String::from));
                h.extend((1..=self.num_species()).map(|i| format!("c_{i}")));
            }
        }
        h
    }

    /// Run one task and format its CSV row.
    pub fn run_task(&self, t: &Task) -> anyhow::Result<Vec<String>> {
        let mut row = vec![t.point.to_string(), t.replica.to_string()];
        row.extend(t.params.iter().map(|v| v.to_string()));
        match self.kind {
            SweepKind::Simulate => {
                let cfg = config::resolve_simulate_from(&self.base, &self.simulate_args(&t.params))?;
                let seed = self.task_seed(t);
                if cfg.is_steady() {
                    let r = match cfg.run_steady(seed, None) {
                        // No steady state to measure: the row says where the collapse began,
                        // as a cooling run's does, and the sweep goes on.
                        Err(InputError::Collapse { at, .. }) => {
                            row.extend([
                                seed.to_string(),
                                String::new(),
                                String::new(),
                                "0".to_string(),
                                String::new(),
                                true.to_string(),
                                at.to_string(),
                                String::new(),
                                String::new(),
                            ]);
                            return Ok(row);
                        }
                        r => r?,
                    };
                    // A steady state: no Haff fit, never stopped early, no compressibility kept.
                    row.extend([
                        seed.to_string(),
                        r.gamma_mean.to_string(),
                        r.gamma_sem.to_string(),
                        r.samples.to_string(),
                        String::new(),
                        false.to_string(),
                        String::new(),
                        r.collisions.to_string(),
                        String::new(),
                    ]);
                    return Ok(row);
                }
                let r: RunResult = cfg.run_cooling(seed, None)?;
                row.extend([
                    seed.to_string(),
                    r.gamma_mean.to_string(),
                    r.gamma_sem.to_string(),
                    r.samples.to_string(),
                    r.haff_slope.to_string(),
                    r.stopped_early.to_string(),
                    r.stopped_at_collisions_per_particle
                        .or(r.collapsed_at_collisions_per_particle)
                        .map_or(String::new(), |v| v.to_string()),
                    r.collisions.to_string(),
                    r.compressibility.to_string(),
                ]);
            }
            SweepKind::Theory => {
                let k = theory::kinetic_from_spec(&config::resolve_spec(&self.base, &self.mixture_args(&t.params))?)?;
                // A point without a state (the first Sonine balance can have no root: its c_i
                // grow without bound) gets empty cells, and the sweep goes on.
                match theory::solve(&k, self.driving, self.approx) {
                    Ok(st) => {
                        row.extend([st.gamma.to_string(), st.zeta_star.to_string()]);
                        row.extend(st.c.iter().map(|c| c.to_string()));
                    }
                    Err(theory::TheoryError::NoSolution(_)) => {
                        row.extend((0..2 + k.s).map(|_| String::new()));
                    }
                }
            }
        }
        Ok(row)
    }
}

/// `K/N` with 1 ≤ K ≤ N.
pub fn parse_shard(text: &str) -> Result<(usize, usize), InputError> {
    let err = || bad("shard", text, "expected K/N with 1 <= K <= N, e.g. 3/10");
    let (k, n) = text.split_once('/').ok_or_else(err)?;
    let (k, n): (usize, usize) = (
        k.trim().parse().map_err(|_| err())?,
        n.trim().parse().map_err(|_| err())?,
    );
    if k == 0 || n == 0 || k > n {
        return Err(err());
    }
    Ok((k, n))
}

/// Output file of a shard: `results.csv` → `results.shard3-of-10.csv`.
pub fn shard_path(output: &Path, shard: (usize, usize)) -> PathBuf {
    let stem = output
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    output.with_file_name(format!("{stem}.shard{}-of-{}.csv", shard.0, shard.1))
}

/// Rows already in a CSV with this header (a torn last line is dropped), keyed by
/// (point, replica).
fn read_rows(path: &Path, header: &[String]) -> anyhow::Result<BTreeMap<(usize, usize), Vec<String>>> {
    let mut rows = BTreeMap::new();
    if !path.exists() {
        return Ok(rows);
    }
    let text = fs::read_to_string(path)?;
    let mut lines = text.split_inclusive('\n');
    let Some(first) = lines.next() else { return Ok(rows) };
    let got: Vec<String> = first.trim_end().split(',').map(String::from).collect();
    if got != header {
        anyhow::bail!(
            "{} exists with other columns ({}); move it away or choose another output",
            path.display(),
            first.trim_end()
        );
    }
    for line in lines {
        // Only complete lines (a run killed mid-write leaves no newline) with every column.
        if !line.ends_with('\n') {
            break;
        }
        let rec: Vec<String> = line.trim_end().split(',').map(String::from).collect();
        if rec.len() != header.len() {
            continue;
        }
        if let (Ok(p), Ok(r)) = (rec[0].parse(), rec[1].parse()) {
            rows.insert((p, r), rec);
        }
    }
    Ok(rows)
}

/// Write rows sorted, atomically (temporary file, then rename).
fn write_sorted(path: &Path, header: &[String], rows: &BTreeMap<(usize, usize), Vec<String>>) -> anyhow::Result<()> {
    let tmp = path.with_extension(format!("csv.tmp-{}", std::process::id()));
    {
        let mut w = csv::Writer::from_path(&tmp)?;
        w.write_record(header)?;
        for r in rows.values() {
            w.write_record(r)?;
        }
        w.flush()?;
    }
    fs::rename(&tmp, path)?;
    Ok(())
}

/// What a run of a sweep did.
#[derive(Debug)]
pub struct Outcome {
    pub output: PathBuf,
    pub tasks: usize,
    pub already_done: usize,
    pub ran: usize,
}

/// Run the sweep (or one shard of it), resuming from what the output already holds.
pub fn run(sweep: &Sweep, shard: Option<(usize, usize)>, progress: bool) -> anyhow::Result<Outcome> {
    let header = sweep.header();
    let output = match shard {
        Some(s) => shard_path(&sweep.output, s),
        None => sweep.output.clone(),
    };
    if let Some(dir) = output.parent().filter(|d| !d.as_os_str().is_empty()) {
        fs::create_dir_all(dir)?;
    }
    let mine: Vec<Task> = sweep
        .tasks()
        .into_iter()
        .enumerate()
        .filter(|(i, _)| shard.is_none_or(|(k, n)| i % n == k - 1))
        .map(|(_, t)| t)
        .collect();
    // The sweep's definition beside its output: resuming under a different definition (other
    // protocol, grid or seed with the same columns) would mix results, so it is refused.
    let spec_path = output.with_extension("spec");
    let spec = sweep.definition();
    match fs::read_to_string(&spec_path) {
        Ok(old) if old != spec && output.exists() => anyhow::bail!(
            "{} holds results of a different sweep (see {}); move both away or choose another output",
            output.display(),
            spec_path.display()
        ),
        _ => fs::write(&spec_path, &spec)?,
    }
    let done = read_rows(&output, &header)?;
    let todo: Vec<&Task> = mine
        .iter()
        .filter(|t| !done.contains_key(&(t.point, t.replica)))
        .collect();
    // Rewrite what is there cleanly (drops a torn line), then append as tasks finish.
    write_sorted(&output, &header, &done)?;
    let file = fs::OpenOptions::new().append(true).open(&output)?;
    let writer = Mutex::new(csv::WriterBuilder::new().has_headers(false).from_writer(file));
    let bar = if progress && std::io::stderr().is_terminal() {
        ProgressBar::new(todo.len() as u64)
    } else {
        ProgressBar::with_draw_target(Some(todo.len() as u64), ProgressDrawTarget::hidden())
    };
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} tasks, {elapsed} elapsed, ETA {eta}").expect("template"),
    );
    let results: Vec<anyhow::Result<()>> = todo
        .par_iter()
        .map(|t| {
            let row = sweep.run_task(t)?;
            let mut w = writer.lock().expect("writer lock");
            w.write_record(&row)?;
            w.flush()?;
            bar.inc(1);
            Ok(())
        })
        .collect();
    bar.finish_and_clear();
    drop(writer);
    for r in results {
        r?;
    }
    let all = read_rows(&output, &header)?;
    write_sorted(&output, &header, &all)?;
    Ok(Outcome {
        output,
        tasks: mine.len(),
        already_done: done.len(),
        ran: todo.len(),
    })
}

/// Join the shard files of a sweep into its output; returns the number of tasks still missing.
pub fn merge(sweep: &Sweep) -> anyhow::Result<(PathBuf, usize, usize)> {
    let header = sweep.header();
    let dir = match sweep.output.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let stem = sweep
        .output
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let prefix = format!("{stem}.shard");
    let mut rows = read_rows(&sweep.output, &header)?;
    let mut shards = 0;
    for entry in fs::read_dir(&dir)? {
        let path = entry?.path();
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        if name.starts_with(&prefix) && name.ends_with(".csv") {
            rows.extend(read_rows(&path, &header)?);
            shards += 1;
        }
    }
    if shards == 0 {
        anyhow::bail!("no shard files {prefix}*.csv in {}", dir.display());
    }
    let wanted: BTreeSet<(usize, usize)> = sweep.tasks().iter().map(|t| (t.point, t.replica)).collect();
    rows.retain(|k, _| wanted.contains(k));
    let missing = wanted.len() - rows.len();
    write_sorted(&sweep.output, &header, &rows)?;
    Ok((sweep.output.clone(), shards, missing))
}
