//! The run's health as the supervisor sees it, for a stage that shows it (the dashboard):
//! every stage's latest status, how often it was restarted and killed by the watchdog, and
//! whether it has ended. A run of processes keeps it on a blackboard in shared memory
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
            Source::Ipc { prefix, root } => From::Ipc(crate::transport::ipc::HealthView::open(prefix, root, who, n).map_err(|e| e.0)?),
            Source::Threads(t) => From::Threads(t.clone()),
        };
        Ok(HealthReader { latest: (0..n as u32).map(StageHealth::starting).collect(), from })
    }
}

pub struct HealthReader {
    latest: Vec<StageHealth>,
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
            From::Ipc(view) => view.read(&mut self.latest),
            From::Threads(t) => {
                if let Ok(t) = t.lock() {
                    self.latest.copy_from_slice(&t);
                }
            }
        }
        &self.latest
    }
}
