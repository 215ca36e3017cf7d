//! `posewatch bench vision --only stereo`: precision without truth, on real photographs.
//! OpenCV's stereo samples (`leftNN.jpg`, `rightNN.jpg`, Debian's opencv-doc) are pairs taken
//! by two cameras fixed to each other, so the right camera's pose in the left one's frame,
//! T_left_right = T_left_board · T_board_right, is the same in every pair: its spread over
//! the pairs is the error of the two board poses. Each camera is calibrated from its own
//! views, with the same corners, so the calibration's RMS is measured beside it. Because a
//! lens model fitted to the very views it is judged on can flatter itself, each pair is also
//! measured through a calibration from the other pairs only ("held out").
//!
//! The photographs' spread has causes no corner finder can see: a hand-held board that bends
//! or moves is seen so by both cameras. So the same table is measured again on a twin of the
//! photographs (`tests/peers/opencv_stereo_twin.py`, OpenCV alone): their lenses and board
//! poses, one rigid T_left_right and a flat print, at their JPEG quality. Its spread is the
//! corners' and the calibration's part alone. Beside both, how alike each pair's two residual
//! fields are tells the two causes apart: each photograph's own noise is not shared.

use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Matrix6, Vector3};
use posewatch_stages::maths::geometry::{angle_between, matrix_from_rvec};
use posewatch_stages::vision::board::Board;
use posewatch_stages::vision::calibration::{calibrate, Calibration, Flags, Lens, View};
use posewatch_stages::vision::camera::Camera;
use posewatch_stages::vision::detector::{Detector, SUBPIX_HALF_MAX};
use posewatch_stages::vision::frame_files::read_image;
use posewatch_stages::vision::refine::Refiner;
use posewatch_stages::vision::{CornerFinder, PnpSolver, Solver, SolverOptions};
use serde_json::json;

use crate::failure::Failure;

/// OpenCV's sample board: 9x6 inner corners. Its squares' size is not recorded; 25 mm, as
/// posewatch's tests assume. Every length here scales with it.
const BOARD: &str = "9x6";
const SQUARE_M: f64 = 0.025;

/// One pair's corners in each photograph, with their σs.
struct Pair {
    name: String,
    left: (View, Vec<f32>),
    right: (View, Vec<f32>),
}

/// Where the twin's generator lives, from the repository's root (where the benches run).
const TWIN_PEER: &str = "tests/peers/opencv_stereo_twin.py";

/// The photographs' table, then their twin's: the same lenses and board poses, rendered by
/// OpenCV alone with one rigid T_left_right, so that what is left of the spread there is what
/// the corners and the calibration add, and nothing the cameras or the board did.
pub fn section(dir: &Path) -> Result<Vec<serde_json::Value>, Failure> {
    let mut rows = table(dir, "photographs", None)?;
    let twin = tempfile::Builder::new()
        .prefix("posewatch-stereo-twin-")
        .tempdir()
        .map_err(|e| Failure::Run(format!("a folder for the stereo twin: {e}")))?;
    render_twin(dir, twin.path())?;
    println!("Their twin ({TWIN_PEER}: the same lenses and board poses, one rigid T_left_right, a flat print, JPEG quality 50):");
    println!();
    let truth = twin_truth(&twin.path().join("truth.json")).map_err(Failure::Run)?;
    rows.extend(table(twin.path(), "twin", Some(truth))?);
    Ok(rows)
}

fn render_twin(photos: &Path, out: &Path) -> Result<(), Failure> {
    let run = std::process::Command::new("python3")
        .arg(TWIN_PEER)
        .arg(photos)
        .arg(out)
        .args(["--supersample", "3"])
        .output()
        .map_err(|e| {
            Failure::Run(format!("python3 {TWIN_PEER}: {e} (tools/setup installs python3 and OpenCV's Python module)"))
        })?;
    if !run.status.success() {
        return Err(Failure::Run(format!(
            "python3 {TWIN_PEER} {} {}: {}{}",
            photos.display(),
            out.display(),
            String::from_utf8_lossy(&run.stdout),
            String::from_utf8_lossy(&run.stderr)
        )));
    }
    Ok(())
}

/// What the twin's generator writes to truth.json that the bench reads: its one T_left_right.
#[derive(serde::Deserialize)]
struct TwinTruth {
    left_right: RigidTransform,
}

#[derive(serde::Deserialize)]
struct RigidTransform {
    rotation: [[f64; 3]; 3],
    translation_m: [f64; 3],
}

fn twin_truth(path: &Path) -> Result<(Matrix3<f64>, Vector3<f64>), String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let truth: TwinTruth = serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))?;
    let r = truth.left_right.rotation;
    Ok((Matrix3::from_fn(|i, j| r[i][j]), Vector3::from(truth.left_right.translation_m)))
}

/// One table of `bench vision --only stereo`. With `truth` (the twin's), each row also says
/// how far the pairs' mean lies from it: their bias, beside their spread.
fn table(
    dir: &Path,
    source: &str,
    truth: Option<(Matrix3<f64>, Vector3<f64>)>,
) -> Result<Vec<serde_json::Value>, Failure> {
    // The board is rotation-symmetric (10 × 7 squares): both photographs of a pair see it
    // the same way up, and the orientation rule turns both alike.
    let board = Board::parse(BOARD, SQUARE_M, true).map_err(Failure::Input)?;
    let names = pair_names(dir)?;
    let mut rows = Vec::new();
    println!("| refinement | corner weights | lens | pairs | left RMS px | right RMS px | spread of T_left_right: t mm | r ° | t max mm | r max ° | held out: t mm | r ° | the poses' σ predict: t mm | r ° | residuals shared by a pair | mean off the truth: t mm | r ° |");
    println!("|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
    let rows_wanted = [
        (Refiner::Subpix, false, Lens::Standard),
        (Refiner::Symmetry, true, Lens::Standard),
        (Refiner::Model, false, Lens::Standard),
        (Refiner::Model, true, Lens::Standard),
        (Refiner::Model, true, Lens::Rational),
        (Refiner::Model, true, Lens::Prism),
    ];
    let mut found: Vec<(Refiner, Vec<Pair>)> = Vec::new();
    for (refiner, weighted, lens) in rows_wanted {
        if !found.iter().any(|(r, _)| *r == refiner) {
            found.push((refiner, find_pairs(dir, &names, board, refiner).map_err(Failure::Run)?));
        }
        let pairs = &found.iter().find(|(r, _)| *r == refiner).expect("found above").1;
        let m = measure(pairs, board, weighted, lens).map_err(Failure::Run)?;
        let weights = if weighted { "1/(σ²+σ̃²)" } else { "equal" };
        let (a, h) = (&m.all, &m.held_out);
        let bias = truth.map(|(r, t)| (1e3 * (a.mean.1 - t).norm(), angle_between(&a.mean.0, &r).to_degrees()));
        let shown = bias.map_or("— | —".to_string(), |(t, r)| format!("{t:.3} | {r:.4}"));
        println!(
            "| {} | {weights} | {} | {} | {:.4} | {:.4} | {:.3} | {:.4} | {:.3} | {:.4} | {:.3} | {:.4} | {:.3} | {:.4} | {:.2} | {shown} |",
            refiner.name(), lens.name(), m.pairs, m.rms_px.0, m.rms_px.1, a.rms_mm, a.rms_deg, a.max_mm, a.max_deg, h.rms_mm, h.rms_deg, a.predicted_mm, a.predicted_deg, a.shared
        );
        rows.push(json!({"source": source, "refine": refiner.name(), "weights": weights, "lens": lens.name(), "pairs": m.pairs, "left_rms_px": m.rms_px.0, "right_rms_px": m.rms_px.1,
            "spread_t_mm": a.rms_mm, "spread_r_deg": a.rms_deg, "max_t_mm": a.max_mm, "max_r_deg": a.max_deg, "baseline_mm": a.baseline_mm,
            "held_out_spread_t_mm": h.rms_mm, "held_out_spread_r_deg": h.rms_deg, "held_out_max_t_mm": h.max_mm, "held_out_max_r_deg": h.max_deg,
            "predicted_spread_t_mm": a.predicted_mm, "predicted_spread_r_deg": a.predicted_deg, "shared_residuals": a.shared,
            "mean_off_truth_t_mm": bias.map(|b| b.0), "mean_off_truth_r_deg": bias.map(|b| b.1)}));
    }
    println!();
    Ok(rows)
}

/// The NN of every leftNN.jpg that has a rightNN.jpg beside it, in order.
fn pair_names(dir: &Path) -> Result<Vec<String>, Failure> {
    let listing = std::fs::read_dir(dir).map_err(|e| {
        Failure::Input(format!("{}: {e} (the stereo photographs come with Debian's opencv-doc)", dir.display()))
    })?;
    let mut names: Vec<String> = listing
        .filter_map(|e| e.ok()?.file_name().into_string().ok())
        .filter_map(|f| {
            f.strip_prefix("left")?
                .strip_suffix(".jpg")
                .filter(|n| !n.is_empty() && n.bytes().all(|b| b.is_ascii_digit()))
                .map(String::from)
        })
        .filter(|n| dir.join(format!("right{n}.jpg")).is_file())
        .collect();
    names.sort();
    if names.len() < 3 {
        return Err(Failure::Input(format!(
            "{}: {} leftNN.jpg / rightNN.jpg pairs: expected at least 3",
            dir.display(),
            names.len()
        )));
    }
    Ok(names)
}

/// The pairs in which both photographs show the whole board.
fn find_pairs(dir: &Path, names: &[String], board: Board, refiner: Refiner) -> Result<Vec<Pair>, String> {
    let mut finder = CornerFinder::new(board, Detector::Sb, SUBPIX_HALF_MAX)?.refining(refiner);
    let mut find = |path: PathBuf| -> Result<Option<(View, Vec<f32>)>, String> {
        let image = read_image(&path, true)?;
        Ok(finder
            .find(&image)?
            .ok()
            .map(|()| (View { corners: finder.points(), ids: finder.ids().to_vec() }, finder.sigma().to_vec())))
    };
    let mut pairs = Vec::new();
    for n in names {
        if let (Some(left), Some(mut right)) =
            (find(dir.join(format!("left{n}.jpg")))?, find(dir.join(format!("right{n}.jpg")))?)
        {
            // The board is symmetric, so each photograph's lattice may start at either end;
            // the two cameras look the same way, so the same corner is first in both when
            // the grid runs the same way across both images.
            let run = |v: &View| {
                [
                    v.corners[v.corners.len() - 1][0] - v.corners[0][0],
                    v.corners[v.corners.len() - 1][1] - v.corners[0][1],
                ]
            };
            let (a, b) = (run(&left.0), run(&right.0));
            if a[0] * b[0] + a[1] * b[1] < 0.0 {
                right.0.corners.reverse();
                right.1.reverse();
            }
            pairs.push(Pair { name: n.clone(), left, right });
        }
    }
    Ok(pairs)
}

struct Measured {
    pairs: usize,
    rms_px: (f64, f64),
    /// Every pair through the calibration from all pairs.
    all: Spread,
    /// Each pair through a calibration from the other pairs only: precision on views the
    /// lens model was not fitted to.
    held_out: Spread,
}

/// How far each pair's T_left_right lies from their mean.
struct Spread {
    /// RMS distance: translation, rotation (about the chordal mean).
    rms_mm: f64,
    rms_deg: f64,
    max_mm: f64,
    max_deg: f64,
    baseline_mm: f64,
    /// The RMS spread the poses' own covariances predict: the corners' noise as each pose's
    /// residuals show it, without the lens's own error.
    predicted_mm: f64,
    predicted_deg: f64,
    /// The pairs' mean [`shared`]: near 0 where the residuals are each photograph's own
    /// noise, as in the twin; towards 1 where something both cameras saw put them there.
    shared: f64,
    /// The pairs' mean T_left_right: its rotation (chordal mean) and translation (m).
    mean: (Matrix3<f64>, Vector3<f64>),
}

/// One pair's T_left_right, and the variances its two poses' own covariances predict for
/// its translation (m²) and rotation (rad²).
struct Transform {
    rotation: Matrix3<f64>,
    translation: Vector3<f64>,
    predicted_var: (f64, f64),
    /// How alike the two photographs' residuals are, corner by corner (see [`shared`]).
    shared: f64,
}

fn measure(pairs: &[Pair], board: Board, weighted: bool, lens: Lens) -> Result<Measured, String> {
    // The photographs are 640×480.
    let (w, h) = (640, 480);
    let flags = Flags { lens, ..Flags::default() };
    let cameras = |skip: Option<usize>| -> Result<(Calibration, Calibration), String> {
        let views = |side: fn(&Pair) -> &(View, Vec<f32>)| {
            pairs
                .iter()
                .enumerate()
                .filter(|(i, _)| Some(*i) != skip)
                .map(|(_, p)| side(p).0.clone())
                .collect::<Vec<View>>()
        };
        Ok((
            calibrate(&views(|p| &p.left), &board, w, h, flags)?,
            calibrate(&views(|p| &p.right), &board, w, h, flags)?,
        ))
    };
    let (left, right) = cameras(None)?;
    let all = pairs.iter().map(|p| transform(&left, &right, p, board, weighted)).collect::<Result<Vec<_>, _>>()?;
    let held_out = (0..pairs.len())
        .map(|i| cameras(Some(i)).and_then(|(l, r)| transform(&l, &r, &pairs[i], board, weighted)))
        .collect::<Result<Vec<_>, _>>()?;
    Ok(Measured {
        pairs: pairs.len(),
        rms_px: (left.rms_px, right.rms_px),
        all: spread(&all)?,
        held_out: spread(&held_out)?,
    })
}

/// One pair's T_left_right = T_left_board · T_right_board⁻¹, from its two board poses.
fn transform(
    left: &Calibration,
    right: &Calibration,
    p: &Pair,
    board: Board,
    weighted: bool,
) -> Result<Transform, String> {
    let options = SolverOptions::new(Solver::IppeLm);
    let sigma = |s: &[f32]| if weighted { s.to_vec() } else { Vec::new() };
    let l = PnpSolver::new(&left.camera, &board, &options)?
        .solve(&p.left.0.corners, &p.left.0.ids, &sigma(&p.left.1), 0.0)
        .map_err(|e| format!("left{}.jpg: {e}", p.name))?;
    let r = PnpSolver::new(&right.camera, &board, &options)?
        .solve(&p.right.0.corners, &p.right.0.ids, &sigma(&p.right.1), 0.0)
        .map_err(|e| format!("right{}.jpg: {e}", p.name))?;
    let (rl, tl) = (matrix_from_rvec(l.rvec), Vector3::from(l.tvec));
    let (rr, tr) = (matrix_from_rvec(r.rvec), Vector3::from(r.tvec));
    let rot = rl * rr.transpose();
    let residuals_l = residuals(&left.camera, board, &p.left.0, &rl, &tl);
    let residuals_r = residuals(&right.camera, board, &p.right.0, &rr, &tr);
    Ok(Transform {
        rotation: rot,
        translation: tl - rot * tr,
        predicted_var: predicted(&l.cov, &r.cov, &rl, &rr, &tr),
        shared: shared(&residuals_l, &residuals_r),
    })
}

/// Each corner's reprojection residual (observed − projected, px) under the view's pose.
fn residuals(camera: &Camera, board: Board, view: &View, r: &Matrix3<f64>, t: &Vector3<f64>) -> Vec<[f64; 2]> {
    view.corners
        .iter()
        .zip(&view.ids)
        .map(|(c, &id)| {
            let p = camera.project(&(r * Vector3::from(board.object_point(id as usize)) + t)).unwrap_or([f64::NAN; 2]);
            [c[0] as f64 - p[0], c[1] as f64 - p[1]]
        })
        .collect()
}

/// The correlation of a pair's two residual fields, corner by corner: Σ e_l·e_r /
/// √(Σ|e_l|² Σ|e_r|²). The two cameras look the same way, so a residual points the same way
/// in both images. Each photograph's own noise gives 0 (independent); a board that was not
/// the rigid flat print the pose assumes, at the moment both photographs were taken, gives the
/// same residuals in both, and nothing a corner finder can do removes them.
fn shared(left: &[[f64; 2]], right: &[[f64; 2]]) -> f64 {
    let dot = |a: &[[f64; 2]], b: &[[f64; 2]]| a.iter().zip(b).map(|(x, y)| x[0] * y[0] + x[1] * y[1]).sum::<f64>();
    dot(left, right) / (dot(left, left) * dot(right, right)).sqrt()
}

/// The variances of T_left_right's translation and rotation that the two poses' covariances
/// give, to first order. A pose's error is δt in the camera frame and φ on the right, in
/// the board frame (`Solved::cov`). With R = R_l·R_rᵀ and t = t_l − R·t_r, the left pose's
/// error moves t by δt_l + R_l·[R_rᵀt_r]×·φ_l and turns R on the right by R_r·φ_l; the right
/// pose's moves t by −R·δt_r − R_l·[R_rᵀt_r]×·φ_r and turns R by −R_r·φ_r.
fn predicted(
    cov_l: &[f64; 36],
    cov_r: &[f64; 36],
    rl: &Matrix3<f64>,
    rr: &Matrix3<f64>,
    tr: &Vector3<f64>,
) -> (f64, f64) {
    let lever = (rr.transpose() * tr).cross_matrix();
    let rot = rl * rr.transpose();
    // Rows: t (3), then the rotation (3); columns: δt, φ of one pose.
    let jacobian = |sign: f64, dt: Matrix3<f64>| {
        let mut j = Matrix6::zeros();
        j.fixed_view_mut::<3, 3>(0, 0).copy_from(&dt);
        j.fixed_view_mut::<3, 3>(0, 3).copy_from(&(sign * rl * lever));
        j.fixed_view_mut::<3, 3>(3, 3).copy_from(&(sign * rr));
        j
    };
    let (jl, jr) = (jacobian(1.0, Matrix3::identity()), jacobian(-1.0, -rot));
    let c = jl * Matrix6::from_row_slice(cov_l) * jl.transpose() + jr * Matrix6::from_row_slice(cov_r) * jr.transpose();
    (c.fixed_view::<3, 3>(0, 0).trace(), c.fixed_view::<3, 3>(3, 3).trace())
}

fn spread(transforms: &[Transform]) -> Result<Spread, String> {
    let n = transforms.len() as f64;
    let t_mean = transforms.iter().map(|x| x.translation).sum::<Vector3<f64>>() / n;
    // The chordal mean of the rotations: the sum projected back onto SO(3).
    let sum = transforms.iter().map(|x| x.rotation).sum::<Matrix3<f64>>();
    let svd = sum.svd(true, true);
    let (u, vt) = (svd.u.ok_or("no SVD")?, svd.v_t.ok_or("no SVD")?);
    let mut fix = Matrix3::identity();
    fix[(2, 2)] = (u * vt).determinant().signum();
    let r_mean = u * fix * vt;
    let dt: Vec<f64> = transforms.iter().map(|x| 1e3 * (x.translation - t_mean).norm()).collect();
    let dr: Vec<f64> = transforms.iter().map(|x| angle_between(&x.rotation, &r_mean).to_degrees()).collect();
    let rms = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt();
    let max = |v: &[f64]| v.iter().cloned().fold(0.0, f64::max);
    // About their own mean, n samples spread by (n − 1)/n of their variance.
    let shrink = (n - 1.0) / n;
    let predicted = |var: fn(&Transform) -> f64| (shrink * transforms.iter().map(var).sum::<f64>() / n).sqrt();
    Ok(Spread {
        rms_mm: rms(&dt),
        rms_deg: rms(&dr),
        max_mm: max(&dt),
        max_deg: max(&dr),
        baseline_mm: 1e3 * t_mean.norm(),
        predicted_mm: 1e3 * predicted(|x| x.predicted_var.0),
        predicted_deg: predicted(|x| x.predicted_var.1).to_degrees(),
        shared: transforms.iter().map(|x| x.shared).sum::<f64>() / n,
        mean: (r_mean, t_mean),
    })
}
