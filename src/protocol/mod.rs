//! Measurement protocols built on the engine.

pub mod driven;
pub mod hcs;
pub mod stats;
pub mod sweep;
