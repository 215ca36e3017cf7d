//! `posewatch bench vision --only stereo`: precision without truth, on real photographs.
//! OpenCV's stereo samples (`leftNN.jpg`, `rightNN.jpg`, Debian's opencv-doc) are pairs taken
//! by two cameras fixed to each other, so the right camera's pose in the left one's frame,
//! T_left_right = T_left_board · T_board_right, is the same in every pair: its spread over
//! the pairs is the error of the two board poses. Each camera is calibrated from its own
//! views, with the same corners, so the calibration's RMS is measured beside it.

use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Vector3};
use posewatch_stages::maths::geometry::{angle_between, matrix_from_rvec};
use posewatch_stages::vision::board::Board;
use posewatch_stages::vision::calibration::{calibrate, Flags, View};
use posewatch_stages::vision::detector::{Detector, SUBPIX_HALF_MAX};
use posewatch_stages::vision::frame_files::read_image;
use posewatch_stages::vision::refine::Refiner;
use posewatch_stages::vision::{CornerFinder, PnpSolver, SolverOptions};
use serde_json::json;

use crate::Failure;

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

pub fn section(dir: &Path) -> Result<Vec<serde_json::Value>, Failure> {
    // The board is rotation-symmetric (10 × 7 squares): both photographs of a pair see it
    // the same way up, and the orientation rule turns both alike.
    let board = Board::parse(BOARD, SQUARE_M, true).map_err(Failure::Input)?;
    let names = pair_names(dir)?;
    let mut rows = Vec::new();
    println!("| refinement | corner weights | pairs | left RMS px | right RMS px | spread of T_left_right: t mm | r ° | t max mm | r max ° |");
    println!("|---|---|---:|---:|---:|---:|---:|---:|---:|");
    for (refiner, weighted) in [(Refiner::Subpix, false), (Refiner::Symmetry, true), (Refiner::Model, false), (Refiner::Model, true)] {
        let pairs = find_pairs(dir, &names, board, refiner).map_err(Failure::Run)?;
        let m = measure(&pairs, board, weighted).map_err(Failure::Run)?;
        let weights = if weighted { "1/(σ²+σ̃²)" } else { "equal" };
        println!("| {} | {weights} | {} | {:.4} | {:.4} | {:.3} | {:.4} | {:.3} | {:.4} |", refiner.name(), m.pairs, m.rms_px.0, m.rms_px.1, m.spread_mm, m.spread_deg, m.max_mm, m.max_deg);
        rows.push(json!({"refine": refiner.name(), "weights": weights, "pairs": m.pairs, "left_rms_px": m.rms_px.0, "right_rms_px": m.rms_px.1,
            "spread_t_mm": m.spread_mm, "spread_r_deg": m.spread_deg, "max_t_mm": m.max_mm, "max_r_deg": m.max_deg, "baseline_mm": m.baseline_mm}));
    }
    println!();
    Ok(rows)
}

/// The NN of every leftNN.jpg that has a rightNN.jpg beside it, in order.
fn pair_names(dir: &Path) -> Result<Vec<String>, Failure> {
    let listing = std::fs::read_dir(dir).map_err(|e| Failure::Input(format!("{}: {e} (the stereo photographs come with Debian's opencv-doc)", dir.display())))?;
    let mut names: Vec<String> = listing
        .filter_map(|e| e.ok()?.file_name().into_string().ok())
        .filter_map(|f| f.strip_prefix("left")?.strip_suffix(".jpg").filter(|n| !n.is_empty() && n.bytes().all(|b| b.is_ascii_digit())).map(String::from))
        .filter(|n| dir.join(format!("right{n}.jpg")).is_file())
        .collect();
    names.sort();
    if names.len() < 3 {
        return Err(Failure::Input(format!("{}: {} leftNN.jpg / rightNN.jpg pairs: expected at least 3", dir.display(), names.len())));
    }
    Ok(names)
}

/// The pairs in which both photographs show the whole board.
fn find_pairs(dir: &Path, names: &[String], board: Board, refiner: Refiner) -> Result<Vec<Pair>, String> {
    let mut finder = CornerFinder::new(board, Detector::Sb, SUBPIX_HALF_MAX)?.refining(refiner);
    let mut find = |path: PathBuf| -> Result<Option<(View, Vec<f32>)>, String> {
        let image = read_image(&path, true)?;
        Ok(finder.find(&image)?.ok().map(|()| (View { corners: finder.corners().iter().map(|p| [p.x, p.y]).collect(), ids: finder.ids().to_vec() }, finder.sigma().to_vec())))
    };
    let mut pairs = Vec::new();
    for n in names {
        if let (Some(left), Some(mut right)) = (find(dir.join(format!("left{n}.jpg")))?, find(dir.join(format!("right{n}.jpg")))?) {
            // The board is symmetric, so each photograph's lattice may start at either end;
            // the two cameras look the same way, so the same corner is first in both when
            // the grid runs the same way across both images.
            let run = |v: &View| [v.corners[v.corners.len() - 1][0] - v.corners[0][0], v.corners[v.corners.len() - 1][1] - v.corners[0][1]];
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
    /// RMS distance of each pair's T_left_right from their mean: translation, rotation.
    spread_mm: f64,
    spread_deg: f64,
    max_mm: f64,
    max_deg: f64,
    baseline_mm: f64,
}

fn measure(pairs: &[Pair], board: Board, weighted: bool) -> Result<Measured, String> {
    // The photographs are 640×480.
    let (w, h) = (640, 480);
    let left_views: Vec<View> = pairs.iter().map(|p| p.left.0.clone()).collect();
    let right_views: Vec<View> = pairs.iter().map(|p| p.right.0.clone()).collect();
    let (left, right) = (calibrate(&left_views, &board, w, h, Flags::default())?, calibrate(&right_views, &board, w, h, Flags::default())?);
    let options = SolverOptions::new("ippe-lm");
    let (mut sl, mut sr) = (PnpSolver::new(&left.camera, &board, &options)?, PnpSolver::new(&right.camera, &board, &options)?);
    let mut transforms: Vec<(Matrix3<f64>, Vector3<f64>)> = Vec::new();
    for p in pairs {
        let sigma = |s: &[f32]| if weighted { s.to_vec() } else { Vec::new() };
        let l = sl.solve(&p.left.0.corners, &p.left.0.ids, &sigma(&p.left.1), 0.0).map_err(|e| format!("left{}.jpg: {e}", p.name))?;
        let r = sr.solve(&p.right.0.corners, &p.right.0.ids, &sigma(&p.right.1), 0.0).map_err(|e| format!("right{}.jpg: {e}", p.name))?;
        let (rl, tl) = (matrix_from_rvec(l.rvec), Vector3::from(l.tvec));
        let (rr, tr) = (matrix_from_rvec(r.rvec), Vector3::from(r.tvec));
        // T_left_right = T_left_board · T_right_board⁻¹.
        let rot = rl * rr.transpose();
        transforms.push((rot, tl - rot * tr));
    }
    let n = transforms.len() as f64;
    let t_mean = transforms.iter().map(|(_, t)| t).sum::<Vector3<f64>>() / n;
    // The chordal mean of the rotations: the sum projected back onto SO(3).
    let sum = transforms.iter().map(|(r, _)| r).sum::<Matrix3<f64>>();
    let svd = sum.svd(true, true);
    let (u, vt) = (svd.u.ok_or("no SVD")?, svd.v_t.ok_or("no SVD")?);
    let mut fix = Matrix3::identity();
    fix[(2, 2)] = (u * vt).determinant().signum();
    let r_mean = u * fix * vt;
    let dt: Vec<f64> = transforms.iter().map(|(_, t)| 1e3 * (t - t_mean).norm()).collect();
    let dr: Vec<f64> = transforms.iter().map(|(r, _)| angle_between(r, &r_mean).to_degrees()).collect();
    let rms = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt();
    let max = |v: &[f64]| v.iter().cloned().fold(0.0, f64::max);
    Ok(Measured { pairs: pairs.len(), rms_px: (left.rms_px, right.rms_px), spread_mm: rms(&dt), spread_deg: rms(&dr), max_mm: max(&dt), max_deg: max(&dr), baseline_mm: 1e3 * t_mean.norm() })
}
