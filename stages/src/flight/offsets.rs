//! The constant unknowns of a flight: the camera's pose in the launch frame, T_launch_camera,
//! and the clocks: the offset of the drone's clock from the camera's, and how much later than
//! its attitude the drone's position is stamped (each stream has its own latency).
//!
//! - **The clock, from the whole range first.** The cost of the best camera pose at each
//!   clock offset (closed form: quaternion mean, mean translation) over the whole search
//!   range, every few milliseconds ([`PROFILE_STEP_S`] is the usual step): where the drone's own error outweighs its motion this
//!   profile is flat or has several minima, and a fit started at a few offsets can settle in
//!   a minimum 0.1–0.5 s from the truth whose local curvature claims a few milliseconds. The
//!   lowest minima of the profile are each refined by Levenberg–Marquardt over all eight
//!   unknowns, and the lowest cost wins.
//! - **How sure.** The local covariance is a sandwich over blocks of correlated samples
//!   ([`fit_covariance`]). The profile says what the local curvature cannot: read as a
//!   likelihood (its rise over the residuals' variance, allowing for their correlation in
//!   time), its spread over the whole range. The clock's σ is the larger of the two, the
//!   other minima within its reach are named, and the band carries it.
//! - **The track it reads.** The drone's track smoothed over a frame period
//!   ([`QuadTrack::smoothed`]): between two noisy samples the line swings with their noise,
//!   and the cost of an offset with it, by more than a gentle hover's motion changes it.
//! - **Which side moves with the offset.** Where the camera is far steadier than the drone
//!   ([`CAMERA_STEADIER_SHARE`]), the profile and the fit read the drone at fixed times and
//!   the camera's poses ([`CameraTrack`]) at those times − the offset: read the other way,
//!   each offset meets other noisy drone samples, the profile is as rough as their noise,
//!   and the demo's clock came out ±30 ms off at a σ of 7 ms on 7 seeds of 10
//!   (`tools/bench/clock_roughness.py` models it). An exact drone is read at shifted times,
//!   as the camera's own noise would then be what moves.
//! - **Each dimension weighed by its own noise** in the refinement, as in the profile.
//! - **A clock held** (one host stamped both): the six pose unknowns only.

use nalgebra::{DMatrix, Isometry3, SMatrix, Translation3, UnitQuaternion, Vector3};

use crate::flight::camera_track::CameraTrack;
use crate::flight::track::{Hold, Observation, QuadTrack};
use crate::flight::verdict::positive_autocorrelations;
use crate::maths::least_squares::{block_jackknife, block_sandwich, jacobian, minimize, Problem};
use crate::maths::resample::quaternion_mean;

/// The covariance of a flight's constant unknowns ([`Offset::cov`]): T_launch_camera's
/// rotation (rad, on the right) and translation (m), the clock offset and the position's lag
/// (s), in that order.
pub type Unknowns = SMatrix<f64, 8, 8>;

/// What the clock's profile says of the offset found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClockEvidence {
    /// σ of the offset from the local fit (the sandwich), and from the profile's spread.
    pub local_sigma_s: f64,
    pub profile_sigma_s: f64,
    /// Other local minima of the profile within its reach (a deviance below
    /// [`COMPETING_DEVIANCE`]), nearest first.
    pub competing_s: [Option<f64>; 3],
    /// The profile's range and step.
    pub range_s: (f64, f64),
}

impl ClockEvidence {
    /// The clock's σ: the larger of the local and the profile's.
    pub fn sigma_s(&self) -> f64 {
        self.local_sigma_s.max(self.profile_sigma_s)
    }

    /// Whether the flight pins its clock down: no competing minimum, and a σ within
    /// [`PINNED_SIGMA_S`].
    pub fn pinned(&self) -> bool {
        self.competing_s.iter().all(Option::is_none) && self.sigma_s() <= PINNED_SIGMA_S
    }

    /// What to do when the clock is not pinned down, in a sentence.
    pub fn advice(&self) -> Option<String> {
        if self.pinned() {
            return None;
        }
        let others: Vec<String> = self.competing_s.iter().flatten().map(|t| format!("{t:+.3} s")).collect();
        let competing = if others.is_empty() {
            String::new()
        } else {
            format!("; other offsets fit nearly as well: {}", others.join(", "))
        };
        Some(format!(
            "the flight's motion does not pin the clock down (σ {:.0} ms{competing}): the drone's own error outweighs what its motion shows over the offsets tried. Stamp both on one clock (--clock shared), or begin the flight with a short sharp manoeuvre the camera sees (a tilt of 20° and back, as the seed's)",
            1e3 * self.sigma_s()
        ))
    }
}

/// The constant unknowns of a flight.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Offset {
    /// T_launch_camera.
    pub launch_camera: Isometry3<f64>,
    /// Drone clock = camera clock + this, for the attitude.
    pub time_offset_s: f64,
    /// The position is read this much later again than the attitude: its stream's latency
    /// beyond the attitude's (0 with a held clock).
    pub position_lag_s: f64,
    /// RMS of the board's position (m) and attitude (deg) disagreement at the solution.
    pub rms_m: f64,
    pub rms_deg: f64,
    pub pairs: usize,
    /// How well the eight are known ([`Unknowns`]); with a held clock, the clock's rows and
    /// columns are zero.
    pub cov: Unknowns,
    /// None with a held clock.
    pub clock: Option<ClockEvidence>,
    /// How much the frames' own stamps scatter about a steady rate, seconds ([`stamp_jitter_s`]).
    pub stamp_jitter_s: f64,
}

impl Offset {
    /// σ of the clock offset (s).
    pub fn time_offset_sigma_s(&self) -> f64 {
        self.cov[(6, 6)].max(0.0).sqrt()
    }
}

/// How the clock is treated.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Clock {
    /// The offset is estimated, anywhere in lo..hi (s), profiled every `step`.
    Fit { lo: f64, hi: f64, step: f64 },
    /// One clock stamped both: the offset is this, and the position is not lagged.
    Held(f64),
}

/// Residual scales: a board position disagreement of 5 cm weighs as much as one of 2°,
/// about the drone's own σ ratio (seed: 150 mm against 2–3°).
const SCALE_M: f64 = 0.05;
const SCALE_RAD: f64 = 0.035;
/// The profile's usual step (s): a sixth of a 30 fps frame period.
pub const PROFILE_STEP_S: f64 = 0.005;
/// Minima of the profile refined by the full fit.
const REFINED_MINIMA: usize = 3;
/// The position's lag is a latency difference between two streams of one autopilot: the fit
/// takes it as N(0, this²) before the data (a GPS's lag can be 0.1–0.2 s; an EKF's streams,
/// milliseconds), so a hover that cannot tell it leaves it near 0 rather than anywhere.
pub const LAG_PRIOR_S: f64 = 0.1;
/// A profile minimum whose deviance (the rise of −2 log-likelihood) is below this is a
/// competing offset: within about 2σ of the best.
pub const COMPETING_DEVIANCE: f64 = 4.0;
/// A clock known better than this (s), with no competing minimum, is pinned down.
pub const PINNED_SIGMA_S: f64 = 0.02;

/// Which side of each pair is read at the shifted time.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Shift {
    /// The drone's track at the camera pose's time + the clock offset.
    Drone,
    /// The drone's track at the camera pose's time + `anchor`, the same at every offset
    /// tried, and the camera's poses ([`CameraTrack`]) at that time − the offset: for a drone
    /// noisier than the camera (see [`crate::flight::camera_track`]).
    Camera { anchor: f64 },
}

/// A drone is read at fixed times, and the camera at shifted ones, when the camera's own
/// variance is less than this share of the residuals' (the mean over the six dimensions):
/// the camera's noise then hardly moves with the offset. A camera as noisy as the residuals
/// (an exact drone) would make its interpolation's smoothing, stronger between frames than
/// at them, pull the clock to half a frame.
const CAMERA_STEADIER_SHARE: f64 = 0.25;

/// How far either side of a sampled pose a fit reads the camera's poses under `clock`:
/// half the offsets searched, and a frame or so more for the refinement (0 with a held clock).
pub fn camera_window_s(clock: Clock) -> f64 {
    match clock {
        Clock::Fit { lo, hi, .. } => (hi - lo) / 2.0 + 0.1,
        Clock::Held(_) => 0.0,
    }
}

struct Fit<'a> {
    obs: Vec<Observation>,
    quad: &'a QuadTrack,
    camera: &'a CameraTrack,
    shift: Shift,
    mount: &'a Isometry3<f64>,
    base: Isometry3<f64>,
    base_dt: f64,
    hold_clock: bool,
    /// Each dimension's residuals times this: one over their σ at the profile's minimum, so
    /// that the refinement weighs the dimensions as the profile does (and the lag's prior
    /// weighs as one more residual of unit σ). Unweighted, the
    /// position's residuals (the drone's 0.15 m against its 1–3°) outweighed the attitude's
    /// 25 to 1, and the clock, which the attitude's turns pin, followed the position's
    /// noise: 20–30 ms off at a σ of 7 ms on the demo's drone.
    weights: [f64; 6],
}

impl Fit<'_> {
    fn current(&self, d: &[f64]) -> (Isometry3<f64>, f64, f64) {
        (displaced(&self.base, d), self.base_dt + d.get(6).copied().unwrap_or(0.0), d.get(7).copied().unwrap_or(0.0))
    }

    fn disagreement(&self, o: &Observation, lc: &Isometry3<f64>, dt: f64, lag: f64) -> Option<[f64; 6]> {
        let (lb, cb) = pair(o, self.quad, self.camera, self.shift, dt, lag)?;
        Some(mismatch(&lb, &cb, self.mount, lc))
    }
}

/// T_launch_camera moved as the fit moves it: turned on the right by the rotation vector
/// d[0..3], shifted by d[3..6].
pub(crate) fn displaced(base: &Isometry3<f64>, d: &[f64]) -> Isometry3<f64> {
    let r = base.rotation * UnitQuaternion::from_scaled_axis(Vector3::new(d[0], d[1], d[2]));
    Isometry3::from_parts(Translation3::from(base.translation.vector + Vector3::new(d[3], d[4], d[5])), r)
}

/// Central-difference steps: 1e-6 rad, 1e-6 m, 1e-4 s (telemetry at 50–200 Hz is linear
/// between samples; a step far below their spacing sees the local slope).
pub(crate) const STEP: [f64; 8] = [1e-6, 1e-6, 1e-6, 1e-6, 1e-6, 1e-6, 1e-4, 1e-4];

/// The scaled disagreement of one observation under T_launch_camera `lc`, attitude read at
/// its time + `dt`, position `lag` later; None without telemetry there.
fn disagreement(
    o: &Observation,
    quad: &QuadTrack,
    mount: &Isometry3<f64>,
    lc: &Isometry3<f64>,
    dt: f64,
    lag: f64,
) -> Option<[f64; 6]> {
    let t = o.t_s + dt;
    Some(mismatch(&quad.at_streams(t, t + lag, Hold::Linear)?, &o.camera_board, mount, lc))
}

/// The drone's T_launch_body and the camera's T_camera_board that observation `o` pairs
/// under clock offset `dt` and lag `lag`, the shifted side read as `shift` says; None where
/// either has no pose.
fn pair(
    o: &Observation,
    quad: &QuadTrack,
    camera: &CameraTrack,
    shift: Shift,
    dt: f64,
    lag: f64,
) -> Option<(Isometry3<f64>, Isometry3<f64>)> {
    match shift {
        Shift::Drone => {
            let t = o.t_s + dt;
            Some((quad.at_streams(t, t + lag, Hold::Linear)?, o.camera_board))
        }
        Shift::Camera { anchor } => {
            let t = o.t_s + anchor;
            Some((quad.at_streams(t, t + lag, Hold::Linear)?, camera.at(t - dt)?))
        }
    }
}

/// The scaled disagreement of the board as the drone (`lb`, through the mount) and as the
/// camera (`cb`, through T_launch_camera `lc`) place it.
fn mismatch(lb: &Isometry3<f64>, cb: &Isometry3<f64>, mount: &Isometry3<f64>, lc: &Isometry3<f64>) -> [f64; 6] {
    let cam = lc * cb;
    let drone = lb * mount;
    let dp = (cam.translation.vector - drone.translation.vector) / SCALE_M;
    let dr = (drone.rotation.inverse() * cam.rotation).scaled_axis() / SCALE_RAD;
    [dp.x, dp.y, dp.z, dr.x, dr.y, dr.z]
}

/// The displacement: rotation vector (turned on the right), translation, clock offset, lag.
impl Problem for Fit<'_> {
    fn steps(&self) -> &[f64] {
        if self.hold_clock {
            &STEP[..6]
        } else {
            &STEP
        }
    }

    /// Six residuals per observation (zeros for one without telemetry at its time: the set
    /// is fixed when the fit starts, so they are rare and at the ends); then, with a free
    /// clock, the lag's prior.
    fn residuals(&self, d: &[f64], r: &mut Vec<f64>) {
        let (lc, dt, lag) = self.current(d);
        r.clear();
        for o in &self.obs {
            let e = self.disagreement(o, &lc, dt, lag).unwrap_or([0.0; 6]);
            r.extend((0..6).map(|k| e[k] * self.weights[k]));
        }
        if !self.hold_clock {
            r.push(lag / LAG_PRIOR_S);
        }
    }
}

/// T_launch_camera in closed form at a given clock offset: the rotation is the quaternion
/// mean of T_launch_body·mount·T_camera_board⁻¹ over the pairs, the translation the mean that
/// rotation leaves. None if no observation has telemetry at its time.
pub fn closed_form(obs: &[Observation], quad: &QuadTrack, mount: &Isometry3<f64>, dt: f64) -> Option<Isometry3<f64>> {
    closed_form_of(&pairs(obs, quad, &CameraTrack::default(), Shift::Drone, dt), mount)
}

/// Each observation's pair at clock offset `dt` (no lag), where it has one.
fn pairs(
    obs: &[Observation],
    quad: &QuadTrack,
    camera: &CameraTrack,
    shift: Shift,
    dt: f64,
) -> Vec<(Isometry3<f64>, Isometry3<f64>)> {
    obs.iter().filter_map(|o| pair(o, quad, camera, shift, dt, 0.0)).collect()
}

/// [`closed_form`] from the pairs (T_launch_body, T_camera_board).
fn closed_form_of(pairs: &[(Isometry3<f64>, Isometry3<f64>)], mount: &Isometry3<f64>) -> Option<Isometry3<f64>> {
    if pairs.is_empty() {
        return None;
    }
    let q = quaternion_mean(
        &pairs.iter().map(|(lb, cb)| (lb * mount).rotation * cb.rotation.inverse()).collect::<Vec<_>>(),
    )?;
    let t =
        pairs.iter().map(|(lb, cb)| (lb * mount).translation.vector - q * cb.translation.vector).sum::<Vector3<f64>>()
            / pairs.len() as f64;
    Some(Isometry3::from_parts(Translation3::from(t), q))
}

/// The cost per dimension (sum of squared scaled disagreements) of the closed-form camera
/// pose at each clock offset of `grid`, over `obs` (each with telemetry across the whole
/// grid).
fn profile(
    obs: &[Observation],
    quad: &QuadTrack,
    camera: &CameraTrack,
    shift: Shift,
    mount: &Isometry3<f64>,
    grid: &[f64],
) -> Vec<[f64; 6]> {
    // With the camera shifted, the drone's poses are the same at every offset: read once.
    let fixed: Option<Vec<Option<Isometry3<f64>>>> = match shift {
        Shift::Camera { anchor } => Some(obs.iter().map(|o| quad.at(o.t_s + anchor, Hold::Linear)).collect()),
        Shift::Drone => None,
    };
    grid.iter()
        .map(|&dt| {
            let pairs = match (&fixed, shift) {
                (Some(drone), Shift::Camera { anchor }) => obs
                    .iter()
                    .zip(drone)
                    .filter_map(|(o, lb)| Some(((*lb)?, camera.at(o.t_s + anchor - dt)?)))
                    .collect(),
                _ => pairs(obs, quad, camera, shift, dt),
            };
            match closed_form_of(&pairs, mount) {
                Some(lc) => pairs.iter().map(|(lb, cb)| mismatch(lb, cb, mount, &lc)).fold([0.0; 6], |mut c, r| {
                    for k in 0..6 {
                        c[k] += r[k] * r[k];
                    }
                    c
                }),
                None => [f64::INFINITY; 6],
            }
        })
        .collect()
}

/// Whether the camera is the steadier side by far ([`CAMERA_STEADIER_SHARE`]): its own
/// variance (each pose's covariance, in the residuals' units) against the residuals' at the
/// profile's lowest point.
fn camera_is_steadier(obs: &[Observation], per_dimension: &[[f64; 6]]) -> bool {
    let Some(lowest) = per_dimension.iter().min_by(|a, b| a.iter().sum::<f64>().total_cmp(&b.iter().sum::<f64>()))
    else {
        return false;
    };
    let n = obs.len().max(1) as f64;
    let (mut position, mut attitude) = (0.0, 0.0);
    for o in obs {
        position += (o.cov[(0, 0)] + o.cov[(1, 1)] + o.cov[(2, 2)]) / 3.0;
        attitude += (o.cov[(3, 3)] + o.cov[(4, 4)] + o.cov[(5, 5)]) / 3.0;
    }
    let own = [position / n / SCALE_M.powi(2), attitude / n / SCALE_RAD.powi(2)];
    let share = (0..6).map(|k| own[k / 3] / (lowest[k] / n).max(1e-300)).sum::<f64>() / 6.0;
    share < CAMERA_STEADIER_SHARE
}

/// The indices of the local minima of `cost`, lowest first.
fn minima(cost: &[f64]) -> Vec<usize> {
    let n = cost.len();
    let mut m: Vec<usize> = (0..n)
        .filter(|&k| cost[k].is_finite() && (k == 0 || cost[k] <= cost[k - 1]) && (k + 1 == n || cost[k] < cost[k + 1]))
        .collect();
    m.sort_by(|&a, &b| cost[a].total_cmp(&cost[b]));
    m
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(0.0)
}

/// The camera poses an estimate is made from, and the intervals from poses of the flight to
/// the pose after each (s): the frame period the fit smooths the track over and the stamps'
/// jitter come from those. An estimate reads at most a few thousand poses spread over the
/// flight ([`crate::flight::live`]), whose own intervals are many frames long: from them, an
/// hour's estimates smoothed the track over 1.8 s and took 5× as long as a minute's.
pub struct Sampled {
    pub obs: Vec<Observation>,
    pub frame_gaps_s: Vec<f64>,
    /// The camera's poses within [`camera_window_s`] of each of `obs`, all of them
    /// consecutive frames.
    pub camera: CameraTrack,
}

impl Sampled {
    /// Every pose of a flight, in time order.
    pub fn all(obs: Vec<Observation>) -> Sampled {
        let frame_gaps_s = obs.windows(2).map(|w| w[1].t_s - w[0].t_s).collect();
        Sampled { camera: CameraTrack::all(&obs), obs, frame_gaps_s }
    }

    /// The camera's frame period: the median interval (0 without one).
    fn frame_s(&self) -> f64 {
        median(self.gaps())
    }

    fn gaps(&self) -> Vec<f64> {
        self.frame_gaps_s.iter().copied().filter(|d| *d > 0.0).collect()
    }
}

/// How much the camera poses' stamps scatter about a steady frame rate, seconds: a USB
/// camera's frames are stamped when they arrive, late by the transfer and the scheduler, so
/// each stamp is off the instant its frame shows by a jitter no clock offset takes out. From
/// the intervals between consecutive poses near the median interval (a missing frame makes a
/// double one), Δ = P + j₁ − j₀: the MAD of Δ, as a σ, over √2. 0 with fewer than 20.
pub fn stamp_jitter_s(poses: &Sampled) -> f64 {
    let gaps = poses.gaps();
    if gaps.len() < 20 {
        return 0.0;
    }
    let period = median(gaps.clone());
    let spread: Vec<f64> =
        gaps.iter().filter(|d| (**d - period).abs() < 0.5 * period).map(|d| (d - period).abs()).collect();
    1.4826 * median(spread) / std::f64::consts::SQRT_2
}

/// The offset that best explains the pairs (see the module).
pub fn estimate(poses: &Sampled, quad: &QuadTrack, mount: &Isometry3<f64>, clock: Clock) -> Result<Offset, String> {
    let obs = &poses.obs[..];
    if obs.len() < 10 {
        return Err(format!(
            "{} camera poses: too few to estimate the camera's pose in the launch frame (need 10)",
            obs.len()
        ));
    }
    let none = || {
        "no camera pose has telemetry at its time, at any clock offset tried: do the video and the log overlap?"
            .to_string()
    };
    // The fit reads the drone's track smoothed over one frame period (see QuadTrack::smoothed).
    let (lo, hi) = match clock {
        Clock::Held(dt) => (dt, dt),
        Clock::Fit { lo, hi, .. } => (lo, hi),
    };
    let (first, last) = obs.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), o| (a.min(o.t_s), b.max(o.t_s)));
    let track = quad.smoothed(poses.frame_s() / 2.0, first + lo, last + hi)?;
    let (fit, d, profiled) = match clock {
        Clock::Held(dt) => {
            let used: Vec<Observation> =
                obs.iter().filter(|o| track.at(o.t_s + dt, Hold::Linear).is_some()).copied().collect();
            let base = (used.len() >= 10).then(|| closed_form(&used, &track, mount, dt)).flatten().ok_or_else(none)?;
            let fit = Fit {
                obs: used,
                quad: &track,
                camera: &poses.camera,
                shift: Shift::Drone,
                mount,
                base,
                base_dt: dt,
                hold_clock: true,
                weights: [1.0; 6],
            };
            let (d, _, _) = minimize(&fit, 100)?;
            (fit, d, None)
        }
        Clock::Fit { lo, hi, step } => fit_clock(obs, &track, &poses.camera, mount, lo, hi, step).ok_or_else(none)?,
    };
    let (launch_camera, time_offset_s, position_lag_s) = fit.current(&d);
    let j = sensitivities(&fit, &d);
    let mut r = Vec::new();
    fit.residuals(&d, &mut r);
    let mut cov = fit_covariance(&fit, &j, &r);
    let clock = profiled.map(|(grid, cost)| read_profile(&fit, &d, &r, &grid, &cost)).map(
        |(profile_sigma_s, competing_s, range_s)| {
            let e = ClockEvidence { local_sigma_s: cov[(6, 6)].max(0.0).sqrt(), profile_sigma_s, competing_s, range_s };
            // The band carries the wider σ: the clock's row and column scaled to it.
            let k = if e.local_sigma_s > 0.0 { e.sigma_s() / e.local_sigma_s } else { 1.0 };
            for j in 0..8 {
                cov[(6, j)] *= k;
                cov[(j, 6)] *= k;
            }
            if e.local_sigma_s == 0.0 {
                cov[(6, 6)] = e.sigma_s().powi(2);
            }
            if fit.hold_clock {
                // Held at the profile's minimum (see fit_clock): the lag is as unknown as its prior.
                cov[(7, 7)] = LAG_PRIOR_S.powi(2);
            }
            e
        },
    );
    let (mut se_m, mut se_r, mut n) = (0.0, 0.0, 0usize);
    for o in obs {
        if let Some(r) = disagreement(o, quad, mount, &launch_camera, time_offset_s, position_lag_s) {
            se_m += (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]) * SCALE_M * SCALE_M;
            se_r += (r[3] * r[3] + r[4] * r[4] + r[5] * r[5]) * SCALE_RAD * SCALE_RAD;
            n += 1;
        }
    }
    let n_f = n.max(1) as f64;
    Ok(Offset {
        launch_camera,
        time_offset_s,
        position_lag_s,
        rms_m: (se_m / n_f).sqrt(),
        rms_deg: (se_r / n_f).sqrt().to_degrees(),
        pairs: n,
        cov,
        clock,
        stamp_jitter_s: stamp_jitter_s(poses),
    })
}

/// The clock's profile over lo..hi and its lowest minima refined: the winning fit and
/// displacement, and the profile (its grid and costs).
fn fit_clock<'a>(
    obs: &[Observation],
    quad: &'a QuadTrack,
    camera: &'a CameraTrack,
    mount: &'a Isometry3<f64>,
    lo: f64,
    hi: f64,
    step: f64,
) -> Option<(Fit<'a>, Vec<f64>, Option<(Vec<f64>, Vec<[f64; 6]>)>)> {
    let steps = ((hi - lo) / step.max(1e-4)).round().max(0.0) as usize;
    let grid: Vec<f64> = (0..=steps).map(|k| lo + (hi - lo) * k as f64 / steps.max(1) as f64).collect();
    // The pairs with telemetry across the whole range, so that every offset is judged on
    // the same ones.
    let covered =
        |o: &Observation| quad.at(o.t_s + lo, Hold::Linear).is_some() && quad.at(o.t_s + hi, Hold::Linear).is_some();
    let mut used: Vec<Observation> = obs.iter().filter(|o| covered(o)).copied().collect();
    if used.len() < 10 {
        // A log shorter than the range: the pairs at the range's middle.
        let mid = (lo + hi) / 2.0;
        used = obs.iter().filter(|o| quad.at(o.t_s + mid, Hold::Linear).is_some()).copied().collect();
    }
    if used.len() < 10 {
        return None;
    }
    // The profile with the drone read at one time per pose (the range's middle) and the
    // camera shifted, if the camera is the steadier side; else with the drone shifted.
    let anchor = (lo + hi) / 2.0;
    let seen: Vec<Observation> =
        used.iter().filter(|o| camera.covers(o.t_s + anchor - hi, o.t_s + anchor - lo)).copied().collect();
    let shifted = (seen.len() >= 10)
        .then(|| profile(&seen, quad, camera, Shift::Camera { anchor }, mount, &grid))
        .filter(|p| camera_is_steadier(&seen, p));
    let camera_shifted = shifted.is_some();
    let per_dimension = match shifted {
        Some(p) => {
            used = seen;
            p
        }
        None => profile(&used, quad, camera, Shift::Drone, mount, &grid),
    };
    let cost: Vec<f64> = per_dimension.iter().map(|c| c.iter().sum()).collect();
    let lowest = minima(&cost);
    // One weighing for every candidate, from the lowest minimum, so that their costs compare.
    let (at, n) = (*lowest.first()?, used.len() as f64);
    let weights: [f64; 6] = std::array::from_fn(|j| 1.0 / (per_dimension[at][j] / n).sqrt().max(1e-9));
    let refine = |shift: Shift, dt: f64| -> Option<(f64, Fit<'a>, Vec<f64>)> {
        let base = closed_form_of(&pairs(&used, quad, camera, shift, dt), mount)?;
        let free = Fit { obs: used.clone(), quad, camera, shift, mount, base, base_dt: dt, hold_clock: false, weights };
        let (d, objective, _) = minimize(&free, 100).ok()?;
        // Where the profile is flat (a few seconds of a noisy drone), the refinement can walk
        // the clock out of the range searched: 1.6 s on a ±0.5 s search, live, on a generated
        // seed-like hover. No profile vouches for an offset there; the minimum is held where
        // the profile found it instead, and its σ is then the profile's.
        if (lo..=hi).contains(&free.current(&d).1) {
            return Some((objective, free, d));
        }
        let held = Fit { hold_clock: true, ..free };
        let (d, objective, _) = minimize(&held, 100).ok()?;
        Some((objective, held, d))
    };
    // The candidates are judged on the same samples: with the camera shifted, the drone read
    // at the range's middle for all of them (drone samples read at each one's own offset
    // would bring back the noise the camera's shift takes out, and the choice between two
    // minima a frame apart went with it).
    let shift = if camera_shifted { Shift::Camera { anchor } } else { Shift::Drone };
    let mut best: Option<(f64, Fit, Vec<f64>)> = None;
    for k in lowest.into_iter().take(REFINED_MINIMA) {
        let Some(candidate) = refine(shift, grid[k]) else { continue };
        if best.as_ref().is_none_or(|b| candidate.0 < b.0) {
            best = Some(candidate);
        }
    }
    let (_, mut fit, mut d) = best?;
    if camera_shifted {
        // The winner once more with the drone read at its own offset, so that the camera
        // poses the fit ends at are their own times' (whose motion gives the clock's
        // sensitivity), not up to half the range away.
        let dt = fit.current(&d).1;
        if let Some((_, again, e)) = refine(Shift::Camera { anchor: dt }, dt) {
            (fit, d) = (again, e);
        }
    }
    Some((fit, d, Some((grid, per_dimension))))
}

/// The profile read as a likelihood of the clock offset. Each dimension's rise over its
/// lowest, in units of that dimension's residual variance (a yaw turn's mismatch weighs
/// against the yaw's noise, not the position's), summed, is −2 log-likelihood for
/// independent residuals; these are not (the drone's error wanders), and what a shift of
/// the clock sees is their product with the motion's rate, so the rise is divided by how
/// many samples of that product one independent sample is worth (1 + 2Σρ_k of its
/// autocorrelation; `j`'s clock column is the rate, [`sensitivities`]). That is the
/// deviance D; exp(−D/2) over the grid is the offset's likelihood, whose spread is its σ.
/// Minima other than the winner's, more than 2σ from it and within [`COMPETING_DEVIANCE`],
/// are competing offsets.
fn read_profile(
    fit: &Fit,
    d: &[f64],
    r: &[f64],
    grid: &[f64],
    per_dimension: &[[f64; 6]],
) -> (f64, [Option<f64>; 3], (f64, f64)) {
    let n = fit.obs.len();
    // The residuals as the profile has them, unweighted.
    let r: Vec<f64> = r[..6 * n].iter().enumerate().map(|(i, v)| v / fit.weights[i % 6]).collect();
    let variance: [f64; 6] =
        std::array::from_fn(|k| ((0..n).map(|i| r[6 * i + k].powi(2)).sum::<f64>() / n.max(1) as f64).max(1e-300));
    let (lc, _, _) = fit.current(d);
    let score: Vec<f64> = (0..n)
        .map(|i| {
            let rate = clock_sensitivity(&lc, &fit.obs[i]);
            (0..6).map(|k| rate[k] * r[6 * i + k] / variance[k]).sum()
        })
        .collect();
    let worth = 1.0 + 2.0 * positive_autocorrelations(&score).sum::<f64>();
    let lowest: [f64; 6] = std::array::from_fn(|k| per_dimension.iter().map(|c| c[k]).fold(f64::INFINITY, f64::min));
    let deviance: Vec<f64> =
        per_dimension.iter().map(|c| (0..6).map(|k| (c[k] - lowest[k]) / variance[k]).sum::<f64>() / worth).collect();
    let floor = deviance.iter().copied().fold(f64::INFINITY, f64::min);
    let deviance: Vec<f64> = deviance.iter().map(|v| v - floor).collect();
    let (_, dt, _) = fit.current(d);
    let w: Vec<f64> = deviance.iter().map(|v| (-v / 2.0).exp()).collect();
    let total: f64 = w.iter().sum();
    // About the likelihood's own mean: a likelihood narrower than the grid's step has no
    // spread the grid can see (the local σ then speaks), where one about the fit's offset
    // would be the distance to the nearest grid point.
    let mean = grid.iter().zip(&w).map(|(g, w)| w * g).sum::<f64>() / total;
    let spread = if total > 0.0 {
        (grid.iter().zip(&w).map(|(g, w)| w * (g - mean).powi(2)).sum::<f64>() / total).sqrt()
    } else {
        f64::INFINITY
    };
    // A winner at the grid's end says only that the offset is there or beyond, and the
    // likelihood the grid cuts off there has no spread worth the name: as little is known as
    // of an offset anywhere in the range. (The first estimates of generated seed-like hovers
    // put the clock at −0.5 s of a ±0.5 s search, at σ 78 ms, 6σ from the truth.)
    let (first, last) = (grid[0], grid[grid.len() - 1]);
    let step = (last - first) / (grid.len() - 1).max(1) as f64;
    let at_end = dt <= first + step || dt >= last - step;
    let spread = if at_end { spread.max((last - first) / 12f64.sqrt()) } else { spread };
    // The winner's basin: the minimum nearest its offset.
    let mins = minima(&deviance);
    let home = mins.iter().copied().min_by(|&a, &b| (grid[a] - dt).abs().total_cmp(&(grid[b] - dt).abs()));
    // Wiggles of the profile within the winner's own spread are not other offsets.
    let apart = |k: usize| (grid[k] - dt).abs() > 2.0 * spread;
    let mut competing: Vec<f64> = mins
        .iter()
        .copied()
        .filter(|&k| Some(k) != home && apart(k) && deviance[k] < COMPETING_DEVIANCE && !same_basin(&deviance, k, home))
        .map(|k| grid[k])
        .collect();
    competing.sort_by(|a, b| (a - dt).abs().total_cmp(&(b - dt).abs()));
    let mut named = [None; 3];
    for (slot, t) in named.iter_mut().zip(competing) {
        *slot = Some(t);
    }
    (spread, named, (first, last))
}

/// Whether minimum `k` lies in the basin of minimum `home`: the deviance between them never
/// rises by 1 (about one σ) above the higher of the two.
fn same_basin(deviance: &[f64], k: usize, home: Option<usize>) -> bool {
    let Some(h) = home else { return false };
    let (a, b) = (k.min(h), k.max(h));
    let floor = deviance[k].max(deviance[h]);
    deviance[a..=b].iter().all(|v| *v < floor + 1.0)
}

/// The covariance of the fit's unknowns at its solution `d`. What is left between the drone
/// and the camera is mostly the drone's own error, of unknown size and far from white (an
/// EKF's bias wanders for seconds), so the usual (JᵀJ)⁻¹·σ² would be wrong twice. This is
/// the block jackknife ([`block_jackknife`]) over blocks of neighbouring samples, each block
/// as long as the residuals stay correlated: right for any size and weighting of the
/// residuals and for their correlation within a block, and with each block's lever on the
/// fit counted (a stretch where the drone swayed hard moves the clock more when it is left
/// out). The plain sandwich over the same blocks claimed a wandering drone's clock 1.3×
/// better than it was (the truth within ±2σ on 33 of 40 generated hovers; with this, 37 of
/// 40). The lag's prior is one more row of A. Where a block cannot be left out, the
/// sandwich. Calibrated where the residuals are the camera's white noise; where the drone's
/// error wanders for seconds, right to a factor 2 or so (`the_offsets_know_their_own_error`)
/// — and blind to a minimum elsewhere, which the profile sees.
/// `j` is [`sensitivities`] at the solution, `r` the residuals there.
fn fit_covariance(fit: &Fit, j: &DMatrix<f64>, r: &[f64]) -> Unknowns {
    let (n, p) = (fit.obs.len(), j.ncols());
    let data = j.rows(0, 6 * n);
    let Some(a_inv) = (data.transpose() * data).try_inverse() else { return Unknowns::zeros() };
    let needed = correlated_for(r, n);
    let block = needed.clamp(1, (n / MIN_BLOCKS).max(1));
    let blocks: Vec<std::ops::Range<usize>> =
        (0..n).step_by(block).map(|first| 6 * first..6 * (first + block).min(n)).collect();
    if blocks.len() < 2 {
        return Unknowns::zeros();
    }
    // Blocks shorter than the residuals stay correlated over (the first seconds of a flight
    // whose drone's error wanders for seconds) leave out the covariance between them: the
    // variance of a sum of samples correlated over ℓ grows as ℓ, and blocks of L < ℓ see
    // about L of it. Live estimates 8–23 s into generated seed-like hovers (error wandering,
    // τ 2 s) claimed a third of their error so (3.5σ off).
    let short = needed.max(1) as f64 / block as f64;
    let unknowns = |cov: DMatrix<f64>| Unknowns::from_fn(|a, c| if a < p && c < p { short * cov[(a, c)] } else { 0.0 });
    // The whole JᵀJ, the lag's prior row with it: each block is left out of the data alone.
    if let Some(cov) = block_jackknife(data, r, &blocks, &(j.transpose() * j)) {
        return unknowns(cov);
    }
    let mut cov = block_sandwich(data, r, &blocks, &a_inv);
    if !fit.hold_clock {
        // The lag's prior, as information added to what the data give: the data's alone can
        // exceed it where a hover cannot tell the lag, and the two together cannot.
        if let Some(mut information) = cov.clone().try_inverse() {
            information[(7, 7)] += 1.0 / LAG_PRIOR_S.powi(2);
            cov = information.try_inverse().unwrap_or(cov);
        }
    }
    unknowns(cov)
}

/// ∂residuals/∂unknowns at the solution `d`, for the covariance and the profile: the six of
/// the camera's pose numerically; the clock's and the lag's from the motion the camera saw
/// about each pose (its board's velocity and turn, [`crate::flight::track::Motion`]):
/// what an error in the clock does is move the drone's pose along its true motion. The
/// drone's own track differenced would mostly be its noise, and claim the clock known ten
/// times better than it is.
fn sensitivities(fit: &Fit, d: &[f64]) -> DMatrix<f64> {
    let mut j = jacobian(fit, d);
    if fit.hold_clock {
        return j;
    }
    let (lc, _, _) = fit.current(d);
    for (i, o) in fit.obs.iter().enumerate() {
        let rate = clock_sensitivity(&lc, o);
        for k in 0..6 {
            j[(6 * i + k, 6)] = rate[k] * fit.weights[k];
            // The lag moves the position alone.
            j[(6 * i + k, 7)] = if k < 3 { rate[k] * fit.weights[k] } else { 0.0 };
        }
    }
    j
}

/// How observation `o`'s six residuals move with the clock offset under T_launch_camera
/// `lc`: against the board's rates as the camera saw them (see [`sensitivities`]).
fn clock_sensitivity(lc: &Isometry3<f64>, o: &Observation) -> [f64; 6] {
    let (v, w) = o.motion.board_rates().unwrap_or((Vector3::zeros(), Vector3::zeros()));
    let dp = -(lc.rotation * v) / SCALE_M;
    let dr = -w / SCALE_RAD;
    [dp.x, dp.y, dp.z, dr.x, dr.y, dr.z]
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::flight::comparison::{deviation, Running};
    use crate::flight::frames::body_pose;
    use crate::flight::track::with_motion;
    use crate::maths::geometry::pose;
    use nalgebra::Matrix6;

    /// A drone swaying as [`crate::synthetic::quad_sim::truth`], seen exactly by a camera whose clock runs
    /// 0.08 s behind: from starts 0.3 s either side the estimate finds the camera to 1e-5 m
    /// and 1e-6 rad and the clock to 1e-5 s, and every deviation is zero.
    #[test]
    fn recovers_the_offset_of_exact_data() {
        let launch_camera = pose([1.5, 0.3, -0.15], [181.0, 1.0, 22.5]);
        let mount = pose([-0.15, 0.2, 0.08], [180.0, 0.0, 0.0]);
        let lag = 0.08;
        let mut quad = QuadTrack::default();
        for k in 0..200 * 40 {
            let t = k as f64 / 200.0;
            let (ned, rpy) = crate::synthetic::quad_sim::Hover::SWAYING.truth(t);
            quad.push_attitude(t, rpy).unwrap();
            if k % 4 == 0 {
                quad.push_position(t, ned).unwrap();
            }
        }
        let obs: Vec<Observation> = (0..900)
            .map(|i| {
                let t_cam = i as f64 / 30.0 + 1.0;
                let (ned, rpy) = crate::synthetic::quad_sim::Hover::SWAYING.truth(t_cam + lag);
                Observation::still(
                    t_cam,
                    launch_camera.inverse() * body_pose(ned, rpy) * mount,
                    Matrix6::from_diagonal_element(1e-8),
                )
            })
            .collect();
        let mut obs = obs;
        with_motion(&mut obs);
        let obs = Sampled::all(obs);
        let o = estimate(&obs, &quad, &mount, Clock::Fit { lo: -0.3, hi: 0.3, step: PROFILE_STEP_S }).unwrap();
        let d = o.launch_camera.inverse() * launch_camera;
        // 1e-5 m: the fit reads the track smoothed (QuadTrack::smoothed), and a mean over
        // 0.1 s of positions cuts the sway's curves by a few microns.
        assert!(d.translation.vector.norm() < 1e-5 && d.rotation.angle() < 1e-6, "{d:?}");
        assert!((o.time_offset_s - lag).abs() < 1e-5, "{}", o.time_offset_s);
        let mut run = Running::default();
        for ob in &obs.obs {
            let dev = deviation(ob, 2.0, &o, &quad, &mount, Hold::Interpolate).unwrap();
            run.add(&dev);
        }
        // A read moved along the motion from the nearest sample misses the yaw turns' corners
        // (the truth turns at a constant rate for 2 s, from and to a standstill) by 1e-3 °.
        assert!(run.std().iter().all(|s| *s < 1e-3), "{:?}", run.std());
        assert_eq!(run.inside_fraction(), [1.0; 6]);
        // With the clock held at the truth, the camera's pose alone is fitted, as well.
        let held = estimate(&obs, &quad, &mount, Clock::Held(lag)).unwrap();
        assert_eq!(held.time_offset_s, lag);
        assert!((held.launch_camera.inverse() * launch_camera).translation.vector.norm() < 1e-5);
    }

    /// The offsets' covariance against their errors over 40 flights of the swaying drone, each
    /// with its own noise: each of the seven unknowns' RMS error against the truth over its RMS
    /// predicted σ.
    /// - White noise on the camera (2 mm, 0.1°), a perfect drone: within a factor 1.5
    ///   (measured 0.89–1.16, the clock 1.00). 40 flights know an RMS to ±11 % (1σ).
    /// - The drone's estimate wandering as well (a drift of 1 s correlation time, 20 mm and
    ///   0.5°): within a factor 2.5. Measured: the camera's pose understated 1.2–1.5×, the
    ///   clock 0.95 (its σ from the camera's motion and the profile; it was 2.2× overstated
    ///   from the drone's). Thirty seconds hold some fifteen independent stretches of such a
    ///   drift, and the sums over blocks of residuals that the fit has already centred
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
                    let (ned, rpy) = crate::synthetic::quad_sim::Hover::SWAYING.truth(t);
                    for i in 0..3 {
                        e_ned[i] = a * e_ned[i] + (1.0 - a * a).sqrt() * drift_m * rng.normal();
                        e_rpy[i] = a * e_rpy[i] + (1.0 - a * a).sqrt() * drift_deg * rng.normal();
                    }
                    quad.push_attitude(t, std::array::from_fn(|i| rpy[i] + e_rpy[i].to_radians())).unwrap();
                    if k % 4 == 0 {
                        quad.push_position(t, std::array::from_fn(|i| ned[i] + e_ned[i])).unwrap();
                    }
                }
                // The camera: 2 mm and 0.1° of white noise, on the right of its pose.
                let obs: Vec<Observation> = (0..900)
                    .map(|i| {
                        let t_cam = i as f64 / 30.0 + 1.0;
                        let (ned, rpy) = crate::synthetic::quad_sim::Hover::SWAYING.truth(t_cam + lag);
                        let n: [f64; 6] =
                            std::array::from_fn(|k| rng.normal() * if k < 3 { 0.002 } else { 0.1f64.to_radians() });
                        let exact = launch_camera.inverse() * body_pose(ned, rpy) * mount;
                        let seen = Isometry3::from_parts(
                            Translation3::from(exact.translation.vector + Vector3::new(n[0], n[1], n[2])),
                            exact.rotation * UnitQuaternion::from_scaled_axis(Vector3::new(n[3], n[4], n[5])),
                        );
                        Observation::still(t_cam, seen, Matrix6::from_diagonal_element(1e-6))
                    })
                    .collect();
                let mut obs = obs;
                with_motion(&mut obs);
                let clock = Clock::Fit { lo: lag - 0.1, hi: lag + 0.1, step: PROFILE_STEP_S };
                let o = estimate(&Sampled::all(obs), &quad, &mount, clock).unwrap();
                // The error in the fit's own coordinates: the rotation on the right, the translation, the clock.
                let turn = (launch_camera.rotation.inverse() * o.launch_camera.rotation).scaled_axis();
                let move_ = o.launch_camera.translation.vector - launch_camera.translation.vector;
                let e = nalgebra::SVector::<f64, 7>::from([
                    turn.x,
                    turn.y,
                    turn.z,
                    move_.x,
                    move_.y,
                    move_.z,
                    o.time_offset_s - lag,
                ]);
                for k in 0..7 {
                    err2[k] += e[k] * e[k];
                    var[k] += o.cov[(k, k)];
                }
            }
            let ratio: [f64; 7] = std::array::from_fn(|k| (err2[k] / var[k]).sqrt());
            assert!(
                ratio.iter().all(|r| (1.0 / within..within).contains(r)),
                "{case}: RMS error over RMS σ per unknown {ratio:.2?}"
            );
        }
    }

    /// A flight of the swaying drone of [`crate::synthetic::quad_sim::truth`], its attitude
    /// stamped 4 ms and its position 7 ms after the instant they describe, seen by a camera
    /// of 0.2 mm and 0.05° white noise whose clock is the drone's; the search ±0.5 s wide.
    /// The drone's estimate is one of [`Drone`]. The body pose is composed here by nalgebra alone.
    fn clock_trial(seed: u64, drone: Drone) -> (Offset, f64, f64) {
        let launch_camera = pose([1.5, 0.3, -0.15], [181.0, 1.0, 22.5]);
        let mount = pose([-0.15, 0.2, 0.08], [180.0, 0.0, 0.0]);
        let (att_delay, pos_delay) = (0.004, 0.007);
        let mut rng = crate::maths::rng::Rng::new(31, seed);
        let (sigma, wander_s) = drone.error();
        let a = if wander_s > 0.0 { (-1.0f64 / (200.0 * wander_s)).exp() } else { 0.0 };
        let mut e = std::array::from_fn::<f64, 6, _>(|k| sigma[k] * rng.normal());
        let mut quad = QuadTrack::default();
        for k in 0..200 * 42 {
            let t = k as f64 / 200.0;
            for (i, v) in e.iter_mut().enumerate() {
                *v = a * *v + (1.0 - a * a).sqrt() * sigma[i] * rng.normal();
            }
            let (_, rpy) = crate::synthetic::quad_sim::Hover::SWAYING.truth((t - att_delay).max(0.0));
            quad.push_attitude(t, std::array::from_fn(|i| rpy[i] + e[3 + i].to_radians())).unwrap();
            if k % 4 == 0 {
                let (ned, _) = crate::synthetic::quad_sim::Hover::SWAYING.truth((t - pos_delay).max(0.0));
                quad.push_position(t, std::array::from_fn(|i| ned[i] + e[i])).unwrap();
            }
        }
        let obs: Vec<Observation> = (0..1200)
            .map(|i| {
                let t = i as f64 / 30.0 + 1.0;
                let (ned, rpy) = crate::synthetic::quad_sim::Hover::SWAYING.truth(t);
                let body = Isometry3::from_parts(
                    Translation3::from(Vector3::from(ned)),
                    UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]),
                );
                let exact = launch_camera.inverse() * body * mount;
                let n: [f64; 6] =
                    std::array::from_fn(|k| rng.normal() * if k < 3 { 2e-4 } else { 0.05f64.to_radians() });
                let seen = Isometry3::from_parts(
                    Translation3::from(exact.translation.vector + Vector3::new(n[0], n[1], n[2])),
                    exact.rotation * UnitQuaternion::from_scaled_axis(Vector3::new(n[3], n[4], n[5])),
                );
                Observation::still(
                    t,
                    seen,
                    Matrix6::from_fn(|r, c| {
                        if r == c {
                            if r < 3 {
                                4e-8
                            } else {
                                0.05f64.to_radians().powi(2)
                            }
                        } else {
                            0.0
                        }
                    }),
                )
            })
            .collect();
        let mut obs = obs;
        with_motion(&mut obs);
        (
            estimate(&Sampled::all(obs), &quad, &mount, Clock::Fit { lo: -0.5, hi: 0.5, step: PROFILE_STEP_S })
                .unwrap(),
            att_delay,
            pos_delay - att_delay,
        )
    }

    #[derive(Clone, Copy, Debug, PartialEq)]
    enum Drone {
        Exact,
        /// σ 1 mm; 0.2°, 0.2°, 0.02°, white at the telemetry's rate: as good as the camera,
        /// and its noise from one sample to the next far above what the sway changes.
        NearTheCamera,
        /// The seed's σ 0.15 m; 3.27°, 1.9°, 1.0°, wandering with a 2 s correlation time.
        SeedLike,
    }

    impl Drone {
        /// The error's σ (m, deg) and correlation time (s; 0 white).
        fn error(self) -> ([f64; 6], f64) {
            match self {
                Drone::Exact => ([0.0; 6], 0.0),
                Drone::NearTheCamera => ([0.001, 0.001, 0.001, 0.2, 0.2, 0.02], 0.0),
                Drone::SeedLike => ([0.15, 0.15, 0.15, 3.27, 1.9, 1.0], 2.0),
            }
        }
    }

    /// The clock targets over ten seeds of each drone: the truth within ±2σ of the
    /// offset in at least 9 of 10; with the exact drone within 5 ms every time (over 40
    /// seeds: RMS 0.13 ms, 40 within ±2σ), and the position's lag within 1 ms; with a drone
    /// as good as the camera within 2.5 ms every time (over 40 seeds: RMS 0.18 ms, the
    /// largest 0.62 ms, 39 within ±2σ; 0.41 ms, 1.63 ms and 37 before the refinement weighed
    /// each dimension by its noise and read the camera at shifted times; before the fit read
    /// a smoothed track it settled 2–7 ms off on such a drone, at σ of 0.3–3.7 ms). A
    /// seed-like drone's offset is known only to tens of milliseconds (its error wanders for
    /// seconds over a gentle hover), and the σ must say so (over 40 seeds: RMS 25 ms, 40
    /// within ±2σ; 37 before).
    #[test]
    fn the_clock_is_right_and_says_how_sure_it_is() {
        for drone in [Drone::Exact, Drone::NearTheCamera, Drone::SeedLike] {
            let mut within = 0;
            for seed in 0..10 {
                let (o, offset, lag) = clock_trial(seed, drone);
                let (err, sigma) = (o.time_offset_s - offset, o.time_offset_sigma_s());
                within += (err.abs() <= 2.0 * sigma) as usize;
                if drone == Drone::NearTheCamera {
                    assert!(err.abs() < 0.0025, "drone near the camera, seed {seed}: the offset is {err:+.4} s off");
                } else if drone == Drone::Exact {
                    assert!(err.abs() < 0.005, "exact drone, seed {seed}: the offset is {err:+.4} s off");
                    assert!(
                        (o.position_lag_s - lag).abs() < 0.001,
                        "exact drone, seed {seed}: the position's lag {:.4} s, not {lag}",
                        o.position_lag_s
                    );
                } else {
                    assert!(
                        sigma > 0.005,
                        "seed-like drone, seed {seed}: σ {sigma:.4} s claims more than its hover shows"
                    );
                }
            }
            assert!(within >= 9, "{drone:?} drone: the truth within ±2σ in {within} of 10");
        }
    }

    /// A long flight's estimate reads a few thousand poses spread over it, yet smooths the
    /// track over the camera's frame period, not over their spacing: on a 30-minute flight of
    /// the exact swaying drone, from every 27th pose, the clock comes out within 0.1 ms of
    /// the truth. Smoothed over the poses' spacing (0.9 s) it came out 2.1 ms off (and 2.4 ms
    /// after an hour), as the live and final estimates of any flight past 67 s did.
    #[test]
    fn a_long_flights_clock_is_read_at_the_frame_period() {
        let launch_camera = pose([1.5, 0.3, -0.15], [181.0, 1.0, 22.5]);
        let mount = pose([-0.15, 0.2, 0.08], [180.0, 0.0, 0.0]);
        let (lag, seconds) = (0.08, 1800.0);
        let mut quad = QuadTrack::default();
        for k in 0..(200.0 * seconds) as usize {
            let t = k as f64 / 200.0;
            let (ned, rpy) = crate::synthetic::quad_sim::Hover::SWAYING.truth(t);
            quad.push_attitude(t, rpy).unwrap();
            if k % 4 == 0 {
                quad.push_position(t, ned).unwrap();
            }
        }
        let frames = (30.0 * (seconds - 2.0)) as usize;
        let mut all: Vec<Observation> = (0..frames)
            .map(|i| {
                let t = i as f64 / 30.0 + 1.0;
                let (ned, rpy) = crate::synthetic::quad_sim::Hover::SWAYING.truth(t + lag);
                let seen = launch_camera.inverse() * body_pose(ned, rpy) * mount;
                Observation::still(t, seen, Matrix6::from_diagonal_element(1e-8))
            })
            .collect();
        with_motion(&mut all);
        let picked = (0..frames).step_by(frames.div_ceil(2000));
        let poses = Sampled {
            obs: picked.clone().map(|i| all[i]).collect(),
            frame_gaps_s: picked.clone().filter(|i| i + 1 < frames).map(|i| all[i + 1].t_s - all[i].t_s).collect(),
            camera: CameraTrack::about(picked, frames, 0.6, |j| (all[j].t_s, all[j].camera_board)),
        };
        let o = estimate(&poses, &quad, &mount, Clock::Fit { lo: -0.5, hi: 0.5, step: PROFILE_STEP_S }).unwrap();
        assert!((o.time_offset_s - lag).abs() < 1e-4, "clock {:.5} s, truth {lag} s", o.time_offset_s);
    }

    /// The stamps' jitter from the poses' times: exact stamps give none; stamps late by
    /// |N(0, 3 ms)| (a half-normal: σ 3·√(1 − 2/π) = 1.81 ms about its mean) give that,
    /// within 10 % over 1,200 frames, whatever frames are missing.
    #[test]
    fn the_stamps_jitter_is_read_from_the_poses_times() {
        let at = |t_s: f64| Observation {
            t_s,
            camera_board: Isometry3::identity(),
            cov: nalgebra::Matrix6::identity(),
            motion: bytemuck::Zeroable::zeroed(),
        };
        let exact: Vec<Observation> = (0..1200).map(|k| at(k as f64 / 30.0)).collect();
        let jitter = |obs: &[Observation]| stamp_jitter_s(&Sampled::all(obs.to_vec()));
        assert!(jitter(&exact) < 1e-9);
        let mut rng = crate::maths::rng::Rng::new(9, 0);
        let late: Vec<Observation> =
            (0..1200).filter(|k| k % 17 != 5).map(|k| at(k as f64 / 30.0 + 0.003 * rng.normal().abs())).collect();
        let want = 0.003 * (1.0 - 2.0 / std::f64::consts::PI).sqrt();
        let got = jitter(&late);
        assert!((got / want - 1.0).abs() < 0.1, "jitter {:.3} ms, want {:.3}", got * 1e3, want * 1e3);
        assert_eq!(jitter(&exact[..15]), 0.0);
    }
}
