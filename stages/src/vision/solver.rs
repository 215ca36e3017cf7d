//! The board's pose from its corners, T_camera_board, with a covariance per frame.
//!
//! The default, `ippe-lm`, answers the planar ambiguity that makes OpenCV's default ITERATIVE
//! solver flip on a small board at range: a plane seen from afar has two poses that
//! reproject almost equally well (mirror images about the line of sight). IPPE returns both;
//! each is refined by Levenberg–Marquardt (solvePnPRefineLM); in a video the branch that
//! reprojects better over the last frames wins ([`super::branches`]), in a photograph the
//! lower reprojection error.

use nalgebra::{Matrix6, SMatrix};
use opencv::calib3d;
use opencv::core::{Mat, Point2f, Point3f, TermCriteria, Vector, CV_64F};
use opencv::prelude::*;

use super::branches::Branches;
use super::cv;
use super::rolling::RollingShutter;
use crate::maths::geometry::{euler_from_matrix, matrix_from_rvec};
use crate::messages::{Pose, SourceTag};
use crate::vision::board::Board;
use crate::vision::camera::Camera;

/// How the pose is solved from the corners: IPPE refined by Levenberg–Marquardt (the
/// default), or one of OpenCV's solvePnP methods as it is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Solver {
    IppeLm,
    Iterative,
    Ippe,
    Sqpnp,
}

/// Each solver as a graph file and the command line name it; the first is the default.
pub const SOLVERS: &[(&str, Solver)] =
    &[("ippe-lm", Solver::IppeLm), ("iterative", Solver::Iterative), ("ippe", Solver::Ippe), ("sqpnp", Solver::Sqpnp)];

/// Fewest corners for a pose: 4 fix it, 6 leave 6 degrees of freedom to estimate its noise.
pub const MIN_CORNERS: usize = 6;

/// A solved pose: T_camera_board.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Solved {
    pub rvec: [f64; 3],
    pub tvec: [f64; 3],
    pub euler: [f64; 3],
    pub reproj_rms_px: f64,
    /// Covariance of the pose's error in the study's terms (tx, ty, tz in m in the camera
    /// frame; roll, pitch, yaw in rad of R⁻¹·R', a perturbation in the board frame),
    /// row-major: (JᵀWJ)⁻¹σ̂² from the reprojection Jacobian, W the corners' weights (1/σ²
    /// of each, relative) and σ̂² the weighted residual variance per coordinate.
    pub cov: [f64; 36],
    /// True if continuity chose the IPPE pose with the higher reprojection error in this frame.
    pub by_continuity: bool,
}

impl Solved {
    /// The pose message of frame `tag`, solved from `n_corners` corners.
    pub fn pose(&self, tag: SourceTag, n_corners: u32) -> Pose {
        let (tvec, rvec, euler, cov) = (self.tvec, self.rvec, self.euler, self.cov);
        Pose { tag, found: 1, n_corners, tvec, rvec, euler, reproj_rms_px: self.reproj_rms_px, cov }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Method {
    IppeLm,
    Plain(i32),
}

pub struct PnpSolver {
    method: Method,
    /// Every corner of the board, by lattice index; and those seen in this frame.
    board_points: Vec<Point3f>,
    object: Vector<Point3f>,
    /// Each corner's weight, 1/σ² relative to the frame's mean (all 1 without σs).
    weights: Vec<f64>,
    weighted: bool,
    k: Mat,
    dist: Mat,
    image: Vector<Point2f>,
    rvecs: Vector<Mat>,
    tvecs: Vector<Mat>,
    rvec: Mat,
    tvec: Mat,
    projected: Vector<Point2f>,
    jacobian: Mat,
    branches: Branches,
    max_rms_px: f64,
    /// For a rolling-shutter camera: the pose at the middle row's instant, after the global one.
    rolling: Option<RollingShutter>,
}

/// How the solver works: its method, its memory, and the worst fit it accepts.
#[derive(Debug, Clone, PartialEq)]
pub struct SolverOptions {
    pub solver: Solver,
    /// How long a pose guides the choice between the two planar poses, seconds (0: never).
    pub continuity_s: f64,
    /// Poses that reproject worse than this (RMS, pixels) are refused: a grid found one row
    /// off, or one that takes an occluder's edge for squares, fits at 1.4–2 px where a true one
    /// fits at 0.1–0.3 px (OpenCV's sample photographs: 0.18–0.26 px).
    pub max_rms_px: f64,
}

impl SolverOptions {
    pub fn new(solver: Solver) -> SolverOptions {
        SolverOptions { solver, continuity_s: 0.0, max_rms_px: 1.0 }
    }
}

impl PnpSolver {
    pub fn new(camera: &Camera, board: &Board, options: &SolverOptions) -> Result<PnpSolver, String> {
        let memory_s = options.continuity_s;
        if !(memory_s.is_finite() && memory_s >= 0.0) {
            return Err(format!("continuity {memory_s} s: expected zero or more seconds"));
        }
        if !(options.max_rms_px.is_finite() && options.max_rms_px > 0.0) {
            return Err(format!("max_rms_px {}: expected a positive number of pixels", options.max_rms_px));
        }
        let method = match options.solver {
            Solver::IppeLm => Method::IppeLm,
            Solver::Iterative => Method::Plain(calib3d::SOLVEPNP_ITERATIVE),
            Solver::Ippe => Method::Plain(calib3d::SOLVEPNP_IPPE),
            Solver::Sqpnp => Method::Plain(calib3d::SOLVEPNP_SQPNP),
        };
        let board_points = (0..board.corners())
            .map(|k| {
                let p = board.object_point(k);
                Point3f::new(p[0] as f32, p[1] as f32, p[2] as f32)
            })
            .collect();
        let zeros = || Mat::zeros(3, 1, CV_64F).and_then(|m| m.to_mat()).map_err(cv);
        Ok(PnpSolver {
            method,
            board_points,
            object: Vector::with_capacity(board.corners()),
            weights: Vec::with_capacity(board.corners()),
            weighted: false,
            k: camera.matrix(),
            dist: camera.dist_mat(),
            image: Vector::with_capacity(board.corners()),
            rvecs: Vector::new(),
            tvecs: Vector::new(),
            rvec: zeros()?,
            tvec: zeros()?,
            projected: Vector::with_capacity(board.corners()),
            jacobian: Mat::default(),
            branches: Branches::new(memory_s),
            max_rms_px: options.max_rms_px,
            rolling: RollingShutter::new(camera, board.corners()),
        })
    }

    /// Solves the pose of corners seen at `t_s` (seconds in the source, for continuity);
    /// `ids` are their lattice indices on the board, `sigma` their standard deviations in
    /// pixels (empty, or 0 where not known: equal weights).
    pub fn solve(&mut self, corners: &[[f32; 2]], ids: &[u16], sigma: &[f32], t_s: f64) -> Result<Solved, String> {
        self.take(corners, ids, sigma)?;
        let by_continuity = match self.method {
            Method::IppeLm => self.ippe_lm(t_s)?,
            Method::Plain(flags) => {
                let ok = calib3d::solve_pnp(
                    &self.object,
                    &self.image,
                    &self.k,
                    &self.dist,
                    &mut self.rvec,
                    &mut self.tvec,
                    false,
                    flags,
                )
                .map_err(cv)?;
                if !ok {
                    return Err("solvePnP found no pose".into());
                }
                false
            }
        };
        self.reweigh()?;
        let residuals = self.unshear(Some(t_s))?;
        self.solved(by_continuity, residuals)
    }

    /// Takes one frame's corners, their board points and their weights.
    fn take(&mut self, corners: &[[f32; 2]], ids: &[u16], sigma: &[f32]) -> Result<(), String> {
        if corners.len() != ids.len() || corners.len() < MIN_CORNERS {
            return Err(format!(
                "{} corners with {} ids: a pose needs at least {MIN_CORNERS}, each with its id",
                corners.len(),
                ids.len()
            ));
        }
        if !sigma.is_empty() && sigma.len() != corners.len() {
            return Err(format!(
                "{} corners with {} σs: expected one σ per corner, or none",
                corners.len(),
                sigma.len()
            ));
        }
        self.image.clear();
        self.object.clear();
        for (c, id) in corners.iter().zip(ids) {
            let p = self
                .board_points
                .get(*id as usize)
                .ok_or_else(|| format!("corner id {id} is not on a board of {} corners", self.board_points.len()))?;
            self.object.push(*p);
            self.image.push(Point2f::new(c[0], c[1]));
        }
        self.weigh(sigma);
        Ok(())
    }

    /// The pose now in `rvec`, `tvec`, with its covariance, if it fits well enough;
    /// `residuals`, the sums of squares of a model other than the global pose's.
    fn solved(&mut self, by_continuity: bool, residuals: Option<(f64, f64)>) -> Result<Solved, String> {
        let (rvec, tvec) = (vec3(&self.rvec)?, vec3(&self.tvec)?);
        let r = matrix_from_rvec(rvec);
        let (sse, cov) = self.covariance(rvec, residuals)?;
        let rms = (sse / self.image.len() as f64).sqrt();
        if rms > self.max_rms_px {
            return Err(format!(
                "reprojection RMS {rms:.2} px is above {} px: the corners do not fit the board",
                self.max_rms_px
            ));
        }
        Ok(Solved { rvec, tvec, euler: euler_from_matrix(&r), reproj_rms_px: rms, cov, by_continuity })
    }

    /// The pose of corners near a known one (`rvec`, `tvec`, T_camera_board): Levenberg–
    /// Marquardt from it alone, with no search and no choice between planar poses, as when
    /// the same detections are solved again through a slightly different camera.
    pub fn refine(
        &mut self,
        corners: &[[f32; 2]],
        ids: &[u16],
        sigma: &[f32],
        rvec: [f64; 3],
        tvec: [f64; 3],
    ) -> Result<Solved, String> {
        self.take(corners, ids, sigma)?;
        for k in 0..3 {
            *self.rvec.at_mut::<f64>(k as i32).map_err(cv)? = rvec[k];
            *self.tvec.at_mut::<f64>(k as i32).map_err(cv)? = tvec[k];
        }
        calib3d::solve_pnp_refine_lm(
            &self.object,
            &self.image,
            &self.k,
            &self.dist,
            &mut self.rvec,
            &mut self.tvec,
            lm_criteria()?,
        )
        .map_err(cv)?;
        self.reweigh()?;
        let residuals = self.unshear(None)?;
        self.solved(false, residuals)
    }

    /// Through a rolling shutter, the global pose becomes the pose at the middle row's
    /// instant, solved with the board's motion over the frame; returns that model's residual
    /// sums (unweighted, weighted), which replace the global pose's. None with a global shutter.
    /// `t_s`: the frame's time in a track (None: a frame alone, as `refine` solves them).
    fn unshear(&mut self, t_s: Option<f64>) -> Result<Option<(f64, f64)>, String> {
        let Some(rolling) = self.rolling.as_mut() else { return Ok(None) };
        let (mut rvec, mut tvec) = (vec3(&self.rvec)?, vec3(&self.tvec)?);
        let corners = self
            .object
            .iter()
            .zip(self.image.iter())
            .zip(&self.weights)
            .map(|((p, q), w)| ([p.x as f64, p.y as f64, p.z as f64], [q.x as f64, q.y as f64], *w));
        let sums = rolling.solve(corners, t_s, &mut rvec, &mut tvec);
        for k in 0..3 {
            *self.rvec.at_mut::<f64>(k as i32).map_err(cv)? = rvec[k];
            *self.tvec.at_mut::<f64>(k as i32).map_err(cv)? = tvec[k];
        }
        Ok(Some(sums))
    }

    /// Weights from the corners' σs: 1/(σ² + σ̃²), σ̃ the frame's median σ, scaled to a mean
    /// of 1 (only their ratios matter: the covariance takes its scale from the residuals). A
    /// corner without a σ weighs as a median one. Tempered toward the median because full
    /// 1/σ² weights made the pose worse at range (3 m: p95 3.0 → 4.3 mm on the renderer's
    /// truth, BENCHMARKS.md); tempered, they help a little or not at all. A fit's σ is
    /// itself an estimate, from a hundred pixels or fewer.
    fn weigh(&mut self, sigma: &[f32]) {
        self.weights.clear();
        let median = super::refine::median_sigma(sigma);
        self.weighted = median.is_some();
        let Some(median) = median.map(f64::from) else {
            self.weights.resize(self.image.len(), 1.0);
            return;
        };
        self.weights.extend(sigma.iter().map(|s| {
            if s.is_finite() && *s > 0.0 {
                1.0 / ((*s as f64).powi(2) + median * median)
            } else {
                0.5 / (median * median)
            }
        }));
        let mean = self.weights.iter().sum::<f64>() / self.weights.len() as f64;
        self.weights.iter_mut().for_each(|w| *w /= mean);
    }

    /// Gauss–Newton from the unweighted solution to the weighted one: OpenCV's solvers
    /// weigh every corner alike. A few steps: the two minima are close.
    fn reweigh(&mut self) -> Result<(), String> {
        if !self.weighted {
            return Ok(());
        }
        for _ in 0..5 {
            self.project_with_jacobian()?;
            let (mut jtj, mut jtr) = (Matrix6::<f64>::zeros(), nalgebra::Vector6::<f64>::zeros());
            for row in 0..2 * self.image.len() {
                let w = self.weights[row / 2];
                let mut g = nalgebra::Vector6::<f64>::zeros();
                for c in 0..6 {
                    g[c] = *self.jacobian.at_2d::<f64>(row as i32, c as i32).map_err(cv)?;
                }
                let (p, q) = (self.projected.get(row / 2).map_err(cv)?, self.image.get(row / 2).map_err(cv)?);
                let r = (if row % 2 == 0 { q.x - p.x } else { q.y - p.y }) as f64;
                jtj += w * g * g.transpose();
                jtr += w * g * r;
            }
            let Some(step) = jtj.cholesky().map(|c| c.solve(&jtr)) else { return Ok(()) };
            for k in 0..3 {
                *self.rvec.at_mut::<f64>(k as i32).map_err(cv)? += step[k];
                *self.tvec.at_mut::<f64>(k as i32).map_err(cv)? += step[3 + k];
            }
            if step.norm() < 1e-12 {
                break;
            }
        }
        Ok(())
    }

    /// IPPE's candidates, each refined; leaves the chosen one in `rvec`, `tvec`.
    fn ippe_lm(&mut self, t_s: f64) -> Result<bool, String> {
        let n = calib3d::solve_pnp_generic(
            &self.object,
            &self.image,
            &self.k,
            &self.dist,
            &mut self.rvecs,
            &mut self.tvecs,
            false,
            calib3d::SolvePnPMethod::SOLVEPNP_IPPE,
            &opencv::core::no_array(),
            &opencv::core::no_array(),
            &mut opencv::core::no_array(),
        )
        .map_err(cv)?;
        if n < 1 {
            return Err("IPPE found no pose".into());
        }
        let criteria = lm_criteria()?;
        // (rvec, tvec, sum of squared residuals) of each refined candidate.
        let mut cands = [([0.0; 3], [0.0; 3], f64::INFINITY); 2];
        for (i, cand) in cands.iter_mut().enumerate().take(n.min(2) as usize) {
            self.rvecs.get(i).map_err(cv)?.copy_to(&mut self.rvec).map_err(cv)?;
            self.tvecs.get(i).map_err(cv)?.copy_to(&mut self.tvec).map_err(cv)?;
            calib3d::solve_pnp_refine_lm(
                &self.object,
                &self.image,
                &self.k,
                &self.dist,
                &mut self.rvec,
                &mut self.tvec,
                criteria,
            )
            .map_err(cv)?;
            *cand = (vec3(&self.rvec)?, vec3(&self.tvec)?, self.sse()?);
        }
        let pick = if n >= 2 {
            let sigma2 = cands[0].2.min(cands[1].2) / (2 * self.image.len()).saturating_sub(6).max(1) as f64;
            self.branches.choose(
                t_s,
                [matrix_from_rvec(cands[0].0), matrix_from_rvec(cands[1].0)],
                [cands[0].2, cands[1].2],
                sigma2,
            )
        } else {
            self.branches.reset();
            0
        };
        let by_continuity = n >= 2 && cands[pick].2 > cands[1 - pick].2;
        let (rv, tv, _) = cands[pick];
        for k in 0..3 {
            *self.rvec.at_mut::<f64>(k as i32).map_err(cv)? = rv[k];
            *self.tvec.at_mut::<f64>(k as i32).map_err(cv)? = tv[k];
        }
        Ok(by_continuity)
    }

    /// The corners projected at the current (rvec, tvec) into `projected`, and their
    /// Jacobian (OpenCV's columns: rvec, tvec, then the intrinsics) into `jacobian`.
    fn project_with_jacobian(&mut self) -> Result<(), String> {
        calib3d::project_points(
            &self.object,
            &self.rvec,
            &self.tvec,
            &self.k,
            &self.dist,
            &mut self.projected,
            &mut self.jacobian,
            0.0,
        )
        .map_err(cv)
    }

    /// Sum of squared reprojection residuals at the current (rvec, tvec), in px².
    fn sse(&mut self) -> Result<f64, String> {
        calib3d::project_points(
            &self.object,
            &self.rvec,
            &self.tvec,
            &self.k,
            &self.dist,
            &mut self.projected,
            &mut opencv::core::no_array(),
            0.0,
        )
        .map_err(cv)?;
        Ok(self
            .projected
            .iter()
            .zip(self.image.iter())
            .map(|(p, q)| ((p.x - q.x) as f64).powi(2) + ((p.y - q.y) as f64).powi(2))
            .sum())
    }

    /// The residuals' (unweighted) sum of squares and the covariance of the pose's error at the current
    /// pose: translation (m, camera frame), then the board-frame perturbation (rad).
    /// `residuals` (unweighted, weighted) stand for the global pose's where another model
    /// (the rolling shutter's) fits the corners: its Jacobian in the pose is the global
    /// one's to within the shear, a few pixels in hundreds.
    fn covariance(&mut self, rvec: [f64; 3], residuals: Option<(f64, f64)>) -> Result<(f64, [f64; 36]), String> {
        self.project_with_jacobian()?;
        let (mut jtj, mut sse, mut weighted_sse) = (Matrix6::<f64>::zeros(), 0.0, 0.0);
        for row in 0..2 * self.image.len() {
            let w = self.weights[row / 2];
            // Columns 0–2 are ∂/∂rvec, 3–5 ∂/∂tvec; reorder to (t, r).
            let mut g = [0.0; 6];
            for (c, slot) in [3, 4, 5, 0, 1, 2].iter().zip(g.iter_mut()) {
                *slot = *self.jacobian.at_2d::<f64>(row as i32, *c).map_err(cv)?;
            }
            for a in 0..6 {
                for b in 0..6 {
                    jtj[(a, b)] += w * g[a] * g[b];
                }
            }
            let (p, q) = (self.projected.get(row / 2).map_err(cv)?, self.image.get(row / 2).map_err(cv)?);
            let r2 = if row % 2 == 0 { ((p.x - q.x) as f64).powi(2) } else { ((p.y - q.y) as f64).powi(2) };
            sse += r2;
            weighted_sse += w * r2;
        }
        let (sse, weighted_sse, free) = match residuals {
            Some((s, w)) => (s, w, 12),
            None => (sse, weighted_sse, 6),
        };
        let dof = (2 * self.image.len()).saturating_sub(free).max(1) as f64;
        // (JᵀWJ)⁻¹ with the weights' scale from the residuals: σ̂² = rᵀWr / dof.
        let cov_tr =
            jtj.try_inverse().ok_or("the pose is degenerate: its Jacobian has no inverse")? * (weighted_sse / dof);
        // From (t, rvec) to the error's own terms (docs/method.md, "Errors, bands and verdicts"):
        // the translation in the camera frame and the Euler angles of R⁻¹·R', a perturbation
        // in the board frame. G = ∂(euler of R⁻¹·R(rvec'))/∂rvec', by central differences.
        let mut g = SMatrix::<f64, 6, 6>::identity();
        let h = 1e-6;
        let r0t = matrix_from_rvec(rvec).transpose();
        for k in 0..3 {
            let (mut plus, mut minus) = (rvec, rvec);
            plus[k] += h;
            minus[k] -= h;
            let (ep, em) = (
                euler_from_matrix(&(r0t * matrix_from_rvec(plus))),
                euler_from_matrix(&(r0t * matrix_from_rvec(minus))),
            );
            for a in 0..3 {
                g[(3 + a, 3 + k)] = wrap_rad(ep[a] - em[a]) / (2.0 * h);
            }
        }
        let cov = g * cov_tr * g.transpose();
        let mut out = [0.0; 36];
        for a in 0..6 {
            for b in 0..6 {
                out[a * 6 + b] = cov[(a, b)];
            }
        }
        Ok((sse, out))
    }
}

/// When OpenCV's LM refinement stops: 30 iterations, or a step of 1e-10.
fn lm_criteria() -> Result<TermCriteria, String> {
    TermCriteria::new(opencv::core::TermCriteria_EPS + opencv::core::TermCriteria_COUNT, 30, 1e-10).map_err(cv)
}

fn wrap_rad(a: f64) -> f64 {
    (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI
}

fn vec3(m: &Mat) -> Result<[f64; 3], String> {
    let v = |i: i32| m.at::<f64>(i).copied().map_err(cv);
    Ok([v(0)?, v(1)?, v(2)?])
}
