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

/// A network laid out for evaluation without allocation: what the `error-model` stage runs
/// per pose.
#[derive(Debug, Clone, PartialEq)]
pub struct Compiled {
    /// Neuron centres, `dims` per neuron, in the network's (normalised) input space.
    centres: Vec<f64>,
    /// Output weights, one row of `neurons` per output.
    weights: Vec<f64>,
    bias: [f64; 3],
    b: f64,
    neurons: usize,
    input_map: Option<crate::rbf::MinMax>,
    target_map: Option<crate::rbf::MinMax>,
}

impl Compiled {
    pub fn new(n: &Network) -> Result<Compiled, String> {
        if n.bias.len() != 3 || n.centres.iter().any(|c| c.len() != 6) || n.weights.iter().any(|w| w.len() != n.centres.len()) {
            return Err(format!("a network of {} outputs and {}-dimensional centres: expected 3 outputs over the 6 pose inputs", n.bias.len(), n.centres.first().map_or(0, Vec::len)));
        }
        Ok(Compiled {
            centres: n.centres.iter().flatten().copied().collect(),
            weights: n.weights.iter().flatten().copied().collect(),
            bias: [n.bias[0], n.bias[1], n.bias[2]],
            b: crate::rbf::SPREAD_CONSTANT / n.spread,
            neurons: n.centres.len(),
            input_map: n.input_map.clone(),
            target_map: n.target_map.clone(),
        })
    }

    /// The network's outputs for one pose, as [`Network::predict`] computes them.
    pub fn predict(&self, x: &[f64; 6]) -> [f64; 3] {
        let map = |m: &Option<crate::rbf::MinMax>, r: usize, v: f64, forward: bool| match m {
            Some(m) if m.max[r] > m.min[r] => {
                let span = m.max[r] - m.min[r];
                if forward { 2.0 * (v - m.min[r]) / span - 1.0 } else { (v + 1.0) * span / 2.0 + m.min[r] }
            }
            _ => v,
        };
        let xn: [f64; 6] = std::array::from_fn(|r| map(&self.input_map, r, x[r], true));
        let mut y = self.bias;
        for i in 0..self.neurons {
            let c = &self.centres[6 * i..6 * i + 6];
            let d2: f64 = (0..6).map(|r| (c[r] - xn[r]).powi(2)).sum();
            let a = (-(d2.sqrt() * self.b).powi(2)).exp();
            for (o, out) in y.iter_mut().enumerate() {
                *out += self.weights[o * self.neurons + i] * a;
            }
        }
        std::array::from_fn(|o| map(&self.target_map, o, y[o], false))
    }
}
