//! The drone's pose estimate against the camera's (seed Chapter 5), as plain numerics the
//! `compare` stage runs live and `posewatch compare` runs offline.
//!
//! - [`crate::flight::track`]: the drone's attitude and position as they arrived, read at any
//!   time by zero-order hold (the seed) or interpolation, and the camera's observations.
//! - [`crate::flight::offsets`]: the constant unknowns, the camera's pose in the launch frame
//!   and the clocks (the seed used BFGS from one start).
//! - [`deviation`]: per sample, the drone's estimate minus the camera-derived body pose, in
//!   the launch frame, and whether it lies inside the band; the camera's covariance carried
//!   from the board frame by first-order propagation ([`propagate`]), with what the offsets'
//!   uncertainty and the association of the drone's samples add to it.
//! - [`Running`]: mean and σ per dimension as samples arrive (Welford), without storage.
//! - [`verdict`]: the drone's own σ with the camera's share removed, its 95 % interval
//!   allowing for the autocorrelation of the drone's error, and which system is the more
//!   accurate.

use nalgebra::{Isometry3, Matrix3, Matrix6, SMatrix};

use crate::flight::offsets::{displaced, Offset, STEP};
use crate::flight::track::{difference, Hold, Observation, QuadTrack};
use crate::maths::geometry::six;

/// The camera's error covariance from the model's σ (m, deg) and the correlations of the
/// pose's own covariance (`pose_cov`, row-major, m and rad): D·C·D. Without usable
/// correlations (a zero diagonal), the dimensions are taken as independent.
pub fn error_cov(sigma: &[f64; 6], pose_cov: &[f64; 36]) -> Matrix6<f64> {
    let c = Matrix6::from_row_slice(pose_cov);
    let s: [f64; 6] = std::array::from_fn(|k| if k < 3 { sigma[k] } else { sigma[k].to_radians() });
    Matrix6::from_fn(|a, b| {
        let (va, vb) = (c[(a, a)], c[(b, b)]);
        let corr = if a == b {
            1.0
        } else if va > 0.0 && vb > 0.0 {
            (c[(a, b)] / (va * vb).sqrt()).clamp(-1.0, 1.0)
        } else {
            0.0
        };
        s[a] * s[b] * corr
    })
}

/// One synchronised sample: the drone's estimate, the camera-derived body pose, their
/// difference (x, y, z in m; roll, pitch, yaw in deg; launch frame) and the band.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Deviation {
    pub drone: [f64; 6],
    pub camera: [f64; 6],
    pub deviation: [f64; 6],
    /// Half-widths of the camera's error band and its σ, carried into the launch frame.
    pub band: [f64; 6],
    pub sigma: [f64; 6],
    pub inside: [bool; 6],
}

/// The Jacobian of the Euler angles (roll, pitch, yaw; R = Rz·Ry·Rx) with respect to a
/// rotation φ on the right, R' = R·exp(φ): the body rates to Euler rates.
fn euler_jacobian(rpy: [f64; 3]) -> Matrix3<f64> {
    let (sr, cr) = rpy[0].sin_cos();
    let (cp, tp) = (rpy[1].cos(), rpy[1].tan());
    Matrix3::new(1.0, sr * tp, cr * tp, 0.0, cr, -sr, 0.0, sr / cp, cr / cp)
}

/// The covariance of the camera-derived body pose T_launch_camera · T_camera_board ·
/// mount⁻¹, as six numbers (x, y, z in m; Euler angles in rad), from the covariance `cov` of
/// the camera's error (translation in the camera frame; rotation on the right, in the board
/// frame), to first order: the board's rotation error moves the body's origin through the
/// mount's lever arm, and turns the body by the mount's rotation of it.
pub fn propagate(
    cov: &Matrix6<f64>,
    camera_board: &Isometry3<f64>,
    launch_camera: &Isometry3<f64>,
    mount: &Isometry3<f64>,
) -> Matrix6<f64> {
    let r_lc = launch_camera.rotation.to_rotation_matrix().into_inner();
    let r_cb = camera_board.rotation.to_rotation_matrix().into_inner();
    let r_m = mount.rotation.to_rotation_matrix().into_inner();
    // The body's origin in board coordinates: the lever arm.
    let u = -(r_m.transpose() * mount.translation.vector);
    let body = launch_camera * camera_board * mount.inverse();
    let rpy = crate::maths::geometry::euler_from_matrix(body.rotation.to_rotation_matrix().matrix());
    let mut j = Matrix6::zeros();
    j.fixed_view_mut::<3, 3>(0, 0).copy_from(&r_lc);
    j.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-r_lc * r_cb * u.cross_matrix()));
    j.fixed_view_mut::<3, 3>(3, 3).copy_from(&(euler_jacobian(rpy) * r_m));
    j * cov * j.transpose()
}

/// The deviation of one camera pose, with its band of ±`k`σ, or None without telemetry at
/// its time. The band holds the camera's own error and what the rest of the comparison
/// adds to it: an error δt in a clock offset moves the drone's pose by its rate·δt, one in
/// T_launch_camera moves the camera-derived pose ([`sensitivity`]), and reading the drone's
/// samples at the camera's time misses what it did between them ([`association`]). A
/// perfect drone deviates by all three.
pub fn deviation(
    o: &Observation,
    k: f64,
    offset: &Offset,
    quad: &QuadTrack,
    mount: &Isometry3<f64>,
    hold: Hold,
) -> Option<Deviation> {
    let (d, c) = poses_at(o, offset, quad, mount, hold)?;
    let deviation = difference(&d, &c);
    let (rate, curve) = o.motion.rates(&o.camera_board, o.t_s, &offset.launch_camera, mount);
    let s = sensitivity(o, offset, mount, &rate);
    let a = association(o, offset, quad, hold, &rate, &curve);
    let cov = propagate(&o.cov, &o.camera_board, &offset.launch_camera, mount)
        + s * offset.cov * s.transpose()
        + Matrix6::from_diagonal(&a.into());
    let sigma: [f64; 6] =
        std::array::from_fn(|i| cov[(i, i)].max(0.0).sqrt() * if i < 3 { 1.0 } else { 1f64.to_degrees() });
    let band = sigma.map(|s| s * k);
    Some(Deviation {
        drone: d,
        camera: c,
        deviation,
        band,
        sigma,
        inside: std::array::from_fn(|i| deviation[i].abs() <= band[i]),
    })
}

/// The times the drone's attitude and position are read at for a camera time `t`.
fn stream_times(t: f64, offset: &Offset) -> (f64, f64) {
    let t = t + offset.time_offset_s;
    (t, t + offset.position_lag_s)
}

/// The drone's estimate and the camera-derived body pose of one sample, as six numbers each.
fn poses_at(
    o: &Observation,
    offset: &Offset,
    quad: &QuadTrack,
    mount: &Isometry3<f64>,
    hold: Hold,
) -> Option<([f64; 6], [f64; 6])> {
    let (ta, tp) = stream_times(o.t_s, offset);
    let drone = quad.at_streams(ta, tp, hold)?;
    Some((six(&drone), six(&(offset.launch_camera * o.camera_board * mount.inverse()))))
}

/// The variance (m², rad²) of what reading the drone's samples at the camera's time leaves
/// out, per dimension: held, the value is as old as the sample (its rate times its age);
/// moved from the nearest sample along the rate, it misses the curve by ½·a·(t − tₙ)²; the
/// line between two samples misses it by ½·a·(t − t₀)(t₁ − t). Each stream from its own
/// samples' times; the rate and the curvature (m, deg per s and s²) the camera's. And the
/// frame's stamp is off its instant by the stamps' jitter, which moves the reading by the
/// rate times it ([`crate::flight::offsets::stamp_jitter_s`]).
/// It is a size, not a random error: as a variance it is what the verdict must take out of
/// the deviation's, beside the camera's.
fn association(
    o: &Observation,
    offset: &Offset,
    quad: &QuadTrack,
    hold: Hold,
    rate: &[f64; 6],
    curve: &[f64; 6],
) -> [f64; 6] {
    let (ta, tp) = stream_times(o.t_s, offset);
    let (Some(att), Some(pos)) = (quad.attitude.around(ta), quad.position.around(tp)) else { return [0.0; 6] };
    std::array::from_fn(|i| {
        let ((t0, t1), t) = if i < 3 { (pos, tp) } else { (att, ta) };
        let nearest = if t - t0 <= t1 - t { t0 } else { t1 };
        let size = match hold {
            Hold::Zoh => rate[i] * (t - t0),
            Hold::Interpolate => 0.5 * curve[i] * (t - nearest).powi(2),
            Hold::Linear => 0.5 * curve[i] * (t - t0) * (t1 - t),
        };
        // The frame's own stamp is off its instant by the stamps' jitter: the drone's
        // sample is read that far from where it should be, at the motion's rate.
        let stamp = rate[i] * offset.stamp_jitter_s;
        let (size, stamp) = if i < 3 { (size, stamp) } else { (size.to_radians(), stamp.to_radians()) };
        size * size + stamp * stamp
    })
}

/// ∂deviation/∂(the eight unknowns, as [`Offset::cov`] has them) at this sample, the angles
/// in rad: numerically, T_launch_camera turned and moved as the fit moves it; the clock by
/// the motion's `rate` (m, deg per s), the position's lag by its position's.
fn sensitivity(o: &Observation, offset: &Offset, mount: &Isometry3<f64>, rate: &[f64; 6]) -> SMatrix<f64, 6, 8> {
    let mut s = SMatrix::<f64, 6, 8>::zeros();
    let lc = offset.launch_camera;
    let camera = |lc: &Isometry3<f64>| six(&(lc * o.camera_board * mount.inverse()));
    for p in 0..6 {
        let h = STEP[p];
        let moved = |sign: f64| {
            let mut v = [0.0; 6];
            v[p] = sign * h;
            camera(&displaced(&lc, &v))
        };
        // The deviation is the drone's minus the camera's.
        let dc = difference(&moved(-1.0), &moved(1.0));
        s.column_mut(p).copy_from_slice(&dc.map(|x| x / (2.0 * h)));
    }
    s.column_mut(6).copy_from_slice(rate);
    // The lag moves the position alone.
    s.column_mut(7).copy_from_slice(&[rate[0], rate[1], rate[2], 0.0, 0.0, 0.0]);
    // Angles from degrees to radians, as the camera's covariance has them.
    for row in 3..6 {
        s.row_mut(row).iter_mut().for_each(|x| *x = x.to_radians());
    }
    s
}

/// Mean, σ and the share inside the band per dimension, updated sample by sample.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Running {
    pub n: u64,
    pub mean: [f64; 6],
    m2: [f64; 6],
    inside: [u64; 6],
    var_sum: [f64; 6],
}

impl Running {
    pub fn add(&mut self, d: &Deviation) {
        self.n += 1;
        for k in 0..6 {
            let delta = d.deviation[k] - self.mean[k];
            self.mean[k] += delta / self.n as f64;
            self.m2[k] += delta * (d.deviation[k] - self.mean[k]);
            self.inside[k] += d.inside[k] as u64;
            self.var_sum[k] += d.sigma[k] * d.sigma[k];
        }
    }

    pub fn std(&self) -> [f64; 6] {
        std::array::from_fn(|k| if self.n > 1 { (self.m2[k] / (self.n - 1) as f64).sqrt() } else { 0.0 })
    }

    /// The RMS of the camera's per-sample σ, per dimension: the σ whose square the camera
    /// adds, on average, to the deviation's variance.
    pub fn camera_sigma(&self) -> [f64; 6] {
        std::array::from_fn(|k| if self.n > 0 { (self.var_sum[k] / self.n as f64).sqrt() } else { 0.0 })
    }

    pub fn inside_fraction(&self) -> [f64; 6] {
        std::array::from_fn(|k| if self.n > 0 { self.inside[k] as f64 / self.n as f64 } else { 0.0 })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion, Vector3};

    use crate::maths::geometry::pose;

    /// The band's covariance, carried to the body pose in the launch frame to first order,
    /// against Monte Carlo by another road: board poses drawn from the camera's error
    /// covariance (correlated, as a real pose's is), composed with nalgebra and read as Euler
    /// angles by nalgebra's own `euler_angles`. 40 000 draws know a variance to ±1.4 % (2σ);
    /// the first-order terms are 1e-4 of the second at these sizes; the issue asks for 5 %.
    /// The camera is 22.5° and 45° off the launch frame's axes, and the mount has a lever arm.
    #[test]
    fn propagation_matches_monte_carlo() {
        let mount = pose([-0.15, 0.2, 0.08], [180.0, 0.0, 0.0]);
        let mut rng = crate::maths::rng::Rng::new(21, 0);
        for (yaw, board_yaw) in [(22.5, 0.0), (45.0, 30.0)] {
            let launch_camera = pose([1.5, 0.3, -0.15], [181.0, 1.0, yaw]);
            let camera_board = pose([0.05, -0.1, 1.6], [178.0, 4.0, board_yaw]);
            // σ 1, 1, 4 mm and 0.2, 0.3, 0.05°, with the tx–pitch and ty–roll correlations of a planar target.
            let s = [0.001, 0.001, 0.004, 0.2f64.to_radians(), 0.3f64.to_radians(), 0.05f64.to_radians()];
            let mut corr = Matrix6::identity();
            for (a, b, c) in [(0, 4, 0.7), (1, 3, -0.6), (2, 5, 0.2)] {
                corr[(a, b)] = c;
                corr[(b, a)] = c;
            }
            let cov = Matrix6::from_fn(|a, b| s[a] * s[b] * corr[(a, b)]);
            let want = propagate(&cov, &camera_board, &launch_camera, &mount);
            let l = cov.cholesky().unwrap().l();
            let nominal = launch_camera * camera_board * mount.inverse();
            let (nr, np, ny) = nominal.rotation.euler_angles();
            let n = 40_000;
            let mut draws = Vec::with_capacity(n);
            for _ in 0..n {
                let z = l * nalgebra::Vector6::from_fn(|_, _| rng.normal());
                let perturbed = Isometry3::from_parts(
                    Translation3::from(camera_board.translation.vector + Vector3::new(z[0], z[1], z[2])),
                    camera_board.rotation * UnitQuaternion::from_scaled_axis(Vector3::new(z[3], z[4], z[5])),
                );
                let body = launch_camera * perturbed * mount.inverse();
                let (r, p, y) = body.rotation.euler_angles();
                let w = |a: f64| (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
                let dt = body.translation.vector - nominal.translation.vector;
                draws.push([dt.x, dt.y, dt.z, w(r - nr), w(p - np), w(y - ny)]);
            }
            for a in 0..6 {
                let var = draws.iter().map(|d| d[a] * d[a]).sum::<f64>() / n as f64;
                assert!(
                    (var / want[(a, a)] - 1.0).abs() < 0.05,
                    "yaw {yaw}: dimension {a}: Monte Carlo {var:.4e}, propagated {:.4e}",
                    want[(a, a)]
                );
            }
        }
    }

    /// Zero-order hold returns the last sample; the linear read the line between; neither
    /// bridges a hole longer than MAX_GAP_S.
    #[test]
    fn hold_and_interpolation() {
        let mut q = QuadTrack::default();
        for (t, x) in [(0.0, 0.0), (0.1, 1.0), (1.0, 2.0)] {
            q.push_attitude(t, [0.0; 3]).unwrap();
            q.push_position(t, [x, 0.0, 0.0]).unwrap();
        }
        assert_eq!(q.at(0.05, Hold::Zoh).unwrap().translation.x, 0.0);
        assert!((q.at(0.05, Hold::Linear).unwrap().translation.x - 0.5).abs() < 1e-12);
        assert!(q.at(0.5, Hold::Zoh).is_none() && q.at(-0.1, Hold::Zoh).is_none());
    }

    /// A drone moving at 1 m/s and turning at 10°/s, its samples at 50 Hz each off by ±5 mm
    /// and ±0.5° in turn: the default read moves the nearest sample along the motion, so its
    /// error comes out whole (±5 mm, ±0.5°) wherever between samples it is read; the linear
    /// read averages the two errors away midway.
    #[test]
    fn the_default_read_keeps_a_samples_error_whole() {
        let mut q = QuadTrack::default();
        for k in 0..100 {
            let t = k as f64 * 0.02;
            let sign = if k % 2 == 0 { 1.0 } else { -1.0 };
            q.push_position(t, [t + 0.005 * sign, 0.0, 0.0]).unwrap();
            q.push_attitude(t, [0.0, 0.0, (10.0 * t + 0.5 * sign).to_radians()]).unwrap();
        }
        for (t, k) in [(1.004, 50), (1.008, 50), (1.013, 51), (1.019, 51)] {
            let sign = if k % 2 == 0 { 1.0 } else { -1.0 };
            let p = q.at(t, Hold::Interpolate).unwrap();
            assert!((p.translation.x - (t + 0.005 * sign)).abs() < 1e-9, "at {t}: {}", p.translation.x);
            let yaw = p.rotation.euler_angles().2.to_degrees();
            assert!((yaw - (10.0 * t + 0.5 * sign)).abs() < 1e-6, "at {t}: yaw {yaw}");
        }
        let mid = q.at(1.01, Hold::Linear).unwrap();
        assert!(
            (mid.translation.x - 1.01).abs() < 1e-9,
            "the line averages the two errors away: {}",
            mid.translation.x
        );
    }
}
