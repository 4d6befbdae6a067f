//! Observers: what is measured from the stream of collision records.

use super::calendar::Calendar;
use super::world::{CollisionRecord, World};

/// Something fed with every collision of a run.
pub trait Observer {
    fn on_collision<C: Calendar>(&mut self, rec: &CollisionRecord, world: &World<C>);
}

/// Collision statistics: counts and energy lost per pair type, and the collisional virial with
/// the time integral of the kinetic energy, from which the pressure follows.
#[derive(Clone, Debug, serde::Serialize)]
pub struct CollisionStats {
    pub species: usize,
    /// Collisions per unordered pair type (i ≤ j), row-major s × s (upper triangle used).
    pub count: Vec<u64>,
    /// Energy lost per unordered pair type.
    pub energy_lost: Vec<f64>,
    /// Σ σ_ij J over collisions.
    pub virial: f64,
    /// ∫ E_kin dt over the observed window, accumulated collision by collision.
    pub kinetic_energy_time: f64,
    /// Real time of the window's start and of the last collision seen.
    pub t_start: f64,
    pub t_last: f64,
    /// Kinetic energy just after the last collision (constant in free flight).
    e_last: f64,
}

impl CollisionStats {
    pub fn start<C: Calendar>(world: &World<C>) -> Self {
        let species = world.pairs.s;
        CollisionStats {
            species,
            count: vec![0; species * species],
            energy_lost: vec![0.0; species * species],
            virial: 0.0,
            kinetic_energy_time: 0.0,
            t_start: world.time(),
            t_last: world.time(),
            e_last: world.kinetic_energy(),
        }
    }

    pub fn total(&self) -> u64 {
        self.count.iter().sum()
    }

    /// Compressibility factor Z = P/(nT) over the window:
    /// P V = N T + (1/3t) Σ σ_ij J  (virial theorem for hard spheres), with N T = (2/3) E, so
    /// Z = 1 + Σ σ_ij J / (2 ∫E dt). For a cooling state this is the time-weighted average.
    pub fn compressibility(&self) -> f64 {
        1.0 + self.virial / (2.0 * self.kinetic_energy_time)
    }

    /// Collision frequency per particle (each collision counts for two particles), per unit time.
    pub fn collision_frequency(&self, n: usize) -> f64 {
        2.0 * self.total() as f64 / (n as f64 * (self.t_last - self.t_start))
    }
}

impl Observer for CollisionStats {
    fn on_collision<C: Calendar>(&mut self, rec: &CollisionRecord, world: &World<C>) {
        let (a, b) = (
            rec.species_i.min(rec.species_j) as usize,
            rec.species_i.max(rec.species_j) as usize,
        );
        let k = a * self.species + b;
        self.count[k] += 1;
        self.energy_lost[k] += rec.energy_lost;
        self.virial += rec.virial;
        self.kinetic_energy_time += self.e_last * (rec.time - self.t_last);
        self.t_last = rec.time;
        self.e_last = world.kinetic_energy();
    }
}
