//! granmix: event-driven molecular dynamics and Enskog kinetic theory of granular mixtures.
//!
//! The specification is Dahl, Hrenya, Garzó and Dufty, *Kinetic temperatures for a granular
//! mixture*, Phys. Rev. E 66, 041301 (2002).

pub mod cli;
pub mod commands;
pub mod config;
pub mod dsmc;
pub mod edmd;
pub mod error;
pub mod figures;
pub mod huge_pages;
pub mod memory;
pub mod mixture;
pub mod output;
pub mod protocol;
pub mod theory;
