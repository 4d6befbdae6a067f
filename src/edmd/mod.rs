//! The event-driven molecular dynamics engine for smooth inelastic hard spheres.
//!
//! Pipeline, one file each: `particles` (flat state arrays) → `neighbours` (cell grids or all
//! pairs) and `shell_lists` (neighbour lists with a shell) → `predict` (contact and cell-exit
//! times) → `candidates` (what a prediction keeps) → `calendar` (one event per particle; `lookahead` reads the next few off it) →
//! `collide` (the collision rule) → `world` (the event loop) → `observe` (measurements).
//! `init` makes initial states; `ordering` numbers the particles in space order; `autotune`
//! times settings of the asking ahead that pay on some machines only.

pub mod autotune;
pub mod calendar;
pub mod candidates;
pub mod collide;
pub mod drivers;
pub mod init;
pub mod lookahead;
pub mod neighbours;
pub mod observe;
pub mod ordering;
pub mod particles;
pub mod predict;
pub mod shell_lists;
pub mod wide_cache;
pub mod world;

pub use calendar::{Calendar, SortedVec, TournamentTree};
pub use drivers::{Drive, DriveRecord};
pub use neighbours::NeighbourMethod;
pub use world::{CollisionRecord, EngineOptions, Outcome, World};
