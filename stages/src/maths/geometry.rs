//! Rotations and frames, as docs/method.md fixes them: SI units, R = Rz(yaw)·Ry(pitch)·Rx(roll).

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};

/// Roll, pitch, yaw (rad) of a rotation, R = Rz(yaw)·Ry(pitch)·Rx(roll).
pub fn euler_from_matrix(r: &Matrix3<f64>) -> [f64; 3] {
    let roll = r[(2, 1)].atan2(r[(2, 2)]);
    let pitch = (-r[(2, 0)]).clamp(-1.0, 1.0).asin();
    let yaw = r[(1, 0)].atan2(r[(0, 0)]);
    [roll, pitch, yaw]
}

pub fn matrix_from_euler(e: [f64; 3]) -> Matrix3<f64> {
    Rotation3::from_euler_angles(e[0], e[1], e[2]).into_inner()
}

/// A pose from x, y, z (m) and roll, pitch, yaw (deg).
pub fn pose(xyz: [f64; 3], rpy_deg: [f64; 3]) -> Isometry3<f64> {
    let r = Rotation3::from_matrix_unchecked(matrix_from_euler(rpy_deg.map(f64::to_radians)));
    Isometry3::from_parts(Translation3::from(Vector3::from(xyz)), UnitQuaternion::from_rotation_matrix(&r))
}

/// x, y, z (m) and roll, pitch, yaw (deg) of a pose: the six numbers every CSV and JSON
/// file of posewatch writes for one.
pub fn six(p: &Isometry3<f64>) -> [f64; 6] {
    let e = euler_from_matrix(p.rotation.to_rotation_matrix().matrix());
    let t = p.translation.vector;
    [t.x, t.y, t.z, e[0].to_degrees(), e[1].to_degrees(), e[2].to_degrees()]
}

/// A Rodrigues rotation vector (axis × angle) as a matrix, and back.
pub fn matrix_from_rvec(r: [f64; 3]) -> Matrix3<f64> {
    Rotation3::new(Vector3::from(r)).into_inner()
}

pub fn rvec_from_matrix(r: &Matrix3<f64>) -> [f64; 3] {
    let v = Rotation3::from_matrix_unchecked(*r).scaled_axis();
    [v.x, v.y, v.z]
}

/// An angle wrapped to (-180°, 180°], in degrees.
pub fn wrap_deg(a: f64) -> f64 {
    let w = (a + 180.0).rem_euclid(360.0) - 180.0;
    if w == -180.0 {
        180.0
    } else {
        w
    }
}

/// The angle (rad) of the rotation between two rotation matrices.
pub fn angle_between(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
    let d = a.transpose() * b;
    ((d.trace() - 1.0) / 2.0).clamp(-1.0, 1.0).acos()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn euler_round_trip_matches_the_convention() {
        let e = [0.3, -0.2, 1.1];
        let r = matrix_from_euler(e);
        // Rz(yaw)·Ry(pitch)·Rx(roll), written out.
        let rx = Rotation3::from_axis_angle(&Vector3::x_axis(), e[0]);
        let ry = Rotation3::from_axis_angle(&Vector3::y_axis(), e[1]);
        let rz = Rotation3::from_axis_angle(&Vector3::z_axis(), e[2]);
        assert!(((rz * ry * rx).into_inner() - r).norm() < 1e-12);
        let back = euler_from_matrix(&r);
        for k in 0..3 {
            assert!((back[k] - e[k]).abs() < 1e-12);
        }
        let rv = rvec_from_matrix(&r);
        assert!((matrix_from_rvec(rv) - r).norm() < 1e-12);
    }

    #[test]
    fn wraps_to_half_open_interval() {
        assert_eq!(wrap_deg(180.0), 180.0);
        assert_eq!(wrap_deg(-180.0), 180.0);
        assert!((wrap_deg(190.0) + 170.0).abs() < 1e-12);
    }
}
