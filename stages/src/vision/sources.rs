//! Where frames come from, behind one trait: image files and videos or V4L2 cameras through
//! OpenCV here, the exact renderer in [`crate::synthetic::sequence`]. Each writes a frame
//! straight into the buffer it is given (the `capture` stage's loaned message), so no frame
//! is copied on the way to shared memory but for an image file's decoded pixels.

use std::path::{Path, PathBuf};

use opencv::core::{Mat, CV_8UC3};
use opencv::prelude::*;
use opencv::videoio::{self, VideoCapture};

use crate::messages::SourceTag;
use crate::vision::frame_files::{images, read_image};

/// What a source did with the frame asked for.
pub enum Grabbed {
    /// The frame's pixels are written; its tag.
    Frame(SourceTag),
    /// Not delivered, and why (an unreadable file, one of another size): the next may be.
    Skipped(String),
    /// No frame is left.
    Ended,
}

/// A source of frames of one size, in BGR rows of `width * 3` bytes.
pub trait FrameFeed: Send {
    /// Every frame's width and height.
    fn size(&self) -> (u32, u32);

    /// The source's own frame rate, if it has one (a video file's).
    fn own_fps(&self) -> Option<f64> {
        None
    }

    /// Whether frames come live (a camera): not paced, and stamped by the wall clock of the
    /// run that takes them, not by the source.
    fn live(&self) -> bool {
        false
    }

    /// Whether a frame's name is a file's, which a frame-times file must match row by row.
    fn names_files(&self) -> bool {
        false
    }

    /// Go on from frame `first` (a restart carrying on after the last frame sent).
    fn seek(&mut self, _first: u64) -> Result<(), String> {
        Ok(())
    }

    /// Frame `index` into `pixels`, stamped `t_s` unless the source has a time of its own;
    /// its pixels are frame `shown`'s (an earlier one, when a camera delivers a frame again).
    fn grab(&mut self, index: u64, shown: u64, t_s: f64, pixels: &mut [u8]) -> Result<Grabbed, String>;

    /// When the frame just grabbed was captured (CLOCK_MONOTONIC ns), if the source says.
    fn captured_ns(&self, _now_ns: u64) -> Option<u64> {
        None
    }
}

/// Image files, in the order of their names, each checked to be the first one's size.
pub struct ImageFiles {
    paths: Vec<PathBuf>,
    size: (u32, u32),
}

impl ImageFiles {
    /// The images `pattern` names (globs, one per line).
    pub fn open(pattern: &str) -> Result<ImageFiles, String> {
        let paths = images(pattern)?;
        let first = read_image(&paths[0], false)?;
        Ok(ImageFiles { paths, size: (first.cols() as u32, first.rows() as u32) })
    }
}

impl FrameFeed for ImageFiles {
    fn size(&self) -> (u32, u32) {
        self.size
    }

    fn names_files(&self) -> bool {
        true
    }

    fn grab(&mut self, index: u64, _shown: u64, t_s: f64, pixels: &mut [u8]) -> Result<Grabbed, String> {
        let Some(path) = self.paths.get(index as usize) else { return Ok(Grabbed::Ended) };
        let name = path.file_name().map(|n| n.to_string_lossy().to_string()).unwrap_or_default();
        let m = match read_image(path, false) {
            Ok(m) => m,
            Err(e) => return Ok(Grabbed::Skipped(e)),
        };
        let (w, h) = (m.cols() as u32, m.rows() as u32);
        if (w, h) != self.size || !m.is_continuous() {
            let (fw, fh) = self.size;
            return Ok(Grabbed::Skipped(format!("{}: {w}x{h} where the first image is {fw}x{fh}", path.display())));
        }
        pixels.copy_from_slice(m.data_bytes().map_err(|e| e.message)?);
        Ok(Grabbed::Frame(SourceTag::new(index, t_s, &name)))
    }
}

/// A video file, or a V4L2 camera (`live`), decoded by OpenCV into the buffer given.
pub struct Video {
    cap: VideoCapture,
    live: bool,
    size: (u32, u32),
}

impl Video {
    pub fn open_file(path: &str) -> Result<Video, String> {
        if !Path::new(path).is_file() {
            return Err(format!("{path}: video file not found"));
        }
        let cap = VideoCapture::from_file(path, videoio::CAP_ANY).map_err(|e| format!("{path}: {}", e.message))?;
        if !cap.is_opened().unwrap_or(false) {
            return Err(format!("{path}: OpenCV cannot open it as a video"));
        }
        Ok(Video { size: size_of(&cap), cap, live: false })
    }

    /// The camera `/dev/video{index}`.
    pub fn open_camera(index: i32) -> Result<Video, String> {
        let cap = VideoCapture::new(index, videoio::CAP_V4L2).map_err(|e| format!("camera {index}: {}", e.message))?;
        if !cap.is_opened().unwrap_or(false) {
            return Err(format!("camera {index} (/dev/video{index}): cannot be opened through V4L2"));
        }
        Ok(Video { size: size_of(&cap), cap, live: true })
    }
}

impl FrameFeed for Video {
    fn size(&self) -> (u32, u32) {
        self.size
    }

    fn own_fps(&self) -> Option<f64> {
        let own = self.cap.get(videoio::CAP_PROP_FPS).unwrap_or(0.0);
        (!self.live && own.is_finite() && own > 0.0).then_some(own)
    }

    fn live(&self) -> bool {
        self.live
    }

    /// A file seeks to the frame, or reads up to it; a camera goes on with what it sees now.
    fn seek(&mut self, first: u64) -> Result<(), String> {
        if self.live || first == 0 || self.cap.set(videoio::CAP_PROP_POS_FRAMES, first as f64).unwrap_or(false) {
            return Ok(());
        }
        for _ in 0..first {
            self.cap.grab().map_err(|e| e.message)?;
        }
        Ok(())
    }

    fn grab(&mut self, index: u64, _shown: u64, t_s: f64, pixels: &mut [u8]) -> Result<Grabbed, String> {
        let (w, h) = self.size;
        // A Mat header over the buffer: the decoder writes the frame straight into it.
        let mut mat =
            unsafe { Mat::new_rows_cols_with_data_unsafe_def(h as i32, w as i32, CV_8UC3, pixels.as_mut_ptr().cast()) }
                .map_err(|e| e.message)?;
        let ptr = pixels.as_ptr();
        if !self.cap.read(&mut mat).map_err(|e| e.message)? {
            return Ok(Grabbed::Ended);
        }
        if mat.data() != ptr {
            return Err(format!("frame {index}: the video changed size to {}x{}", mat.cols(), mat.rows()));
        }
        // A file's frame at its own time in the video; a camera's is stamped by whoever runs
        // it (see [`FrameFeed::live`]).
        let t = if self.live { t_s } else { self.cap.get(videoio::CAP_PROP_POS_MSEC).unwrap_or(t_s * 1e3) / 1e3 };
        Ok(Grabbed::Frame(SourceTag::numbered(index, t)))
    }

    /// A V4L2 camera's own buffer time, which OpenCV's V4L2 backend gives as
    /// CAP_PROP_POS_MSEC and the driver takes on CLOCK_MONOTONIC
    /// (V4L2_BUF_FLAG_TIMESTAMP_MONOTONIC, the default of current drivers) at the end of
    /// exposure or of the frame's transfer, if it is plausible.
    fn captured_ns(&self, now_ns: u64) -> Option<u64> {
        self.live.then(|| plausible_capture_ns(self.cap.get(videoio::CAP_PROP_POS_MSEC).ok()?, now_ns))?
    }
}

/// A driver's buffer time (`ms`, as OpenCV gives it; 0 before the first frame) as
/// CLOCK_MONOTONIC ns, if it is one: not in the future, and less than a second old (not a
/// driver on another clock). Otherwise the time the frame reached memory stands in.
fn plausible_capture_ns(ms: f64, now_ns: u64) -> Option<u64> {
    if !(ms.is_finite() && ms > 0.0) {
        return None;
    }
    let t = (ms * 1e6).round() as u64;
    (t <= now_ns && now_ns - t < 1_000_000_000).then_some(t)
}

fn size_of(cap: &VideoCapture) -> (u32, u32) {
    let w = cap.get(videoio::CAP_PROP_FRAME_WIDTH).unwrap_or(0.0);
    let h = cap.get(videoio::CAP_PROP_FRAME_HEIGHT).unwrap_or(0.0);
    (w.max(0.0) as u32, h.max(0.0) as u32)
}

#[cfg(test)]
mod tests {
    use super::plausible_capture_ns;

    /// The camera's own time is taken when it is on this machine's monotonic clock: a frame
    /// exposed 12.5 ms ago comes out at that ns; OpenCV's 0 before the first frame, a time
    /// ahead of now, one from a driver on the wall clock (decades off) or a second stale
    /// fall back to the time the frame reached memory.
    #[test]
    fn a_driver_time_counts_only_if_it_is_on_the_monotonic_clock() {
        let now_ns = 5_000_000_000_000; // 5000 s since boot
        let exposed_ms = (now_ns - 12_500_000) as f64 / 1e6;
        assert_eq!(plausible_capture_ns(exposed_ms, now_ns), Some(now_ns - 12_500_000));
        assert_eq!(plausible_capture_ns(0.0, now_ns), None);
        assert_eq!(plausible_capture_ns(f64::NAN, now_ns), None);
        assert_eq!(plausible_capture_ns((now_ns + 1_000_000) as f64 / 1e6, now_ns), None);
        assert_eq!(plausible_capture_ns(1.7e12, now_ns), None, "wall-clock ms since 1970");
        assert_eq!(plausible_capture_ns((now_ns - 1_000_000_000) as f64 / 1e6, now_ns), None);
    }
}
