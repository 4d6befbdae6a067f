//! Errors a user can cause. Each names the parameter, the value given and what is allowed,
//! so the one-line message at the terminal says what to change.

use thiserror::Error;

#[derive(Debug, Error)]
pub enum InputError {
    /// A parameter outside its allowed range.
    #[error("invalid {param} = {value}: {allowed}")]
    Range {
        param: String,
        value: String,
        allowed: String,
    },
    /// A configuration file that does not parse or has unknown keys.
    #[error("invalid config file {path}: {message}")]
    Config { path: String, message: String },
    /// An initial state that cannot be made for the requested mixture.
    #[error("cannot make the initial state: {0}")]
    InitialState(String),
    /// A driven run fell into inelastic collapse (McNamara and Young 1994): no steady state
    /// can be measured. `alpha` is the smallest restitution coefficient, `at` where the
    /// collapse began (collisions per particle). A sweep records the point as collapsed.
    #[error(
        "invalid alpha = {alpha}: the run fell into inelastic collapse from {at:.1} collisions per particle (a few spheres colliding without end while the clock stands still); no steady state can be measured: a larger restitution coefficient avoids it"
    )]
    Collapse { alpha: f64, at: f64 },
}

/// A number as the person at the terminal wants to read it back: as given for ordinary values,
/// in exponent form where the plain one would run to dozens of digits (1e308, 1e-308).
pub fn num(v: f64) -> String {
    let plain = v.to_string();
    if plain.len() > 16 {
        format!("{v:e}")
    } else {
        plain
    }
}

/// `v` with `places` decimals for 10⁻³ ≤ |v| < 10⁶ (and 0), in exponent form with as many
/// significant digits outside: a temperature ratio of 10⁻⁷ or 10⁹ then reads as such (fixed
/// decimals alone showed 0.000000, or a number of a hundred digits).
pub fn decimals(v: f64, places: usize) -> String {
    decimals_pair(v, 0.0, places).0
}

/// A value and its error bar in the same form as `decimals` gives the value (an error bar of
/// 10⁻⁴ on γ = 0.6 stays 0.0001, on γ = 6 × 10⁻⁶ it is 1.000e-8).
pub fn decimals_pair(v: f64, err: f64, places: usize) -> (String, String) {
    if v == 0.0 || (1e-3..1e6).contains(&v.abs()) || !v.is_finite() {
        (format!("{v:.places$}"), format!("{err:.places$}"))
    } else {
        let p = places.max(1) - 1;
        (format!("{v:.p$e}"), format!("{err:.p$e}"))
    }
}

impl InputError {
    pub fn range(param: &str, value: impl std::fmt::Display, allowed: &str) -> Self {
        InputError::Range {
            param: param.to_string(),
            value: value.to_string(),
            allowed: allowed.to_string(),
        }
    }
}
