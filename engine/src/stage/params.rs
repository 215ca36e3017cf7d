//! A stage's parameters. Each stage kind declares them as one `serde` struct with
//! `deny_unknown_fields` and a doc comment per field (see [`crate::stage::spec::StageKind`]); that
//! struct is the only description of them, so validation, the JSON Schema of graph files
//! and the stage itself cannot disagree.
//!
//! Between validation and the stage they travel as [`Params`], the stage's TOML table with
//! `--set` applied and file paths resolved, and are decoded into the struct where they are used.

use std::fmt;
use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// A stage's parameters as validated: what the graph file gave, `--set` applied, paths resolved.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Params {
    table: toml::Table,
}

impl Params {
    pub fn new(table: toml::Table) -> Self {
        Self { table }
    }

    /// The kind's parameter struct, or the first parameter that does not fit it.
    pub fn decode<T: DeserializeOwned>(&self) -> Result<T, ParamFault> {
        decode(&self.table)
    }

    /// The kind's parameter struct, or every parameter that does not fit it: serde stops at
    /// the first, so each is taken out in turn and the rest decoded again, until they fit or
    /// a required one is missing.
    pub fn decode_all<T: DeserializeOwned>(&self) -> Result<T, Vec<ParamFault>> {
        let mut table = self.table.clone();
        let mut faults: Vec<ParamFault> = Vec::new();
        loop {
            match decode(&table) {
                Ok(t) if faults.is_empty() => return Ok(t),
                Ok(_) => return Err(faults),
                Err(f) => {
                    let taken_out = table.remove(&f.param).is_some();
                    // A required parameter taken out for its value is not missing as well.
                    if !(f.fault == Fault::Missing && faults.iter().any(|g| g.param == f.param)) {
                        faults.push(f);
                    }
                    if !taken_out {
                        return Err(faults);
                    }
                }
            }
        }
    }
}

fn decode<T: DeserializeOwned>(table: &toml::Table) -> Result<T, ParamFault> {
    serde_path_to_error::deserialize(toml::Value::Table(table.clone())).map_err(|e| {
        let path = e.path().to_string();
        let message = plain(&e.into_inner().to_string());
        let named = |prefix: &str| message.strip_prefix(prefix).and_then(|m| m.split('`').next()).map(str::to_string);
        match (named("unknown field `"), named("missing field `")) {
            (Some(param), _) => ParamFault { param, fault: Fault::Unknown, message },
            (_, Some(param)) => ParamFault { param, fault: Fault::Missing, message },
            _ => ParamFault { param: path, fault: Fault::Invalid, message },
        }
    })
}

/// What is wrong with a parameter.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fault {
    /// The kind has no parameter of that name.
    Unknown,
    /// A required parameter was not given.
    Missing,
    /// Its value is not of the parameter's type, or not one of its words.
    Invalid,
    /// The kind's own check refused it.
    Check,
}

/// A parameter that does not fit its kind: its name, what is wrong, and why in words.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamFault {
    pub param: String,
    pub fault: Fault,
    pub message: String,
}

impl fmt::Display for ParamFault {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.param, self.message)
    }
}

/// serde's message, first line only (toml appends where it was, which the caller says better),
/// with Rust's type names in the words of a TOML file.
fn plain(message: &str) -> String {
    let first = message.lines().next().unwrap_or(message).trim();
    [
        ("f64", "a number"),
        ("f32", "a number"),
        ("i64", "an integer"),
        ("i32", "an integer"),
        ("u64", "a whole number, 0 or more"),
        ("u32", "a whole number, 0 or more"),
        ("usize", "a whole number, 0 or more"),
        ("a boolean", "true or false"),
    ]
    .iter()
    .fold(first.to_string(), |m, (rust, words)| m.replace(&format!("expected {rust}"), &format!("expected {words}")))
}

/// A file the graph names. Written relative to the graph file's folder, it reaches the stage
/// resolved against it (a path given with `--set` is relative to where the user stands).
/// Its JSON Schema is a string of format `path`, which is how validation finds the paths. An
/// empty path is no path: an `Option<FilePath>` given `""` is `None`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(transparent)]
pub struct FilePath(PathBuf);

/// The JSON Schema `format` of a [`FilePath`].
pub const PATH_FORMAT: &str = "path";

impl FilePath {
    pub fn as_path(&self) -> &Path {
        &self.0
    }
}

impl schemars::JsonSchema for FilePath {
    fn schema_name() -> std::borrow::Cow<'static, str> {
        "FilePath".into()
    }

    fn json_schema(_: &mut schemars::SchemaGenerator) -> schemars::Schema {
        schemars::json_schema!({ "type": "string", "format": PATH_FORMAT, "description": "a file path, relative to the graph file's folder" })
    }
}

/// The words a [`OneOf`] parameter may take, each with the value it stands for; the first is
/// the default. The domain that owns the values (its solvers, its detectors) writes this
/// table once, and a graph file, the schema and the command line all read it.
pub trait Choices: Copy + PartialEq + fmt::Debug + Send + Sync + 'static {
    const CHOICES: &'static [(&'static str, Self)];

    /// The value `word` stands for, or what was expected instead.
    fn parse(word: &str) -> Result<Self, String> {
        Self::CHOICES.iter().find(|(w, _)| *w == word).map(|(_, v)| *v).ok_or_else(|| {
            let words: Vec<&str> = Self::CHOICES.iter().map(|(w, _)| *w).collect();
            format!("`{word}` is not one of {}", words.join(", "))
        })
    }

    /// The word for this value, as a graph file writes it.
    fn word(self) -> &'static str {
        Self::CHOICES.iter().find(|(_, v)| *v == self).map_or("?", |(w, _)| w)
    }

    /// Every word, in the table's order.
    fn words() -> Vec<&'static str> {
        Self::CHOICES.iter().map(|(w, _)| *w).collect()
    }
}

/// A parameter that is one of a fixed set of words, held as the value the word stands for:
/// refused when it is none of them (with the words it may be), and listed as an `enum` in the
/// schema. Decoded once, where the graph is read.
#[derive(Clone, Copy, PartialEq)]
pub struct OneOf<C: Choices>(pub C);

impl<C: Choices> OneOf<C> {
    pub fn get(self) -> C {
        self.0
    }
}

impl<C: Choices> Default for OneOf<C> {
    fn default() -> Self {
        OneOf(C::CHOICES[0].1)
    }
}

impl<C: Choices> fmt::Debug for OneOf<C> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:?}", self.0.word())
    }
}

impl<'de, C: Choices> Deserialize<'de> for OneOf<C> {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let word = String::deserialize(d)?;
        C::parse(&word).map(OneOf).map_err(serde::de::Error::custom)
    }
}

impl<C: Choices> Serialize for OneOf<C> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.0.word())
    }
}

impl<C: Choices> schemars::JsonSchema for OneOf<C> {
    fn schema_name() -> std::borrow::Cow<'static, str> {
        format!("OneOf_{}", C::words().join("_")).into()
    }

    fn inline_schema() -> bool {
        true
    }

    fn json_schema(_: &mut schemars::SchemaGenerator) -> schemars::Schema {
        schemars::json_schema!({ "type": "string", "enum": C::words() })
    }
}

/// Names of the parameters of `schema` (an object schema as schemars writes it) that are file
/// paths, wherever the path's schema sits (directly, in an `Option`'s, behind a `$ref`).
pub fn path_params(schema: &serde_json::Value) -> Vec<String> {
    fn is_path(s: &serde_json::Value, root: &serde_json::Value) -> bool {
        match s {
            serde_json::Value::Object(m) => {
                if m.get("format").and_then(|f| f.as_str()) == Some(PATH_FORMAT) {
                    return true;
                }
                if let Some(r) = m.get("$ref").and_then(|r| r.as_str()).and_then(|r| r.strip_prefix("#/")) {
                    let target = r.split('/').try_fold(root, |v, k| v.get(k));
                    if target.is_some_and(|t| is_path(t, root)) {
                        return true;
                    }
                }
                ["anyOf", "oneOf", "allOf"]
                    .iter()
                    .filter_map(|k| m.get(*k)?.as_array())
                    .flatten()
                    .any(|s| is_path(s, root))
            }
            _ => false,
        }
    }
    let Some(props) = schema.get("properties").and_then(|p| p.as_object()) else { return Vec::new() };
    props.iter().filter(|(_, s)| is_path(s, schema)).map(|(k, _)| k.clone()).collect()
}
