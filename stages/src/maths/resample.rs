//! Resampling poses from one rate to another (the seed's 300 Hz motion capture to the
//! camera's 30 Hz), on rotations, never on Euler angles: block averages use the quaternion
//! mean (Markley et al. 2007: the principal eigenvector of Σ q qᵀ, which is sign-blind), and
//! interpolation uses SLERP. Averaging yaws of 179° and −179° gives 180°, not 0°.

use nalgebra::{Isometry3, Matrix4, Quaternion, Translation3, UnitQuaternion, Vector3, Vector4};

/// A pose sample: time (s), position (m), rotation.
pub type Sample = (f64, Vector3<f64>, UnitQuaternion<f64>);

/// The rotation that minimises the summed squared chordal distance to `qs`.
pub fn quaternion_mean(qs: &[UnitQuaternion<f64>]) -> Option<UnitQuaternion<f64>> {
    if qs.is_empty() {
        return None;
    }
    let m: Matrix4<f64> = qs.iter().map(|q| q.as_vector() * q.as_vector().transpose()).sum();
    let eig = m.symmetric_eigen();
    let (k, _) = eig.eigenvalues.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1))?;
    let v: Vector4<f64> = eig.eigenvectors.column(k).into_owned();
    Some(UnitQuaternion::from_quaternion(Quaternion::from(v)))
}

/// The mean of a block of samples: mean time, mean position, quaternion mean.
fn block_mean(block: &[Sample]) -> Option<Sample> {
    let n = block.len() as f64;
    let t = block.iter().map(|s| s.0).sum::<f64>() / n;
    let p = block.iter().map(|s| s.1).sum::<Vector3<f64>>() / n;
    let q = quaternion_mean(&block.iter().map(|s| s.2).collect::<Vec<_>>())?;
    Some((t, p, q))
}

/// Means of consecutive blocks of `factor` samples (a last, shorter block is dropped).
pub fn block_average(samples: &[Sample], factor: usize) -> Vec<Sample> {
    samples.chunks_exact(factor.max(1)).filter_map(block_mean).collect()
}

/// Poses sampled at a steady rate, as motion capture delivers them, with holes where the
/// body was not seen. Sample k is at `t0 + k·dt`.
#[derive(Debug, Clone)]
pub struct Regular {
    pub t0: f64,
    pub dt: f64,
    pub poses: Vec<Option<Isometry3<f64>>>,
}

impl Regular {
    pub fn time(&self, k: usize) -> f64 {
        self.t0 + k as f64 * self.dt
    }

    /// Linear in position and SLERP in rotation between the two samples around `t`; None if
    /// either is missing or `t` is outside the recording (never across a hole).
    pub fn at(&self, t: f64) -> Option<Isometry3<f64>> {
        let x = (t - self.t0) / self.dt;
        if !(x >= 0.0) {
            return None;
        }
        let k = x.floor() as usize;
        let a = (*self.poses.get(k)?)?;
        let f = x - k as f64;
        if f == 0.0 {
            return Some(a);
        }
        let b = (*self.poses.get(k + 1)?)?;
        Some(a.lerp_slerp(&b, f))
    }

    /// The seed's block average, centred on `t`: the mean of the samples within `width / 2`
    /// of it; None unless every sample in the window is present.
    pub fn window_mean(&self, t: f64, width: f64) -> Option<Isometry3<f64>> {
        let first = ((t - width / 2.0 - self.t0) / self.dt).ceil().max(0.0) as usize;
        let last = ((t + width / 2.0 - self.t0) / self.dt).floor();
        if last < first as f64 {
            return None;
        }
        let block: Vec<Sample> = (first..=last as usize)
            .map(|k| self.poses.get(k).copied().flatten().map(|p| (self.time(k), p.translation.vector, p.rotation)))
            .collect::<Option<_>>()?;
        let (_, p, q) = block_mean(&block)?;
        Some(Isometry3::from_parts(Translation3::from(p), q))
    }
}

/// The pose at each time of `at`, linear in position and SLERP in rotation between the two
/// samples around it (`samples` sorted by time); None outside their span.
pub fn interpolate(samples: &[Sample], at: &[f64]) -> Vec<Option<Sample>> {
    at.iter()
        .map(|&t| {
            let j = samples.partition_point(|s| s.0 <= t);
            if j == 0 || (j == samples.len() && samples.last()?.0 < t) {
                return None;
            }
            let j = j.min(samples.len() - 1).max(1);
            let (a, b) = (&samples[j - 1], &samples[j]);
            let f = if b.0 > a.0 { (t - a.0) / (b.0 - a.0) } else { 0.0 };
            Some((t, a.1 + (b.1 - a.1) * f, a.2.slerp(&b.2, f)))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_mean_of_yaws_either_side_of_180_is_180() {
        let q = |yaw_deg: f64| UnitQuaternion::from_euler_angles(0.0, 0.0, yaw_deg.to_radians());
        let m = quaternion_mean(&[q(179.0), q(-179.0)]).unwrap();
        assert!(m.angle_to(&q(180.0)) < 1e-9, "{:?}", m.euler_angles());
        // (Component-wise Euler averaging, the seed's way, gives 0°: the opposite heading.)
        // Sign-blind: q and -q are one rotation.
        let flipped = UnitQuaternion::from_quaternion(-*q(10.0).quaternion());
        assert!(quaternion_mean(&[q(10.0), flipped, q(10.0)]).unwrap().angle_to(&q(10.0)) < 1e-9);
    }

    /// A steady turn about a tilted axis sampled at 300 Hz: each block of 10 averages to the
    /// pose at the block's mean time, to 1e-6 rad (the chordal mean of a short symmetric arc
    /// is its midpoint); SLERP at a sample's own time gives the sample back, and halfway
    /// between two gives the midpoint rotation.
    #[test]
    fn block_means_and_slerp_follow_a_steady_turn() {
        let axis = nalgebra::Unit::new_normalize(Vector3::new(0.3, -0.2, 1.0));
        let pose = |t: f64| (t, Vector3::new(t, 2.0 * t, -t), UnitQuaternion::from_axis_angle(&axis, 0.8 * t));
        let samples: Vec<Sample> = (0..300).map(|k| pose(k as f64 / 300.0)).collect();
        let blocks = block_average(&samples, 10);
        assert_eq!(blocks.len(), 30);
        for (t, p, q) in &blocks {
            let (_, tp, tq) = pose(*t);
            assert!((p - tp).norm() < 1e-12 && q.angle_to(&tq) < 1e-6);
        }
        let at: Vec<f64> = vec![samples[5].0, (samples[5].0 + samples[6].0) / 2.0, -1.0, 2.0];
        let out = interpolate(&samples, &at);
        assert!(out[0].unwrap().2.angle_to(&samples[5].2) < 1e-12);
        assert!(out[1].unwrap().2.angle_to(&pose(at[1]).2) < 1e-12);
        assert!(out[2].is_none() && out[3].is_none());
    }

    /// The regular track interpolates like [`interpolate`], refuses to bridge a hole, and its
    /// centred window mean of a steady turn is the pose at the window's centre.
    #[test]
    fn a_regular_track_interpolates_within_and_never_across_holes() {
        let axis = nalgebra::Unit::new_normalize(Vector3::new(0.3, -0.2, 1.0));
        let pose = |t: f64| {
            Isometry3::from_parts(Translation3::new(t, 2.0 * t, -t), UnitQuaternion::from_axis_angle(&axis, 0.8 * t))
        };
        let mut track =
            Regular { t0: 1.0, dt: 0.01, poses: (0..100).map(|k| Some(pose(1.0 + k as f64 * 0.01))).collect() };
        let t = 1.234567;
        let p = track.at(t).unwrap();
        assert!(
            (p.translation.vector - pose(t).translation.vector).norm() < 1e-12
                && p.rotation.angle_to(&pose(t).rotation) < 1e-12
        );
        let m = track.window_mean(1.5, 0.1).unwrap();
        assert!(
            (m.translation.vector - pose(1.5).translation.vector).norm() < 1e-12
                && m.rotation.angle_to(&pose(1.5).rotation) < 1e-6
        );
        assert!(track.at(0.99).is_none() && track.at(2.0).is_none());
        track.poses[50] = None;
        assert!(track.at(1.495).is_none() && track.at(1.505).is_none() && track.at(1.515).is_some());
        assert!(track.window_mean(1.5, 0.1).is_none());
    }
}
