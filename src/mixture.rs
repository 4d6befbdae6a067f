//! A mixture of s species of smooth inelastic hard spheres in a periodic cubic box:
//! species properties, the pair tables σ_ij, μ_ij, α_ij, and the map from volume fractions to
//! particle numbers and box length.
//!
//! Units: σ_2 = 1 and m_2 = 1 for the paper's binary parametrisation; initial T = 1 (k_B = 1).

use crate::error::{num, InputError};
use std::f64::consts::PI;

/// One species.
#[derive(Clone, Debug, PartialEq)]
pub struct Species {
    pub mass: f64,
    pub diameter: f64,
    pub count: usize,
}

/// How the user describes the amount of each species.
#[derive(Clone, Debug)]
pub enum Amounts {
    /// Absolute particle numbers N_i; the total volume fraction φ fixes the box.
    Counts(Vec<usize>),
    /// Relative shares of the volume fraction (φ_i ∝ share); total N and φ fix N_i and the box.
    PhiShares(Vec<f64>),
}

/// What is needed to build a mixture (before validation).
#[derive(Clone, Debug)]
pub struct MixtureSpec {
    pub masses: Vec<f64>,
    pub diameters: Vec<f64>,
    pub amounts: Amounts,
    /// Total volume fraction φ = Σ φ_i.
    pub phi: f64,
    /// Total number of particles (used with `Amounts::PhiShares`).
    pub particles: usize,
    /// Symmetric restitution matrix α_ij, row-major s × s.
    pub alpha: Vec<f64>,
    /// Name parameters in errors as the binary flags (`mass-ratio`, …) rather than per species.
    pub binary_names: bool,
}

impl MixtureSpec {
    /// The paper's binary parametrisation: species 1 has m1/m2 = `mass_ratio`,
    /// σ1/σ2 = `size_ratio`, φ1/φ2 = `phi_ratio`; species 2 has m = σ = 1.
    #[allow(clippy::too_many_arguments)]
    pub fn binary(
        mass_ratio: f64,
        size_ratio: f64,
        phi_ratio: f64,
        phi: f64,
        particles: usize,
        alpha11: f64,
        alpha22: f64,
        alpha12: f64,
    ) -> Self {
        MixtureSpec {
            masses: vec![mass_ratio, 1.0],
            diameters: vec![size_ratio, 1.0],
            amounts: Amounts::PhiShares(vec![phi_ratio, 1.0]),
            phi,
            particles,
            alpha: vec![alpha11, alpha12, alpha12, alpha22],
            binary_names: true,
        }
    }
}

impl MixtureSpec {
    /// Checks shared by MD and theory: species properties, shares and the α matrix.
    pub fn validate(&self) -> Result<(), InputError> {
        let spec = self;
        let s = spec.masses.len();
        if s == 0 {
            return Err(InputError::range("species", 0, "at least one species is needed"));
        }
        if spec.diameters.len() != s {
            return Err(InputError::range(
                "diameters",
                spec.diameters.len(),
                &format!("one diameter per species ({s})"),
            ));
        }
        for (i, &m) in spec.masses.iter().enumerate() {
            check_positive(&mass_name(spec.binary_names, i), m)?;
        }
        for (i, &d) in spec.diameters.iter().enumerate() {
            check_positive(&size_name(spec.binary_names, i), d)?;
        }
        if spec.alpha.len() != s * s {
            return Err(InputError::range(
                "alpha",
                format!("{} entries", spec.alpha.len()),
                &format!("an {s} x {s} matrix"),
            ));
        }
        for i in 0..s {
            for j in 0..s {
                let a = spec.alpha[i * s + j];
                let name = alpha_name(s, i, j);
                if !(a.is_finite() && a > 0.0 && a <= 1.0) {
                    return Err(InputError::range(
                        &name,
                        a,
                        "restitution coefficients must satisfy 0 < alpha <= 1",
                    ));
                }
                if a != spec.alpha[j * s + i] {
                    return Err(InputError::range(
                        &name,
                        a,
                        &format!(
                            "the matrix must be symmetric (alpha{}{} = {})",
                            j + 1,
                            i + 1,
                            spec.alpha[j * s + i]
                        ),
                    ));
                }
            }
        }
        if let Amounts::PhiShares(shares) = &spec.amounts {
            for (i, &w) in shares.iter().enumerate() {
                check_positive(&phi_share_name(spec.binary_names, i), w)?;
            }
        }
        Ok(())
    }
}

/// A validated mixture with its derived quantities and pair tables.
#[derive(Clone, Debug)]
pub struct Mixture {
    pub species: Vec<Species>,
    /// α_ij, row-major s × s, symmetric.
    pub alpha: Vec<f64>,
    /// Edge of the periodic cubic box.
    pub box_length: f64,
}

/// The fluid range of the total volume fraction accepted everywhere.
pub const PHI_MAX: f64 = 0.5;

/// The smallest total volume fraction MD takes (the theory and DSMC take φ = 0).
pub const PHI_MIN_MD: f64 = 1e-6;

/// MD's range for a mass, a diameter or a driving's scale: within 1e±100 the sums of m v² and
/// m v over the particles stay far inside double precision; beyond, they overflow (a mass of
/// 1e308 made the velocities NaN) and the run stalls on NaN event times.
pub(crate) fn check_scale(name: &str, v: f64) -> Result<(), InputError> {
    if !(1e-100..=1e100).contains(&v) {
        return Err(InputError::range(
            name,
            num(v),
            "MD needs a value within 1e-100 ..= 1e100",
        ));
    }
    Ok(())
}

/// Refuse masses whose largest over smallest exceeds `limit`, naming it `mass-ratio` (m1/m2)
/// for two species and `masses` (the spread) for more; `allowed` says why. Used where a
/// method, not the input's validity, bounds the ratio (DSMC, driven MD).
pub(crate) fn check_mass_ratio(masses: &[f64], limit: f64, allowed: &str) -> Result<(), InputError> {
    let (lo, hi) = masses
        .iter()
        .fold((f64::INFINITY, 0.0f64), |(a, b), &m| (a.min(m), b.max(m)));
    if hi / lo <= limit {
        return Ok(());
    }
    let (param, value) = if masses.len() == 2 {
        ("mass-ratio", masses[0] / masses[1])
    } else {
        ("masses", hi / lo)
    };
    Err(InputError::range(param, num(value), allowed))
}

fn check_positive(name: &str, v: f64) -> Result<(), InputError> {
    if !(v.is_finite() && v > 0.0) {
        return Err(InputError::range(name, num(v), "must be a finite number > 0"));
    }
    Ok(())
}

impl Mixture {
    /// Validate a spec and derive N_i and the box length.
    ///
    /// φ_i = π n_i σ_i³ / 6 (paper Eq. 2.9bis), so N_i ∝ φ_i / σ_i³ and V = Σ N_i π σ_i³ / (6 φ).
    pub fn new(spec: &MixtureSpec) -> Result<Self, InputError> {
        let s = spec.masses.len();
        spec.validate()?;
        if !(spec.phi.is_finite() && spec.phi > 0.0 && spec.phi < PHI_MAX) {
            return Err(InputError::range(
                "phi",
                num(spec.phi),
                "the total volume fraction must satisfy 0 < phi < 0.5 (the fluid range)",
            ));
        }
        if spec.phi < PHI_MIN_MD {
            return Err(InputError::range(
                "phi",
                num(spec.phi),
                "MD needs phi >= 1e-6: below it a free flight crosses the periodic box hundreds of times (mean free path / box edge grows as phi^(-2/3)) and a run takes hours; the dilute limit is `granmix theory --phi 0` or `granmix dsmc --phi 0`",
            ));
        }
        for (i, &m) in spec.masses.iter().enumerate() {
            check_scale(&mass_name(spec.binary_names, i), m)?;
        }
        for (i, &d) in spec.diameters.iter().enumerate() {
            check_scale(&size_name(spec.binary_names, i), d)?;
        }
        let counts: Vec<usize> = match &spec.amounts {
            Amounts::Counts(c) => {
                if c.len() != s {
                    return Err(InputError::range(
                        "count",
                        c.len(),
                        &format!("one count per species ({s})"),
                    ));
                }
                c.clone()
            }
            Amounts::PhiShares(shares) => {
                if shares.len() != s {
                    return Err(InputError::range(
                        "phi",
                        shares.len(),
                        &format!("one share per species ({s})"),
                    ));
                }
                for (i, &w) in shares.iter().enumerate() {
                    check_positive(&phi_share_name(spec.binary_names, i), w)?;
                }
                if spec.particles < 2 {
                    return Err(InputError::range(
                        "particles",
                        spec.particles,
                        "at least 2 particles are needed",
                    ));
                }
                // N_i ∝ φ_i / σ_i³.
                let weights: Vec<f64> = (0..s).map(|i| shares[i] / spec.diameters[i].powi(3)).collect();
                apportion(spec.particles, &weights)
            }
        };
        let total: usize = counts.iter().sum();
        if total < 2 {
            return Err(InputError::range("particles", total, "at least 2 particles are needed"));
        }
        for (i, &c) in counts.iter().enumerate() {
            if c == 0 {
                return Err(InputError::range(
                    &format!("species {}", i + 1),
                    "0 particles",
                    &format!("every species needs at least one particle: raise particles (now {total}) or make the composition less extreme"),
                ));
            }
        }
        let solid: f64 = (0..s)
            .map(|i| counts[i] as f64 * PI * spec.diameters[i].powi(3) / 6.0)
            .sum();
        let box_length = (solid / spec.phi).cbrt();
        let sigma_max = spec.diameters.iter().cloned().fold(0.0, f64::max);
        if box_length < 2.0 * sigma_max {
            return Err(InputError::range(
                "particles",
                total,
                &format!("the box (edge {box_length:.3}) must be at least twice the largest diameter ({sigma_max}); use more particles"),
            ));
        }
        let species = (0..s)
            .map(|i| Species {
                mass: spec.masses[i],
                diameter: spec.diameters[i],
                count: counts[i],
            })
            .collect();
        Ok(Mixture {
            species,
            alpha: spec.alpha.clone(),
            box_length,
        })
    }

    pub fn num_species(&self) -> usize {
        self.species.len()
    }

    pub fn total_particles(&self) -> usize {
        self.species.iter().map(|s| s.count).sum()
    }

    pub fn volume(&self) -> f64 {
        self.box_length.powi(3)
    }

    /// Number density n_i.
    pub fn number_density(&self, i: usize) -> f64 {
        self.species[i].count as f64 / self.volume()
    }

    /// Actual partial volume fraction φ_i after rounding N_i.
    pub fn phi_species(&self, i: usize) -> f64 {
        PI * self.number_density(i) * self.species[i].diameter.powi(3) / 6.0
    }

    pub fn phi(&self) -> f64 {
        (0..self.num_species()).map(|i| self.phi_species(i)).sum()
    }

    /// σ_ij = (σ_i + σ_j)/2.
    pub fn sigma_ij(&self, i: usize, j: usize) -> f64 {
        0.5 * (self.species[i].diameter + self.species[j].diameter)
    }

    pub fn alpha_ij(&self, i: usize, j: usize) -> f64 {
        self.alpha[i * self.num_species() + j]
    }

    /// True when every pair is elastic: then nothing cools.
    pub fn is_elastic(&self) -> bool {
        self.alpha.iter().all(|&a| a == 1.0)
    }

    pub fn max_diameter(&self) -> f64 {
        self.species.iter().map(|s| s.diameter).fold(0.0, f64::max)
    }

    pub fn min_diameter(&self) -> f64 {
        self.species.iter().map(|s| s.diameter).fold(f64::INFINITY, f64::min)
    }

    /// The largest diameter over the smallest (1 for one size).
    pub fn size_ratio(&self) -> f64 {
        self.max_diameter() / self.min_diameter()
    }
}

/// Split `total` into integers proportional to `weights`, each rounded to nearest, the last
/// species taking the remainder so the sum is exact.
fn apportion(total: usize, weights: &[f64]) -> Vec<usize> {
    let sum: f64 = weights.iter().sum();
    let mut out: Vec<usize> = weights
        .iter()
        .map(|w| (total as f64 * w / sum).round() as usize)
        .collect();
    let assigned: usize = out[..out.len() - 1].iter().sum();
    let last = out.len() - 1;
    out[last] = total.saturating_sub(assigned);
    out
}

pub(crate) fn mass_name(binary: bool, i: usize) -> String {
    if binary && i == 0 {
        "mass-ratio".into()
    } else {
        format!("mixture.species[{}].mass", i + 1)
    }
}

pub(crate) fn size_name(binary: bool, i: usize) -> String {
    if binary && i == 0 {
        "size-ratio".into()
    } else {
        format!("mixture.species[{}].diameter", i + 1)
    }
}

fn phi_share_name(binary: bool, i: usize) -> String {
    if binary && i == 0 {
        "phi-ratio".into()
    } else {
        format!("mixture.species[{}].phi", i + 1)
    }
}

fn alpha_name(s: usize, i: usize, j: usize) -> String {
    if s <= 9 {
        format!("alpha{}{}", i.min(j) + 1, i.max(j) + 1)
    } else {
        format!("alpha[{}][{}]", i + 1, j + 1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn binary_composition_follows_volume_fractions() {
        // σ1/σ2 = 2 and φ1 = φ2: N1/N2 = (σ2/σ1)³ = 1/8.
        let m = Mixture::new(&MixtureSpec::binary(8.0, 2.0, 1.0, 0.1, 900, 0.8, 0.8, 0.8)).unwrap();
        assert_eq!(m.species[0].count, 100);
        assert_eq!(m.species[1].count, 800);
        assert!((m.phi() - 0.1).abs() < 1e-12);
        assert!((m.phi_species(0) - m.phi_species(1)).abs() < 1e-12);
    }

    #[test]
    fn rejects_empty_species() {
        let e = Mixture::new(&MixtureSpec::binary(1.0, 4.0, 0.01, 0.1, 100, 1.0, 1.0, 1.0)).unwrap_err();
        assert!(e.to_string().contains("species 1"), "{e}");
    }
}
