//! `granmix simulate`: the HCS protocol over replicas, in parallel, with outputs.

use crate::cli::SimulateArgs;
use crate::config::{self, SimConfig};
use crate::output::OutputDir;
use crate::protocol::hcs::{self, RunResult};
use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use serde_json::json;
use std::io::IsTerminal;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// Run all replicas; a progress bar on a terminal.
pub fn run_replicas(cfg: &SimConfig) -> anyhow::Result<(Vec<RunResult>, f64)> {
    let n = cfg.mixture.total_particles() as f64;
    let expected =
        ((cfg.protocol.haff_collisions + cfg.protocol.gamma_collisions) * n).ceil() as u64 * cfg.replicas as u64;
    let done = AtomicU64::new(0);
    let finished = AtomicBool::new(false);
    let start = Instant::now();
    let results = std::thread::scope(|scope| {
        if std::io::stderr().is_terminal() {
            let bar = ProgressBar::new(expected);
            bar.set_style(
                ProgressStyle::with_template("{bar:40} {percent:>3}% collisions {human_pos}/{human_len} ETA {eta}")
                    .expect("valid template"),
            );
            let (done, finished) = (&done, &finished);
            scope.spawn(move || {
                while !finished.load(Ordering::Relaxed) {
                    bar.set_position(done.load(Ordering::Relaxed));
                    std::thread::sleep(Duration::from_millis(100));
                }
                bar.finish_and_clear();
            });
        }
        let r: Result<Vec<RunResult>, _> = (0..cfg.replicas)
            .into_par_iter()
            .map(|r| {
                hcs::run(
                    &cfg.mixture,
                    &cfg.protocol,
                    cfg.velocities,
                    cfg.engine,
                    hcs::replica_seed(cfg.seed, r),
                    Some(&done),
                )
            })
            .collect();
        finished.store(true, Ordering::Relaxed);
        r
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
        "stopped_early": s.stopped_early,
        "collisions": s.collisions,
        "wall_seconds": wall,
        "collisions_per_second": s.collisions as f64 / wall,
        "seed": cfg.seed,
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
        "neighbours": cfg.engine.neighbours,
        "runs": runs,
    })
}

fn write_series(path: &std::path::Path, run: &RunResult, ns: usize) -> anyhow::Result<()> {
    let mut w = csv::Writer::from_path(path)?;
    let mut header = vec!["collisions_per_particle".to_string(), "time".into(), "T".into()];
    header.extend((1..=ns).map(|i| format!("T_{i}")));
    header.extend(["gamma".into(), "ln_T_over_T0".into(), "phase".into()]);
    w.write_record(&header)?;
    for s in &run.series {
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

/// The whole command: returns the text for standard output.
pub fn execute(args: &SimulateArgs) -> anyhow::Result<String> {
    let cfg = config::resolve_simulate(args)?;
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
            sp.mass,
            sp.diameter,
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
        let stop = match r.stopped_at_collisions_per_particle {
            Some(c) => format!("stopped early at {c:.1} collisions/particle"),
            None => "full window".into(),
        };
        let _ = writeln!(
            o,
            "  seed {:>20}: gamma = {:.4} ± {:.4} ({} samples), Haff slope {:.5}, {}",
            r.seed, r.gamma_mean, r.gamma_sem, r.samples, r.haff_slope, stop
        );
    }
    let _ = writeln!(
        o,
        "gamma = T1/T2 = {:.4}  (std over {} replicas {:.4}; {} stopped early)",
        s.gamma_mean, s.replicas, s.gamma_std, s.stopped_early
    );
    let _ = writeln!(
        o,
        "{} collisions in {:.2} s ({:.3e} collisions/s)",
        s.collisions,
        wall,
        s.collisions as f64 / wall
    );
    o
}
