//! Frames from files, as a capture source and the study read them: image files by glob
//! pattern (PNGs decoded by the `png` crate, the rest by OpenCV), and the frame-times CSV (`source,t_unix_s`) that gives each frame
//! of a recorded video its capture time on the host clock.

use std::path::PathBuf;

use opencv::core::Mat;
use opencv::prelude::*;

use crate::messages::SourceTag;

/// `source,t_unix_s` rows, in order.
pub fn read_frame_times(path: &std::path::Path) -> Result<Vec<(String, f64)>, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    parse_frame_times(&path.display().to_string(), &text)
}

/// A frame-times file, read: each frame's capture time by its index.
pub struct FrameTimes {
    rows: Vec<(String, f64)>,
    path: PathBuf,
}

impl FrameTimes {
    pub fn read(path: &std::path::Path) -> Result<FrameTimes, String> {
        Ok(FrameTimes { rows: read_frame_times(path)?, path: path.to_path_buf() })
    }

    /// `tag` at the time of its row; a file's name (`by_name`, image files) must be its row's.
    pub fn retime(&self, tag: SourceTag, by_name: bool) -> Result<SourceTag, String> {
        let Some((src, t)) = self.rows.get(tag.index as usize) else {
            return Err(format!("{}: {} rows, but the source has more frames", self.path.display(), self.rows.len()));
        };
        if by_name && src != tag.name() {
            return Err(format!(
                "{}:{}: source `{src}`, but frame {} is `{}`",
                self.path.display(),
                tag.index + 2,
                tag.index,
                tag.name()
            ));
        }
        Ok(SourceTag::new(tag.index, *t, tag.name()))
    }
}

/// `source,t_unix_s` rows from the text of a frame-times CSV; `name` names it in errors.
pub fn parse_frame_times(name: &str, text: &str) -> Result<Vec<(String, f64)>, String> {
    let mut lines = text.lines();
    if lines.next().map(str::trim) != Some("source,t_unix_s") {
        return Err(format!("{name}:1: expected the header `source,t_unix_s`"));
    }
    let mut rows: Vec<(String, f64)> = Vec::new();
    for (i, l) in lines.enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        let (src, t) = l.rsplit_once(',').ok_or_else(|| format!("{name}:{}: expected `source,t_unix_s`", i + 2))?;
        let t: f64 = t
            .trim()
            .parse()
            .ok()
            .filter(|t: &f64| t.is_finite())
            .ok_or_else(|| format!("{name}:{}: `{}` is not a time in seconds", i + 2, t.trim()))?;
        // A frame stamped before the one before it is a broken clock or a file out of order:
        // neither gives times to compare by.
        if let Some((_, last)) = rows.last().filter(|(_, last)| t <= *last) {
            return Err(format!(
                "{name}:{}: time {t} s is not after the row before it ({last} s): frame times must increase",
                i + 2
            ));
        }
        rows.push((src.trim().to_string(), t));
    }
    Ok(rows)
}

/// Files matching `patterns`, one glob pattern per line: sorted within a pattern, patterns in
/// the order given (so a list of literal names keeps its order).
pub fn images(patterns: &str) -> Result<Vec<PathBuf>, String> {
    let mut paths = Vec::new();
    for pattern in patterns.lines().filter(|l| !l.trim().is_empty()) {
        let mut found: Vec<PathBuf> = glob::glob(pattern)
            .map_err(|e| format!("images:{pattern}: bad pattern: {e}"))?
            .filter_map(Result::ok)
            .filter(|p| p.is_file())
            .collect();
        found.sort();
        paths.extend(found);
    }
    let pattern = patterns;
    if paths.is_empty() {
        return Err(format!("images:{pattern}: no file matches"));
    }
    Ok(paths)
}

/// An image file, as grey (for a reader that only detects: no colour conversion after) or BGR.
/// An 8-bit grey or RGB PNG (what cameras' tools and `posewatch synth` write) is decoded by
/// the `png` crate, the same pixels as OpenCV's in a third to a quarter of the time (a 90 s
/// study spent a third of its CPU in libpng and zlib); every other file by OpenCV.
pub fn read_image(path: &std::path::Path, grey: bool) -> Result<Mat, String> {
    if let Some(m) = read_png(path, grey)? {
        return Ok(m);
    }
    let flag = if grey { opencv::imgcodecs::IMREAD_GRAYSCALE } else { opencv::imgcodecs::IMREAD_COLOR };
    let m = opencv::imgcodecs::imread(path.to_string_lossy().as_ref(), flag)
        .map_err(|e| format!("{}: {}", path.display(), e.message))?;
    if m.empty() {
        return Err(format!("{}: not an image OpenCV can read", path.display()));
    }
    Ok(m)
}

/// `path` decoded as [`read_image`] would, if it is a PNG this decoder gives OpenCV's pixels
/// for: 8-bit grey (read as grey, or as BGR by repeating it, as OpenCV does), or 8-bit RGB read
/// as BGR. None for anything else, OpenCV's to read (RGB read as grey: OpenCV weighs the
/// channels its own way); an error for a PNG that does not decode.
fn read_png(path: &std::path::Path, grey: bool) -> Result<Option<Mat>, String> {
    use opencv::core::{CV_8UC1, CV_8UC3};
    use png::{BitDepth, ColorType};
    let fail = |e: &dyn std::fmt::Display| format!("{}: {e}", path.display());
    let file = std::fs::File::open(path).map_err(|e| fail(&e))?;
    let mut head = [0u8; 8];
    let is_png = std::io::Read::read_exact(&mut &file, &mut head).is_ok()
        && head == [0x89, b'P', b'N', b'G', b'\r', b'\n', 0x1a, b'\n'];
    if !is_png {
        return Ok(None);
    }
    std::io::Seek::rewind(&mut &file).map_err(|e| fail(&e))?;
    let mut reader = png::Decoder::new(std::io::BufReader::new(file)).read_info().map_err(|e| fail(&e))?;
    let info = reader.info();
    let (w, h) = (info.width as i32, info.height as i32);
    let kind = match (info.color_type, info.bit_depth, grey) {
        (_, d, _) if d != BitDepth::Eight => return Ok(None),
        (ColorType::Grayscale, _, _) => CV_8UC1,
        (ColorType::Rgb, _, false) => CV_8UC3,
        _ => return Ok(None),
    };
    let mut m = Mat::new_rows_cols_with_default(h, w, kind, 0.into()).map_err(|e| fail(&e.message))?;
    let bytes = m.data_bytes_mut().map_err(|e| fail(&e.message))?;
    if bytes.len() != reader.output_buffer_size() {
        return Ok(None);
    }
    reader.next_frame(bytes).map_err(|e| fail(&e))?;
    let code = match (kind == CV_8UC1, grey) {
        (true, true) => return Ok(Some(m)),
        (true, false) => opencv::imgproc::COLOR_GRAY2BGR,
        (false, _) => opencv::imgproc::COLOR_RGB2BGR,
    };
    let mut out = Mat::default();
    opencv::imgproc::cvt_color_def(&m, &mut out, code).map_err(|e| fail(&e.message))?;
    Ok(Some(out))
}

#[cfg(test)]
mod tests {
    use super::{read_image, read_png};
    use opencv::core::{Mat, Scalar, Vector, CV_16UC1, CV_8UC1, CV_8UC3};
    use opencv::prelude::*;

    /// Noise, so that every pixel and channel differs from its neighbours and a swapped
    /// channel or a shifted row cannot match.
    fn noise(kind: i32) -> Mat {
        let mut m = Mat::new_rows_cols_with_default(37, 53, kind, 0.into()).unwrap();
        opencv::core::randu(&mut m, &Scalar::all(0.0), &Scalar::all(65535.0)).unwrap();
        m
    }

    fn same(a: &Mat, b: &Mat) -> bool {
        a.typ() == b.typ()
            && a.size().unwrap() == b.size().unwrap()
            && a.data_bytes().unwrap() == b.data_bytes().unwrap()
    }

    /// Whatever decodes it, a file reads as OpenCV's imread reads it: grey and RGB PNGs (the
    /// `png` crate's), as grey and as BGR, and those it leaves to OpenCV (16-bit, RGB as grey).
    #[test]
    fn pngs_read_as_opencv_reads_them() {
        let dir = tempfile::tempdir().unwrap();
        // Which reads the png crate takes: grey as either, RGB as BGR.
        let ours = [("grey.png", CV_8UC1, [true, true]), ("bgr.png", CV_8UC3, [false, true])];
        let opencvs = [("deep.png", CV_16UC1, [false, false]), ("bgr.bmp", CV_8UC3, [false, false])];
        for (name, kind, taken) in ours.into_iter().chain(opencvs) {
            let path = dir.path().join(name);
            opencv::imgcodecs::imwrite(path.to_str().unwrap(), &noise(kind), &Vector::new()).unwrap();
            for (k, (grey, flag)) in
                [(true, opencv::imgcodecs::IMREAD_GRAYSCALE), (false, opencv::imgcodecs::IMREAD_COLOR)]
                    .into_iter()
                    .enumerate()
            {
                assert_eq!(read_png(&path, grey).unwrap().is_some(), taken[k], "{name} as grey={grey}");
                let ours = read_image(&path, grey).unwrap();
                let theirs = opencv::imgcodecs::imread(path.to_str().unwrap(), flag).unwrap();
                assert!(same(&ours, &theirs), "{name} read as grey={grey}");
            }
        }
    }

    /// A PNG cut short is an error that names the file, not a frame of zeros.
    #[test]
    fn a_truncated_png_is_an_error_naming_it() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("cut.png");
        let mut bytes = Vector::<u8>::new();
        opencv::imgcodecs::imencode(".png", &noise(CV_8UC1), &mut bytes, &Vector::new()).unwrap();
        std::fs::write(&path, &bytes.as_slice()[..bytes.len() / 2]).unwrap();
        let e = read_image(&path, true).unwrap_err();
        assert!(e.contains("cut.png"), "{e}");
    }
}
