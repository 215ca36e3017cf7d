//! What a stage kind declares about itself: its parameters, its ports and the message type of
//! each port, and how to build it. The engine validates a graph against these declarations
//! before anything runs, so a mistyped port or parameter never reaches a process.

use serde::de::DeserializeOwned;

use crate::error::StageError;
use crate::stage::params::{Fault, ParamFault, Params};
use crate::stage::ports::PortSpec;
use crate::stage::StageImpl;

/// A stage kind: its name, its parameters (one `serde` struct), its ports, and how to build
/// it. A graph names kinds; the engine validates each stage's table against `Params` before
/// anything runs, and `build` gets the decoded struct.
pub trait StageKind: 'static {
    /// The name a graph file's `kind = "…"` uses.
    const NAME: &'static str;
    /// One line: what the kind does.
    const DOC: &'static str;
    /// The input ports, each an [`In`] constant's [`In::spec`], in the order of their indices.
    const INPUTS: &'static [PortSpec];
    /// The output ports, likewise from [`Out`] constants.
    const OUTPUTS: &'static [PortSpec];
    /// The kind's parameters. `#[serde(deny_unknown_fields)]`, a doc comment per field (the
    /// schema's description), defaults through serde; a file path is a
    /// [`crate::stage::params::FilePath`], a choice of words a [`crate::stage::params::OneOf`].
    type Params: DeserializeOwned + schemars::JsonSchema;

    /// What the types cannot say (a board that is not a board, a value out of range), checked
    /// by `posewatch check` before anything runs: Err((the parameter at fault, why)).
    fn check(_params: &Self::Params) -> Result<(), (&'static str, String)> {
        Ok(())
    }

    /// The stage, built: its files opened, its device found. An error says its kind: a
    /// stage whose parameters or files are at fault ([`StageError::config`]) is not
    /// restarted, since every life would fail the same way; one whose device is missing
    /// ([`StageError::device`]) may find it on a restart.
    fn build(ctx: &BuildContext, params: Self::Params) -> Result<StageImpl, StageError>;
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
    /// The run's health, for a stage that shows it.
    pub health: &'a crate::observe::feed::HealthFeed,
}

/// The folder in the output folder for what stages keep only for a restart within the run
/// (see [`BuildContext::scratch_dir`]).
pub const SCRATCH: &str = ".posewatch";

/// Removes the output folder's [`SCRATCH`]: when a run starts (what a killed run left) and
/// when it ends, however it ends.
pub fn remove_scratch(out_dir: &std::path::Path) {
    let _ = std::fs::remove_dir_all(out_dir.join(SCRATCH));
}

/// `stage`'s scratch folder in the output folder `out_dir`, made if it is not there.
pub fn scratch_dir_of(out_dir: &std::path::Path, stage: &str) -> Result<std::path::PathBuf, StageError> {
    let dir = out_dir.join(SCRATCH).join(stage);
    std::fs::create_dir_all(&dir).map_err(|e| StageError::output(format!("{}: cannot create: {e}", dir.display())))?;
    Ok(dir)
}

impl BuildContext<'_> {
    /// A folder of the stage's own, on the output's disk (the state folder may be tmpfs,
    /// which is memory), for files only a restart within this run needs: a restarted life
    /// finds them as the earlier one left them, and the run removes them when it ends.
    pub fn scratch_dir(&self) -> Result<std::path::PathBuf, StageError> {
        scratch_dir_of(self.out_dir, self.stage)
    }

    /// Opens `file_name` in the run's output folder (a path inside it: its folders are
    /// made) for a sink to write through a buffer (the path comes back for error messages).
    /// A first start creates it, with its header; a restart carries on the file its earlier life wrote: cut back to the last whole line
    /// or record (what a crash cut off mid-row), then appended to. A sink flushes whole
    /// rows, so what is on disk is always whole rows but for that one; and the file is synced
    /// to the disk every second ([`crate::os::durable`]), so a power cut loses at most that.
    pub fn open_output(
        &self,
        file_name: &str,
        layout: Layout,
    ) -> Result<(std::io::BufWriter<std::fs::File>, std::path::PathBuf), StageError> {
        use std::io::Write;
        let path = self.out_dir.join(file_name);
        let folder = path.parent().unwrap_or(self.out_dir);
        std::fs::create_dir_all(folder)
            .map_err(|e| StageError::output(format!("{}: cannot create output folder: {e}", folder.display())))?;
        let fail = |e: std::io::Error| StageError::output(format!("{}: {e}", path.display()));
        // Only a regular file is read back or cut: a device (a pipe, /dev/null) is written as is.
        let existing = std::fs::metadata(&path).ok();
        let regular = existing.as_ref().is_none_or(|m| m.is_file());
        let whole = match existing {
            Some(m) if self.attempt > 0 && m.is_file() => layout.whole(&std::fs::read(&path).map_err(fail)?),
            _ => 0,
        };
        let file = std::fs::OpenOptions::new()
            .create(true)
            .write(true)
            .truncate(regular && whole == 0)
            .open(&path)
            .map_err(fail)?;
        if regular {
            crate::os::durable::keep_synced(&file).map_err(fail)?;
        }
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

/// A [`StageKind`] as the engine holds it: its declarations, and its functions with the
/// parameter struct's type erased, so kinds of every parameter type sit in one registry.
#[derive(Clone, Copy)]
pub struct KindSpec {
    pub name: &'static str,
    pub doc: &'static str,
    pub inputs: &'static [PortSpec],
    pub outputs: &'static [PortSpec],
    /// The JSON Schema of the kind's parameters.
    pub schema: fn() -> serde_json::Value,
    /// Decodes a stage's parameters and runs the kind's own check: every fault found.
    pub check: fn(&Params) -> Result<(), Vec<ParamFault>>,
    pub build: fn(&BuildContext) -> Result<StageImpl, StageError>,
}

impl KindSpec {
    pub fn of<K: StageKind>() -> KindSpec {
        KindSpec {
            name: K::NAME,
            doc: K::DOC,
            inputs: K::INPUTS,
            outputs: K::OUTPUTS,
            schema: schema_of::<K>,
            check: check_of::<K>,
            build: build_of::<K>,
        }
    }

    pub fn input(&self, name: &str) -> Option<(usize, &PortSpec)> {
        self.inputs.iter().enumerate().find(|(_, p)| p.name == name)
    }

    pub fn output(&self, name: &str) -> Option<(usize, &PortSpec)> {
        self.outputs.iter().enumerate().find(|(_, p)| p.name == name)
    }
}

fn schema_of<K: StageKind>() -> serde_json::Value {
    let mut schema = schemars::SchemaGenerator::default().into_root_schema_for::<K::Params>();
    schema.insert("title".into(), K::NAME.into());
    schema.insert("description".into(), K::DOC.into());
    schema.to_value()
}

fn check_of<K: StageKind>(params: &Params) -> Result<(), Vec<ParamFault>> {
    let decoded = params.decode_all::<K::Params>()?;
    K::check(&decoded)
        .map_err(|(param, message)| vec![ParamFault { param: param.to_string(), fault: Fault::Check, message }])
}

fn build_of<K: StageKind>(ctx: &BuildContext) -> Result<StageImpl, StageError> {
    let params = ctx.params.decode::<K::Params>().map_err(|f| StageError::config(f.to_string()))?;
    K::build(ctx, params)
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
