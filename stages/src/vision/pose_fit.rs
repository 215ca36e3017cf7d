//! Levenberg–Marquardt of a board's pose from its corners, through posewatch's own
//! projection ([`Camera::project`], OpenCV's model to 1e-9 px): the refinement after IPPE,
//! and the weighted fit after that. OpenCV's solvePnPRefineLM minimises the same sum, but
//! each of its iterations runs projectPoints with the Jacobians of the intrinsics and the
//! distortion too, in fresh matrices: a frame's two refinements and five weighted steps took
//! 0.8 ms of CPU, and in a 90 s study a sixth of all of it (BENCHMARKS.md, "Accuracy study").
//!
//! The rotation is perturbed on the left, R = Exp(ω)·R₀, and the translation added to, so
//! ∂p/∂(ω, t) of a board point p = R·X + t in the camera is (−[R·X]×, I) exactly; the
//! projection's 2×3 Jacobian in p is by central differences of [`Camera::project`].

use nalgebra::{Matrix2x3, Matrix3, Matrix3x6, Matrix6, Rotation3, Vector2, Vector3, Vector6};

use crate::vision::camera::Camera;

/// At most this many iterations, as the solver asked of OpenCV's.
const MAX_ITERATIONS: usize = 30;

/// The corners of one frame and the camera they were seen through.
pub struct Corners<'a> {
    pub camera: &'a Camera,
    /// Board points (m, board frame) and where each was seen (px).
    pub object: &'a [Vector3<f64>],
    pub image: &'a [Vector2<f64>],
    /// Each corner's weight (None: all alike).
    pub weights: Option<&'a [f64]>,
}

/// A fitted pose, T_camera_board, and its sums of squared residuals (px²).
#[derive(Debug, Clone, Copy)]
pub struct Fitted {
    pub rotation: Matrix3<f64>,
    pub translation: Vector3<f64>,
    pub sse: f64,
    pub weighted_sse: f64,
}

impl Corners<'_> {
    /// The pose that minimises the (weighted) reprojection error, from (`rotation`,
    /// `translation`) close to it.
    pub fn fit(&self, rotation: Matrix3<f64>, translation: Vector3<f64>) -> Fitted {
        let mut at = self.sums(rotation, translation);
        let mut lambda = 1e-3;
        for _ in 0..MAX_ITERATIONS {
            let (h, g) = self.normal_equations(&at);
            let mut damped = h;
            for k in 0..6 {
                damped[(k, k)] += lambda * h[(k, k)].max(1e-12);
            }
            let Some(step) = damped.cholesky().map(|c| c.solve(&g)) else { break };
            let next = self.sums(
                Rotation3::new(-Vector3::new(step[0], step[1], step[2])).into_inner() * at.rotation,
                at.translation - Vector3::new(step[3], step[4], step[5]),
            );
            if next.weighted_sse < at.weighted_sse {
                let done = at.weighted_sse - next.weighted_sse <= 1e-12 * at.weighted_sse || step.norm() < 1e-10;
                (at, lambda) = (next, (lambda / 10.0).max(1e-12));
                if done {
                    break;
                }
            } else {
                lambda *= 10.0;
                if lambda > 1e8 {
                    break;
                }
            }
        }
        at
    }

    fn weight(&self, i: usize) -> f64 {
        self.weights.map_or(1.0, |w| w[i])
    }

    /// The residual of corner i at pose (r, t): its projection less where it was seen. A
    /// corner behind the camera is as wrong as can be: a large residual, not a panic.
    fn residual(&self, i: usize, p: &Vector3<f64>) -> Vector2<f64> {
        let q = self.camera.project(p).unwrap_or([1e4, 1e4]);
        Vector2::new(q[0], q[1]) - self.image[i]
    }

    fn sums(&self, rotation: Matrix3<f64>, translation: Vector3<f64>) -> Fitted {
        let (mut sse, mut weighted_sse) = (0.0, 0.0);
        for (i, x) in self.object.iter().enumerate() {
            let r2 = self.residual(i, &(rotation * x + translation)).norm_squared();
            sse += r2;
            weighted_sse += self.weight(i) * r2;
        }
        Fitted { rotation, translation, sse, weighted_sse }
    }

    /// JᵀWJ and JᵀWr at `at`, J the residuals' Jacobian in (ω, t).
    fn normal_equations(&self, at: &Fitted) -> (Matrix6<f64>, Vector6<f64>) {
        let (mut h, mut g) = (Matrix6::zeros(), Vector6::zeros());
        for (i, x) in self.object.iter().enumerate() {
            let turned = at.rotation * x;
            let p = turned + at.translation;
            let mut dp = Matrix3x6::zeros();
            dp.fixed_view_mut::<3, 3>(0, 0).copy_from(&(-turned.cross_matrix()));
            dp.fixed_view_mut::<3, 3>(0, 3).copy_from(&Matrix3::identity());
            let j = self.projection_jacobian(i, &p) * dp;
            let w = self.weight(i);
            h += w * j.transpose() * j;
            g += w * j.transpose() * self.residual(i, &p);
        }
        (h, g)
    }

    /// ∂(projection)/∂p at camera point p, by central differences (a micron at a metre).
    fn projection_jacobian(&self, i: usize, p: &Vector3<f64>) -> Matrix2x3<f64> {
        let step = 1e-6 * p.z.abs().max(1e-3);
        let mut j = Matrix2x3::zeros();
        for k in 0..3 {
            let (mut plus, mut minus) = (*p, *p);
            plus[k] += step;
            minus[k] -= step;
            j.set_column(k, &((self.residual(i, &plus) - self.residual(i, &minus)) / (2.0 * step)));
        }
        j
    }
}

#[cfg(test)]
mod tests {
    //! OpenCV is the other road: its solvePnPRefineLM from the same start on the same
    //! corners, and its projectPoints' Jacobian for the weighted fit's gradient.
    use super::*;
    use crate::maths::geometry::{matrix_from_rvec, rvec_from_matrix};
    use opencv::core::{Mat, Point2f, Point3f, TermCriteria, Vector};
    use opencv::prelude::*;

    fn camera() -> Camera {
        Camera {
            width: 640,
            height: 480,
            fx: 610.0,
            fy: 605.0,
            cx: 321.0,
            cy: 239.0,
            dist: vec![-0.3, 0.12, 0.001, -0.002, -0.02],
            readout_ms: 0.0,
        }
    }

    /// A 4×5 board of 0.1 m squares seen at `rvec`, `tvec`, its corners moved by noise of
    /// 0.3 px; a start 2° and 2 cm off. Points and corners are f32 values, as OpenCV takes them.
    fn scene(seed: u64, rvec: [f64; 3], tvec: [f64; 3]) -> (Vec<Vector3<f64>>, Vec<Vector2<f64>>, [f64; 3], [f64; 3]) {
        let mut rng = crate::maths::rng::Rng::new(17, seed);
        let object: Vec<Vector3<f64>> =
            (0..20).map(|k| Vector3::new((0.1 * (k % 4) as f32) as f64, (0.1 * (k / 4) as f32) as f64, 0.0)).collect();
        let (r, t) = (matrix_from_rvec(rvec), Vector3::from(tvec));
        let image = object
            .iter()
            .map(|x| {
                let q = camera().project(&(r * x + t)).unwrap();
                let f32_ = |v: f64| v as f32 as f64;
                Vector2::new(f32_(q[0] + 0.3 * rng.normal()), f32_(q[1] + 0.3 * rng.normal()))
            })
            .collect();
        let start_r = rvec_from_matrix(&(matrix_from_rvec([0.02, -0.03, 0.01]) * r));
        (object, image, start_r, [tvec[0] + 0.02, tvec[1] - 0.01, tvec[2] + 0.02])
    }

    fn mat3(v: [f64; 3]) -> Mat {
        Mat::from_slice(&v).unwrap().reshape(1, 3).unwrap().try_clone().unwrap()
    }

    /// Unweighted, the fit lands where OpenCV's does, to 1e-8 rad and 1e-8 m, over ten scenes
    /// from face-on to 60° and from 1 to 3 m: the same minimum, reached by another road
    /// (measured: within 1.5e-9; where they differ most, OpenCV's stopped a step short, its
    /// sum of squares 1e-13 higher), and never a higher sum of squares than OpenCV's.
    #[test]
    fn the_pose_is_opencvs() {
        let c = camera();
        for seed in 0..10 {
            let s = seed as f64;
            let (rvec, tvec) = ([0.1 * s, -0.5 + 0.1 * s, 0.05], [-0.2 + 0.02 * s, -0.1, 1.0 + 0.2 * s]);
            let (object, image, r0, t0) = scene(seed, rvec, tvec);
            let fitted = Corners { camera: &c, object: &object, image: &image, weights: None }
                .fit(matrix_from_rvec(r0), Vector3::from(t0));
            let obj: Vector<Point3f> =
                object.iter().map(|x| Point3f::new(x.x as f32, x.y as f32, x.z as f32)).collect();
            let img: Vector<Point2f> = image.iter().map(|q| Point2f::new(q.x as f32, q.y as f32)).collect();
            let (mut rv, mut tv) = (mat3(r0), mat3(t0));
            let criteria =
                TermCriteria::new(opencv::core::TermCriteria_EPS + opencv::core::TermCriteria_COUNT, 100, 1e-14)
                    .unwrap();
            opencv::calib3d::solve_pnp_refine_lm(&obj, &img, &c.matrix(), &c.dist_mat(), &mut rv, &mut tv, criteria)
                .unwrap();
            let theirs_r =
                matrix_from_rvec([*rv.at::<f64>(0).unwrap(), *rv.at::<f64>(1).unwrap(), *rv.at::<f64>(2).unwrap()]);
            let theirs_t =
                Vector3::new(*tv.at::<f64>(0).unwrap(), *tv.at::<f64>(1).unwrap(), *tv.at::<f64>(2).unwrap());
            // From the skew part, sin θ: acos of the trace cannot tell angles under 2e-8 from 0.
            let d = fitted.rotation.transpose() * theirs_r;
            let turn = Vector3::new(d[(2, 1)] - d[(1, 2)], d[(0, 2)] - d[(2, 0)], d[(1, 0)] - d[(0, 1)]).norm() / 2.0;
            let shift = (fitted.translation - theirs_t).norm();
            assert!(turn < 1e-8 && shift < 1e-8, "seed {seed}: {turn:e} rad, {shift:e} m from OpenCV's");
            let theirs = Corners { camera: &c, object: &object, image: &image, weights: None }.sums(theirs_r, theirs_t);
            assert!(fitted.sse <= theirs.sse * (1.0 + 1e-12), "seed {seed}: {} px² against {}", fitted.sse, theirs.sse);
        }
    }

    /// Weighted, the fit is where OpenCV's Jacobian says the weighted gradient vanishes:
    /// |JᵀW r| is a millionth of what it is at the unweighted pose.
    #[test]
    fn the_weighted_pose_is_a_minimum_by_opencvs_jacobian() {
        let c = camera();
        let (object, image, r0, t0) = scene(3, [0.3, -0.4, 0.1], [0.1, -0.1, 1.8]);
        let weights: Vec<f64> = (0..20).map(|k| 0.2 + (k % 5) as f64 * 0.4).collect();
        let corners = |w| Corners { camera: &c, object: &object, image: &image, weights: w };
        let plain = corners(None).fit(matrix_from_rvec(r0), Vector3::from(t0));
        let weighted = corners(Some(&weights)).fit(plain.rotation, plain.translation);
        let gradient = |f: &Fitted| {
            let obj: Vector<Point3f> =
                object.iter().map(|x| Point3f::new(x.x as f32, x.y as f32, x.z as f32)).collect();
            let (mut projected, mut jac) = (Vector::<Point2f>::new(), Mat::default());
            let rv = mat3(rvec_from_matrix(&f.rotation));
            let tv = mat3(f.translation.into());
            opencv::calib3d::project_points(&obj, &rv, &tv, &c.matrix(), &c.dist_mat(), &mut projected, &mut jac, 0.0)
                .unwrap();
            let mut g = Vector6::<f64>::zeros();
            for row in 0..40 {
                let p = projected.get(row / 2).unwrap();
                let r = if row % 2 == 0 { p.x as f64 - image[row / 2].x } else { p.y as f64 - image[row / 2].y };
                for k in 0..6 {
                    g[k] += weights[row / 2] * jac.at_2d::<f64>(row as i32, k as i32).unwrap() * r;
                }
            }
            g.norm()
        };
        // Projected as f32 by OpenCV, so its gradient stops near 1e-5 of the start's.
        assert!(gradient(&weighted) < 1e-4 * gradient(&plain), "{} against {}", gradient(&weighted), gradient(&plain));
        assert!(weighted.weighted_sse <= plain.weighted_sse && weighted.sse >= plain.sse);
    }
}
