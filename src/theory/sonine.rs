//! Cooling rates ζ_i and Sonine coefficients c_i at given temperatures
//! (shared/theory/enskog-sonine.md, items 6–7; Garzó and Dufty, PRE 60, 5706 (1999)).
//!
//! ζ_i = −(2a_i/3) Σ_j w_ij I2_ij,  w_ij = n_j χ_ij σ_ij²,  a_i = m_i/(2T_i)      (DHGD02 Eq. 2.4a, 3.2a)
//! with I2_ij = I2_0 + c_i I2_ci + c_j I2_cj. The c_i solve the v⁴ moments, linear in the c's:
//! * HCS (DHGD02 Eq. 3.5):      Σ_j w_ij I4_ij + 2ζ_i (15/4)(2T_i/m_i)² (1 + c_i/2) = 0,
//! * white noise (Eq. 5.2, D = ζ_i T_i/(2m_i)):  Σ_j w_ij I4_ij + 30 ζ_i (T_i/m_i)² = 0,
//!
//! with every product of c's dropped (including the c-part of ζ_i times c_i/2).

use super::contact::contact_values;
use super::moments::{moments, Moments};
use nalgebra::{DMatrix, DVector};

/// Which v⁴ balance fixes the c_i.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Balance {
    /// Homogeneous cooling (also the Gaussian thermostat: the same scaled state).
    Cooling,
    /// Stochastic white-noise thermostat.
    WhiteNoise,
}

/// The kinetic-theory description of a mixture: masses, diameters, number densities, α_ij and
/// the contact values. Densities may carry any common factor (ratios of rates do not depend on
/// it); φ sets the χ_ij.
#[derive(Clone, Debug)]
pub struct Kinetic {
    pub s: usize,
    pub mass: Vec<f64>,
    pub sigma: Vec<f64>,
    /// Number densities (at φ = 0, mole fractions: the dilute limit).
    pub n: Vec<f64>,
    pub alpha: Vec<f64>,
    pub chi: Vec<f64>,
    pub phi: f64,
}

impl Kinetic {
    /// From mole fractions x_i (any positive weights) and the total volume fraction φ ≥ 0.
    pub fn new(mass: Vec<f64>, sigma: Vec<f64>, x: &[f64], phi: f64, alpha: Vec<f64>) -> Self {
        let s = mass.len();
        let sum: f64 = x.iter().sum();
        let pi6 = std::f64::consts::PI / 6.0;
        let v_mean: f64 = (0..s).map(|i| x[i] / sum * pi6 * sigma[i].powi(3)).sum();
        // n = φ / (π⟨σ³⟩/6); in the dilute limit keep unit density with χ = 1.
        let n_tot = if phi > 0.0 { phi / v_mean } else { 1.0 };
        let n: Vec<f64> = x.iter().map(|xi| xi / sum * n_tot).collect();
        let chi = if phi > 0.0 {
            contact_values(&sigma, &n)
        } else {
            vec![1.0; s * s]
        };
        Kinetic {
            s,
            mass,
            sigma,
            n,
            alpha,
            chi,
            phi,
        }
    }

    pub fn sigma_ij(&self, i: usize, j: usize) -> f64 {
        0.5 * (self.sigma[i] + self.sigma[j])
    }

    /// w_ij = n_j χ_ij σ_ij².
    #[inline]
    pub fn weight(&self, i: usize, j: usize) -> f64 {
        self.n[j] * self.chi[i * self.s + j] * self.sigma_ij(i, j).powi(2)
    }

    /// Moments of the pair (i, j) at temperatures `t`.
    #[inline]
    pub fn pair_moments(&self, i: usize, j: usize, t: &[f64]) -> Moments {
        let a = self.mass[i] / (2.0 * t[i]);
        let b = self.mass[j] / (2.0 * t[j]);
        let mu = self.mass[j] / (self.mass[i] + self.mass[j]);
        moments(a, b, mu, self.alpha[i * self.s + j])
    }

    /// All pair moments, row-major s × s.
    pub fn all_moments(&self, t: &[f64]) -> Vec<Moments> {
        let s = self.s;
        (0..s * s).map(|k| self.pair_moments(k / s, k % s, t)).collect()
    }

    /// ζ_i at temperatures `t` and Sonine coefficients `c`.
    pub fn cooling_rates(&self, t: &[f64], c: &[f64], m: &[Moments]) -> Vec<f64> {
        let s = self.s;
        (0..s)
            .map(|i| {
                let a = self.mass[i] / (2.0 * t[i]);
                let sum: f64 = (0..s)
                    .map(|j| {
                        let mm = &m[i * s + j];
                        self.weight(i, j) * (mm.i2_0 + c[i] * mm.i2_ci + c[j] * mm.i2_cj)
                    })
                    .sum();
                -2.0 * a / 3.0 * sum
            })
            .collect()
    }

    /// Solve the linearised v⁴ balances for the c_i at temperatures `t`.
    pub fn sonine_coefficients(&self, t: &[f64], balance: Balance, m: &[Moments]) -> Option<Vec<f64>> {
        let s = self.s;
        let zero = vec![0.0; s];
        let zeta0 = self.cooling_rates(t, &zero, m);
        let mut a_mat = DMatrix::<f64>::zeros(s, s);
        let mut rhs = DVector::<f64>::zeros(s);
        for i in 0..s {
            let ai = self.mass[i] / (2.0 * t[i]);
            // 2(15/4)(2T/m)² = 30 (T/m)² = (15/2)/a²: the same prefactor for both balances.
            let k = 7.5 / (ai * ai);
            let mut r = k * zeta0[i];
            for j in 0..s {
                let w = self.weight(i, j);
                let mm = &m[i * s + j];
                r += w * mm.i4_0;
                a_mat[(i, i)] += w * mm.i4_ci;
                a_mat[(i, j)] += w * mm.i4_cj;
                // c-part of ζ_i: ∂ζ_i/∂c_i and ∂ζ_i/∂c_j.
                a_mat[(i, i)] += k * (-2.0 * ai / 3.0) * w * mm.i2_ci;
                a_mat[(i, j)] += k * (-2.0 * ai / 3.0) * w * mm.i2_cj;
            }
            if balance == Balance::Cooling {
                a_mat[(i, i)] += k * zeta0[i] * 0.5;
            }
            rhs[i] = -r;
        }
        let sol = a_mat.lu().solve(&rhs)?;
        let c: Vec<f64> = sol.iter().cloned().collect();
        c.iter().all(|v| v.is_finite()).then_some(c)
    }

    /// Enskog collision frequency per particle at mixture temperature `t` (equal species
    /// temperatures), averaged over species: ν_i = Σ_j 4 n_j χ_ij σ_ij² √(πT/(2m_ij)), m_ij the
    /// reduced mass; one component: 4nσ²χ√(πT/m). Sets time scales (kick rates, DSMC steps).
    pub fn collision_frequency(&self, t: f64) -> f64 {
        let n_tot: f64 = self.n.iter().sum();
        (0..self.s)
            .map(|i| {
                let nu: f64 = (0..self.s)
                    .map(|j| {
                        let (mi, mj) = (self.mass[i], self.mass[j]);
                        4.0 * self.weight(i, j) * (std::f64::consts::PI * t * (mi + mj) / (2.0 * mi * mj)).sqrt()
                    })
                    .sum();
                self.n[i] / n_tot * nu
            })
            .sum()
    }

    /// A positive collision-frequency scale of species i, Σ_j w_ij √(2T_i/m_i + 2T_j/m_j),
    /// used to make residuals dimensionless.
    pub fn frequency_scale(&self, i: usize, t: &[f64]) -> f64 {
        (0..self.s)
            .map(|j| self.weight(i, j) * (2.0 * t[i] / self.mass[i] + 2.0 * t[j] / self.mass[j]).sqrt())
            .sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn maxwellian_cooling_rate_is_the_gd99_closed_form() {
        // ζ_i = Σ_j (8√π/3) n_j χ_ij σ_ij² μ_ji (1+α_ij)(2T_i/m_i + 2T_j/m_j)^{1/2}
        //       × [1 − (μ_ji/2)(1+α_ij)(1 + m_i T_j/(m_j T_i))]   (enskog-sonine.md item 5)
        let k = Kinetic::new(
            vec![8.0, 1.0],
            vec![2.0, 1.0],
            &[0.3, 0.7],
            0.2,
            vec![0.7, 0.8, 0.8, 0.9],
        );
        let t = [2.5, 0.7];
        let z = k.cooling_rates(&t, &[0.0, 0.0], &k.all_moments(&t));
        for i in 0..2 {
            let mut g = 0.0;
            for j in 0..2 {
                let mu = k.mass[j] / (k.mass[i] + k.mass[j]);
                let al = k.alpha[i * 2 + j];
                let v = (2.0 * t[i] / k.mass[i] + 2.0 * t[j] / k.mass[j]).sqrt();
                g += 8.0 * PI.sqrt() / 3.0
                    * k.weight(i, j)
                    * mu
                    * (1.0 + al)
                    * v
                    * (1.0 - 0.5 * mu * (1.0 + al) * (1.0 + k.mass[i] * t[j] / (k.mass[j] * t[i])));
            }
            assert!((z[i] - g).abs() < 1e-12 * g.abs(), "{} vs {g}", z[i]);
        }
    }
}
