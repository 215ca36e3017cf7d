//! The camera system's error model as `posewatch study accuracy` writes it and the
//! `error-model` stage reads it: two RBF networks (seed §4.2, Figure 4.2) from the camera's
//! pose (x, y, z in m; roll, pitch, yaw in deg of T_camera_board) to the expected size of its
//! error, in position (m) and in orientation (deg), with the range of poses they were
//! trained on (outside it the networks extrapolate, and their bands mean nothing).

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::rbf::Network;

pub const FORMAT: &str = "posewatch-error-model";
pub const VERSION: u32 = 1;
pub const INPUTS: [&str; 6] = ["cam_tx_m", "cam_ty_m", "cam_tz_m", "cam_roll_deg", "cam_pitch_deg", "cam_yaw_deg"];

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Range {
    pub min: [f64; 6],
    pub max: [f64; 6],
}

impl Range {
    pub fn contains(&self, x: &[f64; 6]) -> bool {
        x.iter().zip(self.min.iter().zip(&self.max)).all(|(v, (lo, hi))| v >= lo && v <= hi)
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Model {
    pub outputs: [String; 3],
    pub network: Network,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ErrorModel {
    pub format: String,
    pub version: u32,
    pub inputs: [String; 6],
    /// `absolute`: the networks predict |error| (its expected size, what a band needs);
    /// `signed`: the error itself (its bias).
    pub targets: String,
    pub training_range: Range,
    pub position: Model,
    pub orientation: Model,
}

impl ErrorModel {
    pub fn load(path: &Path) -> Result<ErrorModel, String> {
        let name = path.display();
        let text = std::fs::read_to_string(path).map_err(|e| format!("{name}: {e}"))?;
        let value: serde_json::Value = serde_json::from_str(&text).map_err(|e| format!("{name}:{}:{}: not JSON: {e}", e.line(), e.column()))?;
        let (format, version) = (value.get("format").and_then(|v| v.as_str()), value.get("version").and_then(|v| v.as_u64()));
        if format != Some(FORMAT) {
            return Err(format!("{name}: format {format:?}: expected \"{FORMAT}\" (a model from `posewatch study accuracy`)"));
        }
        if version != Some(VERSION as u64) {
            return Err(format!("{name}: model version {version:?}: this posewatch reads version {VERSION}; train it again with this version's `posewatch study accuracy`"));
        }
        serde_json::from_value(value).map_err(|e| format!("{name}: {e}"))
    }
}
