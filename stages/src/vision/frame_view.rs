//! A frame message's pixels as an OpenCV image, read in place: the detect stage and the
//! dashboard's preview look at frames so, without copying them.

use opencv::core::{Mat, CV_8UC1, CV_8UC3};

use crate::messages::FrameMeta;

/// `f` given a read-only Mat over `pixels`, the frame `meta` describes, once they are checked
/// to hold every row of it (1 or 3 channels, not empty). `f` must only read the Mat, which
/// lives no longer than the call.
pub fn with_frame<R>(meta: &FrameMeta, pixels: &[u8], f: impl FnOnce(&Mat) -> R) -> Result<R, String> {
    if pixels.len() < meta.pixel_bytes() || !(meta.channels == 1 || meta.channels == 3) || meta.width == 0 {
        return Err(format!(
            "frame {}: {} bytes of pixels for {}x{}x{}",
            meta.tag.index,
            pixels.len(),
            meta.width,
            meta.height,
            meta.channels
        ));
    }
    let typ = if meta.channels == 3 { CV_8UC3 } else { CV_8UC1 };
    // SAFETY: a Mat header over the received bytes, checked above to hold every row; they
    // outlive it (it is dropped when `f` returns), and `f` only reads it.
    let image = unsafe {
        Mat::new_rows_cols_with_data_unsafe(
            meta.height as i32,
            meta.width as i32,
            typ,
            pixels.as_ptr() as *mut _,
            meta.stride as usize,
        )
    }
    .map_err(|e| e.message)?;
    Ok(f(&image))
}
