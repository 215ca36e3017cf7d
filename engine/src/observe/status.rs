//! What stages tell the supervisor: a small live status while they run, and a report when
//! they end.

use crate::observe::latency::Quantiles;

/// Live counters, published twice a second by every stage.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct StageStatus {
    pub stage: u32,
    /// 1 once the stage has sent end of stream.
    pub finished: u32,
    /// Which life of the stage this is: 0 the first, n after its n-th restart.
    pub attempt: u32,
    pub _reserved: u32,
    /// Messages taken from inputs (sources: messages produced).
    pub processed: u64,
    /// Messages sent on outputs.
    pub sent: u64,
    /// Messages `latest` inputs passed over for a newer one (see [`InputReport::skipped`]).
    pub skipped: u64,
    /// Messages `all` inputs never received (see [`InputReport::lost`]).
    pub lost: u64,
    /// What this life's restart cost (see [`InputReport::restart_cost`]; a source: frames
    /// or records it could not send).
    pub restart_cost: u64,
    /// Time spent processing, summed over `processed` messages (ns): with two statuses a
    /// minute apart, the mean time per message in that minute (`posewatch bench soak`).
    pub process_ns: u64,
    /// Capture to the end of processing here, summed over `end_to_end_count` messages (ns).
    pub end_to_end_ns: u64,
    pub end_to_end_count: u64,
    /// The 99th percentiles of the time per message and of capture to here over the life so
    /// far (ns), for a live view (the report has the full figures).
    pub process_p99_ns: u64,
    pub end_to_end_p99_ns: u64,
    /// Messages sent per output port, over every life of the stage (the last counts every
    /// port from it on): what the watchdog compares a consumer's [`StageStatus::input_seen`] with.
    pub port_sent: [u64; STATUS_PORTS],
    /// Per input, the number on its port ([`crate::message::Header::port_seq`]) of the last
    /// message taken, skipped or lost there, over every life: an input whose producer has
    /// sent more than this has a message waiting.
    pub input_seen: [u64; STATUS_PORTS],
}

/// Output ports counted one by one in [`StageStatus::port_sent`].
pub const STATUS_PORTS: usize = 4;

// SAFETY: repr(C), integers only, no padding (checked by bytemuck::Pod).
unsafe impl iceoryx2::prelude::ZeroCopySend for StageStatus {}

/// What one stage did over its whole life (since its last restart).
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct StageReport {
    pub stage: String,
    pub processed: u64,
    pub sent: u64,
    pub skipped: u64,
    pub lost: u64,
    pub restart_cost: u64,
    /// Per input port, in the stage's order.
    #[serde(default)]
    pub inputs: Vec<InputReport>,
    /// Time inside the stage per message: from taking the input to sending the last output.
    pub process: Quantiles,
    /// Time from the producer's send to this stage taking the message (transport + queue).
    pub transport: Quantiles,
    /// From capture until each frame was done here (see `runner`'s `Counters::end_to_end`).
    pub end_to_end: Option<Quantiles>,
    /// Of those frames, how many were done within their source's frame period.
    #[serde(default)]
    pub within_period: u64,
    /// That period, ms (0: the source has none).
    #[serde(default)]
    pub period_ms: f64,
    /// The same over the frames captured after the stage's warm-up, if it has one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub settled: Option<SettledReport>,
    /// CPU seconds the stage used: its whole process (start-up included), or its own thread
    /// in an in-process run. Over the run's `wall_s`, its share of a core.
    #[serde(default)]
    pub cpu_s: f64,
    /// Seconds the stage's last word took once its inputs had ended (`Worker::finish`: a
    /// comparison's final pass over the whole flight, a writer's closing of its files).
    #[serde(default)]
    pub finish_s: f64,
    /// The most resident memory the stage's process held at once, MB, its last word
    /// included (none in an in-process run, whose stages share one process).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub peak_rss_mb: Option<f64>,
    /// The stage's own counts (rows written, files skipped, ...).
    pub counters: std::collections::BTreeMap<String, u64>,
    /// What the stage found, in words, for the end of the run's output.
    #[serde(default)]
    pub summary: Option<String>,
    /// How the stage ended if it did not finish by itself (killed, failed), from the supervisor.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ended: Option<String>,
}

/// End to end over the frames captured after a stage's warm-up ended.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SettledReport {
    /// Seconds from the stage's start of processing to the end of its warm-up.
    pub after_s: f64,
    pub end_to_end: Quantiles,
    pub within_period: u64,
}

/// What one input received, and what it did not, over the stage's life. Every message a
/// producer sends is numbered on its port ([`crate::message::Header::port_seq`]), so every
/// message is counted exactly once: processed, skipped, lost or lost to a restart.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct InputReport {
    /// Messages processed.
    pub processed: u64,
    /// A `latest` input: messages passed over because a newer one was waiting, whether in
    /// the queue or overwritten there. That is the policy doing its job.
    pub skipped: u64,
    /// An `all` input: messages that never arrived, given up by the producer after its
    /// backpressure deadline. That is data lost, and the run says so (exit status 3).
    pub lost: u64,
    /// Messages sent to this stage while it was restarting, or held unprocessed when it died.
    pub restart_cost: u64,
    /// The last message processed, sent again by its source after a restart (see
    /// [`crate::recovery::ledger`]): dropped, not processed twice.
    #[serde(default)]
    pub repeated: u64,
}

impl StageReport {
    pub fn write(&self, path: &std::path::Path) -> std::io::Result<()> {
        crate::os::durable::write(path, &serde_json::to_vec_pretty(self).map_err(std::io::Error::other)?)
    }

    pub fn read(path: &std::path::Path) -> std::io::Result<StageReport> {
        serde_json::from_slice(&std::fs::read(path)?).map_err(std::io::Error::other)
    }
}
