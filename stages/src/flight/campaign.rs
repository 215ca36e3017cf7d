//! Many flights in one answer: does the drone's σ in a dimension differ between the levels of
//! a condition (height, yaw, wind, firmware…), the other conditions allowed for?
//!
//! Each flight gives, per dimension, the drone's log σ with its standard error ([`LogSigma`]):
//! the deviation's variance s² less the camera's mean variance c², over the flight's
//! effective samples (its autocorrelation allowed for, as the verdict counts them) and its
//! kurtosis (a drone's error has heavier tails than a Gaussian's, and the variance of s²
//! grows with them). Logs, because a condition scales an estimator's error: its effects add
//! on the log scale, and log s² is near-Gaussian long before s² is.
//!
//! The flights' log σ are then fitted by weighted least squares to a main-effects model,
//! log σ = μ + Σ_conditions α(level), one coefficient per level but the first ([`fit`]); each
//! condition's Wald χ² tests its α = 0 with (levels − 1) degrees of freedom. The residual χ²
//! says whether the flights differ by more than their intervals and the conditions explain.

use nalgebra::{DMatrix, DVector};

use crate::flight::verdict::effective_samples;
use crate::maths::probability::chi2_sf;

/// Below this the drone's variance is within two of its standard errors of zero: its σ is not
/// resolved above the camera's, and its log is no longer near-Gaussian.
const RESOLVED_Z: f64 = 2.0;

/// One flight's drone σ in one dimension, on the log scale.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LogSigma {
    /// ln σ_drone.
    pub y: f64,
    /// Its standard error.
    pub se: f64,
    pub effective_samples: f64,
}

/// Why a flight's dimension is left out of the tests.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Unresolved {
    TooFewSamples,
    /// The drone's variance is less than two of its standard errors above zero.
    BelowCamera,
}

impl LogSigma {
    /// From the deviations of one dimension in time order and the camera's per-sample σ.
    pub fn of(deviation: &[f64], camera_sigma: &[f64]) -> Result<LogSigma, Unresolved> {
        let n = deviation.len();
        if n < 10 || camera_sigma.len() != n {
            return Err(Unresolved::TooFewSamples);
        }
        let mean = deviation.iter().sum::<f64>() / n as f64;
        let s2 = deviation.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
        let m4 = deviation.iter().map(|v| (v - mean).powi(4)).sum::<f64>() / n as f64;
        let c2 = camera_sigma.iter().map(|s| s * s).sum::<f64>() / n as f64;
        let n_eff = effective_samples(deviation);
        // Var(s²) = (μ₄ − σ⁴)/n for independent samples (2σ⁴/n for a Gaussian); the
        // autocorrelation makes it n_eff.
        let var_s2 = (m4 - s2 * s2).max(0.0) / n_eff;
        let v = s2 - c2;
        if !(v > RESOLVED_Z * var_s2.sqrt()) {
            return Err(Unresolved::BelowCamera);
        }
        Ok(LogSigma { y: 0.5 * v.ln(), se: 0.5 * var_s2.sqrt() / v, effective_samples: n_eff })
    }
}

/// The flights' levels: `levels[c]` are condition c's level names, and `of[i][c]` the index
/// into them of flight i's level.
#[derive(Debug, Clone)]
pub struct Design {
    pub conditions: Vec<String>,
    pub levels: Vec<Vec<String>>,
    pub of: Vec<Vec<usize>>,
}

/// One condition's test in one dimension.
#[derive(Debug, Clone)]
pub struct Effect {
    pub chi2: f64,
    pub df: usize,
    pub p: f64,
    /// Per level: the drone's σ with the other conditions at the mean of their levels (a
    /// least-squares mean), its 95 % interval, and the effective samples of its flights.
    pub sigma: Vec<f64>,
    pub sigma_ci95: Vec<[f64; 2]>,
    pub effective_samples: Vec<f64>,
    /// The largest level's σ over the smallest's, with its 95 % interval, and the two levels.
    pub ratio: f64,
    pub ratio_ci95: [f64; 2],
    pub ratio_levels: [usize; 2],
}

/// The fit over every flight in one dimension.
#[derive(Debug, Clone)]
pub struct Fit {
    pub effects: Vec<Effect>,
    /// Σ ((y − ŷ)/se)² over the flights, its degrees of freedom (flights − coefficients) and p;
    /// None with no degree of freedom left.
    pub residual: Option<(f64, usize, f64)>,
}

/// The main-effects fit of `flights` (one per row of `design.of`) in one dimension, each
/// condition with at least two levels. Refused when the conditions vary together so that
/// their effects cannot be told apart, or when there are more coefficients than flights.
pub fn fit(design: &Design, flights: &[LogSigma]) -> Result<Fit, String> {
    let n = flights.len();
    let columns = columns(design);
    let p = 1 + columns.iter().map(Vec::len).sum::<usize>();
    if n < p {
        return Err(format!("{n} flights for {p} coefficients (one, and one per level past each condition's first)"));
    }
    let mut x = DMatrix::<f64>::zeros(n, p);
    let mut y = DVector::<f64>::zeros(n);
    for (i, f) in flights.iter().enumerate() {
        let w = 1.0 / f.se;
        x[(i, 0)] = w;
        for (c, cols) in columns.iter().enumerate() {
            let level = design.of[i][c];
            if level > 0 {
                x[(i, cols[level - 1])] = w;
            }
        }
        y[i] = f.y * w;
    }
    let normal = x.transpose() * &x;
    // Where two columns are the same, the second's pivot is the root of a rounding error,
    // about √ε ≈ 1e-8 of the scale (or the factorisation fails): the threshold is above it.
    let cov = normal
        .clone()
        .cholesky()
        .filter(|ch| ch.l().diagonal().iter().all(|d| *d > 1e-6 * normal.diagonal().max().sqrt()))
        .ok_or("the conditions vary together across the flights, so that their effects cannot be told apart")?
        .inverse();
    let beta = &cov * x.transpose() * &y;
    let resid = &y - &x * &beta;
    let residual = (n > p).then(|| {
        let chi2 = resid.norm_squared();
        (chi2, n - p, chi2_sf(chi2, (n - p) as f64))
    });
    let effects = (0..design.conditions.len()).map(|c| effect(design, flights, &columns, c, &beta, &cov)).collect();
    Ok(Fit { effects, residual })
}

/// The coefficient columns of each condition's levels past its first.
fn columns(design: &Design) -> Vec<Vec<usize>> {
    let mut next = 1;
    design
        .levels
        .iter()
        .map(|l| {
            let cols: Vec<usize> = (next..next + l.len() - 1).collect();
            next += l.len() - 1;
            cols
        })
        .collect()
}

fn effect(
    design: &Design,
    flights: &[LogSigma],
    columns: &[Vec<usize>],
    c: usize,
    beta: &DVector<f64>,
    cov: &DMatrix<f64>,
) -> Effect {
    let cols = &columns[c];
    let b = DVector::from_iterator(cols.len(), cols.iter().map(|&k| beta[k]));
    let sub = DMatrix::from_fn(cols.len(), cols.len(), |i, j| cov[(cols[i], cols[j])]);
    let chi2 = sub.clone().try_inverse().map_or(f64::NAN, |inv| (b.transpose() * inv * &b)[0]);
    let df = cols.len();
    // The least-squares mean of level l: intercept, this level's α, and every other
    // condition's α averaged over its levels (its first level's α being 0).
    let weights = |l: usize| {
        let mut a = DVector::<f64>::zeros(beta.len());
        a[0] = 1.0;
        if l > 0 {
            a[cols[l - 1]] = 1.0;
        }
        for (other, oc) in columns.iter().enumerate().filter(|(o, _)| *o != c) {
            for &k in oc {
                a[k] = 1.0 / design.levels[other].len() as f64;
            }
        }
        a
    };
    let z = 1.959_963_984_540_054;
    let levels = design.levels[c].len();
    let (mut sigma, mut ci, mut n_eff) = (Vec::new(), Vec::new(), Vec::new());
    let mut means = Vec::new();
    for l in 0..levels {
        let a = weights(l);
        let (m, se) = ((a.transpose() * beta)[0], (a.transpose() * cov * &a)[0].max(0.0).sqrt());
        means.push(m);
        sigma.push(m.exp());
        ci.push([(m - z * se).exp(), (m + z * se).exp()]);
        n_eff.push(flights.iter().zip(&design.of).filter(|(_, of)| of[c] == l).map(|(f, _)| f.effective_samples).sum());
    }
    let (lo, hi) = extremes(&means);
    let d = weights(hi) - weights(lo);
    let (diff, se) = ((d.transpose() * beta)[0], (d.transpose() * cov * &d)[0].max(0.0).sqrt());
    Effect {
        chi2,
        df,
        p: chi2_sf(chi2, df as f64),
        sigma,
        sigma_ci95: ci,
        effective_samples: n_eff,
        ratio: diff.exp(),
        ratio_ci95: [(diff - z * se).exp(), (diff + z * se).exp()],
        ratio_levels: [hi, lo],
    }
}

/// The indices of the smallest and the largest value.
fn extremes(v: &[f64]) -> (usize, usize) {
    let by = |a: &(usize, &f64), b: &(usize, &f64)| a.1.total_cmp(b.1);
    let lo = v.iter().enumerate().min_by(by).map_or(0, |(i, _)| i);
    let hi = v.iter().enumerate().max_by(by).map_or(0, |(i, _)| i);
    (lo, hi)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::maths::rng::Rng;
    use crate::study::stats::normal_sf;

    fn design(of: &[&[usize]], levels: &[usize]) -> Design {
        Design {
            conditions: (0..levels.len()).map(|c| format!("c{c}")).collect(),
            levels: levels.iter().map(|&l| (0..l).map(|k| format!("l{k}")).collect()).collect(),
            of: of.iter().map(|r| r.to_vec()).collect(),
        }
    }

    fn ls(y: f64, se: f64) -> LogSigma {
        LogSigma { y, se, effective_samples: 100.0 }
    }

    /// One condition of two levels is the z test by hand: each level's inverse-variance mean,
    /// z = (ȳ₂ − ȳ₁)/√(v₁ + v₂), χ² = z², p = 2·Φ(−|z|); the ratio e^(ȳ₂ − ȳ₁).
    #[test]
    fn two_levels_are_the_z_test() {
        let f = [ls(0.0, 0.1), ls(0.1, 0.2), ls(0.5, 0.1), ls(0.3, 0.3)];
        let d = design(&[&[0], &[0], &[1], &[1]], &[2]);
        let pooled = |a: &[LogSigma]| {
            let w: f64 = a.iter().map(|f| f.se.powi(-2)).sum();
            (a.iter().map(|f| f.y * f.se.powi(-2)).sum::<f64>() / w, 1.0 / w)
        };
        let ((m1, v1), (m2, v2)) = (pooled(&f[..2]), pooled(&f[2..]));
        let z = (m2 - m1) / (v1 + v2).sqrt();
        let fit = fit(&d, &f).unwrap();
        let e = &fit.effects[0];
        assert!((e.chi2 - z * z).abs() < 1e-9, "{} against {}", e.chi2, z * z);
        assert!((e.p - 2.0 * normal_sf(z.abs())).abs() < 1e-9);
        assert!((e.ratio - (m2 - m1).exp()).abs() < 1e-9);
        assert_eq!(e.ratio_levels, [1, 0]);
        assert!((e.sigma[0] - m1.exp()).abs() < 1e-9 && (e.sigma[1] - m2.exp()).abs() < 1e-9);
        // The residual: each level's flights about their own mean.
        let r: f64 = f[..2].iter().map(|x| ((x.y - m1) / x.se).powi(2)).sum::<f64>()
            + f[2..].iter().map(|x| ((x.y - m2) / x.se).powi(2)).sum::<f64>();
        assert!((fit.residual.unwrap().0 - r).abs() < 1e-9);
    }

    /// Two crossed conditions whose effects add on the log scale are recovered exactly, each
    /// from flights that also differ in the other.
    #[test]
    fn crossed_effects_are_told_apart() {
        let truth = |h: usize, y: usize| 0.2 * h as f64 + [0.0, 0.0, 0.7][y];
        let of: Vec<[usize; 2]> = (0..2).flat_map(|h| (0..3).map(move |y| [h, y])).collect();
        let f: Vec<LogSigma> = of.iter().map(|o| ls(truth(o[0], o[1]), 0.05)).collect();
        let d = design(&of.iter().map(|o| &o[..]).collect::<Vec<_>>(), &[2, 3]);
        let fit = fit(&d, &f).unwrap();
        assert!((fit.effects[0].ratio.ln() - 0.2).abs() < 1e-9);
        assert!((fit.effects[1].ratio.ln() - 0.7).abs() < 1e-9);
        assert_eq!(fit.effects[1].ratio_levels[0], 2);
        assert!(fit.residual.unwrap().0 < 1e-18);
    }

    #[test]
    fn conditions_that_vary_together_are_refused() {
        let d = design(&[&[0, 0], &[0, 0], &[1, 1], &[1, 1]], &[2, 2]);
        let f = [ls(0.0, 0.1), ls(0.1, 0.1), ls(0.5, 0.1), ls(0.3, 0.1)];
        assert!(fit(&d, &f).unwrap_err().contains("cannot be told apart"));
        // Whatever the flights' weights: with some, the rounding left a pivot of 1e-8 that a
        // threshold of 1e-9 let through, and the campaign test's confounded conditions were
        // fitted as if they could be told apart.
        for k in 0..200 {
            let se = |i: usize| 0.02 + 0.1 * (((k * 7 + i * 13) % 17) as f64 / 17.0);
            let f: Vec<LogSigma> = (0..4).map(|i| ls(0.1 * i as f64, se(i))).collect();
            assert!(fit(&d, &f).is_err_and(|e| e.contains("cannot be told apart")), "weights {k}");
        }
        let d = design(&[&[0], &[1]], &[3]);
        assert!(fit(&d, &f[..2]).is_err());
    }

    /// Under no effect the p values are uniform: over 4000 generated campaigns of six flights
    /// (two conditions crossed, se from 0.03 to 0.12), 5 % ± 1.1 % (three binomial σ) fall
    /// below 0.05, per condition.
    #[test]
    fn without_an_effect_one_in_twenty_is_below_0_05() {
        let of: Vec<[usize; 2]> = (0..2).flat_map(|h| (0..3).map(move |y| [h, y])).collect();
        let d = design(&of.iter().map(|o| &o[..]).collect::<Vec<_>>(), &[2, 3]);
        let mut below = [0usize; 2];
        let runs = 4000;
        for r in 0..runs {
            let mut rng = Rng::new(11, r);
            let f: Vec<LogSigma> = (0..6)
                .map(|i| {
                    let se = 0.03 + 0.018 * i as f64;
                    ls(-1.9 + se * rng.normal(), se)
                })
                .collect();
            let fit = fit(&d, &f).unwrap();
            for c in 0..2 {
                below[c] += (fit.effects[c].p < 0.05) as usize;
            }
        }
        for c in 0..2 {
            let share = below[c] as f64 / runs as f64;
            assert!((share - 0.05).abs() < 0.011, "condition {c}: {share} below 0.05");
        }
    }

    /// A flight's log σ against a generator: white Gaussian deviations of σ 0.15 over a camera
    /// of σ 0.01 give ln √(0.15² − 0.01²) within three standard errors, the standard error
    /// within 10 % of 1/√(2n) (s2 of the drone dominates); deviations at the camera's level
    /// are not resolved.
    #[test]
    fn a_flight_s_log_sigma_and_its_error() {
        let mut rng = Rng::new(5, 0);
        let n = 2000;
        let x: Vec<f64> = (0..n).map(|_| 0.15 * rng.normal()).collect();
        let cam = vec![0.01; n];
        let s = LogSigma::of(&x, &cam).unwrap();
        let want = 0.5 * (0.15f64.powi(2) - 0.0001).ln();
        assert!((s.y - want).abs() < 3.0 * s.se, "{} against {want} (se {})", s.y, s.se);
        let expected = (2.0 * n as f64).sqrt().recip() * 0.0225 / (0.0225 - 0.0001);
        assert!((s.se / expected - 1.0).abs() < 0.1, "{} against {expected}", s.se);
        let quiet: Vec<f64> = (0..n).map(|_| 0.0101 * rng.normal()).collect();
        assert_eq!(LogSigma::of(&quiet, &cam), Err(Unresolved::BelowCamera));
    }
}
