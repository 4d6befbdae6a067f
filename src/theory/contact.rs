//! Pair correlation functions at contact χ_ij (DHGD02 Eq. 3.4a; the Boublík–Mansoori–
//! Carnahan–Starling–Leland / Grundke–Henderson / Lee–Levesque form):
//! χ_ij = 1/(1−φ) + (3/2) ξ/(1−φ)² · σ_iσ_j/σ_ij + (1/2) ξ²/(1−φ)³ · (σ_iσ_j/σ_ij)²,
//! ξ = π Σ_k n_k σ_k² / 6. For one component it is Carnahan–Starling, χ = (1−φ/2)/(1−φ)³.

/// χ_ij for diameters `sigma` and number densities `n`, row-major s × s.
pub fn contact_values(sigma: &[f64], n: &[f64]) -> Vec<f64> {
    let s = sigma.len();
    let pi6 = std::f64::consts::PI / 6.0;
    let phi: f64 = (0..s).map(|k| pi6 * n[k] * sigma[k].powi(3)).sum();
    let xi: f64 = (0..s).map(|k| pi6 * n[k] * sigma[k].powi(2)).sum();
    let mut chi = vec![0.0; s * s];
    for i in 0..s {
        for j in 0..s {
            let sij = 0.5 * (sigma[i] + sigma[j]);
            let r = sigma[i] * sigma[j] / sij;
            chi[i * s + j] =
                1.0 / (1.0 - phi) + 1.5 * xi * r / (1.0 - phi).powi(2) + 0.5 * (xi * r).powi(2) / (1.0 - phi).powi(3);
        }
    }
    chi
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_component_is_carnahan_starling() {
        for phi in [0.05, 0.2, 0.45] {
            let n = phi * 6.0 / std::f64::consts::PI;
            let chi = contact_values(&[1.0], &[n])[0];
            let cs = (1.0 - phi / 2.0) / (1.0 - phi).powi(3);
            assert!((chi - cs).abs() < 1e-12 * cs);
        }
    }
}
