//! `pose`: the board's pose from its corners (OpenCV PnP), T_camera_board in metres.

use posewatch_engine::spec::{BuildContext, KindSpec, ParamSpec, ParamType, PortSpec};
use posewatch_engine::stage::{Input, Outputs, StageError, StageImpl, Worker};

use crate::vision::board::Board;
use crate::vision::camera::Camera;
use crate::messages::{Corners, Pose, CORNERS, POSE};
use crate::vision::{PnpSolver, SolverOptions, SOLVERS};

pub const SPEC: KindSpec = KindSpec {
    name: "pose",
    doc: "the board's 6-DoF pose from its corners",
    params: &[
        ParamSpec { name: "camera", ty: ParamType::Path, default: None, doc: "camera file, OpenCV FileStorage YAML" },
        ParamSpec { name: "board", ty: ParamType::Str, default: None, doc: "inner corners, COLSxROWS" },
        ParamSpec { name: "square", ty: ParamType::Float, default: None, doc: "square size, metres" },
        crate::vision::board::ALLOW_SYMMETRIC,
        ParamSpec { name: "continuity_s", ty: ParamType::Float, default: Some("1.0"), doc: "ippe-lm: how long a pose guides the choice between the two planar poses, seconds (0: never, for separate photographs)" },
        ParamSpec { name: "max_rms_px", ty: ParamType::Float, default: Some("1.0"), doc: "refuse poses that reproject worse than this, RMS pixels" },
        ParamSpec { name: "solver", ty: ParamType::OneOf(SOLVERS), default: Some("\"ippe-lm\""), doc: "ippe-lm: both IPPE poses refined by Levenberg–Marquardt, chosen by reprojection error and continuity; or OpenCV's iterative, ippe, sqpnp" },
    ],
    inputs: &[PortSpec { name: "corners", msg: CORNERS }],
    outputs: &[PortSpec { name: "poses", msg: POSE }],
    check: Some(|p| crate::vision::board::check_params(p, true)),
    build,
};

pub struct PoseStage {
    solver: PnpSolver,
    failed: u64,
    by_continuity: u64,
}

fn build(ctx: &BuildContext) -> Result<StageImpl, String> {
    let p = ctx.params;
    let camera = Camera::load(&p.path("camera"))?;
    let board = Board::parse(p.str("board"), p.float("square"), p.bool("allow_symmetric"))?;
    let options = SolverOptions { solver: p.str("solver").into(), continuity_s: p.float("continuity_s"), max_rms_px: p.float("max_rms_px") };
    Ok(StageImpl::Worker(Box::new(PoseStage { solver: PnpSolver::new(&camera, &board, &options)?, failed: 0, by_continuity: 0 })))
}

impl Worker for PoseStage {
    fn process(&mut self, input: &Input, out: &mut Outputs) -> Result<(), StageError> {
        let corners: &Corners = input.pod()?;
        let mut pose = Pose::not_found(corners.tag);
        if corners.found == 1 {
            match self.solver.solve(corners.points(), corners.ids(), corners.tag.t_s) {
                Ok(s) => {
                    self.by_continuity += s.by_continuity as u64;
                    pose = Pose { tag: corners.tag, found: 1, n_corners: corners.count, tvec: s.tvec, rvec: s.rvec, euler: s.euler, reproj_rms_px: s.reproj_rms_px, cov: s.cov };
                }
                // A degenerate view is a frame without a pose, not a reason to stop the stage.
                Err(_) => self.failed += 1,
            }
        }
        out.send_pod(0, &pose)
    }

    fn counters(&self) -> Vec<(&'static str, u64)> {
        vec![("solve_failed", self.failed), ("chosen_by_continuity", self.by_continuity)]
    }
}
