//! The collision rule for smooth inelastic hard spheres, with a species-pair table.
//!
//! Direct collision (DEVELOPERS.md; the inverse of the paper's restituting rule, Eq. 2.7):
//! with σ̂ the unit vector from i to j and g = v_i − v_j, σ̂·g > 0,
//!   v_i' = v_i − μ_ji (1+α_ij)(σ̂·g) σ̂,   v_j' = v_j + μ_ij (1+α_ij)(σ̂·g) σ̂,   μ_ij = m_i/(m_i+m_j).
//! The impulse on j is J = m_ij (1+α_ij)(σ̂·g) with m_ij = m_i m_j/(m_i+m_j), and the kinetic
//! energy lost is ΔE = (1−α_ij²) m_ij (σ̂·g)² / 2.

use super::particles::{dot, Vec3};
use crate::mixture::Mixture;

/// Per-pair constants, row-major s × s.
#[derive(Clone, Debug)]
pub struct PairTable {
    pub s: usize,
    pub sigma: Vec<f64>,
    pub sigma2: Vec<f64>,
    pub alpha: Vec<f64>,
    /// μ_ji (1+α_ij): velocity change of i per unit σ̂·g.
    pub kick_i: Vec<f64>,
    /// μ_ij (1+α_ij): velocity change of j per unit σ̂·g.
    pub kick_j: Vec<f64>,
    /// m_ij (1+α_ij): impulse per unit σ̂·g.
    pub impulse: Vec<f64>,
    /// (1−α_ij²) m_ij / 2: energy lost per unit (σ̂·g)².
    pub loss: Vec<f64>,
    pub mass: Vec<f64>,
}

impl PairTable {
    pub fn new(mix: &Mixture) -> Self {
        let s = mix.num_species();
        let mut t = PairTable {
            s,
            sigma: vec![0.0; s * s],
            sigma2: vec![0.0; s * s],
            alpha: vec![0.0; s * s],
            kick_i: vec![0.0; s * s],
            kick_j: vec![0.0; s * s],
            impulse: vec![0.0; s * s],
            loss: vec![0.0; s * s],
            mass: mix.species.iter().map(|sp| sp.mass).collect(),
        };
        for i in 0..s {
            for j in 0..s {
                let k = i * s + j;
                let (mi, mj) = (mix.species[i].mass, mix.species[j].mass);
                let a = mix.alpha_ij(i, j);
                let sig = mix.sigma_ij(i, j);
                t.sigma[k] = sig;
                t.sigma2[k] = sig * sig;
                t.alpha[k] = a;
                t.kick_i[k] = mj / (mi + mj) * (1.0 + a);
                t.kick_j[k] = mi / (mi + mj) * (1.0 + a);
                t.impulse[k] = mi * mj / (mi + mj) * (1.0 + a);
                t.loss[k] = 0.5 * (1.0 - a * a) * mi * mj / (mi + mj);
            }
        }
        t
    }

    #[inline]
    pub fn index(&self, si: u16, sj: u16) -> usize {
        si as usize * self.s + sj as usize
    }
}

/// What a collision did, in simulation units (see `World` for the conversion to real units).
#[derive(Clone, Copy, Debug)]
pub struct Impact {
    /// σ̂·g before the collision (> 0).
    pub normal_speed: f64,
    /// Impulse J transferred to j along σ̂.
    pub impulse: f64,
    /// Kinetic energy lost.
    pub energy_lost: f64,
}

/// Apply the direct collision rule to velocities `vi`, `vj` with `r` = r_j − r_i at contact.
#[inline]
pub fn apply(table: &PairTable, pair: usize, r: Vec3, vi: &mut Vec3, vj: &mut Vec3) -> Impact {
    let rn = dot(r, r).sqrt();
    let n = [r[0] / rn, r[1] / rn, r[2] / rn];
    let g = [vi[0] - vj[0], vi[1] - vj[1], vi[2] - vj[2]];
    let gn = dot(n, g);
    let di = table.kick_i[pair] * gn;
    let dj = table.kick_j[pair] * gn;
    for k in 0..3 {
        vi[k] -= di * n[k];
        vj[k] += dj * n[k];
    }
    Impact {
        normal_speed: gn,
        impulse: table.impulse[pair] * gn,
        energy_lost: table.loss[pair] * gn * gn,
    }
}
