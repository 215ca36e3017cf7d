//! Error statistics: per-dimension mean and σ, the covariance, a normality check, and the
//! χ² distribution the normality and uniformity checks need (from statrs).

use statrs::distribution::{Continuous, ContinuousCDF, Normal};

/// What a set of N-dimensional error samples looks like.
#[derive(Debug, Clone, PartialEq)]
pub struct Summary<const N: usize> {
    pub samples: usize,
    pub mean: [f64; N],
    /// Sample standard deviation (n − 1).
    pub std: [f64; N],
    pub covariance: [[f64; N]; N],
    /// Jarque–Bera p-value per dimension: small means "not normal" (below 0.05, reject).
    pub normality_p: [f64; N],
}

/// The value at quantile `q` of ascending `sorted`: the element floor(n·q), the last for q
/// near 1; 0 for no values.
pub fn quantile_of_sorted(sorted: &[f64], q: f64) -> f64 {
    let k = ((sorted.len() as f64 * q) as usize).min(sorted.len().saturating_sub(1));
    sorted.get(k).copied().unwrap_or(0.0)
}

pub fn summarise<const N: usize>(rows: &[[f64; N]]) -> Summary<N> {
    let n = rows.len() as f64;
    let mut mean = [0.0; N];
    for r in rows {
        for d in 0..N {
            mean[d] += r[d] / n;
        }
    }
    let mut covariance = [[0.0; N]; N];
    for r in rows {
        for i in 0..N {
            for j in 0..N {
                covariance[i][j] += (r[i] - mean[i]) * (r[j] - mean[j]) / (n - 1.0).max(1.0);
            }
        }
    }
    let std = std::array::from_fn(|d| covariance[d][d].sqrt());
    let normality_p = std::array::from_fn(|d| jarque_bera_p(&rows.iter().map(|r| r[d]).collect::<Vec<_>>()));
    Summary { samples: rows.len(), mean, std, covariance, normality_p }
}

/// The Jarque–Bera test of normality from sample skewness S and kurtosis K:
/// JB = n/6·(S² + (K − 3)²/4), χ² with 2 degrees of freedom under normality.
pub fn jarque_bera_p(x: &[f64]) -> f64 {
    let n = x.len() as f64;
    if x.len() < 8 {
        return f64::NAN;
    }
    let m = x.iter().sum::<f64>() / n;
    let moment = |k: i32| x.iter().map(|v| (v - m).powi(k)).sum::<f64>() / n;
    let m2 = moment(2);
    if m2 <= 0.0 {
        return f64::NAN;
    }
    let s = moment(3) / m2.powf(1.5);
    let k = moment(4) / (m2 * m2);
    chi2_sf(n / 6.0 * (s * s + (k - 3.0).powi(2) / 4.0), 2.0)
}

pub use crate::maths::probability::chi2_sf;

/// χ² goodness of fit of counts against equal expected counts: the p-value, with
/// bins − 1 degrees of freedom.
pub fn uniformity_p(counts: &[usize]) -> f64 {
    let n: usize = counts.iter().sum();
    if counts.len() < 2 || n == 0 {
        return f64::NAN;
    }
    let e = n as f64 / counts.len() as f64;
    let chi2: f64 = counts.iter().map(|&c| (c as f64 - e).powi(2) / e).sum();
    chi2_sf(chi2, (counts.len() - 1) as f64)
}

pub fn normal_pdf(x: f64, mean: f64, std: f64) -> f64 {
    Normal::new(mean, std).map_or(f64::NAN, |n| n.pdf(x))
}

/// P(Z > z) of a standard normal Z.
pub fn normal_sf(z: f64) -> f64 {
    Normal::new(0.0, 1.0).map_or(f64::NAN, |n| n.sf(z))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Against tabulated values (scipy.stats.chi2.sf): χ²₂(5.991) = 0.05, χ²₉(8.343) = 0.5,
    /// χ²₉(16.919) = 0.05, χ²₁(3.841) = 0.05, χ²₃₀(50.892) = 0.01, to 1e-4.
    #[test]
    fn chi_square_tail_matches_tables() {
        for (x, k, p) in
            [(5.991, 2.0, 0.05), (8.343, 9.0, 0.5), (16.919, 9.0, 0.05), (3.841, 1.0, 0.05), (50.892, 30.0, 0.01)]
        {
            assert!((chi2_sf(x, k) - p).abs() < 1e-4, "χ²_{k}({x}) = {} against {p}", chi2_sf(x, k));
        }
    }

    /// Normal samples pass Jarque–Bera (p > 0.05); uniform ones (kurtosis 1.8) fail
    /// (p < 1e-6 at n = 2000); the mean and σ of N(1, 2²) come back within 4 standard errors.
    #[test]
    fn normality_and_moments() {
        let mut rng = crate::maths::rng::Rng::new(11, 0);
        let normal: Vec<[f64; 2]> = (0..2000).map(|_| [1.0 + 2.0 * rng.normal(), rng.uniform()]).collect();
        let s = summarise(&normal);
        assert!(s.normality_p[0] > 0.05 && s.normality_p[1] < 1e-6, "{:?}", s.normality_p);
        assert!(
            (s.mean[0] - 1.0).abs() < 4.0 * 2.0 / 2000f64.sqrt() && (s.std[0] - 2.0).abs() < 4.0 * 2.0 / 4000f64.sqrt()
        );
        assert!((s.covariance[1][1] - 1.0 / 12.0).abs() < 0.01);
    }
}
