//! Frames from files, as a capture source and the study read them: image files by glob
//! pattern, read by OpenCV, and the frame-times CSV (`source,t_unix_s`) that gives each frame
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
pub fn read_image(path: &std::path::Path, grey: bool) -> Result<Mat, String> {
    let flag = if grey { opencv::imgcodecs::IMREAD_GRAYSCALE } else { opencv::imgcodecs::IMREAD_COLOR };
    let m = opencv::imgcodecs::imread(path.to_string_lossy().as_ref(), flag)
        .map_err(|e| format!("{}: {}", path.display(), e.message))?;
    if m.empty() {
        return Err(format!("{}: not an image OpenCV can read", path.display()));
    }
    Ok(m)
}
