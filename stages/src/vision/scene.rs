//! Whether a frame shows the scene of the last frame searched in vain. A camera on a post
//! watches a still background: once the board has been gone for a while, a frame like the
//! last one searched holds no board either, and another whole-frame search of it (50 ms at
//! VGA on grass, BENCHMARKS.md "Vision: time") would only make it late. A board flown back
//! into view changes the picture where it comes in, at any distance the detector can find it
//! at, so that frame is searched at once.
//!
//! The comparison is on a picture shrunk to cells of [`CELL_PX`]² pixels, its mean brightness
//! matched to the remembered one first (an auto exposure drifting with the sky changes every
//! cell a little, a board a few cells a lot). Buffers are kept from call to call.

use opencv::core::{self, Mat, Size};
use opencv::imgproc;
use opencv::prelude::*;

use super::cv;

/// The side of a cell, pixels. A board at the detector's reach has squares of 6 px or more
/// (SB finds few boards below that), so a 4 px cell sees each square, and its mean takes the
/// pixel noise down fourfold: at σ 6 grey levels a cell's noise is 1.5.
pub const CELL_PX: i32 = 4;

/// How far a cell may move, grey levels, and still be the same scene: 16 times a cell's
/// noise at σ 6 per pixel, 4 times at σ 24 (a camera at high gain). A board's squares lie
/// tens of levels from whatever they hide, even in low contrast.
const CELL_LEVELS: f64 = 24.0;

/// How many cells may move that far in a scene still called unchanged: a few, for a blade
/// of grass or a bird; a board at 4 m covers about a hundred.
const CHANGED_CELLS: i32 = 8;

#[derive(Default)]
pub struct SceneMemory {
    /// The remembered scene, shrunk; its buffer is kept while none is remembered.
    reference: Mat,
    known: bool,
    now: Mat,
    matched: Mat,
    diff: Mat,
    moved: Mat,
}

impl SceneMemory {
    pub fn new() -> Self {
        SceneMemory::default()
    }

    /// Remembers `gray` as the scene searched in vain.
    pub fn remember(&mut self, gray: &Mat) -> Result<(), String> {
        shrink(gray, &mut self.reference)?;
        self.known = true;
        Ok(())
    }

    /// Forgets the scene: the next frame is not [`SceneMemory::unchanged`].
    pub fn forget(&mut self) {
        self.known = false;
    }

    /// Whether `gray` shows the remembered scene: at most [`CHANGED_CELLS`] cells apart by
    /// more than [`CELL_LEVELS`] once its mean brightness is matched to the remembered one.
    pub fn unchanged(&mut self, gray: &Mat) -> Result<bool, String> {
        if !self.known {
            return Ok(false);
        }
        shrink(gray, &mut self.now)?;
        if self.now.size().map_err(cv)? != self.reference.size().map_err(cv)? {
            return Ok(false);
        }
        let (then, now) = (core::mean_def(&self.reference).map_err(cv)?[0], core::mean_def(&self.now).map_err(cv)?[0]);
        if now < 1.0 {
            return Ok(then < 1.0);
        }
        // Each into a buffer of its own: OpenCV reuses a destination of the same size and type.
        self.now.convert_to(&mut self.matched, -1, then / now, 0.0).map_err(cv)?;
        core::absdiff(&self.reference, &self.matched, &mut self.diff).map_err(cv)?;
        imgproc::threshold(&self.diff, &mut self.moved, CELL_LEVELS, 255.0, imgproc::THRESH_BINARY).map_err(cv)?;
        Ok(core::count_non_zero(&self.moved).map_err(cv)? <= CHANGED_CELLS)
    }
}

/// `gray` shrunk to cells of [`CELL_PX`]² pixels (their means) into `out`.
fn shrink(gray: &Mat, out: &mut Mat) -> Result<(), String> {
    let size = Size::new(gray.cols() / CELL_PX, gray.rows() / CELL_PX);
    imgproc::resize(gray, out, size, 0.0, 0.0, imgproc::INTER_AREA).map_err(cv)
}
