//! `detect`: chessboard corners in each frame (OpenCV, adaptive threshold, sub-pixel).

use posewatch_engine::error::StageError;
use posewatch_engine::stage::params::{Choices, OneOf};
use posewatch_engine::stage::ports::{In, Out, PortSpec};
use posewatch_engine::stage::spec::{BuildContext, StageKind};
use posewatch_engine::stage::{Input, Outputs, StageImpl, Worker};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use serde_inline_default::serde_inline_default;

use crate::messages::{Corners, FrameMeta};
use crate::vision::board::{Board, BoardSize};
use crate::vision::detector::{Detector, Miss, Search};
use crate::vision::frame_view::with_frame;
use crate::vision::refine::{Refiner, REFINERS};
use crate::vision::{CornerFinder, DETECTORS};

pub const FRAMES: In<FrameMeta> = In::new(0, "frames");
pub const CORNERS: Out<Corners> = Out::new(0, "corners");

/// The parameters of `detect`.
#[serde_inline_default]
#[derive(Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct DetectParams {
    /// inner corners, COLSxROWS
    pub board: BoardSize,
    /// accept a rotation-symmetric board (its pose may turn by 180°)
    #[serde(default)]
    pub allow_symmetric: bool,
    /// sb: OpenCV's findChessboardCornersSB; classic: findChessboardCorners + cornerSubPix
    #[serde(default)]
    pub detector: OneOf<Detector>,
    /// follow the last corners, then look around the last detection (classic detector first), before searching the whole frame
    #[serde_inline_default(true)]
    pub track: bool,
    /// whole-frame search time per frame, on average, milliseconds (0: search every frame)
    #[serde_inline_default(25.0)]
    pub budget_ms: f64,
    /// largest half-size of the sub-pixel search window, pixels (it shrinks to 0.4 of the smallest square)
    #[serde_inline_default(6)]
    pub subpix_window: i64,
    /// sub-pixel refinement after cornerSubPix: model (a blurred corner fitted to the pixels), symmetry (point symmetry), subpix (cornerSubPix alone)
    #[serde(default)]
    pub refine: OneOf<Refiner>,
}

impl Choices for Refiner {
    const CHOICES: &'static [(&'static str, Refiner)] = REFINERS;
}

impl Choices for Detector {
    const CHOICES: &'static [(&'static str, Detector)] = DETECTORS;
}

pub struct Detect {
    finder: CornerFinder,
    found: u64,
    missed: u64,
    unoriented: u64,
}

impl StageKind for Detect {
    const NAME: &'static str = "detect";
    const DOC: &'static str = "chessboard corners in each frame";
    const INPUTS: &'static [PortSpec] = &[FRAMES.spec()];
    const OUTPUTS: &'static [PortSpec] = &[CORNERS.spec()];
    type Params = DetectParams;

    fn check(p: &DetectParams) -> Result<(), (&'static str, String)> {
        // The square size does not matter for finding corners.
        super::params::check_board(p.board, 1.0, p.allow_symmetric)
    }

    fn build(_: &BuildContext, p: DetectParams) -> Result<StageImpl, StageError> {
        let board = Board::new(p.board, 1.0, p.allow_symmetric).map_err(StageError::config)?;
        let half = i32::try_from(p.subpix_window)
            .ok()
            .filter(|h| (1..=30).contains(h))
            .ok_or_else(|| StageError::config("subpix_window: expected 1 to 30 pixels"))?;
        let detector = p.detector.get();
        if !(p.budget_ms.is_finite() && p.budget_ms >= 0.0) {
            return Err(StageError::config(format!("budget_ms {}: expected zero or more milliseconds", p.budget_ms)));
        }
        let search = Search { track: p.track, follow: p.track, classic_first: p.track, budget_ms: p.budget_ms };
        Ok(StageImpl::Worker(Box::new(Detect {
            finder: CornerFinder::with_search(board, detector, half, search)
                .map_err(StageError::config)?
                .refining(p.refine.get()),
            found: 0,
            missed: 0,
            unoriented: 0,
        })))
    }
}

impl Worker for Detect {
    fn process(&mut self, input: &Input, out: &mut Outputs) -> Result<(), StageError> {
        let (meta, pixels) = input.read_prefix(FRAMES)?;
        let mut corners = Corners { image_width: meta.width, image_height: meta.height, ..Corners::empty(meta.tag) };
        // OpenCV only reads the frame (findChessboardCorners and cvtColor take it as input).
        let found = with_frame(meta, pixels, |image| self.finder.find(image)).map_err(StageError::input)??;
        match found {
            Ok(()) => {
                for (slot, p) in corners.points.iter_mut().zip(self.finder.corners().iter()) {
                    *slot = [p.x, p.y];
                }
                for (slot, id) in corners.ids.iter_mut().zip(self.finder.ids()) {
                    *slot = *id;
                }
                for (slot, s) in corners.sigma_px.iter_mut().zip(self.finder.sigma()) {
                    *slot = *s;
                }
                corners.count = self.finder.corners().len() as u32;
                corners.found = 1;
                self.found += 1;
            }
            Err(Miss::NotFound | Miss::OverBudget | Miss::Unchanged) => self.missed += 1,
            Err(Miss::Unoriented(_)) => self.unoriented += 1,
        }
        out.send(CORNERS, &corners)
    }

    fn counters(&self) -> Vec<(&'static str, u64)> {
        let t = self.finder.tally();
        vec![
            ("found", self.found),
            ("missed", self.missed),
            ("unoriented", self.unoriented),
            ("followed", t.followed),
            ("tracked", t.tracked),
            ("searched", t.searched),
            ("over_budget", t.over_budget),
            ("stretched", t.stretched),
            ("unchanged", t.unchanged),
        ]
    }
}
