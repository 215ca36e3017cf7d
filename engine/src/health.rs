//! The run's health as the supervisor sees it, for a stage that shows it (the dashboard):
//! every stage's latest status, how often it was restarted and killed by the watchdog, and
//! whether it has ended; in a graph over several hosts, also each port of the host's link.
//! A run of processes keeps it on a blackboard in shared memory
//! ([`crate::transport::ipc::HealthBoard`]) that the supervisor writes twice a second; an
//! in-process run's watcher keeps it in memory. A stage finds it in its build context as a
//! [`HealthFeed`], and opens a [`HealthReader`] in the thread that reads it.

use std::path::PathBuf;
use std::sync::{Arc, Mutex};

use crate::status::StageStatus;

/// One stage's health.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct StageHealth {
    /// The latest status the stage sent (zero counts until its first).
    pub status: StageStatus,
    pub restarts: u32,
    /// Of the restarts, how many followed a kill by the watchdog.
    pub watchdog_kills: u32,
    /// [`RUNNING`], [`FINISHED`] or [`ENDED`].
    pub state: u32,
    pub _pad: u32,
}

/// The stage runs (or is being restarted).
pub const RUNNING: u32 = 0;
/// It finished by itself.
pub const FINISHED: u32 = 1;
/// It ended otherwise: it failed with no restart left, or the run stopped it.
pub const ENDED: u32 = 2;

// SAFETY: repr(C), integers only, no padding (checked by bytemuck::Pod).
unsafe impl iceoryx2::prelude::ZeroCopySend for StageHealth {}

impl StageHealth {
    /// Stage `index` before it has said anything.
    pub fn starting(index: u32) -> StageHealth {
        StageHealth { status: StageStatus { stage: index, ..Default::default() }, ..Default::default() }
    }
}

/// One port of the host's link (a graph over several hosts): [`crate::link::LinkReport`] in
/// numbers, with its port's name in the entry, since the link finds its ports as it starts.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct LinkHealth {
    /// `stage.port`, UTF-8, zero-padded; empty: an unused entry.
    pub port: [u8; 56],
    /// 0: out (this host sends it), 1: in (this host gets it).
    pub direction: u32,
    /// [`LINK_STATES`]'s index.
    pub state: u32,
    pub outages: u32,
    /// [`crate::link::LinkReport::malformed`], saturating.
    pub malformed: u32,
    pub messages: u64,
    pub bytes: u64,
    pub lost: u64,
    pub down_ms: u64,
    pub latency_p50_us: u64,
    pub latency_p99_us: u64,
}

// SAFETY: repr(C), integers only, no padding (checked by bytemuck::Pod).
unsafe impl iceoryx2::prelude::ZeroCopySend for LinkHealth {}

/// The entries a host's board keeps for its link's ports: more than a graph here crosses.
pub const MAX_LINKS: usize = 16;
/// A link port's states, as [`crate::link::LinkReport`] names them.
pub const LINK_STATES: [&str; 4] = ["waiting", "up", "down", "ended"];

impl LinkHealth {
    pub fn of(r: &crate::link::LinkReport) -> LinkHealth {
        let mut port = [0u8; 56];
        let name = r.port.as_bytes();
        let n = name.len().min(port.len());
        port[..n].copy_from_slice(&name[..n]);
        let us = |ms: f64| (ms * 1e3).round() as u64;
        LinkHealth {
            port,
            direction: (r.direction == "in") as u32,
            state: LINK_STATES.iter().position(|s| *s == r.state).unwrap_or(0) as u32,
            outages: r.outages,
            malformed: r.malformed.min(u32::MAX as u64) as u32,
            messages: r.messages,
            bytes: r.bytes,
            lost: r.lost,
            down_ms: (r.down_s * 1e3).round() as u64,
            latency_p50_us: us(r.latency_p50_ms),
            latency_p99_us: us(r.latency_p99_ms),
        }
    }

    pub fn port_name(&self) -> String {
        let end = self.port.iter().position(|b| *b == 0).unwrap_or(self.port.len());
        String::from_utf8_lossy(&self.port[..end]).to_string()
    }

    pub fn used(&self) -> bool {
        self.port[0] != 0
    }
}

/// Where a stage can read the run's health from; cheap to clone and `Send`.
#[derive(Clone)]
pub struct HealthFeed {
    /// The stages' names, in the graph's order (an entry's index is its stage's).
    pub names: Arc<[String]>,
    source: Source,
}

#[derive(Clone)]
enum Source {
    /// A run of processes: the supervisor's blackboard, under the run's iceoryx2 prefix and root.
    Ipc { prefix: String, root: PathBuf },
    /// An in-process run: the watcher's table.
    Threads(Arc<Mutex<Vec<StageHealth>>>),
}

impl HealthFeed {
    pub fn ipc(names: Arc<[String]>, prefix: &str, root: PathBuf) -> HealthFeed {
        HealthFeed { names, source: Source::Ipc { prefix: prefix.to_string(), root } }
    }

    /// An in-process run's feed, and the table its watcher writes.
    pub fn threads(names: Arc<[String]>) -> (HealthFeed, Arc<Mutex<Vec<StageHealth>>>) {
        let table = Arc::new(Mutex::new((0..names.len() as u32).map(StageHealth::starting).collect()));
        (HealthFeed { names, source: Source::Threads(table.clone()) }, table)
    }

    /// A reader, to be used in the thread that opens it (iceoryx2's ports stay in theirs).
    /// `who` names its iceoryx2 node.
    pub fn reader(&self, who: &str) -> Result<HealthReader, String> {
        let n = self.names.len();
        let from = match &self.source {
            Source::Ipc { prefix, root } => {
                From::Ipc(crate::transport::ipc::HealthView::open(prefix, root, who, n).map_err(|e| e.0)?)
            }
            Source::Threads(t) => From::Threads(t.clone()),
        };
        Ok(HealthReader {
            latest: (0..n as u32).map(StageHealth::starting).collect(),
            links: vec![bytemuck::Zeroable::zeroed(); MAX_LINKS],
            from,
        })
    }
}

pub struct HealthReader {
    latest: Vec<StageHealth>,
    links: Vec<LinkHealth>,
    from: From,
}

enum From {
    Ipc(crate::transport::ipc::HealthView),
    Threads(Arc<Mutex<Vec<StageHealth>>>),
}

impl HealthReader {
    /// Every stage's health as it is now, in the graph's order.
    pub fn read(&mut self) -> &[StageHealth] {
        match &self.from {
            From::Ipc(view) => view.read(&mut self.latest, &mut self.links),
            From::Threads(t) => {
                if let Ok(t) = t.lock() {
                    self.latest.copy_from_slice(&t);
                }
            }
        }
        &self.latest
    }

    /// The ports of the host's link as of the last [`HealthReader::read`]; none in a graph
    /// of one host (an in-process run is one).
    pub fn links(&self) -> impl Iterator<Item = &LinkHealth> {
        self.links.iter().filter(|l| l.used())
    }
}
