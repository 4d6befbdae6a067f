//! The subcommands: each takes parsed arguments, does its work through the library, and
//! returns what to print.

pub mod bench;
pub mod dsmc;
pub mod reproduce;
pub mod simulate;
pub mod sweep;
pub mod theory;
