//! `granmix dsmc`: DSMC of the homogeneous Enskog equation.

use crate::cli::DsmcArgs;
use crate::config::{self, FileConfig};
use crate::dsmc::{self, DsmcParams};
use crate::error::{decimals, decimals_pair};
use crate::output::OutputDir;
use crate::theory;
use anyhow::Context;

pub fn execute(args: &DsmcArgs) -> anyhow::Result<String> {
    let file = match &args.mixture.config {
        Some(p) => config::read_file(p)?,
        None => FileConfig::default(),
    };
    let mut mix_args = args.mixture.clone();
    let particles = mix_args.particles.take().unwrap_or(100_000);
    let spec = config::resolve_spec(&file, &mix_args)?;
    let k = theory::kinetic_from_spec(&spec)?;
    let d = DsmcParams::default();
    let params = DsmcParams {
        particles,
        dt: args.dt.unwrap_or(d.dt),
        warmup: args.warmup.unwrap_or(d.warmup),
        collisions: args.collisions.unwrap_or(d.collisions),
        noise: args.noise,
        seed: args.seed.or(file.seed).unwrap_or(config::DEFAULT_SEED),
        ..d
    };
    let t = std::time::Instant::now();
    let r = dsmc::run(&k, args.driving, &params)?;
    let wall = t.elapsed().as_secs_f64();
    let mut v = serde_json::to_value(&r)?;
    v["wall_seconds"] = serde_json::json!(wall);
    v["driving"] = serde_json::to_value(args.driving)?;
    v["params"] = serde_json::to_value(&params)?;
    if let Some(dir) = &args.out {
        let out = OutputDir::create(dir).with_context(|| format!("cannot create {}", dir.display()))?;
        for (i, h) in r.histograms.iter().enumerate() {
            let mut w = csv::Writer::from_path(out.path(&format!("speed_distribution_{}.csv", i + 1)))?;
            w.write_record(["c", "measured", "measured_sem", "sonine", "maxwell"])?;
            for b in h {
                w.write_record([b.c, b.measured, b.measured_sem, b.sonine, b.maxwell].map(|v| v.to_string()))?;
            }
            w.flush()?;
        }
        std::fs::write(out.path("summary.json"), serde_json::to_string_pretty(&v)? + "\n")?;
        out.commit()?;
    }
    if args.json {
        return Ok(serde_json::to_string_pretty(&v)? + "\n");
    }
    let mut o = format!(
        "granmix dsmc ({:?}): {} particles, {} collisions in {:.2} s\n",
        args.driving,
        r.particles.iter().sum::<usize>(),
        r.collisions,
        wall
    );
    let (g, g_sem) = decimals_pair(r.gamma, r.gamma_sem, 5);
    let sonine = match r.gamma_sonine {
        Some(v) => format!("(first Sonine approximation {})", decimals(v, 5)),
        None => "(the first Sonine approximation has no solution here)".to_string(),
    };
    o += &format!("gamma = {g} ± {g_sem}   {sonine}\n");
    for i in 0..r.c.len() {
        let (c, c_sem) = decimals_pair(r.c[i], r.c_sem[i], 5);
        let ci = r
            .c_sonine
            .as_ref()
            .map(|c| format!("   (Sonine {})", decimals(c[i], 5)));
        o += &format!("c_{} = {c} ± {c_sem}{}\n", i + 1, ci.unwrap_or_default());
    }
    let (z, z_sem) = decimals_pair(r.zeta_star, r.zeta_star_sem, 5);
    o += &format!("zeta* = {z} ± {z_sem}\n");
    Ok(o)
}
