//! The drone's pose estimate against the camera's, live, as the `compare` stage runs it:
//! camera poses kept and the drone's track grown as they arrive; the offsets estimated after
//! the warm-up and again every `reestimate_s` (inline, or on a [`Background`] thread); each
//! pose compared as the telemetry covers it, its row written; what a viewer shows sent again
//! when the offsets move; and, at the end, the final pass ([`conclude`]).
//!
//! The flight (every camera pose and the drone's whole track) is kept in files mapped into
//! memory ([`crate::flight::store`]), handed back to the kernel after each estimate, so the
//! memory stays flat over a long flight and a restarted life carries on from them. Who runs
//! it owns the ports: it is given the samples to send, and sends them.

mod conclude;

use std::collections::VecDeque;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use nalgebra::Isometry3;

use crate::flight::background::{Background, Job};
use crate::flight::camera_track::CameraTrack;
use crate::flight::comparison::{deviation, error_cov, Deviation, Running};
use crate::flight::offsets::{camera_window_s, estimate, Clock, Offset, Sampled};
use crate::flight::rows::{row, Kept};
use crate::flight::store::Store;
use crate::flight::track::{Hold, Motion, Observation, QuadTrack};
use crate::flight::verdict::{effective_samples, Verdict};
use crate::maths::geometry::six;
use crate::messages::{Banded, DeviationSample, DeviationStats, QuadPose, FRESH_ATTITUDE, FRESH_POSITION};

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

/// What a read of the drone's track at a time takes from the samples after it: the next
/// sample, and the smoothed track's mean over a frame period or two samples either side
/// (at 20 Hz telemetry and 30 fps, 0.1 s). A live estimate reads the track this far past
/// the far end of its clock offsets and no further (see [`LiveComparison::estimate`]).
const READ_PAST_S: f64 = 0.25;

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
    pub fn counts(&self, k: &Kept) -> bool {
        k.in_range != 0 || (k.extrapolated != 0 && !self.in_range_only)
    }

    /// The clock for an estimate: the whole search range about the guess, held with a
    /// shared clock. Every estimate, live or final, searches it all: one started near the
    /// last could only walk to a neighbouring minimum (live offsets strayed 0.13 s from the
    /// final one so).
    pub fn clock(&self) -> Clock {
        if self.shared_clock {
            return Clock::Held(self.guess_s);
        }
        Clock::Fit { lo: self.guess_s - self.search_s, hi: self.guess_s + self.search_s, step: self.step_s }
    }

    /// How far past a camera time an estimate reads the drone's track: to the far end of
    /// the clock offsets it tries, and [`READ_PAST_S`] on.
    pub fn reach_s(&self) -> f64 {
        READ_PAST_S + if self.shared_clock { self.guess_s } else { self.guess_s + self.search_s }
    }
}

/// What comparing the next pose gave. Returned by value and never kept, so its size costs
/// a copy, where a box would cost an allocation per pose.
#[allow(clippy::large_enum_variant)]
pub enum Step {
    /// No telemetry at its time under the offsets: nothing to send.
    Skipped,
    /// Its sample, and the statistics with it.
    Compared { sample: DeviationSample, stats: DeviationStats },
}

pub struct LiveComparison {
    pub s: Settings,
    /// The drone's track and the camera poses, kept for the whole flight in files in the
    /// stage's scratch folder (see [`crate::flight::store`]): the memory they take stays flat
    /// however long the flight, and a restarted life carries on from them.
    quad: QuadTrack,
    kept: Store<Kept>,
    /// The camera poses an earlier life had kept, carried on after a restart.
    carried_on: u64,
    /// Index into `kept` of the first pose not yet compared.
    next: usize,
    /// With `reestimate_in = "background"`, the thread live re-estimates run on.
    background: Option<Background>,
    offset: Option<Offset>,
    estimated_at: f64,
    /// Poses before this index have been looked at for whether an estimate is due at them.
    due_from: usize,
    /// The estimates so far (the offsets' revision is their count), each as the flight
    /// stood: camera time, clock offset and its σ, provisional.
    estimates: Vec<(f64, f64, f64, bool)>,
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
    /// NAME.csv, a row per pose compared live, flushed as it is written.
    csv: BufWriter<File>,
    pub csv_path: PathBuf,
    pub rows: u64,
}

impl LiveComparison {
    /// A comparison with settings `s`, keeping the flight in `flight_dir` (carrying on the
    /// one kept there, after a restart), writing rows to `csv`; live re-estimates on
    /// `background` if given.
    pub fn new(
        s: Settings,
        flight_dir: &Path,
        carry_on: bool,
        csv: (BufWriter<File>, PathBuf),
        background: Option<Background>,
    ) -> Result<LiveComparison, String> {
        // The poses an earlier life kept were compared already (their rows are in NAME.csv),
        // and the next estimate covers them all.
        let quad = QuadTrack::in_files(flight_dir, carry_on)?;
        let kept = Store::in_file(&flight_dir.join("poses"), carry_on)?;
        let next = kept.len();
        let (csv, csv_path) = csv;
        Ok(LiveComparison {
            s,
            quad,
            kept,
            carried_on: next as u64,
            next,
            background,
            offset: None,
            estimated_at: f64::NEG_INFINITY,
            due_from: next,
            estimates: Vec::new(),
            restamp: (0, 0),
            running: Running::default(),
            recent: VecDeque::with_capacity(RECENT),
            share: [1.0; 6],
            share_n: 0,
            verdict: None,
            csv,
            csv_path,
            rows: 0,
        })
    }

    /// Stops the background thread, and takes the estimate it finished, if any.
    pub fn stop_background(&mut self) -> Result<(), String> {
        if let Some(bg) = self.background.as_mut() {
            bg.stop();
        }
        self.collect()
    }

    /// The latest offsets (the final ones once concluded).
    pub fn offset(&self) -> Option<Offset> {
        self.offset
    }

    pub fn last_camera_time(&self) -> f64 {
        self.kept.as_slice().last().map_or(0.0, |k| k.obs.t_s)
    }

    /// What the stage counts, as its counters name them.
    pub fn counts(&self) -> [(&'static str, u64); 6] {
        [
            ("compared", self.rows),
            ("poses", self.kept.len() as u64),
            ("carried_on", self.carried_on),
            ("attitudes", self.quad.attitude.len() as u64),
            ("positions", self.quad.position.len() as u64),
            ("estimates", self.estimates.len() as u64),
        ]
    }

    /// The table the run ends with, once concluded.
    pub fn summary(&self) -> Option<String> {
        Some(crate::flight::summary::summary_table(
            &self.running,
            &self.offset?,
            self.verdict.as_ref()?,
            self.s.in_range_only,
        ))
    }
}

impl LiveComparison {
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
    fn estimate(&mut self, n: usize, last: bool) -> Result<(), String> {
        let background = self.background.as_ref().filter(|_| !last);
        // One at a time: a re-estimate due while one runs waits for the next turn, and the
        // poses and the track are not copied for it.
        if background.is_some_and(|bg| !bg.free()) {
            return Ok(());
        }
        let poses = self.sampled(n, |_| true);
        let clock = self.s.clock();
        let t = n.checked_sub(1).map_or(0.0, |i| self.kept.as_slice()[i].obs.t_s);
        if last {
            return self.took(estimate(&poses, &self.quad, &self.s.mount, clock), t, last);
        }
        // A live estimate reads the track only as far as it is due to (the caller waited for
        // the track to get there): what arrived past that, it would read at the end of its
        // range (a mean over the next samples, a pair for a position's lag), and a replay's
        // estimates would differ as telemetry happened to come before or after the poses.
        let quad = self.quad.until(t + self.s.reach_s());
        if let Some(bg) = self.background.as_mut() {
            bg.submit(Job { poses, quad, mount: self.s.mount, clock, t });
            return Ok(());
        }
        self.took(estimate(&poses, &quad, &self.s.mount, clock), t, last)
    }

    /// At most [`ESTIMATE_POSES`] of the first `n` kept poses, spread evenly, those of them
    /// `keep` takes, each with the motion about it from those `n`.
    fn sampled(&self, n: usize, keep: impl Fn(&Kept) -> bool) -> Sampled {
        let kept = self.kept.as_slice();
        let picked = (0..n).step_by(n.div_ceil(ESTIMATE_POSES).max(1));
        let pose = |j: usize| (kept[j].obs.t_s, kept[j].obs.camera_board);
        Sampled {
            obs: picked.clone().filter(|&i| keep(&kept[i])).map(|i| self.observed_among(i, n)).collect(),
            // The frames' own intervals, whichever of the poses count.
            frame_gaps_s: picked.clone().filter(|i| i + 1 < n).map(|i| kept[i + 1].obs.t_s - kept[i].obs.t_s).collect(),
            camera: CameraTrack::about(picked, n, camera_window_s(self.s.clock()), pose),
        }
    }

    /// The live estimates due by now, in turn. One is due at the first pose `warmup_s` after
    /// the first (and at each next pose until one succeeds), then at the first pose
    /// `reestimate_s` after the last. It is made from the poses up to its own, once the
    /// drone's track reaches past it as far as the offsets it tries: so it sees the same
    /// poses and the same track whichever input's messages came first, and a replay gives the
    /// same estimates however loaded the machine. (Made at whatever message was last, it
    /// did not: compare.json's estimates differed between two replays of one flight.)
    fn estimate_due(&mut self) -> Result<(), String> {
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
    fn collect(&mut self) -> Result<(), String> {
        match self.background.as_mut().and_then(Background::finished) {
            Some((r, t)) => self.took(r, t, false),
            None => Ok(()),
        }
    }

    /// `t`: the camera time of the last pose the estimate was made from.
    fn took(&mut self, result: Result<Offset, String>, t: f64, last: bool) -> Result<(), String> {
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
                self.estimates.push((t, o.time_offset_s, o.time_offset_sigma_s(), self.provisional(&o, t) && !last));
                Ok(())
            }
            // Too early (no overlap yet): try again later.
            Err(_) if self.offset.is_none() && !last => Ok(()),
            Err(e) => Err(e),
        }
    }

    /// Hands back the pages of the flight an estimate read across, but for those the poses
    /// not yet compared will read.
    fn release(&self) {
        self.kept.release(self.kept.len() - self.next.min(self.kept.len()) + 1);
        self.quad.release(TRACK_RESIDENT_S);
    }

    /// Takes a finished background estimate and makes the live ones due by now: the offsets
    /// to compare under, once there are any.
    pub fn offsets_now(&mut self) -> Result<Option<Offset>, String> {
        self.collect()?;
        self.estimate_due()?;
        Ok(self.offset)
    }

    /// The next kept pose the telemetry covers under `o`, compared (its row written): None
    /// when the telemetry has not reached the next pose yet. Poses are compared as the
    /// telemetry covers them; the ones before the first estimate waited for it.
    pub fn compare_next(&mut self, o: &Offset) -> Result<Option<Step>, String> {
        let Some(k) = self.kept.as_slice().get(self.next).copied() else { return Ok(None) };
        if !self.covered(k.obs.t_s + o.time_offset_s) {
            return Ok(None);
        }
        let obs = self.observed(self.next);
        self.next += 1;
        let Some(d) = deviation(&obs, k.k, o, &self.quad, &self.s.mount, self.s.hold) else {
            return Ok(Some(Step::Skipped));
        };
        if self.s.counts(&k) {
            self.running.add(&d);
            self.remember(d.deviation);
        }
        row(&mut self.csv, &k, &d)
            .and_then(|_| self.csv.flush())
            .map_err(|e| format!("{}: {e}", self.csv_path.display()))?;
        self.rows += 1;
        Ok(Some(Step::Compared { sample: self.sample(&k, &d, o, false), stats: self.stats(k.obs.t_s, o, false) }))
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
    pub fn send_restamped<E>(
        &mut self,
        o: &Offset,
        mut send: impl FnMut(&DeviationSample) -> Result<(), E>,
    ) -> Result<(), E> {
        let (from, until) = self.restamp;
        let to = until.min(from + RESTAMP_BATCH);
        for i in from..to {
            let k = self.kept.as_slice()[i];
            match deviation(&self.observed(i), k.k, o, &self.quad, &self.s.mount, self.s.hold) {
                Some(d) => send(&self.sample(&k, &d, o, false))?,
                None => send(&self.withdrawn(&k, o, false))?,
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

    /// Whether offsets `o` are provisional as the flight stood at camera time `t` (an
    /// estimate's own last pose, not whichever pose came last before it was taken): fewer
    /// than `settle_s` of camera time behind them, or a clock the flight does not pin down.
    fn provisional(&self, o: &Offset, t: f64) -> bool {
        let span = self.kept.as_slice().first().map_or(0.0, |f| t - f.obs.t_s);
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
    pub fn stats(&self, t_s: f64, o: &Offset, concluded: bool) -> DeviationStats {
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
            provisional: (!concluded && self.provisional(o, self.last_camera_time())) as u32,
        }
    }
}

impl LiveComparison {
    /// A camera pose with its band, kept if the board was found (then true).
    pub fn keep(&mut self, b: &Banded) -> Result<bool, String> {
        if b.pose.found == 0 {
            return Ok(false);
        }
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
        self.kept.push(kept)?;
        Ok(true)
    }

    /// The drone's pose, into its track.
    pub fn track(&mut self, q: &QuadPose) -> Result<(), String> {
        let t = if self.s.boot_clock { q.time_boot_ms as f64 / 1e3 } else { q.t_log_us as f64 / 1e6 };
        if q.fresh & FRESH_ATTITUDE != 0 {
            self.quad.push_attitude(t, q.rpy)?;
        }
        if q.fresh & FRESH_POSITION != 0 {
            self.quad.push_position(t, q.ned)?;
        }
        self.quad.push_claim(t, q.claimed_sigma)
    }
}

#[cfg(test)]
mod tests;
