//! CAMPAIGN.toml: the flights of a campaign, each the folder a comparison wrote, with its
//! conditions as free `key = value` pairs:
//!
//! ```toml
//! title = "Height and yaw, as the seed flew them"
//!
//! [[flight]]
//! folder = "h1-yaw0"     # relative to this file
//! height_m = 1
//! yaw_deg = 0
//! ```
//!
//! A condition's levels are its values' text; numbers are ordered by value, words by where
//! they first appear. The first level is the one the others are measured against.

use std::path::{Path, PathBuf};

use serde::Deserialize;
use toml::{Spanned, Value};

/// One flight: where its comparison is, and its level of each of the campaign's conditions.
pub struct Flight {
    pub name: String,
    pub folder: PathBuf,
    /// Where the flight's `[[flight]]` table starts, for messages.
    pub line: usize,
    /// The index of this flight's level, per condition.
    pub levels: Vec<usize>,
}

pub struct Campaign {
    pub path: PathBuf,
    pub title: String,
    pub conditions: Vec<String>,
    pub levels: Vec<Vec<String>>,
    pub flights: Vec<Flight>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FileText {
    title: Option<String>,
    #[serde(default)]
    flight: Vec<Spanned<toml::Table>>,
}

/// A flight as written, before the conditions are gathered.
struct Entry {
    name: String,
    folder: PathBuf,
    line: usize,
    conditions: Vec<(String, Value)>,
}

impl Campaign {
    pub fn read(path: &Path) -> Result<Campaign, String> {
        let name = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| format!("{name}: {e}"))?;
        let file: FileText = toml::from_str(&text).map_err(|e| format!("{name}: {e}"))?;
        let here = path.parent().unwrap_or(Path::new("."));
        let at = |span: std::ops::Range<usize>| text[..span.start.min(text.len())].matches('\n').count() + 1;
        let mut entries = Vec::new();
        for (i, table) in file.flight.iter().enumerate() {
            let line = at(table.span());
            entries.push(entry(table.get_ref(), here, i + 1).map_err(|e| format!("{name}:{line}: {e}"))?);
            entries.last_mut().expect("pushed").line = line;
        }
        if entries.len() < 2 {
            return Err(format!(
                "{name}: {} [[flight]] tables: a campaign compares two flights or more",
                entries.len()
            ));
        }
        for (i, e) in entries.iter().enumerate() {
            if let Some(first) = entries[..i].iter().find(|o| o.folder == e.folder) {
                return Err(format!(
                    "{name}:{}: {} is the folder of the flight at line {} too: each flight is counted once",
                    e.line,
                    e.folder.display(),
                    first.line
                ));
            }
        }
        let (conditions, levels, of) = gather(&entries).map_err(|e| format!("{name}:{e}"))?;
        let flights = entries
            .into_iter()
            .zip(of)
            .map(|(e, levels)| Flight { name: e.name, folder: e.folder, line: e.line, levels })
            .collect();
        Ok(Campaign {
            path: path.to_path_buf(),
            title: file.title.unwrap_or_else(|| "Campaign".into()),
            conditions,
            levels,
            flights,
        })
    }
}

/// Flight `index`'s table: its folder, checked to hold a comparison, and its conditions.
fn entry(table: &toml::Table, here: &Path, index: usize) -> Result<Entry, String> {
    let (folder, written) = match table.get("folder") {
        Some(Value::String(f)) => (here.join(f), f.clone()),
        Some(v) => return Err(format!("flight {index}: `folder` is {v}, expected the text of a folder's path")),
        None => return Err(format!("flight {index}: no `folder`, expected the folder its comparison wrote")),
    };
    if !folder.join("compare.json").is_file() {
        return Err(format!(
            "flight {index}: {} holds no compare.json: expected the folder a comparison wrote (posewatch compare --out, or posewatch run --out with a compare stage)",
            folder.display()
        ));
    }
    let name = match table.get("name") {
        Some(Value::String(n)) => n.clone(),
        Some(v) => return Err(format!("flight {index}: `name` is {v}, expected text")),
        None => written,
    };
    let mut conditions = Vec::new();
    for (key, value) in table.iter().filter(|(k, _)| !matches!(k.as_str(), "folder" | "name")) {
        match value {
            Value::String(_) | Value::Integer(_) | Value::Float(_) | Value::Boolean(_) => {
                conditions.push((key.clone(), value.clone()))
            }
            other => {
                return Err(format!(
                    "flight {index}: condition `{key}` is {other}, expected one value (text, a number or true/false)"
                ))
            }
        }
    }
    Ok(Entry { name, folder, line: 0, conditions })
}

/// The conditions in the order they first appear, each with its levels, and each flight's
/// level of each; every flight must give every condition.
fn gather(entries: &[Entry]) -> Result<(Vec<String>, Vec<Vec<String>>, Vec<Vec<usize>>), String> {
    let mut names: Vec<String> = Vec::new();
    for e in entries {
        for (k, _) in &e.conditions {
            if !names.contains(k) {
                names.push(k.clone());
            }
        }
    }
    let mut levels = Vec::new();
    for name in &names {
        let mut values: Vec<&Value> = Vec::new();
        for e in entries {
            let v = e.conditions.iter().find(|(k, _)| k == name).map(|(_, v)| v).ok_or_else(|| {
                let by = entries.iter().find(|o| o.conditions.iter().any(|(k, _)| k == name)).expect("named");
                format!(
                    "{}: flight {} does not say its `{name}` (the flight at line {} does): every flight gives every condition",
                    e.line, e.name, by.line
                )
            })?;
            values.push(v);
        }
        levels.push(ordered(&values));
    }
    let of = entries
        .iter()
        .map(|e| {
            names
                .iter()
                .zip(&levels)
                .map(|(name, lv)| {
                    let v = &e.conditions.iter().find(|(k, _)| k == name).expect("checked").1;
                    lv.iter().position(|l| *l == text(v)).expect("a level of its own")
                })
                .collect()
        })
        .collect();
    Ok((names, levels, of))
}

/// A condition's distinct levels: by value if every one is a number, else as they first appear.
fn ordered(values: &[&Value]) -> Vec<String> {
    let number = |v: &Value| match v {
        Value::Integer(i) => Some(*i as f64),
        Value::Float(f) => Some(*f),
        _ => None,
    };
    let mut distinct: Vec<&Value> = Vec::new();
    for v in values {
        if !distinct.iter().any(|d| text(d) == text(v)) {
            distinct.push(v);
        }
    }
    if distinct.iter().all(|v| number(v).is_some()) {
        distinct.sort_by(|a, b| number(a).unwrap_or(0.0).total_cmp(&number(b).unwrap_or(0.0)));
    }
    distinct.into_iter().map(text).collect()
}

/// A level's name: text as written, numbers and booleans as TOML writes them.
fn text(v: &Value) -> String {
    match v {
        Value::String(s) => s.clone(),
        other => other.to_string(),
    }
}
