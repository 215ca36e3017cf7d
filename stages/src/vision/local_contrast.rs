//! A grey image stretched to its local range: each pixel mapped from the darkest and the
//! brightest grey near it to 0 and 255. It is what lets a chessboard detector see a board in
//! the sun, where a hard shadow edge or a glare leaves the black squares of one part brighter
//! than the white squares of another, so no one threshold, and no equalisation over the whole
//! view, separates them (BENCHMARKS.md, "posewatch beside OpenCV's defaults on the field
//! camera"). Buffers are kept from call to call.

use opencv::core::{self, Mat, Point, Scalar, Size};
use opencv::imgproc;

use super::cv;

/// The window over which the local range is taken, pixels. Measured with OpenCV's SB
/// detector on 60-frame field-look sessions in the sun (squares of 20–70 px): 21 px found the
/// board in 57 and 60 of 60, 15 px in 45 and 60, 31 px in 51 and 56, 61 px in 1 and 41. A
/// window smaller than a square still works, because the minimum and maximum are smoothed
/// over the window again, so a pixel inside a square sees the squares beside it.
pub const WINDOW_PX: i32 = 21;

/// The smallest range stretched to full scale, grey levels: flat areas (the inside of a big
/// square, the sky) stay grey instead of becoming amplified noise.
const MIN_RANGE: f64 = 8.0;

pub struct LocalContrast {
    kernel: Mat,
    low: Mat,
    high: Mat,
    scratch: Mat,
    out: Mat,
}

impl LocalContrast {
    pub fn new() -> Result<Self, String> {
        let size = Size::new(WINDOW_PX, WINDOW_PX);
        let kernel = imgproc::get_structuring_element(imgproc::MORPH_RECT, size, Point::new(-1, -1)).map_err(cv)?;
        Ok(LocalContrast {
            kernel,
            low: Mat::default(),
            high: Mat::default(),
            scratch: Mat::default(),
            out: Mat::default(),
        })
    }

    /// `grey` (8-bit, one channel) stretched to its local range; the result lives until the
    /// next call.
    pub fn apply(&mut self, grey: &impl core::ToInputArray) -> Result<&Mat, String> {
        let size = Size::new(WINDOW_PX, WINDOW_PX);
        let (anchor, border) = (Point::new(-1, -1), core::BORDER_REPLICATE);
        let value = imgproc::morphology_default_border_value().map_err(cv)?;
        imgproc::erode(grey, &mut self.scratch, &self.kernel, anchor, 1, border, value).map_err(cv)?;
        imgproc::blur(&self.scratch, &mut self.low, size, anchor, border).map_err(cv)?;
        imgproc::dilate(grey, &mut self.scratch, &self.kernel, anchor, 1, border, value).map_err(cv)?;
        imgproc::blur(&self.scratch, &mut self.high, size, anchor, border).map_err(cv)?;
        // high := max(high − low, MIN_RANGE); scratch := grey − low (saturating at 0).
        core::subtract(&self.high, &self.low, &mut self.scratch, &core::no_array(), -1).map_err(cv)?;
        core::max(&self.scratch, &Scalar::all(MIN_RANGE), &mut self.high).map_err(cv)?;
        core::subtract(grey, &self.low, &mut self.scratch, &core::no_array(), -1).map_err(cv)?;
        core::divide2(&self.scratch, &self.high, &mut self.out, 255.0, -1).map_err(cv)?;
        Ok(&self.out)
    }
}
