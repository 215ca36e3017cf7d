//! Scripted board motion for the synthetic source: the exact pose at every instant, so that
//! what the pipeline measures can be checked against the truth.

use nalgebra::{Matrix3, Vector3};

use crate::board::Board;
use crate::geometry::matrix_from_euler;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Trajectory {
    /// A board under a hovering drone, 1.0–1.6 m from the camera, swaying a little.
    Hover,
    /// The board turning ±40° in yaw while it drifts across the view.
    Orbit,
}

pub const TRAJECTORIES: &[&str] = &["hover", "orbit"];

impl Trajectory {
    pub fn parse(s: &str) -> Result<Trajectory, String> {
        match s {
            "hover" => Ok(Trajectory::Hover),
            "orbit" => Ok(Trajectory::Orbit),
            other => Err(format!("trajectory `{other}`: expected one of {}", TRAJECTORIES.join(", "))),
        }
    }

    /// T_camera_board at time `t` (s): rotation and the board origin in camera coordinates.
    /// The board faces the camera (its z axis points away from it) with its centre on a path.
    pub fn pose_at(&self, board: &Board, t: f64) -> (Matrix3<f64>, Vector3<f64>) {
        let s = |period: f64, phase: f64| (std::f64::consts::TAU * t / period + phase).sin();
        let (centre, euler_deg) = match self {
            Trajectory::Hover => (
                Vector3::new(0.12 * s(7.0, 0.0), 0.07 * s(5.0, 1.0), 1.3 + 0.25 * s(11.0, 0.5)),
                [10.0 * s(6.0, 0.3), 10.0 * s(8.0, 1.2), 15.0 * s(9.0, 0.0)],
            ),
            Trajectory::Orbit => (
                Vector3::new(0.2 * s(10.0, 0.0), 0.05 * s(6.0, 0.0), 1.5 + 0.2 * s(13.0, 0.0)),
                [5.0 * s(7.0, 0.0), 40.0 * s(10.0, 0.7), 10.0 * s(9.0, 0.0)],
            ),
        };
        let r = matrix_from_euler(euler_deg.map(f64::to_radians));
        let t = centre - r * Vector3::from(board.centre());
        (r, t)
    }
}
