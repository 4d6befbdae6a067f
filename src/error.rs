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

impl InputError {
    pub fn range(param: &str, value: impl std::fmt::Display, allowed: &str) -> Self {
        InputError::Range {
            param: param.to_string(),
            value: value.to_string(),
            allowed: allowed.to_string(),
        }
    }
}
