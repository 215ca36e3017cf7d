//! Chessboard corners. Two OpenCV detectors: `sb` (findChessboardCornersSB, the default) and
//! `classic` (findChessboardCorners with adaptive threshold, then cornerSubPix). Measured on
//! noisy, low-contrast frames of the seed's board at 1.5–3.2 m, SB finds 98 % of boards where
//! the classic one finds 37 %, and on grass it gives up in a tenth of the time (BENCHMARKS.md).
//! Whichever runs, the corners leave in the order [`super::orientation`] fixes.

use opencv::calib3d;
use opencv::core::{Mat, Point2f, Size, TermCriteria, Vector};
use opencv::imgproc;
use opencv::prelude::*;

use super::cv;
use super::orientation::canonicalise;
use crate::board::Board;

pub const DETECTORS: &[&str] = &["sb", "classic"];

/// The detect stage's default for the largest cornerSubPix half-window, pixels.
pub const SUBPIX_HALF_MAX: i32 = 6;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Detector {
    Sb,
    Classic,
}

impl Detector {
    pub fn parse(s: &str) -> Result<Detector, String> {
        match s {
            "sb" => Ok(Detector::Sb),
            "classic" => Ok(Detector::Classic),
            other => Err(format!("detector `{other}`: expected one of {}", DETECTORS.join(", "))),
        }
    }
}

/// Why a frame gave no corners.
#[derive(Debug, Clone, PartialEq)]
pub enum Miss {
    NotFound,
    /// Found, but its orientation could not be told (too little contrast between the squares).
    Unoriented(String),
}

pub struct CornerFinder {
    board: Board,
    detector: Detector,
    /// Largest half-size of the cornerSubPix window, in pixels.
    subpix_half: i32,
    gray: Mat,
    corners: Vector<Point2f>,
}

impl CornerFinder {
    pub fn new(board: Board, detector: Detector, subpix_half: i32) -> Self {
        CornerFinder { board, detector, subpix_half, gray: Mat::default(), corners: Vector::with_capacity(board.corners()) }
    }

    /// Finds the board in a grey or BGR image; the corners stay in [`CornerFinder::corners`].
    pub fn find(&mut self, image: &Mat) -> Result<Result<(), Miss>, String> {
        if image.channels() == 3 {
            imgproc::cvt_color(image, &mut self.gray, imgproc::COLOR_BGR2GRAY, 0).map_err(cv)?;
        }
        let gray = if image.channels() == 3 { &self.gray } else { image };
        let size = Size::new(self.board.cols as i32, self.board.rows as i32);
        let found = match self.detector {
            Detector::Sb => calib3d::find_chessboard_corners_sb(gray, size, &mut self.corners, calib3d::CALIB_CB_NORMALIZE_IMAGE).map_err(cv)?,
            Detector::Classic => {
                let flags = calib3d::CALIB_CB_ADAPTIVE_THRESH | calib3d::CALIB_CB_NORMALIZE_IMAGE | calib3d::CALIB_CB_FAST_CHECK;
                calib3d::find_chessboard_corners(gray, size, &mut self.corners, flags).map_err(cv)?
            }
        };
        if !found || self.corners.len() != self.board.corners() {
            self.corners.clear();
            return Ok(Err(Miss::NotFound));
        }
        // Both detectors' corners gain from cornerSubPix with a window of 0.4 of the smallest
        // square: on rendered frames at 3 m it halves SB's corner error (0.17 → 0.06 px
        // median); a window wider than half a square reaches the next corner and goes astray.
        let half = ((0.4 * self.smallest_square()).round() as i32).clamp(2, self.subpix_half);
        let criteria = TermCriteria::new(opencv::core::TermCriteria_EPS + opencv::core::TermCriteria_COUNT, 30, 0.001).map_err(cv)?;
        imgproc::corner_sub_pix(gray, &mut self.corners, Size::new(half, half), Size::new(-1, -1), criteria).map_err(cv)?;
        if let Err(why) = canonicalise(&mut self.corners, &self.board, gray) {
            self.corners.clear();
            return Ok(Err(Miss::Unoriented(why)));
        }
        Ok(Ok(()))
    }

    /// The shortest side between neighbouring corners, pixels.
    fn smallest_square(&self) -> f32 {
        let (cols, rows) = (self.board.cols as usize, self.board.rows as usize);
        let at = |i: usize, j: usize| self.corners.get(j * cols + i).unwrap_or_default();
        let mut min = f32::INFINITY;
        for j in 0..rows {
            for i in 0..cols {
                let p = at(i, j);
                if i + 1 < cols {
                    min = min.min((at(i + 1, j) - p).norm() as f32);
                }
                if j + 1 < rows {
                    min = min.min((at(i, j + 1) - p).norm() as f32);
                }
            }
        }
        min
    }

    pub fn corners(&self) -> &Vector<Point2f> {
        &self.corners
    }
}
