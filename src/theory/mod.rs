//! Enskog kinetic theory of the species temperatures (DHGD02 Secs. III and V; Garzó and Dufty,
//! PRE 60, 5706 (1999)), first Sonine approximation with Carnahan–Starling-type contact values.
//!
//! `contact` (χ_ij) → `moments` (collision moments linear in the c_i) → `sonine` (ζ_i and the
//! c_i at given temperatures) → `states` (HCS, Gaussian and white-noise temperature ratios).

pub mod contact;
pub mod moments;
pub mod sonine;
pub mod states;

use crate::error::{num, InputError};
use crate::mixture::{mass_name, size_name, Amounts, MixtureSpec};
pub use sonine::{Balance, Kinetic};
pub use states::{solve, Approx, Driving, State, TheoryError};

/// The widest ratio of two masses, or of two diameters, the theory takes. The moments hold
/// μ_ij³ (μ_ij = m_i/(m_i + m_j)) and products of powers of m_i/(2T_i), and the contact values
/// and amounts σ_i³: beyond mass ratios of ~10¹⁰⁰ these leave the range of doubles (m1/m2 =
/// 10¹¹⁵ gave c_1 = −1.68 for −0.025, a size ratio of 10³⁰⁸ an amount of 0); 10⁵⁰ keeps them
/// far inside it, and beyond any mixture a kinetic theory is asked about.
pub const RATIO_MAX: f64 = 1e50;

/// Refuse masses or diameters (`what`, named per species by `name`) whose ratio exceeds
/// `RATIO_MAX`, naming the smallest and the largest.
fn check_ratios(values: &[f64], binary: bool, name: fn(bool, usize) -> String, what: &str) -> Result<(), InputError> {
    let by = |a: &usize, b: &usize| values[*a].total_cmp(&values[*b]);
    let (lo, hi) = match ((0..values.len()).min_by(by), (0..values.len()).max_by(by)) {
        (Some(lo), Some(hi)) => (lo, hi),
        _ => return Ok(()),
    };
    let ratio = values[hi] / values[lo];
    if ratio <= RATIO_MAX {
        return Ok(());
    }
    let allowed = format!("the theory takes {what} whose ratios lie within 1e-50 ..= 1e50");
    Err(if binary {
        InputError::range(&name(true, 0), num(values[0] / values[1]), &allowed)
    } else {
        InputError::range(
            &name(false, lo),
            num(values[lo]),
            &format!(
                "{allowed}; species {} has {}, {ratio:.1e} times as much",
                hi + 1,
                num(values[hi])
            ),
        )
    })
}

/// The kinetic description of a mixture spec. φ may be 0 (the dilute, Boltzmann limit) up to 0.5.
pub fn kinetic_from_spec(spec: &MixtureSpec) -> Result<Kinetic, InputError> {
    spec.validate()?;
    check_ratios(&spec.masses, spec.binary_names, mass_name, "masses")?;
    check_ratios(&spec.diameters, spec.binary_names, size_name, "diameters")?;
    if !(spec.phi.is_finite() && (0.0..=0.5).contains(&spec.phi)) {
        return Err(InputError::range("phi", spec.phi, "the theory accepts 0 <= phi <= 0.5"));
    }
    let s = spec.masses.len();
    let x: Vec<f64> = match &spec.amounts {
        Amounts::Counts(c) => c.iter().map(|&v| v as f64).collect(),
        // N_i ∝ φ_i / σ_i³.
        Amounts::PhiShares(w) => (0..s).map(|i| w[i] / spec.diameters[i].powi(3)).collect(),
    };
    if let Some(i) = x.iter().position(|&v| v <= 0.0) {
        return Err(InputError::range(
            &format!("species {}", i + 1),
            0,
            "every species needs a positive amount",
        ));
    }
    Ok(Kinetic::new(
        spec.masses.clone(),
        spec.diameters.clone(),
        &x,
        spec.phi,
        spec.alpha.clone(),
    ))
}
