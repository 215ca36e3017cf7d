//! `pose`: the board's pose from its corners (OpenCV PnP), T_camera_board in metres.

use posewatch_engine::error::StageError;
use posewatch_engine::stage::params::{Choices, FilePath, OneOf};
use posewatch_engine::stage::ports::{In, Out, PortSpec};
use posewatch_engine::stage::spec::{BuildContext, StageKind};
use posewatch_engine::stage::{Input, Origin, Outputs, StageImpl, Worker};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use serde_inline_default::serde_inline_default;

use crate::maths::geometry::{euler_from_matrix, matrix_from_rvec, rvec_from_matrix};
use crate::messages::{Corners, Pose};
use crate::vision::board::{Board, BoardSize};
use crate::vision::camera::Camera;
use crate::vision::repeats::Repeats;
use crate::vision::smoother::{check_lag, Motion, Smoother};
use crate::vision::{PnpSolver, Solver, SolverOptions, SOLVERS};

pub const CORNERS: In<Corners> = In::new(0, "corners");
pub const POSES: Out<Pose> = Out::new(0, "poses");
/// The same poses smoothed over the video, `smooth_s` late (only with `smooth_s` > 0).
pub const SMOOTHED: Out<Pose> = Out::new(1, "smoothed");

/// The frame rate the smoother's window is sized for; a faster video grows it once.
const SMOOTH_FPS: f64 = 60.0;

/// The parameters of `pose`.
#[serde_inline_default]
#[derive(Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PoseParams {
    /// camera file, OpenCV FileStorage YAML
    pub camera: FilePath,
    /// inner corners, COLSxROWS
    pub board: BoardSize,
    /// square size, metres
    pub square: f64,
    /// accept a rotation-symmetric board (its pose may turn by 180°)
    #[serde(default)]
    pub allow_symmetric: bool,
    /// ippe-lm: how long a pose guides the choice between the two planar poses, seconds (0: never, for separate photographs)
    #[serde_inline_default(1.0)]
    pub continuity_s: f64,
    /// refuse poses that reproject worse than this, RMS pixels
    #[serde_inline_default(1.0)]
    pub max_rms_px: f64,
    /// ippe-lm: both IPPE poses refined by Levenberg–Marquardt, chosen by reprojection error and continuity; or OpenCV's iterative, ippe, sqpnp
    #[serde(default)]
    pub solver: OneOf<Solver>,
    /// a video's track smoothed at this lag, seconds, on the `smoothed` output (0: none); the raw poses stay on `poses`
    #[serde(default)]
    pub smooth_s: f64,
}

impl Choices for Solver {
    const CHOICES: &'static [(&'static str, Solver)] = SOLVERS;
}

pub struct PoseStage {
    solver: PnpSolver,
    /// Each raw pose waits here, with the input it came from, until its lag has passed.
    smoother: Option<Smoother<(Origin, Pose)>>,
    failed: u64,
    by_continuity: u64,
    /// The last frame's corners, to know the same frame handed over again.
    last: Repeats,
    repeated: u64,
    /// The camera file, and the image size it was calibrated at.
    camera_file: String,
    camera_size: (u32, u32),
}

impl StageKind for PoseStage {
    const NAME: &'static str = "pose";
    const DOC: &'static str = "the board's 6-DoF pose from its corners";
    const INPUTS: &'static [PortSpec] = &[CORNERS.spec()];
    const OUTPUTS: &'static [PortSpec] = &[POSES.spec(), SMOOTHED.spec()];
    type Params = PoseParams;

    fn check(p: &PoseParams) -> Result<(), (&'static str, String)> {
        super::params::check_board(p.board, p.square, p.allow_symmetric)?;
        // 0 is "off"; anything else must be a lag the smoother takes, found before the run.
        if p.smooth_s != 0.0 {
            check_lag(p.smooth_s).map_err(|e| ("smooth_s", e))?;
        }
        Ok(())
    }

    fn build(_: &BuildContext, p: PoseParams) -> Result<StageImpl, StageError> {
        let camera = Camera::load(p.camera.as_path()).map_err(StageError::config)?;
        let board = Board::new(p.board, p.square, p.allow_symmetric).map_err(StageError::config)?;
        let options = SolverOptions { solver: p.solver.get(), continuity_s: p.continuity_s, max_rms_px: p.max_rms_px };
        let smoother = if p.smooth_s == 0.0 {
            None
        } else {
            let smoother = Smoother::new(p.smooth_s, Motion::default(), SMOOTH_FPS);
            Some(smoother.map_err(|e| StageError::config(format!("smooth_s: {e}")))?)
        };
        let (camera_file, camera_size) = (p.camera.as_path().display().to_string(), (camera.width, camera.height));
        Ok(StageImpl::Worker(Box::new(PoseStage {
            solver: PnpSolver::new(&camera, &board, &options).map_err(StageError::config)?,
            smoother,
            failed: 0,
            by_continuity: 0,
            last: Repeats::default(),
            repeated: 0,
            camera_file,
            camera_size,
        })))
    }
}

impl Worker for PoseStage {
    fn process(&mut self, input: &Input, out: &mut Outputs) -> Result<(), StageError> {
        let corners = input.read(CORNERS)?;
        let size = (corners.image_width, corners.image_height);
        // Poses through a calibration of another image size would be wrong by the scale
        // between the two, silently: the run stops instead.
        if size != (0, 0) && size != self.camera_size {
            let (w, h) = self.camera_size;
            return Err(StageError::config(format!(
                "frame {} is {}×{} pixels, but the camera file {} is calibrated at {w}×{h}: give the camera file of this camera at this size (posewatch calibrate)",
                corners.tag.index, size.0, size.1, self.camera_file
            )));
        }
        let mut pose = Pose::not_found(corners.tag);
        // A repeated frame shows an instant already posed, under a later stamp: posing it
        // again would put a stale pose at the wrong time. It goes on as a frame without one.
        if corners.found == 1 && self.last.again(corners.points()) {
            self.repeated += 1;
            out.send(POSES, &pose)?;
            return Ok(());
        }
        if corners.found == 1 {
            match self.solver.solve(corners.points(), corners.ids(), corners.sigma_px(), corners.tag.t_s) {
                Ok(s) => {
                    self.by_continuity += s.by_continuity as u64;
                    pose = s.pose(corners.tag, corners.count);
                }
                // A degenerate view is a frame without a pose, not a reason to stop the stage.
                Err(_) => self.failed += 1,
            }
        }
        out.send(POSES, &pose)?;
        if let (Some(smoother), 1) = (self.smoother.as_mut(), pose.found) {
            smoother.push(
                (out.origin(), pose),
                pose.tag.t_s,
                matrix_from_rvec(pose.rvec),
                pose.tvec.into(),
                &pose.cov,
            )?;
            send_smoothed(smoother, out)?;
        }
        Ok(())
    }

    fn finish(&mut self, out: &mut Outputs) -> Result<(), StageError> {
        if let Some(smoother) = self.smoother.as_mut() {
            smoother.flush();
            send_smoothed(smoother, out)?;
        }
        Ok(())
    }

    fn counters(&self) -> Vec<(&'static str, u64)> {
        let (refused, restarts) = self.smoother.as_ref().map_or((0, 0), |s| s.counts());
        vec![
            ("solve_failed", self.failed),
            ("chosen_by_continuity", self.by_continuity),
            ("repeated_frames", self.repeated),
            ("smoothing_refused", refused),
            ("smoothing_restarts", restarts),
        ]
    }
}

/// Sends every smoothed pose whose lag has passed, each as its own frame's message.
fn send_smoothed(smoother: &mut Smoother<(Origin, Pose)>, out: &mut Outputs) -> Result<(), StageError> {
    while let Some(s) = smoother.pop() {
        let (origin, raw) = s.tag;
        let pose = Pose {
            tvec: s.translation.into(),
            rvec: rvec_from_matrix(&s.rotation),
            euler: euler_from_matrix(&s.rotation),
            cov: s.cov_rows(),
            ..raw
        };
        out.send_from(&origin, SMOOTHED, &pose)?;
    }
    Ok(())
}
