//! `granmix reproduce [fig1 … fig7 | all] --out DIR [--quick]`.

use crate::cli::ReproduceArgs;
use crate::error::InputError;
use crate::figures::{self, Settings, ALL};

pub fn execute(args: &ReproduceArgs) -> anyhow::Result<String> {
    let mut which = Vec::new();
    for f in &args.figures {
        if f == "all" {
            which.extend(ALL.iter().map(|s| s.to_string()));
        } else if ALL.contains(&f.as_str()) {
            which.push(f.clone());
        } else {
            return Err(InputError::range("figure", f, "one of fig1 … fig7 or all").into());
        }
    }
    which.dedup();
    let st = if args.quick {
        Settings::quick()
    } else {
        Settings::full()
    };
    let t = std::time::Instant::now();
    let report = figures::reproduce(&which, &st, &args.out)?;
    Ok(format!(
        "{} figures in {:.1} s; report: {}\n",
        which.len(),
        t.elapsed().as_secs_f64(),
        report.display()
    ))
}
