//! The real binary: outputs, determinism, and clear errors with exit code 2 for bad input.

use std::path::Path;
use std::process::{Command, Output};

fn granmix(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_granmix"))
        .args(args)
        .output()
        .expect("binary runs")
}

const QUICK: &[&str] = &[
    "--haff-samples",
    "50",
    "--gamma-collisions",
    "5",
    "--gamma-samples",
    "200",
    "-n",
    "300",
];

fn simulate(extra: &[&str]) -> Output {
    let mut a = vec!["simulate"];
    a.extend_from_slice(QUICK);
    a.extend_from_slice(extra);
    granmix(&a)
}

#[test]
fn simulate_writes_series_and_summary() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let o = simulate(&["--replicas", "2", "--out", out.to_str().unwrap(), "--json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    for key in [
        "gamma_mean",
        "gamma_std",
        "replicas",
        "collisions",
        "wall_seconds",
        "runs",
    ] {
        assert!(v.get(key).is_some(), "missing {key}");
    }
    let runs = v["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 2);
    for key in [
        "seed",
        "gamma_mean",
        "gamma_sem",
        "samples",
        "haff_slope",
        "stopped_early",
        "setup_seconds",
    ] {
        assert!(runs[0].get(key).is_some(), "missing runs[].{key}");
    }
    let file: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(file["gamma_mean"], v["gamma_mean"]);
    let csv = std::fs::read_to_string(out.join("replica_1.csv")).unwrap();
    let mut lines = csv.lines();
    assert_eq!(
        lines.next().unwrap(),
        "collisions_per_particle,time,T,T_1,T_2,gamma,ln_T_over_T0,phase"
    );
    assert!(lines.count() >= 50);
    assert!(out.join("replica_2.csv").exists());
}

#[test]
fn replicas_stopped_before_any_gamma_sample_are_explained() {
    // A tolerance no cooling meets stops every replica at its first sample: γ is NaN, and the
    // text says why and what to change.
    let o = simulate(&["--replicas", "2", "--haff-tolerance", "1e-9"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("gamma = T1/T2 = NaN"), "{text}");
    assert!(
        text.contains("2 of 2 replicas stopped before their first gamma sample"),
        "{text}"
    );
    assert!(text.contains("--haff-collisions"), "{text}");
    // A normal run has no such note.
    let o = simulate(&["--replicas", "1"]);
    assert!(!String::from_utf8_lossy(&o.stdout).contains("before their first gamma sample"));
}

#[test]
fn the_neighbour_structure_does_not_change_the_results() {
    // Cells, lists and all pairs only choose which pairs are tested; every contact time is a
    // function of the pair's records, and the running sums do not depend on which particle
    // held an event. So the outputs agree to the last digit, but for the timings, the count of
    // events (crossings and rebuilds are events) and the structure's name. φ = 0.35: a dense
    // fluid, melted from relaxed random positions, with a size ratio and unequal masses.
    // (Before the sums took a collision's two energy changes together, the temperatures
    // here differed in their last digits.)
    let strip = |o: Output| {
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let mut v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        let m = v.as_object_mut().unwrap();
        for key in ["collisions_per_second", "wall_seconds", "neighbours"] {
            assert!(m.remove(key).is_some(), "missing {key}");
        }
        for r in m["runs"].as_array_mut().unwrap() {
            for key in ["events", "setup_seconds"] {
                assert!(r.as_object_mut().unwrap().remove(key).is_some(), "missing {key}");
            }
        }
        v
    };
    let run = |nb: &str, n: &str| {
        strip(granmix(&[
            "simulate",
            "-n",
            n,
            "--phi",
            "0.35",
            "--size-ratio",
            "1.5",
            "--mass-ratio",
            "3",
            "--replicas",
            "2",
            "--haff-collisions",
            "10",
            "--gamma-collisions",
            "30",
            "--neighbours",
            nb,
            "--json",
        ]))
    };
    // (All pairs test 27 images of every pair: at N = 400 only.)
    assert_eq!(run("cells", "2000"), run("lists", "2000"), "lists against cells");
    assert_eq!(run("cells", "400"), run("all-pairs", "400"), "all pairs against cells");
}

#[test]
fn same_seed_same_result_bit_for_bit() {
    let a = simulate(&["--seed", "99", "--json"]);
    let b = simulate(&["--seed", "99", "--json"]);
    let c = simulate(&["--seed", "100", "--json"]);
    let g = |o: &Output| {
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        v["runs"]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| r["gamma_mean"].as_f64().unwrap().to_bits())
            .collect::<Vec<_>>()
    };
    assert_eq!(g(&a), g(&b));
    assert_ne!(g(&a), g(&c));
}

#[test]
fn config_file_is_read_and_flags_override_it() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("c.toml");
    std::fs::write(&cfg, "seed = 5\nreplicas = 1\n[mixture]\nphi = 0.05\nparticles = 200\nmass_ratio = 2.0\nalpha = 0.9\n[protocol]\nhaff_samples = 20\ngamma_collisions = 2.0\ngamma_samples = 50\n").unwrap();
    let o = granmix(&["simulate", "--config", cfg.to_str().unwrap(), "--alpha", "1", "--json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["replicas"], 1);
    assert_eq!(v["mixture"]["particles"], 200);
    assert_eq!(v["mixture"]["species"][0]["mass"], 2.0);
    assert_eq!(v["mixture"]["alpha"][0][1], 1.0);
    assert!(v["haff_check"].as_str().unwrap().starts_with("skipped"));
}

/// A bad input: exit code 2, a one-line message naming `needle`, and no output folder.
fn rejects(args: &[&str], needle: &str) {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("never");
    let mut a: Vec<&str> = vec!["simulate", "--out", out.to_str().unwrap()];
    a.extend_from_slice(args);
    let o = granmix(&a);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
    assert!(err.contains(needle), "{args:?}: message {err:?} lacks {needle:?}");
    assert_eq!(err.trim().lines().count(), 1, "{args:?}: not one line: {err}");
    assert!(!Path::new(&out).exists(), "{args:?} left an output folder");
    assert_eq!(
        std::fs::read_dir(dir.path()).unwrap().count(),
        0,
        "{args:?} left files behind"
    );
}

#[test]
fn bad_inputs_are_rejected_clearly() {
    rejects(&["--alpha", "0"], "alpha = 0");
    rejects(&["--alpha", "1.2"], "0 < alpha <= 1");
    rejects(&["--alpha12", "-0.5"], "alpha12 = -0.5");
    rejects(&["--phi", "0"], "phi = 0");
    rejects(&["--phi", "0.5"], "0 < phi < 0.5");
    rejects(&["--phi", "0.7"], "phi = 0.7");
    rejects(&["-n", "1"], "particles = 1");
    rejects(&["--phi-ratio", "0.0001", "-n", "100"], "species 1");
    rejects(&["--mass-ratio", "-2"], "mass-ratio = -2");
    rejects(&["--size-ratio", "0"], "size-ratio = 0");
    rejects(&["--replicas", "0"], "replicas = 0");
    rejects(&["--haff-samples", "1"], "haff-samples = 1");
    // Inputs that made the run hang until the fifty-third session (NaN velocities from a
    // momentum sum that overflowed; flights crossing the box ~10⁵ times a collision; 10³⁰⁸
    // kicks a collision), named in exponent form, not in 300 digits.
    rejects(
        &["--mass-ratio", "1e308"],
        "mass-ratio = 1e308: MD needs a value within 1e-100 ..= 1e100",
    );
    rejects(&["--phi", "1e-308"], "phi = 1e-308: MD needs phi >= 1e-6");
    // Driven runs of disparate masses hung (white noise beyond ~1e10, walls from 1e40) or
    // ran at a few hundred collisions a second (white noise at 1e8).
    rejects(
        &["--driving", "stochastic", "--mass-ratio", "1e10"],
        "mass-ratio = 10000000000: driven runs",
    );
    rejects(
        &["--driving", "wall", "--mass-ratio", "1e-40"],
        "mass-ratio = 1e-40: driven runs",
    );
    // A flight after a wall hit shorter than the clock's round-off: the run stood still.
    rejects(
        &["--driving", "wall", "--wall-speed", "1e20"],
        "wall-speed = 1e20: at most 1e10",
    );
    rejects(&["--driving", "stochastic", "--noise", "1e-308"], "noise = 1e-308");
    rejects(
        &["--driving", "stochastic", "--kick-interval", "1e-308"],
        "kick-interval = 1e-308: at least 1e-3",
    );
    // Beyond the engine's 32-bit particle numbers; then a size whose engine alone needs at
    // least 4 × 10⁹ × 96 B = 384 GB, more than any machine of this project's kind has: refused
    // at once, before any set-up, rather than killed by the kernel mid-way.
    rejects(&["-n", "5000000000"], "particles = 5000000000: at most 4294967294");
    rejects(&["-n", "4000000000", "--replicas", "1"], "MemAvailable");
    // The computed φ is named as given, without its round-off (0.4500000000000001).
    rejects(
        &[
            "--driving",
            "wall",
            "--phi",
            "0.45",
            "--size-ratio",
            "2",
            "--phi-ratio",
            "0.3",
        ],
        "phi = 0.45: wall runs are supported up to phi = 0.3",
    );
}

#[test]
fn walls_take_phi_0_3_whatever_its_round_off() {
    // This mixture's φ computes to 0.30000000000000004, which walls refused until the
    // fifty-second session.
    let o = granmix(&[
        "simulate",
        "--driving",
        "wall",
        "--phi",
        "0.3",
        "--size-ratio",
        "1.5",
        "-n",
        "999",
        "--replicas",
        "1",
        "--gamma-collisions",
        "2",
        "--gamma-samples",
        "100",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

/// Lists asked for at a size only cells fit: refused, the message saying cells would fit.
/// The size is set from this machine's `MemAvailable` so that the lists' lower bound (~199 B
/// per particle at φ = 0.45) is 1.3 times it and the cells' (~101 B) two thirds of it.
#[test]
fn lists_too_large_for_the_memory_are_refused_with_the_cells_figure() {
    let Some(available) = granmix::memory::available_memory() else {
        return; // a system that does not say: no check is made
    };
    let n = (available / 150).to_string();
    rejects(
        &["-n", &n, "--phi", "0.45", "--neighbours", "lists", "--replicas", "1"],
        "with --neighbours cells (slower at this density) it needs at least",
    );
}

#[test]
fn bench_refuses_sizes_the_memory_cannot_hold() {
    for extra in [&[][..], &["--alternate"][..]] {
        let mut args = vec!["bench", "--sizes", "1000,4000000000", "--case", "mono-elastic phi=0.1"];
        args.extend_from_slice(extra);
        let o = granmix(&args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{extra:?}: {err}");
        assert!(err.contains("GB available (MemAvailable)"), "{extra:?}: {err}");
        assert!(o.stdout.is_empty(), "{extra:?}: a state was timed before the refusal");
    }
}

#[test]
fn bad_config_files_are_rejected_clearly() {
    let dir = tempfile::tempdir().unwrap();
    let cases = [
        ("[mixture]\nphi = 0.1\nbogus = 3\n", "unknown field `bogus`"),
        // The line of a key that starts a line (this said "line 2" until the fifty-second session).
        ("[mixture]\nphi = 0.1\nbogus = 3\n", "line 3: unknown field"),
        ("[mixture\nphi = 0.1\n", "line 1"),
        ("[mixture]\nphi = \"dense\"\n", "line 2"),
        ("colour = 1\n", "unknown field `colour`"),
        ("[[mixture.species]]\nmass = 0\ndiameter = 1\ncount = 10\n[[mixture.species]]\nmass = 1\ndiameter = 1\ncount = 10\n", "mixture.species[1].mass = 0"),
    ];
    for (k, (text, needle)) in cases.iter().enumerate() {
        let p = dir.path().join(format!("bad{k}.toml"));
        std::fs::write(&p, text).unwrap();
        rejects(&["--config", p.to_str().unwrap()], needle);
    }
}

#[test]
fn three_species_from_toml() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("three.toml");
    std::fs::write(
        &cfg,
        "replicas = 1\n[mixture]\nphi = 0.1\nalpha = 0.9\n\
         [[mixture.species]]\nmass = 4.0\ndiameter = 1.0\ncount = 200\n\
         [[mixture.species]]\nmass = 2.0\ndiameter = 1.0\ncount = 200\n\
         [[mixture.species]]\nmass = 1.0\ndiameter = 1.0\ncount = 200\n\
         [protocol]\nhaff_samples = 100\ngamma_collisions = 40.0\ngamma_samples = 4000\n",
    )
    .unwrap();
    let o = granmix(&["simulate", "--config", cfg.to_str().unwrap(), "--json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["mixture"]["species"].as_array().unwrap().len(), 3);
    let ratios = v["runs"][0]["temperature_ratios"].as_array().unwrap();
    // Heavier species run hotter in the HCS (paper Fig. 2): T1/T3 > T2/T3 > 1. At α = 0.9 the
    // binary runs give γ(4:1) ≈ 1.16 and γ(2:1) ≈ 1.06, so the gaps are ~0.1 and ~0.06, far above
    // the scatter of a 40-collision window (~0.01).
    let r: Vec<f64> = ratios.iter().map(|x| x.as_f64().unwrap()).collect();
    assert!(r[0] > r[1] && r[1] > 1.0, "{r:?}");
}

#[test]
fn theory_prints_json_and_sweeps() {
    let o = granmix(&["theory", "--mass-ratio", "8", "--json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    for key in ["gamma", "zeta_star", "c", "chi"] {
        assert!(v.get(key).is_some(), "missing {key}");
    }
    assert_eq!(v["chi"].as_array().unwrap().len(), 2);
    let o = granmix(&[
        "theory",
        "--sweep",
        "phi-ratio=0.1:10:5",
        "--log",
        "--driving",
        "stochastic",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8(o.stdout).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines[0], "phi-ratio,gamma,zeta_star,c_1,c_2");
    assert_eq!(lines.len(), 6);
    let mid: f64 = lines[3].split(',').next().unwrap().parse().unwrap();
    assert!((mid - 1.0).abs() < 1e-12, "geometric midpoint {mid}");
    // The dilute limit is allowed in the theory (not in MD).
    assert!(granmix(&["theory", "--phi", "0"]).status.success());
    // A point where the first Sonine balance has no root (a light, large, numerous species
    // under strong white noise: tests/dsmc.rs) is a row of empty cells, and the sweep goes on
    // (it stopped there before, with nothing written).
    #[rustfmt::skip]
    let o = granmix(&[
        "theory", "--size-ratio", "2.84", "--phi-ratio", "435.2", "--phi", "0.23", "--alpha11", "0.18",
        "--alpha12", "0.40", "--alpha22", "0.58", "--driving", "stochastic", "--sweep", "mass-ratio=2.77e-3:1:4", "--log",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8(o.stdout).unwrap();
    let rows: Vec<Vec<&str>> = text.lines().skip(1).map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 4);
    assert!(rows[0][1..].iter().all(|c| c.is_empty()), "{text}");
    assert!(
        rows[1..]
            .iter()
            .all(|r| r[1..].iter().all(|c| c.parse::<f64>().is_ok())),
        "{text}"
    );
    assert!(String::from_utf8_lossy(&o.stderr).contains("1 of 4 points have no state"));
    // Heavy- and light-particle limits (γ ≈ 0.157 m1/m2 and 6.36 m1/m2): the text gives γ, ζ*
    // and c_1 as the JSON has them, to five significant digits at least (six decimals
    // within 1e-3..1e6, six significant digits in exponent form beyond). Fixed decimals
    // alone printed γ = 0.000006 and ζ* = 0.000553 at m1/m2 = 1e-6.
    for ratio in ["1e10", "1e-6"] {
        let args = ["theory", "--mass-ratio", ratio];
        let o = granmix(&args);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let text = String::from_utf8(o.stdout).unwrap();
        let v: serde_json::Value = serde_json::from_slice(&granmix(&[&args[..], &["--json"]].concat()).stdout).unwrap();
        let shown = |key: &str| -> f64 {
            let line = text
                .lines()
                .find(|l| l.starts_with(key))
                .unwrap_or_else(|| panic!("no {key} in {text}"));
            line.rsplit(" = ").next().unwrap().parse().unwrap()
        };
        for (key, value) in [
            ("gamma", v["gamma"].as_f64().unwrap()),
            ("zeta*", v["zeta_star"].as_f64().unwrap()),
            ("c_1", v["c"][0].as_f64().unwrap()),
        ] {
            let off = (shown(key) - value).abs();
            assert!(
                off <= 5e-5 * value.abs(),
                "{ratio} {key}: {} against {value}",
                shown(key)
            );
        }
    }
}

#[test]
fn theory_and_dsmc_reject_bad_input() {
    for (args, needle) in [
        (vec!["theory", "--alpha", "0"], "alpha = 0"),
        (vec!["theory", "--phi", "0.6"], "phi = 0.6"),
        (vec!["theory", "--mass-ratio", "0"], "mass-ratio = 0"),
        // Beyond the range of doubles in the moments (before: "no root", exit 1).
        (vec!["theory", "--mass-ratio", "1e308"], "mass-ratio = 1e308"),
        (vec!["theory", "--size-ratio", "1e-60"], "size-ratio = 1e-60"),
        // The theory has a state there now; DSMC would take minutes to hours.
        (vec!["dsmc", "--mass-ratio", "1e5"], "mass-ratio = 100000"),
        (vec!["dsmc", "--noise", "1"], "noise = 1"),
        (
            vec!["dsmc", "--driving", "stochastic", "--noise", "1e300"],
            "noise = 1e300",
        ),
        // ~1e30 candidates a step: an aborted allocation (exit 101) before.
        (
            vec!["dsmc", "--driving", "stochastic", "--noise", "1e50"],
            "noise = 1e50: at dt = 0.05",
        ),
        (vec!["theory", "--sweep", "colour=1:2:3"], "sweep = colour=1:2:3"),
        (vec!["theory", "--sweep", "phi=0:0.3"], "NAME=FROM:TO:STEPS"),
        (vec!["theory", "--sweep", "alpha=0.1:1.2:4"], "alpha11 = 1.2"),
        (
            vec!["theory", "--sweep", "phi=0:0.3:4", "--log"],
            "--log needs FROM > 0",
        ),
    ] {
        let o = granmix(&args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(needle), "{args:?}: {err:?} lacks {needle:?}");
        assert_eq!(err.trim().lines().count(), 1);
    }
}

#[test]
fn dsmc_prints_json_and_writes_histograms() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("d");
    let o = granmix(&[
        "dsmc",
        "--mass-ratio",
        "4",
        "-n",
        "3000",
        "--collisions",
        "10",
        "--json",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    for key in ["gamma", "gamma_sem", "c", "c_sem", "zeta_star"] {
        assert!(v.get(key).is_some(), "missing {key}");
    }
    assert_eq!(v["c"].as_array().unwrap().len(), 2);
    let h = std::fs::read_to_string(out.join("speed_distribution_1.csv")).unwrap();
    assert_eq!(h.lines().next().unwrap(), "c,measured,measured_sem,sonine,maxwell");
    let o = granmix(&["dsmc", "--dt", "0"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("dt = 0"));
    // Until the fifty-third session these never ended (a step of 1e-308; an infinite volume
    // at φ = 1e-308) or aborted on a failed allocation (~10²⁸ candidates a step).
    for (args, needle) in [
        (&["--dt", "1e-308"][..], "dt = 1e-308: 1e-4 <= dt"),
        (&["--phi", "1e-308"][..], "phi = 1e-308: DSMC takes phi = 0"),
        (&["--size-ratio", "1e9"][..], "candidate collisions a step"),
    ] {
        let o = granmix(&[&["dsmc", "-n", "2000"][..], args].concat());
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(needle), "{args:?}: {err}");
    }
}

#[test]
fn driven_simulate_keeps_the_summary_keys_and_writes_profiles() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("w");
    let o = granmix(&[
        "simulate",
        "--driving",
        "wall",
        "-n",
        "300",
        "--replicas",
        "1",
        "--gamma-collisions",
        "5",
        "--gamma-samples",
        "200",
        "--json",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    for key in [
        "gamma_mean",
        "gamma_std",
        "replicas",
        "collisions",
        "wall_seconds",
        "runs",
    ] {
        assert!(v.get(key).is_some(), "missing {key}");
    }
    for key in [
        "seed",
        "gamma_mean",
        "gamma_sem",
        "samples",
        "haff_slope",
        "stopped_early",
        "energy_input",
        "bulk_gamma",
    ] {
        assert!(v["runs"][0].get(key).is_some(), "missing runs[].{key}");
    }
    let p = std::fs::read_to_string(out.join("profile_1.csv")).unwrap();
    assert_eq!(p.lines().next().unwrap(), "z,n_1,n_2,T_1,T_2");
    assert_eq!(p.lines().count(), 21);
    let o = granmix(&["simulate", "--driving", "stochastic", "--alpha", "1"]);
    assert_eq!(o.status.code(), Some(2), "{}", String::from_utf8_lossy(&o.stderr));
}

/// `granmix bench ARGS --json`, which must succeed, parsed.
fn bench_json(args: &[&str]) -> serde_json::Value {
    let out = granmix(&[&["bench"], args, &["--json"]].concat());
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).expect("JSON")
}

/// `bench --json` keeps the keys issue 6 names, and its figures are consistent with what the
/// engine is: every collision is an event, stale events are a fraction of the events, a
/// particle takes at least its 64-byte record and a 16-byte collision candidate, and the
/// process's resident peak (where the system reports one) is positive.
#[test]
fn bench_prints_the_json_keys_of_issue_6() {
    let v = bench_json(&[
        "--sizes",
        "1000",
        "--case",
        "phi=0.2",
        "--warmup",
        "0.5",
        "--collisions",
        "2",
        "--repeat",
        "1",
    ]);
    let results = v["results"].as_array().expect("results");
    // "phi=0.2" picks the monodisperse state and the σ1/σ2 = 4 mixture.
    assert_eq!(results.len(), 2);
    for r in results {
        for key in [
            "case",
            "n",
            "phi",
            "collisions_per_second",
            "events_per_collision",
            "bytes_per_particle",
        ] {
            assert!(!r[key].is_null(), "{key} missing in {r}");
        }
        assert!((r["phi"].as_f64().unwrap() - 0.2).abs() < 1e-9, "{r}");
        assert!(r["collisions_per_second"].as_f64().unwrap() > 0.0);
        let events = r["events_per_collision"].as_f64().unwrap();
        assert!(events >= 1.0, "{r}");
        assert!(r["stale_per_collision"].as_f64().unwrap() < events);
        assert!(r["bytes_per_particle"].as_f64().unwrap() >= 80.0, "{r}");
        if let Some(peak) = r["peak_rss_bytes_per_particle"].as_f64() {
            assert!(peak > 0.0, "{r}");
        }
    }
}

/// The peak memory of a run is the engine's arrays and the program, no more: the set-up's
/// positions and velocities are freed before the neighbour structures are built, and freed
/// arrays leave the resident set (`huge_pages::unmap_large_blocks_on_free`). N = 5 × 10⁵ at
/// φ = 0.1, where the engine's arrays take 119 B per particle (59 MB). The allowance: the
/// program's own resident memory (the same command at N = 1000, ~5 MB) and 10 % of the
/// engine's arrays for the allocator's slack. Measured: 0.5 MB above the program's memory;
/// before these changes, 23 MB (set-up arrays alive beside the engine, freed arrays kept).
#[test]
fn bench_peak_memory_is_the_engines_arrays() {
    let peak = |n: &str| -> Option<(f64, f64)> {
        let v = bench_json(&[
            "--sizes",
            n,
            "--case",
            "mono-elastic phi=0.1",
            "--warmup",
            "0",
            "--collisions",
            "0.05",
            "--repeat",
            "1",
        ]);
        let r = &v["results"][0];
        let n = r["n"].as_f64().unwrap();
        Some((
            r["peak_rss_bytes_per_particle"].as_f64()? * n,
            r["bytes_per_particle"].as_f64().unwrap() * n,
        ))
    };
    // Where the system reports no peak (not Linux), there is nothing to check.
    let Some((program, _)) = peak("1000") else { return };
    let (total, engine) = peak("500000").expect("a peak at N = 5e5 where there is one at 1000");
    let allowance = program + 0.1 * engine;
    assert!(
        total <= engine + allowance,
        "peak {total:.3e} B against the engine's {engine:.3e} B and an allowance of {allowance:.3e} B"
    );
}

/// `bench --alternate` times every state and size in turn and reports each (state, size) once,
/// with equal collisions per segment for all of them, every segment's speed, no per-state
/// peak memory (all are alive at once), and the memory's latency before each round.
#[test]
fn bench_alternate_reports_every_state_once() {
    let v = bench_json(&[
        "--sizes",
        "1000,2000",
        "--case",
        "phi=0.1",
        "--warmup",
        "0.5",
        "--collisions",
        "1",
        "--repeat",
        "2",
        "--alternate",
    ]);
    let results = v["results"].as_array().expect("results");
    let seen: Vec<(String, u64)> = results
        .iter()
        .map(|r| (r["case"].as_str().unwrap().to_string(), r["n"].as_u64().unwrap()))
        .collect();
    let (mono, fig1) = ("mono-elastic phi=0.1", "fig1 m1/m2=8 alpha=0.8 phi=0.1");
    let want: Vec<(String, u64)> = [(mono, 1000), (fig1, 1000), (mono, 2000), (fig1, 2000)]
        .iter()
        .map(|&(c, n)| (c.to_string(), n))
        .collect();
    assert_eq!(seen, want);
    for r in results {
        // 2 segments of 1 collision per particle of the largest N, 2000.
        assert_eq!(r["collisions"].as_u64(), Some(4000), "{r}");
        assert!(r["peak_rss_bytes_per_particle"].is_null(), "{r}");
        // Every segment's speed, in the order they ran: the best is the fastest of them.
        let segments: Vec<f64> = r["segments"]
            .as_array()
            .expect("segments")
            .iter()
            .map(|s| s.as_f64().unwrap())
            .collect();
        assert_eq!(segments.len(), 2, "{r}");
        assert!(segments.iter().all(|&s| s > 0.0), "{r}");
        assert_eq!(
            r["collisions_per_second_best"].as_f64(),
            Some(segments[0].max(segments[1])),
            "{r}"
        );
    }
    // The memory timed before each of the 2 rounds too, for both blocks.
    let rounds = v["machine"]["load_latency_ns"]["rounds"].as_array().expect("rounds");
    assert_eq!(rounds.len(), 2, "{rounds:?}");
    assert!(
        rounds.iter().all(|r| r["16"].is_f64() && r["64"].is_f64()),
        "{rounds:?}"
    );
}

/// `bench --case` takes several texts, comma separated (a state is timed if its name holds
/// any), and a text that no state's name holds is an error naming the parameter and the
/// states, with a non-zero exit.
#[test]
fn bench_case_takes_several_texts_and_rejects_one_that_matches_nothing() {
    let v = bench_json(&[
        "--case",
        "phi=0.2, binary",
        "--warmup",
        "0.5",
        "--collisions",
        "1",
        "--repeat",
        "1",
    ]);
    let cases: Vec<&str> = v["results"]
        .as_array()
        .expect("results")
        .iter()
        .map(|r| r["case"].as_str().unwrap())
        .collect();
    assert_eq!(cases, ["mono-elastic phi=0.2", "binary size-ratio=4 phi=0.2"]);
    let o = granmix(&["bench", "--case", "phi=0.3", "--collisions", "1"]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("case") && err.contains("phi=0.3") && err.contains("mono-elastic phi=0.45"),
        "{err}"
    );
    assert!(o.stdout.is_empty(), "{}", String::from_utf8_lossy(&o.stdout));
}

/// `bench` says where and when its figures were taken: the JSON's `machine` holds the date
/// (RFC 3339, UTC), granmix's version, the command line, what the system tells of the CPU,
/// and the memory's latency before and after the run, and the table opens with the same as
/// three comment lines.
#[test]
fn bench_records_the_machine_the_date_and_the_command() {
    let args = [
        "--case",
        "phi=0.2",
        "--sizes",
        "1000",
        "--warmup",
        "0",
        "--collisions",
        "0.5",
        "--repeat",
        "1",
    ];
    let v = bench_json(&args);
    let m = &v["machine"];
    let date = m["date_utc"].as_str().expect("date_utc");
    // e.g. 2026-12-15T16:10:02Z
    let b = date.as_bytes();
    assert!(
        date.len() == 20 && b[4] == b'-' && b[7] == b'-' && b[10] == b'T' && b[19] == b'Z',
        "{date}"
    );
    assert_eq!(m["granmix"].as_str(), Some(env!("CARGO_PKG_VERSION")));
    let command: Vec<&str> = m["command"]
        .as_array()
        .expect("command")
        .iter()
        .map(|a| a.as_str().unwrap())
        .collect();
    assert_eq!(command, [&["bench"][..], &args, &["--json"]].concat());
    assert!(m["logical_cpus"].as_u64().unwrap() >= 1, "{m}");
    assert!(m["caches"].is_array(), "{m}");
    // Linux on x86-64 names the model in /proc/cpuinfo (other architectures use other fields).
    if cfg!(all(target_os = "linux", target_arch = "x86_64")) {
        assert!(m["cpu"].is_string(), "{m}");
    }
    let out = granmix(&[&["bench"], &args[..]].concat());
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout);
    let lines: Vec<&str> = text.lines().collect();
    assert!(
        lines[0].starts_with("# granmix ") && lines[0].contains("bench --case phi=0.2"),
        "{text}"
    );
    assert!(
        lines[1].starts_with("# ") && lines[1].contains("logical CPUs"),
        "{text}"
    );
    assert!(
        lines[2].starts_with("# a dependent load from 16 MiB ") && lines[2].contains("64 MiB"),
        "{text}"
    );
    assert!(lines[3].starts_with("case "), "{text}");
    // The memory's latency before and after the run, per block (MiB): no load from memory
    // takes less than an L1 hit (~4 cycles, over 0.5 ns at any clock of these CPUs), and
    // 100 µs a load would be a machine swapping, not a latency.
    for when in ["before", "after"] {
        for mib in ["16", "64"] {
            let ns = m["load_latency_ns"][when][mib].as_f64().unwrap_or(f64::NAN);
            assert!((0.5..1e5).contains(&ns), "{when} {mib}: {m}");
        }
    }
    // Without the probe: none recorded, and no line for it.
    let quiet = [&args[..], &["--no-memory-probe"]].concat();
    assert!(bench_json(&quiet)["machine"]["load_latency_ns"].is_null());
    let out = granmix(&[&["bench"], &quiet[..]].concat());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.lines().nth(2).is_some_and(|l| l.starts_with("case ")), "{text}");
}

#[test]
fn a_window_that_ends_in_the_approach_to_the_hcs_is_noted_and_a_longer_haff_phase_reaches_it() {
    // m1/m2 = 1/16 from uniform velocities: γ starts at 1/16 and is still rising at the end of
    // the paper's 10-collision Haff phase, so ln T bends off the fitted line and the run stops
    // within a collision per particle, its γ (≈ 0.52) from the approach. Found by
    // scripts/random_physics.py in the fifty-third session, when nothing in the output said so.
    let mixture = [
        "--mass-ratio",
        "0.0625",
        "--alpha11",
        "0.98",
        "--alpha12",
        "0.87",
        "--alpha22",
        "0.99",
        "--phi",
        "0.05",
        "--phi-ratio",
        "1.25",
    ];
    let state = [&["simulate"][..], &mixture, &["-n", "2000", "--replicas", "2"]].concat();
    let theory = granmix(&[&["theory"][..], &mixture, &["--json"]].concat());
    let sonine = serde_json::from_slice::<serde_json::Value>(&theory.stdout).unwrap()["gamma"]
        .as_f64()
        .unwrap();
    let o = granmix(&state);
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.contains("2 of 2 replicas stopped within 10 collisions per particle of the Haff phase's end"),
        "{text}"
    );
    let o = granmix(&[&state[..], &["--json"]].concat());
    let paper: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(paper["gamma_mean"].as_f64().unwrap() < 0.97 * sonine, "{paper}");
    // A 40-collision Haff phase lets γ settle; the window is then full and γ within 1.5 % of
    // the Sonine value: 3 standard errors of the mean of two replicas (~0.3 % each) and the
    // Sonine approximation's own error here (0.56 % below DSMC, `granmix dsmc -n 50000`).
    let o = granmix(&[&state[..], &["--haff-collisions", "40", "--json"]].concat());
    let long: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(long["stopped_early"], 0, "{long}");
    let g = long["gamma_mean"].as_f64().unwrap();
    assert!((g / sonine - 1.0).abs() < 0.015, "MD {g} against Sonine {sonine}");
    let o = granmix(&[&state[..], &["--haff-collisions", "40"]].concat());
    assert!(!String::from_utf8_lossy(&o.stdout).contains("short window"));
}
