//! The run's health as the supervisor sees it, for a stage that shows it (the dashboard):
//! every stage's latest status, how often it was restarted and killed by the watchdog, and
//! whether it has ended; in a graph over several hosts, also each port of the host's link.
//! A run of processes keeps it on a blackboard in shared memory
//! ([`crate::observe::board::HealthBoard`]) that the supervisor writes twice a second; an
//! in-process run's watcher keeps it in memory. A stage finds it in its build context as a
//! [`crate::observe::feed::HealthFeed`], and opens a reader in the thread that reads it.

use crate::observe::status::StageStatus;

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

/// One port of the host's link (a graph over several hosts): [`crate::observe::health::LinkReport`] in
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
    /// [`crate::observe::health::LinkReport::malformed`], saturating.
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
/// A link port's states, as [`crate::observe::health::LinkReport`] names them.
pub const LINK_STATES: [&str; 4] = ["waiting", "up", "down", "ended"];

impl LinkHealth {
    pub fn of(r: &crate::observe::health::LinkReport) -> LinkHealth {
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
