//! The standard flight-test scene of the synthetic world: the camera on a short post below the
//! simulated drone's hover point, looking up, and the board under the drone.
//!
//! The drone's body pose is built here from its NED position and roll, pitch, yaw by
//! multiplying the three elementary rotations out by hand, not with the flight domain's
//! [`crate::flight::frames::body_pose`]: the comparison is tested against these scenes, and a
//! frame convention shared by both would cancel out of the test.

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};

use crate::maths::geometry::pose;
use crate::vision::board::Board;

#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    pub launch_camera: Isometry3<f64>,
    pub body_board: Isometry3<f64>,
}

impl Scene {
    /// The camera 0.15 m above the ground under the hover point of [`crate::synthetic::quad_sim::truth`]
    /// (1.5 m north, 0.3 m east, 1.5 m up), 1.5 m from the launch point, looking up, tilted
    /// about 1°, its image turned so that the drone's yaws of 0–45° are ±22.5° in the image; the
    /// board centred 8 cm under the body, its face down.
    pub fn standard(board: &Board) -> Scene {
        let c = board.centre();
        Scene {
            launch_camera: pose([1.5, 0.3, -0.15], [0.0, 0.0, 22.5]) * pose([0.0; 3], [181.0, 1.0, 0.0]),
            body_board: pose([-c[0], c[1], 0.08], [180.0, 0.0, 0.0]),
        }
    }

    /// T_camera_board when the drone is at `launch_body`.
    pub fn camera_board(&self, launch_body: &Isometry3<f64>) -> Isometry3<f64> {
        self.launch_camera.inverse() * launch_body * self.body_board
    }
}

/// T_launch_body from a NED position (m) and roll, pitch, yaw (rad), as MAVLink defines them:
/// R = Rz(yaw)·Ry(pitch)·Rx(roll), which takes body (FRD) vectors into NED.
pub fn launch_body(ned: [f64; 3], rpy: [f64; 3]) -> Isometry3<f64> {
    let (sr, cr) = rpy[0].sin_cos();
    let (sp, cp) = rpy[1].sin_cos();
    let (sy, cy) = rpy[2].sin_cos();
    #[rustfmt::skip]
    let r = Matrix3::new(
        cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr,
        sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr,
        -sp,     cp * sr,                cp * cr,
    );
    Isometry3::from_parts(
        Translation3::from(Vector3::from(ned)),
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r)),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::maths::geometry::six;

    /// The standard scene shows the board face-on to the camera (its normal within 10° of
    /// the optical axis) 1.2–1.5 m away, with its yaw in the image within ±25° over the
    /// seed's yaw steps.
    #[test]
    fn the_camera_sees_the_board_face_on_from_below() {
        let board = Board::parse("4x5", 0.1, false).unwrap();
        let scene = Scene::standard(&board);
        for t in (0..360).map(|k| k as f64 * 0.1) {
            let (ned, rpy) = crate::synthetic::quad_sim::Hover::SWAYING.truth(t);
            let cb = scene.camera_board(&launch_body(ned, rpy));
            let normal = cb.rotation * Vector3::z();
            assert!(normal.z > 10f64.to_radians().cos(), "t {t}: board normal {normal:?}");
            let centre = cb * nalgebra::Point3::from(Vector3::from(board.centre()));
            assert!((1.2..1.5).contains(&centre.coords.norm()), "t {t}: {} m", centre.coords.norm());
            assert!(six(&cb)[5].abs() < 25.0, "t {t}: yaw {}", six(&cb)[5]);
        }
        // The whole printed board stays in a 640×480 view (fx 554) with 10 px to spare.
        let cam = crate::vision::camera::Camera {
            width: 640,
            height: 480,
            fx: 554.256,
            fy: 554.256,
            cx: 320.0,
            cy: 240.0,
            dist: vec![0.0; 5],
            readout_ms: 0.0,
        };
        let (s, w, h) = (board.square_m, board.cols as f64, board.rows as f64);
        let mut worst = f64::INFINITY;
        for t in (0..720).map(|k| k as f64 * 0.05) {
            let (ned, rpy) = crate::synthetic::quad_sim::Hover::SWAYING.truth(t);
            let cb = scene.camera_board(&launch_body(ned, rpy));
            for corner in [[-s, -s], [w * s, -s], [-s, h * s], [w * s, h * s]] {
                let p = cam.project(&(cb * nalgebra::Point3::new(corner[0], corner[1], 0.0)).coords).unwrap();
                worst = worst.min(p[0]).min(p[1]).min(640.0 - p[0]).min(480.0 - p[1]);
            }
        }
        assert!(worst > 10.0, "the board comes within {worst:.0} px of the image edge");
    }

    /// A yaw of 90° turns the body's forward axis to east; a pitch of 90° (nose up) turns it
    /// to up, which is −down; a roll of 90° (right wing down) turns the body's right axis down.
    #[test]
    fn launch_body_follows_mavlink_conventions() {
        let d = std::f64::consts::FRAC_PI_2;
        let near = |a: Vector3<f64>, b: Vector3<f64>| assert!((a - b).norm() < 1e-12, "{a:?} != {b:?}");
        near(launch_body([0.0; 3], [0.0, 0.0, d]).rotation * Vector3::x(), Vector3::y());
        near(launch_body([0.0; 3], [0.0, d, 0.0]).rotation * Vector3::x(), -Vector3::z());
        near(launch_body([0.0; 3], [d, 0.0, 0.0]).rotation * Vector3::y(), Vector3::z());
        near(launch_body([1.0, 2.0, 3.0], [0.0; 3]).translation.vector, Vector3::new(1.0, 2.0, 3.0));
    }
}
