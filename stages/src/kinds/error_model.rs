//! `error-model`: every camera pose gets σ of its error from the study's model, and a band
//! of ±`band_sigma`·σ (seed §4, Figure 5.2); see [`crate::study::error_model`] for what σ is. Poses
//! outside the range the model was trained on get the model's extrapolated band and are
//! marked so (`in_range = 0`, `extrapolated = 1`), or are dropped with `outside = "drop"`. A model of another board or camera is refused when the stage is built,
//! unless `allow_other_board`. What the model was applied to is written to the run's folder as it
//! starts ([`ModelNote`]: model.json, or model.STAGE.json for each of several). No allocation
//! per pose.

use posewatch_engine::error::StageError;
use posewatch_engine::stage::params::{Choices, FilePath, OneOf};
use posewatch_engine::stage::ports::{In, Out, PortSpec};
use posewatch_engine::stage::spec::{BuildContext, StageKind};
use posewatch_engine::stage::{Input, Outputs, StageImpl, Worker};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use serde_inline_default::serde_inline_default;

use crate::messages::{Banded, Pose};
use crate::study::error_model::{inputs, Bander, ModelNote};
use crate::study::motion::Track;
use crate::study::sample::MeasuredWith;
use crate::vision::board::{Board, BoardSize};
use crate::vision::camera::Camera;

pub const POSES: In<Pose> = In::new(0, "poses");
pub const BANDS: Out<Banded> = Out::new(0, "bands");

/// The parameters of `error-model`.
#[serde_inline_default]
#[derive(Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ErrorModelParams {
    /// error_model.json from `posewatch study accuracy`
    pub model: FilePath,
    /// the camera file the poses were solved with (checked against the model's)
    pub camera: FilePath,
    /// the board's inner corners, COLSxROWS (checked against the model's)
    pub board: BoardSize,
    /// square size, metres
    pub square: f64,
    /// use a model measured with another board or camera anyway
    #[serde(default)]
    pub allow_other_board: bool,
    /// half-width of the band in standard deviations of the camera's error
    #[serde_inline_default(2.0)]
    pub band_sigma: f64,
    /// poses outside the model's training range: give them the model's extrapolated band, marked (extrapolated = 1), or drop them
    #[serde(default)]
    pub outside: OneOf<Outside>,
}

/// What becomes of a pose outside the model's training range: banded by extrapolation and
/// marked, or dropped.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Outside {
    Mark,
    Drop,
}

impl Choices for Outside {
    const CHOICES: &'static [(&'static str, Outside)] = &[("mark", Outside::Mark), ("drop", Outside::Drop)];
}

pub struct ErrorModelStage {
    bander: Bander,
    /// The board's image speed, from each found pose and the one before it.
    track: Track,
    drop_outside: bool,
    outside: u64,
    banded: u64,
}

impl StageKind for ErrorModelStage {
    const NAME: &'static str = "error-model";
    const DOC: &'static str =
        "each camera pose with σ of its error and its band (x, y, z in m; roll, pitch, yaw in deg)";
    const INPUTS: &'static [PortSpec] = &[POSES.spec()];
    const OUTPUTS: &'static [PortSpec] = &[BANDS.spec()];
    type Params = ErrorModelParams;

    fn build(ctx: &BuildContext, p: ErrorModelParams) -> Result<StageImpl, StageError> {
        let board = Board::new(p.board, p.square, true).map_err(StageError::config)?;
        let camera = Camera::load(p.camera.as_path()).map_err(StageError::config)?;
        let measured_with = MeasuredWith::of(&board, &camera);
        let bander = Bander::load(p.model.as_path(), p.band_sigma, &measured_with, p.allow_other_board)
            .map_err(StageError::config)?;
        if let Some(d) = &bander.other_board {
            eprintln!("error-model: warning: the model was measured with {d}; allowed by allow_other_board");
        }
        let note = ModelNote {
            model: p.model.as_path().display().to_string(),
            other_board: bander.other_board.clone(),
            measured_with,
        };
        let path = ctx.out_dir.join(ModelNote::file_name(ctx.stage));
        std::fs::write(&path, serde_json::to_string_pretty(&note).unwrap_or_default())
            .map_err(|e| StageError::output(format!("{}: {e}", path.display())))?;
        Ok(StageImpl::Worker(Box::new(ErrorModelStage {
            track: bander.track(),
            bander,
            drop_outside: p.outside.get() == Outside::Drop,
            outside: 0,
            banded: 0,
        })))
    }
}

impl Worker for ErrorModelStage {
    fn process(&mut self, input: &Input, out: &mut Outputs) -> Result<(), StageError> {
        let pose = input.read(POSES)?;
        if pose.found == 0 {
            return out
                .send(BANDS, &Banded { pose: *pose, band: [0.0; 6], sigma: [0.0; 6], in_range: 0, extrapolated: 0 });
        }
        let speed = self.track.next(pose.tag.t_s, &inputs(pose));
        let banded = self.bander.band(pose, speed);
        if banded.in_range == 0 {
            self.outside += 1;
            if self.drop_outside {
                return Ok(());
            }
        }
        self.banded += 1;
        out.send(BANDS, &banded)
    }

    fn counters(&self) -> Vec<(&'static str, u64)> {
        vec![("banded", self.banded), ("extrapolated", self.outside)]
    }
}
