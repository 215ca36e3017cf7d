//! A frame as JPEG: the dashboard's preview and the frames of an MCAP recording are made by
//! this one function.

use opencv::core::{Mat, Vector, CV_8UC1, CV_8UC3};

/// Encodes `pixels` (`height` rows of `stride` bytes, `channels` 1 or 3 in OpenCV's BGR
/// order) at `quality` (1–100) into `out`, which is reused from call to call.
pub fn encode(
    width: u32,
    height: u32,
    channels: u32,
    stride: u32,
    pixels: &[u8],
    quality: i32,
    out: &mut Vector<u8>,
) -> Result<(), String> {
    let typ = match channels {
        1 => CV_8UC1,
        3 => CV_8UC3,
        n => return Err(format!("a frame of {n} channels: JPEG takes 1 (grey) or 3 (BGR)")),
    };
    if stride < width * channels || pixels.len() < (stride as usize) * (height as usize) {
        return Err(format!(
            "{} bytes for a {width}×{height} frame of {channels} channels, rows of {stride} bytes",
            pixels.len()
        ));
    }
    // SAFETY: a read-only Mat header over `pixels`, checked above to hold every row, which
    // outlive it; imencode only reads it.
    let image = unsafe {
        Mat::new_rows_cols_with_data_unsafe(
            height as i32,
            width as i32,
            typ,
            pixels.as_ptr() as *mut _,
            stride as usize,
        )
    }
    .map_err(|e| e.message)?;
    let params = Vector::<i32>::from_slice(&[opencv::imgcodecs::IMWRITE_JPEG_QUALITY, quality]);
    opencv::imgcodecs::imencode(".jpg", &image, out, &params).map_err(|e| e.message)?;
    Ok(())
}
