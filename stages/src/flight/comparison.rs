//! The drone's pose estimate against the camera's (seed Chapter 5), as plain numerics the
//! `compare` stage runs live and `posewatch compare` runs offline.
//!
//! - [`QuadTrack`]: the drone's attitude and position as they arrived (separately, at their
//!   own rates), read at any time by zero-order hold (the seed) or interpolation.
//! - [`estimate`]: the constant unknowns, the camera's pose in the launch frame and the
//!   camera clock's offset, by closed form at several starting offsets, each refined by
//!   Levenberg–Marquardt; the lowest cost wins (the seed used BFGS from one start).
//! - [`deviation`]: per sample, the drone's estimate minus the camera-derived body pose, in
//!   the launch frame, and whether it lies inside the camera's error band; the band's
//!   covariance carried from the board frame by first-order propagation ([`propagate`]).
//! - [`Running`]: mean and σ per dimension as samples arrive (Welford), without storage.
//! - [`verdict`]: the drone's own σ with the camera's share removed, its 95 % interval
//!   allowing for the autocorrelation of the drone's error, and which system is the more
//!   accurate.

use std::path::Path;

use bytemuck::{Pod, Zeroable};
use nalgebra::{DMatrix, DVector, Isometry3, Matrix3, Matrix6, SMatrix, Translation3, UnitQuaternion, Vector3};

use crate::flight::store::Store;
use crate::flight::verdict::positive_autocorrelations;

use crate::maths::geometry::{six, wrap_deg};
use crate::maths::least_squares::{jacobian, minimize, Problem};
use crate::maths::resample::quaternion_mean;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Hold {
    /// The latest sample at or before the time (the seed's zero-order hold).
    Zoh,
    /// Linear in position, SLERP in attitude, between the samples around the time.
    Interpolate,
}

impl Hold {
    pub fn parse(s: &str) -> Result<Hold, String> {
        match s {
            "zoh" => Ok(Hold::Zoh),
            "interpolate" => Ok(Hold::Interpolate),
            other => Err(format!("hold `{other}`: expected zoh or interpolate")),
        }
    }
}

/// Samples further apart than this are a hole in the telemetry, not something to bridge.
pub const MAX_GAP_S: f64 = 0.5;

/// The drone's estimate: attitude and position series, each sorted by time (seconds).
#[derive(Debug, Default)]
pub struct QuadTrack {
    pub attitude: Series<UnitQuaternion<f64>>,
    pub position: Series<Vector3<f64>>,
}

/// A series of samples in increasing time (the drone's attitudes, or its positions), looked
/// up by time (see [`Series::count_until`] for how, and why). The times and the values are
/// kept apart, so that a search reads only times: 8 bytes a sample.
#[derive(Debug)]
pub struct Series<T: Pod> {
    times: Store<f64>,
    values: Store<T>,
}

impl<T: Pod> Default for Series<T> {
    fn default() -> Self {
        Series { times: Store::default(), values: Store::default() }
    }
}

impl<T: Pod> Series<T> {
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

    /// The samples as they are now, for another thread (see [`Store::snapshot`]).
    pub fn snapshot(&self) -> Self {
        Series { times: self.times.snapshot(), values: self.values.snapshot() }
    }

    /// Hands back the resident pages of all but the last `keep` samples (see [`Store::release`]).
    pub fn release(&self, keep: usize) {
        self.times.release(keep);
        self.values.release(keep);
    }

    /// How many samples are at or before `t` (`partition_point` of the whole series).
    ///
    /// Telemetry comes at a steady rate, so the sample at `t` is near `t`'s share of the
    /// series' span: the search starts there and gallops out to the pair around `t`. A binary
    /// search of an hour's track (tens of MB) misses the cache at nearly every step, and a
    /// re-estimate's lookups jump across the whole flight, so its time grew with the flight;
    /// this touches a few cache lines whatever the length, and holes cost log(hole) steps.
    fn count_until(&self, t: f64) -> usize {
        let s = self.times.as_slice();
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

    /// The value at `t`: held or interpolated; None outside the series or across a hole.
    fn read(&self, t: f64, hold: Hold, mix: impl Fn(&T, &T, f64) -> T) -> Option<T> {
        let j = self.count_until(t);
        if j == 0 {
            return None;
        }
        let a = self.at_index(j - 1);
        match (hold, (j < self.len()).then(|| self.at_index(j))) {
            (_, None) => (t - a.0 <= 1e-9).then_some(a.1),
            (Hold::Zoh, Some(b)) => (b.0 - a.0 <= MAX_GAP_S).then_some(a.1),
            (Hold::Interpolate, Some(b)) => (b.0 - a.0 <= MAX_GAP_S).then(|| mix(&a.1, &b.1, (t - a.0) / (b.0 - a.0))),
        }
    }
}

impl QuadTrack {
    /// The track kept in files in `dir` (see [`Series::in_files`]).
    pub fn in_files(dir: &Path, carry_on: bool) -> Result<Self, String> {
        Ok(QuadTrack { attitude: Series::in_files(dir, "attitude", carry_on)?, position: Series::in_files(dir, "position", carry_on)? })
    }

    /// Adds an attitude (roll, pitch, yaw in rad) at `t`; out-of-order samples are dropped.
    /// An error is a file store that cannot grow (a full disk).
    pub fn push_attitude(&mut self, t: f64, rpy: [f64; 3]) -> Result<(), String> {
        self.attitude.push(t, UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]))
    }

    pub fn push_position(&mut self, t: f64, ned: [f64; 3]) -> Result<(), String> {
        self.position.push(t, Vector3::from(ned))
    }

    /// The track as it is now, for another thread.
    pub fn snapshot(&self) -> Self {
        QuadTrack { attitude: self.attitude.snapshot(), position: self.position.snapshot() }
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
        let q = self.attitude.read(t, hold, |a, b, f| a.slerp(b, f))?;
        let p = self.position.read(t, hold, |a, b, f| a + (b - a) * f)?;
        Some(Isometry3::from_parts(Translation3::from(p), q))
    }

    pub fn span(&self) -> Option<(f64, f64)> {
        let lo = self.attitude.first()?.0.max(self.position.first()?.0);
        let hi = self.attitude.last()?.0.min(self.position.last()?.0);
        (hi > lo).then_some((lo, hi))
    }
}

/// A camera pose: its time on the camera's clock, T_camera_board, and the covariance of its
/// error in the study's terms (translation in the camera frame, m; board-frame rotation, rad).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct Observation {
    pub t_s: f64,
    pub camera_board: Isometry3<f64>,
    pub cov: Matrix6<f64>,
}

/// The camera's error covariance from the model's σ (m, deg) and the correlations of the
/// pose's own covariance (`pose_cov`, row-major, m and rad): D·C·D. Without usable
/// correlations (a zero diagonal), the dimensions are taken as independent.
pub fn error_cov(sigma: &[f64; 6], pose_cov: &[f64; 36]) -> Matrix6<f64> {
    let c = Matrix6::from_row_slice(pose_cov);
    let s: [f64; 6] = std::array::from_fn(|k| if k < 3 { sigma[k] } else { sigma[k].to_radians() });
    Matrix6::from_fn(|a, b| {
        let (va, vb) = (c[(a, a)], c[(b, b)]);
        let corr = if a == b { 1.0 } else if va > 0.0 && vb > 0.0 { (c[(a, b)] / (va * vb).sqrt()).clamp(-1.0, 1.0) } else { 0.0 };
        s[a] * s[b] * corr
    })
}

/// The constant unknowns of a flight.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Offset {
    /// T_launch_camera.
    pub launch_camera: Isometry3<f64>,
    /// Drone clock = camera clock + this.
    pub time_offset_s: f64,
    /// RMS of the board's position (m) and attitude (deg) disagreement at the solution.
    pub rms_m: f64,
    pub rms_deg: f64,
    pub pairs: usize,
    /// How well the seven are known: the covariance of T_launch_camera's rotation (rad, on
    /// the right) and translation (m) and of the clock offset (s), in that order ([`Unknowns`]);
    /// with a held clock, the offset's row and column are zero.
    pub cov: Unknowns,
}

/// The covariance of a flight's constant unknowns ([`Offset::cov`]).
pub type Unknowns = SMatrix<f64, 7, 7>;

/// Residual scales: a board position disagreement of 5 cm weighs as much as one of 2°,
/// about the drone's own σ ratio (seed: 150 mm against 2–3°).
const SCALE_M: f64 = 0.05;
const SCALE_RAD: f64 = 0.035;

struct Fit<'a> {
    obs: Vec<Observation>,
    quad: &'a QuadTrack,
    mount: &'a Isometry3<f64>,
    base: Isometry3<f64>,
    base_dt: f64,
    /// The clock offset is known (one clock stamped both): six unknowns, not seven.
    hold_clock: bool,
}

impl Fit<'_> {
    fn current(&self, d: &[f64]) -> (Isometry3<f64>, f64) {
        (displaced(&self.base, d), self.base_dt + d.get(6).copied().unwrap_or(0.0))
    }

}

/// T_launch_camera moved as the fit moves it: turned on the right by the rotation vector
/// d[0..3], shifted by d[3..6].
fn displaced(base: &Isometry3<f64>, d: &[f64]) -> Isometry3<f64> {
    let r = base.rotation * UnitQuaternion::from_scaled_axis(Vector3::new(d[0], d[1], d[2]));
    Isometry3::from_parts(Translation3::from(base.translation.vector + Vector3::new(d[3], d[4], d[5])), r)
}

/// Central-difference steps: 1e-6 rad, 1e-6 m, 1e-4 s (telemetry at 50–200 Hz is linear
/// between samples; a step far below their spacing sees the local slope).
const STEP: [f64; 7] = [1e-6, 1e-6, 1e-6, 1e-6, 1e-6, 1e-6, 1e-4];

/// The displacement: rotation vector (turned on the right), translation, clock offset.
impl Problem for Fit<'_> {
    fn steps(&self) -> &[f64] {
        if self.hold_clock { &STEP[..6] } else { &STEP }
    }

    /// Six residuals per observation; observations without telemetry at their time give
    /// zeros (the set is fixed when the fit starts, so they are rare and at the ends).
    fn residuals(&self, d: &[f64], r: &mut Vec<f64>) {
        let (lc, dt) = self.current(d);
        r.clear();
        for o in &self.obs {
            let Some(lb) = self.quad.at(o.t_s + dt, Hold::Interpolate) else {
                r.extend_from_slice(&[0.0; 6]);
                continue;
            };
            let cam = lc * o.camera_board;
            let drone = lb * self.mount;
            let dp = (cam.translation.vector - drone.translation.vector) / SCALE_M;
            let dr = (drone.rotation.inverse() * cam.rotation).scaled_axis() / SCALE_RAD;
            r.extend_from_slice(&[dp.x, dp.y, dp.z, dr.x, dr.y, dr.z]);
        }
    }
}

/// T_launch_camera in closed form at a given clock offset: the rotation is the quaternion
/// mean of T_launch_body·mount·T_camera_board⁻¹ over the pairs, the translation the mean that
/// rotation leaves. None if no observation has telemetry at its time.
pub fn closed_form(obs: &[Observation], quad: &QuadTrack, mount: &Isometry3<f64>, dt: f64) -> Option<Isometry3<f64>> {
    let cands: Vec<(Isometry3<f64>, &Observation)> = obs.iter().filter_map(|o| Some((quad.at(o.t_s + dt, Hold::Interpolate)? * mount, o))).collect();
    if cands.is_empty() {
        return None;
    }
    let q = quaternion_mean(&cands.iter().map(|(lb, o)| lb.rotation * o.camera_board.rotation.inverse()).collect::<Vec<_>>())?;
    let t = cands.iter().map(|(lb, o)| lb.translation.vector - q * o.camera_board.translation.vector).sum::<Vector3<f64>>() / cands.len() as f64;
    Some(Isometry3::from_parts(Translation3::from(t), q))
}

/// The offset that best explains the pairs, from each of `starts` (clock offsets, s). With
/// `hold_clock` the clock offset stays at each start and only the camera's pose is fitted.
pub fn estimate(obs: &[Observation], quad: &QuadTrack, mount: &Isometry3<f64>, starts: &[f64], hold_clock: bool) -> Result<Offset, String> {
    if obs.len() < 10 {
        return Err(format!("{} camera poses: too few to estimate the camera's pose in the launch frame (need 10)", obs.len()));
    }
    // The lowest cost, and the fit and displacement that gave it.
    let mut best: Option<(f64, Fit, Vec<f64>)> = None;
    for &start in starts {
        let used: Vec<Observation> = obs.iter().filter(|o| quad.at(o.t_s + start, Hold::Interpolate).is_some()).copied().collect();
        if used.len() < 10 {
            continue;
        }
        let Some(base) = closed_form(&used, quad, mount, start) else { continue };
        let fit = Fit { obs: used, quad, mount, base, base_dt: start, hold_clock };
        let Ok((d, objective, _)) = minimize(&fit, 100) else { continue };
        let cost = objective / fit.obs.len() as f64;
        if best.as_ref().is_none_or(|b| cost < b.0) {
            best = Some((cost, fit, d));
        }
    }
    let (_, fit, d) = best.ok_or("no camera pose has telemetry at its time, at any clock offset tried: do the video and the log overlap?")?;
    let ((launch_camera, time_offset_s), cov) = (fit.current(&d), fit_covariance(&fit, &d));
    let (mut se_m, mut se_r, mut n) = (0.0, 0.0, 0usize);
    for o in obs {
        if let Some(lb) = quad.at(o.t_s + time_offset_s, Hold::Interpolate) {
            let (cam, drone) = (launch_camera * o.camera_board, lb * mount);
            se_m += (cam.translation.vector - drone.translation.vector).norm_squared();
            se_r += (drone.rotation.inverse() * cam.rotation).angle().powi(2);
            n += 1;
        }
    }
    let n_f = n.max(1) as f64;
    Ok(Offset { launch_camera, time_offset_s, rms_m: (se_m / n_f).sqrt(), rms_deg: (se_r / n_f).sqrt().to_degrees(), pairs: n, cov })
}

/// The covariance of the fit's unknowns at its solution `d`. What is left between the drone
/// and the camera is mostly the drone's own error, of unknown size and far from white (an
/// EKF's bias wanders for seconds), so the usual (JᵀJ)⁻¹·σ² would be wrong twice. This is
/// the sandwich A⁻¹·B·A⁻¹, A = JᵀJ, with B the spread of Jᵀr summed over blocks of
/// neighbouring samples, each block as long as the residuals stay correlated: right for
/// any size and weighting of the residuals, and for their correlation within a block.
/// Calibrated where the residuals are the camera's white noise; where the drone's error
/// wanders for seconds, right to a factor 2 or so (`the_offsets_know_their_own_error`).
fn fit_covariance(fit: &Fit, d: &[f64]) -> Unknowns {
    let j = jacobian(&AtMotionsRate(fit), d);
    let mut r = Vec::new();
    fit.residuals(d, &mut r);
    let (n, p) = (fit.obs.len(), j.ncols());
    let Some(a_inv) = (j.transpose() * &j).try_inverse() else { return Unknowns::zeros() };
    let block = correlated_for(&r, n).clamp(1, (n / MIN_BLOCKS).max(1));
    let (mut b, mut blocks) = (DMatrix::<f64>::zeros(p, p), 0usize);
    for first in (0..n).step_by(block) {
        let rows = 6 * (block.min(n - first));
        let g = j.rows(6 * first, rows).transpose() * DVector::from_column_slice(&r[6 * first..6 * first + rows]);
        b += &g * g.transpose();
        blocks += 1;
    }
    if blocks < 2 {
        return Unknowns::zeros();
    }
    // The usual small-sample correction of a sandwich over blocks.
    let cov = &a_inv * b * &a_inv * (blocks as f64 / (blocks - 1) as f64);
    Unknowns::from_fn(|a, c| if a < p && c < p { cov[(a, c)] } else { 0.0 })
}

/// The fit, its clock offset differenced over ±[`RATE_SPAN_S`]: what an error in the offset
/// does is move the deviation by the motion's rate. The fit's own step sees the slope
/// between two telemetry samples, mostly the drone's noise, and a covariance from it would
/// claim the offset known several times better than it is (measured: 3×, in
/// `the_offsets_know_their_own_error`).
struct AtMotionsRate<'a>(&'a Fit<'a>);

const COVARIANCE_STEP: [f64; 7] = [STEP[0], STEP[1], STEP[2], STEP[3], STEP[4], STEP[5], RATE_SPAN_S];

impl Problem for AtMotionsRate<'_> {
    fn steps(&self) -> &[f64] {
        &COVARIANCE_STEP[..self.0.steps().len()]
    }

    fn residuals(&self, d: &[f64], r: &mut Vec<f64>) {
        self.0.residuals(d, r)
    }
}

/// At least this many blocks: B is a sum of as many outer products, and with fewer its
/// own error grows past a third.
const MIN_BLOCKS: usize = 10;

/// How many samples the residuals (six per sample) stay correlated over: the first lag at
/// which the autocorrelation of every one of the six has fallen to zero or below.
fn correlated_for(r: &[f64], n: usize) -> usize {
    (0..6)
        .map(|k| {
            let x: Vec<f64> = (0..n).map(|i| r[6 * i + k]).collect();
            1 + positive_autocorrelations(&x).count()
        })
        .max()
        .unwrap_or(1)
}

/// One synchronised sample: the drone's estimate, the camera-derived body pose, their
/// difference (x, y, z in m; roll, pitch, yaw in deg; launch frame) and the band.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Deviation {
    pub drone: [f64; 6],
    pub camera: [f64; 6],
    pub deviation: [f64; 6],
    /// Half-widths of the camera's error band and its σ, carried into the launch frame.
    pub band: [f64; 6],
    pub sigma: [f64; 6],
    pub inside: [bool; 6],
}

/// The Jacobian of the Euler angles (roll, pitch, yaw; R = Rz·Ry·Rx) with respect to a
/// rotation φ on the right, R' = R·exp(φ): the body rates to Euler rates.
fn euler_jacobian(rpy: [f64; 3]) -> Matrix3<f64> {
    let (sr, cr) = rpy[0].sin_cos();
    let (cp, tp) = (rpy[1].cos(), rpy[1].tan());
    Matrix3::new(1.0, sr * tp, cr * tp, 0.0, cr, -sr, 0.0, sr / cp, cr / cp)
}

/// The covariance of the camera-derived body pose T_launch_camera · T_camera_board ·
/// mount⁻¹, as six numbers (x, y, z in m; Euler angles in rad), from the covariance `cov` of
/// the camera's error (translation in the camera frame; rotation on the right, in the board
/// frame), to first order: the board's rotation error moves the body's origin through the
/// mount's lever arm, and turns the body by the mount's rotation of it.
pub fn propagate(cov: &Matrix6<f64>, camera_board: &Isometry3<f64>, launch_camera: &Isometry3<f64>, mount: &Isometry3<f64>) -> Matrix6<f64> {
    let r_lc = launch_camera.rotation.to_rotation_matrix().into_inner();
    let r_cb = camera_board.rotation.to_rotation_matrix().into_inner();
    let r_m = mount.rotation.to_rotation_matrix().into_inner();
    // The body's origin in board coordinates: the lever arm.
    let u = -(r_m.transpose() * mount.translation.vector);
    let body = launch_camera * camera_board * mount.inverse();
    let rpy = crate::maths::geometry::euler_from_matrix(body.rotation.to_rotation_matrix().matrix());
    let mut j = Matrix6::zeros();
    j.fixed_view_mut::<3, 3>(0, 0).copy_from(&r_lc);
    j.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-r_lc * r_cb * u.cross_matrix()));
    j.fixed_view_mut::<3, 3>(3, 3).copy_from(&(euler_jacobian(rpy) * r_m));
    j * cov * j.transpose()
}

/// The deviation of one camera pose, with its band of ±`k`σ, or None without telemetry at
/// its time. The band holds the camera's own error and what the offsets' uncertainty adds to it: an
/// error δt in the clock offset moves the drone's pose by its rate·δt, and one in
/// T_launch_camera moves the camera-derived pose. A perfect drone deviates by both.
pub fn deviation(o: &Observation, k: f64, offset: &Offset, quad: &QuadTrack, mount: &Isometry3<f64>, hold: Hold) -> Option<Deviation> {
    let (d, c) = poses_at(o, &offset.launch_camera, offset.time_offset_s, quad, mount, hold)?;
    let deviation = difference(&d, &c);
    let s = sensitivity(o, offset, quad, mount);
    let cov = propagate(&o.cov, &o.camera_board, &offset.launch_camera, mount) + s * offset.cov * s.transpose();
    let sigma: [f64; 6] = std::array::from_fn(|i| cov[(i, i)].max(0.0).sqrt() * if i < 3 { 1.0 } else { 1f64.to_degrees() });
    let band = sigma.map(|s| s * k);
    Some(Deviation { drone: d, camera: c, deviation, band, sigma, inside: std::array::from_fn(|i| deviation[i].abs() <= band[i]) })
}

/// The drone's estimate and the camera-derived body pose of one sample, as six numbers each,
/// under the offsets `launch_camera` and `dt`.
fn poses_at(o: &Observation, launch_camera: &Isometry3<f64>, dt: f64, quad: &QuadTrack, mount: &Isometry3<f64>, hold: Hold) -> Option<([f64; 6], [f64; 6])> {
    let drone = quad.at(o.t_s + dt, hold)?;
    Some((six(&drone), six(&(launch_camera * o.camera_board * mount.inverse()))))
}

/// The drone's minus the camera's, angles wrapped to ±180°.
fn difference(d: &[f64; 6], c: &[f64; 6]) -> [f64; 6] {
    std::array::from_fn(|i| if i < 3 { d[i] - c[i] } else { wrap_deg(d[i] - c[i]) })
}

/// The drone's rate is taken over this much either side (s): the offset's error moves the
/// deviation by the motion's rate, which neighbouring telemetry samples, a few ms apart,
/// bury in their own noise.
const RATE_SPAN_S: f64 = 0.1;

/// ∂deviation/∂(the seven unknowns, as [`Offset::cov`] has them) at this sample, the angles in
/// rad: numerically, T_launch_camera turned and moved as the fit moves it, the clock by the
/// drone's rate over ±[`RATE_SPAN_S`].
fn sensitivity(o: &Observation, offset: &Offset, quad: &QuadTrack, mount: &Isometry3<f64>) -> SMatrix<f64, 6, 7> {
    let mut s = SMatrix::<f64, 6, 7>::zeros();
    let lc = offset.launch_camera;
    let camera = |lc: &Isometry3<f64>| six(&(lc * o.camera_board * mount.inverse()));
    for p in 0..6 {
        let h = STEP[p];
        let moved = |sign: f64| {
            let mut v = [0.0; 6];
            v[p] = sign * h;
            camera(&displaced(&lc, &v))
        };
        // The deviation is the drone's minus the camera's.
        let dc = difference(&moved(-1.0), &moved(1.0));
        s.column_mut(p).copy_from_slice(&dc.map(|x| x / (2.0 * h)));
    }
    let drone = |dt: f64| quad.at(o.t_s + offset.time_offset_s + dt, Hold::Interpolate).map(|p| six(&p));
    if let (Some(later), Some(earlier)) = (drone(RATE_SPAN_S), drone(-RATE_SPAN_S)) {
        let dd = difference(&later, &earlier);
        s.column_mut(6).copy_from_slice(&dd.map(|x| x / (2.0 * RATE_SPAN_S)));
    }
    // Angles from degrees to radians, as the camera's covariance has them.
    for row in 3..6 {
        s.row_mut(row).iter_mut().for_each(|x| *x = x.to_radians());
    }
    s
}

/// Mean, σ and the share inside the band per dimension, updated sample by sample.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Running {
    pub n: u64,
    pub mean: [f64; 6],
    m2: [f64; 6],
    inside: [u64; 6],
    var_sum: [f64; 6],
}

impl Running {
    pub fn add(&mut self, d: &Deviation) {
        self.n += 1;
        for k in 0..6 {
            let delta = d.deviation[k] - self.mean[k];
            self.mean[k] += delta / self.n as f64;
            self.m2[k] += delta * (d.deviation[k] - self.mean[k]);
            self.inside[k] += d.inside[k] as u64;
            self.var_sum[k] += d.sigma[k] * d.sigma[k];
        }
    }

    pub fn std(&self) -> [f64; 6] {
        std::array::from_fn(|k| if self.n > 1 { (self.m2[k] / (self.n - 1) as f64).sqrt() } else { 0.0 })
    }

    /// The RMS of the camera's per-sample σ, per dimension: the σ whose square the camera
    /// adds, on average, to the deviation's variance.
    pub fn camera_sigma(&self) -> [f64; 6] {
        std::array::from_fn(|k| if self.n > 0 { (self.var_sum[k] / self.n as f64).sqrt() } else { 0.0 })
    }

    pub fn inside_fraction(&self) -> [f64; 6] {
        std::array::from_fn(|k| if self.n > 0 { self.inside[k] as f64 / self.n as f64 } else { 0.0 })
    }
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
        assert_eq!(series.read(0.3201, Hold::Zoh, |a, _, _| *a), Some(0.32));
    }
    use crate::flight::frames::body_pose;
    use crate::maths::geometry::pose;

    /// A drone swaying as [`crate::synthetic::quad_sim::truth`], seen exactly by a camera whose clock runs
    /// 0.08 s behind: from starts 0.3 s either side the estimate finds the camera to 1e-6 m
    /// and the clock to 1e-5 s, and every deviation is zero.
    #[test]
    fn recovers_the_offset_of_exact_data() {
        let launch_camera = pose([1.5, 0.3, -0.15], [181.0, 1.0, 22.5]);
        let mount = pose([-0.15, 0.2, 0.08], [180.0, 0.0, 0.0]);
        let lag = 0.08;
        let mut quad = QuadTrack::default();
        for k in 0..200 * 40 {
            let t = k as f64 / 200.0;
            let (ned, rpy) = crate::synthetic::quad_sim::truth(t);
            quad.push_attitude(t, rpy).unwrap();
            if k % 4 == 0 {
                quad.push_position(t, ned).unwrap();
            }
        }
        let obs: Vec<Observation> = (0..900)
            .map(|i| {
                let t_cam = i as f64 / 30.0 + 1.0;
                let (ned, rpy) = crate::synthetic::quad_sim::truth(t_cam + lag);
                Observation { t_s: t_cam, camera_board: launch_camera.inverse() * body_pose(ned, rpy) * mount, cov: Matrix6::from_diagonal_element(1e-8) }
            })
            .collect();
        let o = estimate(&obs, &quad, &mount, &[-0.3, 0.0, 0.3], false).unwrap();
        let d = o.launch_camera.inverse() * launch_camera;
        assert!(d.translation.vector.norm() < 1e-6 && d.rotation.angle() < 1e-6, "{d:?}");
        assert!((o.time_offset_s - lag).abs() < 1e-5, "{}", o.time_offset_s);
        let mut run = Running::default();
        for ob in &obs {
            let dev = deviation(ob, 2.0, &o, &quad, &mount, Hold::Interpolate).unwrap();
            run.add(&dev);
        }
        assert!(run.std().iter().all(|s| *s < 1e-4), "{:?}", run.std());
        assert_eq!(run.inside_fraction(), [1.0; 6]);
        // With the clock held at the truth, the camera's pose alone is fitted, as well.
        let held = estimate(&obs, &quad, &mount, &[lag], true).unwrap();
        assert_eq!(held.time_offset_s, lag);
        assert!((held.launch_camera.inverse() * launch_camera).translation.vector.norm() < 1e-6);
    }

    /// The offsets' covariance against their errors over 40 flights of the swaying drone, each
    /// with its own noise: each of the seven unknowns' RMS error against the truth over its RMS
    /// predicted σ.
    /// - White noise on the camera (2 mm, 0.1°), a perfect drone: within a factor 1.5
    ///   (measured 0.89–1.16). 40 flights know an RMS to ±11 % (1σ).
    /// - The drone's estimate wandering as well (a drift of 1 s correlation time, 20 mm and
    ///   0.5°): within a factor 2.5. Measured: the camera's pose understated 1.3–1.8×, the
    ///   clock overstated 2.2×. Thirty seconds hold some fifteen independent stretches of such
    ///   a drift, and the sums over blocks of residuals that the fit has already centred
    ///   understate it; here the drone's own error is far above what the offsets add.
    #[test]
    fn the_offsets_know_their_own_error() {
        let launch_camera = pose([1.5, 0.3, -0.15], [181.0, 1.0, 22.5]);
        let mount = pose([-0.15, 0.2, 0.08], [180.0, 0.0, 0.0]);
        let lag = 0.08;
        for (case, drift_m, drift_deg, within) in [("white", 0.0, 0.0, 1.5), ("wandering", 0.02, 0.5, 2.5)] {
            let (mut err2, mut var) = ([0.0f64; 7], [0.0f64; 7]);
            for trial in 0..40 {
                let mut rng = crate::maths::rng::Rng::new(7, trial);
                // The drone's error: AR(1) with a 1 s correlation time, at 200 Hz.
                let a = (-1.0f64 / 200.0).exp();
                let (mut e_ned, mut e_rpy) = ([0.0f64; 3], [0.0f64; 3]);
                let mut quad = QuadTrack::default();
                for k in 0..200 * 32 {
                    let t = k as f64 / 200.0;
                    let (ned, rpy) = crate::synthetic::quad_sim::truth(t);
                    for i in 0..3 {
                        e_ned[i] = a * e_ned[i] + (1.0 - a * a).sqrt() * drift_m * rng.normal();
                        e_rpy[i] = a * e_rpy[i] + (1.0 - a * a).sqrt() * drift_deg * rng.normal();
                    }
                    quad.push_attitude(t, std::array::from_fn(|i| rpy[i] + e_rpy[i])).unwrap();
                    if k % 4 == 0 {
                        quad.push_position(t, std::array::from_fn(|i| ned[i] + e_ned[i])).unwrap();
                    }
                }
                // The camera: 2 mm and 0.1° of white noise, on the right of its pose.
                let obs: Vec<Observation> = (0..900)
                    .map(|i| {
                        let t_cam = i as f64 / 30.0 + 1.0;
                        let (ned, rpy) = crate::synthetic::quad_sim::truth(t_cam + lag);
                        let n: [f64; 6] = std::array::from_fn(|k| rng.normal() * if k < 3 { 0.002 } else { 0.1f64.to_radians() });
                        let exact = launch_camera.inverse() * body_pose(ned, rpy) * mount;
                        let seen = Isometry3::from_parts(Translation3::from(exact.translation.vector + Vector3::new(n[0], n[1], n[2])), exact.rotation * UnitQuaternion::from_scaled_axis(Vector3::new(n[3], n[4], n[5])));
                        Observation { t_s: t_cam, camera_board: seen, cov: Matrix6::from_diagonal_element(1e-6) }
                    })
                    .collect();
                let o = estimate(&obs, &quad, &mount, &[lag], false).unwrap();
                // The error in the fit's own coordinates: the rotation on the right, the translation, the clock.
                let turn = (launch_camera.rotation.inverse() * o.launch_camera.rotation).scaled_axis();
                let move_ = o.launch_camera.translation.vector - launch_camera.translation.vector;
                let e = nalgebra::SVector::<f64, 7>::from([turn.x, turn.y, turn.z, move_.x, move_.y, move_.z, o.time_offset_s - lag]);
                for k in 0..7 {
                    err2[k] += e[k] * e[k];
                    var[k] += o.cov[(k, k)];
                }
            }
            let ratio: [f64; 7] = std::array::from_fn(|k| (err2[k] / var[k]).sqrt());
            assert!(ratio.iter().all(|r| (1.0 / within..within).contains(r)), "{case}: RMS error over RMS σ per unknown {ratio:.2?}");
        }
    }

    /// The band's covariance, carried to the body pose in the launch frame to first order,
    /// against Monte Carlo by another road: board poses drawn from the camera's error
    /// covariance (correlated, as a real pose's is), composed with nalgebra and read as Euler
    /// angles by nalgebra's own `euler_angles`. 40 000 draws know a variance to ±1.4 % (2σ);
    /// the first-order terms are 1e-4 of the second at these sizes; the issue asks for 5 %.
    /// The camera is 22.5° and 45° off the launch frame's axes, and the mount has a lever arm.
    #[test]
    fn propagation_matches_monte_carlo() {
        let mount = pose([-0.15, 0.2, 0.08], [180.0, 0.0, 0.0]);
        let mut rng = crate::maths::rng::Rng::new(21, 0);
        for (yaw, board_yaw) in [(22.5, 0.0), (45.0, 30.0)] {
            let launch_camera = pose([1.5, 0.3, -0.15], [181.0, 1.0, yaw]);
            let camera_board = pose([0.05, -0.1, 1.6], [178.0, 4.0, board_yaw]);
            // σ 1, 1, 4 mm and 0.2, 0.3, 0.05°, with the tx–pitch and ty–roll correlations of a planar target.
            let s = [0.001, 0.001, 0.004, 0.2f64.to_radians(), 0.3f64.to_radians(), 0.05f64.to_radians()];
            let mut corr = Matrix6::identity();
            for (a, b, c) in [(0, 4, 0.7), (1, 3, -0.6), (2, 5, 0.2)] {
                corr[(a, b)] = c;
                corr[(b, a)] = c;
            }
            let cov = Matrix6::from_fn(|a, b| s[a] * s[b] * corr[(a, b)]);
            let want = propagate(&cov, &camera_board, &launch_camera, &mount);
            let l = cov.cholesky().unwrap().l();
            let nominal = launch_camera * camera_board * mount.inverse();
            let (nr, np, ny) = nominal.rotation.euler_angles();
            let n = 40_000;
            let mut draws = Vec::with_capacity(n);
            for _ in 0..n {
                let z = l * nalgebra::Vector6::from_fn(|_, _| rng.normal());
                let perturbed = Isometry3::from_parts(Translation3::from(camera_board.translation.vector + Vector3::new(z[0], z[1], z[2])), camera_board.rotation * UnitQuaternion::from_scaled_axis(Vector3::new(z[3], z[4], z[5])));
                let body = launch_camera * perturbed * mount.inverse();
                let (r, p, y) = body.rotation.euler_angles();
                let w = |a: f64| (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
                let dt = body.translation.vector - nominal.translation.vector;
                draws.push([dt.x, dt.y, dt.z, w(r - nr), w(p - np), w(y - ny)]);
            }
            for a in 0..6 {
                let var = draws.iter().map(|d| d[a] * d[a]).sum::<f64>() / n as f64;
                assert!((var / want[(a, a)] - 1.0).abs() < 0.05, "yaw {yaw}: dimension {a}: Monte Carlo {var:.4e}, propagated {:.4e}", want[(a, a)]);
            }
        }
    }

    /// Zero-order hold returns the last sample; interpolation the line between; neither
    /// bridges a hole longer than MAX_GAP_S.
    #[test]
    fn hold_and_interpolation() {
        let mut q = QuadTrack::default();
        for (t, x) in [(0.0, 0.0), (0.1, 1.0), (1.0, 2.0)] {
            q.push_attitude(t, [0.0; 3]).unwrap();
            q.push_position(t, [x, 0.0, 0.0]).unwrap();
        }
        assert_eq!(q.at(0.05, Hold::Zoh).unwrap().translation.x, 0.0);
        assert!((q.at(0.05, Hold::Interpolate).unwrap().translation.x - 0.5).abs() < 1e-12);
        assert!(q.at(0.5, Hold::Zoh).is_none() && q.at(-0.1, Hold::Zoh).is_none());
    }
}
