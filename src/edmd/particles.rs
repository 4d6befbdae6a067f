//! Particle state in flat arrays indexed by particle number.
//!
//! Positions are stored at each particle's own local time (lazy update): the position at time
//! t is `pos + vel * (t - time)`. A particle's stored state changes only when it collides
//! (or is rescaled), never at cell crossings, so that a pair's predicted collision time is a
//! pure function of the two stored states (see `predict.rs`).

pub type Vec3 = [f64; 3];

#[inline]
pub fn dot(a: Vec3, b: Vec3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

#[inline]
pub fn sub(a: Vec3, b: Vec3) -> Vec3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

#[inline]
pub fn add(a: Vec3, b: Vec3) -> Vec3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

#[inline]
pub fn axpy(a: f64, x: Vec3, y: Vec3) -> Vec3 {
    [y[0] + a * x[0], y[1] + a * x[1], y[2] + a * x[2]]
}

#[derive(Clone, Debug, Default)]
pub struct Particles {
    /// Position at the particle's local time, wrapped into [0, L) at its last collision.
    pub pos: Vec<Vec3>,
    pub vel: Vec<Vec3>,
    /// Local time of the stored position.
    pub time: Vec<f64>,
    pub species: Vec<u32>,
    /// Event counter: incremented whenever the particle's velocity changes, so that events
    /// predicted with an older state are recognised as stale.
    pub count: Vec<u32>,
}

impl Particles {
    pub fn len(&self) -> usize {
        self.pos.len()
    }

    pub fn is_empty(&self) -> bool {
        self.pos.is_empty()
    }

    /// Position of particle `i` at time `t` (not wrapped).
    #[inline]
    pub fn position_at(&self, i: usize, t: f64) -> Vec3 {
        axpy(t - self.time[i], self.vel[i], self.pos[i])
    }
}
