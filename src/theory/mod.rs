//! Enskog kinetic theory of the species temperatures (DHGD02 Secs. III and V; Garzó and Dufty,
//! PRE 60, 5706 (1999)), first Sonine approximation with Carnahan–Starling-type contact values.
//!
//! `contact` (χ_ij) → `moments` (collision moments linear in the c_i) → `sonine` (ζ_i and the
//! c_i at given temperatures) → `states` (HCS, Gaussian and white-noise temperature ratios).

pub mod contact;
pub mod moments;
pub mod sonine;
pub mod states;

use crate::error::InputError;
use crate::mixture::{Amounts, MixtureSpec};
pub use sonine::{Balance, Kinetic};
pub use states::{solve, Approx, Driving, State, TheoryError};

/// The kinetic description of a mixture spec. φ may be 0 (the dilute, Boltzmann limit) up to 0.5.
pub fn kinetic_from_spec(spec: &MixtureSpec) -> Result<Kinetic, InputError> {
    spec.validate()?;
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
