//! What motion does to the camera's error: the board's speed across the image, and the
//! factor by which the error model widens a pose's σ for it.
//!
//! A pose's own covariance comes from its corners' pixel noise at one instant. A board that
//! moves during the exposure is smeared, and under a rolling shutter each row sees it at
//! another time; both grow the error with how fast the board crosses the image, which the
//! covariance of a still frame cannot see. So the model gives each pose
//!
//!   σ_pose,motion,d = σ_pose,d · √(1 + (v / knee_d)²)
//!
//! with v the board's image speed (px/s) and `knee_d` the speed at which motion doubles the
//! variance, fitted per dimension by maximum likelihood on the training blocks (none: the
//! dimension's error does not grow with speed there). The rest of the model (the networks over
//! the pose, the scale, the band beyond the box) works on that σ as it worked on σ_pose.
//!
//! The speed is the mean image displacement of the board's four outer corners between a pose
//! and the one before it, over their time apart: only the poses themselves are needed, so the
//! study, `posewatch bands` and the `error-model` stage measure it the same way.

use nalgebra::Point3;
use serde::{Deserialize, Serialize};

use super::sample::MeasuredWith;
use super::sample::Sample;
use super::stats::quantile_of_sorted;
use crate::maths::geometry::pose;

/// Poses further apart than this give no speed: over a dropped stretch the board may have
/// turned and back, and the mean rate would say it was still.
pub const MAX_GAP_S: f64 = 0.1;

/// The image speed of a board from consecutive poses (the model's inputs: x, y, z in m, roll,
/// pitch, yaw in deg of T_camera_board).
#[derive(Debug, Clone)]
pub struct Track {
    corners: [Point3<f64>; 4],
    fx: f64,
    fy: f64,
    last: Option<(f64, [[f64; 2]; 4])>,
}

impl Track {
    pub fn new(m: &MeasuredWith) -> Track {
        let (w, h) = (m.board_cols as f64 * m.square_m, m.board_rows as f64 * m.square_m);
        let corners =
            [Point3::new(0.0, 0.0, 0.0), Point3::new(w, 0.0, 0.0), Point3::new(0.0, h, 0.0), Point3::new(w, h, 0.0)];
        Track { corners, fx: m.fx, fy: m.fy, last: None }
    }

    /// The board's image speed (px/s) at this pose, from the last one given; None for the
    /// first pose, after a gap longer than [`MAX_GAP_S`], or if time went back.
    pub fn next(&mut self, t_s: f64, x: &[f64; 6]) -> Option<f64> {
        let now = self.image(x);
        let speed = match self.last {
            Some((t0, before)) if t_s > t0 && t_s - t0 <= MAX_GAP_S => Some(
                now.iter().zip(&before).map(|(a, b)| (a[0] - b[0]).hypot(a[1] - b[1])).sum::<f64>() / 4.0 / (t_s - t0),
            ),
            _ => None,
        };
        self.last = Some((t_s, now));
        speed.filter(|v| v.is_finite())
    }

    /// The corners' image positions, without the principal point (only differences are used).
    fn image(&self, x: &[f64; 6]) -> [[f64; 2]; 4] {
        let pose = pose([x[0], x[1], x[2]], [x[3], x[4], x[5]]);
        self.corners.map(|c| {
            let p = pose * c;
            let z = p.z.abs().max(1e-6);
            [self.fx * p.x / z, self.fy * p.y / z]
        })
    }
}

/// The speeds of a time-ordered series of poses, as a [`Track`] gives them one by one.
pub fn speeds(m: &MeasuredWith, poses: impl IntoIterator<Item = (f64, [f64; 6])>) -> Vec<Option<f64>> {
    let mut track = Track::new(m);
    poses.into_iter().map(|(t, x)| track.next(t, &x)).collect()
}

/// The motion part of an error model, as error_model.json stores it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Motion {
    /// Per dimension the image speed (px/s) at which motion doubles the variance; None: the
    /// dimension's error did not grow with speed.
    pub knee_px_s: [Option<f64>; 6],
    /// The speed taken for a pose whose speed is not known (the first after a gap): the
    /// training blocks' 90th percentile, so that an unknown speed is not taken as still.
    pub unknown_px_s: f64,
}

impl Default for Motion {
    /// No motion factor: a model of poses alone.
    fn default() -> Self {
        Motion { knee_px_s: [None; 6], unknown_px_s: 0.0 }
    }
}

impl Motion {
    /// The factor on σ_pose per dimension for a pose of image speed `speed`.
    pub fn factor(&self, speed: Option<f64>) -> [f64; 6] {
        let v = speed.unwrap_or(self.unknown_px_s).max(0.0);
        self.knee_px_s.map(|k| widening(v, k))
    }

    /// A pose's σ with motion: σ_pose times the factor.
    pub fn widen(&self, pose_sigma: &[f64; 6], speed: Option<f64>) -> [f64; 6] {
        let f = self.factor(speed);
        std::array::from_fn(|d| pose_sigma[d] * f[d])
    }

    pub fn check(&self) -> Result<(), String> {
        let bad = self.knee_px_s.iter().flatten().any(|k| !(k.is_finite() && *k > 0.0))
            || !(self.unknown_px_s.is_finite() && self.unknown_px_s >= 0.0);
        if bad {
            return Err(format!("motion: knee_px_s {:?} and unknown_px_s {}: expected positive speeds (or null) and a speed of 0 or more", self.knee_px_s, self.unknown_px_s));
        }
        Ok(())
    }

    /// No factor, with the speed of a pose whose speed is not known taken from `rows`: the
    /// training blocks' 90th percentile.
    pub fn still(samples: &[Sample], rows: &[usize]) -> Motion {
        let mut known: Vec<f64> = rows.iter().filter_map(|&i| samples[i].speed_px_s).collect();
        known.sort_by(f64::total_cmp);
        Motion { unknown_px_s: quantile_of_sorted(&known, 0.9), ..Motion::default() }
    }

    /// This (still) factor with knees: per dimension the knee under which the training blocks'
    /// errors are most likely, e ~ N(0, (c · σ_pose · √(1 + (v/knee)²))² + σ_ref²) over a grid
    /// of knees from 10 to 10⁵ px/s, c profiled out on its own grid (it is the later
    /// calibration's; only the knee is kept); kept only where the likelihood ratio against no
    /// factor passes χ²(1) at 95 %. That test takes the frames as independent, which
    /// neighbouring frames are not, so it keeps knees more readily than the evidence allows;
    /// it was chosen by measurement all the same: over ten field-look sessions judged on
    /// independent ones, it left the worst speed tercile as good or better on nine than
    /// keeping a knee only where the validation blocks' likelihood agrees (BENCHMARKS.md, "The
    /// error model on the field look"), whose four or five blocks rarely show one. Rows without
    /// a speed take no part.
    pub fn fit(self, samples: &[Sample], train: &[usize]) -> Motion {
        let train: Vec<(Sample, f64)> =
            train.iter().filter_map(|&i| samples[i].speed_px_s.map(|v| (samples[i], v))).collect();
        if train.len() < 30 {
            return self;
        }
        let knees = (0..=48).map(|k| 10f64.powf(1.0 + 4.0 * k as f64 / 48.0));
        let knee_px_s = std::array::from_fn(|d| {
            let none = nll(&train, d, None);
            let (best, at_best) = knees
                .clone()
                .map(|k| (k, nll(&train, d, Some(k))))
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .expect("a grid of knees");
            // `nll` is twice the negative log-likelihood: its drop is the ratio statistic.
            (none - at_best > CHI2_1_95).then_some(best)
        });
        Motion { knee_px_s, ..self }
    }
}

/// χ² with one degree of freedom at 95 %: the likelihood-ratio test a knee must pass.
const CHI2_1_95: f64 = 3.841;

/// The factor on σ_pose of a board moving at `v` px/s for a dimension of knee `knee`.
fn widening(v: f64, knee: Option<f64>) -> f64 {
    knee.map_or(1.0, |k| (1.0 + (v / k).powi(2)).sqrt())
}

/// Twice the negative log-likelihood (up to a constant) of dimension `d`'s errors of `rows`
/// under the knee, the scale c at its most likely on a grid around the value without the
/// reference's noise.
fn nll(rows: &[(Sample, f64)], d: usize, knee: Option<f64>) -> f64 {
    let base: Vec<f64> = rows.iter().map(|(s, v)| s.pose_sigma[d] * widening(*v, knee)).collect();
    let c0 = (rows.iter().zip(&base).map(|((s, _), b)| (s.err[d] / b).powi(2)).sum::<f64>() / rows.len() as f64)
        .sqrt()
        .max(1e-9);
    (0..=40)
        .map(|j| c0 * 10f64.powf(-1.0 + j as f64 / 20.0))
        .map(|c| {
            rows.iter()
                .zip(&base)
                .map(|((s, _), b)| {
                    let var = (c * b).powi(2) + s.ref_sigma[d].powi(2);
                    var.ln() + s.err[d].powi(2) / var
                })
                .sum::<f64>()
        })
        .fold(f64::INFINITY, f64::min)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::maths::rng::Rng;

    fn measured() -> MeasuredWith {
        MeasuredWith {
            board_cols: 4,
            board_rows: 5,
            square_m: 0.1,
            image_width: 640,
            image_height: 480,
            fx: 600.0,
            fy: 600.0,
        }
    }

    /// A board 2 m away, face on, sliding sideways at 0.5 m/s: every corner moves
    /// fx · 0.5 / 2 = 150 px/s, by hand. Turning about the optical axis at 1 rad/s, a corner at
    /// radius r (m) moves fx · r / z px/s: the mean of the four corners' radii about the
    /// origin, by hand, is (0 + 0.4 + 0.5 + √0.41)/4 m.
    #[test]
    fn the_speed_is_the_corners_image_motion() {
        let mut track = Track::new(&measured());
        assert_eq!(track.next(0.0, &[0.1, 0.0, 2.0, 0.0, 0.0, 0.0]), None);
        let v = track.next(0.02, &[0.11, 0.0, 2.0, 0.0, 0.0, 0.0]).unwrap();
        assert!((v - 150.0).abs() < 1e-9, "{v}");
        // After a gap longer than MAX_GAP_S: unknown, and the track starts again from there.
        assert_eq!(track.next(0.5, &[0.2, 0.0, 2.0, 0.0, 0.0, 0.0]), None);
        assert!(track.next(0.52, &[0.21, 0.0, 2.0, 0.0, 0.0, 0.0]).is_some());
        let mut turning = Track::new(&measured());
        let dt = 1e-4;
        turning.next(0.0, &[0.0, 0.0, 2.0, 0.0, 0.0, 0.0]);
        let v = turning.next(dt, &[0.0, 0.0, 2.0, 0.0, 0.0, dt.to_degrees()]).unwrap();
        let mean_r = (0.0 + 0.4 + 0.5 + 0.41f64.sqrt()) / 4.0;
        assert!((v / (600.0 * mean_r / 2.0) - 1.0).abs() < 1e-3, "{v}");
    }

    /// Errors whose σ is σ_pose · √(1 + (v/300)²) in x and σ_pose in y: the knee fitted in x
    /// is 300 px/s to the grid's step and sampling error (4000 independent samples), and y,
    /// where no knee passes the likelihood-ratio test, has none.
    #[test]
    fn the_knee_is_found_where_the_error_grows() {
        let mut rng = Rng::new(9, 0);
        let samples: Vec<Sample> = (0..4000)
            .map(|i| {
                let v = 1000.0 * rng.uniform();
                let grow = (1.0 + (v / 300.0f64).powi(2)).sqrt();
                let err = std::array::from_fn(|d| if d == 0 { grow } else { 1.0 } * 0.002 * rng.normal());
                Sample {
                    t_s: i as f64,
                    x: [0.0; 6],
                    err,
                    pose_sigma: [0.001; 6],
                    ref_sigma: [0.0; 6],
                    speed_px_s: Some(v),
                }
            })
            .collect();
        let rows: Vec<usize> = (0..samples.len()).collect();
        let m = Motion::still(&samples, &rows).fit(&samples, &rows);
        let k = m.knee_px_s[0].expect("a knee in x");
        assert!((k / 300.0 - 1.0).abs() < 0.25, "{k}");
        assert_eq!(m.knee_px_s[1], None, "{:?}", m.knee_px_s);
        assert!((m.unknown_px_s / 900.0 - 1.0).abs() < 0.05, "{}", m.unknown_px_s);
        assert_eq!(Motion::default().factor(Some(1e4)), [1.0; 6]);
    }
}
