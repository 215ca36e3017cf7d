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

use std::collections::VecDeque;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::PathBuf;

use nalgebra::Isometry3;
use posewatch_engine::error::StageError;
use posewatch_engine::stage::params::{Choices, OneOf};
use posewatch_engine::stage::ports::{In, Out, PortSpec};
use posewatch_engine::stage::spec::{BuildContext, StageKind};
use posewatch_engine::stage::{Input, Origin, Outputs, StageImpl, Worker};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use serde_inline_default::serde_inline_default;
use serde_json::json;

use crate::flight::background::{Background, Job};
use crate::flight::comparison::{deviation, error_cov, Deviation, Running};
use crate::flight::frames::{format_pose, parse_pose};
use crate::flight::offsets::{estimate, Clock, Offset};
use crate::flight::rows::{row, Kept, CSV_HEADER};
use crate::flight::store::Store;
use crate::flight::summary::summary_table;
use crate::flight::track::{Hold, Motion, Observation, QuadTrack, HOLDS};
use crate::flight::verdict::{effective_samples, Verdict};
use crate::maths::geometry::six;
use crate::messages::{Banded, DeviationSample, DeviationStats, QuadPose, FRESH_ATTITUDE, FRESH_POSITION};

/// The camera's poses, each with its band.
pub const BANDS: In<Banded> = In::new(0, "bands");
/// The drone's own pose estimate.
pub const QUAD: In<QuadPose> = In::new(1, "quad");
/// The running statistics, with every camera pose compared.
pub const STATS: Out<DeviationStats> = Out::new(0, "stats");

/// Every compared pose, as it is compared.
pub const DEVIATIONS: Out<DeviationSample> = Out::new(1, "deviations");

/// The parameters of `compare`.
#[serde_inline_default]
#[derive(Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct CompareParams {
    /// the board's pose in the drone's body frame (FRD): X,Y,Z,ROLL,PITCH,YAW in m and deg
    pub board_mount: String,
    /// the drone's pose at a camera time: interpolation, or zero-order hold (the seed's; the band then holds what the hold misses)
    #[serde(default)]
    pub hold: OneOf<Hold>,
    /// the drone's time axis: log (the host's receive time, as a tlog stamps it) or boot (the vehicle's time_boot_ms)
    #[serde(default)]
    pub quad_clock: OneOf<QuadClock>,
    /// fit: the clock offset is estimated; shared: one clock stamped camera and telemetry, the offset is time_offset_s and the drone's latency is estimated
    #[serde(default)]
    pub clock: OneOf<OffsetClock>,
    /// drone clock − camera clock, seconds: the first guess (clock = fit) or the known value (clock = shared)
    #[serde(default)]
    pub time_offset_s: f64,
    /// clock offsets are searched this far either side of the guess
    #[serde_inline_default(0.5)]
    pub time_search_s: f64,
    /// spacing of the clock offsets the search profiles
    #[serde_inline_default(0.005)]
    pub time_step_s: f64,
    /// camera seconds gathered before the first estimate, whose comparisons are provisional
    #[serde_inline_default(3.0)]
    pub warmup_s: f64,
    /// camera seconds after which the estimates are no longer provisional (if the flight pins the clock down)
    #[serde_inline_default(10.0)]
    pub settle_s: f64,
    /// camera seconds between estimates
    #[serde_inline_default(5.0)]
    pub reestimate_s: f64,
    /// inline: re-estimates run on the per-frame path, so a replay gives the same answer every time; background: on a thread of idle priority, while frames are compared with the offsets of the last estimate (a live graph on few cores)
    #[serde(default)]
    pub reestimate_in: OneOf<ReestimateIn>,
    /// leave the poses outside the error model's training range (their bands extrapolated) out of the statistics and the verdict
    #[serde(default)]
    pub in_range_only: bool,
    /// file name stem of NAME.csv and NAME.json, in the --out folder; a path in it names a folder of its own (post-a/compare: one camera post's, for `posewatch report` to combine)
    #[serde_inline_default("compare".into())]
    pub name: String,
}

impl Choices for Hold {
    const CHOICES: &'static [(&'static str, Hold)] = HOLDS;
}

/// The drone's time axis: when its samples reached the host, or its own time since boot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum QuadClock {
    Log,
    Boot,
}

impl Choices for QuadClock {
    const CHOICES: &'static [(&'static str, QuadClock)] = &[("log", QuadClock::Log), ("boot", QuadClock::Boot)];
}

/// Whether the offset between the clocks is fitted, or known because one clock stamped both.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum OffsetClock {
    Fit,
    Shared,
}

impl Choices for OffsetClock {
    const CHOICES: &'static [(&'static str, OffsetClock)] =
        &[("fit", OffsetClock::Fit), ("shared", OffsetClock::Shared)];
}

/// Where the re-estimates run: on the per-frame path, or on a thread of their own.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ReestimateIn {
    Inline,
    Background,
}

impl Choices for ReestimateIn {
    const CHOICES: &'static [(&'static str, ReestimateIn)] =
        &[("inline", ReestimateIn::Inline), ("background", ReestimateIn::Background)];
}

/// The most camera poses an estimate uses (see [`Compare::estimate`]): 2000 spread over the
/// flight fix six pose offsets and a time offset as well as all of them would.
const ESTIMATE_POSES: usize = 2000;

/// The in-range deviations the live verdict's share of effective samples is measured on:
/// at 30 poses a second, 66 s, far longer than an estimator's error stays correlated.
const RECENT: usize = 2000;
/// In-range deviations between two measurements of that share (5 s at 30 poses a second).
const SHARE_EVERY: u64 = 150;

/// A new estimate sends again what a viewer shows (the dashboard plots the last 30 s, which
/// at 30 poses a second fits its input's ring of 1024 whole, so the final offsets' poses
/// reach it whole as the run ends)…
const RESTAMP_S: f64 = 30.0;
/// …this many poses a message, on top of the message's own.
const RESTAMP_BATCH: usize = 30;

/// Whether offsets moved enough from `a` to `b` for what was compared under `a` to be sent
/// again: a millisecond of the clock, a millimetre or a hundredth of a degree of the camera.
fn moved(a: &Offset, b: &Offset) -> bool {
    let d = a.launch_camera.inverse() * b.launch_camera;
    (a.time_offset_s - b.time_offset_s).abs() > 1e-3
        || (a.position_lag_s - b.position_lag_s).abs() > 1e-3
        || d.translation.vector.norm() > 1e-3
        || d.rotation.angle() > 0.01f64.to_radians()
}

/// Seconds of the drone's track kept resident after an estimate: what the poses waiting
/// for telemetry will read (their camera time plus the clock offset is near the track's end).
const TRACK_RESIDENT_S: f64 = 10.0;

#[derive(Clone)]
pub struct Settings {
    pub mount: Isometry3<f64>,
    pub hold: Hold,
    pub boot_clock: bool,
    pub shared_clock: bool,
    pub guess_s: f64,
    pub search_s: f64,
    pub step_s: f64,
    pub warmup_s: f64,
    pub settle_s: f64,
    pub reestimate_s: f64,
    pub in_range_only: bool,
}

impl Settings {
    /// Whether a kept pose counts in the statistics: in range, or extrapolated unless
    /// `in_range_only`.
    fn counts(&self, k: &Kept) -> bool {
        k.in_range != 0 || (k.extrapolated != 0 && !self.in_range_only)
    }

    /// The clock for an estimate: the whole search range about the guess, held with a
    /// shared clock. Every estimate, live or final, searches it all: one started near the
    /// last could only walk to a neighbouring minimum (live offsets strayed 0.13 s from the
    /// final one so).
    fn clock(&self) -> Clock {
        if self.shared_clock {
            return Clock::Held(self.guess_s);
        }
        Clock::Fit { lo: self.guess_s - self.search_s, hi: self.guess_s + self.search_s, step: self.step_s }
    }

    /// How far past a camera time an estimate reads the drone's track: to the far end of
    /// the clock offsets it tries.
    fn reach_s(&self) -> f64 {
        if self.shared_clock {
            self.guess_s
        } else {
            self.guess_s + self.search_s
        }
    }
}

pub struct Compare {
    s: Settings,
    /// The drone's track and the camera poses, kept for the whole flight in files in the
    /// stage's scratch folder (see [`crate::flight::store`]): the memory they take stays flat
    /// however long the flight, and a restarted life carries on from them.
    quad: QuadTrack,
    kept: Store<Kept>,
    /// The camera poses an earlier life had kept, carried on after a restart.
    carried_on: u64,
    /// Index into `kept` of the first pose not yet compared.
    next: usize,
    /// Where each pose not yet compared (`kept[next..]`) came from, so that its statistics
    /// go out with its own frame's provenance and latency, not those of the telemetry that
    /// released it. Only these few are held; the compared ones need none.
    waiting: VecDeque<Origin>,
    /// With `reestimate_in = "background"`, the thread live re-estimates run on.
    background: Option<Background>,
    offset: Option<Offset>,
    estimated_at: f64,
    /// Poses before this index have been looked at for whether an estimate is due at them.
    due_from: usize,
    /// The estimates so far (the offsets' revision is their count), each as the flight
    /// stood: camera time, clock offset and its σ, provisional.
    estimates: Vec<(f64, f64, f64, bool)>,
    /// When the first pose arrived and when the first was compared (monotonic ns): how long
    /// a user waits for the first comparison.
    first_pose_ns: Option<u64>,
    first_compared_ns: Option<u64>,
    /// Poses already compared under an earlier estimate, to send again under the latest:
    /// `kept[restamp.0..restamp.1]`, a batch at a time.
    restamp: (usize, usize),
    running: Running,
    /// The latest in-range deviations, in time order, and the share of effective samples
    /// among them per dimension: what the live verdict's interval rests on.
    recent: VecDeque<[f64; 6]>,
    share: [f64; 6],
    /// `running.n` when `share` was last worked out.
    share_n: u64,
    verdict: Option<Verdict>,
    csv: BufWriter<File>,
    csv_path: PathBuf,
    json_path: PathBuf,
    rows: u64,
}

impl StageKind for Compare {
    const NAME: &'static str = "compare";
    const DOC: &'static str =
        "the drone's pose estimate against the camera's: offsets, deviations, bands, running statistics";
    const INPUTS: &'static [PortSpec] = &[BANDS.spec(), QUAD.spec()];
    const OUTPUTS: &'static [PortSpec] = &[STATS.spec(), DEVIATIONS.spec()];
    type Params = CompareParams;

    fn check(p: &CompareParams) -> Result<(), (&'static str, String)> {
        let inside = std::path::Path::new(&p.name).components().all(|c| matches!(c, std::path::Component::Normal(_)));
        if !inside || p.name.is_empty() {
            return Err((
                "name",
                format!("`{}`: expected a name, or a path inside the --out folder (no `..`, not absolute)", p.name),
            ));
        }
        parse_pose(&p.board_mount).map(|_| ()).map_err(|e| ("board_mount", e))
    }

    fn build(ctx: &BuildContext, p: CompareParams) -> Result<StageImpl, String> {
        let s = Settings {
            mount: parse_pose(&p.board_mount)?,
            hold: p.hold.get(),
            boot_clock: p.quad_clock.get() == QuadClock::Boot,
            shared_clock: p.clock.get() == OffsetClock::Shared,
            guess_s: p.time_offset_s,
            search_s: p.time_search_s.max(0.0),
            step_s: p.time_step_s.max(1e-4),
            warmup_s: p.warmup_s.max(1.0),
            settle_s: p.settle_s.max(p.warmup_s),
            reestimate_s: p.reestimate_s.max(0.5),
            in_range_only: p.in_range_only,
        };
        let stem = &p.name;
        let (csv, csv_path) = ctx.open_output(
            &format!("{stem}.csv"),
            posewatch_engine::stage::spec::Layout::Lines { header: Some(CSV_HEADER) },
        )?;
        let json_path = csv_path.with_extension("json");
        let background = if p.reestimate_in.get() == ReestimateIn::Background {
            // At worst (refused) it runs at normal priority: slower frames, same answers.
            Some(Background::start(|| {
                let _ = posewatch_engine::os::priority::give_way();
            })?)
        } else {
            None
        };
        let flight_dir = ctx.scratch_dir()?;
        // A restart carries on the flight its earlier lives kept; the poses in it were
        // compared already (their rows are in NAME.csv), and the next estimate covers them all.
        let carry_on = ctx.attempt > 0;
        let quad = QuadTrack::in_files(&flight_dir, carry_on)?;
        let kept = Store::in_file(&flight_dir.join("poses"), carry_on)?;
        let next = kept.len();
        Ok(StageImpl::Worker(Box::new(Compare {
            s,
            quad,
            kept,
            carried_on: next as u64,
            next,
            waiting: VecDeque::with_capacity(30 * 60),
            background,
            offset: None,
            estimated_at: f64::NEG_INFINITY,
            due_from: next,
            estimates: Vec::new(),
            first_pose_ns: None,
            first_compared_ns: None,
            restamp: (0, 0),
            running: Running::default(),
            recent: VecDeque::with_capacity(RECENT),
            share: [1.0; 6],
            share_n: 0,
            verdict: None,
            csv,
            csv_path,
            json_path,
            rows: 0,
        })))
    }
}

impl Compare {
    /// The drone's data reach this camera time (plus the clock offset) in both parts.
    fn covered(&self, t: f64) -> bool {
        let end = |v: Option<f64>| v.is_some_and(|e| e >= t);
        end(self.quad.attitude.last().map(|a| a.0)) && end(self.quad.position.last().map(|p| p.0))
    }

    /// The offsets from the camera poses so far, from at most [`ESTIMATE_POSES`] of them
    /// spread evenly over the flight, live and at the end (`last`), so that an estimate takes
    /// the same time an hour into a flight as a minute in. From every pose, with the wide
    /// search of clock offsets, the final one took 26 s after a 22-minute flight here, which
    /// is far past the watchdog. Every pose still gets its deviation from the final offsets.
    /// From the first `n` poses.
    fn estimate(&mut self, n: usize, last: bool) -> Result<(), StageError> {
        let background = self.background.as_ref().filter(|_| !last);
        // One at a time: a re-estimate due while one runs waits for the next turn, and the
        // poses and the track are not copied for it.
        if background.is_some_and(|bg| !bg.free()) {
            return Ok(());
        }
        let every = n.div_ceil(ESTIMATE_POSES).max(1);
        let obs: Vec<Observation> = (0..n).step_by(every).map(|i| self.observed_among(i, n)).collect();
        let clock = self.s.clock();
        let t = n.checked_sub(1).map_or(0.0, |i| self.kept.as_slice()[i].obs.t_s);
        if let Some(bg) = self.background.as_mut().filter(|_| !last) {
            bg.submit(Job { obs, quad: self.quad.snapshot(), mount: self.s.mount, clock, t });
            return Ok(());
        }
        self.took(estimate(&obs, &self.quad, &self.s.mount, clock), t, last)
    }

    /// The live estimates due by now, in turn. One is due at the first pose `warmup_s` after
    /// the first (and at each next pose until one succeeds), then at the first pose
    /// `reestimate_s` after the last. It is made from the poses up to its own, once the
    /// drone's track reaches past it as far as the offsets it tries: so it sees the same
    /// poses and the same track whichever input's messages came first, and a replay gives the
    /// same estimates however loaded the machine. (Made at whatever message was last, it
    /// did not: compare.json's estimates differed between two replays of one flight.)
    fn estimate_due(&mut self) -> Result<(), StageError> {
        let Some(first) = self.kept.as_slice().first().map(|k| k.obs.t_s) else { return Ok(()) };
        while self.due_from < self.kept.len() {
            let t = self.kept.as_slice()[self.due_from].obs.t_s;
            let due = if self.offset.is_none() {
                t - first >= self.s.warmup_s
            } else {
                t - self.estimated_at >= self.s.reestimate_s
            };
            if due {
                if !self.covered(t + self.s.reach_s()) {
                    return Ok(());
                }
                self.estimate(self.due_from + 1, false)?;
                self.estimated_at = t;
            }
            self.due_from += 1;
        }
        Ok(())
    }

    /// A background estimate that has finished, taken as an inline one would be.
    fn collect(&mut self) -> Result<(), StageError> {
        match self.background.as_mut().and_then(Background::finished) {
            Some((r, t)) => self.took(r, t, false),
            None => Ok(()),
        }
    }

    /// `t`: the camera time of the last pose the estimate was made from.
    fn took(&mut self, result: Result<Offset, String>, t: f64, last: bool) -> Result<(), StageError> {
        self.release();
        match result {
            Ok(o) => {
                // The running statistics carry on: each pose keeps the deviation it got under
                // the offsets of its time (recomputing them all would grow with the flight);
                // the final pass gives every one the final offsets. What a viewer shows of the
                // last [`RESTAMP_S`] is sent again under these, if they moved.
                if !last && self.offset.is_some_and(|p| moved(&p, &o)) {
                    self.restamp = (self.restamp_from(), self.next);
                }
                self.offset = Some(o);
                self.estimates.push((t, o.time_offset_s, o.time_offset_sigma_s(), self.provisional(&o) && !last));
                Ok(())
            }
            // Too early (no overlap yet): try again later.
            Err(_) if self.offset.is_none() && !last => Ok(()),
            Err(e) => Err(StageError(e)),
        }
    }

    /// Hands back the pages of the flight an estimate read across, but for those the poses
    /// not yet compared will read.
    fn release(&self) {
        self.kept.release(self.kept.len() - self.next.min(self.kept.len()) + 1);
        self.quad.release(TRACK_RESIDENT_S);
    }

    /// Compares every kept pose the telemetry now covers, and publishes the statistics.
    fn advance(&mut self, out: &mut Outputs) -> Result<(), StageError> {
        self.collect()?;
        self.estimate_due()?;
        let Some(o) = self.offset else { return Ok(()) };
        // From the first estimate on, poses are compared as the telemetry covers them; the
        // ones before it waited for it.
        out.settled();
        let fail = |p: &PathBuf, e: std::io::Error| StageError(format!("{}: {e}", p.display()));
        while self.next < self.kept.len() && self.covered(self.kept.as_slice()[self.next].obs.t_s + o.time_offset_s) {
            let (k, obs) = (self.kept.as_slice()[self.next], self.observed(self.next));
            self.next += 1;
            let origin = self.waiting.pop_front().unwrap_or_else(|| out.origin());
            let Some(d) = deviation(&obs, k.k, &o, &self.quad, &self.s.mount, self.s.hold) else { continue };
            if self.s.counts(&k) {
                self.running.add(&d);
                self.remember(d.deviation);
            }
            row(&mut self.csv, &k, &d).and_then(|_| self.csv.flush()).map_err(|e| fail(&self.csv_path, e))?;
            self.rows += 1;
            self.first_compared_ns.get_or_insert_with(posewatch_engine::os::clock::monotonic_ns);
            out.send_from(&origin, DEVIATIONS, &self.sample(&k, &d, &o, false))?;
            out.send_from(&origin, STATS, &self.stats(k.obs.t_s, &o, false))?;
        }
        self.send_restamped(out, &o)
    }

    /// Kept pose `i` with the motion the camera saw about it (from the poses kept so far).
    fn observed(&self, i: usize) -> Observation {
        self.observed_among(i, self.kept.len())
    }

    /// Kept pose `i` with the motion about it from the first `n` poses only. An estimate from
    /// the first `n` reads its last poses' motion so, and not from whichever later poses had
    /// arrived by then: otherwise two replays of one flight gave different live estimates,
    /// as poses or telemetry happened to come first.
    fn observed_among(&self, i: usize, n: usize) -> Observation {
        let kept = self.kept.as_slice();
        Observation {
            motion: Motion::about(i, n.min(kept.len()), |j| (kept[j].obs.t_s, kept[j].obs.camera_board)),
            ..kept[i].obs
        }
    }

    /// The first kept pose a viewer still shows: [`RESTAMP_S`] before the last compared.
    fn restamp_from(&self) -> usize {
        let kept = &self.kept.as_slice()[..self.next.min(self.kept.len())];
        let Some(last) = kept.last() else { return 0 };
        kept.partition_point(|k| k.obs.t_s < last.obs.t_s - RESTAMP_S)
    }

    /// Up to [`RESTAMP_BATCH`] of the poses waiting to be sent again under offsets `o`: a
    /// batch per message taken, so no frame waits for all of them.
    fn send_restamped(&mut self, out: &mut Outputs, o: &Offset) -> Result<(), StageError> {
        let (from, until) = self.restamp;
        let to = until.min(from + RESTAMP_BATCH);
        for i in from..to {
            let k = self.kept.as_slice()[i];
            match deviation(&self.observed(i), k.k, o, &self.quad, &self.s.mount, self.s.hold) {
                Some(d) => out.send(DEVIATIONS, &self.sample(&k, &d, o, false))?,
                None => out.send(DEVIATIONS, &self.withdrawn(&k, o, false))?,
            }
        }
        self.restamp.0 = to;
        Ok(())
    }

    /// The message of one compared pose.
    fn sample(&self, k: &Kept, d: &Deviation, o: &Offset, concluded: bool) -> DeviationSample {
        DeviationSample {
            t_drone_s: k.obs.t_s + o.time_offset_s,
            t_camera_s: k.obs.t_s,
            drone: d.drone,
            camera: d.camera,
            deviation: d.deviation,
            sigma: d.sigma,
            band: d.band,
            in_range: k.in_range,
            extrapolated: k.extrapolated,
            revision: self.estimates.len() as u32,
            concluded: concluded as u32,
        }
    }

    /// The message that withdraws pose `k`'s sample: compared under earlier offsets, it has
    /// no telemetry at its time under `o` (neither in range nor extrapolated, no band).
    fn withdrawn(&self, k: &Kept, o: &Offset, concluded: bool) -> DeviationSample {
        DeviationSample {
            t_drone_s: k.obs.t_s + o.time_offset_s,
            t_camera_s: k.obs.t_s,
            drone: [0.0; 6],
            camera: [0.0; 6],
            deviation: [0.0; 6],
            sigma: [0.0; 6],
            band: [0.0; 6],
            in_range: 0,
            extrapolated: 0,
            revision: self.estimates.len() as u32,
            concluded: concluded as u32,
        }
    }

    /// Whether offsets `o` are provisional: fewer than `settle_s` of camera time behind them,
    /// or a clock the flight does not pin down.
    fn provisional(&self, o: &Offset) -> bool {
        let kept = self.kept.as_slice();
        let span = kept.last().zip(kept.first()).map_or(0.0, |(l, f)| l.obs.t_s - f.obs.t_s);
        span < self.s.settle_s || o.clock.is_some_and(|c| !c.pinned())
    }

    /// One in-range deviation into `recent`; the share of effective samples is worked out
    /// again when the count has doubled or grown by [`SHARE_EVERY`] (one pass over at most
    /// [`RECENT`] samples, a few milliseconds at most).
    fn remember(&mut self, deviation: [f64; 6]) {
        if self.recent.len() == RECENT {
            self.recent.pop_front();
        }
        self.recent.push_back(deviation);
        let n = self.running.n;
        if n >= 3 && (n >= 2 * self.share_n || n >= self.share_n + SHARE_EVERY) {
            self.share_n = n;
            let recent = self.recent.make_contiguous();
            self.share = std::array::from_fn(|d| {
                let x: Vec<f64> = recent.iter().map(|r| r[d]).collect();
                effective_samples(&x) / x.len() as f64
            });
        }
    }

    /// The statistics as they stand; `concluded`: the final ones, with the final verdict.
    fn stats(&self, t_s: f64, o: &Offset, concluded: bool) -> DeviationStats {
        let r = &self.running;
        let (std, camera_sigma) = (r.std(), r.camera_sigma());
        let v = match (concluded, &self.verdict) {
            (true, Some(v)) => *v,
            _ => Verdict::live(r.n, &std, &camera_sigma, &self.share),
        };
        DeviationStats {
            t_s,
            samples: r.n,
            mean: r.mean,
            std,
            inside_band: r.inside_fraction(),
            offset: six(&o.launch_camera),
            time_offset_s: o.time_offset_s,
            drone_sigma: v.drone_sigma,
            drone_sigma_ci95: v.drone_sigma_ci95,
            camera_sigma: v.camera_sigma,
            more_accurate: v.codes(),
            concluded: concluded as u32,
            provisional: (!concluded && self.provisional(o)) as u32,
        }
    }

    /// The final estimate over the whole flight: NAME.csv again, NAME.json, and every pose's
    /// deviation sent again under it (`concluded`), so that what viewers and recorders hold
    /// ends as NAME.csv does.
    fn conclude(&mut self, out: &mut Outputs) -> Result<(), StageError> {
        if self.quad.attitude.is_empty() || self.quad.position.is_empty() {
            return Err(StageError(format!("no drone poses arrived on `quad` ({} attitudes, {} positions): the telemetry has no ATTITUDE with LOCAL_POSITION_NED (or GLOBAL_POSITION_INT)", self.quad.attitude.len(), self.quad.position.len())));
        }
        self.estimate(self.kept.len(), true)?;
        let o = self.offset.ok_or_else(|| StageError("no offset could be estimated".into()))?;
        let tmp = self.csv_path.with_extension("csv.tmp");
        let fail = |p: &PathBuf, e: std::io::Error| StageError(format!("{}: {e}", p.display()));
        let mut w = BufWriter::new(File::create(&tmp).map_err(|e| fail(&tmp, e))?);
        writeln!(w, "{CSV_HEADER}").map_err(|e| fail(&tmp, e))?;
        let mut running = Running::default();
        let (mut compared, mut in_range, mut extrapolated) = (0u64, 0u64, 0u64);
        let (mut devs, mut sigmas) = (Vec::with_capacity(self.kept.len()), Vec::with_capacity(self.kept.len()));
        for (i, k) in self.kept.as_slice().iter().enumerate() {
            let Some(d) = deviation(&self.observed(i), k.k, &o, &self.quad, &self.s.mount, self.s.hold) else {
                // Compared live, but not under the final offsets (no telemetry at its time
                // now): its live sample goes.
                if i < self.next {
                    out.send(DEVIATIONS, &self.withdrawn(k, &o, true))?;
                }
                continue;
            };
            out.send(DEVIATIONS, &self.sample(k, &d, &o, true))?;
            compared += 1;
            in_range += (k.in_range != 0) as u64;
            extrapolated += (k.extrapolated != 0) as u64;
            if self.s.counts(k) {
                running.add(&d);
                devs.push(d.deviation);
                sigmas.push(d.sigma);
            }
            row(&mut w, k, &d).map_err(|e| fail(&tmp, e))?;
        }
        let verdict = crate::flight::verdict::verdict(&devs, &sigmas);
        self.verdict = Some(verdict);
        // With one clock, the shift that best aligns each stream of the drone's estimate with
        // the camera is that stream's latency.
        let latency = if self.s.shared_clock {
            let every = self.kept.len().div_ceil(ESTIMATE_POSES).max(1);
            let obs: Vec<Observation> = (0..self.kept.len())
                .step_by(every)
                .filter(|&i| self.s.counts(&self.kept.as_slice()[i]))
                .map(|i| self.observed(i))
                .collect();
            let s = Settings { shared_clock: false, ..self.s.clone() };
            estimate(&obs, &self.quad, &self.s.mount, s.clock())
                .ok()
                .map(|f| (f.time_offset_s - self.s.guess_s, f.time_offset_s + f.position_lag_s - self.s.guess_s))
        } else {
            None
        };
        w.flush().map_err(|e| fail(&tmp, e))?;
        drop(w);
        posewatch_engine::os::durable::rename(&tmp, &self.csv_path).map_err(|e| fail(&self.csv_path, e))?;
        self.running = running;
        let clock = o.clock.map(|c| {
            json!({
                "sigma_s": c.sigma_s(), "local_sigma_s": c.local_sigma_s, "profile_sigma_s": c.profile_sigma_s,
                "competing_offsets_s": c.competing_s.iter().flatten().collect::<Vec<_>>(), "range_s": [c.range_s.0, c.range_s.1],
                "pinned": c.pinned(), "advice": c.advice(),
            })
        });
        let samples_used = if self.s.in_range_only { "in range" } else { "in range and extrapolated" };
        let summary = json!({
            "deviation_mean": running.mean, "deviation_std": running.std(),
            "offset": six(&o.launch_camera), "time_offset_s": o.time_offset_s, "time_offset_sigma_s": o.time_offset_sigma_s(),
            "position_lag_s": o.position_lag_s, "position_lag_sigma_s": o.cov[(7, 7)].max(0.0).sqrt(),
            "clock_evidence": clock, "stamp_jitter_s": o.stamp_jitter_s,
            "estimates": self.estimates.iter().map(|(t, dt, sd, p)| json!({ "t_camera_s": t, "time_offset_s": dt, "time_offset_sigma_s": sd, "provisional": p })).collect::<Vec<_>>(),
            "inside_band_fraction": running.inside_fraction(), "samples": running.n,
            "camera_sigma": running.camera_sigma(),
            "drone_sigma": verdict.drone_sigma, "drone_sigma_ci95": verdict.drone_sigma_ci95,
            "effective_samples": verdict.effective_samples, "more_accurate": verdict.more_accurate,
            "samples_used": samples_used, "in_range_only": self.s.in_range_only,
            "in_range_samples": in_range, "extrapolated_samples": extrapolated,
            "out_of_range": compared - in_range,
            "in_range_fraction": in_range as f64 / compared.max(1) as f64,
            "clock": if self.s.shared_clock { "shared" } else { "fit" },
            "estimate_latency_s": latency.map(|l| l.0),
            "stream_latency_s": latency.map(|(a, p)| json!({ "attitude": a, "position": p })),
            "offset_fit": { "rms_m": o.rms_m, "rms_deg": o.rms_deg, "pairs": o.pairs },
            "hold": if self.s.hold == Hold::Zoh { "zoh" } else { "interpolate" },
            "board_mount": format_pose(&self.s.mount),
            "units": ["m", "m", "m", "deg", "deg", "deg"],
        });
        // Whole or not at all: a power cut as it is written leaves the last finish's file.
        posewatch_engine::os::durable::write(
            &self.json_path,
            serde_json::to_string_pretty(&summary).expect("JSON of numbers").as_bytes(),
        )
        .map_err(|e| fail(&self.json_path, e))
    }
}

impl Compare {
    /// Takes one input into the state: a camera pose kept (then true), or the drone's pose tracked.
    fn take(&mut self, port: usize, payload: &[u8]) -> Result<bool, StageError> {
        let before = self.kept.len();
        let input = Input { port, header: &Default::default(), payload };
        if let Some(b) = input.on(BANDS)? {
            if b.pose.found != 0 {
                let p = &b.pose;
                let camera_board = Isometry3::new(p.tvec.into(), p.rvec.into());
                let k = if b.sigma[0] > 0.0 { b.band[0] / b.sigma[0] } else { 2.0 };
                let kept = Kept {
                    tag: p.tag,
                    obs: Observation::still(p.tag.t_s, camera_board, error_cov(&b.sigma, &p.cov)),
                    k,
                    in_range: (b.in_range != 0) as u32,
                    extrapolated: (b.extrapolated != 0) as u32,
                };
                self.kept.push(kept).map_err(StageError)?;
            }
        }
        if let Some(q) = input.on(QUAD)? {
            let t = if self.s.boot_clock { q.time_boot_ms as f64 / 1e3 } else { q.t_log_us as f64 / 1e6 };
            if q.fresh & FRESH_ATTITUDE != 0 {
                self.quad.push_attitude(t, q.rpy).map_err(StageError)?;
            }
            if q.fresh & FRESH_POSITION != 0 {
                self.quad.push_position(t, q.ned).map_err(StageError)?;
            }
        }
        Ok(self.kept.len() > before)
    }
}

impl Worker for Compare {
    fn process(&mut self, input: &Input, out: &mut Outputs) -> Result<(), StageError> {
        if self.take(input.port, input.payload)? {
            self.waiting.push_back(out.origin());
            self.first_pose_ns.get_or_insert_with(posewatch_engine::os::clock::monotonic_ns);
        }
        self.advance(out)
    }

    fn finish(&mut self, out: &mut Outputs) -> Result<(), StageError> {
        if let Some(bg) = self.background.as_mut() {
            bg.stop();
        }
        self.collect()?;
        self.conclude(out)?;
        if let Some(o) = self.offset {
            out.send(STATS, &self.stats(self.kept.as_slice().last().map_or(0.0, |k| k.obs.t_s), &o, true))?;
        }
        Ok(())
    }

    fn summary(&self) -> Option<String> {
        Some(summary_table(&self.running, &self.offset?, self.verdict.as_ref()?, self.s.in_range_only))
    }

    fn counters(&self) -> Vec<(&'static str, u64)> {
        let first = match (self.first_pose_ns, self.first_compared_ns) {
            (Some(p), Some(c)) => c.saturating_sub(p) / 1_000_000,
            _ => 0,
        };
        vec![
            ("compared", self.rows),
            ("poses", self.kept.len() as u64),
            ("carried_on", self.carried_on),
            ("attitudes", self.quad.attitude.len() as u64),
            ("positions", self.quad.position.len() as u64),
            ("first_comparison_ms", first),
            ("estimates", self.estimates.len() as u64),
        ]
    }
}
