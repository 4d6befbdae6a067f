//! `granmix theory`: the Enskog temperature ratios of one mixture, or a sweep of one parameter.

use crate::cli::TheoryArgs;
use crate::config::{self, FileConfig};
use crate::error::{decimals, InputError};
use crate::mixture::{Amounts, MixtureSpec};
use crate::theory::{self, Approx, State};
use serde_json::json;

/// A parsed `--sweep NAME=FROM:TO:STEPS`.
#[derive(Clone, Debug, PartialEq)]
pub struct Sweep {
    pub name: String,
    pub values: Vec<f64>,
}

pub const SWEEP_NAMES: [&str; 5] = ["mass-ratio", "size-ratio", "phi-ratio", "phi", "alpha"];

pub fn parse_sweep(text: &str, log: bool) -> Result<Sweep, InputError> {
    let bad = |why: &str| InputError::range("sweep", text, why);
    let (name, range) = text.split_once('=').ok_or_else(|| bad("expected NAME=FROM:TO:STEPS"))?;
    if !SWEEP_NAMES.contains(&name) {
        return Err(bad(&format!("NAME must be one of {}", SWEEP_NAMES.join(", "))));
    }
    let parts: Vec<&str> = range.split(':').collect();
    if parts.len() != 3 {
        return Err(bad("expected NAME=FROM:TO:STEPS"));
    }
    let from: f64 = parts[0].parse().map_err(|_| bad("FROM must be a number"))?;
    let to: f64 = parts[1].parse().map_err(|_| bad("TO must be a number"))?;
    let steps: usize = parts[2].parse().map_err(|_| bad("STEPS must be a whole number >= 1"))?;
    if steps == 0 || !from.is_finite() || !to.is_finite() {
        return Err(bad("STEPS must be >= 1 and FROM, TO finite"));
    }
    if log && (from <= 0.0 || to <= 0.0) {
        return Err(bad("--log needs FROM > 0 and TO > 0"));
    }
    let values = (0..steps)
        .map(|k| {
            let f = if steps == 1 { 0.0 } else { k as f64 / (steps - 1) as f64 };
            if log {
                (from.ln() + f * (to.ln() - from.ln())).exp()
            } else {
                from + f * (to - from)
            }
        })
        .collect();
    Ok(Sweep {
        name: name.to_string(),
        values,
    })
}

/// The spec with one swept parameter set.
fn with_param(base: &MixtureSpec, name: &str, v: f64) -> Result<MixtureSpec, InputError> {
    let mut s = base.clone();
    let binary_only = || {
        InputError::range(
            "sweep",
            name,
            "mass-ratio, size-ratio and phi-ratio sweeps need the binary parametrisation",
        )
    };
    match name {
        "phi" => s.phi = v,
        "alpha" => s.alpha.iter_mut().for_each(|a| *a = v),
        "mass-ratio" if s.binary_names => s.masses[0] = v,
        "size-ratio" if s.binary_names => s.diameters[0] = v,
        "phi-ratio" if s.binary_names => match &mut s.amounts {
            Amounts::PhiShares(w) => w[0] = v,
            Amounts::Counts(_) => return Err(binary_only()),
        },
        _ => return Err(binary_only()),
    }
    Ok(s)
}

fn solve_spec(spec: &MixtureSpec, args: &TheoryArgs) -> anyhow::Result<State> {
    let k = theory::kinetic_from_spec(spec)?;
    theory::solve(&k, args.driving, args.approx).map_err(|e| {
        // Where the Sonine c_i grow without bound there may be no root though the Maxwellian
        // estimate has one (a light species far colder than a heavy one, white noise).
        let maxwell = args.approx == Approx::Sonine && theory::solve(&k, args.driving, Approx::Maxwell).is_ok();
        if maxwell {
            // Two species: the scan covers every root within reach; more: a local search.
            let sonine = if k.s == 2 {
                "the first Sonine approximation has none here"
            } else {
                "none was found in the first Sonine approximation"
            };
            anyhow::anyhow!("{e}; {sonine}, the Maxwellian estimate has one (--approx maxwell), and `granmix dsmc` solves the Enskog equation")
        } else {
            e.into()
        }
    })
}

pub fn execute(args: &TheoryArgs) -> anyhow::Result<String> {
    let file = match &args.mixture.config {
        Some(p) => config::read_file(p)?,
        None => FileConfig::default(),
    };
    let spec = config::resolve_spec(&file, &args.mixture)?;
    let sweep = args.sweep.as_deref().map(|t| parse_sweep(t, args.log)).transpose()?;
    if sweep.is_none() && args.log {
        return Err(InputError::range("log", "set", "--log needs --sweep").into());
    }
    match sweep {
        None => {
            let st = solve_spec(&spec, args)?;
            if args.json {
                let v = json!({
                    "gamma": st.gamma,
                    "zeta_star": st.zeta_star,
                    "zeta_star_species": st.zeta_star_species,
                    "c": st.c,
                    "chi": st.chi,
                    "temperature_ratios": st.temperature_ratios,
                    "temperatures": st.temperatures,
                    "driving": args.driving,
                    "approx": args.approx,
                    "phi": spec.phi,
                });
                return Ok(serde_json::to_string_pretty(&v)? + "\n");
            }
            Ok(human(&st, args))
        }
        Some(sw) => sweep_csv(&spec, &sw, args),
    }
}

/// The sweep as CSV: the parameter, γ, ζ*, the c_i, and T_i/T_s for s > 2.
pub fn sweep_csv(spec: &MixtureSpec, sw: &Sweep, args: &TheoryArgs) -> anyhow::Result<String> {
    let s = spec.masses.len();
    let mut w = csv::Writer::from_writer(Vec::new());
    let mut header = vec![sw.name.clone(), "gamma".into(), "zeta_star".into()];
    header.extend((1..=s).map(|i| format!("c_{i}")));
    if s > 2 {
        header.extend((1..s).map(|i| format!("T{i}_over_T{s}")));
    }
    w.write_record(&header)?;
    // Validate every point before solving any, so bad input is reported as such (exit code 2).
    let kinetics = sw
        .values
        .iter()
        .map(|&v| theory::kinetic_from_spec(&with_param(spec, &sw.name, v)?))
        .collect::<Result<Vec<_>, InputError>>()?;
    let mut none = 0;
    for (&v, k) in sw.values.iter().zip(&kinetics) {
        let mut row = vec![v.to_string()];
        match theory::solve(k, args.driving, args.approx) {
            Ok(st) => {
                row.extend([st.gamma.to_string(), st.zeta_star.to_string()]);
                row.extend(st.c.iter().map(|c| c.to_string()));
                if s > 2 {
                    row.extend(st.temperature_ratios[..s - 1].iter().map(|t| t.to_string()));
                }
            }
            // No state at this point (the first Sonine balance can have no root): empty
            // cells, and the sweep goes on.
            Err(theory::TheoryError::NoSolution(_)) => {
                let width = 2 + s + if s > 2 { s - 1 } else { 0 };
                row.extend((0..width).map(|_| String::new()));
                none += 1;
            }
        }
        w.write_record(&row)?;
    }
    if none > 0 {
        eprintln!(
            "note: {none} of {} points have no state (empty cells){}",
            sw.values.len(),
            if args.approx == Approx::Sonine {
                ": the first Sonine approximation can have none where its c_i grow without bound; --approx maxwell solves there, and `granmix dsmc` gives the Enskog answer"
            } else {
                ""
            }
        );
    }
    Ok(String::from_utf8(w.into_inner()?)?)
}

fn human(st: &State, args: &TheoryArgs) -> String {
    use std::fmt::Write;
    let mut o = String::new();
    let s = st.c.len();
    let _ = writeln!(
        o,
        "granmix theory: {:?} state, {:?} approximation",
        args.driving, args.approx
    );
    if s <= 2 {
        let _ = writeln!(o, "gamma = T1/T2 = {}", decimals(st.gamma, 6));
    } else {
        for i in 0..s - 1 {
            let _ = writeln!(o, "T{}/T{} = {}", i + 1, s, decimals(st.temperature_ratios[i], 6));
        }
    }
    let _ = writeln!(o, "zeta* = {}", decimals(st.zeta_star, 6));
    for (i, c) in st.c.iter().enumerate() {
        let _ = writeln!(o, "c_{} = {}", i + 1, decimals(*c, 6));
    }
    for (i, row) in st.chi.iter().enumerate() {
        let cells: Vec<String> = row.iter().map(|&x| decimals(x, 6)).collect();
        let _ = writeln!(o, "chi_{}j = [{}]", i + 1, cells.join(", "));
    }
    if args.driving == crate::theory::Driving::Gaussian {
        let _ = writeln!(o, "(Gaussian thermostat: the HCS temperatures and c_i, DHGD02 Sec. V)");
    }
    // Against DSMC on 77 random states (docs/THEORY.md) the first Sonine temperature ratios
    // were within 3.4 % for |c_i| ≤ 0.8 and 5.3 % at 1.4, but 86 % off at c_1 = 173
    // (m1/m3 = 1/200, white noise).
    let c_max = st.c.iter().fold(0.0f64, |m, c| m.max(c.abs()));
    if args.approx == crate::theory::Approx::Sonine && c_max > 1.0 {
        let _ = writeln!(
            o,
            "note: |c_i| up to {}: the first Sonine approximation assumes |c_i| << 1 (DHGD02 Sec. III) and may be far off here; `granmix dsmc` solves the Enskog equation without it",
            decimals(c_max, 3)
        );
    }
    o
}
