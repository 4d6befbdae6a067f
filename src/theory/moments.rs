//! Homogeneous Enskog collision moments of v² and v⁴, exact to first order in the Sonine
//! coefficients (shared/theory/enskog-sonine.md, item 5; derived from DHGD02 Eqs. 3.2a, 3.3,
//! 3.5b with the trial distribution 3.8).
//!
//! For the pair (i, j): ∫dv ψ J_ij = n_i n_j χ_ij σ_ij² I_ψ, with
//! I_ψ = (n_i n_j)⁻¹ ∫dv₁dv₂ f_i f_j ∫dσ̂ Θ(σ̂·g)(σ̂·g)[ψ(v₁') − ψ(v₁)],
//! v₁' = v₁ − μ_ji (1+α_ij)(σ̂·g)σ̂, and f_i of Eq. 3.8 with a_i = m_i/(2T_i).
//! Then I_ψ = I_0 + c_i I_ci + c_j I_cj. `tests/theory.rs` checks every coefficient against a
//! Monte Carlo evaluation of the definition.

#![allow(clippy::excessive_precision, clippy::neg_multiply, clippy::identity_op)]

const SQRT_PI: f64 = 1.772_453_850_905_516;

/// The six coefficients of the v² and v⁴ moments.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Moments {
    pub i2_0: f64,
    pub i2_ci: f64,
    pub i2_cj: f64,
    pub i4_0: f64,
    pub i4_ci: f64,
    pub i4_cj: f64,
}

/// Moments for a = a_i, b = a_j, mu = μ_ji = m_j/(m_i+m_j), alpha = α_ij.
#[allow(clippy::many_single_char_names)]
pub fn moments(a: f64, b: f64, mu: f64, alpha: f64) -> Moments {
    let apb = a + b;
    let (a2, a3) = (a * a, a * a * a);
    let (b2, b3) = (b * b, b * b * b);
    let (alpha2, alpha3) = (alpha * alpha, alpha * alpha * alpha);
    let (mu2, mu3) = (mu * mu, mu * mu * mu);
    let i2_0 =
        2.0 * SQRT_PI * mu * apb.sqrt() * (alpha + 1.0) * (a * alpha * mu + a * mu + alpha * b * mu + b * mu - 2.0 * b)
            / (a.powf(3.0 / 2.0) * b.powf(3.0 / 2.0));
    let i2_ci = (1.0 / 8.0)
        * SQRT_PI
        * b.sqrt()
        * mu
        * (alpha + 1.0)
        * (3.0 * a * alpha * mu + 3.0 * a * mu - 8.0 * a + 3.0 * alpha * b * mu + 3.0 * b * mu - 6.0 * b)
        / (a.powf(3.0 / 2.0) * apb.powf(3.0 / 2.0));
    let i2_cj = (1.0 / 8.0)
        * SQRT_PI
        * a.sqrt()
        * mu
        * (alpha + 1.0)
        * (3.0 * a * alpha * mu + 3.0 * a * mu + 3.0 * alpha * b * mu + 3.0 * b * mu + 2.0 * b)
        / (b.powf(3.0 / 2.0) * apb.powf(3.0 / 2.0));
    let i4_0 = 2.0
        * SQRT_PI
        * mu
        * (alpha + 1.0)
        * (a * alpha * mu + a * mu + alpha * b * mu + b * mu - 2.0 * b)
        * (2.0 * a2 * alpha2 * mu2
            + 4.0 * a2 * alpha * mu2
            + 2.0 * a2 * mu2
            + 4.0 * a * alpha2 * b * mu2
            + 8.0 * a * alpha * b * mu2
            - 4.0 * a * alpha * b * mu
            + 4.0 * a * b * mu2
            - 4.0 * a * b * mu
            + 5.0 * a * b
            + 2.0 * alpha2 * b2 * mu2
            + 4.0 * alpha * b2 * mu2
            - 4.0 * alpha * b2 * mu
            + 2.0 * b2 * mu2
            - 4.0 * b2 * mu
            + 6.0 * b2)
        / (a.powf(5.0 / 2.0) * b.powf(5.0 / 2.0) * apb.sqrt());
    let i4_ci = (1.0 / 8.0)
        * SQRT_PI
        * mu
        * (alpha + 1.0)
        * (30.0 * a3 * alpha3 * mu3 + 90.0 * a3 * alpha2 * mu3 - 96.0 * a3 * alpha2 * mu2 + 90.0 * a3 * alpha * mu3
            - 192.0 * a3 * alpha * mu2
            + 132.0 * a3 * alpha * mu
            + 30.0 * a3 * mu3
            - 96.0 * a3 * mu2
            + 132.0 * a3 * mu
            - 80.0 * a3
            + 90.0 * a2 * alpha3 * b * mu3
            + 270.0 * a2 * alpha2 * b * mu3
            - 312.0 * a2 * alpha2 * b * mu2
            + 270.0 * a2 * alpha * b * mu3
            - 624.0 * a2 * alpha * b * mu2
            + 483.0 * a2 * alpha * b * mu
            + 90.0 * a2 * b * mu3
            - 312.0 * a2 * b * mu2
            + 483.0 * a2 * b * mu
            - 368.0 * a2 * b
            + 90.0 * a * alpha3 * b2 * mu3
            + 270.0 * a * alpha2 * b2 * mu3
            - 336.0 * a * alpha2 * b2 * mu2
            + 270.0 * a * alpha * b2 * mu3
            - 672.0 * a * alpha * b2 * mu2
            + 561.0 * a * alpha * b2 * mu
            + 90.0 * a * b2 * mu3
            - 336.0 * a * b2 * mu2
            + 561.0 * a * b2 * mu
            - 462.0 * a * b2
            + 30.0 * alpha3 * b3 * mu3
            + 90.0 * alpha2 * b3 * mu3
            - 120.0 * alpha2 * b3 * mu2
            + 90.0 * alpha * b3 * mu3
            - 240.0 * alpha * b3 * mu2
            + 210.0 * alpha * b3 * mu
            + 30.0 * b3 * mu3
            - 120.0 * b3 * mu2
            + 210.0 * b3 * mu
            - 180.0 * b3)
        / (a.powf(5.0 / 2.0) * b.sqrt() * apb.powf(5.0 / 2.0));
    let i4_cj = (1.0 / 8.0)
        * SQRT_PI
        * mu
        * (alpha + 1.0)
        * (30.0 * a3 * alpha3 * mu3
            + 90.0 * a3 * alpha2 * mu3
            + 90.0 * a3 * alpha * mu3
            + 30.0 * a3 * mu3
            + 90.0 * a2 * alpha3 * b * mu3
            + 270.0 * a2 * alpha2 * b * mu3
            - 24.0 * a2 * alpha2 * b * mu2
            + 270.0 * a2 * alpha * b * mu3
            - 48.0 * a2 * alpha * b * mu2
            + 15.0 * a2 * alpha * b * mu
            + 90.0 * a2 * b * mu3
            - 24.0 * a2 * b * mu2
            + 15.0 * a2 * b * mu
            + 90.0 * a * alpha3 * b2 * mu3
            + 270.0 * a * alpha2 * b2 * mu3
            - 48.0 * a * alpha2 * b2 * mu2
            + 270.0 * a * alpha * b2 * mu3
            - 96.0 * a * alpha * b2 * mu2
            + 21.0 * a * alpha * b2 * mu
            + 90.0 * a * b2 * mu3
            - 48.0 * a * b2 * mu2
            + 21.0 * a * b2 * mu
            + 10.0 * a * b2
            + 30.0 * alpha3 * b3 * mu3
            + 90.0 * alpha2 * b3 * mu3
            - 24.0 * alpha2 * b3 * mu2
            + 90.0 * alpha * b3 * mu3
            - 48.0 * alpha * b3 * mu2
            + 6.0 * alpha * b3 * mu
            + 30.0 * b3 * mu3
            - 24.0 * b3 * mu2
            + 6.0 * b3 * mu
            + 4.0 * b3)
        / (a.sqrt() * b.powf(5.0 / 2.0) * apb.powf(5.0 / 2.0));
    Moments {
        i2_0,
        i2_ci,
        i2_cj,
        i4_0,
        i4_ci,
        i4_cj,
    }
}
