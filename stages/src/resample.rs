//! Resampling poses from one rate to another (the seed's 300 Hz motion capture to the
//! camera's 30 Hz), on rotations, never on Euler angles: block averages use the quaternion
//! mean (Markley et al. 2007: the principal eigenvector of Σ q qᵀ, which is sign-blind), and
//! interpolation uses SLERP. Averaging yaws of 179° and −179° gives 180°, not 0°.

use nalgebra::{Matrix4, Quaternion, UnitQuaternion, Vector3, Vector4};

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

/// Means of consecutive blocks of `factor` samples (a last, shorter block is dropped): the
/// mean time, the mean position and the quaternion mean.
pub fn block_average(samples: &[Sample], factor: usize) -> Vec<Sample> {
    samples
        .chunks_exact(factor.max(1))
        .filter_map(|block| {
            let n = block.len() as f64;
            let t = block.iter().map(|s| s.0).sum::<f64>() / n;
            let p = block.iter().map(|s| s.1).sum::<Vector3<f64>>() / n;
            let q = quaternion_mean(&block.iter().map(|s| s.2).collect::<Vec<_>>())?;
            Some((t, p, q))
        })
        .collect()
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
}
