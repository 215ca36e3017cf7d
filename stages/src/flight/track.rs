//! The drone's track: its attitude and position as they arrived (separately, at their own
//! rates), kept on disk ([`Store`]) and read at any time by zero-order hold (the seed) or
//! interpolation; and each camera pose as an [`Observation`] with its motion, which the
//! association of the two needs.

use std::path::Path;

use bytemuck::{Pod, Zeroable};
use nalgebra::{Isometry3, Matrix6, Translation3, UnitQuaternion, Vector3};

use crate::flight::store::Store;
use crate::maths::geometry::{six, wrap_deg};

/// The motion's rate is taken over this much either side (s): from neighbouring camera
/// poses a frame apart, their own noise would be most of it.
pub const RATE_SPAN_S: f64 = 0.1;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Hold {
    /// The latest sample at or before the time (the seed's zero-order hold).
    Zoh,
    /// The sample nearest the time, moved to it along the drone's motion (its rate over
    /// ±[`RATE_SPAN_S`]): the motion between samples is interpolated, the sample's own error
    /// is kept whole. What a deviation reads by default.
    Interpolate,
    /// Linear in position, SLERP in attitude, between the two samples around the time:
    /// smooth in time, as the offset fit needs. It averages the two samples' errors, so a
    /// deviation read so would understate an estimator's white noise (by up to 18 %,
    /// measured: σ 0.117 against 0.148 m at 50 Hz), which is why deviations do not.
    Linear,
}

/// A deviation's holds as a graph and the command line name them; the first is the default.
/// (`Linear` is the offset fit's own, not a deviation's.)
pub const HOLDS: &[(&str, Hold)] = &[("interpolate", Hold::Interpolate), ("zoh", Hold::Zoh)];

/// What a track's sample can be read as between samples.
pub trait Sample: Pod {
    /// Part `f` of the way from `self` to `other`.
    fn mix(&self, other: &Self, f: f64) -> Self;
    /// `self` moved by `x` times the change from `earlier` to `later`.
    fn advance(&self, earlier: &Self, later: &Self, x: f64) -> Self;
    /// The mean of `samples`, which lie close together about `self` (one of them).
    fn mean_about(&self, samples: &[Self]) -> Self;
}

impl Sample for UnitQuaternion<f64> {
    fn mix(&self, other: &Self, f: f64) -> Self {
        self.slerp(other, f)
    }

    fn advance(&self, earlier: &Self, later: &Self, x: f64) -> Self {
        earlier.rotation_to(later).powf(x) * self
    }

    /// The chordal mean: the sum of the quaternions on `self`'s side, normalised (for turns
    /// of a few degrees apart, the rotation mean to far below their spread).
    fn mean_about(&self, samples: &[Self]) -> Self {
        let sum = samples.iter().fold(nalgebra::Quaternion::default(), |acc, q| {
            let q = q.into_inner();
            if q.dot(self.as_ref()) < 0.0 {
                acc - q
            } else {
                acc + q
            }
        });
        UnitQuaternion::try_new(sum, 1e-12).unwrap_or(*self)
    }
}

impl Sample for f64 {
    fn mix(&self, other: &Self, f: f64) -> Self {
        self + (other - self) * f
    }

    fn advance(&self, earlier: &Self, later: &Self, x: f64) -> Self {
        self + (later - earlier) * x
    }

    fn mean_about(&self, samples: &[Self]) -> Self {
        samples.iter().sum::<f64>() / samples.len().max(1) as f64
    }
}

impl Sample for Vector3<f64> {
    fn mix(&self, other: &Self, f: f64) -> Self {
        self + (other - self) * f
    }

    fn advance(&self, earlier: &Self, later: &Self, x: f64) -> Self {
        self + (later - earlier) * x
    }

    fn mean_about(&self, samples: &[Self]) -> Self {
        samples.iter().sum::<Vector3<f64>>() / samples.len().max(1) as f64
    }
}

/// The σ the drone claims for its own estimate: north, east, down (m), roll, pitch, yaw
/// (rad); NaN where it claims none. A claim stands until the next.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct Claim(pub [f64; 6]);

impl Sample for Claim {
    fn mix(&self, other: &Self, f: f64) -> Self {
        Claim(std::array::from_fn(|i| self.0[i] + (other.0[i] - self.0[i]) * f))
    }

    fn advance(&self, _earlier: &Self, _later: &Self, _x: f64) -> Self {
        *self
    }

    /// A claim stands until the next: it is not averaged.
    fn mean_about(&self, _samples: &[Self]) -> Self {
        *self
    }
}

/// Samples further apart than this are a hole in the telemetry, not something to bridge.
pub const MAX_GAP_S: f64 = 0.5;

/// The drone's estimate: attitude and position series, each sorted by time (seconds).
#[derive(Debug, Default)]
pub struct QuadTrack {
    pub attitude: Series<UnitQuaternion<f64>>,
    pub position: Series<Vector3<f64>>,
    /// What the drone claimed of its own uncertainty, a sample at each change.
    pub claims: Series<Claim>,
}

/// A series of samples in increasing time (the drone's attitudes, or its positions), looked
/// up by time (see [`Series::count_until`] for how, and why). The times and the values are
/// kept apart, so that a search reads only times: 8 bytes a sample.
#[derive(Debug)]
pub struct Series<T: Sample> {
    times: Store<f64>,
    values: Store<T>,
}

impl<T: Sample> Default for Series<T> {
    fn default() -> Self {
        Series { times: Store::default(), values: Store::default() }
    }
}

impl<T: Sample> Series<T> {
    /// The series kept in `dir` as NAME.t and NAME.v (see [`Store::in_file`]); a restart
    /// (`carry_on`) keeps the samples both files hold whole.
    pub fn in_files(dir: &Path, name: &str, carry_on: bool) -> Result<Self, String> {
        let mut times = Store::in_file(&dir.join(format!("{name}.t")), carry_on)?;
        let mut values = Store::in_file(&dir.join(format!("{name}.v")), carry_on)?;
        // A kill between the two writes of a sample leaves one more value than times.
        let n = times.len().min(values.len());
        times.truncate(n);
        values.truncate(n);
        Ok(Series { times, values })
    }

    /// Adds a sample; one not after the last is dropped.
    pub fn push(&mut self, t: f64, value: T) -> Result<(), String> {
        if self.times.as_slice().last().is_none_or(|l| t > *l) {
            self.values.push(value)?;
            self.times.push(t)?;
        }
        Ok(())
    }

    fn at_index(&self, k: usize) -> (f64, T) {
        (self.times.as_slice()[k], self.values.as_slice()[k])
    }

    pub fn first(&self) -> Option<(f64, T)> {
        (!self.is_empty()).then(|| self.at_index(0))
    }

    pub fn last(&self) -> Option<(f64, T)> {
        self.len().checked_sub(1).map(|k| self.at_index(k))
    }

    pub fn len(&self) -> usize {
        self.times.len()
    }

    pub fn is_empty(&self) -> bool {
        self.times.is_empty()
    }

    /// The samples at or before `t`, for another thread (see [`Store::prefix`]).
    pub fn until(&self, t: f64) -> Self {
        let n = self.count_until(t);
        Series { times: self.times.prefix(n), values: self.values.prefix(n) }
    }

    /// Hands back the resident pages of all but the last `keep` samples (see [`Store::release`]).
    pub fn release(&self, keep: usize) {
        self.times.release(keep);
        self.values.release(keep);
    }

    /// How many samples are at or before `t` (`partition_point` of the whole series; see
    /// [`count_until`]).
    fn count_until(&self, t: f64) -> usize {
        count_until(self.times.as_slice(), t)
    }

    /// The samples from `from` to `to` (s), each the mean of the samples within `half_s` of
    /// it, in memory. See [`QuadTrack::smoothed`] for why.
    fn smoothed(&self, half_s: f64, from: f64, to: f64) -> Result<Self, String> {
        let (times, values) = (self.times.as_slice(), self.values.as_slice());
        // From the sample before `from` to the one after `to`, so that reads there still see a pair.
        let (first, last) = (self.count_until(from).saturating_sub(1), (self.count_until(to) + 1).min(times.len()));
        let mut out = Series { times: Store::in_memory(last - first), values: Store::in_memory(last - first) };
        if first >= last {
            return Ok(out);
        }
        // At least two samples either side: with fewer, the mean still swings with the phase
        // (a 50 Hz position's lag settled 3 ms off alone, 1 ms off with one either side).
        let spacing = (times[last - 1] - times[first]) / (last - first).saturating_sub(1).max(1) as f64;
        let half_s = half_s.max(2.01 * spacing);
        let (mut lo, mut hi) = (self.count_until(times[first] - half_s).saturating_sub(1), first);
        for k in first..last {
            while times[lo] < times[k] - half_s {
                lo += 1;
            }
            while hi < times.len() && times[hi] <= times[k] + half_s {
                hi += 1;
            }
            out.push(times[k], values[k].mean_about(&values[lo..hi]))?;
        }
        Ok(out)
    }

    /// The times of the samples a read at `t` uses: the one at or before it, and the next
    /// (the same one at the series' last sample).
    pub(crate) fn around(&self, t: f64) -> Option<(f64, f64)> {
        let j = self.count_until(t);
        let a = self.times.as_slice().get(j.checked_sub(1)?)?;
        Some((*a, self.times.as_slice().get(j).copied().unwrap_or(*a)))
    }

    /// The value at `t` as `hold` reads it; None outside the series or across a hole.
    /// The last sample at or before `t`, however old.
    pub fn standing(&self, t: f64) -> Option<T> {
        self.count_until(t).checked_sub(1).map(|j| self.at_index(j).1)
    }

    fn read(&self, t: f64, hold: Hold) -> Option<T> {
        let j = self.count_until(t);
        if j == 0 {
            return None;
        }
        let a = self.at_index(j - 1);
        let Some(b) = (j < self.len()).then(|| self.at_index(j)) else { return (t - a.0 <= 1e-9).then_some(a.1) };
        if b.0 - a.0 > MAX_GAP_S {
            return None;
        }
        match hold {
            Hold::Zoh => Some(a.1),
            Hold::Linear => Some(a.1.mix(&b.1, (t - a.0) / (b.0 - a.0))),
            Hold::Interpolate => {
                let (tn, vn) = if t - a.0 <= b.0 - t { a } else { b };
                match (self.read(tn - RATE_SPAN_S, Hold::Linear), self.read(tn + RATE_SPAN_S, Hold::Linear)) {
                    (Some(early), Some(late)) => Some(vn.advance(&early, &late, (t - tn) / (2.0 * RATE_SPAN_S))),
                    // Within the rate's span of either end: the line between the two.
                    _ => Some(a.1.mix(&b.1, (t - a.0) / (b.0 - a.0))),
                }
            }
        }
    }
}

impl QuadTrack {
    /// The track kept in files in `dir` (see [`Series::in_files`]).
    pub fn in_files(dir: &Path, carry_on: bool) -> Result<Self, String> {
        Ok(QuadTrack {
            attitude: Series::in_files(dir, "attitude", carry_on)?,
            position: Series::in_files(dir, "position", carry_on)?,
            claims: Series::in_files(dir, "claims", carry_on)?,
        })
    }

    /// Adds an attitude (roll, pitch, yaw in rad) at `t`; out-of-order samples are dropped.
    /// An error is a file store that cannot grow (a full disk).
    pub fn push_attitude(&mut self, t: f64, rpy: [f64; 3]) -> Result<(), String> {
        self.attitude.push(t, UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]))
    }

    pub fn push_position(&mut self, t: f64, ned: [f64; 3]) -> Result<(), String> {
        self.position.push(t, Vector3::from(ned))
    }

    /// Adds what the drone claims of its uncertainty at `t`, if it claims anything and the
    /// claim is not the one standing.
    pub fn push_claim(&mut self, t: f64, sigma: [f64; 6]) -> Result<(), String> {
        let same = |last: &Claim| last.0.iter().zip(&sigma).all(|(a, b)| a == b || (a.is_nan() && b.is_nan()));
        if sigma.iter().all(|s| s.is_nan()) || self.claims.last().is_some_and(|(_, c)| same(&c)) {
            return Ok(());
        }
        self.claims.push(t, Claim(sigma))
    }

    /// The track up to `t` (s), for another thread. A live estimate reads
    /// this, cut at a time the track has passed, so that what it sees does not depend on how
    /// much more telemetry happened to arrive before it ran.
    pub fn until(&self, t: f64) -> Self {
        QuadTrack { attitude: self.attitude.until(t), position: self.position.until(t), claims: self.claims.until(t) }
    }

    /// Hands back the resident pages of all but the last `keep_s` seconds of the track.
    pub fn release(&self, keep_s: f64) {
        if let Some((t, _)) = self.attitude.last() {
            self.attitude.release(self.attitude.len() - self.attitude.count_until(t - keep_s));
        }
        if let Some((t, _)) = self.position.last() {
            self.position.release(self.position.len() - self.position.count_until(t - keep_s));
        }
    }

    /// T_launch_body at `t`.
    pub fn at(&self, t: f64, hold: Hold) -> Option<Isometry3<f64>> {
        self.at_streams(t, t, hold)
    }

    /// T_launch_body from the attitude at `t_attitude` and the position at `t_position`:
    /// each stream read at its own time, as each has its own latency.
    pub fn at_streams(&self, t_attitude: f64, t_position: f64, hold: Hold) -> Option<Isometry3<f64>> {
        let q = self.attitude.read(t_attitude, hold)?;
        let p = self.position.read(t_position, hold)?;
        Some(Isometry3::from_parts(Translation3::from(p), q))
    }

    /// The attitude and position from `from` to `to` (s), each sample the mean of those
    /// within `half_s` of it, and of at least two either side; no claims. For the clock's fit: a drone's estimate has noise
    /// from sample to sample, and the line between two noisy samples swings with it, so the
    /// cost of a clock offset rises and falls within each sample interval (the sum of the
    /// noise read between two samples is smallest half-way) by more than a gentle hover's
    /// motion changes it. On a swaying drone with 0.2° of white noise at 200 Hz the fit then
    /// settled 2–7 ms off at a σ of 0.3–3.7 ms; the mean over one frame period takes that
    /// out, and keeps what a camera at that rate can see.
    pub fn smoothed(&self, half_s: f64, from: f64, to: f64) -> Result<QuadTrack, String> {
        Ok(QuadTrack {
            attitude: self.attitude.smoothed(half_s, from, to)?,
            position: self.position.smoothed(half_s, from, to)?,
            claims: Series::default(),
        })
    }

    pub fn span(&self) -> Option<(f64, f64)> {
        let lo = self.attitude.first()?.0.max(self.position.first()?.0);
        let hi = self.attitude.last()?.0.min(self.position.last()?.0);
        (hi > lo).then_some((lo, hi))
    }
}

/// A camera pose: its time on the camera's clock, T_camera_board, the covariance of its
/// error in the study's terms (translation in the camera frame, m; board-frame rotation,
/// rad), and how the board moved about it.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct Observation {
    pub t_s: f64,
    pub camera_board: Isometry3<f64>,
    pub cov: Matrix6<f64>,
    pub motion: Motion,
}

/// Each of `obs` (time order) with the motion about it, from the others.
pub fn with_motion(obs: &mut [Observation]) {
    let poses: Vec<(f64, Isometry3<f64>)> = obs.iter().map(|o| (o.t_s, o.camera_board)).collect();
    for (i, o) in obs.iter_mut().enumerate() {
        o.motion = Motion::about(i, poses.len(), |j| poses[j]);
    }
}

impl Observation {
    /// A pose whose motion is not known (yet): still.
    pub fn still(t_s: f64, camera_board: Isometry3<f64>, cov: Matrix6<f64>) -> Observation {
        Observation {
            t_s,
            camera_board,
            cov,
            motion: Motion { before: camera_board, after: camera_board, t_before: t_s, t_after: t_s },
        }
    }
}

/// How the camera saw the board move about one of its poses: T_camera_board a little
/// before and after (about [`RATE_SPAN_S`] each way, or as near as there are poses).
///
/// Everything that needs the motion's rate (what an error in the clock does to a sample,
/// how much a held or interpolated sample misses) takes it from here, not from the drone's
/// estimate: the camera's poses are far steadier. Differenced over ±0.1 s, a drone's white
/// noise of 3° reads as a rate of some 20°/s, against the 2–11°/s a hover turns at, and a fit
/// that took its clock's sensitivity from it believed the clock ten times better known than
/// it was (σ 2 ms where the flights scattered by 30–50 ms).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct Motion {
    pub before: Isometry3<f64>,
    pub after: Isometry3<f64>,
    pub t_before: f64,
    pub t_after: f64,
}

impl Motion {
    /// The motion about pose `i` of `n` poses in time order, `pose(j)` giving pose j's time
    /// and T_camera_board: the poses nearest [`RATE_SPAN_S`] either side of it, within
    /// twice that (else the pose itself on that side).
    pub fn about(i: usize, n: usize, pose: impl Fn(usize) -> (f64, Isometry3<f64>)) -> Motion {
        let (t, here) = pose(i);
        let find = |step: isize| {
            let (mut j, mut best) = (i as isize, (t, here));
            while (0..n as isize).contains(&(j + step)) {
                j += step;
                let (tj, pj) = pose(j as usize);
                if (tj - t).abs() > 2.0 * RATE_SPAN_S {
                    break;
                }
                best = (tj, pj);
                if (tj - t).abs() >= RATE_SPAN_S {
                    break;
                }
            }
            best
        };
        let ((t_before, before), (t_after, after)) = (find(-1), find(1));
        Motion { before, after, t_before, t_after }
    }

    /// The body pose T_launch_camera·T_camera_board·mount⁻¹ as six numbers (m, deg) at the
    /// three times, and its rate and curvature per dimension (per s, per s²; zero where the
    /// poses on a side are missing).
    pub(crate) fn rates(
        &self,
        now: &Isometry3<f64>,
        t: f64,
        lc: &Isometry3<f64>,
        mount: &Isometry3<f64>,
    ) -> ([f64; 6], [f64; 6]) {
        let body = |cb: &Isometry3<f64>| six(&(lc * cb * mount.inverse()));
        let (b, n, a) = (body(&self.before), body(now), body(&self.after));
        let span = self.t_after - self.t_before;
        if span <= 0.0 {
            return ([0.0; 6], [0.0; 6]);
        }
        let rate = difference(&a, &b).map(|v| v / span);
        let (left, right) = (t - self.t_before, self.t_after - t);
        let curve = if left > 0.0 && right > 0.0 {
            let (dl, dr) = (difference(&n, &b), difference(&a, &n));
            std::array::from_fn(|k| 2.0 * (dr[k] / right - dl[k] / left) / span)
        } else {
            [0.0; 6]
        };
        (rate, curve)
    }

    /// The board's velocity in the camera frame (m/s) and its angular velocity in its own
    /// frame (rad/s), the rotation on the right as the fit's residuals turn it.
    pub fn board_rates(&self) -> Option<(Vector3<f64>, Vector3<f64>)> {
        let span = self.t_after - self.t_before;
        (span > 0.0).then(|| {
            (
                (self.after.translation.vector - self.before.translation.vector) / span,
                (self.before.rotation.inverse() * self.after.rotation).scaled_axis() / span,
            )
        })
    }
}

/// How many of the times `s` (in order) are at or before `t`: `s.partition_point(|x| *x <= t)`.
///
/// Telemetry comes at a steady rate, and a clock fit's camera windows are spread evenly, so
/// the sample at `t` is near `t`'s share of the span: the search starts there and gallops
/// out to the pair around `t`. A binary search of an hour's track (tens of MB) misses the
/// cache at nearly every step, and a re-estimate's lookups jump across the whole flight, so
/// its time grew with the flight; this touches a few cache lines whatever the length, and
/// holes cost log(hole) steps.
pub(crate) fn count_until(s: &[f64], t: f64) -> usize {
    let n = s.len();
    match (s.first(), s.last()) {
        (Some(a), _) if t < *a => return 0,
        (_, Some(b)) if t >= *b => return n,
        (None, _) | (_, None) => return 0,
        _ => {}
    }
    // Here s[0] <= t < s[n - 1]; find lo < hi with s[lo] <= t < s[hi].
    let share = (t - s[0]) / (s[n - 1] - s[0]);
    let guess = ((share * (n - 1) as f64) as usize).min(n - 2);
    let (mut lo, mut hi, mut step) = (guess, guess + 1, 1);
    if s[lo] > t {
        hi = lo;
        while s[lo] > t {
            hi = lo;
            lo = lo.saturating_sub(step);
            step *= 2;
        }
    } else {
        while hi < n && s[hi] <= t {
            lo = hi;
            hi = (hi + step).min(n);
            step *= 2;
        }
    }
    lo + s[lo..hi].partition_point(|x| *x <= t)
}

/// One pose minus another as six numbers (m, deg), angles wrapped to ±180°: the drone's minus
/// the camera's, or a pose's change over time.
pub fn difference(d: &[f64; 6], c: &[f64; 6]) -> [f64; 6] {
    std::array::from_fn(|i| if i < 3 { d[i] - c[i] } else { wrap_deg(d[i] - c[i]) })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The galloping search finds what a binary search over the whole series finds, at the
    /// samples, between them, before and after, across holes and where the rate changes.
    #[test]
    fn a_series_is_searched_as_a_whole_one_would_be() {
        let mut series = Series::default();
        // 200 Hz with jitter, a 1.2 s hole after sample 300, then 50 Hz from sample 700.
        let times: Vec<f64> = (0..1000)
            .map(|k| match k {
                0..300 => k as f64 * 0.005 + if k % 7 == 0 { 0.001 } else { 0.0 },
                300..700 => 1.2 + k as f64 * 0.005,
                _ => 4.7 + (k - 700) as f64 * 0.02,
            })
            .collect();
        for &t in &times {
            series.push(t, t).unwrap();
            series.push(t - 1.0, 0.0).unwrap();
        }
        assert_eq!(series.len(), 1000);
        for k in -20..11000 {
            let t = k as f64 * 0.001;
            assert_eq!(series.count_until(t), times.partition_point(|s| *s <= t), "t {t}");
        }
        assert_eq!(series.read(0.3201, Hold::Zoh), Some(0.32));
    }

    /// The smoothed track for the clock's fit: a drone moving and turning at a steady rate
    /// is read as before (a centred mean shifts nothing in time), and white noise on it
    /// falls by the root of the samples averaged: 7 attitudes at 200 Hz within a 30 fps frame
    /// period, and 5 positions at 50 Hz (two either side at least).
    #[test]
    fn smoothing_shifts_nothing_and_averages_the_noise() {
        let (mut steady, mut noisy) = (QuadTrack::default(), QuadTrack::default());
        let mut rng = crate::maths::rng::Rng::new(3, 0);
        for k in 0..2000 {
            let t = k as f64 / 200.0;
            let rpy = [0.1 * t, -0.05 * t, 0.3 * t];
            steady.push_attitude(t, rpy).unwrap();
            noisy.push_attitude(t, [0.01 * rng.normal(), 0.0, 0.0]).unwrap();
            if k % 4 == 0 {
                steady.push_position(t, [0.2 * t, 0.1, -0.3 * t]).unwrap();
                noisy.push_position(t, [0.01 * rng.normal(), 0.0, 0.0]).unwrap();
            }
        }
        let half = 0.5 / 30.0;
        let smooth = steady.smoothed(half, 1.0, 9.0).unwrap();
        for t in [1.0, 2.0123, 5.55, 8.999] {
            let (a, b) = (steady.at(t, Hold::Linear).unwrap(), smooth.at(t, Hold::Linear).unwrap());
            assert!((a.translation.vector - b.translation.vector).norm() < 1e-12, "t {t}");
            // Steady Euler rates do not turn about one axis: the mean of a curved path lies
            // inside it, by (rate·window)² terms, 2e-6 rad here.
            assert!(a.rotation.angle_to(&b.rotation) < 1e-5, "t {t}: {}", a.rotation.angle_to(&b.rotation));
        }
        assert!(smooth.at(0.9, Hold::Linear).is_none() && smooth.at(9.1, Hold::Linear).is_none());
        let smooth = noisy.smoothed(half, 1.0, 9.0).unwrap();
        let sigma = |s: &Series<UnitQuaternion<f64>>| {
            let v: Vec<f64> = s.values.as_slice().iter().map(|q| q.euler_angles().0).collect();
            (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt()
        };
        let ratio = sigma(&smooth.attitude) / sigma(&noisy.attitude);
        assert!((ratio * 7f64.sqrt() - 1.0).abs() < 0.1, "attitude noise ×{ratio:.3}, not 1/√7");
        let sigma = |s: &Series<Vector3<f64>>| {
            let v: Vec<f64> = s.values.as_slice().iter().map(|p| p.x).collect();
            (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt()
        };
        let ratio = sigma(&smooth.position) / sigma(&noisy.position);
        assert!((ratio * 5f64.sqrt() - 1.0).abs() < 0.15, "position noise ×{ratio:.3}, not 1/√5");
    }
}
