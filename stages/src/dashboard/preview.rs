//! The dashboard's preview of the camera: a frame downscaled when one is due (at
//! `preview_hz`; every other frame is passed over without a look), shown with its corners.

use opencv::core::{Mat, MatTraitConst, MatTraitConstManual, Size};
use posewatch_engine::error::StageError;

use crate::dashboard::Blackboard;
use crate::messages::{Corners, FrameMeta, SourceTag, MAX_CORNERS};
use crate::vision::frame_view::with_frame;

/// The preview: a frame downscaled when one is due, shown once its corners arrive (or once
/// a later frame's do: the detector skipped this one).
pub struct Previewer {
    every_ns: u64,
    next_ns: u64,
    width: u32,
    small: Mat,
    /// The frame downscaled and waiting for its corners, and its scale.
    pending: Option<(SourceTag, f32)>,
    pub made: u64,
}

impl Previewer {
    pub fn new(hz: f64, width: u32) -> Previewer {
        let every_ns = if hz > 0.0 { (1e9 / hz) as u64 } else { 0 };
        Previewer { every_ns, next_ns: 0, width, small: Mat::default(), pending: None, made: 0 }
    }

    pub fn frame(&mut self, meta: &FrameMeta, pixels: &[u8], board: &Blackboard) -> Result<(), StageError> {
        let now = posewatch_engine::os::clock::monotonic_ns();
        if self.every_ns == 0 || now < self.next_ns {
            return Ok(());
        }
        if let Some((tag, _)) = self.pending.take() {
            // Its corners never came (the detector is behind or down): shown without.
            self.show(tag, None, board);
        }
        // Into the same Mat every time: OpenCV reallocates only if the size changes; resize
        // only reads the frame.
        let scale = (self.width as f32 / meta.width as f32).min(1.0);
        let size = Size::new(
            ((meta.width as f32 * scale).round() as i32).max(1),
            ((meta.height as f32 * scale).round() as i32).max(1),
        );
        let small = &mut self.small;
        let resized = with_frame(meta, pixels, |image| {
            opencv::imgproc::resize(image, small, size, 0.0, 0.0, opencv::imgproc::INTER_AREA)
        })
        .map_err(StageError::input)?;
        self.next_ns = now + self.every_ns;
        resized.map_err(|e| StageError::from(e.message))?;
        self.pending = Some((meta.tag, scale));
        Ok(())
    }
    pub fn corners(&mut self, c: &Corners, board: &Blackboard) {
        let Some((tag, scale)) = self.pending else { return };
        if c.tag.index == tag.index {
            self.pending = None;
            self.show(tag, Some((c, scale)), board);
        } else if c.tag.index > tag.index {
            self.pending = None;
            self.show(tag, None, board);
        }
    }

    fn show(&mut self, tag: SourceTag, corners: Option<(&Corners, f32)>, board: &Blackboard) {
        let Ok(bytes) = self.small.data_bytes() else { return };
        let mut s = board.lock();
        let p = &mut s.preview;
        p.pixels.clear();
        p.pixels.extend_from_slice(bytes);
        (p.width, p.height, p.channels) =
            (self.small.cols() as u32, self.small.rows() as u32, self.small.channels() as u32);
        (p.index, p.t_s) = (tag.index, tag.t_s);
        p.corners.clear();
        p.corners.reserve(MAX_CORNERS);
        p.found = false;
        if let Some((c, scale)) = corners.filter(|(c, _)| c.found != 0) {
            p.found = true;
            p.corners.extend(c.points().iter().map(|q| [q[0] * scale, q[1] * scale]));
        }
        p.version += 1;
        drop(s);
        board.tell();
        self.made += 1;
    }
}
