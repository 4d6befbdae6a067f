//! The states and their temperature ratios (DHGD02 Secs. III and V):
//! * HCS: ζ_1 = … = ζ_s (Eq. 2.8);
//! * Gaussian thermostat: the same temperatures and c_i as the HCS (Sec. V: in scaled
//!   variables the two states are identical), reported with the HCS cooling rate;
//! * stochastic white-noise thermostat with the same acceleration covariance for every species:
//!   ζ_1 T_1/m_1 = … = ζ_s T_s/m_s (Eq. 5.3).
//!
//! Unknowns θ_k = ln(T_k/T_s), k < s. Residuals are made dimensionless with a collision
//! frequency scale, so they are bounded and smooth. s = 2: Brent's method (the `roots` crate) on
//! a bracket found by scanning θ. s > 2: relaxation along the kinetic equations' own dynamics
//! (d ln T_k/dτ ∝ −R_k, which the HCS attracts) until the residual is small or stops falling,
//! then Newton steps with a finite-difference Jacobian (nalgebra LU), each step halved until the
//! residual falls; from equal temperatures first, then from T_i ∝ m_i.

use super::sonine::{Balance, Kinetic};
use nalgebra::{DMatrix, DVector};
use serde::Serialize;

/// Which state.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, serde::Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Driving {
    /// Homogeneous cooling state.
    Hcs,
    /// Gaussian thermostat: the HCS temperatures (DHGD02 Sec. V).
    Gaussian,
    /// Stochastic white-noise thermostat, equal acceleration covariance for every species.
    Stochastic,
}

/// Level of approximation of the distribution.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, serde::Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Approx {
    /// First Sonine approximation (Eq. 3.8).
    Sonine,
    /// Maxwellians at the species temperatures (c_i = 0).
    Maxwell,
}

/// A solved state, temperatures normalised to T = Σ x_i T_i = 1.
#[derive(Clone, Debug, Serialize)]
pub struct State {
    /// T1/T2 (1 for one species).
    pub gamma: f64,
    /// T_i / T_s for every species.
    pub temperature_ratios: Vec<f64>,
    pub temperatures: Vec<f64>,
    /// Reduced cooling rate ζ* = ζ/(n v0 σ12²), v0 = √(2T(m1+m2)/(m1 m2)) (after DHGD02 Eq. 3.5),
    /// ζ = Σ x_i T_i ζ_i / T.
    pub zeta_star: f64,
    /// ζ_i/(n v0 σ12²).
    pub zeta_star_species: Vec<f64>,
    pub c: Vec<f64>,
    /// χ_ij, s × s.
    pub chi: Vec<Vec<f64>>,
}

#[derive(Debug, thiserror::Error)]
pub enum TheoryError {
    #[error("no physical temperature ratio: {0}")]
    NoSolution(String),
}

struct Problem<'a> {
    k: &'a Kinetic,
    driving: Driving,
    approx: Approx,
}

impl Problem<'_> {
    fn balance(&self) -> Balance {
        match self.driving {
            Driving::Stochastic => Balance::WhiteNoise,
            Driving::Hcs | Driving::Gaussian => Balance::Cooling,
        }
    }

    fn temperatures(&self, theta: &[f64]) -> Vec<f64> {
        let mut t: Vec<f64> = theta.iter().map(|x| x.exp()).collect();
        t.push(1.0);
        t
    }

    /// c_i and ζ_i at temperatures t.
    fn rates(&self, t: &[f64]) -> Option<(Vec<f64>, Vec<f64>)> {
        let m = self.k.all_moments(t);
        let c = match self.approx {
            Approx::Maxwell => vec![0.0; self.k.s],
            Approx::Sonine => self.k.sonine_coefficients(t, self.balance(), &m)?,
        };
        let z = self.k.cooling_rates(t, &c, &m);
        Some((c, z))
    }

    /// Dimensionless residuals R_k, zero at the state.
    fn residual(&self, theta: &[f64]) -> Option<Vec<f64>> {
        let t = self.temperatures(theta);
        let (_, z) = self.rates(&t)?;
        let s = self.k.s;
        let w: Vec<f64> = match self.driving {
            Driving::Stochastic => (0..s).map(|i| t[i] / self.k.mass[i]).collect(),
            _ => vec![1.0; s],
        };
        let nu: Vec<f64> = (0..s).map(|i| self.k.frequency_scale(i, &t) * w[i]).collect();
        let r: Vec<f64> = (0..s - 1)
            .map(|i| (z[i] * w[i] - z[s - 1] * w[s - 1]) / (nu[i] + nu[s - 1]))
            .collect();
        r.iter().all(|x| x.is_finite()).then_some(r)
    }
}

/// Solve for the state.
pub fn solve(k: &Kinetic, driving: Driving, approx: Approx) -> Result<State, TheoryError> {
    // The state depends on the mass ratios alone, but the moments are products of powers of
    // m_i/(2T_i) that leave the range of doubles when the masses are far from 1 however
    // moderate their ratios (m1 = 10⁶⁰, m2 = 1 gave c_1 = −1.68 for −0.025): such masses are
    // divided by their geometric mean. Masses near 1 are left as given, bit for bit.
    let rescaled;
    let k = {
        let gm = (k.mass.iter().map(|m| m.ln()).sum::<f64>() / k.s as f64).exp();
        if (1e-3..=1e3).contains(&gm) {
            k
        } else {
            rescaled = Kinetic {
                mass: k.mass.iter().map(|m| m / gm).collect(),
                ..k.clone()
            };
            &rescaled
        }
    };
    let p = Problem { k, driving, approx };
    let theta = match k.s {
        1 => vec![],
        2 => vec![solve_one(&p)?],
        _ => solve_many(&p)?,
    };
    finish(&p, &theta)
}

/// How far from the no-exchange point T_1/m_1 = T_2/m_2 the scan for a root of two species goes,
/// in ln(T_1 m_2/(T_2 m_1)), the log of the species' ratio of mean square speeds: ln 10⁸.
/// Over 12 000 random binary solves (`scripts/random_physics.py --extreme 3000`, seeds 1 and 2:
/// m1/m2 10⁻¹⁴–10¹⁴, σ1/σ2 10^±0.5, x_1 0.05–0.95, φ ≤ 0.45, the three α 0.05–1, HCS and white
/// noise) every root lay within 7.6 of 0 there where |c_i| < 1, and within 11.3 where not. From
/// ~25 on (a_i/a_j ≳ 10¹¹) the moments of Eq. 3.8
/// lose their digits to cancellation and the residual changes sign at random: a scan reaching
/// there returned γ 10¹⁰ times off, with c_1 = 0 or 10¹⁰, for most heavy species 1 from
/// m1/m2 ~ 10⁷ on.
const SPEED_RATIO_REACH: f64 = 18.420_680_743_952_367;

fn solve_one(p: &Problem) -> Result<f64, TheoryError> {
    let f = |x: f64| p.residual(&[x]).map(|r| r[0]).unwrap_or(f64::NAN);
    // Scan θ = ln γ on a grid of step 0.5 outward from the point of the window nearest γ = 1
    // for an upward sign change (a stable root: R grows with T_1); the first found is the one
    // nearest γ = 1. The window reaches 12 beyond both γ = 1 and γ = m1/m2 (e^12 = 1.6e5; the
    // root of a large mass ratio lies near the latter), and at most `SPEED_RATIO_REACH` from
    // the latter.
    let step = 0.5;
    let l = (p.k.mass[0] / p.k.mass[1]).ln();
    let lo_end = (l.min(0.0) - 12.0).max(l - SPEED_RATIO_REACH);
    let hi_end = (l.max(0.0) + 12.0).min(l + SPEED_RATIO_REACH);
    let start = 0.0f64.clamp(lo_end, hi_end);
    let (below, above) = (((start - lo_end) / step) as i32, ((hi_end - start) / step) as i32);
    let mut cache = std::collections::HashMap::new();
    let mut val = |k: i32| *cache.entry(k).or_insert_with(|| f(start + step * k as f64));
    let mut bracket = None;
    'scan: for k in 0..below.max(above) {
        let up = (k < above).then_some((k, k + 1));
        let down = (k < below).then_some((-k - 1, -k));
        for (lo, hi) in up.into_iter().chain(down) {
            let (a, b) = (val(lo), val(hi));
            if a == 0.0 {
                return Ok(start + step * lo as f64);
            }
            if a.is_finite() && b.is_finite() && a < 0.0 && b >= 0.0 {
                bracket = Some((start + step * lo as f64, start + step * hi as f64));
                break 'scan;
            }
        }
    }
    let (lo, hi) = bracket.ok_or_else(|| {
        TheoryError::NoSolution(format!(
            "the consistency condition has no root for {:.1e} < gamma < {:.1e}",
            lo_end.exp(),
            hi_end.exp()
        ))
    })?;
    let mut conv = roots::SimpleConvergency {
        eps: 1e-14f64,
        max_iter: 200,
    };
    roots::find_root_brent(lo, hi, f, &mut conv)
        .map_err(|e| TheoryError::NoSolution(format!("root finding failed: {e}")))
}

fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

/// From equal temperatures (the limit of strong exchange between species), then, should that
/// fail, from T_i ∝ m_i (the limit where each species meets only its own kind: ζ_i ∝ √(T_i/m_i)
/// then makes both balances give T_i/m_i equal). Mass ratios of ~100 need the second start.
fn solve_many(p: &Problem) -> Result<Vec<f64>, TheoryError> {
    let s = p.k.s;
    let by_mass: Vec<f64> = (0..s - 1).map(|i| (p.k.mass[i] / p.k.mass[s - 1]).ln()).collect();
    solve_from(p, vec![0.0; s - 1]).or_else(|e| solve_from(p, by_mass).map_err(|_| e))
}

fn solve_from(p: &Problem, start: Vec<f64>) -> Result<Vec<f64>, TheoryError> {
    let n = p.k.s - 1;
    let fail = |m: &str| TheoryError::NoSolution(m.to_string());
    let mut theta = start;
    let mut r = p
        .residual(&theta)
        .ok_or_else(|| fail("residual undefined at the starting temperatures"))?;
    // Relaxation: θ ← θ − h R, halving h whenever the residual grows, until the residual is
    // small or no step lowers it.
    let mut h = 2.0;
    for _ in 0..5000 {
        if norm(&r) < 1e-6 {
            break;
        }
        let trial: Vec<f64> = theta.iter().zip(&r).map(|(t, ri)| t - h * ri).collect();
        match p.residual(&trial) {
            Some(rt) if norm(&rt) < norm(&r) => {
                theta = trial;
                r = rt;
                h = (h * 1.5).min(8.0);
            }
            _ => {
                h *= 0.5;
                if h < 1e-8 {
                    // −R need not be a descent direction of |R| (the physical flow is −D R,
                    // D diagonal and positive, and |R| need not fall along it either): Newton's
                    // direction always is, so it takes over from here.
                    break;
                }
            }
        }
    }
    // Newton polish with a finite-difference Jacobian.
    for _ in 0..50 {
        if norm(&r) < 1e-13 {
            break;
        }
        let mut jac = DMatrix::<f64>::zeros(n, n);
        for c in 0..n {
            let mut tp = theta.clone();
            let d = 1e-6;
            tp[c] += d;
            let rp = p.residual(&tp).ok_or_else(|| fail("residual undefined"))?;
            for row in 0..n {
                jac[(row, c)] = (rp[row] - r[row]) / d;
            }
        }
        let step = match jac.lu().solve(&DVector::from_vec(r.clone())) {
            Some(s) => s,
            None => break,
        };
        let mut lambda = 1.0;
        let mut improved = false;
        while lambda > 1e-6 {
            let trial: Vec<f64> = theta.iter().zip(step.iter()).map(|(t, s)| t - lambda * s).collect();
            if let Some(rt) = p.residual(&trial) {
                if norm(&rt) < norm(&r) {
                    theta = trial;
                    r = rt;
                    improved = true;
                    break;
                }
            }
            lambda *= 0.5;
        }
        if !improved {
            break;
        }
    }
    if norm(&r) > 1e-9 {
        return Err(fail(&format!("no converged solution (residual {:.2e})", norm(&r))));
    }
    Ok(theta)
}

fn finish(p: &Problem, theta: &[f64]) -> Result<State, TheoryError> {
    let k = p.k;
    let s = k.s;
    let raw = p.temperatures(theta);
    let n_tot: f64 = k.n.iter().sum();
    let t_mix: f64 = (0..s).map(|i| k.n[i] / n_tot * raw[i]).sum();
    let t: Vec<f64> = raw.iter().map(|x| x / t_mix).collect();
    let (c, z) = p
        .rates(&t)
        .ok_or_else(|| TheoryError::NoSolution("singular Sonine equations".into()))?;
    let (m1, m2) = (k.mass[0], k.mass[1.min(s - 1)]);
    let v0 = (2.0 * (m1 + m2) / (m1 * m2)).sqrt();
    let s12 = k.sigma_ij(0, 1.min(s - 1));
    let scale = n_tot * v0 * s12 * s12;
    let zeta: f64 = (0..s).map(|i| k.n[i] / n_tot * t[i] * z[i]).sum();
    Ok(State {
        gamma: if s >= 2 { t[0] / t[1] } else { 1.0 },
        temperature_ratios: t.iter().map(|x| x / t[s - 1]).collect(),
        temperatures: t.clone(),
        zeta_star: zeta / scale,
        zeta_star_species: z.iter().map(|x| x / scale).collect(),
        c,
        chi: (0..s).map(|i| k.chi[i * s..(i + 1) * s].to_vec()).collect(),
    })
}
