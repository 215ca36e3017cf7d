//! `error-model`: every camera pose gets σ of its error from the study's model, and a band
//! of ±`band_sigma`·σ (seed §4, Figure 5.2); see [`crate::study::error_model`] for what σ is. Poses
//! outside the range the model was trained on are marked (`in_range = 0`), or dropped with
//! `outside = "drop"`. A model of another board or camera is refused when the stage is built,
//! unless `allow_other_board`. No allocation per pose.

use posewatch_engine::spec::{BuildContext, KindSpec, ParamSpec, ParamType, PortSpec};
use posewatch_engine::stage::{Input, Outputs, StageError, StageImpl, Worker};

use crate::vision::board::Board;
use crate::vision::camera::Camera;
use crate::study::error_model::{Bander, MeasuredWith};
use crate::messages::{Banded, Pose, BANDED, POSE};

pub const SPEC: KindSpec = KindSpec {
    name: "error-model",
    doc: "each camera pose with σ of its error and its band (x, y, z in m; roll, pitch, yaw in deg)",
    params: &[
        ParamSpec { name: "model", ty: ParamType::Path, default: None, doc: "error_model.json from `posewatch study accuracy`" },
        ParamSpec { name: "camera", ty: ParamType::Path, default: None, doc: "the camera file the poses were solved with (checked against the model's)" },
        ParamSpec { name: "board", ty: ParamType::Str, default: None, doc: "the board's inner corners, COLSxROWS (checked against the model's)" },
        ParamSpec { name: "square", ty: ParamType::Float, default: None, doc: "square size, metres" },
        ParamSpec { name: "allow_other_board", ty: ParamType::Bool, default: Some("false"), doc: "use a model measured with another board or camera anyway" },
        ParamSpec { name: "band_sigma", ty: ParamType::Float, default: Some("2.0"), doc: "half-width of the band in standard deviations of the camera's error" },
        ParamSpec { name: "outside", ty: ParamType::OneOf(&["mark", "drop"]), default: Some("\"mark\""), doc: "poses outside the model's training range: mark them (in_range = 0) or drop them" },
    ],
    inputs: &[PortSpec { name: "poses", msg: POSE }],
    outputs: &[PortSpec { name: "bands", msg: BANDED }],
    check: None,
    build,
};

/// The board and camera of a pipeline, as an error model records its own.
pub fn measured_with(board: &Board, camera: &Camera) -> MeasuredWith {
    MeasuredWith { board_cols: board.cols, board_rows: board.rows, square_m: board.square_m, image_width: camera.width, image_height: camera.height, fx: camera.fx, fy: camera.fy }
}

pub struct ErrorModelStage {
    bander: Bander,
    drop_outside: bool,
    outside: u64,
    banded: u64,
}

fn build(ctx: &BuildContext) -> Result<StageImpl, String> {
    let p = ctx.params;
    let board = Board::parse(p.str("board"), p.float("square"), true)?;
    let camera = Camera::load(&p.path("camera"))?;
    let bander = Bander::load(&p.path("model"), p.float("band_sigma"), &measured_with(&board, &camera), p.bool("allow_other_board"))?;
    if let Some(d) = &bander.other_board {
        eprintln!("error-model: warning: the model was measured with {d}; allowed by allow_other_board");
    }
    Ok(StageImpl::Worker(Box::new(ErrorModelStage { bander, drop_outside: p.str("outside") == "drop", outside: 0, banded: 0 })))
}

impl Worker for ErrorModelStage {
    fn process(&mut self, input: &Input, out: &mut Outputs) -> Result<(), StageError> {
        let pose: &Pose = input.pod()?;
        if pose.found == 0 {
            return out.send_pod(0, &Banded { pose: *pose, band: [0.0; 6], sigma: [0.0; 6], in_range: 0, _pad: 0 });
        }
        let banded = self.bander.band(pose);
        if banded.in_range == 0 {
            self.outside += 1;
            if self.drop_outside {
                return Ok(());
            }
        }
        self.banded += 1;
        out.send_pod(0, &banded)
    }

    fn counters(&self) -> Vec<(&'static str, u64)> {
        vec![("banded", self.banded), ("outside_range", self.outside)]
    }
}
