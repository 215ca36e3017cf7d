//! The geometry of a flight test (seed Chapter 5): the board fixed under the drone, the
//! camera on a short post below the hover point, looking up, and the drone's launch frame
//! (north-east-down, where it took off) metres away from the camera.
//!
//! Frames: T_launch_body is the drone's pose (NED, FRD body, as MAVLink gives it),
//! T_body_board the board mount (measured with a ruler), T_launch_camera the camera's pose in
//! the launch frame (the unknown the comparison estimates).

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

use crate::vision::board::Board;
use crate::maths::geometry::{pose, six};

/// Parses `X,Y,Z,ROLL,PITCH,YAW` (m, deg): the `--board-mount` form.
pub fn parse_pose(s: &str) -> Result<Isometry3<f64>, String> {
    let v: Vec<f64> = s.split(',').map(|x| x.trim().parse::<f64>()).collect::<Result<_, _>>().map_err(|_| format!("`{s}`: expected X,Y,Z,ROLL,PITCH,YAW in metres and degrees"))?;
    if v.len() != 6 || v.iter().any(|x| !x.is_finite()) {
        return Err(format!("`{s}`: expected six numbers X,Y,Z,ROLL,PITCH,YAW in metres and degrees"));
    }
    Ok(pose([v[0], v[1], v[2]], [v[3], v[4], v[5]]))
}

pub fn format_pose(p: &Isometry3<f64>) -> String {
    six(p).iter().map(|v| format!("{:.6}", v)).collect::<Vec<_>>().join(",")
}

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

/// The drone's pose from MAVLink's NED position (m) and roll, pitch, yaw (rad).
pub fn body_pose(ned: [f64; 3], rpy: [f64; 3]) -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::from(Vector3::from(ned)), UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The standard scene shows the board face-on to the camera (its normal within 10° of
    /// the optical axis) 1.2–1.5 m away, with its yaw in the image within ±25° over the
    /// seed's yaw steps.
    #[test]
    fn the_camera_sees_the_board_face_on_from_below() {
        let board = Board::parse("4x5", 0.1, false).unwrap();
        let scene = Scene::standard(&board);
        for t in (0..360).map(|k| k as f64 * 0.1) {
            let (ned, rpy) = crate::synthetic::quad_sim::truth(t);
            let cb = scene.camera_board(&body_pose(ned, rpy));
            let normal = cb.rotation * Vector3::z();
            assert!(normal.z > 10f64.to_radians().cos(), "t {t}: board normal {normal:?}");
            let centre = cb * nalgebra::Point3::from(Vector3::from(board.centre()));
            assert!((1.2..1.5).contains(&centre.coords.norm()), "t {t}: {} m", centre.coords.norm());
            assert!(six(&cb)[5].abs() < 25.0, "t {t}: yaw {}", six(&cb)[5]);
        }
        // The whole printed board stays in a 640×480 view (fx 554) with 10 px to spare.
        let cam = crate::vision::camera::Camera { width: 640, height: 480, fx: 554.256, fy: 554.256, cx: 320.0, cy: 240.0, dist: vec![0.0; 5] };
        let (s, w, h) = (board.square_m, board.cols as f64, board.rows as f64);
        let mut worst = f64::INFINITY;
        for t in (0..720).map(|k| k as f64 * 0.05) {
            let (ned, rpy) = crate::synthetic::quad_sim::truth(t);
            let cb = scene.camera_board(&body_pose(ned, rpy));
            for corner in [[-s, -s], [w * s, -s], [-s, h * s], [w * s, h * s]] {
                let p = cam.project(&(cb * nalgebra::Point3::new(corner[0], corner[1], 0.0)).coords).unwrap();
                worst = worst.min(p[0]).min(p[1]).min(640.0 - p[0]).min(480.0 - p[1]);
            }
        }
        assert!(worst > 10.0, "the board comes within {worst:.0} px of the image edge");
        let p = parse_pose("0.1,-0.2,0.3,10,20,30").unwrap();
        assert!((parse_pose(&format_pose(&p)).unwrap().inverse() * p).translation.vector.norm() < 1e-9);
        assert!(parse_pose("1,2,3").is_err());
    }
}
