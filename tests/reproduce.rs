//! `granmix reproduce --quick` and `granmix sweep`: outputs, sanity of the data, resume, shards.

use std::path::Path;
use std::process::{Command, Output};

fn granmix(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_granmix"))
        .args(args)
        .output()
        .expect("binary runs")
}

#[test]
fn quick_reproduction_writes_everything_and_agrees_with_theory_at_alpha_095() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("repro");
    let o = granmix(&["reproduce", "--quick", "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for k in 1..=7 {
        for ext in ["csv", "svg", "png"] {
            let p = out.join(format!("fig{k}.{ext}"));
            assert!(
                p.metadata().map(|m| m.len() > 100).unwrap_or(false),
                "{} missing or empty",
                p.display()
            );
        }
    }
    let report = std::fs::read_to_string(out.join("REPORT.md")).unwrap();
    for k in 1..=7 {
        assert!(report.contains(&format!("](fig{k}.png)")), "report lacks fig{k}");
    }
    // The paper's finding: good agreement at α = 0.95, φ = 0.1. Every MD point within 10 % of the
    // Sonine theory there (the paper's replicas scatter by ~3 %; the quick preset's shorter
    // windows by a few percent more).
    let mut checked = 0;
    for k in 2..=4 {
        let mut rdr = csv::Reader::from_path(out.join(format!("fig{k}.csv"))).unwrap();
        let h = rdr.headers().unwrap().clone();
        let col = |n: &str| h.iter().position(|x| x == n).unwrap();
        for rec in rdr.records() {
            let rec = rec.unwrap();
            let f = |n: &str| rec[col(n)].parse::<f64>().unwrap();
            assert!(f("gamma_md_mean").is_finite() && f("gamma_sonine").is_finite() && f("gamma_maxwell").is_finite());
            assert!(f("replicas") >= 2.0);
            if f("alpha") == 0.95 && f("phi") == 0.1 {
                let dev = (f("gamma_md_mean") / f("gamma_sonine") - 1.0).abs();
                assert!(
                    dev < 0.10,
                    "fig{k} at {:?}: MD {} vs Sonine {}",
                    rec,
                    f("gamma_md_mean"),
                    f("gamma_sonine")
                );
                checked += 1;
            }
        }
        // The theory curves have at least 100 points per state.
        let lines = std::fs::read_to_string(out.join(format!("fig{k}_theory.csv")))
            .unwrap()
            .lines()
            .count();
        assert!(lines > 4 * 100, "fig{k}_theory.csv has {lines} lines");
    }
    assert_eq!(checked, 3 * 4);
}

const SWEEP: &str = "kind = \"simulate\"\nreplicas = 2\nseed = 9\n[mixture]\nparticles = 200\n\
[protocol]\nhaff_samples = 20\ngamma_collisions = 4.0\ngamma_samples = 100\n\
[grid]\nmass_ratio = [1.0, 3.0]\nalpha = { from = 0.8, to = 1.0, steps = 3 }\n";

fn write_sweep(dir: &Path, name: &str, text: &str) -> std::path::PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

fn run_ok(args: &[&str]) {
    let o = granmix(args);
    assert!(o.status.success(), "{args:?}: {}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn an_interrupted_sweep_resumes_to_the_same_csv() {
    let dir = tempfile::tempdir().unwrap();
    let a = write_sweep(dir.path(), "a.toml", SWEEP);
    run_ok(&["sweep", a.to_str().unwrap()]);
    let full = std::fs::read_to_string(dir.path().join("a.csv")).unwrap();
    assert_eq!(full.lines().count(), 1 + 2 * 3 * 2);
    // An interruption: the header, some finished rows in a different order, and a torn line.
    let lines: Vec<&str> = full.lines().collect();
    let b = write_sweep(dir.path(), "b.toml", SWEEP);
    let partial = format!("{}\n{}\n{}\n{}", lines[0], lines[5], lines[2], &lines[7][..20]);
    std::fs::write(dir.path().join("b.csv"), partial).unwrap();
    let o = granmix(&["sweep", b.to_str().unwrap()]);
    assert!(o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stdout).contains("2 already done, 10 run now"),
        "{}",
        String::from_utf8_lossy(&o.stdout)
    );
    assert_eq!(std::fs::read_to_string(dir.path().join("b.csv")).unwrap(), full);
    // Running a finished sweep again does nothing and changes nothing.
    let o = granmix(&["sweep", b.to_str().unwrap()]);
    assert!(String::from_utf8_lossy(&o.stdout).contains("12 already done, 0 run now"));
    assert_eq!(std::fs::read_to_string(dir.path().join("b.csv")).unwrap(), full);
    // Resuming under a different definition (here another protocol) is refused, not mixed in.
    std::fs::write(&b, SWEEP.replace("gamma_collisions = 4.0", "gamma_collisions = 5.0")).unwrap();
    let o = granmix(&["sweep", b.to_str().unwrap()]);
    assert!(!o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("different sweep"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
}

#[test]
fn shards_merge_into_the_whole_sweep() {
    let dir = tempfile::tempdir().unwrap();
    let a = write_sweep(dir.path(), "whole.toml", SWEEP);
    run_ok(&["sweep", a.to_str().unwrap()]);
    let whole = std::fs::read_to_string(dir.path().join("whole.csv")).unwrap();
    let sub = dir.path().join("sharded");
    std::fs::create_dir(&sub).unwrap();
    let s = write_sweep(&sub, "whole.toml", SWEEP);
    run_ok(&["sweep", s.to_str().unwrap(), "--shard", "1/2"]);
    // Merging with a shard missing reports it.
    let o = granmix(&["sweep", s.to_str().unwrap(), "--merge"]);
    assert!(
        String::from_utf8_lossy(&o.stdout).contains("6 tasks are still missing"),
        "{}",
        String::from_utf8_lossy(&o.stdout)
    );
    run_ok(&["sweep", s.to_str().unwrap(), "--shard", "2/2"]);
    run_ok(&["sweep", s.to_str().unwrap(), "--merge"]);
    assert_eq!(std::fs::read_to_string(sub.join("whole.csv")).unwrap(), whole);
}

#[test]
fn a_driven_point_that_collapses_is_recorded_and_the_sweep_goes_on() {
    // White noise at α = 0.2 falls into inelastic collapse (tests/protocol.rs). Until the
    // fifty-third session that error ended the whole sweep; now its rows say where the
    // collapse began and carry no γ, and the other points run.
    let dir = tempfile::tempdir().unwrap();
    let s = write_sweep(
        dir.path(),
        "c.toml",
        "kind = \"simulate\"\nreplicas = 2\nseed = 9\n[mixture]\nparticles = 1000\nmass_ratio = 8.0\n\
         [protocol]\ngamma_collisions = 4.0\ngamma_samples = 100\n[drive]\nmode = \"stochastic\"\n\
         [grid]\nalpha = [0.2, 0.9]\n",
    );
    run_ok(&["sweep", s.to_str().unwrap()]);
    let mut rdr = csv::Reader::from_path(dir.path().join("c.csv")).unwrap();
    let h = rdr.headers().unwrap().clone();
    let col = |n: &str| h.iter().position(|x| x == n).unwrap();
    let rows: Vec<csv::StringRecord> = rdr.records().map(|r| r.unwrap()).collect();
    assert_eq!(rows.len(), 4);
    for r in &rows {
        if &r[col("alpha")] == "0.2" {
            assert_eq!(&r[col("stopped_early")], "true");
            assert!(r[col("stopped_at")].parse::<f64>().unwrap() >= 0.0);
            assert_eq!(&r[col("gamma_mean")], "");
            assert_eq!(&r[col("samples")], "0");
        } else {
            // White noise, m1/m2 = 8, α = 0.9: the Enskog γ is ~1.8; a measured one is finite.
            assert!(r[col("gamma_mean")].parse::<f64>().unwrap() > 1.0);
            assert_eq!(&r[col("stopped_early")], "false");
        }
    }
}

#[test]
fn theory_sweeps_run_too() {
    let dir = tempfile::tempdir().unwrap();
    let t = write_sweep(
        dir.path(),
        "t.toml",
        "kind = \"theory\"\ndriving = \"stochastic\"\n[mixture]\nphi = 0.0\n[grid]\nmass_ratio = { from = 1, to = 10, steps = 10 }\nalpha = [0.6, 0.8]\n",
    );
    run_ok(&["sweep", t.to_str().unwrap()]);
    let csv = std::fs::read_to_string(dir.path().join("t.csv")).unwrap();
    assert_eq!(
        csv.lines().next().unwrap(),
        "point,replica,mass_ratio,alpha,gamma,zeta_star,c_1,c_2"
    );
    assert_eq!(csv.lines().count(), 21);
    // A point without a state (no root of the first Sonine white-noise balance: tests/dsmc.rs)
    // is a row of empty cells, and the sweep goes on (the sweep stopped there before).
    let t = write_sweep(
        dir.path(),
        "none.toml",
        "kind = \"theory\"\ndriving = \"stochastic\"\n[mixture]\nphi = 0.23\nsize_ratio = 2.84\nphi_ratio = 435.2\nalpha11 = 0.18\nalpha12 = 0.40\nalpha22 = 0.58\n[grid]\nmass_ratio = [2.77e-3, 1.0]\n",
    );
    run_ok(&["sweep", t.to_str().unwrap()]);
    let csv = std::fs::read_to_string(dir.path().join("none.csv")).unwrap();
    let rows: Vec<Vec<&str>> = csv.lines().skip(1).map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 2, "{csv}");
    assert!(rows[0][3..].iter().all(|c| c.is_empty()), "{csv}");
    assert!(rows[1][3..].iter().all(|c| c.parse::<f64>().is_ok()), "{csv}");
}

#[test]
fn bad_sweep_files_are_rejected_clearly() {
    let dir = tempfile::tempdir().unwrap();
    let cases = [
        ("kind = \"simulate\"\n", "missing field `grid`"),
        ("kind = \"dance\"\n[grid]\nalpha = [1.0]\n", "line 1"),
        ("kind = \"simulate\"\n[grid]\ncolour = [1.0]\n", "grid = colour"),
        (
            "kind = \"simulate\"\n[grid]\nalpha = [0.5, 1.5]\n",
            "invalid alpha = 1.5",
        ),
        (
            "kind = \"simulate\"\n[grid]\nphi = { from = 0.1, to = 0.2, steps = 0 }\n",
            "grid.phi = 0",
        ),
        (
            "kind = \"theory\"\n[protocol]\nhaff_samples = 3\n[grid]\nalpha = [0.9]\n",
            "kind = \"simulate\" only",
        ),
        (
            "kind = \"simulate\"\nbogus = 1\n[grid]\nalpha = [0.9]\n",
            "unknown field `bogus`",
        ),
    ];
    for (k, (text, needle)) in cases.iter().enumerate() {
        let p = write_sweep(dir.path(), &format!("bad{k}.toml"), text);
        let o = granmix(&["sweep", p.to_str().unwrap()]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "case {k}: {err}");
        assert!(err.contains(needle), "case {k}: {err:?} lacks {needle:?}");
        assert!(
            !dir.path().join(format!("bad{k}.csv")).exists(),
            "case {k} wrote output"
        );
    }
    let p = write_sweep(dir.path(), "ok.toml", SWEEP);
    let o = granmix(&["sweep", p.to_str().unwrap(), "--shard", "3/2"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("shard = 3/2"));
}
