//! A frame handed over again: a USB camera's driver giving its last buffer once more,
//! stamped a period later. Its corners are the last frame's to within what tracking's
//! refinement moves a converged corner; posing it again would put a stale pose at the wrong
//! time.

use crate::messages::MAX_CORNERS;

/// Corners that moved no more than this (pixels) since the last frame are the last frame's.
/// A new frame of a still board moves its corners by their noise, 0.01–0.05 px at 2 grey
/// levels of sensor noise; a repeat by what refinement moves a converged corner, ~1e-5 px.
const REPEAT_PX: f32 = 1e-3;

/// The last frame's corners, kept without allocating from frame to frame.
pub struct Repeats {
    last: Box<[[f32; 2]; MAX_CORNERS]>,
    count: usize,
}

impl Default for Repeats {
    fn default() -> Repeats {
        Repeats { last: Box::new([[0.0; 2]; MAX_CORNERS]), count: 0 }
    }
}

impl Repeats {
    /// Whether `points` are the last frame's corners again; keeps them for the next frame.
    pub fn again(&mut self, points: &[[f32; 2]]) -> bool {
        let last = &self.last[..self.count];
        let same = last.len() == points.len()
            && last
                .iter()
                .zip(points)
                .all(|(a, b)| (a[0] - b[0]).abs() <= REPEAT_PX && (a[1] - b[1]).abs() <= REPEAT_PX);
        self.last[..points.len()].copy_from_slice(points);
        self.count = points.len();
        same
    }
}
