//! A fixed-lag smoother for a video's camera track, T_camera_board, on SE(3).
//!
//! The board's pose changes smoothly at 30 frames a second, so each frame's pose can borrow
//! from its neighbours. The model is constant velocity (white acceleration, linear and
//! angular); each frame's pose is a measurement with the solver's own covariance. A Kalman
//! filter runs forward over the error state (position, rotation, their velocities: 12); each
//! pose is given out `lag` seconds after it was measured, smoothed by Rauch–Tung–Striebel
//! over every frame since, with its smoothed covariance. The raw poses stay as they are: the
//! seed's comparison is per frame, and this is a second, optional track.
//!
//! Frames: translation in the camera frame (m); rotation perturbations on the right, in the
//! board frame (rad), as the solver's covariance has them ([`super::solver::Solved::cov`]:
//! for errors this small its Euler angles are the rotation vector's components). Angular
//! velocity is in the board frame, linear velocity in the camera frame.
//!
//! A measurement that disagrees with the prediction beyond any chance (the planar
//! ambiguity's mirror pose, a grid found one row off) is not used, and the frame's output
//! is its smoothed prediction; a gap in the frames longer than `MAX_GAP_S` starts the track
//! afresh, because a constant velocity says nothing across it.

use std::collections::VecDeque;

use nalgebra::{Matrix3, SMatrix, SVector, Vector3};

type M12 = SMatrix<f64, 12, 12>;
type V12 = SVector<f64, 12>;
type M6 = SMatrix<f64, 6, 6>;

/// A frame further from the last than this (s) starts a new track.
pub const MAX_GAP_S: f64 = 0.5;

/// χ² of 6 degrees of freedom that chance passes once in 10⁴: a measurement beyond it is
/// not the board's pose.
const GATE_CHI2: f64 = 27.86;

/// How the board may move: the spectral densities of its white acceleration, linear
/// (m²/s³) and angular (rad²/s³). A hand-held board or a drone's: a few m/s² and rad/s²
/// change within a frame time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Motion {
    pub accel: f64,
    pub angular_accel: f64,
}

impl Default for Motion {
    fn default() -> Self {
        Motion { accel: 2.0, angular_accel: 4.0 }
    }
}

/// One pose, in or out: T_camera_board and its 6×6 covariance (t, then r), at `t_s`, with
/// the caller's `tag` (the frame it came from) carried through.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackPose<T: Copy> {
    pub tag: T,
    pub t_s: f64,
    pub rotation: Matrix3<f64>,
    pub translation: Vector3<f64>,
    pub cov: M6,
    /// False if the measurement was refused (gated) and this is the smoothed track alone.
    pub measured: bool,
}

/// A covariance row-major, as a pose message and the solver carry it.
fn rows(m: &M6) -> [f64; 36] {
    std::array::from_fn(|k| m[(k / 6, k % 6)])
}

impl<T: Copy> TrackPose<T> {
    /// The covariance row-major, as a pose message and the solver carry it.
    pub fn cov_rows(&self) -> [f64; 36] {
        rows(&self.cov)
    }
}

#[derive(Debug, Clone, Copy)]
struct State {
    r: Matrix3<f64>,
    p: Vector3<f64>,
    v: Vector3<f64>,
    w: Vector3<f64>,
}

impl State {
    /// This state moved by an error-state step: [δp, δθ, δv, δω].
    fn plus(&self, d: &V12) -> State {
        State {
            p: self.p + d.fixed_rows::<3>(0),
            r: self.r * exp(&d.fixed_rows::<3>(3).into_owned()),
            v: self.v + d.fixed_rows::<3>(6),
            w: self.w + d.fixed_rows::<3>(9),
        }
    }

    /// The error-state step from `other` to this.
    fn minus(&self, other: &State) -> V12 {
        let mut d = V12::zeros();
        d.fixed_rows_mut::<3>(0).copy_from(&(self.p - other.p));
        d.fixed_rows_mut::<3>(3).copy_from(&log(&(other.r.transpose() * self.r)));
        d.fixed_rows_mut::<3>(6).copy_from(&(self.v - other.v));
        d.fixed_rows_mut::<3>(9).copy_from(&(self.w - other.w));
        d
    }
}

/// One frame in the window: its filtered estimate, and the prediction into it from the
/// frame before (with that step's transition), which smoothing needs.
struct Entry<T: Copy> {
    tag: T,
    t_s: f64,
    measured: bool,
    filtered: State,
    p_filtered: M12,
    predicted: State,
    p_predicted: M12,
    /// The smoother gain from this frame to the next, Pf·Fᵀ·Pp⁻¹, once the next is known.
    gain: M12,
}

pub struct Smoother<T: Copy> {
    lag_s: f64,
    motion: Motion,
    window: VecDeque<Entry<T>>,
    ready: VecDeque<TrackPose<T>>,
    refused: u64,
    restarts: u64,
}

impl<T: Copy> Smoother<T> {
    /// A smoother that gives each pose out `lag_s` seconds after it came in. `fps` sizes its
    /// window once, so that it does not allocate frame by frame.
    pub fn new(lag_s: f64, motion: Motion, fps: f64) -> Result<Smoother<T>, String> {
        check_lag(lag_s)?;
        if !(motion.accel > 0.0 && motion.angular_accel > 0.0) {
            return Err("smoothing: the motion's accelerations must be positive".into());
        }
        let frames = (lag_s * fps.clamp(1.0, 1000.0)).ceil() as usize + 2;
        Ok(Smoother {
            lag_s,
            motion,
            window: VecDeque::with_capacity(frames),
            ready: VecDeque::with_capacity(frames),
            refused: 0,
            restarts: 0,
        })
    }

    /// Measurements refused as impossible under the motion model, and tracks restarted.
    pub fn counts(&self) -> (u64, u64) {
        (self.refused, self.restarts)
    }

    /// Takes one frame's pose: T_camera_board, and its covariance (t then r) row-major, as a
    /// pose message and `Solved` carry it.
    pub fn push(
        &mut self,
        tag: T,
        t_s: f64,
        rotation: Matrix3<f64>,
        translation: Vector3<f64>,
        cov_rows: &[f64; 36],
    ) -> Result<(), String> {
        let cov = &M6::from_row_slice(cov_rows);
        if !(t_s.is_finite() && cov.iter().all(|c| c.is_finite())) {
            return Err(format!("smoothing: a pose at {t_s} s with a covariance that is not finite"));
        }
        let measured = State { r: rotation, p: translation, v: Vector3::zeros(), w: Vector3::zeros() };
        let Some(last) = self.window.back() else {
            self.start(tag, t_s, measured, cov);
            return Ok(());
        };
        let dt = t_s - last.t_s;
        if dt <= 0.0 {
            return Err(format!(
                "smoothing: a pose at {t_s} s after one at {} s; poses must come in time order",
                last.t_s
            ));
        }
        if dt > MAX_GAP_S {
            self.flush();
            self.restarts += 1;
            self.start(tag, t_s, measured, cov);
            return Ok(());
        }
        let (predicted, f, q) = self.predict(&last.filtered, dt);
        let p_predicted = f * last.p_filtered * f.transpose() + q;
        // The measurement: the pose's error state against the prediction, H = [I₆ 0].
        let mut y = SVector::<f64, 6>::zeros();
        y.fixed_rows_mut::<3>(0).copy_from(&(measured.p - predicted.p));
        y.fixed_rows_mut::<3>(3).copy_from(&log(&(predicted.r.transpose() * measured.r)));
        let s = p_predicted.fixed_view::<6, 6>(0, 0) + cov;
        let s_inv = s.try_inverse().ok_or("smoothing: the innovation covariance has no inverse")?;
        let chi2 = (y.transpose() * s_inv * y)[(0, 0)];
        let (filtered, p_filtered, used) = if chi2 <= GATE_CHI2 {
            let k: SMatrix<f64, 12, 6> = p_predicted.fixed_view::<12, 6>(0, 0) * s_inv;
            let mut ikh = M12::identity();
            let kh = ikh.fixed_view::<12, 6>(0, 0) - k;
            ikh.fixed_view_mut::<12, 6>(0, 0).copy_from(&kh);
            // Joseph's form keeps the covariance symmetric and positive.
            let p = ikh * p_predicted * ikh.transpose() + k * cov * k.transpose();
            (predicted.plus(&(k * y)), p, true)
        } else {
            self.refused += 1;
            (predicted, p_predicted, false)
        };
        let pf = last.p_filtered;
        let gain = pf
            * f.transpose()
            * p_predicted.try_inverse().ok_or("smoothing: the predicted covariance has no inverse")?;
        if let Some(back) = self.window.back_mut() {
            back.gain = gain;
        }
        self.window.push_back(Entry {
            tag,
            t_s,
            measured: used,
            filtered,
            p_filtered,
            predicted,
            p_predicted,
            gain: M12::zeros(),
        });
        self.release(t_s - self.lag_s);
        Ok(())
    }

    /// The next pose whose lag has passed, smoothed, if any.
    pub fn pop(&mut self) -> Option<TrackPose<T>> {
        self.ready.pop_front()
    }

    /// Gives out every pose still held (at the end of the video): smoothed over all frames.
    pub fn flush(&mut self) {
        self.release(f64::INFINITY);
    }

    fn start(&mut self, tag: T, t_s: f64, measured: State, cov: &M6) {
        // Nothing is known of the velocities yet: 1 m/s and 1 rad/s, one σ.
        let mut p = M12::identity();
        p.fixed_view_mut::<6, 6>(0, 0).copy_from(cov);
        self.window.push_back(Entry {
            tag,
            t_s,
            measured: true,
            filtered: measured,
            p_filtered: p,
            predicted: measured,
            p_predicted: p,
            gain: M12::zeros(),
        });
    }

    /// The constant-velocity prediction over `dt`, with its transition and process noise.
    fn predict(&self, x: &State, dt: f64) -> (State, M12, M12) {
        let turn = exp(&(x.w * dt));
        let next = State { r: x.r * turn, p: x.p + x.v * dt, v: x.v, w: x.w };
        let mut f = M12::identity();
        f.fixed_view_mut::<3, 3>(0, 6).copy_from(&(Matrix3::identity() * dt));
        f.fixed_view_mut::<3, 3>(3, 3).copy_from(&turn.transpose());
        f.fixed_view_mut::<3, 3>(3, 9).copy_from(&(Matrix3::identity() * dt));
        let mut q = M12::zeros();
        for (block, density) in [(0, self.motion.accel), (3, self.motion.angular_accel)] {
            for a in 0..3 {
                let (i, j) = (block + a, block + 6 + a);
                q[(i, i)] = density * dt.powi(3) / 3.0;
                q[(i, j)] = density * dt.powi(2) / 2.0;
                q[(j, i)] = density * dt.powi(2) / 2.0;
                q[(j, j)] = density * dt;
            }
        }
        (next, f, q)
    }

    /// Smooths back from the newest frame and gives out every frame measured before `until`.
    fn release(&mut self, until: f64) {
        let Some(newest) = self.window.back() else { return };
        // A microsecond's grace, so that a lag of whole frames is not one frame longer for
        // the rounding of their times.
        let count = self.window.iter().take_while(|e| e.t_s <= until + 1e-6).count();
        if count == 0 {
            return;
        }
        let (mut x, mut p) = (newest.filtered, newest.p_filtered);
        // Rauch–Tung–Striebel from the newest frame back to the oldest one given out.
        let n = self.window.len();
        let mut out: VecDeque<TrackPose<T>> = std::mem::take(&mut self.ready);
        let first_new = out.len();
        for k in (0..n).rev() {
            if k + 1 < n {
                let (e, next) = (&self.window[k], &self.window[k + 1]);
                let d = e.gain * x.minus(&next.predicted);
                let xs = e.filtered.plus(&d);
                let ps = e.p_filtered + e.gain * (p - next.p_predicted) * e.gain.transpose();
                (x, p) = (xs, ps);
            }
            if k < count {
                let e = &self.window[k];
                out.push_back(TrackPose {
                    tag: e.tag,
                    t_s: e.t_s,
                    rotation: x.r,
                    translation: x.p,
                    cov: p.fixed_view::<6, 6>(0, 0).into_owned(),
                    measured: e.measured,
                });
            }
        }
        // They were pushed newest first.
        out.make_contiguous()[first_new..].reverse();
        self.ready = out;
        self.window.drain(..count);
    }
}

/// A lag the smoother takes: more than 0 and at most 5 s (a window of 150 frames at 30 fps).
pub fn check_lag(lag_s: f64) -> Result<(), String> {
    if lag_s.is_finite() && lag_s > 0.0 && lag_s <= 5.0 {
        Ok(())
    } else {
        Err(format!("smoothing lag {lag_s} s: expected more than 0 and at most 5 seconds"))
    }
}

/// The rotation of rotation vector `w` (Rodrigues).
fn exp(w: &Vector3<f64>) -> Matrix3<f64> {
    nalgebra::Rotation3::new(*w).into_inner()
}

/// The rotation vector of `r`.
fn log(r: &Matrix3<f64>) -> Vector3<f64> {
    nalgebra::Rotation3::from_matrix_unchecked(*r).scaled_axis()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A board swinging smoothly in front of the camera: position and rotation vector are
    /// sums of sines, written here and not taken from the synthetic world.
    fn truth(t: f64) -> (Matrix3<f64>, Vector3<f64>) {
        let p = Vector3::new(0.3 * (1.1 * t).sin(), 0.2 * (0.7 * t + 0.5).sin(), 2.5 + 0.3 * (0.4 * t).sin());
        let w = Vector3::new(3.0 + 0.3 * (0.9 * t).sin(), 0.2 * (1.3 * t).cos(), 0.4 * (0.5 * t).sin());
        (exp(&w), p)
    }

    /// Gaussian draws from a 64-bit LCG, Box–Muller.
    struct Noise(u64);
    impl Noise {
        fn uniform(&mut self) -> f64 {
            self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((self.0 >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        }
        fn gauss(&mut self) -> f64 {
            (-2.0 * self.uniform().ln()).sqrt() * (std::f64::consts::TAU * self.uniform()).cos()
        }
    }

    /// Runs 60 s at 30 fps, measurement σ 3 mm and 0.3°; returns the raw and smoothed error
    /// vectors (t, r) with the smoothed covariances, and the largest lag seen.
    fn run(lag_s: f64) -> (Vec<SVector<f64, 6>>, Vec<(SVector<f64, 6>, M6)>, f64) {
        let (st, sr) = (0.003, 0.3f64.to_radians());
        let cov = M6::from_diagonal(&SVector::<f64, 6>::from([st * st, st * st, st * st, sr * sr, sr * sr, sr * sr]));
        let mut smoother = Smoother::new(lag_s, Motion::default(), 30.0).unwrap();
        let mut noise = Noise(7);
        let (mut raw, mut smoothed, mut worst_lag) = (Vec::new(), Vec::new(), 0.0f64);
        let err = |r: &Matrix3<f64>, p: &Vector3<f64>, t: f64| {
            let (rt, pt) = truth(t);
            let mut e = SVector::<f64, 6>::zeros();
            e.fixed_rows_mut::<3>(0).copy_from(&(p - pt));
            e.fixed_rows_mut::<3>(3).copy_from(&log(&(rt.transpose() * r)));
            e
        };
        for k in 0..1800 {
            let t = k as f64 / 30.0;
            let (rt, pt) = truth(t);
            let p = pt + Vector3::new(noise.gauss(), noise.gauss(), noise.gauss()) * st;
            let r = rt * exp(&(Vector3::new(noise.gauss(), noise.gauss(), noise.gauss()) * sr));
            raw.push(err(&r, &p, t));
            smoother.push(k, t, r, p, &rows(&cov)).unwrap();
            while let Some(out) = smoother.pop() {
                worst_lag = worst_lag.max(t - out.t_s);
                assert!(t - out.t_s >= lag_s - 1e-5, "given out {} s after, before its lag", t - out.t_s);
                smoothed.push((err(&out.rotation, &out.translation, out.t_s), out.cov));
            }
        }
        smoother.flush();
        while let Some(out) = smoother.pop() {
            smoothed.push((err(&out.rotation, &out.translation, out.t_s), out.cov));
        }
        (raw, smoothed, worst_lag)
    }

    #[test]
    fn the_smoothed_track_is_better_and_knows_its_error() {
        let (raw, smoothed, worst_lag) = run(0.2);
        assert_eq!(smoothed.len(), raw.len(), "every pose given out once");
        let rms = |v: &mut dyn Iterator<Item = f64>| {
            let (s, n) = v.fold((0.0, 0.0), |(s, n), x| (s + x * x, n + 1.0));
            (s / n).sqrt()
        };
        let (raw_t, raw_r) = (
            rms(&mut raw.iter().map(|e| e.fixed_rows::<3>(0).norm())),
            rms(&mut raw.iter().map(|e| e.fixed_rows::<3>(3).norm())),
        );
        let (sm_t, sm_r) = (
            rms(&mut smoothed.iter().map(|(e, _)| e.fixed_rows::<3>(0).norm())),
            rms(&mut smoothed.iter().map(|(e, _)| e.fixed_rows::<3>(3).norm())),
        );
        // Six frames after and the track before, under the default motion (a drone's
        // accelerations, far above this board's): the smoothed error must be well under the
        // raw one (measured: 0.68× and 0.64×).
        assert!(
            sm_t < 0.8 * raw_t && sm_r < 0.8 * raw_r,
            "raw {raw_t:.5} m {raw_r:.5} rad, smoothed {sm_t:.5} m {sm_r:.5} rad"
        );
        // NEES: eᵀ·P⁻¹·e averages 6 if the covariance is right. Neighbouring frames' errors
        // are correlated, so 1800 frames are worth far fewer samples: 6 ± 25 %.
        eprintln!("raw {raw_t:.5} m {raw_r:.5} rad, smoothed {sm_t:.5} m {sm_r:.5} rad");
        let nees = smoothed.iter().map(|(e, p)| (e.transpose() * p.try_inverse().unwrap() * e)[(0, 0)]).sum::<f64>()
            / smoothed.len() as f64;
        assert!((4.5..7.5).contains(&nees), "mean NEES {nees:.2}, expected 6");
        assert!(worst_lag <= 0.2 + 1e-5, "lag {worst_lag:.3} s");
    }

    #[test]
    fn a_mirror_pose_is_refused_and_a_gap_starts_afresh() {
        let cov = M6::identity() * 1e-6;
        let mut s = Smoother::new(0.1, Motion::default(), 30.0).unwrap();
        for k in 0..30 {
            let t = k as f64 / 30.0;
            let (r, p) = truth(t);
            // Frame 15 is the planar ambiguity's other pose: turned by 40° about x.
            let r = if k == 15 { r * exp(&Vector3::new(0.7, 0.0, 0.0)) } else { r };
            s.push(k, t, r, p, &rows(&cov)).unwrap();
        }
        assert_eq!(s.counts(), (1, 0));
        let (r, p) = truth(0.5);
        assert!(s.push(100, 0.5, r, p, &rows(&cov)).is_err(), "time going backwards is an error");
        let (r, p) = truth(3.0);
        s.push(99, 3.0, r, p, &rows(&cov)).unwrap();
        assert_eq!(s.counts(), (1, 1), "a 2 s gap restarts the track");
        s.flush();
        let out: Vec<_> = std::iter::from_fn(|| s.pop()).collect();
        assert_eq!(out.len(), 31);
        let fifteen = out.iter().find(|o| o.tag == 15).unwrap();
        let (rt, _) = truth(0.5);
        assert!(
            !fifteen.measured && log(&(rt.transpose() * fifteen.rotation)).norm() < 0.01,
            "the refused frame is the track's own pose"
        );
    }
}
