//! A graph over several machines. Each host runs its part of the graph ([`plan`]). What
//! crosses between hosts goes through the host's link, which the supervisor runs beside its
//! stages:
//! - one zenoh session per host ([`session`]);
//! - [`egress`], that reads the host's ports that other hosts read;
//! - [`ingress`], that publishes here the ports of other hosts that this host reads, in
//!   their place, as those stages would.
//!
//! These three need the `zenoh` feature (on by default). Without it posewatch runs on one
//! machine: the plan, the wire format and the checks of a graph of several hosts are still
//! here, but [`host::HostLink::start`] refuses to run one host's part.
//!
//! Each runs as a thread per [`Lane`]: messages of a fixed size (poses, bands, corners) on
//! one, and messages that are coded for the way (frames, as JPEG) on another. Coding a VGA
//! frame takes milliseconds, and a pose that came meanwhile would wait for it.
//!
//! Inside a host nothing changes: stages still meet in iceoryx2's shared memory, and frames
//! are still zero-copy. No shared memory joins two hosts' runs, even on one machine: each
//! supervisor has its own iceoryx2 prefix and root.
//!
//! **Why a bridge of posewatch's own over the zenoh crate, and not iceoryx2's zenoh tunnel.**
//! The tunnel's newest release (iceoryx2-tunnel-zenoh 0.8.1) is built on iceoryx2 0.8, while
//! posewatch is on 0.10, and two iceoryx2 versions in one binary do not share services. The
//! bridge also carries the engine's own [`crate::message::Header`] with each message, so
//! that sequence numbers, ends of stream and provenance arrive as they left. The engine's
//! count of every lost message then holds across hosts: a consumer counts a gap in a port's
//! numbers the same way, whichever host the port is on.
//!
//! **The protocol is pull** ([`wire`]):
//! - The receiving host asks for a port's records from the number it wants next
//!   (`KEY/log/HOST?from=N`). The question also says that it holds everything before N.
//!   Over TLS, each host's access control lets another host ask only on its own name, and
//!   only for the ports it reads ([`session`]): no host can acknowledge for another.
//! - The sending host answers at once with what it has from N on. If it has nothing yet, it
//!   holds the question up to [`egress::HOLD`].
//!
//! One mechanism thus carries the live stream, the catching up after the link was down, and
//! the acknowledgements that let the sender drop what has arrived. The sender keeps at most
//! [`LOG_RECORDS`] records a port. What falls off before a host has it is lost,
//! and it is counted where it is missed: a gap in the port's numbers.

pub mod certificate;
pub mod codec;
#[cfg(feature = "zenoh")]
pub mod egress;
#[cfg(feature = "zenoh")]
pub mod host;
#[cfg(not(feature = "zenoh"))]
#[path = "no_host.rs"]
pub mod host;
#[cfg(feature = "zenoh")]
pub mod ingress;
pub mod plan;
#[cfg(feature = "zenoh")]
pub mod session;
pub mod wire;

/// Records kept per port for hosts that have not asked for them yet, unless the host says
/// otherwise (`log_records`): at 30 poses a second, over two minutes of a link being down.
pub const LOG_RECORDS: usize = 4096;

use std::sync::{Arc, Mutex};

use crate::graph::Graph;

/// Which of a link's threads carries a port's messages.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Lane {
    /// Messages of a fixed size, sent as they are.
    Fixed,
    /// Messages of a variable size (frames), coded on the way if their type says how.
    Coded,
}

impl Lane {
    pub const ALL: [Lane; 2] = [Lane::Fixed, Lane::Coded];

    /// The lane of output `port` of stage `stage`.
    pub fn of(graph: &Graph, stage: usize, port: usize) -> Lane {
        if graph.stages[stage].kind.outputs[port].msg.fixed_size.is_some() {
            Lane::Fixed
        } else {
            Lane::Coded
        }
    }

    /// The name of the lane's thread on one side (`egress`, `ingress`).
    pub fn thread(self, side: &str) -> String {
        match self {
            Lane::Fixed => format!("link-{side}"),
            Lane::Coded => format!("link-{side}-coded"),
        }
    }
}

/// What a link did on one port, for the run's summary, run.json and the dashboard.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct LinkReport {
    /// `stage.port`.
    pub port: String,
    /// "out" (this host sends it to others) or "in" (this host gets it from another).
    pub direction: &'static str,
    /// The other hosts: those that read it, or the one it comes from.
    pub hosts: Vec<String>,
    /// "waiting" (never heard from the other side), "up", "down" or "ended".
    pub state: &'static str,
    pub messages: u64,
    pub bytes: u64,
    /// Messages another host never got. In: missing between the numbers received, exactly.
    /// Out: fallen off the log before the reading hosts said they had them, which is at most
    /// a few more (those on their way then arrived).
    pub lost: u64,
    /// Times the other side went silent for more than `session::SILENT`, and for how long.
    pub outages: u32,
    pub down_s: f64,
    /// In: batches and records from the other host that could not be read (damaged, or from
    /// another version), counted and skipped; the port goes on with the next.
    pub malformed: u64,
    /// From the producer's send to the link's publishing it here (in), in ms.
    pub latency_p50_ms: f64,
    pub latency_p99_ms: f64,
    pub latency_max_ms: f64,
}

/// The reports of a host's link, written by its threads as they go.
pub type Reports = Arc<Mutex<Vec<LinkReport>>>;

/// A key of zenoh's for a port of the graph: `posewatch/GRAPH/STAGE/PORT`. The graph's name
/// keeps two graphs on one network apart; characters zenoh reserves become `_`.
pub fn key(graph: &str, stage: &str, port: &str) -> String {
    format!("{}/{}/{}", graph_key(graph), clean(stage), clean(port))
}

/// The key every port of the graph is under: `posewatch/GRAPH`.
pub fn graph_key(graph: &str) -> String {
    format!("posewatch/{}", clean(graph))
}

/// The key host `host` asks on for a port's records: `KEY/log/HOST`. The asker is in the key,
/// not in the question's parameters, so that each host's access control can let another
/// host ask, and acknowledge, only for itself.
pub fn question_key(port_key: &str, host: &str) -> String {
    format!("{port_key}/log/{}", clean(host))
}

/// Every host's questions for a port: what its producer's host answers on.
pub fn questions_of(port_key: &str) -> String {
    format!("{port_key}/log/*")
}

/// Whether a question on key `asked` comes from host `host` (see [`question_key`]).
pub fn asked_by(asked: &str, host: &str) -> bool {
    asked.rsplit_once('/').is_some_and(|(_, last)| last == clean(host))
}

fn clean(s: &str) -> String {
    s.chars().map(|c| if c.is_ascii_alphanumeric() || c == '-' || c == '_' || c == '.' { c } else { '_' }).collect()
}
