//! `posewatch bench vision`: detection rate and pose accuracy per distance band and per
//! detector × solver, against the renderer's exact truth, and the time a frame without a
//! board costs each detector. Every detector and solver sees the same rendered pixels, so the
//! figures compare side by side. The frames are independent random views (no continuity).

use std::path::PathBuf;
use std::time::Instant;

use nalgebra::Vector3;
use opencv::core::{Mat, CV_8UC3};
use opencv::prelude::*;
use posewatch_stages::maths::geometry::{angle_between, matrix_from_rvec};
use posewatch_stages::synthetic::render::Look;
use posewatch_stages::synthetic::sequence::{visibility, Settings};
use posewatch_stages::synthetic::trajectory::Trajectory;
use posewatch_stages::vision::board::Board;
use posewatch_stages::vision::camera::Camera;
use posewatch_stages::vision::detector::{Detector, Search, SUBPIX_HALF_MAX};
use posewatch_stages::vision::{CornerFinder, PnpSolver, SolverOptions, DETECTORS, SOLVERS};
use serde_json::json;

use crate::Failure;

#[derive(clap::Args)]
pub struct Args {
    #[arg(long, default_value = "configs/camera_640x480.yml")]
    pub camera: PathBuf,
    /// Board in inner corners (the seed's 5 × 6 squares board is 4x5).
    #[arg(long, default_value = "4x5")]
    pub board: String,
    #[arg(long, default_value_t = 0.05)]
    pub square: f64,
    /// Frames per distance band.
    #[arg(long, default_value_t = 200)]
    pub frames: u64,
    /// Frames without a board per background (grass, clutter).
    #[arg(long, default_value_t = 20)]
    pub empty_frames: u64,
    #[arg(long)]
    pub json: Option<PathBuf>,
}

/// A band of the study: a name, a distance range, and how the frames look.
struct Band {
    name: &'static str,
    near: f64,
    far: f64,
    lighting: &'static str,
    noise: f32,
    blur: f64,
    max_tilt: f64,
}

const BANDS: &[Band] = &[
    Band { name: "1 m", near: 0.8, far: 1.2, lighting: "even", noise: 2.0, blur: 0.0, max_tilt: 50.0 },
    Band { name: "2 m", near: 1.8, far: 2.2, lighting: "even", noise: 2.0, blur: 0.0, max_tilt: 50.0 },
    Band { name: "3 m", near: 2.8, far: 3.2, lighting: "even", noise: 2.0, blur: 0.0, max_tilt: 50.0 },
    Band { name: "4 m", near: 3.8, far: 4.2, lighting: "even", noise: 2.0, blur: 0.0, max_tilt: 50.0 },
    // The target: the seed's board under a drone, facing the camera within 25°, in
    // noisy, low-contrast, slightly soft frames at 1.5–3.2 m: where planar poses are ambiguous.
    Band { name: "1.5–3.2 m noisy low-contrast facing", near: 1.5, far: 3.2, lighting: "low-contrast", noise: 5.0, blur: 0.7, max_tilt: 25.0 },
];

pub fn main(a: Args) -> Result<(), Failure> {
    let camera = Camera::load(&a.camera).map_err(Failure::Input)?;
    let board = Board::parse(&a.board, a.square, false).map_err(Failure::Input)?;
    let mut rows = Vec::new();
    println!("| band | max tilt ° | detector | solver | whole board in view | with a pose | t median mm | t p95 mm | r median ° | r p95 ° |");
    println!("|---|---:|---|---|---:|---:|---:|---:|---:|---:|");
    for (b, band) in BANDS.iter().enumerate() {
        let look = Look { background: "smooth".into(), lighting: band.lighting.into(), blur_px: band.blur, noise: band.noise, seed: 100 + b as u64 };
        let settings = Settings { near_m: band.near, far_m: band.far, max_tilt_deg: band.max_tilt, supersample: 3, look, ..Settings::new(camera.clone(), board, Trajectory::Random, 30.0, a.frames as f64 / 30.0) };
        for row in accuracy(&settings, a.frames).map_err(Failure::Run)? {
            println!(
                "| {} | {} | {} | {} | {} | {:.1} % | {:.1} | {:.1} | {:.2} | {:.2} |",
                band.name, band.max_tilt, row.detector, row.solver, row.visible, 100.0 * row.posed as f64 / row.visible.max(1) as f64, row.t_mm.0, row.t_mm.1, row.r_deg.0, row.r_deg.1
            );
            rows.push(json!({"band": band.name, "near_m": band.near, "far_m": band.far, "lighting": band.lighting, "noise": band.noise, "blur_px": band.blur, "max_tilt_deg": band.max_tilt,
                "detector": row.detector, "solver": row.solver, "visible": row.visible, "posed": row.posed,
                "t_median_mm": row.t_mm.0, "t_p95_mm": row.t_mm.1, "r_median_deg": row.r_deg.0, "r_p95_deg": row.r_deg.1}));
        }
    }
    println!();
    println!("| frames without a board | detector | frames | total s | mean ms | max ms |");
    println!("|---|---|---:|---:|---:|---:|");
    let mut empty = Vec::new();
    for background in ["grass", "clutter"] {
        let look = Look { background: background.into(), seed: 7, ..Look::default() };
        let settings = Settings { absent: 1.0, look, ..Settings::new(camera.clone(), board, Trajectory::Random, 30.0, a.empty_frames as f64 / 30.0) };
        for (detector, times) in empty_frames(&settings, a.empty_frames).map_err(Failure::Run)? {
            let total: f64 = times.iter().sum();
            let max = times.iter().cloned().fold(0.0, f64::max);
            println!("| {background} | {detector} | {} | {total:.2} | {:.1} | {:.1} |", times.len(), 1e3 * total / times.len().max(1) as f64, 1e3 * max);
            empty.push(json!({"background": background, "detector": detector, "frames": times.len(), "total_s": total, "max_ms": 1e3 * max}));
        }
    }
    println!();
    println!("| partly hidden views, 0.6–1.2 m | frames | with a pose | t median mm | t p95 mm | r median ° | r p95 ° |");
    println!("|---|---:|---:|---:|---:|---:|---:|");
    let mut partial_rows = Vec::new();
    for name in ["4x5", "charuco:4x5"] {
        let b = Board::parse(name, a.square, false).map_err(Failure::Input)?;
        let settings = Settings { near_m: 0.6, far_m: 1.2, max_tilt_deg: 40.0, occlusion: 1.0, supersample: 3, ..Settings::new(camera.clone(), b, Trajectory::Random, 30.0, a.frames as f64 / 30.0) };
        let (n, mut t, mut r) = partial(&settings, a.frames).map_err(Failure::Run)?;
        let (tm, rm) = (median_p95(&mut t), median_p95(&mut r));
        println!("| {name} | {n} | {} | {:.1} | {:.1} | {:.2} | {:.2} |", t.len(), tm.0, tm.1, rm.0, rm.1);
        partial_rows.push(json!({"board": name, "frames": n, "posed": t.len(), "t_median_mm": tm.0, "t_p95_mm": tm.1, "r_median_deg": rm.0, "r_p95_deg": rm.1}));
    }
    println!();
    println!("| hover video, 1.0–1.6 m | frames | found | mean ms | p99 ms | max ms |");
    println!("|---|---:|---:|---:|---:|---:|");
    let mut streams = Vec::new();
    let settings = Settings::new(camera.clone(), board, Trajectory::Hover, 30.0, a.frames as f64 / 30.0);
    for (name, mut times, found) in stream(&settings, a.frames).map_err(Failure::Run)? {
        let mean = 1e3 * times.iter().sum::<f64>() / times.len().max(1) as f64;
        times.sort_by(f64::total_cmp);
        let (p99, max) = (1e3 * times[(times.len() - 1) * 99 / 100], 1e3 * times[times.len() - 1]);
        println!("| {name} | {} | {found} | {mean:.1} | {p99:.1} | {max:.1} |", times.len());
        streams.push(json!({"search": name, "frames": times.len(), "found": found, "mean_ms": mean, "p99_ms": p99, "max_ms": max}));
    }
    if let Some(path) = &a.json {
        let doc = json!({"camera": a.camera, "board": a.board, "square_m": a.square, "accuracy": rows, "no_board": empty, "stream": streams, "partial": partial_rows});
        std::fs::write(path, serde_json::to_string_pretty(&doc).unwrap_or_default()).map_err(|e| Failure::Run(format!("{}: {e}", path.display())))?;
    }
    Ok(())
}

struct Row {
    detector: &'static str,
    solver: &'static str,
    /// Frames with every corner in view, and those of them with a pose.
    visible: usize,
    posed: usize,
    /// (median, p95) of the board centre's position error and of the rotation error.
    t_mm: (f64, f64),
    r_deg: (f64, f64),
}

fn accuracy(settings: &Settings, frames: u64) -> Result<Vec<Row>, String> {
    let mut seq = settings.build()?;
    let (camera, board) = (&settings.camera, &settings.board);
    let mut finders: Vec<_> = DETECTORS.iter().map(|d| Detector::parse(d).and_then(|det| CornerFinder::new(*board, det, SUBPIX_HALF_MAX))).collect::<Result<_, _>>()?;
    let mut solvers: Vec<_> = SOLVERS.iter().map(|s| PnpSolver::new(camera, board, &SolverOptions::new(s))).collect::<Result<_, _>>()?;
    let mut errors = vec![vec![(Vec::new(), Vec::new()); SOLVERS.len()]; DETECTORS.len()];
    let mut visible = 0;
    // OpenCV's defaults, as its tutorials use them: classic detector, cornerSubPix 11×11,
    // ITERATIVE, no orientation rule and no fit gate.
    let mut default_solver = PnpSolver::new(camera, board, &SolverOptions { max_rms_px: f64::MAX, ..SolverOptions::new("iterative") })?;
    let mut default_errors = (Vec::new(), Vec::new());
    let mut grey = Mat::default();
    let mut frame = Mat::new_rows_cols_with_default(camera.height as i32, camera.width as i32, CV_8UC3, 0.into()).map_err(|e| e.message)?;
    let threads = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    let centre = Vector3::from(board.centre());
    for index in 0..frames {
        let shot = seq.script.shot(index);
        let Some((r_true, t_true)) = shot.pose else { continue };
        if visibility(camera, board, &shot)?.corners_visible < board.corners() {
            continue;
        }
        visible += 1;
        seq.renderer.render(&shot, index, threads, frame.data_bytes_mut().map_err(|e| e.message)?)?;
        for (d, finder) in finders.iter_mut().enumerate() {
            if finder.find(&frame)?.is_err() {
                continue;
            }
            let corners: Vec<[f32; 2]> = finder.corners().iter().map(|p| [p.x, p.y]).collect();
            let ids = finder.ids().to_vec();
            for (s, solver) in solvers.iter_mut().enumerate() {
                let Ok(p) = solver.solve(&corners, &ids, shot.t_s) else { continue };
                let r = matrix_from_rvec(p.rvec);
                let c_est = r * centre + Vector3::from(p.tvec);
                errors[d][s].0.push(1e3 * (c_est - (r_true * centre + t_true)).norm());
                errors[d][s].1.push(angle_between(&r, &r_true).to_degrees());
            }
        }
        if let Some(corners) = opencv_defaults(&frame, board, &mut grey)? {
            let ids: Vec<u16> = (0..corners.len() as u16).collect();
            if let Ok(p) = default_solver.solve(&corners, &ids, shot.t_s) {
                let r = matrix_from_rvec(p.rvec);
                default_errors.0.push(1e3 * (r * centre + Vector3::from(p.tvec) - (r_true * centre + t_true)).norm());
                default_errors.1.push(angle_between(&r, &r_true).to_degrees());
            }
        }
    }
    let mut rows = Vec::new();
    for (d, detector) in DETECTORS.iter().enumerate() {
        for (s, solver) in SOLVERS.iter().enumerate() {
            let (t, r) = &mut errors[d][s];
            rows.push(Row { detector, solver, visible, posed: t.len(), t_mm: median_p95(t), r_deg: median_p95(r) });
        }
    }
    let (t, r) = &mut default_errors;
    rows.push(Row { detector: "OpenCV defaults", solver: "iterative", visible, posed: t.len(), t_mm: median_p95(t), r_deg: median_p95(r) });
    Ok(rows)
}

/// Corners as OpenCV's calibration tutorial finds them: findChessboardCorners with its
/// default flags (adaptive threshold, normalise), cornerSubPix with an 11×11 window.
fn opencv_defaults(frame: &Mat, board: &Board, grey: &mut Mat) -> Result<Option<Vec<[f32; 2]>>, String> {
    use opencv::core::{Point2f, Size, TermCriteria, Vector};
    opencv::imgproc::cvt_color(frame, grey, opencv::imgproc::COLOR_BGR2GRAY, 0).map_err(|e| e.message)?;
    let mut corners = Vector::<Point2f>::new();
    let flags = opencv::calib3d::CALIB_CB_ADAPTIVE_THRESH | opencv::calib3d::CALIB_CB_NORMALIZE_IMAGE;
    if !opencv::calib3d::find_chessboard_corners(&*grey, Size::new(board.cols as i32, board.rows as i32), &mut corners, flags).map_err(|e| e.message)? {
        return Ok(None);
    }
    let criteria = TermCriteria::new(opencv::core::TermCriteria_EPS + opencv::core::TermCriteria_COUNT, 30, 0.001).map_err(|e| e.message)?;
    opencv::imgproc::corner_sub_pix(&*grey, &mut corners, Size::new(11, 11), Size::new(-1, -1), criteria).map_err(|e| e.message)?;
    Ok(Some(corners.iter().map(|p| [p.x, p.y]).collect()))
}

/// Poses of views each with a bar across part of the board: (frames, position errors mm,
/// rotation errors °), through the detect stage's finder and the default solver.
fn partial(settings: &Settings, frames: u64) -> Result<(usize, Vec<f64>, Vec<f64>), String> {
    let mut seq = settings.build()?;
    let (camera, board) = (&settings.camera, &settings.board);
    let mut finder = CornerFinder::new(*board, Detector::Sb, SUBPIX_HALF_MAX)?;
    let mut solver = PnpSolver::new(camera, board, &SolverOptions::new("ippe-lm"))?;
    let mut frame = Mat::new_rows_cols_with_default(camera.height as i32, camera.width as i32, CV_8UC3, 0.into()).map_err(|e| e.message)?;
    let centre = Vector3::from(board.centre());
    let (mut n, mut t_err, mut r_err) = (0, Vec::new(), Vec::new());
    for index in 0..frames {
        let shot = seq.script.shot(index);
        let Some((r_true, t_true)) = shot.pose else { continue };
        n += 1;
        seq.renderer.render(&shot, index, 2, frame.data_bytes_mut().map_err(|e| e.message)?)?;
        if finder.find(&frame)?.is_err() {
            continue;
        }
        let corners: Vec<[f32; 2]> = finder.corners().iter().map(|p| [p.x, p.y]).collect();
        if let Ok(p) = solver.solve(&corners, finder.ids(), shot.t_s) {
            let r = matrix_from_rvec(p.rvec);
            t_err.push(1e3 * (r * centre + Vector3::from(p.tvec) - (r_true * centre + t_true)).norm());
            r_err.push(angle_between(&r, &r_true).to_degrees());
        }
    }
    Ok((n, t_err, r_err))
}

/// Seconds each frame without a board costs each detector.
fn empty_frames(settings: &Settings, frames: u64) -> Result<Vec<(&'static str, Vec<f64>)>, String> {
    let images = render_all(settings, frames)?;
    let mut out = Vec::new();
    let budgeted = Search { track: true, budget_ms: STREAM_BUDGET_MS };
    for (name, detector, search) in [("sb", Detector::Sb, Search::default()), ("classic", Detector::Classic, Search::default()), ("sb, tracking, 25 ms budget", Detector::Sb, budgeted)] {
        let mut finder = CornerFinder::with_search(settings.board, detector, SUBPIX_HALF_MAX, search)?;
        let times = images
            .iter()
            .map(|img| {
                let t = Instant::now();
                finder.find(img).map(|_| t.elapsed().as_secs_f64())
            })
            .collect::<Result<Vec<_>, _>>()?;
        out.push((name, times));
    }
    Ok(out)
}

/// Every frame of a sequence, rendered up front so that only detection is timed.
fn render_all(settings: &Settings, frames: u64) -> Result<Vec<Mat>, String> {
    let mut seq = settings.build()?;
    let camera = &settings.camera;
    let threads = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    (0..frames)
        .map(|index| {
            let mut frame = Mat::new_rows_cols_with_default(camera.height as i32, camera.width as i32, CV_8UC3, 0.into()).map_err(|e| e.message)?;
            seq.renderer.render(&seq.script.shot(index), index, threads, frame.data_bytes_mut().map_err(|e| e.message)?)?;
            Ok(frame)
        })
        .collect()
}

/// The detect stage's default budget.
const STREAM_BUDGET_MS: f64 = 25.0;

/// Detection time per frame over a video of the board in view: whole-frame search against
/// tracking around the last detection. Returns (name, seconds per frame, frames found).
fn stream(settings: &Settings, frames: u64) -> Result<Vec<(&'static str, Vec<f64>, usize)>, String> {
    let images = render_all(settings, frames)?;
    let mut out = Vec::new();
    for (name, search) in [("sb, whole frame", Search::default()), ("sb, tracking, 25 ms budget", Search { track: true, budget_ms: STREAM_BUDGET_MS })] {
        let mut finder = CornerFinder::with_search(settings.board, Detector::Sb, SUBPIX_HALF_MAX, search)?;
        let (mut times, mut found) = (Vec::new(), 0);
        for img in &images {
            let t = Instant::now();
            found += finder.find(img)?.is_ok() as usize;
            times.push(t.elapsed().as_secs_f64());
        }
        out.push((name, times, found));
    }
    Ok(out)
}

fn median_p95(v: &mut [f64]) -> (f64, f64) {
    if v.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    v.sort_by(f64::total_cmp);
    let at = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize];
    (at(0.5), at(0.95))
}
