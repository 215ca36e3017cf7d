//! Where a stage that shows the run finds its health: a [`HealthFeed`] in its build context,
//! from the supervisor's blackboard ([`crate::observe::board`]) or an in-process run's
//! watcher, read through a [`HealthReader`] in the thread that shows it.

use std::path::PathBuf;
use std::sync::{Arc, Mutex};

use crate::observe::health::{LinkHealth, StageHealth, MAX_LINKS};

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
                From::Ipc(crate::observe::board::HealthView::open(prefix, root, who, n).map_err(String::from)?)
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
    Ipc(crate::observe::board::HealthView),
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
