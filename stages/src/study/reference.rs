//! The reference's own noise. Motion capture is not the truth: every marker position carries
//! noise, so the board's pose fitted to its markers does too, and so does every study error
//! measured against it. Estimated here from the marker fits themselves, and carried into the
//! error's terms (translation in the camera frame, board-frame rotation), so that the study
//! can take it out of what it reports as the camera's error.

use nalgebra::{Isometry3, Matrix3, Matrix6, Vector3};

/// σ of one marker coordinate, pooled over rigid-body fits: each fit of n markers leaves a
/// residual sum of squares with expectation σ²·(3n − 6) (a rigid body has 6 degrees of
/// freedom). `fits` are (RMS residual per marker, markers seen).
pub fn marker_sigma(fits: impl IntoIterator<Item = (f64, usize)>) -> Option<f64> {
    let (mut sse, mut dof) = (0.0, 0usize);
    for (rms, n) in fits {
        if n >= 3 {
            sse += rms * rms * n as f64;
            dof += 3 * n - 6;
        }
    }
    (dof > 0).then(|| (sse / dof as f64).sqrt())
}

/// The noise of a rigid body's pose fitted to markers at `layout` (body frame), each
/// coordinate with σ: its centroid's position (σ²/n per world axis) and its rotation, a
/// perturbation ω in the body frame with covariance σ²·(Σ |q|²I − q·qᵀ)⁻¹ over the markers'
/// offsets q from the centroid. The two are uncorrelated at the centroid.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyNoise {
    pub centroid: Vector3<f64>,
    pub var_centroid: f64,
    pub cov_rotation: Matrix3<f64>,
}

pub fn body_noise(layout: &[Vector3<f64>], sigma: f64) -> Option<BodyNoise> {
    let n = layout.len();
    if n < 3 {
        return None;
    }
    let centroid = layout.iter().sum::<Vector3<f64>>() / n as f64;
    let a: Matrix3<f64> =
        layout.iter().map(|l| l - centroid).map(|q| Matrix3::identity() * q.norm_squared() - q * q.transpose()).sum();
    Some(BodyNoise { centroid, var_centroid: sigma * sigma / n as f64, cov_rotation: a.try_inverse()? * sigma * sigma })
}

/// The covariance (m, rad) of the reference T_camera_board = T_world_camera⁻¹ ·
/// T_world_markers · T_markers_board that the noise of T_world_markers gives, in the error's
/// terms: translation in the camera frame, then the board-frame rotation. `factor` scales the
/// marker variance (interpolating between two samples at fraction f averages their noise:
/// (1 − f)² + f²).
pub fn reference_cov(
    world_camera: &Isometry3<f64>,
    world_markers: &Isometry3<f64>,
    markers_board: &Isometry3<f64>,
    noise: &BodyNoise,
    factor: f64,
) -> Matrix6<f64> {
    let rw = world_camera.rotation.to_rotation_matrix().into_inner();
    let rm = world_markers.rotation.to_rotation_matrix().into_inner();
    let rb = markers_board.rotation.to_rotation_matrix().into_inner();
    // The board's origin from the markers' centroid, in the marker frame.
    let d = markers_board.translation.vector - noise.centroid;
    let mut j = Matrix6::zeros();
    j.fixed_view_mut::<3, 3>(0, 0).copy_from(&rw.transpose());
    j.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-rw.transpose() * rm * d.cross_matrix()));
    j.fixed_view_mut::<3, 3>(3, 3).copy_from(&rb.transpose());
    let mut s = Matrix6::zeros();
    s.fixed_view_mut::<3, 3>(0, 0).copy_from(&(Matrix3::identity() * noise.var_centroid));
    s.fixed_view_mut::<3, 3>(3, 3).copy_from(&noise.cov_rotation);
    j * s * j.transpose() * factor
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::maths::geometry::pose;
    use crate::maths::rng::Rng;
    use crate::study::align::umeyama;

    /// Monte Carlo by another road: noisy markers, each set fitted by Umeyama, the reference
    /// pose composed with nalgebra and its error read by nalgebra's Euler angles. The
    /// empirical covariance's diagonal agrees with the propagated one within 8 % (4000
    /// draws: a variance is known to ±4.5 % at 2σ), and the pooled marker σ is recovered.
    #[test]
    fn propagated_reference_noise_matches_monte_carlo() {
        let layout = [
            Vector3::new(-0.1, -0.12, 0.01),
            Vector3::new(0.15, -0.1, 0.012),
            Vector3::new(0.12, 0.14, 0.0),
            Vector3::new(-0.09, 0.1, 0.02),
        ];
        let sigma = 0.0005;
        let world_camera = pose([0.2, -0.1, 1.0], [100.0, 5.0, -20.0]);
        let world_markers = pose([0.4, 1.5, 1.2], [10.0, -30.0, 60.0]);
        let markers_board = pose([0.05, -0.02, 0.03], [2.0, 1.0, 91.0]);
        let truth = world_camera.inverse() * world_markers * markers_board;
        let mut rng = Rng::new(11, 0);
        let (mut errs, mut fits) = (Vec::new(), Vec::new());
        for _ in 0..4000 {
            let seen: Vec<Vector3<f64>> = layout
                .iter()
                .map(|l| world_markers * nalgebra::Point3::from(*l))
                .map(|p| p.coords + Vector3::new(rng.normal(), rng.normal(), rng.normal()) * sigma)
                .collect();
            let (r, t, _) = umeyama(&layout, &seen, false);
            let sse: f64 = layout.iter().zip(&seen).map(|(l, s)| (r * l + t - s).norm_squared()).sum();
            fits.push(((sse / 4.0).sqrt(), 4));
            let fitted = Isometry3::from_parts(t.into(), nalgebra::UnitQuaternion::from_matrix(&r));
            let reference = world_camera.inverse() * fitted * markers_board;
            let dt = reference.translation.vector - truth.translation.vector;
            let (a, b, c) = (truth.rotation.inverse() * reference.rotation).to_rotation_matrix().euler_angles();
            errs.push([dt.x, dt.y, dt.z, a, b, c]);
        }
        let noise = body_noise(&layout, sigma).unwrap();
        let cov = reference_cov(&world_camera, &world_markers, &markers_board, &noise, 1.0);
        for d in 0..6 {
            let var = errs.iter().map(|e| e[d] * e[d]).sum::<f64>() / errs.len() as f64;
            assert!(
                (var / cov[(d, d)] - 1.0).abs() < 0.08,
                "dimension {d}: Monte Carlo {var:.3e}, propagated {:.3e}",
                cov[(d, d)]
            );
        }
        let got = marker_sigma(fits).unwrap();
        assert!((got / sigma - 1.0).abs() < 0.03, "marker σ {got}");
    }
}
