//! `compare`: the drone's pose estimate against the camera's, live. Camera poses (with their
//! bands) and the drone's poses arrive on two inputs; after `warmup_s` of camera time the
//! stage estimates the camera's pose in the launch frame and the clock offset
//! ([`crate::flight::comparison::estimate`], from several starting offsets), then gives every camera
//! pose its deviation and publishes the running statistics on `stats`. It re-estimates every
//! `reestimate_s` from what it has seen, and once more at the end, each time from at most
//! 2000 poses spread over the flight (so that its time stays flat however long the flight);
//! at the end it rewrites NAME.csv with every pose's deviation from the final offsets and
//! writes NAME.json (what `posewatch report` reads). With `reestimate_in = "background"`
//! the live re-estimates run on a thread of idle priority and frames are compared with the
//! offsets of the last one meanwhile; the first estimate, and so the end of the warm-up,
//! comes when that thread has it. The final pass is inline either way.
//! Rows are written (and flushed) as they are computed, so a run that is cut short keeps
//! them. Poses outside the error model's training range have an extrapolated band
//! (`extrapolated = 1`) and count like the others, unless `in_range_only`, which leaves them
//! out of every statistic and fraction.
//!
//! The flight (every camera pose and the drone's whole track) is kept in the stage's scratch
//! folder (`.posewatch/STAGE/` in the output folder, removed when the run ends), in files
//! mapped into memory ([`crate::flight::store`]), and handed back to the kernel after each
//! estimate: the stage's memory stays flat over a long run, and a restarted life carries on
//! from those files.
//!
//! Clocks: with `clock = "fit"` the clock offset is one of the unknowns, and so is how much
//! later the position is stamped than the attitude ([`crate::flight::offsets`]). With `clock
//! = "shared"` (camera and telemetry stamped by one host clock, as in the seed) the offset is
//! held at `time_offset_s`; the shift that would best align each stream with the camera is
//! then that stream's latency, reported as `estimate_latency_s` (the attitude's) and
//! `stream_latency_s`.

mod params;

use std::collections::VecDeque;
use std::fs::File;
use std::io::{BufWriter, Write};

use posewatch_engine::error::StageError;
use posewatch_engine::os::clock::monotonic_ns;
use posewatch_engine::os::durable;
use posewatch_engine::stage::ports::{In, Out, PortSpec};
use posewatch_engine::stage::spec::{BuildContext, Layout, StageKind};
use posewatch_engine::stage::{Input, Origin, Outputs, StageImpl, Worker};

use crate::flight::background::Background;
use crate::flight::live::{LiveComparison, Step};
use crate::flight::rows::CSV_HEADER;
use crate::messages::{Banded, DeviationSample, DeviationStats, QuadPose};
pub use params::{CompareParams, OffsetClock, QuadClock, ReestimateIn};

/// The camera's poses, each with its band.
pub const BANDS: In<Banded> = In::new(0, "bands");
/// The drone's own pose estimate.
pub const QUAD: In<QuadPose> = In::new(1, "quad");
/// The running statistics, with every camera pose compared.
pub const STATS: Out<DeviationStats> = Out::new(0, "stats");

/// Every compared pose, as it is compared.
pub const DEVIATIONS: Out<DeviationSample> = Out::new(1, "deviations");

pub struct Compare {
    live: LiveComparison,
    /// Where each pose not yet compared came from, so that its statistics go out with its
    /// own frame's provenance and latency, not those of the telemetry that released it.
    /// Only these few are held; the compared ones need none.
    waiting: VecDeque<Origin>,
    /// When the first pose arrived and when the first was compared (monotonic ns): how long
    /// a user waits for the first comparison.
    first_pose_ns: Option<u64>,
    first_compared_ns: Option<u64>,
    json_path: std::path::PathBuf,
}

impl StageKind for Compare {
    const NAME: &'static str = "compare";
    const DOC: &'static str =
        "the drone's pose estimate against the camera's: offsets, deviations, bands, running statistics";
    const INPUTS: &'static [PortSpec] = &[BANDS.spec(), QUAD.spec()];
    const OUTPUTS: &'static [PortSpec] = &[STATS.spec(), DEVIATIONS.spec()];
    type Params = CompareParams;

    fn check(p: &CompareParams) -> Result<(), (&'static str, String)> {
        p.check()
    }

    fn build(ctx: &BuildContext, p: CompareParams) -> Result<StageImpl, StageError> {
        let s = p.settings();
        let csv = ctx.open_output(&format!("{}.csv", p.name), Layout::Lines { header: Some(CSV_HEADER) })?;
        let json_path = csv.1.with_extension("json");
        let background = if p.reestimate_in.get() == ReestimateIn::Background {
            // At worst (refused) it runs at normal priority: slower frames, same answers.
            Some(Background::start(|| {
                let _ = posewatch_engine::os::priority::give_way();
            })?)
        } else {
            None
        };
        // A restart carries on the flight its earlier lives kept in the scratch folder.
        let live = LiveComparison::new(s, &ctx.scratch_dir()?, ctx.attempt > 0, csv, background)?;
        Ok(StageImpl::Worker(Box::new(Compare {
            live,
            waiting: VecDeque::with_capacity(30 * 60),
            first_pose_ns: None,
            first_compared_ns: None,
            json_path,
        })))
    }
}

impl Compare {
    /// Compares every kept pose the telemetry now covers, and publishes the statistics.
    fn advance(&mut self, out: &mut Outputs) -> Result<(), StageError> {
        let Some(o) = self.live.offsets_now()? else { return Ok(()) };
        // From the first estimate on, poses are compared as the telemetry covers them; the
        // ones before it waited for it.
        out.settled();
        while let Some(step) = self.live.compare_next(&o)? {
            let origin = self.waiting.pop_front().unwrap_or_else(|| out.origin());
            let Step::Compared { sample, stats } = step else { continue };
            self.first_compared_ns.get_or_insert_with(monotonic_ns);
            out.send_from(&origin, DEVIATIONS, &sample)?;
            out.send_from(&origin, STATS, &stats)?;
        }
        self.live.send_restamped(&o, |s: &DeviationSample| out.send_again(DEVIATIONS, s))
    }

    /// The final estimate over the whole flight: NAME.csv again, whole or not at all, every
    /// pose's deviation sent again under it, and NAME.json.
    fn conclude(&mut self, out: &mut Outputs) -> Result<(), StageError> {
        // No drone poses, or no offsets that fit them: the input is at fault.
        let o = self.live.final_offsets().map_err(StageError::input)?;
        let csv_path = self.live.csv_path.clone();
        let tmp = csv_path.with_extension("csv.tmp");
        let fail = |p: &std::path::Path, e: std::io::Error| StageError::output(format!("{}: {e}", p.display()));
        let mut w = BufWriter::new(File::create(&tmp).map_err(|e| fail(&tmp, e))?);
        let summary = self.live.conclude(o, &mut w, &tmp, |s: &DeviationSample| out.send(DEVIATIONS, s))?;
        w.flush().map_err(|e| fail(&tmp, e))?;
        drop(w);
        durable::rename(&tmp, &csv_path).map_err(|e| fail(&csv_path, e))?;
        // Whole or not at all: a power cut as it is written leaves the last finish's file.
        let json = serde_json::to_string_pretty(&summary).expect("JSON of numbers");
        durable::write(&self.json_path, json.as_bytes()).map_err(|e| fail(&self.json_path, e))
    }
}

impl Worker for Compare {
    fn process(&mut self, input: &Input, out: &mut Outputs) -> Result<(), StageError> {
        if let Some(b) = input.on(BANDS)? {
            if self.live.keep(b).map_err(StageError::output)? {
                self.waiting.push_back(out.origin());
                self.first_pose_ns.get_or_insert_with(monotonic_ns);
            }
        }
        if let Some(q) = input.on(QUAD)? {
            self.live.track(q).map_err(StageError::output)?;
        }
        self.advance(out)
    }

    fn finish(&mut self, out: &mut Outputs) -> Result<(), StageError> {
        self.live.stop_background()?;
        self.conclude(out)?;
        if let Some(o) = self.live.offset() {
            out.send(STATS, &self.live.stats(self.live.last_camera_time(), &o, true))?;
        }
        Ok(())
    }

    fn summary(&self) -> Option<String> {
        self.live.summary()
    }

    fn counters(&self) -> Vec<(&'static str, u64)> {
        let first = match (self.first_pose_ns, self.first_compared_ns) {
            (Some(p), Some(c)) => c.saturating_sub(p) / 1_000_000,
            _ => 0,
        };
        let [compared, poses, carried_on, attitudes, positions, estimates] = self.live.counts();
        vec![compared, poses, carried_on, attitudes, positions, ("first_comparison_ms", first), estimates]
    }
}
