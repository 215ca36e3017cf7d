//! What a stage kind declares about itself: its parameters, its ports and the message type of
//! each port, and how to build it. The engine validates a graph against these declarations
//! before anything runs, so a mistyped port or parameter never reaches a process.

use crate::params::{ParamValue, Params};
use crate::stage::StageImpl;

/// The type of a parameter's value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ParamType {
    Str,
    Int,
    Float,
    Bool,
    /// A file path, resolved relative to the graph file's folder.
    Path,
    /// One of a fixed set of words.
    OneOf(&'static [&'static str]),
}

impl ParamType {
    pub fn describe(&self) -> String {
        match self {
            ParamType::Str => "a string".into(),
            ParamType::Int => "an integer".into(),
            ParamType::Float => "a number".into(),
            ParamType::Bool => "true or false".into(),
            ParamType::Path => "a file path (string)".into(),
            ParamType::OneOf(words) => format!("one of {}", words.join(", ")),
        }
    }

    /// Whether `value` is acceptable for this type (integers are accepted where numbers are).
    pub fn accepts(&self, value: &ParamValue) -> bool {
        match (self, value) {
            (ParamType::Str | ParamType::Path, ParamValue::Str(_)) => true,
            (ParamType::Int, ParamValue::Int(_)) => true,
            (ParamType::Float, ParamValue::Float(_) | ParamValue::Int(_)) => true,
            (ParamType::Bool, ParamValue::Bool(_)) => true,
            (ParamType::OneOf(words), ParamValue::Str(s)) => words.contains(&s.as_str()),
            _ => false,
        }
    }
}

#[derive(Debug, Clone, Copy)]
pub struct ParamSpec {
    pub name: &'static str,
    pub ty: ParamType,
    /// `None`: the parameter is required. `Some(v)`: the default, written as a TOML value.
    pub default: Option<&'static str>,
    pub doc: &'static str,
}

/// The type of the messages on a port. Two ports connect only if their types are equal.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MsgType {
    pub name: &'static str,
    /// `Some(n)`: every message is exactly `n` bytes (a fixed-size `#[repr(C)]` type).
    /// `None`: variable size up to a capacity the stage states when it is built (frames).
    pub fixed_size: Option<usize>,
}

#[derive(Debug, Clone, Copy)]
pub struct PortSpec {
    pub name: &'static str,
    pub msg: MsgType,
}

/// Everything a stage gets when it is built.
pub struct BuildContext<'a> {
    pub stage: &'a str,
    pub params: &'a Params,
    /// The run's output folder (`--out`), created before any stage is built.
    pub out_dir: &'a std::path::Path,
    /// 0 for the stage's first start, n for its n-th restart (which carries on the run).
    pub attempt: u32,
    /// For a source: the sequence number to carry on from (after the last one an earlier
    /// life sent; 0 on a first start).
    pub resume: u64,
}

impl BuildContext<'_> {
    /// Opens `file_name` in the run's output folder for a sink to write through a buffer
    /// (the path comes back for error messages). A first start creates it, with its header;
    /// a restart carries on the file its earlier life wrote: cut back to the last whole line
    /// or record (what a crash cut off mid-row), then appended to. A sink flushes whole
    /// rows, so what is on disk is always whole rows but for that one.
    pub fn open_output(&self, file_name: &str, layout: Layout) -> Result<(std::io::BufWriter<std::fs::File>, std::path::PathBuf), String> {
        use std::io::Write;
        std::fs::create_dir_all(self.out_dir).map_err(|e| format!("{}: cannot create output folder: {e}", self.out_dir.display()))?;
        let path = self.out_dir.join(file_name);
        let fail = |e: std::io::Error| format!("{}: {e}", path.display());
        // Only a regular file is read back or cut: a device (a pipe, /dev/null) is written as is.
        let existing = std::fs::metadata(&path).ok();
        let regular = existing.as_ref().is_none_or(|m| m.is_file());
        let whole = match existing {
            Some(m) if self.attempt > 0 && m.is_file() => layout.whole(&std::fs::read(&path).map_err(fail)?),
            _ => 0,
        };
        let file = std::fs::OpenOptions::new().create(true).write(true).truncate(regular && whole == 0).open(&path).map_err(fail)?;
        let mut w = std::io::BufWriter::new(file);
        if regular && whole > 0 {
            w.get_ref().set_len(whole as u64).map_err(fail)?;
            std::io::Seek::seek(&mut w, std::io::SeekFrom::End(0)).map_err(fail)?;
        }
        if let (0, Layout::Lines { header: Some(h) }) = (whole, &layout) {
            writeln!(w, "{h}").and_then(|_| w.flush()).map_err(fail)?;
        }
        Ok((w, path))
    }
}

/// How a sink's file is laid out, for a restart to find where its whole rows end.
pub enum Layout<'a> {
    /// Lines of text, the first a header if given.
    Lines { header: Option<&'a str> },
    /// Binary records: the length of the longest run of whole records at the start.
    Records(fn(&[u8]) -> usize),
}

impl Layout<'_> {
    fn whole(&self, bytes: &[u8]) -> usize {
        match self {
            Layout::Lines { .. } => bytes.iter().rposition(|b| *b == b'\n').map_or(0, |i| i + 1),
            Layout::Records(whole) => whole(bytes).min(bytes.len()),
        }
    }
}

pub type BuildFn = fn(&BuildContext) -> Result<StageImpl, String>;

/// A kind's own check of its resolved parameters: Err((parameter, reason)).
pub type CheckFn = fn(&crate::params::Params) -> Result<(), (&'static str, String)>;

#[derive(Clone, Copy)]
pub struct KindSpec {
    pub name: &'static str,
    pub doc: &'static str,
    pub params: &'static [ParamSpec],
    pub inputs: &'static [PortSpec],
    pub outputs: &'static [PortSpec],
    /// What the types cannot say about the parameters (a board that is not a board, a value
    /// out of range), checked by `posewatch check` before anything runs: the parameter at
    /// fault and why.
    pub check: Option<CheckFn>,
    pub build: BuildFn,
}

impl KindSpec {
    pub fn input(&self, name: &str) -> Option<(usize, &PortSpec)> {
        self.inputs.iter().enumerate().find(|(_, p)| p.name == name)
    }

    pub fn output(&self, name: &str) -> Option<(usize, &PortSpec)> {
        self.outputs.iter().enumerate().find(|(_, p)| p.name == name)
    }

    pub fn param(&self, name: &str) -> Option<&ParamSpec> {
        self.params.iter().find(|p| p.name == name)
    }
}

/// The stage kinds a program knows.
#[derive(Clone, Default)]
pub struct Registry {
    kinds: Vec<KindSpec>,
}

impl Registry {
    pub fn new(kinds: Vec<KindSpec>) -> Self {
        Self { kinds }
    }

    pub fn get(&self, name: &str) -> Option<&KindSpec> {
        self.kinds.iter().find(|k| k.name == name)
    }

    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.kinds.iter().map(|k| k.name)
    }

    pub fn kinds(&self) -> &[KindSpec] {
        &self.kinds
    }
}
