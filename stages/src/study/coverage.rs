//! How well a σ describes errors it was not fitted to: the share of errors inside ±2σ, how
//! wide σ is against the errors' own size, and the Gaussian negative log-likelihood. Every
//! error measured against motion capture holds the reference's noise too, so each of these
//! reads e against N(0, σ² + σ_ref²): σ is the camera's part alone.

use super::sample::Sample;

/// The share of a normal variable within ±2σ: erf(√2).
pub const TWO_SIGMA_SHARE: f64 = 0.954_499_736_103_642;

/// The scale c that makes |e_i| ≤ 2·√(c²·s_i² + r_i²) hold for `TWO_SIGMA_SHARE` of the
/// samples, no smaller than the median of `floor_i / s_i` (the camera's σ cannot be below
/// what its own pixel noise gives). Exact: sample i is covered once c ≥ c_i =
/// √(max(0, e_i²/4 − r_i²)) / s_i, so c is the quantile of the c_i.
pub fn calibrate_scale(e: &[f64], s: &[f64], r: &[f64], floor: &[f64]) -> f64 {
    let mut need: Vec<f64> =
        e.iter().zip(s).zip(r).map(|((e, s), r)| (e * e / 4.0 - r * r).max(0.0).sqrt() / s).collect();
    let mut lowest: Vec<f64> = floor.iter().zip(s).map(|(f, s)| f / s).collect();
    if need.is_empty() {
        return 1.0;
    }
    need.sort_by(f64::total_cmp);
    lowest.sort_by(f64::total_cmp);
    let k = ((TWO_SIGMA_SHARE * need.len() as f64).ceil() as usize).clamp(1, need.len()) - 1;
    need[k].max(lowest.get(lowest.len() / 2).copied().unwrap_or(0.0)).max(1e-12)
}

/// A σ judged on samples, per dimension (m or deg).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Judged {
    pub samples: usize,
    /// Share of errors inside ±2·√(σ² + σ_ref²).
    pub coverage: [f64; 6],
    /// The mean σ, and the camera's RMS error: √(mean e² − mean σ_ref²).
    pub mean_sigma: [f64; 6],
    pub rms_error: [f64; 6],
    /// Mean negative log-likelihood of the errors under N(0, σ² + σ_ref²) (lower is better).
    pub nll: [f64; 6],
}

impl Judged {
    pub fn of(samples: &[Sample], sigma: &[[f64; 6]]) -> Judged {
        let n = samples.len().max(1) as f64;
        let mut j = Judged { samples: samples.len(), ..Default::default() };
        for d in 0..6 {
            let (mut inside, mut sum_s, mut e2, mut r2, mut nll) = (0usize, 0.0, 0.0, 0.0, 0.0);
            for (x, s) in samples.iter().zip(sigma) {
                let v = s[d] * s[d] + x.ref_sigma[d] * x.ref_sigma[d];
                inside += (x.err[d].abs() <= 2.0 * v.sqrt()) as usize;
                sum_s += s[d];
                e2 += x.err[d] * x.err[d];
                r2 += x.ref_sigma[d] * x.ref_sigma[d];
                nll += 0.5 * (std::f64::consts::TAU * v).ln() + x.err[d] * x.err[d] / (2.0 * v);
            }
            j.coverage[d] = inside as f64 / n;
            j.mean_sigma[d] = sum_s / n;
            j.rms_error[d] = ((e2 - r2) / n).max(0.0).sqrt();
            j.nll[d] = nll / n;
        }
        j
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::maths::rng::Rng;

    /// Errors N(0, (2·s)² + r²) with r the reference's noise: the calibrated scale is 2
    /// within sampling error (5000 samples: the 95.4 % quantile is known to about ±3 %), and
    /// the band it gives holds 95.4 % of the errors.
    #[test]
    fn the_scale_recovers_the_true_factor_with_reference_noise_taken_out() {
        let mut rng = Rng::new(3, 0);
        let (mut e, mut s, mut r) = (Vec::new(), Vec::new(), Vec::new());
        for _ in 0..5000 {
            let si = 0.5 + rng.uniform();
            let ri = 0.8 * si;
            e.push(((2.0 * si).powi(2) + ri * ri).sqrt() * rng.normal());
            s.push(si);
            r.push(ri);
        }
        let c = calibrate_scale(&e, &s, &r, &vec![0.0; e.len()]);
        assert!((c / 2.0 - 1.0).abs() < 0.05, "scale {c}");
        let inside =
            e.iter().zip(&s).zip(&r).filter(|((e, s), r)| e.abs() <= 2.0 * ((c * *s).powi(2) + *r * *r).sqrt()).count();
        assert!((inside as f64 / e.len() as f64 - TWO_SIGMA_SHARE).abs() < 1e-3);
        // A floor above what the errors need wins: the camera is never sharper than its pixels.
        let floored = calibrate_scale(&e, &s, &r, &vec![5.0; e.len()]);
        assert_eq!(floored, median(&s.iter().map(|s| 5.0 / s).collect::<Vec<_>>()));
    }

    fn median(v: &[f64]) -> f64 {
        let mut v = v.to_vec();
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    }
}
