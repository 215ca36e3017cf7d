//! The frames of a flight test (seed Chapter 5): the board fixed under the drone, the camera
//! somewhere near it, and the drone's launch frame (north-east-down, where it took off).
//!
//! Frames: T_launch_body is the drone's pose (NED, FRD body, as MAVLink gives it),
//! T_body_board the board mount (measured with a ruler), T_launch_camera the camera's pose in
//! the launch frame (the unknown the comparison estimates).

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

use crate::maths::geometry::{pose, six};

/// Parses `X,Y,Z,ROLL,PITCH,YAW` (m, deg): the `--board-mount` form.
pub fn parse_pose(s: &str) -> Result<Isometry3<f64>, String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|x| x.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| format!("`{s}`: expected X,Y,Z,ROLL,PITCH,YAW in metres and degrees"))?;
    if v.len() != 6 || v.iter().any(|x| !x.is_finite()) {
        return Err(format!("`{s}`: expected six numbers X,Y,Z,ROLL,PITCH,YAW in metres and degrees"));
    }
    Ok(pose([v[0], v[1], v[2]], [v[3], v[4], v[5]]))
}

/// A pose as a graph file writes it, `X,Y,Z,ROLL,PITCH,YAW` in metres and degrees: decoded
/// once, where the graph is read, keeping the text it was written as.
#[derive(Debug, Clone, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(try_from = "String", into = "String")]
pub struct PoseText {
    text: String,
    pub pose: Isometry3<f64>,
}

impl TryFrom<String> for PoseText {
    type Error = String;

    fn try_from(text: String) -> Result<PoseText, String> {
        Ok(PoseText { pose: parse_pose(&text)?, text })
    }
}

impl From<PoseText> for String {
    fn from(p: PoseText) -> String {
        p.text
    }
}

pub fn format_pose(p: &Isometry3<f64>) -> String {
    six(p).iter().map(|v| format!("{:.6}", v)).collect::<Vec<_>>().join(",")
}

/// The drone's pose from MAVLink's NED position (m) and roll, pitch, yaw (rad).
pub fn body_pose(ned: [f64; 3], rpy: [f64; 3]) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::from(Vector3::from(ned)),
        UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pose_survives_its_text_form() {
        let p = parse_pose("0.1,-0.2,0.3,10,20,30").unwrap();
        assert!((parse_pose(&format_pose(&p)).unwrap().inverse() * p).translation.vector.norm() < 1e-9);
        assert!(parse_pose("1,2,3").is_err());
    }
}
