//! The graph model: what a validated graph file says. Built only by [`validate`], so every
//! stage here has a known kind, typed parameters and inputs that exist.
//!
//! - this module: the model ([`Graph`], its stages, inputs and hosts);
//! - [`validate`]: a graph file read into the model, every fault with its line and column
//!   ([`diag`]); [`schema`]: the JSON schema of graph files;
//! - [`plan`]: a graph over several hosts cut into each host's part, and what crosses;
//!   [`keys`]: zenoh's names for what crosses; [`certificate`]: the TLS files checked;
//! - [`channels`]: the shared-memory channels a graph's ports become.

pub mod certificate;
pub mod channels;
pub mod diag;
pub mod keys;
pub mod plan;
pub mod schema;
pub mod validate;

use std::path::PathBuf;

use crate::stage::params::Params;
use crate::stage::spec::KindSpec;
use crate::transport::queue::Queue;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Transport {
    /// One OS process per stage, iceoryx2 shared memory between them.
    Ipc,
    /// One thread per stage in one process, crossbeam channels between them.
    Inproc,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RestartMode {
    Never,
    OnFailure,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Restart {
    pub mode: RestartMode,
    pub max_restarts: u32,
}

#[derive(Debug, Clone)]
pub struct InputDecl {
    /// This stage's input port, by index into the kind's inputs.
    pub port: usize,
    pub from_stage: usize,
    pub from_port: usize,
    pub queue: Queue,
    /// Messages a second at most over a link from another host (`link_hz`): a port of frames
    /// crosses hosts only when its consumer asks for it so (see [`crate::link`]).
    pub link_hz: Option<f64>,
}

#[derive(Clone)]
pub struct StageDecl {
    pub name: String,
    pub kind: KindSpec,
    pub params: Params,
    /// One per input port of the kind, in the kind's order.
    pub inputs: Vec<InputDecl>,
    pub restart: Restart,
    /// The host it runs on, by index into [`Graph::hosts`] (0 in a graph of one host).
    pub host: usize,
    /// Whether this process's part of the graph runs it (see [`Graph::part`]).
    pub here: bool,
}

/// A consumer of an output port.
#[derive(Debug, Clone, Copy)]
pub struct Consumer {
    pub stage: usize,
    pub port: usize,
    pub queue: Queue,
}

#[derive(Clone)]
pub struct Graph {
    pub file: PathBuf,
    pub name: String,
    pub transport: Transport,
    /// A stage that holds input but makes no progress for this long is killed (and restarted
    /// by its policy); 0 turns the watchdog off.
    pub watchdog_s: f64,
    /// How often each stage's output files are synced to the disk ([`crate::os::durable`]).
    pub sync_s: f64,
    pub stages: Vec<StageDecl>,
    /// The machines the graph spans, from `[hosts.NAME]`; one unnamed host if it declares none.
    pub hosts: Vec<HostDecl>,
    /// The host whose part this is, once [`Graph::part`] has taken it.
    pub part_of: Option<usize>,
}

/// A machine of the graph, as `[hosts.NAME]` declares it: how its link reaches the others.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct HostDecl {
    pub name: String,
    /// Zenoh endpoints to listen on (`tcp/0.0.0.0:7447`) and to connect to; with neither,
    /// the hosts find each other by multicast scouting.
    pub listen: Vec<String>,
    pub connect: Vec<String>,
    /// Messages its link keeps per port for hosts that have not taken them yet (`log_records`).
    pub log_records: usize,
    /// The real-time priority (SCHED_FIFO, 1–99) of its link's threads and zenoh's; 0 leaves
    /// them at normal priority (`rt_priority`).
    pub rt_priority: i32,
    /// Its link over TLS with mutual authentication (`tls = { ca, cert, key }`); `None`: plain TCP.
    pub tls: Option<TlsFiles>,
}

/// A host's TLS files, PEM, resolved against the graph file's folder. The certificate's
/// common name is the host's name: that is how the other hosts know it ([`crate::link::session`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TlsFiles {
    /// The certificate authority that signed every host's certificate.
    pub ca: PathBuf,
    pub cert: PathBuf,
    pub key: PathBuf,
}

/// The link's threads' real-time priority unless a host says otherwise: low among real-time
/// priorities, so that anything a system already runs in real time comes first.
pub const DEFAULT_RT_PRIORITY: i32 = 10;

impl HostDecl {
    /// A host with the defaults: no endpoints (scouting), the default log and priority.
    pub fn new(name: &str) -> HostDecl {
        HostDecl {
            name: name.to_string(),
            listen: Vec::new(),
            connect: Vec::new(),
            log_records: crate::graph::LOG_RECORDS,
            rt_priority: DEFAULT_RT_PRIORITY,
            tls: None,
        }
    }
}

/// The kind of the link's stage in a host's part; no graph file can name it.
pub const LINK_KIND: &str = "link";

/// Records kept per port for hosts that have not asked for them yet, unless the host says
/// otherwise (`log_records`): at 30 poses a second, over two minutes of a link being down.
pub const LOG_RECORDS: usize = 4096;

/// The name of the one host of a graph that declares none.
pub const LOCAL_HOST: &str = "local";

/// The watchdog's default, seconds: far above any stage's time per message.
pub const DEFAULT_WATCHDOG_S: f64 = 3.0;

/// `--set stage.param=value` from the command line, applied before validation.
#[derive(Debug, Clone, PartialEq)]
pub struct Override {
    pub stage: String,
    pub param: String,
    pub value: toml::Value,
}

impl Override {
    pub fn parse(text: &str) -> Result<Override, String> {
        let bad = || format!("--set {text}: expected stage.param=value");
        let (key, value) = text.split_once('=').ok_or_else(bad)?;
        let (stage, param) = key.trim().split_once('.').ok_or_else(bad)?;
        // A bare word is taken as a string, so `--set capture.source=synthetic` needs no quotes.
        let value = toml::from_str::<toml::Table>(&format!("v = {}", value.trim()))
            .ok()
            .and_then(|mut t| t.remove("v"))
            .unwrap_or_else(|| toml::Value::String(value.trim().to_string()));
        Ok(Override { stage: stage.to_string(), param: param.to_string(), value })
    }
}

impl Graph {
    /// The stages' names, in the graph's order.
    pub fn stage_names(&self) -> std::sync::Arc<[String]> {
        self.stages.iter().map(|s| s.name.clone()).collect()
    }

    pub fn stage_index(&self, name: &str) -> Option<usize> {
        self.stages.iter().position(|s| s.name == name)
    }

    /// The stages of this host reading output `port` of stage `stage`: the consumers its
    /// channel has here (in a graph of one host, every stage that reads it).
    pub fn consumers(&self, stage: usize, port: usize) -> Vec<Consumer> {
        self.readers(stage, port).into_iter().filter(|c| self.stages[c.stage].here).collect()
    }

    /// The stages reading output `port` of stage `stage`, on whatever host.
    pub fn readers(&self, stage: usize, port: usize) -> Vec<Consumer> {
        let mut out = Vec::new();
        for (i, s) in self.stages.iter().enumerate() {
            for input in &s.inputs {
                if input.from_stage == stage && input.from_port == port {
                    out.push(Consumer { stage: i, port: input.port, queue: input.queue });
                }
            }
        }
        out
    }

    /// Stage indices so that every stage comes after the stages it reads from.
    pub fn topological_order(&self) -> Vec<usize> {
        let mut order = Vec::with_capacity(self.stages.len());
        let mut placed = vec![false; self.stages.len()];
        while order.len() < self.stages.len() {
            let before = order.len();
            for (i, s) in self.stages.iter().enumerate() {
                if !placed[i] && s.inputs.iter().all(|inp| placed[inp.from_stage]) {
                    placed[i] = true;
                    order.push(i);
                }
            }
            assert!(order.len() > before, "validated graphs have no cycles");
        }
        order
    }

    /// The hosts other than its own with a stage reading output `port` of `stage`, each once.
    pub fn reading_hosts(&self, stage: usize, port: usize) -> Vec<String> {
        let mut hosts: Vec<usize> = self
            .readers(stage, port)
            .iter()
            .map(|c| self.stages[c.stage].host)
            .filter(|h| *h != self.stages[stage].host)
            .collect();
        hosts.sort();
        hosts.dedup();
        hosts.into_iter().map(|h| self.hosts[h].name.clone()).collect()
    }

    /// Whether the graph spans more than one machine.
    pub fn has_hosts(&self) -> bool {
        self.hosts.len() > 1
    }

    /// The host link's place among the stages of a host's part, if anything crosses to or
    /// from it.
    pub fn link_index(&self) -> Option<usize> {
        self.stages.iter().position(|s| s.kind.name == crate::graph::LINK_KIND)
    }

    /// The stages this process's part runs as stages (its own, the link aside).
    pub fn runs(&self, stage: usize) -> bool {
        self.stages[stage].here && Some(stage) != self.link_index()
    }

    pub fn is_source(&self, stage: usize) -> bool {
        self.stages[stage].kind.inputs.is_empty()
    }
}
