//! Reproduction of Figs. 1–7 of DHGD02 from granmix's own runs: MD through resumable sweeps,
//! theory curves from `theory`, plots, and a report comparing them with the paper's text.
//!
//! Parameters come from the captions: Fig. 1 γ(t) for m1/m2 = 8, φ = 0.1, α = 0.8 and 1;
//! Fig. 2 γ(m1/m2), σ1 = σ2, φ1 = φ2; Fig. 3 γ(σ1/σ2), m1 = m2, φ1 = φ2; Fig. 4 γ(φ1/φ2),
//! m1/m2 = 8, σ1/σ2 = 2; Figs. 2–4 at α ∈ {0.95, 0.8}, φ ∈ {0.1, 0.2}. Figs. 5–7: theory at
//! φ = 0 for the HCS and the white-noise thermostat, α ∈ {0.8, 0.6}; Fig. 7 γ(φ)/γ(0) for
//! m1/m2 = σ1/σ2 = 2, φ1 = φ2.

pub mod plot;
pub mod report;

use crate::config::{DriveToml, MixtureToml, ProtocolToml};
use crate::dsmc::{self, DsmcParams};
use crate::edmd::init::VelocityInit;
use crate::edmd::EngineOptions;
use crate::mixture::{Mixture, MixtureSpec};
use crate::protocol::driven::Mode;
use crate::protocol::hcs::{self, HcsProtocol, RunResult};
use crate::protocol::stats::{mean, std_dev};
use crate::protocol::sweep::{self, GridValues, Sweep, SweepFile, SweepKind};
use crate::theory::{self, Approx, Driving};
use plot::{Dash, Figure, Line, Markers, Shape};
use plotters::style::RGBColor;
use rayon::prelude::*;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// How much work a reproduction does.
#[derive(Clone, Debug)]
pub struct Settings {
    pub protocol: HcsProtocol,
    /// The protocol of the MD points of Figs. 5–7 (HCS and white noise): a shorter window.
    pub dilute_protocol: HcsProtocol,
    /// φ of the MD points standing for the dilute limit of Figs. 5 and 6.
    pub dilute_phi: f64,
    /// DSMC runs at every MD point.
    pub dsmc: DsmcParams,
    pub particles: usize,
    pub replicas: usize,
    pub md_points: usize,
    pub theory_points: usize,
    pub seed: u64,
}

impl Settings {
    /// The paper's protocol: N = 1000, 3 replicas, 8 MD points per curve; for Figs. 5–7 a γ
    /// window of 100 collisions per particle.
    pub fn full() -> Self {
        Settings {
            protocol: HcsProtocol::default(),
            dilute_protocol: HcsProtocol {
                gamma_collisions: 100.0,
                gamma_samples: 25_000,
                ..HcsProtocol::default()
            },
            dilute_phi: 0.01,
            dsmc: DsmcParams {
                particles: 20_000,
                collisions: 60.0,
                warmup: 10.0,
                samples: 400,
                ..DsmcParams::default()
            },
            particles: 1000,
            replicas: 3,
            md_points: 8,
            theory_points: 120,
            seed: 2002,
        }
    }

    /// A fast preset for tests: short γ windows, 2 replicas, 4 MD points per curve.
    pub fn quick() -> Self {
        let short = HcsProtocol {
            haff_samples: 200,
            gamma_collisions: 20.0,
            gamma_samples: 2000,
            ..HcsProtocol::default()
        };
        Settings {
            protocol: short.clone(),
            dilute_protocol: short,
            dilute_phi: 0.01,
            dsmc: DsmcParams {
                particles: 4000,
                collisions: 20.0,
                warmup: 5.0,
                samples: 200,
                ..DsmcParams::default()
            },
            particles: 1000,
            replicas: 2,
            md_points: 4,
            theory_points: 100,
            seed: 2002,
        }
    }
}

pub const ALL: [&str; 7] = ["fig1", "fig2", "fig3", "fig4", "fig5", "fig6", "fig7"];

/// One of Figs. 2–4: γ against one parameter, MD and theory.
pub struct CurveFigure {
    pub id: &'static str,
    pub title: &'static str,
    /// Grid name of the swept parameter.
    pub x: &'static str,
    pub x_label: &'static str,
    pub log_x: bool,
    pub range: (f64, f64),
    /// (mass_ratio, size_ratio, phi_ratio) away from the swept one.
    pub fixed: (f64, f64, f64),
    /// What DHGD02 Sec. IV says about this figure.
    pub paper: &'static str,
}

pub fn curve_figures() -> [CurveFigure; 3] {
    [
        CurveFigure {
            id: "fig2",
            title: "Fig. 2: T1/T2 against m1/m2 (σ1 = σ2, φ1 = φ2)",
            x: "mass_ratio",
            x_label: "m1/m2",
            log_x: false,
            range: (1.0, 10.0),
            fixed: (1.0, 1.0, 1.0),
            paper: "Good agreement at α = 0.95 over the whole range of mass ratios, and at α = 0.8, φ = 0.1; \
                    systematic deviations for large mass ratios at φ = 0.2, α = 0.8. Theory does not depend on φ.",
        },
        CurveFigure {
            id: "fig3",
            title: "Fig. 3: T1/T2 against σ1/σ2 (m1 = m2, φ1 = φ2)",
            x: "size_ratio",
            x_label: "σ1/σ2",
            log_x: false,
            range: (1.0, 4.0),
            fixed: (1.0, 1.0, 1.0),
            paper: "Good agreement for both α at φ = 0.1, except the largest size ratio at α = 0.8; the density \
                    dependence of the theory is weaker than in the simulation, and large differences at φ = 0.2.",
        },
        CurveFigure {
            id: "fig4",
            title: "Fig. 4: T1/T2 against φ1/φ2 (m1/m2 = 8, σ1/σ2 = 2)",
            x: "phi_ratio",
            x_label: "φ1/φ2",
            log_x: true,
            range: (0.1, 10.0),
            fixed: (8.0, 2.0, 1.0),
            paper: "A very weak influence of composition in theory and simulation; good agreement for α = 0.95 at \
                    both φ; at α = 0.8 a strong density dependence in the simulation that the theory does not reproduce.",
        },
    ]
}

pub const ALPHAS: [f64; 2] = [0.95, 0.8];
pub const PHIS: [f64; 2] = [0.1, 0.2];

fn spaced(range: (f64, f64), n: usize, log: bool) -> Vec<f64> {
    (0..n)
        .map(|k| {
            let f = if n == 1 { 0.0 } else { k as f64 / (n - 1) as f64 };
            if log {
                (range.0.ln() + f * (range.1.ln() - range.0.ln())).exp()
            } else {
                range.0 + f * (range.1 - range.0)
            }
        })
        .collect()
}

/// The binary mixture of a figure point.
fn spec(fixed: (f64, f64, f64), x: &str, xv: f64, phi: f64, alpha: f64) -> MixtureSpec {
    let (mut m, mut s, mut r) = fixed;
    let mut phi = phi;
    match x {
        "mass_ratio" => m = xv,
        "size_ratio" => s = xv,
        "phi_ratio" => r = xv,
        "phi" => phi = xv,
        _ => {}
    }
    MixtureSpec::binary(m, s, r, phi, 1000, alpha, alpha, alpha)
}

fn theory_gamma(sp: &MixtureSpec, driving: Driving, approx: Approx) -> anyhow::Result<f64> {
    Ok(theory::solve(&theory::kinetic_from_spec(sp)?, driving, approx)?.gamma)
}

/// One aggregated MD point.
#[derive(Clone, Debug)]
pub struct MdPoint {
    pub x: f64,
    pub alpha: f64,
    pub phi: f64,
    pub gamma_mean: f64,
    pub gamma_std: f64,
    /// Replicas with γ samples: those `gamma_mean` and `gamma_std` are taken over.
    pub replicas: usize,
    pub stopped_early: usize,
    pub gamma_sonine: f64,
    pub gamma_maxwell: f64,
    /// DSMC of the Enskog equation at the same point: the Enskog γ without the Sonine
    /// approximation.
    pub gamma_dsmc: f64,
    pub gamma_dsmc_sem: f64,
}

/// The MD points of one figure and one state: a sweep over x × α (× φ).
pub struct MdSpec {
    /// File stem of the sweep's CSV under data/.
    pub name: String,
    pub x: &'static str,
    pub xs: Vec<f64>,
    pub fixed: (f64, f64, f64),
    pub alphas: Vec<f64>,
    /// Volume fractions (ignored when x is phi).
    pub phis: Vec<f64>,
    pub mode: Mode,
    pub protocol: HcsProtocol,
}

/// The sweep behind a figure's MD points.
fn md_sweep(md: &MdSpec, st: &Settings, out: &Path) -> anyhow::Result<Sweep> {
    let mut grid = BTreeMap::new();
    grid.insert(md.x.to_string(), GridValues::List(md.xs.clone()));
    grid.insert("alpha".into(), GridValues::List(md.alphas.clone()));
    if md.x != "phi" {
        grid.insert("phi".into(), GridValues::List(md.phis.clone()));
    }
    let (m, s, r) = md.fixed;
    let p = &md.protocol;
    let file = SweepFile {
        kind: SweepKind::Simulate,
        output: None,
        seed: Some(st.seed),
        replicas: Some(st.replicas),
        driving: None,
        approx: None,
        mixture: Some(MixtureToml {
            particles: Some(st.particles),
            mass_ratio: Some(m),
            size_ratio: Some(s),
            phi_ratio: Some(r),
            ..Default::default()
        }),
        protocol: Some(ProtocolToml {
            haff_collisions: Some(p.haff_collisions),
            haff_samples: Some(p.haff_samples),
            gamma_collisions: Some(p.gamma_collisions),
            gamma_samples: Some(p.gamma_samples),
            haff_tolerance: Some(p.haff_tolerance),
        }),
        engine: None,
        drive: Some(DriveToml {
            mode: Some(md.mode),
            ..Default::default()
        }),
        grid,
    };
    Ok(Sweep::from_parts(
        file,
        out.join("data").join(format!("{}.csv", md.name)),
    )?)
}

/// Run (or resume) the sweep and group its per-replica rows into points, with the theory of
/// the matching state at each.
fn md_points(md: &MdSpec, st: &Settings, out: &Path) -> anyhow::Result<Vec<MdPoint>> {
    let sw = md_sweep(md, st, out)?;
    sweep::run(&sw, None, true)?;
    let mut rdr = csv::Reader::from_path(&sw.output)?;
    let headers = rdr.headers()?.clone();
    let col = |n: &str| {
        headers
            .iter()
            .position(|h| h == n)
            .ok_or_else(|| anyhow::anyhow!("column {n} missing"))
    };
    let (cx, ca, cg, cs) = (col(md.x)?, col("alpha")?, col("gamma_mean")?, col("stopped_early")?);
    let cp = if md.x == "phi" { cx } else { col("phi")? };
    let mut groups: BTreeMap<usize, (f64, f64, f64, Vec<f64>, usize)> = BTreeMap::new();
    for rec in rdr.records() {
        let rec = rec?;
        let point: usize = rec[0].parse()?;
        let e = groups
            .entry(point)
            .or_insert((rec[cx].parse()?, rec[ca].parse()?, rec[cp].parse()?, Vec::new(), 0));
        // A replica without γ samples (collapsed, or off the Haff line before its first) has
        // none to average: NaN, or empty for a driven collapse.
        if !rec[cg].is_empty() {
            let g: f64 = rec[cg].parse()?;
            if g.is_finite() {
                e.3.push(g);
            }
        }
        if &rec[cs] == "true" {
            e.4 += 1;
        }
    }
    let driving = if md.mode == Mode::Stochastic {
        Driving::Stochastic
    } else {
        Driving::Hcs
    };
    let groups: Vec<_> = groups.into_values().collect();
    groups
        .into_par_iter()
        .map(|(x, alpha, phi, g, stopped)| {
            let sp = spec(md.fixed, md.x, x, phi, alpha);
            let dsmc_params = DsmcParams {
                seed: hcs::replica_seed(st.seed, (x * 1e6) as usize),
                ..st.dsmc.clone()
            };
            let d = dsmc::run(&theory::kinetic_from_spec(&sp)?, md.mode, &dsmc_params)?;
            Ok(MdPoint {
                gamma_dsmc: d.gamma,
                gamma_dsmc_sem: d.gamma_sem,
                x,
                alpha,
                phi,
                gamma_mean: mean(&g),
                gamma_std: std_dev(&g),
                replicas: g.len(),
                stopped_early: stopped,
                gamma_sonine: theory_gamma(&sp, driving, Approx::Sonine)?,
                gamma_maxwell: theory_gamma(&sp, driving, Approx::Maxwell)?,
            })
        })
        .collect()
}

const BLUE: RGBColor = RGBColor(31, 90, 180);
const RED: RGBColor = RGBColor(200, 40, 40);
const GREEN: RGBColor = RGBColor(30, 140, 60);
const BLACK: RGBColor = RGBColor(0, 0, 0);

fn alpha_color(alpha: f64) -> RGBColor {
    if alpha > 0.9 {
        BLUE
    } else if alpha > 0.7 {
        RED
    } else {
        GREEN
    }
}

/// Figs. 2–4: run (or resume) the MD sweep, compute the theory, write CSVs and plots.
pub fn curve_figure(fig: &CurveFigure, st: &Settings, out: &Path) -> anyhow::Result<Vec<MdPoint>> {
    let md = MdSpec {
        name: format!("{}_md", fig.id),
        x: fig.x,
        xs: spaced(fig.range, st.md_points, fig.log_x),
        fixed: fig.fixed,
        alphas: ALPHAS.to_vec(),
        phis: PHIS.to_vec(),
        mode: Mode::Hcs,
        protocol: st.protocol.clone(),
    };
    let points = md_points(&md, st, out)?;
    let mut w = csv::Writer::from_path(out.join(format!("{}.csv", fig.id)))?;
    w.write_record([
        "mass_ratio",
        "size_ratio",
        "phi_ratio",
        "phi",
        "alpha",
        "gamma_md_mean",
        "gamma_md_std",
        "replicas",
        "stopped_early",
        "gamma_sonine",
        "gamma_maxwell",
        "gamma_dsmc",
        "gamma_dsmc_sem",
    ])?;
    for p in &points {
        let sp = spec(fig.fixed, fig.x, p.x, p.phi, p.alpha);
        let (m, s, r) = (sp.masses[0], sp.diameters[0], phi_share(&sp));
        w.write_record(
            [m, s, r, p.phi, p.alpha, p.gamma_mean, p.gamma_std]
                .iter()
                .map(|v| v.to_string())
                .chain([p.replicas.to_string(), p.stopped_early.to_string()])
                .chain(
                    [p.gamma_sonine, p.gamma_maxwell, p.gamma_dsmc, p.gamma_dsmc_sem]
                        .iter()
                        .map(|v| v.to_string()),
                ),
        )?;
    }
    w.flush()?;
    // Theory curves.
    let xs = spaced(fig.range, st.theory_points, fig.log_x);
    let mut tw = csv::Writer::from_path(out.join(format!("{}_theory.csv", fig.id)))?;
    tw.write_record([
        "mass_ratio",
        "size_ratio",
        "phi_ratio",
        "phi",
        "alpha",
        "gamma_sonine",
        "gamma_maxwell",
    ])?;
    // (α, φ, points)
    let mut curves: Vec<(f64, f64, Points)> = Vec::new();
    for &alpha in &ALPHAS {
        for &phi in &PHIS {
            let mut c = Vec::new();
            for &x in &xs {
                let sp = spec(fig.fixed, fig.x, x, phi, alpha);
                let (gs, gm) = (
                    theory_gamma(&sp, Driving::Hcs, Approx::Sonine)?,
                    theory_gamma(&sp, Driving::Hcs, Approx::Maxwell)?,
                );
                let (m, s, r) = (sp.masses[0], sp.diameters[0], phi_share(&sp));
                tw.write_record([m, s, r, phi, alpha, gs, gm].iter().map(|v| v.to_string()))?;
                c.push((x, gs));
            }
            curves.push((alpha, phi, c));
        }
    }
    tw.flush()?;
    let mut f = Figure {
        title: fig.title.into(),
        x_label: fig.x_label.into(),
        y_label: "T1/T2".into(),
        log_x: fig.log_x,
        ..Default::default()
    };
    // φ = 0.2 gets its own dashed line only where it differs from φ = 0.1 (not in Fig. 2).
    let same_for_both = |alpha: f64| {
        let of = |phi: f64| {
            &curves
                .iter()
                .find(|(a, p, _)| *a == alpha && *p == phi)
                .expect("curve")
                .2
        };
        of(PHIS[0])
            .iter()
            .zip(of(PHIS[1]))
            .all(|(a, b)| (a.1 - b.1).abs() < 1e-9 * a.1.abs())
    };
    for (alpha, phi, c) in &curves {
        let same = same_for_both(*alpha);
        if *phi != PHIS[0] && same {
            continue;
        }
        f.lines.push(Line {
            label: if same {
                format!("Enskog, α = {alpha}, both φ")
            } else {
                format!("Enskog, α = {alpha}, φ = {phi}")
            },
            points: c.clone(),
            dash: if *phi == PHIS[0] { Dash::Solid } else { Dash::Dashed },
            color: alpha_color(*alpha),
        });
    }
    for &alpha in &ALPHAS {
        for &phi in &PHIS {
            let pts: Vec<(f64, f64, f64)> = points
                .iter()
                .filter(|p| p.alpha == alpha && p.phi == phi)
                .map(|p| (p.x, p.gamma_mean, p.gamma_std))
                .collect();
            f.markers.push(Markers {
                label: format!("MD, α = {alpha}, φ = {phi}"),
                points: pts,
                shape: if alpha > 0.9 { Shape::Circle } else { Shape::Triangle },
                filled: phi != PHIS[0],
                color: alpha_color(alpha),
            });
        }
    }
    // DSMC (the exact Enskog γ) beside its Sonine estimate; equal for both φ in Fig. 2.
    for &alpha in &ALPHAS {
        for &phi in &PHIS {
            f.markers.push(Markers {
                label: format!("DSMC (Enskog), α = {alpha}, φ = {phi}"),
                points: points
                    .iter()
                    .filter(|p| p.alpha == alpha && p.phi == phi)
                    .map(|p| (p.x, p.gamma_dsmc, p.gamma_dsmc_sem))
                    .collect(),
                shape: Shape::Square,
                filled: false,
                color: alpha_color(alpha),
            });
        }
    }
    plot::write(&f, &out.join(fig.id))?;
    Ok(points)
}

/// Fig. 1: γ against collisions per particle, α = 0.8 and 1.
pub struct Fig1 {
    /// (α, replica results)
    pub runs: Vec<(f64, Vec<RunResult>)>,
    pub theory: Vec<(f64, f64)>,
}

pub fn fig1(st: &Settings, out: &Path) -> anyhow::Result<Fig1> {
    let alphas = [0.8, 1.0];
    let jobs: Vec<(f64, usize)> = alphas
        .iter()
        .flat_map(|&a| (0..st.replicas).map(move |r| (a, r)))
        .collect();
    let results: Vec<anyhow::Result<(f64, RunResult)>> = jobs
        .par_iter()
        .map(|&(a, r)| {
            let mix = Mixture::new(&MixtureSpec::binary(8.0, 1.0, 1.0, 0.1, st.particles, a, a, a))?;
            let seed = hcs::replica_seed(st.seed, r);
            Ok((
                a,
                hcs::run(
                    &mix,
                    &st.protocol,
                    VelocityInit::Uniform,
                    EngineOptions::default(),
                    seed,
                    None,
                )?,
            ))
        })
        .collect();
    let mut runs: Vec<(f64, Vec<RunResult>)> = alphas.iter().map(|&a| (a, Vec::new())).collect();
    for r in results {
        let (a, res) = r?;
        runs.iter_mut().find(|(x, _)| *x == a).expect("alpha").1.push(res);
    }
    let theory: Vec<(f64, f64)> = alphas
        .iter()
        .map(|&a| {
            Ok((
                a,
                theory_gamma(
                    &MixtureSpec::binary(8.0, 1.0, 1.0, 0.1, 1000, a, a, a),
                    Driving::Hcs,
                    Approx::Sonine,
                )?,
            ))
        })
        .collect::<anyhow::Result<_>>()?;
    // Mean over replicas at each sample index (stopped replicas contribute while they ran).
    let mut w = csv::Writer::from_path(out.join("fig1.csv"))?;
    w.write_record([
        "alpha",
        "collisions_per_particle",
        "gamma_md_mean",
        "gamma_md_std",
        "replicas",
        "gamma_sonine",
    ])?;
    let mut f = Figure {
        title: "Fig. 1: γ(t) for m1/m2 = 8, φ = 0.1, σ1 = σ2, φ1 = φ2".into(),
        x_label: "collisions per particle".into(),
        y_label: "T1/T2".into(),
        ..Default::default()
    };
    for ((a, rs), &(_, th)) in runs.iter().zip(&theory) {
        let len = rs.iter().map(|r| r.series.len()).max().unwrap_or(0);
        let mut line = Vec::with_capacity(len);
        for k in 0..len {
            let g: Vec<f64> = rs.iter().filter_map(|r| r.series.get(k)).map(|s| s.gamma).collect();
            let c = rs
                .iter()
                .find_map(|r| r.series.get(k))
                .map(|s| s.collisions_per_particle)
                .unwrap_or(0.0);
            w.write_record([
                a.to_string(),
                c.to_string(),
                mean(&g).to_string(),
                std_dev(&g).to_string(),
                g.len().to_string(),
                th.to_string(),
            ])?;
            line.push((c, mean(&g)));
        }
        // Thin the plotted line to at most ~2000 points.
        let step = (line.len() / 2000).max(1);
        let color = if *a < 1.0 { RED } else { BLACK };
        f.lines.push(Line {
            label: format!("MD, α = {a}"),
            points: line.into_iter().step_by(step).collect(),
            dash: Dash::Solid,
            color,
        });
        let xmax = rs
            .iter()
            .flat_map(|r| r.series.last())
            .map(|s| s.collisions_per_particle)
            .fold(0.0, f64::max);
        f.lines.push(Line {
            label: format!("Enskog, α = {a}"),
            points: vec![(0.0, th), (xmax, th)],
            dash: Dash::Dashed,
            color,
        });
    }
    w.flush()?;
    plot::write(&f, &out.join("fig1"))?;
    Ok(Fig1 { runs, theory })
}

/// A theory-only figure (Figs. 5–7): HCS solid, white noise dashed, α ∈ {0.8, 0.6}.
pub struct TheoryFigure {
    pub id: &'static str,
    pub title: &'static str,
    pub x: &'static str,
    pub x_label: &'static str,
    pub y_label: &'static str,
    pub log_x: bool,
    pub range: (f64, f64),
    pub fixed: (f64, f64, f64),
    /// φ of the curve, unless φ is the swept parameter.
    pub phi: f64,
    /// Divide by γ at φ = 0 (Fig. 7).
    pub relative: bool,
    /// Range of the MD points (Figs. 5–6 at φ = `Settings::dilute_phi`; Fig. 7 from that φ up).
    pub md_range: (f64, f64),
    pub paper: &'static str,
}

pub fn theory_figures() -> [TheoryFigure; 3] {
    [
        TheoryFigure {
            id: "fig5",
            title: "Fig. 5: T1/T2 against m1/m2 at φ = 0 (σ1 = σ2, φ1 = φ2)",
            x: "mass_ratio",
            x_label: "m1/m2",
            y_label: "T1/T2",
            log_x: false,
            range: (1.0, 10.0),
            fixed: (1.0, 1.0, 1.0),
            phi: 0.0,
            relative: false,
            md_range: (1.0, 10.0),
            paper: "The dependence on mass ratio is considerably stronger in the driven (white-noise) state than in the HCS.",
        },
        TheoryFigure {
            id: "fig6",
            title: "Fig. 6: T1/T2 against φ1/φ2 at φ = 0 (m1/m2 = 2, σ1 = σ2)",
            x: "phi_ratio",
            x_label: "φ1/φ2",
            y_label: "T1/T2",
            log_x: true,
            range: (0.1, 10.0),
            fixed: (2.0, 1.0, 1.0),
            phi: 0.0,
            relative: false,
            md_range: (0.1, 10.0),
            paper: "HCS and white-noise states are qualitatively similar, with only quantitative differences.",
        },
        TheoryFigure {
            id: "fig7",
            title: "Fig. 7: γ(α, φ)/γ(α, 0) against φ (m1/m2 = σ1/σ2 = 2, φ1 = φ2)",
            x: "phi",
            x_label: "φ",
            y_label: "γ(φ)/γ(0)",
            log_x: false,
            range: (0.0, 0.5),
            fixed: (2.0, 2.0, 1.0),
            phi: 0.0,
            relative: true,
            md_range: (0.01, 0.3),
            paper: "The effect of increased density is greater for the HCS than for the driven steady state.",
        },
    ]
}

pub const THEORY_ALPHAS: [f64; 2] = [0.8, 0.6];

/// A theory curve: (α, driving, points).
pub type Curve = (f64, Driving, Points);

/// (x, y) pairs of a curve.
pub type Points = Vec<(f64, f64)>;

/// MD points of one state of a theory figure.
pub type StatePoints = (Mode, Vec<MdPoint>);

pub fn theory_figure(fig: &TheoryFigure, st: &Settings, out: &Path) -> anyhow::Result<(Vec<Curve>, Vec<StatePoints>)> {
    let xs = spaced(fig.range, st.theory_points, fig.log_x);
    let mut w = csv::Writer::from_path(out.join(format!("{}_theory.csv", fig.id)))?;
    w.write_record([
        "mass_ratio",
        "size_ratio",
        "phi_ratio",
        "phi",
        "alpha",
        "driving",
        "gamma_sonine",
        "gamma_maxwell",
        "y",
    ])?;
    let mut curves = Vec::new();
    let mut f = Figure {
        title: fig.title.into(),
        x_label: fig.x_label.into(),
        y_label: fig.y_label.into(),
        log_x: fig.log_x,
        ..Default::default()
    };
    let name = |d: Driving| if d == Driving::Hcs { "hcs" } else { "stochastic" };
    for &alpha in &THEORY_ALPHAS {
        for driving in [Driving::Hcs, Driving::Stochastic] {
            let norm = if fig.relative {
                theory_gamma(&spec(fig.fixed, fig.x, 0.0, fig.phi, alpha), driving, Approx::Sonine)?
            } else {
                1.0
            };
            let mut c = Vec::new();
            for &x in &xs {
                let sp = spec(fig.fixed, fig.x, x, fig.phi, alpha);
                let gs = theory_gamma(&sp, driving, Approx::Sonine)?;
                let gm = theory_gamma(&sp, driving, Approx::Maxwell)?;
                let y = gs / norm;
                let (m, s, r) = (sp.masses[0], sp.diameters[0], phi_share(&sp));
                w.write_record([
                    m.to_string(),
                    s.to_string(),
                    r.to_string(),
                    sp.phi.to_string(),
                    alpha.to_string(),
                    name(driving).into(),
                    gs.to_string(),
                    gm.to_string(),
                    y.to_string(),
                ])?;
                c.push((x, y));
            }
            f.lines.push(Line {
                label: format!(
                    "Enskog {}, α = {alpha}",
                    if driving == Driving::Hcs { "HCS" } else { "white noise" }
                ),
                points: c.clone(),
                dash: if driving == Driving::Hcs {
                    Dash::Solid
                } else {
                    Dash::Dashed
                },
                color: alpha_color(alpha),
            });
            curves.push((alpha, driving, c));
        }
    }
    w.flush()?;
    // MD points: the HCS protocol and the white-noise steady state, at small φ for the dilute limit.
    let mut states = Vec::new();
    let mut pw = csv::Writer::from_path(out.join(format!("{}.csv", fig.id)))?;
    pw.write_record([
        "mass_ratio",
        "size_ratio",
        "phi_ratio",
        "phi",
        "alpha",
        "driving",
        "gamma_md_mean",
        "gamma_md_std",
        "replicas",
        "stopped_early",
        "gamma_sonine",
        "gamma_maxwell",
        "y_md",
        "y_md_err",
        "gamma_dsmc",
        "gamma_dsmc_sem",
    ])?;
    for mode in [Mode::Hcs, Mode::Stochastic] {
        let md = MdSpec {
            name: format!("{}_md_{}", fig.id, if mode == Mode::Hcs { "hcs" } else { "stochastic" }),
            x: fig.x,
            xs: spaced(fig.md_range, st.md_points, fig.log_x),
            fixed: fig.fixed,
            alphas: THEORY_ALPHAS.to_vec(),
            phis: vec![st.dilute_phi],
            mode,
            protocol: st.dilute_protocol.clone(),
        };
        let pts = md_points(&md, st, out)?;
        let driving = if mode == Mode::Hcs {
            Driving::Hcs
        } else {
            Driving::Stochastic
        };
        for &alpha in &THEORY_ALPHAS {
            let sel: Vec<&MdPoint> = pts.iter().filter(|p| p.alpha == alpha).collect();
            // Fig. 7: relative to the MD γ at the smallest φ, the MD stand-in for φ = 0.
            let norm = if fig.relative {
                sel.first().map_or(1.0, |p| p.gamma_mean)
            } else {
                1.0
            };
            for p in &sel {
                let sp = spec(fig.fixed, fig.x, p.x, p.phi, p.alpha);
                pw.write_record(
                    [sp.masses[0], sp.diameters[0], phi_share(&sp), p.phi, p.alpha]
                        .iter()
                        .map(|v| v.to_string())
                        .chain([name(driving).to_string()])
                        .chain([p.gamma_mean, p.gamma_std].iter().map(|v| v.to_string()))
                        .chain([p.replicas.to_string(), p.stopped_early.to_string()])
                        .chain(
                            [
                                p.gamma_sonine,
                                p.gamma_maxwell,
                                p.gamma_mean / norm,
                                p.gamma_std / norm,
                                p.gamma_dsmc,
                                p.gamma_dsmc_sem,
                            ]
                            .iter()
                            .map(|v| v.to_string()),
                        ),
                )?;
            }
            f.markers.push(Markers {
                label: if fig.x == "phi" {
                    format!(
                        "MD {}, α = {alpha}",
                        if mode == Mode::Hcs { "HCS" } else { "white noise" }
                    )
                } else {
                    format!(
                        "MD {}, α = {alpha}, φ = {}",
                        if mode == Mode::Hcs { "HCS" } else { "white noise" },
                        st.dilute_phi
                    )
                },
                points: sel
                    .iter()
                    .map(|p| (p.x, p.gamma_mean / norm, p.gamma_std / norm))
                    .collect(),
                shape: if mode == Mode::Hcs {
                    Shape::Circle
                } else {
                    Shape::Triangle
                },
                filled: mode == Mode::Hcs,
                color: alpha_color(alpha),
            });
            let dnorm = if fig.relative {
                sel.first().map_or(1.0, |p| p.gamma_dsmc)
            } else {
                1.0
            };
            f.markers.push(Markers {
                label: format!(
                    "DSMC {}, α = {alpha}",
                    if mode == Mode::Hcs { "HCS" } else { "white noise" }
                ),
                points: sel
                    .iter()
                    .map(|p| (p.x, p.gamma_dsmc / dnorm, p.gamma_dsmc_sem / dnorm))
                    .collect(),
                shape: Shape::Square,
                filled: false,
                color: alpha_color(alpha),
            });
        }
        states.push((mode, pts));
    }
    pw.flush()?;
    plot::write(&f, &out.join(fig.id))?;
    Ok((curves, states))
}

fn phi_share(sp: &MixtureSpec) -> f64 {
    match &sp.amounts {
        crate::mixture::Amounts::PhiShares(w) => w[0] / w[1],
        crate::mixture::Amounts::Counts(_) => f64::NAN,
    }
}

/// Everything a reproduction produced, for the report.
#[derive(Default)]
pub struct Results {
    pub fig1: Option<Fig1>,
    pub curves: Vec<(&'static str, Vec<MdPoint>)>,
    pub theory: Vec<(&'static str, Vec<Curve>, Vec<StatePoints>)>,
    pub seconds: BTreeMap<&'static str, f64>,
}

/// Run the requested figures into `out` and write REPORT.md.
pub fn reproduce(which: &[String], st: &Settings, out: &Path) -> anyhow::Result<PathBuf> {
    std::fs::create_dir_all(out.join("data"))?;
    let mut res = Results::default();
    for id in which {
        let t = std::time::Instant::now();
        let id: &'static str = ALL.iter().find(|a| **a == id.as_str()).expect("validated figure id");
        if id == "fig1" {
            res.fig1 = Some(fig1(st, out)?);
        } else if let Some(fig) = curve_figures().into_iter().find(|f| f.id == id) {
            res.curves.push((id, curve_figure(&fig, st, out)?));
        } else if let Some(fig) = theory_figures().into_iter().find(|f| f.id == id) {
            let (curves, md) = theory_figure(&fig, st, out)?;
            res.theory.push((id, curves, md));
        }
        res.seconds.insert(id, t.elapsed().as_secs_f64());
    }
    report::write(&res, st, out)
}
