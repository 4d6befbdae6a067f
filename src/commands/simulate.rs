//! `granmix simulate`: the HCS protocol over replicas, in parallel, with outputs.

use crate::cli::SimulateArgs;
use crate::config::{self, SimConfig};
use crate::error::{decimals, decimals_pair, num};
use crate::output::OutputDir;
use crate::protocol::driven::{DrivenResult, Mode};
use crate::protocol::hcs::{self, RunResult, Sample};
use crate::protocol::stats::{mean, std_dev};
use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use serde_json::json;
use std::io::IsTerminal;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// Run `job` (every replica, counting their collisions in its argument) with a progress
/// display on a terminal: a bar towards `expected` collisions, or with `None` (a steady
/// state, whose warm-up ends when it is found steady) a running count.
fn with_progress<T>(expected: Option<u64>, job: impl FnOnce(&AtomicU64) -> T) -> T {
    let done = AtomicU64::new(0);
    let finished = AtomicBool::new(false);
    std::thread::scope(|scope| {
        if std::io::stderr().is_terminal() {
            let bar = match expected {
                Some(len) => ProgressBar::new(len).with_style(
                    ProgressStyle::with_template("{bar:40} {percent:>3}% collisions {human_pos}/{human_len} ETA {eta}")
                        .expect("valid template"),
                ),
                None => ProgressBar::new_spinner().with_style(
                    ProgressStyle::with_template(
                        "{spinner} collisions {human_pos} (warm-up until steady, then the window), {elapsed}",
                    )
                    .expect("valid template"),
                ),
            };
            let (done, finished) = (&done, &finished);
            scope.spawn(move || {
                while !finished.load(Ordering::Relaxed) {
                    bar.set_position(done.load(Ordering::Relaxed));
                    std::thread::sleep(Duration::from_millis(100));
                }
                bar.finish_and_clear();
            });
        }
        let r = job(&done);
        finished.store(true, Ordering::Relaxed);
        r
    })
}

/// Run all replicas; a progress bar on a terminal.
pub fn run_replicas(cfg: &SimConfig) -> anyhow::Result<(Vec<RunResult>, f64)> {
    let n = cfg.mixture.total_particles() as f64;
    let expected =
        ((cfg.protocol.haff_collisions + cfg.protocol.gamma_collisions) * n).ceil() as u64 * cfg.replicas as u64;
    let start = Instant::now();
    let results = with_progress(Some(expected), |done| {
        (0..cfg.replicas)
            .into_par_iter()
            .map(|r| cfg.run_cooling(hcs::replica_seed(cfg.seed, r), Some(done)))
            .collect::<Result<Vec<RunResult>, _>>()
    });
    Ok((results?, start.elapsed().as_secs_f64()))
}

/// The summary JSON (keys documented in README.md).
pub fn summary_json(cfg: &SimConfig, runs: &[RunResult], wall: f64) -> serde_json::Value {
    let s = hcs::summarise(runs);
    let mix = &cfg.mixture;
    let ns = mix.num_species();
    let species: Vec<_> = (0..ns)
        .map(|i| {
            json!({
                "mass": mix.species[i].mass,
                "diameter": mix.species[i].diameter,
                "count": mix.species[i].count,
                "phi": mix.phi_species(i),
            })
        })
        .collect();
    let alpha: Vec<Vec<f64>> = (0..ns).map(|i| (0..ns).map(|j| mix.alpha_ij(i, j)).collect()).collect();
    let pairs: Vec<String> = (0..ns)
        .flat_map(|a| (a..ns).map(move |b| format!("{}{}", a + 1, b + 1)))
        .collect();
    json!({
        "gamma_mean": s.gamma_mean,
        "gamma_std": s.gamma_std,
        "gamma_sem": s.gamma_sem,
        "replicas": s.replicas,
        "replicas_sampled": s.replicas_sampled,
        "stopped_early": s.stopped_early,
        "collapsed": s.collapsed,
        "collisions": s.collisions,
        "wall_seconds": wall,
        "collisions_per_second": s.collisions as f64 / wall,
        "seed": cfg.seed,
        "driving": cfg.mode,
        "haff_check": if mix.is_elastic() { "skipped: every collision is elastic, nothing cools; gamma sampled over the full window" } else { "on" },
        "mixture": {
            "species": species,
            "particles": mix.total_particles(),
            "phi": mix.phi(),
            "box_length": mix.box_length,
            "alpha": alpha,
        },
        "pair_types": pairs,
        "protocol": cfg.protocol,
        "velocities": cfg.velocities,
        "neighbours": cfg.engine.neighbours.resolve(mix),
        "runs": runs,
    })
}

fn write_series(path: &std::path::Path, run: &RunResult, ns: usize) -> anyhow::Result<()> {
    write_samples(path, &run.series, ns)
}

fn write_samples(path: &std::path::Path, series: &[Sample], ns: usize) -> anyhow::Result<()> {
    let mut w = csv::Writer::from_path(path)?;
    let mut header = vec!["collisions_per_particle".to_string(), "time".into(), "T".into()];
    header.extend((1..=ns).map(|i| format!("T_{i}")));
    header.extend(["gamma".into(), "ln_T_over_T0".into(), "phase".into()]);
    w.write_record(&header)?;
    for s in series {
        let mut rec = vec![
            s.collisions_per_particle.to_string(),
            s.time.to_string(),
            s.temperature.to_string(),
        ];
        rec.extend(s.species_temperature.iter().map(|t| t.to_string()));
        rec.extend([s.gamma.to_string(), s.ln_t_over_t0.to_string(), s.phase.to_string()]);
        w.write_record(&rec)?;
    }
    w.flush()?;
    Ok(())
}

/// Driven replicas (white noise or walls), in parallel.
pub fn run_driven_replicas(cfg: &SimConfig) -> anyhow::Result<(Vec<DrivenResult>, f64)> {
    let start = Instant::now();
    let runs = with_progress(None, |done| {
        (0..cfg.replicas)
            .into_par_iter()
            .map(|r| cfg.run_steady(hcs::replica_seed(cfg.seed, r), Some(done)))
            .collect::<Result<Vec<DrivenResult>, _>>()
    });
    Ok((runs?, start.elapsed().as_secs_f64()))
}

fn write_profile(path: &std::path::Path, run: &DrivenResult, ns: usize) -> anyhow::Result<()> {
    let mut w = csv::Writer::from_path(path)?;
    let mut header = vec!["z".to_string()];
    header.extend((1..=ns).map(|i| format!("n_{i}")));
    header.extend((1..=ns).map(|i| format!("T_{i}")));
    w.write_record(&header)?;
    for b in &run.profile {
        let mut rec = vec![b.z.to_string()];
        rec.extend(b.density.iter().map(|v| v.to_string()));
        rec.extend(b.temperature.iter().map(|v| v.to_string()));
        w.write_record(&rec)?;
    }
    w.flush()?;
    Ok(())
}

fn execute_driven(args: &SimulateArgs, cfg: &SimConfig) -> anyhow::Result<String> {
    let (runs, wall) = run_driven_replicas(cfg)?;
    let g: Vec<f64> = runs.iter().map(|r| r.gamma_mean).collect();
    let sem = (runs.iter().map(|r| r.gamma_sem * r.gamma_sem).sum::<f64>()).sqrt() / runs.len() as f64;
    let collisions: u64 = runs.iter().map(|r| r.collisions).sum();
    let mut run_values = Vec::new();
    for r in &runs {
        let mut v = serde_json::to_value(r)?;
        // The keys every simulate run carries; a steady state has no Haff fit and never stops early.
        v["haff_slope"] = serde_json::Value::Null;
        v["stopped_early"] = serde_json::Value::Bool(false);
        run_values.push(v);
    }
    let mut summary = summary_json(cfg, &[], wall);
    summary["gamma_mean"] = json!(mean(&g));
    summary["gamma_std"] = json!(std_dev(&g));
    summary["gamma_sem"] = json!(sem);
    summary["replicas"] = json!(runs.len());
    summary["stopped_early"] = json!(0);
    summary["collapsed"] = json!(0);
    summary["collisions"] = json!(collisions);
    summary["collisions_per_second"] = json!(collisions as f64 / wall);
    summary["haff_check"] = json!("not applicable: a steady state, detected when T is stationary");
    summary["drive"] = serde_json::to_value(&cfg.drive)?;
    summary["runs"] = serde_json::Value::Array(run_values);
    let ns = cfg.mixture.num_species();
    if let Some(dir) = config::output_dir(args) {
        let out = OutputDir::create(&dir).with_context(|| format!("cannot create output folder {}", dir.display()))?;
        for (k, run) in runs.iter().enumerate() {
            write_samples(&out.path(&format!("replica_{}.csv", k + 1)), &run.series, ns)?;
            if cfg.mode == Mode::Wall {
                write_profile(&out.path(&format!("profile_{}.csv", k + 1)), run, ns)?;
            }
        }
        std::fs::write(out.path("summary.json"), serde_json::to_string_pretty(&summary)? + "\n")?;
        out.commit()
            .with_context(|| format!("cannot write into {}", dir.display()))?;
    }
    if args.json {
        return Ok(serde_json::to_string_pretty(&summary)? + "\n");
    }
    use std::fmt::Write;
    let mut o = String::new();
    let _ = writeln!(
        o,
        "granmix simulate --driving {:?}: {} particles, phi = {:.4}",
        cfg.mode,
        cfg.mixture.total_particles(),
        cfg.mixture.phi()
    );
    for r in &runs {
        let (g, g_sem) = decimals_pair(r.gamma_mean, r.gamma_sem, 4);
        let (t, t_sem) = decimals_pair(r.temperature, r.temperature_sem, 4);
        let _ = writeln!(
            o,
            "  seed {:>20}: gamma = {g} ± {g_sem}, T = {t} ± {t_sem}, steady after {:.0} collisions/particle",
            r.seed, r.steady_at_collisions_per_particle
        );
        if let (Some(g), Some(th), Some(phi)) = (r.bulk_gamma, r.bulk_gamma_theory, r.bulk_phi) {
            let _ = writeln!(
                o,
                "    bulk (middle half): gamma = {}, phi = {phi:.4}; white-noise Enskog at that state {}",
                decimals(g, 4),
                decimals(th, 4)
            );
        }
    }
    let (g_mean, g_std) = decimals_pair(mean(&g), std_dev(&g), 4);
    let _ = writeln!(
        o,
        "gamma = T1/T2 = {g_mean}  (std over {} replicas {g_std})",
        runs.len()
    );
    let _ = writeln!(
        o,
        "{} collisions in {:.2} s{}",
        collisions,
        wall,
        setup_note(runs.iter().map(|r| r.setup_seconds), wall)
    );
    Ok(o)
}

/// The whole command: returns the text for standard output.
pub fn execute(args: &SimulateArgs) -> anyhow::Result<String> {
    let cfg = config::resolve_simulate(args)?;
    if let Some(note) = &cfg.memory_note {
        eprintln!("note: {note}");
    }
    if cfg.is_steady() {
        return execute_driven(args, &cfg);
    }
    let (runs, wall) = run_replicas(&cfg)?;
    let summary = summary_json(&cfg, &runs, wall);
    if let Some(dir) = config::output_dir(args) {
        let out = OutputDir::create(&dir).with_context(|| format!("cannot create output folder {}", dir.display()))?;
        for (k, run) in runs.iter().enumerate() {
            write_series(
                &out.path(&format!("replica_{}.csv", k + 1)),
                run,
                cfg.mixture.num_species(),
            )?;
        }
        std::fs::write(out.path("summary.json"), serde_json::to_string_pretty(&summary)? + "\n")?;
        out.commit()
            .with_context(|| format!("cannot write into {}", dir.display()))?;
    }
    if args.json {
        return Ok(serde_json::to_string_pretty(&summary)? + "\n");
    }
    Ok(human(&cfg, &runs, wall))
}

fn human(cfg: &SimConfig, runs: &[RunResult], wall: f64) -> String {
    use std::fmt::Write;
    let s = hcs::summarise(runs);
    let mix = &cfg.mixture;
    let mut o = String::new();
    let _ = writeln!(
        o,
        "granmix simulate: {} particles, phi = {:.4}, box {:.4}",
        mix.total_particles(),
        mix.phi(),
        mix.box_length
    );
    for (i, sp) in mix.species.iter().enumerate() {
        let _ = writeln!(
            o,
            "  species {}: m = {}, sigma = {}, N = {}, phi = {:.4}",
            i + 1,
            num(sp.mass),
            num(sp.diameter),
            sp.count,
            mix.phi_species(i)
        );
    }
    if mix.is_elastic() {
        let _ = writeln!(
            o,
            "  all collisions elastic: no cooling, Haff check skipped, gamma sampled over the full window"
        );
    }
    for r in runs {
        let stop = match (
            r.stopped_at_collisions_per_particle,
            r.collapsed_at_collisions_per_particle,
        ) {
            (_, Some(c)) => format!("inelastic collapse from {c:.1} collisions/particle"),
            (Some(c), None) => format!("stopped early at {c:.1} collisions/particle"),
            (None, None) => "full window".into(),
        };
        let (g, g_sem) = decimals_pair(r.gamma_mean, r.gamma_sem, 4);
        let _ = writeln!(
            o,
            "  seed {:>20}: gamma = {g} ± {g_sem} ({} samples), Haff slope {:.5}, {}",
            r.seed, r.samples, r.haff_slope, stop
        );
    }
    if s.collapsed > 0 {
        let _ = writeln!(
            o,
            "  note: {} of {} replicas fell into inelastic collapse: a few particles collided again and again while the clock stood still (N collisions in under a thousandth of their Enskog time), as hard spheres of a constant restitution coefficient do when it is small; each stopped there, its samples from one collision per particle before dropped",
            s.collapsed,
            runs.len()
        );
    }
    let unsampled = runs
        .iter()
        .filter(|r| r.samples == 0 && r.collapsed_at_collisions_per_particle.is_none())
        .count();
    if unsampled > 0 {
        let p = &cfg.protocol;
        let _ = writeln!(
            o,
            "  note: {unsampled} of {} replicas stopped before their first gamma sample: ln T left the Haff line fitted over the first {} collisions per particle by more than haff-tolerance = {}; a longer --haff-collisions (the paper's 10) or a larger --haff-tolerance lets the cooling settle first",
            runs.len(),
            p.haff_collisions,
            p.haff_tolerance
        );
    }
    // Stopped soon after the Haff phase: γ comes from the approach to the HCS if it was still
    // settling (e.g. m1/m2 = 1/16, uniform start: 0.52 against 0.59 after a 40-collision phase).
    let haff = cfg.protocol.haff_collisions;
    let short = runs
        .iter()
        .filter(|r| r.samples > 0 && r.stopped_at_collisions_per_particle.is_some_and(|c| c < 2.0 * haff))
        .count();
    if short > 0 {
        let _ = writeln!(
            o,
            "  note: {short} of {} replicas stopped within {haff} collisions per particle of the Haff phase's end, so their gamma comes from a short window; if gamma was still settling from its start (m1/m2 for uniform velocities, 1 for maxwell), that window holds the approach, not the HCS: a longer --haff-collisions lets it settle first (compare the replicas' series, --out)",
            runs.len()
        );
    }
    let (g_mean, g_std) = decimals_pair(s.gamma_mean, s.gamma_std, 4);
    let (over, unsampled) = if s.replicas_sampled < s.replicas {
        (
            format!("{} of {}", s.replicas_sampled, s.replicas),
            format!("; {} without samples", s.replicas - s.replicas_sampled),
        )
    } else {
        (s.replicas.to_string(), String::new())
    };
    let _ = writeln!(
        o,
        "gamma = T1/T2 = {g_mean}  (std over {over} replicas {g_std}{unsampled}; {} stopped early)",
        s.stopped_early
    );
    let _ = writeln!(
        o,
        "{} collisions in {:.2} s ({:.3e} collisions/s){}",
        s.collisions,
        wall,
        s.collisions as f64 / wall,
        setup_note(runs.iter().map(|r| r.setup_seconds), wall)
    );
    o
}

/// Where the set-up (a dense start's melt above all) is a noticeable part of the wall time
/// (at least half a second and a tenth of it),
/// say so: its collisions are not the protocol's, and the rate above counts it as time.
fn setup_note(setups: impl Iterator<Item = f64>, wall: f64) -> String {
    let v: Vec<f64> = setups.collect();
    let m = mean(&v);
    if v.is_empty() || m < 0.1 * wall || m < 0.5 {
        return String::new();
    }
    format!("; of the wall time, the set-up of the initial state took {m:.2} s a replica")
}
