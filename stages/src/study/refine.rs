//! The seed's Algorithm 1 (focal lengths iterated over a full re-extraction of the video,
//! hours) as one Levenberg–Marquardt problem over the focal lengths (optionally the
//! principal point), the camera's pose in the motion-capture world, the board's pose in its
//! marker frame and the time offset, on corners detected once: seconds.
//!
//! The residuals are reprojection errors. Motion capture says where the board is; through
//! the two offsets and the clock offset that predicts where each corner should appear; the
//! intrinsics that make the prediction match the pixels are the calibration. This is the
//! maximum-likelihood problem for pixel noise, where the seed's pose-difference score mixed
//! metres and degrees. Lens distortion stays as the camera file has it.

use nalgebra::{DMatrix, Isometry3, Translation3, UnitQuaternion, Vector3};

use crate::maths::least_squares::{self, block_jackknife, block_sandwich, jacobian, minimize};
use crate::maths::resample::Regular;
use crate::vision::camera::Camera;

/// One video frame's detected corners and the board points they are.
#[derive(Debug, Clone)]
pub struct Frame {
    /// Video time, seconds from the first frame.
    pub t_s: f64,
    pub image: Vec<[f64; 2]>,
    pub object: Vec<Vector3<f64>>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Estimate {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    /// T_world_camera: the camera's optical frame in the motion-capture world.
    pub world_camera: Isometry3<f64>,
    /// T_boardmarkers_board: the board frame in the frame of its markers.
    pub marker_board: Isometry3<f64>,
    /// Motion-capture time of video time zero.
    pub offset_s: f64,
}

impl Estimate {
    /// T_camera_board as motion capture sees it at video time `t_s`.
    pub fn camera_board(&self, mocap: &Regular, t_s: f64) -> Option<Isometry3<f64>> {
        Some(self.world_camera.inverse() * mocap.at(t_s + self.offset_s)? * self.marker_board)
    }

    pub fn camera(&self, base: &Camera) -> Camera {
        Camera { fx: self.fx, fy: self.fy, cx: self.cx, cy: self.cy, ..base.clone() }
    }

    /// This estimate moved by `d` in the tangent space: rotations turned on the right, so
    /// the parameter covariance is in the frames' own axes.
    fn moved(&self, d: &[f64; P]) -> Estimate {
        let turn = |iso: &Isometry3<f64>, w: usize, t: usize| {
            let r = iso.rotation * UnitQuaternion::from_scaled_axis(Vector3::new(d[w], d[w + 1], d[w + 2]));
            Isometry3::from_parts(
                Translation3::from(iso.translation.vector + Vector3::new(d[t], d[t + 1], d[t + 2])),
                r,
            )
        };
        Estimate {
            fx: self.fx + d[0],
            fy: self.fy + d[1],
            cx: self.cx + d[2],
            cy: self.cy + d[3],
            world_camera: turn(&self.world_camera, 4, 7),
            marker_board: turn(&self.marker_board, 10, 13),
            offset_s: self.offset_s + d[16],
        }
    }
}

/// Parameters: fx fy cx cy, camera rotation (3) and translation (3), board rotation (3) and
/// translation (3), time offset.
const P: usize = 17;
/// Central-difference steps, one per parameter, each far below its expected uncertainty and
/// far above rounding: 1e-3 px, 1e-6 rad, 1e-6 m, 1e-5 s.
const STEP: [f64; P] =
    [1e-3, 1e-3, 1e-3, 1e-3, 1e-6, 1e-6, 1e-6, 1e-6, 1e-6, 1e-6, 1e-6, 1e-6, 1e-6, 1e-6, 1e-6, 1e-6, 1e-5];

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Options {
    pub principal_point: bool,
    /// The solver's budget, in evaluations per parameter (MINPACK's "patience").
    pub max_iterations: usize,
    /// Frames whose RMS reprojection error exceeds this many times the median (and 0.5 px)
    /// after a first solution are dropped and the problem solved again.
    pub outlier_factor: f64,
    /// The σ of the parameters allow for residuals correlated within blocks of frames this
    /// long (s): see [`covariance`].
    pub block_s: f64,
}

impl Default for Options {
    fn default() -> Self {
        Options { principal_point: false, max_iterations: 50, outlier_factor: 4.0, block_s: 2.0 }
    }
}

/// One standard deviation of each refined quantity.
#[derive(Debug, Clone, PartialEq)]
pub struct Sigma {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub offset_s: f64,
    pub world_camera_m: [f64; 3],
    pub world_camera_deg: [f64; 3],
    pub marker_board_m: [f64; 3],
    pub marker_board_deg: [f64; 3],
}

#[derive(Debug, Clone)]
pub struct Refined {
    pub estimate: Estimate,
    pub sigma: Sigma,
    pub rms_before_px: f64,
    pub rms_after_px: f64,
    pub frames_used: usize,
    pub frames_dropped: usize,
    /// Residual evaluations the solver used.
    pub evaluations: usize,
}

struct Problem<'a> {
    camera: &'a Camera,
    frames: Vec<&'a Frame>,
    mocap: &'a Regular,
    free: Vec<usize>,
}

/// Residual of a corner whose prediction is impossible (board behind the camera, motion
/// capture missing): large, constant, so such frames weigh but do not steer.
const MISSING_PX: f64 = 50.0;

impl Problem<'_> {
    fn residuals(&self, e: &Estimate, out: &mut Vec<f64>) {
        out.clear();
        let cam = e.camera(self.camera);
        for f in &self.frames {
            let pose = e.camera_board(self.mocap, f.t_s);
            for (uv, p) in f.image.iter().zip(&f.object) {
                match pose.and_then(|pose| cam.project(&(pose * nalgebra::Point3::from(*p)).coords)) {
                    Some(q) => out.extend_from_slice(&[q[0] - uv[0], q[1] - uv[1]]),
                    None => out.extend_from_slice(&[MISSING_PX, MISSING_PX]),
                }
            }
        }
    }

    fn cost(&self, e: &Estimate, scratch: &mut Vec<f64>) -> f64 {
        self.residuals(e, scratch);
        scratch.iter().map(|r| r * r).sum()
    }

    fn full(&self, free: &[f64]) -> [f64; P] {
        let mut d = [0.0; P];
        for (c, &p) in self.free.iter().enumerate() {
            d[p] = free[c];
        }
        d
    }

    /// The free parameters' displacement from `base`, as the solver sees the problem.
    fn displaced(&self, base: &Estimate) -> Displaced<'_> {
        Displaced { problem: self, base: base.clone(), steps: self.free.iter().map(|&p| STEP[p]).collect() }
    }

    /// Levenberg–Marquardt from `start`. Returns the estimate, the Jacobian at it (in its
    /// own tangent space, for the covariance), its cost and the evaluations used.
    fn solve(&self, start: &Estimate, max_iterations: usize) -> Result<(Estimate, DMatrix<f64>, f64, usize), String> {
        let (d, _, evaluations) =
            minimize(&self.displaced(start), max_iterations).map_err(|e| format!("the refinement failed: {e}"))?;
        let e = start.moved(&self.full(&d));
        let mut r = Vec::new();
        let cost = self.cost(&e, &mut r);
        let j = jacobian(&self.displaced(&e), &vec![0.0; self.free.len()]);
        Ok((e, j, cost, evaluations))
    }
}

struct Displaced<'a> {
    problem: &'a Problem<'a>,
    base: Estimate,
    steps: Vec<f64>,
}

impl least_squares::Problem for Displaced<'_> {
    fn steps(&self) -> &[f64] {
        &self.steps
    }

    fn residuals(&self, d: &[f64], out: &mut Vec<f64>) {
        self.problem.residuals(&self.base.moved(&self.problem.full(d)), out);
    }
}

fn rms(cost: f64, rows: usize) -> f64 {
    (cost / (rows as f64 / 2.0).max(1.0)).sqrt()
}

/// Refines `start` on `frames`; frames without motion capture at their (initially offset)
/// time are left out.
pub fn refine(
    camera: &Camera,
    frames: &[Frame],
    mocap: &Regular,
    start: &Estimate,
    options: Options,
) -> Result<Refined, String> {
    camera.projectable()?;
    let usable: Vec<&Frame> =
        frames.iter().filter(|f| start.camera_board(mocap, f.t_s).is_some() && !f.image.is_empty()).collect();
    if usable.len() < 10 {
        return Err(format!(
            "{} frames have both corners and motion capture at the synchronised time: too few to refine (need 10)",
            usable.len()
        ));
    }
    let mut free: Vec<usize> = (0..P).collect();
    if !options.principal_point {
        free.retain(|p| *p != 2 && *p != 3);
    }
    let mut problem = Problem { camera, frames: usable, mocap, free };
    let mut scratch = Vec::new();
    let rows_before = {
        problem.residuals(start, &mut scratch);
        scratch.len()
    };
    let rms_before_px = rms(problem.cost(start, &mut scratch), rows_before);
    let (mut e, mut j, mut cost, mut evaluations) = problem.solve(start, options.max_iterations)?;
    // Drop frames the solution cannot explain (a wrong detection, a marker swap), once.
    problem.residuals(&e, &mut scratch);
    let mut offset = 0;
    let per_frame: Vec<f64> = problem
        .frames
        .iter()
        .map(|f| {
            let n = 2 * f.image.len();
            let s: f64 = scratch[offset..offset + n].iter().map(|r| r * r).sum();
            offset += n;
            rms(s, n)
        })
        .collect();
    let mut sorted = per_frame.clone();
    sorted.sort_by(f64::total_cmp);
    let limit = (options.outlier_factor * sorted[sorted.len() / 2]).max(0.5);
    let before = problem.frames.len();
    let keep: Vec<&Frame> =
        problem.frames.iter().zip(&per_frame).filter(|(_, r)| **r <= limit).map(|(f, _)| *f).collect();
    if keep.len() < before && keep.len() >= 10 {
        problem.frames = keep;
        let again = problem.solve(&e, options.max_iterations)?;
        (e, j, cost, evaluations) = (again.0, again.1, again.2, evaluations + again.3);
    }
    let rows = j.nrows();
    problem.residuals(&e, &mut scratch);
    let cov = covariance(&j, &scratch, &problem.frames, options.block_s)
        .ok_or("the refinement is degenerate (its normal matrix is singular): the board must move and turn more")?;
    let mut sd = [0.0; P];
    for (c, &p) in problem.free.iter().enumerate() {
        sd[p] = cov[(c, c)].max(0.0).sqrt();
    }
    let deg = |i: usize| [sd[i].to_degrees(), sd[i + 1].to_degrees(), sd[i + 2].to_degrees()];
    Ok(Refined {
        sigma: Sigma {
            fx: sd[0],
            fy: sd[1],
            cx: sd[2],
            cy: sd[3],
            world_camera_deg: deg(4),
            world_camera_m: [sd[7], sd[8], sd[9]],
            marker_board_deg: deg(10),
            marker_board_m: [sd[13], sd[14], sd[15]],
            offset_s: sd[16],
        },
        estimate: e,
        rms_before_px,
        rms_after_px: rms(cost, rows),
        frames_used: problem.frames.len(),
        frames_dropped: before - problem.frames.len(),
        evaluations,
    })
}

/// The covariance of the refined parameters. The residuals are not independent: motion
/// capture's error in one frame moves all its corners together, and the corners' own errors
/// depend on the board's pose, which neighbouring frames share (a hand lingers). The usual
/// (JᵀJ)⁻¹·σ² then claims the focal length several times better than it is (measured on
/// hand-held sessions: 0.02 px claimed where ten sessions scattered by 0.09 px), and that
/// error is a bias of every later session's range. So the blocks of frames `block_s` long
/// (as the error model's) are the independent units, and this is their jackknife
/// ([`block_jackknife`]): a block that alone shows the board at some distance or tilt moves
/// the focal length more when it is left out. Measured on
/// ten 45 s hand-held sessions (seeds 2–4, 7–13): the focal length's error over its σ had an
/// RMS of 1.55 with the sandwich, 1.31 with this; blocks of 4 or 8 s were no better (fewer
/// blocks, a noisier spread). None if A is singular; the sandwich if a block cannot be left
/// out (without it A is singular); with fewer than three blocks, the independent-residual
/// covariance.
fn covariance(j: &DMatrix<f64>, r: &[f64], frames: &[&Frame], block_s: f64) -> Option<DMatrix<f64>> {
    let a = j.transpose() * j;
    let a_inv = a.clone().try_inverse()?;
    let p = j.ncols();
    let blocks = block_rows(frames, block_s);
    if blocks.len() < 3 {
        let dof = j.nrows().saturating_sub(p).max(1) as f64;
        return Some(a_inv * (r.iter().map(|v| v * v).sum::<f64>() / dof));
    }
    block_jackknife(j.as_view(), r, &blocks, &a).or_else(|| Some(block_sandwich(j.as_view(), r, &blocks, &a_inv)))
}

/// The rows of `j` (two a corner, frame after frame) of each block of frames `block_s` long.
fn block_rows(frames: &[&Frame], block_s: f64) -> Vec<std::ops::Range<usize>> {
    let t0 = frames.first().map_or(0.0, |f| f.t_s);
    let (mut blocks, mut row, mut current): (Vec<std::ops::Range<usize>>, usize, Option<i64>) = (Vec::new(), 0, None);
    for f in frames {
        let block = ((f.t_s - t0) / block_s.max(1e-9)).floor() as i64;
        if current != Some(block) {
            blocks.push(row..row);
            current = Some(block);
        }
        row += 2 * f.image.len();
        blocks.last_mut().expect("pushed above").end = row;
    }
    blocks
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A board moving through space, seen by a camera whose true focal lengths are 2 % longer
    /// than the file says, with 0.2 px corner noise and motion capture started 0.8 s earlier.
    /// From a start 2 % off in focal length, 5 mm and 1° off in both offsets and 20 ms off in
    /// time, the refinement lands within 0.1 % in focal length, 0.5 mm, 0.05° and 1 ms (the
    /// data holds 12 000 corners, so the truth is known far better than the target of the
    /// study), and its σ are consistent with the actual errors (within 5σ).
    #[test]
    fn recovers_intrinsics_offsets_and_time() {
        let file = Camera {
            width: 640,
            height: 480,
            fx: 600.0,
            fy: 600.0,
            cx: 320.0,
            cy: 240.0,
            dist: vec![-0.1, 0.05, 0.0, 0.0, 0.0],
            readout_ms: 0.0,
        };
        let truth = Estimate {
            fx: 612.0,
            fy: 611.0,
            cx: 320.0,
            cy: 240.0,
            world_camera: Isometry3::new(Vector3::new(0.4, -2.0, 1.0), Vector3::new(-1.5, 0.05, 0.1)),
            marker_board: Isometry3::new(Vector3::new(0.004, -0.003, 0.01), Vector3::new(0.01, -0.02, 0.015)),
            offset_s: 0.8,
        };
        let board: Vec<Vector3<f64>> =
            (0..20).map(|k| Vector3::new(0.1 * (k % 4) as f64, 0.1 * (k / 4) as f64, 0.0)).collect();
        // Motion in the camera frame, then the markers' world pose that produces it.
        let cam_board = |t: f64| {
            Isometry3::new(
                Vector3::new(-0.15 + 0.2 * (0.7 * t).sin(), -0.2 + 0.15 * (0.9 * t).sin(), 1.4 + 0.4 * (0.3 * t).sin()),
                Vector3::new(0.4 * (1.1 * t).sin(), 0.4 * (0.8 * t + 1.0).sin(), 0.5 * (0.5 * t).sin()),
            )
        };
        let mocap = Regular {
            t0: 0.0,
            dt: 1.0 / 300.0,
            poses: (0..300 * 25)
                .map(|k| {
                    Some(
                        truth.world_camera
                            * cam_board(k as f64 / 300.0 - truth.offset_s)
                            * truth.marker_board.inverse(),
                    )
                })
                .collect(),
        };
        let true_cam = truth.camera(&file);
        let mut rng = crate::maths::rng::Rng::new(9, 0);
        let frames: Vec<Frame> = (0..600)
            .map(|i| {
                let t = i as f64 / 30.0;
                let image = board
                    .iter()
                    .map(|p| true_cam.project(&(cam_board(t) * nalgebra::Point3::from(*p)).coords).unwrap())
                    .map(|q| [q[0] + 0.2 * rng.normal(), q[1] + 0.2 * rng.normal()])
                    .collect();
                Frame { t_s: t, image, object: board.clone() }
            })
            .collect();
        let nudge = Isometry3::new(Vector3::new(0.005, 0.0, -0.003), Vector3::new(0.0, 1f64.to_radians(), 0.0));
        let start = Estimate {
            fx: file.fx,
            fy: file.fy,
            world_camera: truth.world_camera * nudge,
            marker_board: truth.marker_board * nudge.inverse(),
            offset_s: truth.offset_s + 0.02,
            ..truth.clone()
        };
        let r = refine(&file, &frames, &mocap, &start, Options::default()).unwrap();
        let e = &r.estimate;
        assert!(
            (e.fx / truth.fx - 1.0).abs() < 1e-3 && (e.fy / truth.fy - 1.0).abs() < 1e-3,
            "fx {} fy {}",
            e.fx,
            e.fy
        );
        assert!((e.offset_s - truth.offset_s).abs() < 1e-3, "offset {}", e.offset_s);
        for (got, want) in [(e.world_camera, truth.world_camera), (e.marker_board, truth.marker_board)] {
            let d = got.inverse() * want;
            assert!(
                d.translation.vector.norm() < 5e-4 && d.rotation.angle().to_degrees() < 0.05,
                "{} m {}°",
                d.translation.vector.norm(),
                d.rotation.angle().to_degrees()
            );
        }
        assert!(
            (e.fx - truth.fx).abs() < 5.0 * r.sigma.fx && (e.offset_s - truth.offset_s).abs() < 5.0 * r.sigma.offset_s,
            "σ fx {} σ t {}",
            r.sigma.fx,
            r.sigma.offset_s
        );
        // 0.2 px per axis is 0.28 px per corner.
        assert!(r.rms_after_px < 0.3 && r.rms_before_px > 2.0, "rms {} → {}", r.rms_before_px, r.rms_after_px);
    }
}
