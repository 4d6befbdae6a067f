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
