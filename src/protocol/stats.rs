//! Small statistics used by the measurement protocols.

/// Mean of a slice (NaN for an empty one).
pub fn mean(x: &[f64]) -> f64 {
    x.iter().sum::<f64>() / x.len() as f64
}

/// Sample standard deviation (n − 1 in the denominator); 0 for fewer than two values.
pub fn std_dev(x: &[f64]) -> f64 {
    if x.len() < 2 {
        return 0.0;
    }
    let m = mean(x);
    (x.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / (x.len() - 1) as f64).sqrt()
}

/// Standard error of the mean of a correlated series by block averaging
/// (Flyvbjerg and Petersen, J. Chem. Phys. 91, 461 (1989)): the naive standard error of the
/// block means is computed as blocks of 1, 2, 4, … samples are formed, and the largest value
/// over the levels that keep at least 16 blocks is returned. If the series is shorter than
/// ~16 correlation times the plateau is not reached and the estimate is too small: runs must be
/// long compared with the correlation time of what they measure.
pub fn block_sem(x: &[f64]) -> f64 {
    if x.len() < 2 {
        return f64::NAN;
    }
    let mut data = x.to_vec();
    let mut best = naive_sem(&data);
    while data.len() >= 32 {
        data = data.chunks_exact(2).map(|c| 0.5 * (c[0] + c[1])).collect();
        best = best.max(naive_sem(&data));
    }
    best
}

fn naive_sem(x: &[f64]) -> f64 {
    std_dev(x) / (x.len() as f64).sqrt()
}

/// Least-squares line y = a + b x: returns (a, b).
pub fn linear_fit(x: &[f64], y: &[f64]) -> (f64, f64) {
    let mx = mean(x);
    let my = mean(y);
    let mut sxy = 0.0;
    let mut sxx = 0.0;
    for (xi, yi) in x.iter().zip(y) {
        sxy += (xi - mx) * (yi - my);
        sxx += (xi - mx) * (xi - mx);
    }
    let b = sxy / sxx;
    (my - b * mx, b)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_distr::{Distribution, StandardNormal};

    #[test]
    fn fit_recovers_a_line() {
        let x: Vec<f64> = (0..10).map(|i| i as f64).collect();
        let y: Vec<f64> = x.iter().map(|v| 2.0 - 0.5 * v).collect();
        let (a, b) = linear_fit(&x, &y);
        assert!((a - 2.0).abs() < 1e-12 && (b + 0.5).abs() < 1e-12);
    }

    #[test]
    fn block_sem_sees_correlation() {
        // AR(1) with coefficient ρ = 0.9: the true SEM is larger than the naive one by
        // √((1+ρ)/(1−ρ)) ≈ 4.36. Block averaging must recover most of that factor.
        let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(1);
        let rho: f64 = 0.9;
        let mut x = vec![0.0; 1 << 16];
        for i in 1..x.len() {
            let z: f64 = StandardNormal.sample(&mut rng);
            x[i] = rho * x[i - 1] + z;
        }
        let ratio = block_sem(&x) / naive_sem(&x);
        let expect = ((1.0 + rho) / (1.0 - rho)).sqrt();
        assert!(
            ratio > 0.8 * expect && ratio < 1.3 * expect,
            "ratio {ratio}, expected {expect}"
        );
    }
}
