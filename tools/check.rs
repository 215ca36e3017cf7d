//! `posewatch check GRAPH`: every mistake in a graph file, as FILE:LINE:COL: message.

use std::path::PathBuf;

use posewatch_engine::graph::{Graph, Override};

use crate::Failure;

#[derive(clap::Args)]
pub struct Args {
    /// The graph file (TOML).
    pub graph: PathBuf,
    /// Override a parameter: stage.param=value (repeatable).
    #[arg(long = "set", value_name = "STAGE.PARAM=VALUE")]
    pub set: Vec<String>,
}

pub fn main(args: Args) -> Result<(), Failure> {
    let graph = load(&args.graph, &args.set)?;
    println!("{}: ok: {} stages ({})", args.graph.display(), graph.stages.len(), graph.stages.iter().map(|s| format!("{} [{}]", s.name, s.kind.name)).collect::<Vec<_>>().join(", "));
    Ok(())
}

/// Loads and validates a graph; every error goes into one message, a line each.
pub fn load(path: &std::path::Path, set: &[String]) -> Result<Graph, Failure> {
    let overrides = set.iter().map(|s| Override::parse(s)).collect::<Result<Vec<_>, _>>().map_err(Failure::Input)?;
    Graph::load(path, &posewatch_stages::registry(), &overrides).map_err(|errors| Failure::Input(errors.iter().map(|e| e.to_string()).collect::<Vec<_>>().join("\n")))
}
