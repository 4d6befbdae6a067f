//! Energy sources beyond free cooling, as further per-particle events.
//!
//! * White noise (DHGD02 Eq. 5.1): random accelerations with the same covariance 2D for every
//!   species. Each particle receives velocity kicks at the times of its own Poisson process of
//!   rate ν_k; each Cartesian component of a kick is Gaussian with variance 2D/ν_k, so the
//!   velocity variance grows at 2D per unit time, whatever the mass, and the kicks tend to the
//!   white noise as ν_k → ∞. A kick changes one particle only, so it invalidates only that
//!   particle's events. Kicks do not conserve momentum: the centre of mass random-walks, which
//!   leaves the collisions (Galilean invariant) unchanged; temperatures are measured about the
//!   centre-of-mass velocity.
//! * Walls (DHGD02 Appendix): the box is periodic in x and y and closed by hard walls at z = 0
//!   and z = L. The driving wall reflects a particle with its normal velocity reversed and
//!   increased by twice the wall speed (sawtooth driving, Eq. a.6a): v_z' = −v_z + 2v_w at the
//!   bottom. The top wall is elastic (v_z' = −v_z) or also driving (v_z' = −v_z − 2v_w).
//! * The Gaussian thermostat (a force λ(t) m v with one λ for all particles) leaves every path
//!   straight and only reparametrises time, so it needs no event: `protocol::driven` runs the
//!   free-cooling dynamics and keeps the thermostat's clock (DHGD02 Sec. V).

/// The energy source of a run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Drive {
    /// Free cooling (also the Gaussian thermostat, through its clock).
    None,
    /// White-noise kicks: noise strength D, kick rate per particle ν_k, RNG seed.
    WhiteNoise { d: f64, rate: f64, seed: u64 },
    /// Hard walls at z = 0 (driving, speed v_w) and z = L (elastic, or driving).
    Walls { wall_speed: f64, top_driving: bool },
}

impl Drive {
    pub fn has_walls(&self) -> bool {
        matches!(self, Drive::Walls { .. })
    }
}

/// What a kick or a wall did, in real units.
#[derive(Clone, Copy, Debug)]
pub struct DriveRecord {
    pub i: u32,
    pub species: u32,
    /// Kinetic energy gained (negative if lost).
    pub energy: f64,
    /// True for a wall reflection, false for a kick.
    pub wall: bool,
}
