//! `posewatch check GRAPH`: every mistake in a graph file, as FILE:LINE:COL: message.

use std::path::PathBuf;

use posewatch_engine::graph::{Graph, Override};

use crate::failure::Failure;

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
    println!(
        "{}: ok: {} stages ({})",
        args.graph.display(),
        graph.stages.len(),
        graph.stages.iter().map(|s| format!("{} [{}]", s.name, s.kind.name)).collect::<Vec<_>>().join(", ")
    );
    // Each host's part was checked with the graph: say what each runs and what crosses.
    for host in graph.hosts.iter().filter(|_| graph.has_hosts()) {
        let part =
            graph.part(&host.name).map_err(|e| Failure::Input(format!("{}: {}", graph.file.display(), e.message)))?;
        let stages: Vec<&str> =
            (0..part.stages.len()).filter(|&k| part.runs(k)).map(|k| part.stages[k].name.as_str()).collect();
        let out: Vec<String> = part
            .link_index()
            .map(|l| {
                part.stages[l]
                    .inputs
                    .iter()
                    .map(|i| {
                        format!(
                            "{}{}",
                            part.stages[l].kind.inputs[i.port].name,
                            i.link_hz.map(|hz| format!(" (≤ {hz} a second)")).unwrap_or_default()
                        )
                    })
                    .collect()
            })
            .unwrap_or_default();
        let into: Vec<String> = posewatch_engine::graph::plan::ingress(&part, part.part_of.expect("a part"))
            .iter()
            .map(|w| format!("{}.{}", part.stages[w.stage].name, part.stages[w.stage].kind.outputs[w.port].name))
            .collect();
        println!("  host {}: {}; sends {}; gets {}", host.name, stages.join(", "), list(&out), list(&into));
    }
    Ok(())
}

fn list(items: &[String]) -> String {
    if items.is_empty() {
        "nothing".into()
    } else {
        items.join(", ")
    }
}

/// Loads and validates a graph; every error goes into one message, a line each.
pub fn load(path: &std::path::Path, set: &[String]) -> Result<Graph, Failure> {
    let overrides = set.iter().map(|s| Override::parse(s)).collect::<Result<Vec<_>, _>>().map_err(Failure::Input)?;
    Graph::load(path, &posewatch_stages::registry(), &overrides)
        .map_err(|errors| Failure::Input(errors.iter().map(|e| e.to_string()).collect::<Vec<_>>().join("\n")))
}
