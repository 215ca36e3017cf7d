//! Where `capture`'s frames come from, as a graph's `source` writes it.

use serde::{Deserialize, Serialize};

/// Where the frames come from, as a graph's `source` writes it: decoded once, where the graph
/// is read, and refused there with what was expected.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(try_from = "String", into = "String")]
pub enum FrameSource {
    Synthetic,
    Images(String),
    Video(String),
    /// A V4L2 device's index (`/dev/videoN`).
    Camera(i32),
}

impl TryFrom<String> for FrameSource {
    type Error = String;

    fn try_from(text: String) -> Result<FrameSource, String> {
        match text.split_once(':').unwrap_or((&text, "")) {
            ("synthetic", "") => Ok(FrameSource::Synthetic),
            ("images", glob) if !glob.is_empty() => Ok(FrameSource::Images(glob.to_string())),
            ("video", path) if !path.is_empty() => Ok(FrameSource::Video(path.to_string())),
            ("camera", index) => index
                .parse()
                .map(FrameSource::Camera)
                .map_err(|_| format!("`camera:{index}`: expected a device index, such as camera:0")),
            _ => Err(format!("`{text}` is not a source")),
        }
    }
}

impl From<FrameSource> for String {
    fn from(s: FrameSource) -> String {
        match s {
            FrameSource::Synthetic => "synthetic".to_string(),
            FrameSource::Images(glob) => format!("images:{glob}"),
            FrameSource::Video(path) => format!("video:{path}"),
            FrameSource::Camera(i) => format!("camera:{i}"),
        }
    }
}

crate::kinds::params::string_schema!(FrameSource, "^(synthetic|images:.+|video:.+|camera:[0-9]+)$");
