//! A reader of the part of OpenCV's FileStorage YAML that camera files use: top-level
//! `key: scalar` lines and matrices (`!!opencv-matrix` blocks of rows, cols, dt and data, or
//! the same block untagged, as ROS camera_info files write it). Files are written by
//! OpenCV (`cv2.FileStorage`, `posewatch calibrate`) and read here.
//!
//! Why not OpenCV's own parser: OpenCV 4.6's YAML parser loops forever on some damaged
//! files (`posewatch bench fuzz` found one, which cv2.FileStorage hangs on as well), and a
//! camera file is outside input. This one reads line by line, each line once, and names the
//! line of anything it cannot read.

use std::collections::BTreeMap;

#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    Scalar(String),
    Matrix {
        rows: usize,
        cols: usize,
        data: Vec<f64>,
    },
    /// A block posewatch does not read (a nested mapping under a key of another tool's).
    Other,
}

/// Top-level keys, each with its value and the line it starts on.
pub type Doc = BTreeMap<String, (Value, usize)>;

/// The most elements a matrix may have: a camera file's are 3×3 and 1×14 at most; a
/// calibration's per-view errors a few hundred.
const MAX_ELEMENTS: usize = 100_000;

pub fn parse(name: &str, text: &str) -> Result<Doc, String> {
    let mut doc = Doc::new();
    let lines: Vec<(usize, &str)> = text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, strip_comment(l)))
        .filter(|(_, l)| !l.trim().is_empty())
        .collect();
    let mut i = 0;
    while i < lines.len() {
        let (n, line) = lines[i];
        i += 1;
        let t = line.trim();
        if n == 1 && t.starts_with("%YAML") || t == "---" || t == "..." {
            continue;
        }
        if indent(line) > 0 {
            return Err(format!("{name}:{n}: an indented line where a top-level `key: value` was expected"));
        }
        let (key, rest) = split_key(t).ok_or_else(|| format!("{name}:{n}: expected `key: value`"))?;
        let rest = rest.trim();
        // A block: the lines after this one that are indented.
        let start = i;
        while i < lines.len() && indent(lines[i].1) > 0 {
            i += 1;
        }
        let block = &lines[start..i];
        let value = if rest.is_empty() || rest.starts_with("!!") {
            if rest.is_empty() || rest == "!!opencv-matrix" {
                matrix(name, block, rest == "!!opencv-matrix")?.unwrap_or(Value::Other)
            } else {
                Value::Other
            }
        } else if !block.is_empty() && !rest.starts_with('[') {
            return Err(format!("{name}:{}: an indented line under `{key}`, which already has a value", block[0].0));
        } else {
            Value::Scalar(unquote(rest).to_string())
        };
        doc.insert(key.to_string(), (value, n));
    }
    Ok(doc)
}

/// A matrix block, or None if the block is not one (an untagged block that is no mapping of
/// rows, cols and data: a list of names, another tool's settings).
fn matrix(name: &str, block: &[(usize, &str)], tagged: bool) -> Result<Option<Value>, String> {
    let mut fields: BTreeMap<&str, (usize, String)> = BTreeMap::new();
    let mut k = 0;
    while k < block.len() {
        let (n, line) = block[k];
        k += 1;
        let Some((key, rest)) = split_key(line.trim()) else {
            return if tagged { Err(format!("{name}:{n}: expected `key: value` in a matrix")) } else { Ok(None) };
        };
        let mut value = rest.trim().to_string();
        if value.starts_with('[') {
            // A flow sequence runs on over the following lines until its `]`.
            while !value.contains(']') {
                let Some(&(_, more)) = block.get(k) else {
                    return Err(format!("{name}:{n}: `{key}: [` is not closed by a `]`"));
                };
                value.push(' ');
                value.push_str(more.trim());
                k += 1;
            }
        }
        fields.insert(key, (n, value));
    }
    let (Some(rows), Some(cols), Some(data)) = (fields.get("rows"), fields.get("cols"), fields.get("data")) else {
        return Ok(None);
    };
    let count = |(n, v): &(usize, String), what: &str| {
        v.parse::<usize>().map_err(|_| format!("{name}:{n}: {what} `{v}` is not a whole number"))
    };
    let (r, c) = (count(rows, "rows")?, count(cols, "cols")?);
    let (n, text) = data;
    let inner = text
        .trim()
        .strip_prefix('[')
        .and_then(|t| t.trim_end().strip_suffix(']'))
        .ok_or_else(|| format!("{name}:{n}: data: expected `[ numbers, ... ]`"))?;
    let values: Vec<f64> = inner
        .split(',')
        .map(str::trim)
        .filter(|v| !v.is_empty())
        .map(|v| number(v).ok_or_else(|| format!("{name}:{n}: data: `{v}` is not a number")))
        .collect::<Result<_, _>>()?;
    if r.checked_mul(c).is_none_or(|rc| rc != values.len() || rc > MAX_ELEMENTS) {
        return Err(format!("{name}:{n}: a {r}x{c} matrix with {} values", values.len()));
    }
    Ok(Some(Value::Matrix { rows: r, cols: c, data: values }))
}

/// A number as OpenCV writes it (`1.`, `-8.0000000000000002e-02`, `.Nan`, `.Inf`).
fn number(v: &str) -> Option<f64> {
    match v {
        ".Nan" | ".nan" | ".NaN" => Some(f64::NAN),
        ".Inf" | ".inf" | "+.Inf" => Some(f64::INFINITY),
        "-.Inf" | "-.inf" => Some(f64::NEG_INFINITY),
        _ => v.parse().ok(),
    }
}

fn indent(line: &str) -> usize {
    line.len() - line.trim_start().len()
}

/// `key: rest` (a key is a plain word; `key:` alone has an empty rest).
fn split_key(t: &str) -> Option<(&str, &str)> {
    let (key, rest) = t.split_once(':')?;
    let key = unquote(key.trim());
    let plain = !key.is_empty() && key.chars().all(|c| c.is_alphanumeric() || "_-.".contains(c));
    (plain && (rest.is_empty() || rest.starts_with(' '))).then_some((key, rest))
}

fn unquote(s: &str) -> &str {
    s.strip_prefix('"').and_then(|s| s.strip_suffix('"')).unwrap_or(s)
}

/// A line without its comment (`#` at the start or after a space, outside quotes).
fn strip_comment(line: &str) -> &str {
    let mut quoted = false;
    let mut prev = ' ';
    for (i, c) in line.char_indices() {
        match c {
            '"' => quoted = !quoted,
            '#' if !quoted && prev.is_whitespace() => return &line[..i],
            _ => {}
        }
        prev = c;
    }
    line
}

#[cfg(test)]
mod tests {
    use super::*;

    /// As cv2.FileStorage writes a calibration (its long numbers wrap over lines).
    const CV2: &str = "%YAML:1.0\n---\ncalibration_time: \"Wed 16 Dec\"\nimage_width: 640\nimage_height: 480\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 5.5425600000000000e+02, 0., 320., 0.,\n       554.256, 240., 0., 0., 1. ]\nflags: 0\nview_names:\n   - \"left01.jpg\"\n   - \"left02.jpg\"\n";

    #[test]
    fn reads_what_cv2_writes() {
        let doc = parse("c.yml", CV2).unwrap();
        assert_eq!(doc["image_width"].0, Value::Scalar("640".into()));
        assert_eq!(doc["calibration_time"].0, Value::Scalar("Wed 16 Dec".into()));
        let Value::Matrix { rows, cols, data } = &doc["camera_matrix"].0 else { panic!("{doc:?}") };
        assert_eq!((*rows, *cols, data.len(), data[0], data[4]), (3, 3, 9, 554.256, 554.256));
        assert_eq!(doc["camera_matrix"].1, 6);
        assert_eq!(doc["view_names"].0, Value::Other);
    }

    /// ROS camera_info files give the same matrices untagged.
    #[test]
    fn reads_a_ros_camera_info_file() {
        let ros = "image_width: 640\nimage_height: 480\ncamera_name: narrow\ncamera_matrix:\n  rows: 3\n  cols: 3\n  data: [500, 0, 320, 0, 500, 240, 0, 0, 1]\ndistortion_model: plumb_bob\n";
        let doc = parse("ros.yaml", ros).unwrap();
        assert!(matches!(&doc["camera_matrix"].0, Value::Matrix { rows: 3, cols: 3, .. }));
    }

    #[test]
    fn names_the_line_it_cannot_read() {
        let bad = "%YAML:1.0\n   dt: d\n ncv-matrix\n   ";
        assert_eq!(
            parse("h.yml", bad).unwrap_err(),
            "h.yml:2: an indented line where a top-level `key: value` was expected"
        );
        let unclosed = "m: !!opencv-matrix\n   rows: 1\n   cols: 2\n   data: [ 1., 2.\n";
        assert_eq!(parse("u.yml", unclosed).unwrap_err(), "u.yml:4: `data: [` is not closed by a `]`");
        let short = "m: !!opencv-matrix\n   rows: 2\n   cols: 2\n   data: [ 1., 2. ]\n";
        assert_eq!(parse("s.yml", short).unwrap_err(), "s.yml:4: a 2x2 matrix with 2 values");
    }
}
