//! Which system knows the pose better, and how sure that is. The deviation between the
//! drone's estimate and the camera holds both systems' errors, σ_dev² = σ_drone² + σ_cam²,
//! so the drone's own σ is √max(0, σ_dev² − σ_cam²), with σ_cam² the mean of the camera's
//! per-sample variances. Its 95 % interval comes from the χ² interval of σ_dev² with an
//! effective number of samples: a slowly wandering estimator error (an EKF's bias drifting
//! over seconds) makes neighbouring deviations nearly the same sample. For a Gaussian
//! series the sample variance has Var(s²) ≈ 2σ⁴/n · (1 + 2 Σ ρ_k²), so
//! n_eff = n / (1 + 2 Σ ρ_k²), the sum over lags until the autocorrelation ρ_k first falls
//! to zero.

use statrs::distribution::{ChiSquared, ContinuousCDF};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Verdict {
    pub drone_sigma: [f64; 6],
    pub drone_sigma_ci95: [[f64; 2]; 6],
    pub camera_sigma: [f64; 6],
    pub effective_samples: [f64; 6],
    pub more_accurate: [&'static str; 6],
}

/// The autocorrelation-corrected number of samples for a variance estimate of `x` (in time order).
pub fn effective_samples(x: &[f64]) -> f64 {
    let n = x.len();
    if n < 3 {
        return n as f64;
    }
    let sum: f64 = positive_autocorrelations(x).map(|rho| rho * rho).sum();
    (n as f64 / (1.0 + 2.0 * sum)).clamp(2.0, n as f64)
}

/// The autocorrelation ρ_k of `x` (in time order) at lags k = 1, 2, … until it first falls
/// to zero or below, and at most to half the series; nothing if `x` does not vary.
pub fn positive_autocorrelations(x: &[f64]) -> impl Iterator<Item = f64> + '_ {
    let n = x.len();
    let m = x.iter().sum::<f64>() / n.max(1) as f64;
    let c0 = x.iter().map(|v| (v - m).powi(2)).sum::<f64>();
    (1..n / 2)
        .take_while(move |_| c0 > 0.0)
        .map(move |k| x[..n - k].iter().zip(&x[k..]).map(|(a, b)| (a - m) * (b - m)).sum::<f64>() / c0)
        .take_while(|rho| *rho > 0.0)
}

/// The verdict from the deviations (time order, per sample x, y, z, roll, pitch, yaw) and the
/// camera's per-sample σ in the same units.
pub fn verdict(deviations: &[[f64; 6]], camera_sigma: &[[f64; 6]]) -> Verdict {
    let n = deviations.len();
    let mut v = Verdict::undecided();
    if n < 3 {
        return v;
    }
    for d in 0..6 {
        let x: Vec<f64> = deviations.iter().map(|r| r[d]).collect();
        let m = x.iter().sum::<f64>() / n as f64;
        let s2 = x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (n - 1) as f64;
        let c2 = camera_sigma.iter().map(|s| s[d] * s[d]).sum::<f64>() / camera_sigma.len().max(1) as f64;
        judge(&mut v, d, s2, c2, effective_samples(&x));
    }
    v
}

/// Dimension `d` of the verdict from the deviation's variance `s2` over `n_eff` effective
/// samples and the camera's mean variance `c2`.
pub fn judge(v: &mut Verdict, d: usize, s2: f64, c2: f64, n_eff: f64) {
    let nu = (n_eff - 1.0).max(1.0);
    let chi = ChiSquared::new(nu).expect("positive degrees of freedom");
    let (lo, hi) = (nu * s2 / chi.inverse_cdf(0.975), nu * s2 / chi.inverse_cdf(0.025));
    let drone = |var: f64| (var - c2).max(0.0).sqrt();
    v.drone_sigma[d] = drone(s2);
    v.drone_sigma_ci95[d] = [drone(lo), drone(hi)];
    v.camera_sigma[d] = c2.sqrt();
    v.effective_samples[d] = n_eff;
    v.more_accurate[d] = if v.drone_sigma_ci95[d][0] > v.camera_sigma[d] {
        "camera"
    } else if v.drone_sigma_ci95[d][1] < v.camera_sigma[d] {
        "drone"
    } else {
        "undecided"
    };
}

impl Verdict {
    pub fn undecided() -> Verdict {
        Verdict {
            drone_sigma: [0.0; 6],
            drone_sigma_ci95: [[0.0; 2]; 6],
            camera_sigma: [0.0; 6],
            effective_samples: [0.0; 6],
            more_accurate: ["undecided"; 6],
        }
    }

    /// The verdict while a flight goes on, from the running statistics and the share of
    /// effective samples in a recent stretch of the deviations (`share`, per dimension):
    /// that share is a property of the estimator's error, not of the stretch's length, as
    /// long as the stretch is much longer than its correlation time. Costs no pass over the flight.
    pub fn live(n: u64, std: &[f64; 6], camera_sigma: &[f64; 6], share: &[f64; 6]) -> Verdict {
        let mut v = Verdict::undecided();
        if n < 3 {
            return v;
        }
        for d in 0..6 {
            let n_eff = (n as f64 * share[d]).clamp(2.0, n as f64);
            judge(&mut v, d, std[d] * std[d], camera_sigma[d] * camera_sigma[d], n_eff);
        }
        v
    }

    /// +1 the camera, −1 the drone, 0 undecided, per dimension, as messages carry it.
    pub fn codes(&self) -> [i32; 6] {
        self.more_accurate.map(|m| match m {
            "camera" => 1,
            "drone" => -1,
            _ => 0,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::maths::rng::Rng;

    /// An AR(1) error with ρ = 0.95 has Σρ_k² = ρ²/(1 − ρ²) ≈ 9.26, so n_eff ≈ n / 19.5; white
    /// noise keeps n_eff ≈ n. Over 200 AR(1) series of 2000 samples, the 95 % interval of the
    /// drone's σ holds the true σ in 90–99 % of them (a naive interval, n = 2000, would hold
    /// it in about a third).
    #[test]
    fn the_interval_allows_for_autocorrelation() {
        let mut rng = Rng::new(7, 0);
        let white: Vec<f64> = (0..2000).map(|_| rng.normal()).collect();
        let ne = effective_samples(&white);
        assert!(ne > 1700.0, "white noise: n_eff {ne}");
        let rho: f64 = 0.95;
        let sd = 0.2; // the AR(1)'s stationary σ
        let (mut held, trials) = (0, 200);
        let mut n_effs = Vec::new();
        for _ in 0..trials {
            let mut x = sd * rng.normal();
            let dev: Vec<[f64; 6]> = (0..2000)
                .map(|_| {
                    x = rho * x + sd * (1.0 - rho * rho).sqrt() * rng.normal();
                    // The camera's own error, σ 0.05, independent per sample.
                    let c = x + 0.05 * rng.normal();
                    [c; 6]
                })
                .collect();
            let v = verdict(&dev, &vec![[0.05; 6]; dev.len()]);
            n_effs.push(v.effective_samples[0]);
            held += (v.drone_sigma_ci95[0][0] <= sd && sd <= v.drone_sigma_ci95[0][1]) as usize;
        }
        let mean_neff = n_effs.iter().sum::<f64>() / n_effs.len() as f64;
        assert!(
            (mean_neff / (2000.0 / (1.0 + 2.0 * rho * rho / (1.0 - rho * rho))) - 1.0).abs() < 0.35,
            "mean n_eff {mean_neff}"
        );
        let share = held as f64 / trials as f64;
        assert!((0.90..=0.99).contains(&share), "the interval held the true σ in {share} of the trials");
    }

    /// The live verdict rests on the running σ and the share of effective samples in the
    /// latest [`RECENT`](crate::kinds::compare) deviations. Over a flight no longer than that
    /// stretch it is the final verdict; over a longer one (an AR(1) error, ρ = 0.95, 6000
    /// samples, the share from the last 2000) its interval still holds the true σ in 90–99 %
    /// of 200 flights.
    #[test]
    fn the_live_verdict_is_the_final_one_and_as_honest() {
        let mut rng = Rng::new(11, 0);
        let (rho, sd): (f64, f64) = (0.95, 0.2);
        let flight = |rng: &mut Rng, n: usize| -> Vec<[f64; 6]> {
            let mut x = sd * rng.normal();
            (0..n)
                .map(|_| {
                    x = rho * x + sd * (1.0 - rho * rho).sqrt() * rng.normal();
                    [x + 0.05 * rng.normal(); 6]
                })
                .collect()
        };
        let live_of = |dev: &[[f64; 6]], recent: usize| {
            let n = dev.len();
            let x: Vec<f64> = dev.iter().map(|r| r[0]).collect();
            let m = x.iter().sum::<f64>() / n as f64;
            let std = (x.iter().map(|v| (v - m).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt();
            let tail = &x[n - recent.min(n)..];
            let share = effective_samples(tail) / tail.len() as f64;
            Verdict::live(n as u64, &[std; 6], &[0.05; 6], &[share; 6])
        };
        let short = flight(&mut rng, 1500);
        let (live, fin) = (live_of(&short, 2000), verdict(&short, &vec![[0.05; 6]; short.len()]));
        for k in 0..2 {
            assert!(
                (live.drone_sigma_ci95[0][k] - fin.drone_sigma_ci95[0][k]).abs() < 1e-9,
                "{live:?} against {fin:?}"
            );
        }
        assert_eq!(live.more_accurate, fin.more_accurate);
        let held = (0..200)
            .filter(|_| {
                let v = live_of(&flight(&mut rng, 6000), 2000);
                v.drone_sigma_ci95[0][0] <= sd && sd <= v.drone_sigma_ci95[0][1]
            })
            .count();
        assert!((180..=198).contains(&held), "the live interval held the true σ in {held} of 200 flights");
    }

    /// A drone 10× worse than the camera is "camera"; one 10× better is "drone"; equal ones
    /// over few samples are "undecided".
    #[test]
    fn the_verdict_follows_the_intervals() {
        let mut rng = Rng::new(9, 0);
        let dev: Vec<[f64; 6]> = (0..1000)
            .map(|_| {
                let cam = 0.1 * rng.normal();
                [1.0 * rng.normal() + cam, 0.01 * rng.normal() + cam, 0.1 * rng.normal() + cam, cam, cam, cam]
            })
            .collect();
        let v = verdict(&dev[..], &vec![[0.1; 6]; 1000]);
        assert_eq!(v.more_accurate[0], "camera");
        assert_eq!(v.more_accurate[1], "drone");
        let few = verdict(&dev[..30], &vec![[0.1; 6]; 30]);
        assert_eq!(few.more_accurate[2], "undecided");
        assert!((v.drone_sigma[0] - 1.0).abs() < 0.1);
    }
}
