//! How a port's queue behaves when its reader is slower than its writer.

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum QueuePolicy {
    /// Keep only the newest message: a slow stage skips frames instead of falling behind.
    Latest,
    /// Keep every message: a slow stage holds its producer back (backpressure).
    All,
    /// Keep the newest `depth` messages, each taken in turn; when the queue is full the
    /// oldest is dropped. A burst reaches a slow stage whole if it fits, and the producer
    /// never waits (a viewer's input).
    Ring,
}

impl QueuePolicy {
    /// As written in a graph file.
    pub fn name(self) -> &'static str {
        match self {
            QueuePolicy::Latest => "latest",
            QueuePolicy::All => "all",
            QueuePolicy::Ring => "ring",
        }
    }

    /// Whether a full queue drops its oldest message rather than hold back the producer.
    pub fn overwrites(self) -> bool {
        self != QueuePolicy::All
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Queue {
    pub policy: QueuePolicy,
    pub depth: usize,
}
