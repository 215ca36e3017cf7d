//! The offset estimate on a thread of its own, one job at a time, for a live comparison on
//! few cores: frames are compared with the last estimate's offsets while the next is made.

use nalgebra::Isometry3;

use crate::flight::offsets::{estimate, Clock, Offset, Sampled};
use crate::flight::track::QuadTrack;

/// One re-estimate for the background thread: the poses and the track as they were.
pub struct Job {
    pub poses: Sampled,
    pub quad: QuadTrack,
    pub mount: Isometry3<f64>,
    pub clock: Clock,
    /// The camera time of its last pose, given back with its result.
    pub t: f64,
}

/// Live re-estimates off the per-frame path. An estimate takes about 0.5 s here; inline, on
/// one core, every frame behind it waited that long (p99 215-285 ms in BENCHMARKS.md, "Live
/// on one core"). Its thread runs at idle priority (compare asks for it), so it only takes
/// what the frames leave.
pub struct Background {
    jobs: Option<std::sync::mpsc::Sender<Job>>,
    results: std::sync::mpsc::Receiver<(Result<Offset, String>, f64)>,
    busy: bool,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Background {
    /// The thread started; `first` runs on it before any job (compare lowers its priority).
    pub fn start(first: impl FnOnce() + Send + 'static) -> Result<Background, String> {
        let (jobs, inbox) = std::sync::mpsc::channel::<Job>();
        let (outbox, results) = std::sync::mpsc::channel();
        let thread = std::thread::Builder::new()
            .name("compare-estimate".into())
            .spawn(move || {
                first();
                for job in inbox {
                    let r = estimate(&job.poses, &job.quad, &job.mount, job.clock);
                    if outbox.send((r, job.t)).is_err() {
                        return;
                    }
                }
            })
            .map_err(|e| format!("cannot start compare's estimate thread: {e}"))?;
        Ok(Background { jobs: Some(jobs), results, busy: false, thread: Some(thread) })
    }

    /// Whether a job may be given now: one at a time.
    pub fn free(&self) -> bool {
        !self.busy && self.jobs.is_some()
    }

    pub fn submit(&mut self, job: Job) {
        if let Some(jobs) = &self.jobs {
            self.busy = jobs.send(job).is_ok();
        }
    }

    /// The result of the job given, once it is there.
    pub fn finished(&mut self) -> Option<(Result<Offset, String>, f64)> {
        if !self.busy {
            return None;
        }
        let r = self.results.try_recv().ok()?;
        self.busy = false;
        Some(r)
    }

    /// Ends the thread after the estimate it is on, if any.
    pub fn stop(&mut self) {
        self.jobs = None;
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
