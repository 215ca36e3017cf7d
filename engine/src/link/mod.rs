//! A graph over several machines. Each host runs its part of the graph ([`crate::graph::plan`]). What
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
//! [`crate::graph::LOG_RECORDS`] records a port. What falls off before a host has it is lost,
//! and it is counted where it is missed: a gap in the port's numbers.

#[cfg(feature = "zenoh")]
pub mod egress;
#[cfg(feature = "zenoh")]
pub mod host;
#[cfg(not(feature = "zenoh"))]
#[path = "no_host.rs"]
pub mod host;
#[cfg(feature = "zenoh")]
pub mod ingress;
#[cfg(feature = "zenoh")]
pub mod session;
pub mod wire;

use std::sync::{Arc, Mutex};

use crate::graph::Graph;
use crate::observe::health::LinkReport;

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

/// The reports of a host's link, written by its threads as they go.
pub type Reports = Arc<Mutex<Vec<LinkReport>>>;
