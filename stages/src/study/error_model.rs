//! The camera system's error model as `posewatch study accuracy` writes it, and the σ it
//! gives one pose: what the `error-model` stage and `posewatch bands` both run.
//!
//! The error is the study's (docs/method.md): translation t_cam − t_ref in the camera frame (m);
//! rotation the Euler angles of R_ref⁻¹·R_cam, a perturbation in the board frame (deg).
//!
//! Each pose already knows the error its corners' pixel noise gives it: the σ of its own
//! covariance, σ_pose. What that cannot see is the systematic part the study measures against
//! motion capture (calibration, board flatness, lighting). So the model multiplies:
//!
//!   σ_d(x) = scale_d · σ_pose,d · m_d(v) · exp(f_d(x))
//!
//! where f = (f_x, f_y, f_z) and (f_roll, f_pitch, f_yaw) are the seed's two RBF networks
//! (§4.2, Figure 4.2) over the six pose inputs x, trained on ln(|e_d| / σ_pose,d), and
//! `scale_d` is calibrated on held-out blocks of time so that ±2σ holds 95.4 % of the
//! camera's errors there. m_d(v) ≥ 1 widens the pose's σ for the board's image speed v
//! ([`crate::study::motion`]; 1 in a model whose training showed no growth with speed). σ is
//! positive by construction.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::messages::{Banded, Pose};
use crate::study::extrapolation::Extrapolation;
use crate::study::motion::{Motion, Track};
use crate::study::rbf::Network;
use crate::study::sample::MeasuredWith;

pub const FORMAT: &str = "posewatch-error-model";
pub const VERSION: u32 = 4;
/// The oldest version this posewatch reads: version 3 is version 4 without `motion`, a model
/// of the pose alone.
pub const OLDEST_VERSION: u32 = 3;

pub use super::domain::Range;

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
    pub measured_with: MeasuredWith,
    /// The box of pose space the networks were trained in (x, y, z in m; roll, pitch, yaw
    /// in deg of T_camera_board).
    pub training_range: Range,
    /// The band of a pose outside that box.
    pub extrapolation: Extrapolation,
    /// f_x, f_y, f_z and f_roll, f_pitch, f_yaw: ln(|e| / σ_pose) per dimension.
    pub position: Model,
    pub orientation: Model,
    /// scale_d, calibrated on held-out data.
    pub scale: [f64; 6],
    /// σ of the study's own calibration of the camera (its refined intrinsics): an error
    /// there is a bias of every later session's poses, which the study's errors cannot show
    /// (they were measured with the intrinsics fitted to them), so the band adds it.
    pub intrinsics_sigma: IntrinsicsSigma,
    /// The factor on σ_pose for the board's image speed (absent in version 3: none).
    #[serde(default)]
    pub motion: Motion,
}

/// One standard deviation of each intrinsic the study refined, pixels (0: not refined).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct IntrinsicsSigma {
    pub fx_px: f64,
    pub fy_px: f64,
    pub cx_px: f64,
    pub cy_px: f64,
}

impl IntrinsicsSigma {
    /// σ of a pose's error (m, deg, in the one definition) from the intrinsics' error, to
    /// first order, for a camera of focal lengths `fx`, `fy`. A focal length off by δ leaves
    /// the board's image as it is only with the board δ/f further away: the range scales. A
    /// principal point off by δ turns every ray by δ/f: the board moves sideways by its
    /// range times that, and turns with it (in the board's frame, as the error's rotation is).
    pub fn pose_sigma(&self, fx: f64, fy: f64, pose: &Pose) -> [f64; 6] {
        let z = pose.tvec[2].abs();
        let (ax, ay) = (self.cx_px / fx, self.cy_px / fy);
        let r = nalgebra::Rotation3::new(nalgebra::Vector3::from(pose.rvec));
        // The rays' turn, in the camera frame: about y for cx, about x for cy; into the board's.
        let turn: [f64; 3] =
            std::array::from_fn(|i| ((r[(0, i)] * ay).powi(2) + (r[(1, i)] * ax).powi(2)).sqrt().to_degrees());
        [z * ax, z * ay, z * (self.fx_px / fx).max(self.fy_px / fy), turn[0], turn[1], turn[2]]
    }

    fn check(&self) -> Result<(), String> {
        let all = [self.fx_px, self.fy_px, self.cx_px, self.cy_px];
        if all.iter().any(|v| !(v.is_finite() && *v >= 0.0)) {
            return Err(format!("intrinsics_sigma {all:?}: expected four σ in pixels, each 0 or more"));
        }
        Ok(())
    }
}

impl ErrorModel {
    pub fn load(path: &Path) -> Result<ErrorModel, String> {
        let name = path.display();
        let text = std::fs::read_to_string(path).map_err(|e| format!("{name}: {e}"))?;
        let value: serde_json::Value =
            serde_json::from_str(&text).map_err(|e| format!("{name}:{}:{}: not JSON: {e}", e.line(), e.column()))?;
        let (format, version) =
            (value.get("format").and_then(|v| v.as_str()), value.get("version").and_then(|v| v.as_u64()));
        if format != Some(FORMAT) {
            return Err(format!(
                "{name}: format {format:?}: expected \"{FORMAT}\" (a model from `posewatch study accuracy`)"
            ));
        }
        if !version.is_some_and(|v| (OLDEST_VERSION as u64..=VERSION as u64).contains(&v)) {
            return Err(format!("{name}: model version {version:?}: this posewatch reads versions {OLDEST_VERSION} to {VERSION}; train it again with this version's `posewatch study accuracy`"));
        }
        let model: ErrorModel = serde_json::from_value(value).map_err(|e| {
            format!("{name}: {e}: expected what `posewatch study accuracy` writes (format {FORMAT} version {VERSION})")
        })?;
        if model.scale.iter().any(|s| !(s.is_finite() && *s > 0.0)) {
            return Err(format!("{name}: scale {:?}: expected six positive numbers", model.scale));
        }
        let r = &model.training_range;
        if (0..6).any(|d| !(r.min[d].is_finite() && r.max[d].is_finite() && r.min[d] <= r.max[d])) {
            return Err(format!(
                "{name}: training_range {:?} to {:?}: expected six finite ranges, each min ≤ max",
                r.min, r.max
            ));
        }
        model.extrapolation.check().map_err(|e| format!("{name}: {e}"))?;
        model.intrinsics_sigma.check().map_err(|e| format!("{name}: {e}"))?;
        model.motion.check().map_err(|e| format!("{name}: {e}"))?;
        Ok(model)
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
    input_map: Option<crate::study::rbf::MinMax>,
    target_map: Option<crate::study::rbf::MinMax>,
}

impl Compiled {
    pub fn new(n: &Network) -> Result<Compiled, String> {
        if n.bias.len() != 3
            || n.centres.iter().any(|c| c.len() != 6)
            || n.weights.iter().any(|w| w.len() != n.centres.len())
        {
            return Err(format!(
                "a network of {} outputs and {}-dimensional centres: expected 3 outputs over the 6 pose inputs",
                n.bias.len(),
                n.centres.first().map_or(0, Vec::len)
            ));
        }
        Ok(Compiled {
            centres: n.centres.iter().flatten().copied().collect(),
            weights: n.weights.iter().flatten().copied().collect(),
            bias: [n.bias[0], n.bias[1], n.bias[2]],
            b: crate::study::rbf::SPREAD_CONSTANT / n.spread,
            neurons: n.centres.len(),
            input_map: n.input_map.clone(),
            target_map: n.target_map.clone(),
        })
    }

    /// The network's outputs for one pose, as [`Network::predict`] computes them.
    pub fn predict(&self, x: &[f64; 6]) -> [f64; 3] {
        let map = |m: &Option<crate::study::rbf::MinMax>, r: usize, v: f64, forward: bool| match m {
            Some(m) if m.max[r] > m.min[r] => {
                let span = m.max[r] - m.min[r];
                if forward {
                    2.0 * (v - m.min[r]) / span - 1.0
                } else {
                    (v + 1.0) * span / 2.0 + m.min[r]
                }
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

/// The network inputs of a pose: x, y, z (m) and roll, pitch, yaw (deg) of T_camera_board.
pub fn inputs(pose: &Pose) -> [f64; 6] {
    [
        pose.tvec[0],
        pose.tvec[1],
        pose.tvec[2],
        pose.euler[0].to_degrees(),
        pose.euler[1].to_degrees(),
        pose.euler[2].to_degrees(),
    ]
}

/// A pose's own σ in the model's units (m, deg) from its covariance (row-major, m and rad):
/// the square roots of the diagonal, floored so that a degenerate covariance cannot give a
/// zero band.
pub fn pose_sigma(cov: &[f64; 36]) -> [f64; 6] {
    std::array::from_fn(|k| {
        let s = cov[k * 7].max(0.0).sqrt();
        if k < 3 {
            s.max(1e-7)
        } else {
            s.to_degrees().max(1e-5)
        }
    })
}

/// σ of one pose's error from a model's parts: what both the stage and the study's
/// held-out checks call, so that they cannot disagree.
pub fn sigma_of(scale: &[f64; 6], pose_sigma: &[f64; 6], f: &[f64; 6]) -> [f64; 6] {
    std::array::from_fn(|k| scale[k] * pose_sigma[k] * f[k].exp())
}

/// Where a pose lies for the model: inside the box it was trained in, or outside it with an
/// extrapolated band.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Domain {
    InRange,
    Extrapolated,
}

/// What an error model was applied to in a run, as the run's folder records it (written by
/// each `error-model` stage as it starts): the model, what differs between its board and
/// camera and the run's (if the user allowed a model of another), and the run's board and
/// camera, so that the report can say so and the flights of a campaign can be checked alike.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelNote {
    pub model: String,
    pub other_board: Option<String>,
    pub measured_with: MeasuredWith,
}

impl ModelNote {
    /// `model.json` for the stage every one-post graph names `error-model`, and
    /// `model.STAGE.json` for each of several.
    pub fn file_name(stage: &str) -> String {
        if stage == "error-model" {
            "model.json".into()
        } else {
            format!("model.{stage}.json")
        }
    }

    /// Every note in the folder `dir` (none if it has none), in file-name order; a note that
    /// cannot be read is an error naming it.
    pub fn read_all(dir: &Path) -> Result<Vec<ModelNote>, String> {
        let Ok(entries) = std::fs::read_dir(dir) else { return Ok(Vec::new()) };
        let mut files: Vec<std::path::PathBuf> = entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| {
                let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("");
                name == "model.json" || (name.starts_with("model.") && name.ends_with(".json"))
            })
            .collect();
        files.sort();
        files
            .iter()
            .map(|f| {
                let text = std::fs::read_to_string(f).map_err(|e| format!("{}: {e}", f.display()))?;
                serde_json::from_str(&text).map_err(|e| {
                    format!(
                        "{}: {e}; expected what an error-model stage writes (model, other_board, measured_with)",
                        f.display()
                    )
                })
            })
            .collect()
    }
}

/// The band of one pose: what the `error-model` stage computes, and `posewatch bands`.
pub struct Bander {
    position: Compiled,
    orientation: Compiled,
    range: Range,
    extrapolation: Extrapolation,
    scale: [f64; 6],
    motion: Motion,
    intrinsics: (IntrinsicsSigma, f64, f64),
    measured_with: MeasuredWith,
    band_sigma: f64,
    /// What differs between the model's board and camera and the ones it is applied with,
    /// if the user allowed it.
    pub other_board: Option<String>,
}

impl Bander {
    /// The model at `path`, for poses of `used` (the board and camera they came from). A
    /// model of another board or camera is refused unless `allow_other` is set.
    pub fn load(path: &Path, band_sigma: f64, used: &MeasuredWith, allow_other: bool) -> Result<Bander, String> {
        let model = ErrorModel::load(path)?;
        if !(band_sigma.is_finite() && band_sigma > 0.0) {
            return Err(format!("band_sigma {band_sigma}: expected a positive number of standard deviations"));
        }
        let other_board = model.measured_with.differs(used);
        if let (Some(d), false) = (&other_board, allow_other) {
            return Err(format!("{}: the model was measured with {d}: its bands do not hold for another board or camera; run a study with this one, or pass --allow-other-board (allow_other_board = true) to use it anyway", path.display()));
        }
        let compile = |n| Compiled::new(n).map_err(|e| format!("{}: {e}", path.display()));
        Ok(Bander {
            position: compile(&model.position.network)?,
            orientation: compile(&model.orientation.network)?,
            range: model.training_range,
            extrapolation: model.extrapolation,
            scale: model.scale,
            motion: model.motion,
            intrinsics: (model.intrinsics_sigma, model.measured_with.fx, model.measured_with.fy),
            measured_with: used.clone(),
            band_sigma,
            other_board,
        })
    }

    pub fn range(&self) -> &Range {
        &self.range
    }

    /// The model's σ at pose inputs `x` for a pose of σ `pose_sigma`.
    fn at(&self, x: &[f64; 6], pose_sigma: &[f64; 6]) -> [f64; 6] {
        let (p, o) = (self.position.predict(x), self.orientation.predict(x));
        sigma_of(&self.scale, pose_sigma, &[p[0], p[1], p[2], o[0], o[1], o[2]])
    }

    /// The board's image speed from consecutive poses, in the pixels of the camera the poses
    /// come from (the model's knees are speeds of the smear and shear in the image).
    pub fn track(&self) -> Track {
        Track::new(&self.measured_with)
    }

    /// σ of the camera's error for a found pose (m, deg) whose board moved across the image at
    /// `speed` (px/s, from [`Bander::track`]; None: not known), and where it lies: inside the
    /// training range, or outside with the model's extrapolation. The calibration's own
    /// error is added to either.
    pub fn sigma(&self, pose: &Pose, speed: Option<f64>) -> ([f64; 6], Domain) {
        let x = inputs(pose);
        let own = self.motion.widen(&pose_sigma(&pose.cov), speed);
        let (model, domain) = if self.range.contains(&x) {
            (self.at(&x, &own), Domain::InRange)
        } else {
            let nearest = self.at(&self.range.clamp(&x), &own);
            (self.extrapolation.sigma(&own, &nearest, self.range.outside_by(&x)), Domain::Extrapolated)
        };
        let (sigma, fx, fy) = &self.intrinsics;
        let calibration = sigma.pose_sigma(*fx, *fy, pose);
        (std::array::from_fn(|d| model[d].hypot(calibration[d])), domain)
    }

    pub fn band(&self, pose: &Pose, speed: Option<f64>) -> Banded {
        let (sigma, domain) = self.sigma(pose, speed);
        let in_range = domain == Domain::InRange;
        Banded {
            pose: *pose,
            band: sigma.map(|s| s * self.band_sigma),
            sigma,
            in_range: in_range as u32,
            extrapolated: !in_range as u32,
        }
    }
}
