//! A host's part of a graph that spans several machines: which stages it runs, and what its
//! link carries across the host's edge. Every host derives its part from the same file, so
//! the two ends of a link agree on it without a word between them.
//!
//! The part keeps every stage of the graph, in the graph's order, so that a stage's index
//! (which messages carry in their hops) means the same stage on every host:
//! - a stage of this host runs here, as in a graph of one host;
//! - a stage of another host keeps its kind and inputs, so that its ports and their channels
//!   are known, but runs nowhere here, and no channel here counts it among its consumers
//!   ([`Graph::consumers`] takes the stages `here`). If this host reads one of its ports,
//!   the link publishes that port here, as the stage itself would;
//! - one stage more, `link`, reads every port of this host that another host reads.

use crate::graph::keys::key;
use crate::graph::{Consumer, Graph, InputDecl, Restart, RestartMode, StageDecl, LINK_KIND};
use crate::stage::params::Params;
use crate::stage::ports::PortSpec;
use crate::stage::spec::KindSpec;
use crate::transport::queue::{Queue, QueuePolicy};

impl Graph {
    /// The part of the graph that host `host` runs: its own stages, and the link that carries
    /// what crosses to and from the others .
    pub fn part(&self, host: &str) -> Result<Graph, PartError> {
        part(self, host)
    }
}

/// Depth of the link's queue on a port another host reads with `all`: it takes every message
/// at once into its own log, so this only rides out a moment's delay.
const LINK_DEPTH: usize = 64;

/// A port of another host that this host reads: the link publishes it here.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Ingress {
    pub stage: usize,
    pub port: usize,
}

/// Why a host's part cannot be made, and what in the graph is to blame, so that
/// `posewatch check` can point at its line. The message does not name the file: the caller
/// says where.
#[derive(Debug, Clone, PartialEq)]
pub struct PartError {
    pub message: String,
    pub blame: Option<Blame>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Blame {
    /// A stage, by index.
    Stage(usize),
    /// Input `port` of stage `stage`.
    Input { stage: usize, port: usize },
}

impl PartError {
    fn new(message: String, blame: Option<Blame>) -> PartError {
        PartError { message, blame }
    }
}

pub fn part(graph: &Graph, host: &str) -> Result<Graph, PartError> {
    let names: Vec<&str> = graph.hosts.iter().map(|h| h.name.as_str()).collect();
    let here = names
        .iter()
        .position(|n| *n == host)
        .ok_or_else(|| PartError::new(format!("no host `{host}`: hosts are {}", names.join(", ")), None))?;
    if let Some(link) = graph.stages.iter().position(|s| s.name == LINK_KIND).filter(|_| graph.has_hosts()) {
        return Err(PartError::new(format!("a stage named `{LINK_KIND}`: in a graph of several hosts that name is the host's link; rename the stage"), Some(Blame::Stage(link))));
    }
    let mut egress = Vec::new();
    let mut ports = Vec::new();
    for (i, s) in graph.stages.iter().enumerate().filter(|(_, s)| s.host == here) {
        for (p, spec) in s.kind.outputs.iter().enumerate() {
            let remote: Vec<Consumer> =
                graph.readers(i, p).into_iter().filter(|c| graph.stages[c.stage].host != here).collect();
            if remote.is_empty() {
                continue;
            }
            let link_hz = crossing_rate(graph, i, p, spec, &remote)?;
            egress.push(InputDecl {
                port: ports.len(),
                from_stage: i,
                from_port: p,
                queue: egress_queue(&remote),
                link_hz,
            });
            ports.push(PortSpec { name: leak(format!("{}.{}", s.name, spec.name)), msg: spec.msg, viewer: false });
        }
    }
    let mut part = graph.clone();
    part.part_of = Some(here);
    for s in &mut part.stages {
        s.here = s.host == here;
    }
    if !egress.is_empty() || !ingress(graph, here).is_empty() {
        part.stages.push(StageDecl {
            name: LINK_KIND.to_string(),
            kind: link_kind(Box::leak(ports.into_boxed_slice())),
            params: Params::default(),
            inputs: egress,
            restart: Restart { mode: RestartMode::Never, max_restarts: 0 },
            host: here,
            here: true,
        });
    }
    Ok(part)
}

/// The ports of other hosts that a stage of host `here` reads, each once.
pub fn ingress(graph: &Graph, here: usize) -> Vec<Ingress> {
    let mut out = Vec::new();
    for s in graph.stages.iter().filter(|s| s.host == here && s.here) {
        for input in &s.inputs {
            let port = Ingress { stage: input.from_stage, port: input.from_port };
            if graph.stages[port.stage].host != here && !out.contains(&port) {
                out.push(port);
            }
        }
    }
    out
}

/// A port that crosses between two hosts: host `from` produces it, host `to` reads it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Crossing {
    /// zenoh's key of the port ([`crate::graph::keys::key`]).
    pub key: String,
    pub from: String,
    pub to: String,
}

/// Every crossing of the graph, once per port and reading host. The access control of each
/// host is made of these: another host may ask for what it reads, and answer for what it
/// produces, and nothing else.
pub fn crossings(graph: &Graph) -> Vec<Crossing> {
    let mut out = Vec::new();
    for (i, s) in graph.stages.iter().enumerate().filter(|(_, s)| s.kind.name != LINK_KIND) {
        for (p, spec) in s.kind.outputs.iter().enumerate() {
            for to in graph.reading_hosts(i, p) {
                out.push(Crossing {
                    key: key(&graph.name, &s.name, spec.name),
                    from: graph.hosts[s.host].name.clone(),
                    to,
                });
            }
        }
    }
    out
}

/// How the link reads a port for the other hosts: as the most demanding of them would (`all`
/// if any reads every message), so that each gets at least what it asked for.
fn egress_queue(remote: &[Consumer]) -> Queue {
    let policy = [QueuePolicy::All, QueuePolicy::Ring, QueuePolicy::Latest]
        .into_iter()
        .find(|p| remote.iter().any(|c| c.queue.policy == *p))
        .unwrap_or(QueuePolicy::Latest);
    let depth = match policy {
        QueuePolicy::All => LINK_DEPTH,
        _ => remote.iter().map(|c| c.queue.depth).max().unwrap_or(1),
    };
    Queue { policy, depth }
}

/// The rate a port crosses at: unbounded for fixed-size messages (poses, bands, statistics)
/// unless a consumer bounds it; a variable-size one (frames) only when every consumer elsewhere
/// asks for it with `link_hz`, and only if its message type knows how to travel compressed.
fn crossing_rate(
    graph: &Graph,
    stage: usize,
    port: usize,
    spec: &PortSpec,
    remote: &[Consumer],
) -> Result<Option<f64>, PartError> {
    let rates: Vec<Option<f64>> = remote
        .iter()
        .map(|c| graph.stages[c.stage].inputs.iter().find(|i| i.port == c.port).and_then(|i| i.link_hz))
        .collect();
    let from = format!("{}.{}", graph.stages[stage].name, graph.stages[stage].kind.outputs[port].name);
    if spec.msg.fixed_size.is_none() {
        let blame = |c: &Consumer| Some(Blame::Input { stage: c.stage, port: c.port });
        if (spec.msg.codec)().is_none() {
            return Err(PartError::new(
                format!(
                    "`{from}` ({} messages) is read on another host, but {} messages cannot cross hosts",
                    spec.msg.name, spec.msg.name
                ),
                blame(&remote[0]),
            ));
        }
        if let Some(c) = remote.iter().zip(&rates).find(|(_, r)| r.is_none()).map(|(c, _)| c) {
            let consumer = &graph.stages[c.stage];
            let message = format!(
                "input `{}.{}` reads `{from}` from another host: {} messages cross hosts only when asked, compressed and at a rate the link can carry; add link_hz = 2 (say) to that input",
                consumer.name,
                consumer.kind.inputs[c.port].name,
                spec.msg.name
            );
            return Err(PartError::new(message, blame(c)));
        }
    }
    // The fastest any consumer asked for; none asking means every message.
    Ok(if rates.iter().any(|r| r.is_none()) { None } else { rates.into_iter().flatten().reduce(f64::max) })
}

fn link_kind(inputs: &'static [PortSpec]) -> KindSpec {
    KindSpec {
        name: LINK_KIND,
        doc: "the host's link to the other hosts of the graph, over zenoh",
        inputs,
        outputs: &[],
        schema: || serde_json::json!({}),
        check: |_| Ok(()),
        build: |_| Err("the host's link is run by the supervisor, not built as a stage".into()),
    }
}

/// A name made once per process for the link's ports, which the kind's tables keep by
/// `&'static str`. A part is taken once per process, so this is a few bytes, once.
fn leak(s: String) -> &'static str {
    Box::leak(s.into_boxed_str())
}
