//! `granmix bench`: single-thread throughput of the engine in a few reference states.
//! Set-up (insertion or lattice and melting, then `--warmup` collisions per particle of
//! equilibration) is excluded; the Fig. 1 case cools, so its velocities are rescaled by the
//! engine as in a real run, and each of its segments starts from a fresh state (and again
//! every 100 collisions per particle within a segment). With `--alternate` all the states and
//! sizes are timed in turn, segment by segment. Just before and after the run (with
//! `--alternate` before each round too) it times the memory's latency
//! (`memory::load_latency_ns`), which the figures at N = 10⁶ follow. On a terminal, standard
//! error shows which state is being set up or timed.

use crate::cli::BenchArgs;
use crate::edmd::init::VelocityInit;
use crate::edmd::{EngineOptions, NeighbourMethod, Outcome, TournamentTree, World};
use crate::error::InputError;
use crate::memory::{
    available_memory, check_engine_memory, kb_field, load_latency_ns, total_memory, PROBE_MIB, PROBE_STEPS,
};
use crate::mixture::{Mixture, MixtureSpec};
use crate::protocol::hcs::initial_world;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use serde::Serialize;
use std::collections::BTreeMap;
use std::io::IsTerminal;
use std::time::Instant;

#[derive(Debug, Serialize)]
pub struct BenchResult {
    pub case: String,
    pub n: usize,
    pub phi: f64,
    /// The neighbour structure the engine chose (or was told to use).
    pub neighbours: NeighbourMethod,
    pub collisions: u64,
    pub seconds: f64,
    /// Median over the repeated segments.
    pub collisions_per_second: f64,
    /// Best segment.
    pub collisions_per_second_best: f64,
    /// Collisions per second of every timed segment, in the order they ran. With
    /// `--alternate`, segment k of every state and size ran in round k, seconds apart: the
    /// ratio of two of them per round, averaged over the rounds, gives a ratio with an error
    /// bar while the shared machine's speed drifts (`scripts/round_ratios.py`).
    pub segments: Vec<f64>,
    pub events_per_collision: f64,
    /// Neighbour-list rebuilds per collision (0 with cell grids).
    pub rebuilds_per_collision: f64,
    /// Events found stale when due, per collision.
    pub stale_per_collision: f64,
    /// Heap bytes of the engine's arrays per particle.
    pub bytes_per_particle: f64,
    /// Peak resident memory of the process while this state was set up and run, per particle
    /// (Linux: the high-water mark `VmHWM`, reset before each state through
    /// `/proc/self/clear_refs`); null where the system does not tell. It includes the set-up's
    /// arrays and the program itself (a few MB, which dominate at N = 10³).
    pub peak_rss_bytes_per_particle: Option<f64>,
    /// Resident memory of the process after the state's last segment, per particle (null where
    /// the system does not tell).
    pub rss_bytes_per_particle: Option<f64>,
}

/// The process's resident memory from `/proc/self/status`: (current, peak) in bytes.
fn resident_memory() -> Option<(u64, u64)> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    Some((kb_field(&status, "VmRSS:")?, kb_field(&status, "VmHWM:")?))
}

/// Start a new high-water mark of resident memory at the present one (Linux ≥ 4.0; elsewhere
/// nothing happens, and the peak is the process's).
fn reset_peak_memory() {
    let _ = std::fs::write("/proc/self/clear_refs", "5");
}

/// The states of the benchmark (issue 6): monodisperse elastic spheres at φ = 0.1, 0.2, 0.45
/// for each size, the σ1/σ2 = 4 mixture at φ = 0.2 with φ1 = φ2, and the Fig. 1 case.
fn cases(sizes: &[usize]) -> Vec<(String, MixtureSpec)> {
    let mut v = Vec::new();
    for &n in sizes {
        let mono = |phi: f64| MixtureSpec::binary(1.0, 1.0, 1.0, phi, n, 1.0, 1.0, 1.0);
        for phi in [0.1, 0.2, 0.45] {
            v.push((format!("mono-elastic phi={phi}"), mono(phi)));
        }
        v.push((
            "binary size-ratio=4 phi=0.2".to_string(),
            MixtureSpec::binary(1.0, 4.0, 1.0, 0.2, n, 1.0, 1.0, 1.0),
        ));
        v.push((
            "fig1 m1/m2=8 alpha=0.8 phi=0.1".to_string(),
            MixtureSpec::binary(8.0, 1.0, 1.0, 0.1, n, 0.8, 0.8, 0.8),
        ));
    }
    v
}

/// What a run of the benchmark measured: each state's figures, and the memory's latency
/// before and after them (None with `--no-memory-probe`).
pub struct Timed {
    pub results: Vec<BenchResult>,
    pub load_latency_ns: Option<LoadLatency>,
}

/// The machine's memory latency as the benchmark ran (`memory::load_latency_ns` of
/// `memory::PROBE_MIB`): the figures at N = 10⁶ follow it, and on a shared machine it drifts.
#[derive(Debug, Serialize)]
pub struct LoadLatency {
    /// Nanoseconds per dependent load by block size in MiB, just before the first state was
    /// set up.
    pub before: BTreeMap<usize, f64>,
    /// The same just after the last segment.
    pub after: BTreeMap<usize, f64>,
    /// With `--alternate`, the same just before each round (so that the rounds' ratios can be
    /// set beside the memory's phase); empty, and left out of the JSON, without.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub rounds: Vec<BTreeMap<usize, f64>>,
}

pub fn run(args: &BenchArgs) -> anyhow::Result<Timed> {
    if !(args.warmup >= 0.0 && args.warmup.is_finite()) {
        return Err(InputError::range("warmup", args.warmup, "a number of collisions per particle >= 0").into());
    }
    if args.repeat == 0 {
        return Err(InputError::range("repeat", 0, "at least 1 timed segment").into());
    }
    if !(args.collisions > 0.0 && args.collisions.is_finite()) {
        return Err(InputError::range(
            "collisions",
            args.collisions,
            "a positive number of collisions per particle",
        )
        .into());
    }
    crate::config::check_shell(args.shell)?;
    let sizes: Vec<usize> = if args.sizes.is_empty() {
        vec![1000]
    } else {
        args.sizes.clone()
    };
    let mut opts = EngineOptions::default();
    if let Some(m) = args.neighbours {
        opts.neighbours = m;
    }
    opts.shell = args.shell;
    // `--case`: one text or several, comma separated; a state is timed if its name contains
    // any of them.
    let wanted: Option<Vec<&str>> = args
        .case
        .as_deref()
        .map(|c| c.split(',').map(str::trim).filter(|t| !t.is_empty()).collect());
    let all = cases(&sizes);
    let mut states: Vec<(String, Mixture)> = Vec::new();
    for (name, spec) in &all {
        if wanted.as_ref().is_some_and(|w| !w.iter().any(|c| name.contains(c))) {
            continue;
        }
        states.push((name.clone(), Mixture::new(spec)?));
    }
    if states.is_empty() {
        let mut names: Vec<&str> = Vec::new();
        for (n, _) in &all {
            if !names.contains(&n.as_str()) {
                names.push(n);
            }
        }
        return Err(InputError::range(
            "case",
            format!("{:?}", args.case.as_deref().unwrap_or("")),
            &format!(
                "text found in a state's name (several separated by commas), one of: {}",
                names.join("; ")
            ),
        )
        .into());
    }
    // Sizes the machine cannot hold are refused before any state is set up: each state alone,
    // and with `--alternate` all of them together.
    let available = available_memory();
    for (_, mix) in &states {
        check_engine_memory(mix, &opts, 1, available)?;
    }
    if args.alternate {
        let need: u64 = states
            .iter()
            .map(|(_, m)| World::<TournamentTree>::min_bytes(m, &opts))
            .sum();
        if let Some(a) = available.filter(|&a| need > a) {
            return Err(InputError::range(
                "sizes",
                format!("{sizes:?}"),
                &format!(
                    "with --alternate every state is alive at once, and their engines alone need at least {:.1} GB; \
                     this machine has {:.1} GB available (MemAvailable): time fewer or smaller states, or drop --alternate",
                    need as f64 / 1e9,
                    a as f64 / 1e9
                ),
            )
            .into());
        }
    }
    let probe = || (!args.no_memory_probe).then(|| load_latency_ns(&PROBE_MIB, PROBE_STEPS));
    let before = probe();
    let mut rounds = Vec::new();
    let mut out = Vec::new();
    let progress = Progress::new(states.len() * args.repeat);
    if args.alternate {
        // Every state and size alive at once, one segment of each per round.
        let mut all = Vec::with_capacity(states.len());
        for (name, mix) in &states {
            progress.setting_up(name, mix);
            all.push(State::new(name, mix, opts, args)?);
        }
        let n_max = all.iter().map(|st| st.n).max().unwrap_or(1);
        let per_segment = ((args.collisions * n_max as f64) as u64).max(1);
        for k in 0..args.repeat {
            // Nothing with `--no-memory-probe` (the probe is None then).
            rounds.extend(probe());
            for st in &mut all {
                progress.timing(st, k, args.repeat);
                st.segment(k, per_segment, opts, args)?;
                progress.bar.inc(1);
            }
        }
        out.extend(all.into_iter().map(|st| st.result(false)));
    } else {
        for (name, mix) in &states {
            reset_peak_memory();
            progress.setting_up(name, mix);
            let mut st = State::new(name, mix, opts, args)?;
            let per_segment = ((args.collisions * st.n as f64) as u64).max(1);
            for k in 0..args.repeat {
                progress.timing(&st, k, args.repeat);
                st.segment(k, per_segment, opts, args)?;
                progress.bar.inc(1);
            }
            out.push(st.result(true));
        }
    }
    progress.bar.finish_and_clear();
    let load_latency_ns = before
        .zip(probe())
        .map(|(before, after)| LoadLatency { before, after, rounds });
    Ok(Timed {
        results: out,
        load_latency_ns,
    })
}

/// Which state is being set up or timed, on standard error where it is a terminal (hidden
/// elsewhere). Drawn only between segments, never from a thread of its own, so that it costs
/// the timed segments nothing.
struct Progress {
    bar: ProgressBar,
}

impl Progress {
    fn new(segments: usize) -> Self {
        let bar = if std::io::stderr().is_terminal() {
            ProgressBar::new(segments as u64)
        } else {
            ProgressBar::with_draw_target(Some(segments as u64), ProgressDrawTarget::hidden())
        };
        bar.set_style(
            ProgressStyle::with_template("{bar:30} {pos}/{len} segments, {elapsed}: {msg}").expect("valid template"),
        );
        Progress { bar }
    }

    fn setting_up(&self, name: &str, mix: &Mixture) {
        self.bar
            .set_message(format!("{name}, N = {}: setting up", mix.total_particles()));
    }

    fn timing(&self, st: &State, k: usize, repeat: usize) {
        self.bar
            .set_message(format!("{}, N = {}: segment {} of {repeat}", st.name, st.n, k + 1));
    }
}

/// A cooling state is only homogeneous for a few hundred collisions per particle (then
/// clusters and shear modes form and the collision rate collapses): it starts again from a
/// fresh state (untimed) at each segment, and within one after this many collisions per
/// particle.
const COOLING_RESTART_AFTER: f64 = 100.0;

/// One state of the benchmark being timed: its world and the sums over its segments.
struct State<'a> {
    name: String,
    mix: &'a Mixture,
    /// None only while a fresh one is built.
    w: Option<crate::edmd::World>,
    n: u64,
    /// The seed of the next fresh world.
    seed: u64,
    rates: Vec<f64>,
    secs: f64,
    dc: u64,
    de: u64,
    dr: u64,
    ds: u64,
}

impl<'a> State<'a> {
    /// The initial world after `--warmup` collisions per particle.
    fn fresh(mix: &Mixture, opts: EngineOptions, args: &BenchArgs, seed: u64) -> anyhow::Result<crate::edmd::World> {
        let mut w = initial_world(mix, VelocityInit::Maxwell, opts, seed)?;
        let warm = (args.warmup * w.len() as f64) as u64;
        while w.collisions < warm {
            if let Outcome::Idle = w.step() {
                break;
            }
        }
        Ok(w)
    }

    fn new(name: &str, mix: &'a Mixture, opts: EngineOptions, args: &BenchArgs) -> anyhow::Result<Self> {
        let w = Self::fresh(mix, opts, args, 7)?;
        Ok(State {
            name: name.to_string(),
            mix,
            n: w.len() as u64,
            w: Some(w),
            seed: 8,
            rates: Vec::with_capacity(args.repeat),
            secs: 0.0,
            dc: 0,
            de: 0,
            dr: 0,
            ds: 0,
        })
    }

    /// Free the world, then build a fresh one (so that the peak memory is one world's).
    fn restart(&mut self, opts: EngineOptions, args: &BenchArgs) -> anyhow::Result<()> {
        self.w = None;
        self.w = Some(Self::fresh(self.mix, opts, args, self.seed)?);
        self.seed += 1;
        Ok(())
    }

    /// Segment k: `collisions` collisions timed (a cooling state restarted first, and after
    /// every `COOLING_RESTART_AFTER` collisions per particle, untimed).
    fn segment(&mut self, k: usize, collisions: u64, opts: EngineOptions, args: &BenchArgs) -> anyhow::Result<()> {
        let cooling = !self.mix.is_elastic();
        if cooling && k > 0 {
            self.restart(opts, args)?;
        }
        let chunk = if cooling {
            ((COOLING_RESTART_AFTER * self.n as f64) as u64).max(1)
        } else {
            u64::MAX
        };
        let (mut done, mut dt, mut events, mut rebuilds, mut stale) = (0, 0.0, 0, 0, 0);
        while done < collisions {
            if done > 0 {
                self.restart(opts, args)?;
            }
            let w = self.w.as_mut().expect("a world between restarts");
            let (c0, e0, r0, s0) = (w.collisions, w.events_processed, w.rebuilds, w.stale_events);
            let target = c0 + chunk.min(collisions - done);
            let t = Instant::now();
            while w.collisions < target {
                if let Outcome::Idle = w.step() {
                    break;
                }
            }
            dt += t.elapsed().as_secs_f64();
            done += w.collisions - c0;
            events += w.events_processed - e0;
            rebuilds += w.rebuilds - r0;
            stale += w.stale_events - s0;
            if w.collisions < target {
                // Out of events: nothing more to time.
                break;
            }
        }
        self.secs += dt;
        self.rates.push(done as f64 / dt);
        self.dc += done;
        self.de += events;
        self.dr += rebuilds;
        self.ds += stale;
        Ok(())
    }

    /// The figures over the segments; the process's memory only if `memory` (this state alone
    /// alive since the peak was reset).
    fn result(mut self, memory: bool) -> BenchResult {
        let segments = self.rates.clone();
        self.rates.sort_by(f64::total_cmp);
        let rss = if memory { resident_memory() } else { None };
        let n = self.n;
        let w = self.w.expect("a world between restarts");
        BenchResult {
            case: self.name,
            n: n as usize,
            phi: self.mix.phi(),
            neighbours: w.neighbour_method(),
            collisions: self.dc,
            seconds: self.secs,
            collisions_per_second: self.rates[self.rates.len() / 2],
            collisions_per_second_best: self.rates[self.rates.len() - 1],
            segments,
            events_per_collision: self.de as f64 / self.dc as f64,
            rebuilds_per_collision: self.dr as f64 / self.dc as f64,
            stale_per_collision: self.ds as f64 / self.dc as f64,
            bytes_per_particle: w.memory_bytes() as f64 / n as f64,
            peak_rss_bytes_per_particle: rss.map(|(_, peak)| peak as f64 / n as f64),
            rss_bytes_per_particle: rss.map(|(now, _)| now as f64 / n as f64),
        }
    }
}

/// Where and when the figures were taken: a benchmark's speeds mean little without the
/// machine (at N = 10⁶ they follow its memory latency, at 10³ its core; docs/PERFORMANCE.md),
/// and this machine kind has given different CPUs from one session to the next.
#[derive(Debug, Serialize)]
pub struct Machine {
    /// The start of the run, UTC (RFC 3339).
    pub date_utc: String,
    /// granmix's version.
    pub granmix: String,
    /// The command line (for `granmix bench`, its arguments without the program's name).
    pub command: Vec<String>,
    /// CPU model name, with family and model numbers (`/proc/cpuinfo`); null where the system
    /// does not tell.
    pub cpu: Option<String>,
    /// Logical CPUs this process may use.
    pub logical_cpus: usize,
    /// CPU 0's caches as the system reports them, e.g. "L2 2048K"
    /// (`/sys/devices/system/cpu/cpu0/cache`); empty where it does not. A guest may reach
    /// less of a shared cache than it is told (`cargo bench --bench memory_latency`).
    pub caches: Vec<String>,
    /// Total memory in bytes (`/proc/meminfo`); null where the system does not tell.
    pub memory_bytes: Option<u64>,
    /// The memory's latency before and after the run (null with `--no-memory-probe`).
    pub load_latency_ns: Option<LoadLatency>,
}

impl Machine {
    /// This machine now, for `command`.
    pub fn describe(command: Vec<String>) -> Self {
        Machine {
            date_utc: humantime::format_rfc3339_seconds(std::time::SystemTime::now()).to_string(),
            granmix: env!("CARGO_PKG_VERSION").to_string(),
            command,
            cpu: cpu_name(),
            logical_cpus: std::thread::available_parallelism().map_or(1, |n| n.get()),
            caches: caches(),
            memory_bytes: total_memory(),
            load_latency_ns: None,
        }
    }

    /// Comment lines for the table's head: the run, the machine, and its memory's latency.
    fn header(&self) -> String {
        let mut s = format!(
            "# granmix {} {}, {}\n",
            self.granmix,
            self.command.join(" "),
            self.date_utc
        );
        s += &format!(
            "# {}, {} logical CPUs",
            self.cpu.as_deref().unwrap_or("unknown CPU"),
            self.logical_cpus
        );
        if !self.caches.is_empty() {
            s += &format!(", caches {}", self.caches.join(" "));
        }
        if let Some(b) = self.memory_bytes {
            s += &format!(", {:.1} GiB", b as f64 / (1u64 << 30) as f64);
        }
        s += "\n";
        if let Some(m) = &self.load_latency_ns {
            let each: Vec<String> = m
                .before
                .iter()
                .map(|(mib, b)| {
                    let a = m.after.get(mib).map_or("-".to_string(), |a| format!("{a:.0}"));
                    format!("{mib} MiB {b:.0} ns before, {a} ns after")
                })
                .collect();
            s += &format!("# a dependent load from {}\n", each.join("; "));
        }
        s
    }
}

/// "model name (family F, model M)" of the first CPU in `/proc/cpuinfo`.
fn cpu_name() -> Option<String> {
    let info = std::fs::read_to_string("/proc/cpuinfo").ok()?;
    let field = |name: &str| {
        info.lines()
            .find(|l| l.split(':').next().is_some_and(|k| k.trim() == name))
            .and_then(|l| l.split_once(':'))
            .map(|(_, v)| v.trim().to_string())
    };
    let name = field("model name")?;
    Some(match (field("cpu family"), field("model")) {
        (Some(f), Some(m)) => format!("{name} (family {f}, model {m})"),
        _ => name,
    })
}

/// CPU 0's caches, "L1d 48K", "L2 2048K", …, from sysfs.
fn caches() -> Vec<String> {
    let mut out = Vec::new();
    for k in 0.. {
        let dir = format!("/sys/devices/system/cpu/cpu0/cache/index{k}");
        let read = |f: &str| {
            std::fs::read_to_string(format!("{dir}/{f}"))
                .ok()
                .map(|s| s.trim().to_string())
        };
        let (Some(level), Some(kind), Some(size)) = (read("level"), read("type"), read("size")) else {
            break;
        };
        let suffix = match kind.as_str() {
            "Data" => "d",
            "Instruction" => "i",
            _ => "",
        };
        out.push(format!("L{level}{suffix} {size}"));
    }
    out
}

/// The benchmark's table (or JSON), headed by the machine; `command` is what ran it, for the
/// record.
pub fn execute(args: &BenchArgs, command: Vec<String>) -> anyhow::Result<String> {
    let mut machine = Machine::describe(command);
    let Timed {
        results,
        load_latency_ns,
    } = run(args)?;
    machine.load_latency_ns = load_latency_ns;
    if args.json {
        let v = serde_json::json!({ "machine": machine, "results": results });
        return Ok(serde_json::to_string_pretty(&v)? + "\n");
    }
    let mut s = machine.header();
    s += &format!(
        "{:<34} {:>9} {:>7} {:>14} {:>12} {:>12} {:>10} {:>10} {:>10} {:>10}\n",
        "case", "N", "nbrs", "collisions/s", "best", "events/coll", "rebuild/c", "stale/c", "bytes/part", "peak/part"
    );
    for r in &results {
        s += &format!(
            "{:<34} {:>9} {:>7} {:>14.3e} {:>12.3e} {:>12.2} {:>10.2} {:>10.2} {:>10.0} {:>10}\n",
            r.case,
            r.n,
            format!("{:?}", r.neighbours).to_lowercase(),
            r.collisions_per_second,
            r.collisions_per_second_best,
            r.events_per_collision,
            r.rebuilds_per_collision,
            r.stale_per_collision,
            r.bytes_per_particle,
            r.peak_rss_bytes_per_particle
                .map_or("-".to_string(), |b| format!("{b:.0}"))
        );
    }
    Ok(s)
}
