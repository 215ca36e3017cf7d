//! The pose of a board seen through a rolling shutter. Row y of the sensor is read out at
//! δt(y) = (y + ½ − H/2)·ρ/H after the middle row (ρ the readout, H the rows), so a moving
//! board's corners are each seen at another instant and a global-shutter solve fits a
//! sheared board: at 30–85 °/s and ρ = 25 ms that is the largest error of a webcam's pose
//! (BENCHMARKS.md, "The field camera"). Here the board moves at a constant velocity over the
//! frame: R(δt) = Exp(ω·δt)·R₀ and t(δt) = t₀ + v·δt in the camera's frame, and the pose
//! (R₀, t₀) at the middle row's instant, the instant a frame's time describes, is solved
//! jointly with (ω, v) from the one frame's corners: 12 unknowns from 2N ≥ 12 residuals,
//! by Levenberg–Marquardt from the global-shutter pose and no motion.
//!
//! One frame does not pin the motion down: a board sliding sideways shears its image, and a
//! shear is nearly what a slightly other pose of a planar board looks like, so a family of
//! (pose, velocity) pairs fits the corners to 10⁻⁷ px² and its poses differ by tenths of a
//! millimetre (the unit test below). The track does: the velocity between the last two
//! poses, where they are recent, is the motion's prior (σ 3 rad/s, 1 m/s: a hand that
//! lingers and rushes changes its speed by that much in the frame and a half the difference
//! lags; σ 1 rad/s, 0.3 m/s made the median error on ten hand-held field sessions 1.1 mm
//! against 0.6 mm without a track); without them a zero-mean prior (σ 3 rad/s, 3 m/s) only
//! keeps the family from wandering.

use nalgebra::{Matrix3, Rotation3, SMatrix, SVector, Vector3};

use crate::maths::geometry::{matrix_from_rvec, rvec_from_matrix};
use crate::vision::camera::Camera;

type Params = SVector<f64, 12>;

/// The prior's σ of the angular (rad/s) and linear (m/s) velocity, from the track and
/// without one.
const TRACK_SIGMA: [f64; 2] = [3.0, 1.0];
const FREE_SIGMA: [f64; 2] = [3.0, 3.0];
/// The longest time between two poses whose difference is a velocity, seconds.
const TRACK_GAP_S: f64 = 0.1;
/// The corner noise the prior is weighed against, pixels (a typical σ of a corner).
const PIXEL_SIGMA: f64 = 0.2;

pub struct RollingShutter {
    camera: Camera,
    /// Readout per row, seconds.
    per_row_s: f64,
    /// This frame's corners: board point, observation, weight, and time from the middle row.
    object: Vec<Vector3<f64>>,
    image: Vec<[f64; 2]>,
    weights: Vec<f64>,
    dt: Vec<f64>,
    /// The last frame's velocity: ω (rad/s) and v (m/s), camera frame.
    pub velocity: [f64; 6],
    /// The last two poses solved (time, R, t), for the velocity's prior.
    track: [Option<(f64, Matrix3<f64>, Vector3<f64>)>; 2],
    /// This frame's prior: its mean (ω, v) and σ.
    prior: (Params, [f64; 2]),
}

impl RollingShutter {
    /// None for a camera with a global shutter (no `readout_ms` in its file).
    pub fn new(camera: &Camera, corners: usize) -> Option<RollingShutter> {
        (camera.readout_ms > 0.0).then(|| RollingShutter {
            camera: camera.clone(),
            per_row_s: camera.readout_ms / 1e3 / camera.height as f64,
            object: Vec::with_capacity(corners),
            image: Vec::with_capacity(corners),
            weights: Vec::with_capacity(corners),
            dt: Vec::with_capacity(corners),
            velocity: [0.0; 6],
            track: [None, None],
            prior: (Params::zeros(), FREE_SIGMA),
        })
    }

    /// The pose at the middle row's instant of a frame at `t_s` (seconds; None: not part of
    /// a track), from a global-shutter pose (`rvec`, `tvec`, T_camera_board, overwritten) and
    /// the corners (board point, pixel, weight). Returns the residuals' sum of squares,
    /// unweighted and weighted, px².
    pub fn solve(
        &mut self,
        corners: impl Iterator<Item = ([f64; 3], [f64; 2], f64)>,
        t_s: Option<f64>,
        rvec: &mut [f64; 3],
        tvec: &mut [f64; 3],
    ) -> (f64, f64) {
        self.object.clear();
        self.image.clear();
        self.weights.clear();
        self.dt.clear();
        let middle = self.camera.height as f64 / 2.0;
        for (p, q, w) in corners {
            self.object.push(Vector3::from(p));
            self.image.push(q);
            self.weights.push(w);
            self.dt.push((q[1] + 0.5 - middle) * self.per_row_s);
        }
        self.prior = self.prior_at(t_s);
        let (r0, t0) = (matrix_from_rvec(*rvec), Vector3::from(*tvec));
        let mut start = Params::zeros();
        start.fixed_rows_mut::<6>(6).copy_from(&self.prior.0.fixed_rows::<6>(6));
        let x = self.minimise(start, &r0, &t0);
        let (r, t) = at_middle(&x, &r0, &t0);
        *rvec = rvec_from_matrix(&r);
        *tvec = t.into();
        self.velocity = [x[6], x[7], x[8], x[9], x[10], x[11]];
        self.track = match t_s {
            Some(now) => [self.track[1], Some((now, r, t))],
            None => [None, None],
        };
        self.sums(&x, &r0, &t0)
    }

    /// The motion's prior at `t_s`: the velocity between the last two poses where both are
    /// within [`TRACK_GAP_S`] of each other and of this frame, else none.
    fn prior_at(&self, t_s: Option<f64>) -> (Params, [f64; 2]) {
        let mut mean = Params::zeros();
        let (Some(now), [Some((t1, r1, p1)), Some((t2, r2, p2))]) = (t_s, &self.track) else {
            return (mean, FREE_SIGMA);
        };
        let dt = t2 - t1;
        if !(dt > 0.0 && dt <= TRACK_GAP_S && now > *t2 && now - t2 <= TRACK_GAP_S) {
            return (mean, FREE_SIGMA);
        }
        let omega = Rotation3::from_matrix_unchecked(r2 * r1.transpose()).scaled_axis() / dt;
        let v = (p2 - p1) / dt;
        // Faster than anything a hand or a drone does: a planar flip between the two, not motion.
        if omega.norm() > 10.0 || v.norm() > 5.0 {
            return (mean, FREE_SIGMA);
        }
        mean.fixed_rows_mut::<3>(6).copy_from(&omega);
        mean.fixed_rows_mut::<3>(9).copy_from(&v);
        (mean, TRACK_SIGMA)
    }

    /// Levenberg–Marquardt over (δr, δt₀, ω, v) from the global pose and the prior's motion:
    /// a few iterations, the shear being a small correction to a pose already close.
    fn minimise(&self, start: Params, r0: &Matrix3<f64>, t0: &Vector3<f64>) -> Params {
        let mut x = start;
        let mut cost = self.cost(&x, r0, t0);
        let mut lambda = 1e-3;
        for _ in 0..20 {
            let (jtj, jtr) = self.normal_equations(&x, r0, t0);
            let mut damped = jtj;
            for k in 0..12 {
                damped[(k, k)] += lambda * jtj[(k, k)].max(1e-9);
            }
            let Some(step) = damped.cholesky().map(|c| c.solve(&jtr)) else { break };
            let next = x - step;
            let c = self.cost(&next, r0, t0);
            if c < cost {
                let done = (cost - c) < 1e-12 * cost.max(1e-12) || step.norm() < 1e-10;
                (x, cost, lambda) = (next, c, (lambda / 10.0).max(1e-9));
                if done {
                    break;
                }
            } else {
                lambda *= 10.0;
                if lambda > 1e6 {
                    break;
                }
            }
        }
        x
    }

    /// JᵀWJ and JᵀWr of the weighted residuals and the prior, J by central differences
    /// (each displaced parameter vector's pose made once, for all the corners).
    fn normal_equations(&self, x: &Params, r0: &Matrix3<f64>, t0: &Vector3<f64>) -> (SMatrix<f64, 12, 12>, Params) {
        let (mut jtj, mut jtr) = (SMatrix::<f64, 12, 12>::zeros(), Params::zeros());
        let step = |k: usize| if k < 6 { 1e-7 } else { 1e-4 };
        let displaced: [(At, At); 12] = std::array::from_fn(|k| {
            let (mut plus, mut minus) = (*x, *x);
            plus[k] += step(k);
            minus[k] -= step(k);
            (At::of(&plus, r0, t0), At::of(&minus, r0, t0))
        });
        let here = At::of(x, r0, t0);
        for i in 0..self.object.len() {
            let r = self.residual(i, &here);
            let mut j = SMatrix::<f64, 2, 12>::zeros();
            for (k, (plus, minus)) in displaced.iter().enumerate() {
                j.set_column(k, &((self.residual(i, plus) - self.residual(i, minus)) / (2.0 * step(k))));
            }
            let w = self.weights[i] / (PIXEL_SIGMA * PIXEL_SIGMA);
            jtj += w * j.transpose() * j;
            jtr += w * j.transpose() * r;
        }
        let (mean, sigma) = &self.prior;
        for k in 6..12 {
            let s = sigma[(k - 6) / 3];
            jtj[(k, k)] += 1.0 / (s * s);
            jtr[k] += (x[k] - mean[k]) / (s * s);
        }
        (jtj, jtr)
    }

    fn cost(&self, x: &Params, r0: &Matrix3<f64>, t0: &Vector3<f64>) -> f64 {
        let (_, weighted) = self.sums(x, r0, t0);
        let (mean, sigma) = &self.prior;
        let prior = (6..12).map(|k| ((x[k] - mean[k]) / sigma[(k - 6) / 3]).powi(2)).sum::<f64>();
        weighted / (PIXEL_SIGMA * PIXEL_SIGMA) + prior
    }

    fn sums(&self, x: &Params, r0: &Matrix3<f64>, t0: &Vector3<f64>) -> (f64, f64) {
        let at = At::of(x, r0, t0);
        (0..self.object.len()).fold((0.0, 0.0), |(s, ws), i| {
            let r2 = self.residual(i, &at).norm_squared();
            (s + r2, ws + self.weights[i] * r2)
        })
    }

    /// Corner i's projection at its row's instant, less where it was seen, pixels.
    fn residual(&self, i: usize, at: &At) -> SVector<f64, 2> {
        let dt = self.dt[i];
        let p = Rotation3::new(at.omega * dt) * (at.r * self.object[i]) + at.t + at.v * dt;
        // A corner behind the camera is as wrong as can be: a large residual, not a panic.
        let q = self.camera.project(&p).unwrap_or([1e4, 1e4]);
        SVector::<f64, 2>::new(q[0] - self.image[i][0], q[1] - self.image[i][1])
    }
}

/// The board's pose at the middle instant and its velocity, for one parameter vector.
struct At {
    r: Matrix3<f64>,
    t: Vector3<f64>,
    omega: Vector3<f64>,
    v: Vector3<f64>,
}

impl At {
    fn of(x: &Params, r0: &Matrix3<f64>, t0: &Vector3<f64>) -> At {
        let (r, t) = at_middle(x, r0, t0);
        At { r, t, omega: Vector3::new(x[6], x[7], x[8]), v: Vector3::new(x[9], x[10], x[11]) }
    }
}

/// The pose at the middle instant for parameters x: R = Exp(δr)·R₀, t = t₀ + δt₀.
fn at_middle(x: &Params, r0: &Matrix3<f64>, t0: &Vector3<f64>) -> (Matrix3<f64>, Vector3<f64>) {
    (Rotation3::new(Vector3::new(x[0], x[1], x[2])).into_inner() * r0, t0 + Vector3::new(x[3], x[4], x[5]))
}

#[cfg(test)]
mod tests {
    //! Corners seen through a rolling shutter, made by hand: each corner is where the moving
    //! board puts it at its own row's instant, found by iterating y ← y(δt(y)) (a contraction:
    //! the board moves a fraction of a pixel per row). The solver must return the pose at the
    //! middle row's instant, from a start off by what a global-shutter solve is off.
    use super::*;

    fn camera(readout_ms: f64) -> Camera {
        Camera {
            width: 640,
            height: 480,
            fx: 554.3,
            fy: 554.3,
            cx: 320.0,
            cy: 240.0,
            dist: vec![-0.08, 0.03, 0.0, 0.0, 0.0],
            readout_ms,
        }
    }

    /// A 4×5 board of 0.1 m squares at 1 m, tilted, turning at 62 °/s about its corner and
    /// swept sideways at 1.1 m/s, as a hand does: rows ±9 ms from the middle see it ~5 px apart.
    fn scene() -> (Matrix3<f64>, Vector3<f64>, Vector3<f64>, Vector3<f64>, Vec<[f64; 3]>) {
        let r0 = Rotation3::from_euler_angles(0.3, -0.2, 0.1).into_inner();
        let t0 = Vector3::new(-0.15, -0.2, 1.0);
        let omega = Vector3::new(0.3, 1.0, 0.2);
        let v = Vector3::new(1.0, -0.3, 0.2);
        let board = (0..20).map(|k| [(k % 4) as f64 * 0.1, (k / 4) as f64 * 0.1, 0.0]).collect();
        (r0, t0, omega, v, board)
    }

    fn observe(
        c: &Camera,
        r0: &Matrix3<f64>,
        t0: &Vector3<f64>,
        omega: &Vector3<f64>,
        v: &Vector3<f64>,
        x: &[f64; 3],
    ) -> [f64; 2] {
        let per_row = c.readout_ms / 1e3 / c.height as f64;
        let mut y = c.cy;
        let mut q = [0.0; 2];
        for _ in 0..50 {
            let dt = (y + 0.5 - c.height as f64 / 2.0) * per_row;
            let p = Rotation3::new(omega * dt) * (r0 * Vector3::from(*x)) + t0 + v * dt;
            q = c.project(&p).unwrap();
            y = q[1];
        }
        q
    }

    /// The error of a solve of the frame at `t` (the scene moved on by t at its velocity),
    /// from a start off by what a global-shutter fit is off: (m, rad, residuals px², shear px).
    fn solve_at(rs: &mut RollingShutter, t: f64, in_track: bool) -> (f64, f64, f64, f64) {
        let c = camera(30.0);
        let (r0, t0, omega, v, board) = scene();
        let (r0, t0) = (Rotation3::new(omega * t).into_inner() * r0, t0 + v * t);
        let seen: Vec<[f64; 2]> = board.iter().map(|x| observe(&c, &r0, &t0, &omega, &v, x)).collect();
        let shear = board.iter().zip(&seen).map(|(x, q)| {
            let p = c.project(&(r0 * Vector3::from(*x) + t0)).unwrap();
            ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt()
        });
        let shear = shear.fold(0.0, f64::max);
        let mut rvec = rvec_from_matrix(&(Rotation3::new(Vector3::new(0.01, -0.015, 0.005)).into_inner() * r0));
        let mut tvec = [t0.x + 0.01, t0.y - 0.008, t0.z + 0.015];
        let (sse, _) =
            rs.solve(board.iter().zip(&seen).map(|(x, q)| (*x, *q, 1.0)), in_track.then_some(t), &mut rvec, &mut tvec);
        let angle = (matrix_from_rvec(rvec).transpose() * r0).trace();
        let angle = ((angle - 1.0) / 2.0).clamp(-1.0, 1.0).acos();
        ((Vector3::from(tvec) - t0).norm(), angle, sse, shear)
    }

    /// A frame alone fits to 3·10⁻⁴ px² (its weak prior pulling) yet leaves the pose within
    /// the family that shears alike (0.6 mm, 3.3 mrad here, against the start's 2 cm and
    /// 19 mrad); in a track, the motion between the last two poses pins it down, frame by
    /// frame's pose: 10 µm at the seventh frame, 0.2 µm at the twelfth, as each velocity
    /// comes from better poses.
    #[test]
    fn the_pose_at_the_middle_row_is_recovered_from_a_sheared_board() {
        let mut rs = RollingShutter::new(&camera(30.0), 20).unwrap();
        let (dt, angle, sse, shear) = solve_at(&mut rs, 0.0, false);
        assert!(shear > 3.0, "the shear is {shear:.2} px: too small to test anything");
        assert!(sse < 1e-3, "residuals {sse:.2e} px²");
        assert!(dt < 1e-3 && angle < 5e-3, "alone: off by {:.1} µm and {:.1} µrad", dt * 1e6, angle * 1e6);
        for k in 0..12 {
            let (dt, angle, sse, _) = solve_at(&mut rs, k as f64 / 30.0, true);
            if k >= 6 {
                assert!(
                    dt < 15e-6 && angle < 50e-6,
                    "frame {k} in a track: off by {:.2} µm and {:.2} µrad",
                    dt * 1e6,
                    angle * 1e6
                );
            }
            if k == 11 {
                assert!(
                    sse < 1e-10 && dt < 1e-6 && angle < 2e-6,
                    "frame {k}: off by {:.2} µm and {:.2} µrad, residuals {sse:.1e} px²",
                    dt * 1e6,
                    angle * 1e6
                );
                let (_, _, omega, v, _) = scene();
                let got = rs.velocity;
                assert!(
                    (Vector3::new(got[0], got[1], got[2]) - omega).norm() < 1e-3
                        && (Vector3::new(got[3], got[4], got[5]) - v).norm() < 1e-3,
                    "velocity {got:?}"
                );
            }
        }
    }

    #[test]
    fn a_global_shutter_camera_has_no_rolling_solve() {
        assert!(RollingShutter::new(&camera(0.0), 20).is_none());
    }
}
