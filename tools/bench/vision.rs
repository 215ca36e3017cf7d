//! `posewatch bench vision`: detection rate and pose accuracy per distance band and per
//! detector × solver, corner and pose accuracy per sub-pixel refinement, against the
//! renderer's exact truth, and the time a frame without a board costs each detector. Every detector and solver sees the same rendered pixels, so the
//! figures compare side by side. The frames are independent random views (no continuity).

use std::path::PathBuf;
use std::time::Instant;

use nalgebra::Vector3;
use opencv::core::{Mat, CV_8UC3};
use opencv::prelude::*;
use posewatch_engine::stage::params::Choices;
use posewatch_stages::maths::geometry::{angle_between, matrix_from_rvec};
use posewatch_stages::synthetic::look::{Background, Lighting, Look, Preset, Tweaks};
use posewatch_stages::synthetic::sequence::{visibility, Settings};
use posewatch_stages::synthetic::trajectory::{Shot, Trajectory};
use posewatch_stages::vision::board::{Board, BoardSize};
use posewatch_stages::vision::camera::Camera;
use posewatch_stages::vision::detector::{Detector, Search, Tally, RECENT_FRAMES, SUBPIX_HALF_MAX};
use posewatch_stages::vision::refine::Refiner;
use posewatch_stages::vision::{CornerFinder, PnpSolver, Solver, SolverOptions, DETECTORS, SOLVERS};
use serde_json::json;

use crate::failure::Failure;

#[derive(clap::Args)]
pub struct Args {
    #[arg(long, default_value = "configs/camera_640x480.yml")]
    pub camera: PathBuf,
    /// Board in inner corners (the seed's 5 × 6 squares board is 4x5).
    #[arg(long, default_value = "4x5", value_parser = crate::choice::text::<BoardSize>)]
    pub board: BoardSize,
    #[arg(long, default_value_t = 0.05)]
    pub square: f64,
    /// Frames per distance band.
    #[arg(long, default_value_t = 200)]
    pub frames: u64,
    /// Frames without a board per background (grass, clutter), searched as photographs.
    #[arg(long, default_value_t = 20)]
    pub empty_frames: u64,
    /// Frames without a board per background searched as a stream (the detect stage's way):
    /// long enough to show what a frame costs once the board has been gone for a second.
    #[arg(long, default_value_t = 150)]
    pub empty_stream_frames: u64,
    /// The HD camera of the stream section's HD videos.
    #[arg(long, default_value = "configs/camera_1280x720.yml")]
    pub hd_camera: PathBuf,
    /// The stereo section's photographs: leftNN.jpg and rightNN.jpg pairs.
    #[arg(long, default_value = "/usr/share/doc/opencv-doc/examples/data")]
    pub stereo_dir: PathBuf,
    /// Run only these sections (default: all).
    #[arg(long, value_enum, value_delimiter = ',')]
    pub only: Vec<Section>,
    #[arg(long)]
    pub json: Option<PathBuf>,
}

#[derive(clap::ValueEnum, Clone, Copy, PartialEq, Eq, Debug)]
pub enum Section {
    /// Detection rate and pose error per distance band, detector and solver.
    Accuracy,
    /// Corner and pose error per distance band and sub-pixel refinement.
    Refine,
    /// Time a frame without a board costs each detector.
    Empty,
    /// Boards with a bar across them.
    Partial,
    /// The spread of a stereo pair's left-to-right transform over OpenCV's sample photographs.
    Stereo,
    /// Time and pose error per frame over videos with the board in view, VGA and HD.
    Stream,
    /// A video's track, raw and smoothed at a fixed lag, against truth, with NEES.
    Smooth,
    /// A hand-held board through a field camera (exposure, rolling shutter, JPEG, the field
    /// look), posewatch's pipeline beside OpenCV's defaults, and the rolling-shutter solve.
    Field,
}

/// A video of the stream section.
struct Video {
    name: String,
    settings: Settings,
}

/// The stream section's videos: a hovering board, a hand-held one (slow wandering with a fast
/// tremor) and the board under the demo's simulated flight (the fastest, and it leaves the
/// view), at VGA and at HD, noisy as a real camera.
fn stream_videos(a: &Args) -> Result<Vec<Video>, Failure> {
    let board = Board::new(a.board, a.square, false).map_err(Failure::Input)?;
    let mut out = Vec::new();
    for path in [&a.camera, &a.hd_camera] {
        let camera = Camera::load(path).map_err(Failure::Input)?;
        for (trajectory, name) in [
            (Trajectory::Hover, "hover"),
            (Trajectory::Handheld, "hand-held"),
            (Trajectory::Flight, "flight (the demo's)"),
        ] {
            let look = Look { noise: 2.0, seed: 11, ..Look::default() };
            let settings = Settings {
                near_m: 1.0,
                far_m: 2.5,
                look,
                ..Settings::new(camera.clone(), board, trajectory, 30.0, a.frames as f64 / 30.0)
            };
            out.push(Video { name: format!("{name} {}x{}", camera.width, camera.height), settings });
        }
    }
    Ok(out)
}

/// A band of the study: a name, a distance range, and how the frames look.
struct Band {
    name: &'static str,
    near: f64,
    far: f64,
    lighting: Lighting,
    noise: f32,
    blur: f64,
    max_tilt: f64,
}

const BANDS: &[Band] = &[
    Band { name: "1 m", near: 0.8, far: 1.2, lighting: Lighting::Even, noise: 2.0, blur: 0.0, max_tilt: 50.0 },
    Band { name: "2 m", near: 1.8, far: 2.2, lighting: Lighting::Even, noise: 2.0, blur: 0.0, max_tilt: 50.0 },
    Band { name: "3 m", near: 2.8, far: 3.2, lighting: Lighting::Even, noise: 2.0, blur: 0.0, max_tilt: 50.0 },
    Band { name: "4 m", near: 3.8, far: 4.2, lighting: Lighting::Even, noise: 2.0, blur: 0.0, max_tilt: 50.0 },
    // The target: the seed's board under a drone, facing the camera within 25°, in
    // noisy, low-contrast, slightly soft frames at 1.5–3.2 m: where planar poses are ambiguous.
    Band {
        name: "1.5–3.2 m noisy low-contrast facing",
        near: 1.5,
        far: 3.2,
        lighting: Lighting::LowContrast,
        noise: 5.0,
        blur: 0.7,
        max_tilt: 25.0,
    },
];

pub fn main(a: Args) -> Result<(), Failure> {
    let camera = Camera::load(&a.camera).map_err(Failure::Input)?;
    let board = Board::new(a.board, a.square, false).map_err(Failure::Input)?;
    let wants = |s: Section| a.only.is_empty() || a.only.contains(&s);
    let mut doc = json!({"camera": a.camera, "board": a.board, "square_m": a.square});
    if wants(Section::Accuracy) {
        doc["accuracy"] = accuracy_section(&a, &camera, board)?.into();
    }
    if wants(Section::Refine) {
        doc["refine"] = refine_section(&a, &camera, board)?.into();
    }
    if wants(Section::Empty) {
        doc["no_board"] = empty_section(&a, &camera, board)?.into();
    }
    if wants(Section::Partial) {
        doc["partial"] = partial_section(&a, &camera)?.into();
    }
    if wants(Section::Stereo) {
        doc["stereo"] = crate::bench::stereo::section(&a.stereo_dir)?.into();
    }
    if wants(Section::Stream) {
        doc["stream"] = stream_section(&a)?.into();
    }
    if wants(Section::Smooth) {
        doc["smooth"] = smooth_section(&a, &camera, board)?.into();
    }
    if wants(Section::Field) {
        doc["field"] = field_section(&a, &camera)?.into();
    }
    if let Some(path) = &a.json {
        std::fs::write(path, serde_json::to_string_pretty(&doc).unwrap_or_default())
            .map_err(|e| Failure::Run(format!("{}: {e}", path.display())))?;
    }
    Ok(())
}

/// The settings of band `b`: random independent views, 3×3 supersampled.
fn band_settings(a: &Args, camera: &Camera, board: Board, b: usize) -> Settings {
    let band = &BANDS[b];
    let look = Look {
        background: Background::Smooth,
        lighting: band.lighting,
        blur_px: band.blur,
        noise: band.noise,
        seed: 100 + b as u64,
        ..Look::default()
    };
    Settings {
        near_m: band.near,
        far_m: band.far,
        max_tilt_deg: band.max_tilt,
        supersample: 3,
        look,
        ..Settings::new(camera.clone(), board, Trajectory::Random, 30.0, a.frames as f64 / 30.0)
    }
}

fn accuracy_section(a: &Args, camera: &Camera, board: Board) -> Result<Vec<serde_json::Value>, Failure> {
    let mut rows = Vec::new();
    println!("| band | max tilt ° | detector | solver | whole board in view | with a pose | t median mm | t p95 mm | r median ° | r p95 ° |");
    println!("|---|---:|---|---|---:|---:|---:|---:|---:|---:|");
    for (b, band) in BANDS.iter().enumerate() {
        let settings = band_settings(a, camera, board, b);
        for row in accuracy(&settings, a.frames).map_err(Failure::Run)? {
            println!(
                "| {} | {} | {} | {} | {} | {:.1} % | {:.1} | {:.1} | {:.2} | {:.2} |",
                band.name,
                band.max_tilt,
                row.detector,
                row.solver,
                row.visible,
                100.0 * row.posed as f64 / row.visible.max(1) as f64,
                row.t_mm.0,
                row.t_mm.1,
                row.r_deg.0,
                row.r_deg.1
            );
            rows.push(json!({"band": band.name, "near_m": band.near, "far_m": band.far, "lighting": band.lighting.word(), "noise": band.noise, "blur_px": band.blur, "max_tilt_deg": band.max_tilt,
                "detector": row.detector, "solver": row.solver, "visible": row.visible, "posed": row.posed,
                "t_median_mm": row.t_mm.0, "t_p95_mm": row.t_mm.1, "r_median_deg": row.r_deg.0, "r_p95_deg": row.r_deg.1}));
        }
    }
    println!();
    Ok(rows)
}

fn refine_section(a: &Args, camera: &Camera, board: Board) -> Result<Vec<serde_json::Value>, Failure> {
    let mut rows = Vec::new();
    println!("| band | refinement | corner weights | with a pose | corner median px | corner p95 px | t median mm | t p95 mm | r median ° | r p95 ° |");
    println!("|---|---|---|---:|---:|---:|---:|---:|---:|---:|");
    for (b, band) in BANDS.iter().enumerate() {
        for row in refinements(&band_settings(a, camera, board, b), a.frames).map_err(Failure::Run)? {
            let (mut c, mut t, mut r) = (row.corner_px, row.t_mm, row.r_deg);
            let (cm, tm, rm) = (median_p95(&mut c), median_p95(&mut t), median_p95(&mut r));
            println!(
                "| {} | {} | {} | {} / {} | {:.3} | {:.3} | {:.2} | {:.2} | {:.3} | {:.3} |",
                band.name,
                row.refiner,
                row.weights,
                t.len(),
                row.visible,
                cm.0,
                cm.1,
                tm.0,
                tm.1,
                rm.0,
                rm.1
            );
            rows.push(json!({"band": band.name, "refine": row.refiner, "weights": row.weights, "visible": row.visible, "posed": t.len(),
                "corner_median_px": cm.0, "corner_p95_px": cm.1, "t_median_mm": tm.0, "t_p95_mm": tm.1, "r_median_deg": rm.0, "r_p95_deg": rm.1}));
        }
    }
    println!();
    Ok(rows)
}

/// One refinement's errors over a band.
struct RefineRow {
    refiner: &'static str,
    weights: &'static str,
    visible: usize,
    corner_px: Vec<f64>,
    t_mm: Vec<f64>,
    r_deg: Vec<f64>,
}

/// Each refinement on the same frames, SB finding the board and `ippe-lm` solving it; the
/// fits once with their corner weights and once without, to show what the weights add.
/// A frame counts for every refinement only if every one found the board in it.
fn refinements(settings: &Settings, frames: u64) -> Result<Vec<RefineRow>, String> {
    const WAYS: [(Refiner, bool); 5] = [
        (Refiner::Subpix, false),
        (Refiner::Symmetry, false),
        (Refiner::Symmetry, true),
        (Refiner::Model, false),
        (Refiner::Model, true),
    ];
    let (camera, board) = (&settings.camera, &settings.board);
    let mut finders: Vec<_> = WAYS
        .iter()
        .map(|(r, _)| CornerFinder::new(*board, Detector::Sb, SUBPIX_HALF_MAX).map(|f| f.refining(*r)))
        .collect::<Result<_, _>>()?;
    let mut solvers: Vec<_> = WAYS
        .iter()
        .map(|_| PnpSolver::new(camera, board, &SolverOptions::new(Solver::IppeLm)))
        .collect::<Result<_, _>>()?;
    let mut rows: Vec<RefineRow> = WAYS
        .iter()
        .map(|(r, w)| RefineRow {
            refiner: r.name(),
            weights: if *w { "1/(σ²+σ̃²)" } else { "equal" },
            visible: 0,
            corner_px: Vec::new(),
            t_mm: Vec::new(),
            r_deg: Vec::new(),
        })
        .collect();
    let centre = Vector3::from(board.centre());
    whole_board_views(settings, frames, |frame, shot, r_true, t_true| {
        rows.iter_mut().for_each(|r| r.visible += 1);
        let mut all = true;
        for finder in finders.iter_mut() {
            all &= finder.find(frame)?.is_ok();
        }
        if !all {
            return Ok(());
        }
        for (w, (finder, solver)) in finders.iter().zip(solvers.iter_mut()).enumerate() {
            let row = &mut rows[w];
            for (p, id) in finder.corners().iter().zip(finder.ids()) {
                let q = Vector3::from(board.object_point(*id as usize));
                let Some(truth) = camera.project(&(r_true * q + t_true)) else { continue };
                row.corner_px.push((p.x as f64 - truth[0]).hypot(p.y as f64 - truth[1]));
            }
            let corners = finder.points();
            let sigma = if WAYS[w].1 { finder.sigma() } else { &[] };
            let Ok(p) = solver.solve(&corners, finder.ids(), sigma, shot.t_s) else { continue };
            let r = matrix_from_rvec(p.rvec);
            row.t_mm.push(1e3 * (r * centre + Vector3::from(p.tvec) - (r_true * centre + t_true)).norm());
            row.r_deg.push(angle_between(&r, r_true).to_degrees());
        }
        Ok(())
    })?;
    Ok(rows)
}

/// Renders every frame of the sequence that has the whole board in view, and hands it to
/// `each` with its shot and its true pose (R, t of T_camera_board).
fn whole_board_views(
    settings: &Settings,
    frames: u64,
    mut each: impl FnMut(&Mat, &Shot, &nalgebra::Matrix3<f64>, &Vector3<f64>) -> Result<(), String>,
) -> Result<(), String> {
    let mut seq = settings.build()?;
    let (camera, board) = (&settings.camera, &settings.board);
    let mut frame = Mat::new_rows_cols_with_default(camera.height as i32, camera.width as i32, CV_8UC3, 0.into())
        .map_err(|e| e.message)?;
    let threads = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    for index in 0..frames {
        let shot = seq.script.shot(index);
        let Some((r_true, t_true)) = shot.pose else { continue };
        if visibility(camera, board, &shot)?.corners_visible < board.corners() {
            continue;
        }
        seq.renderer.render(
            &shot,
            Some(&seq.script),
            index,
            threads,
            frame.data_bytes_mut().map_err(|e| e.message)?,
        )?;
        each(&frame, &shot, &r_true, &t_true)?;
    }
    Ok(())
}

fn empty_section(a: &Args, camera: &Camera, board: Board) -> Result<Vec<serde_json::Value>, Failure> {
    let mut rows = Vec::new();
    println!("| frames without a board | detector | frames | total s | mean ms | max ms |");
    println!("|---|---|---:|---:|---:|---:|");
    let frames = a.empty_frames.max(a.empty_stream_frames);
    for kind in [Background::Grass, Background::Clutter] {
        let (look, background) = (Look { background: kind, seed: 7, ..Look::default() }, kind.word());
        let settings = Settings {
            absent: 1.0,
            look,
            ..Settings::new(camera.clone(), board, Trajectory::Random, 30.0, frames as f64 / 30.0)
        };
        for (detector, times) in empty_frames(&settings, a.empty_frames, a.empty_stream_frames).map_err(Failure::Run)? {
            let total: f64 = times.iter().sum();
            let max = times.iter().cloned().fold(0.0, f64::max);
            println!(
                "| {background} | {detector} | {} | {total:.2} | {:.1} | {:.1} |",
                times.len(),
                1e3 * total / times.len().max(1) as f64,
                1e3 * max
            );
            rows.push(json!({"background": background, "detector": detector, "frames": times.len(), "total_s": total, "max_ms": 1e3 * max}));
        }
    }
    println!();
    Ok(rows)
}

fn partial_section(a: &Args, camera: &Camera) -> Result<Vec<serde_json::Value>, Failure> {
    let mut rows = Vec::new();
    println!(
        "| partly hidden views, 0.6–1.2 m | frames | with a pose | t median mm | t p95 mm | r median ° | r p95 ° |"
    );
    println!("|---|---:|---:|---:|---:|---:|---:|");
    for name in ["4x5", "charuco:4x5"] {
        let b = Board::parse(name, a.square, false).map_err(Failure::Input)?;
        let settings = Settings {
            near_m: 0.6,
            far_m: 1.2,
            max_tilt_deg: 40.0,
            occlusion: 1.0,
            supersample: 3,
            ..Settings::new(camera.clone(), b, Trajectory::Random, 30.0, a.frames as f64 / 30.0)
        };
        let (n, mut t, mut r) = partial(&settings, a.frames).map_err(Failure::Run)?;
        let (tm, rm) = (median_p95(&mut t), median_p95(&mut r));
        println!("| {name} | {n} | {} | {:.1} | {:.1} | {:.2} | {:.2} |", t.len(), tm.0, tm.1, rm.0, rm.1);
        rows.push(json!({"board": name, "frames": n, "posed": t.len(), "t_median_mm": tm.0, "t_p95_mm": tm.1, "r_median_deg": rm.0, "r_p95_deg": rm.1}));
    }
    println!();
    Ok(rows)
}

fn stream_section(a: &Args) -> Result<Vec<serde_json::Value>, Failure> {
    let mut rows = Vec::new();
    println!("| video | search | frames | found | followed / window / whole | mean ms | p99 ms | max ms | t median mm | t p95 mm | r median ° | r p95 ° |");
    println!("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
    for video in stream_videos(a)? {
        for mut row in stream(&video.settings, a.frames).map_err(Failure::Run)? {
            let mean = 1e3 * row.times.iter().sum::<f64>() / row.times.len().max(1) as f64;
            row.times.sort_by(f64::total_cmp);
            let (p99, max) = (1e3 * row.times[(row.times.len() - 1) * 99 / 100], 1e3 * row.times[row.times.len() - 1]);
            let (tm, rm) = (median_p95(&mut row.t_mm), median_p95(&mut row.r_deg));
            let t = row.tally;
            println!(
                "| {} | {} | {} | {} | {} / {} / {} | {mean:.2} | {p99:.2} | {max:.2} | {:.2} | {:.2} | {:.3} | {:.3} |",
                video.name, row.search, row.times.len(), row.found, t.followed, t.tracked, t.searched, tm.0, tm.1, rm.0, rm.1
            );
            rows.push(json!({"video": video.name, "search": row.search, "frames": row.times.len(), "found": row.found,
                "followed": t.followed, "window": t.tracked, "whole": t.searched, "over_budget": t.over_budget, "stretched": t.stretched,
                "mean_ms": mean, "p99_ms": p99, "max_ms": max, "t_median_mm": tm.0, "t_p95_mm": tm.1, "r_median_deg": rm.0, "r_p95_deg": rm.1}));
        }
    }
    println!();
    Ok(rows)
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
    let (camera, board) = (&settings.camera, &settings.board);
    let mut finders: Vec<_> =
        DETECTORS.iter().map(|(_, d)| CornerFinder::new(*board, *d, SUBPIX_HALF_MAX)).collect::<Result<_, _>>()?;
    let mut solvers: Vec<_> = SOLVERS
        .iter()
        .map(|(_, s)| PnpSolver::new(camera, board, &SolverOptions::new(*s)))
        .collect::<Result<_, _>>()?;
    let mut errors = vec![vec![(Vec::new(), Vec::new()); SOLVERS.len()]; DETECTORS.len()];
    let mut visible = 0;
    // OpenCV's defaults, as its tutorials use them: classic detector, cornerSubPix 11×11,
    // ITERATIVE, no orientation rule and no fit gate.
    let mut default_solver = PnpSolver::new(
        camera,
        board,
        &SolverOptions { max_rms_px: f64::MAX, ..SolverOptions::new(Solver::Iterative) },
    )?;
    let mut default_errors = (Vec::new(), Vec::new());
    let mut grey = Mat::default();
    let centre = Vector3::from(board.centre());
    whole_board_views(settings, frames, |frame, shot, r_true, t_true| {
        visible += 1;
        for (d, finder) in finders.iter_mut().enumerate() {
            if finder.find(frame)?.is_err() {
                continue;
            }
            let corners = finder.points();
            let (ids, sigma) = (finder.ids().to_vec(), finder.sigma().to_vec());
            for (s, solver) in solvers.iter_mut().enumerate() {
                let Ok(p) = solver.solve(&corners, &ids, &sigma, shot.t_s) else { continue };
                let r = matrix_from_rvec(p.rvec);
                let c_est = r * centre + Vector3::from(p.tvec);
                errors[d][s].0.push(1e3 * (c_est - (r_true * centre + t_true)).norm());
                errors[d][s].1.push(angle_between(&r, r_true).to_degrees());
            }
        }
        if let Some(corners) = opencv_defaults(frame, board, &mut grey)? {
            let ids: Vec<u16> = (0..corners.len() as u16).collect();
            if let Ok(p) = default_solver.solve(&corners, &ids, &[], shot.t_s) {
                let r = matrix_from_rvec(p.rvec);
                default_errors.0.push(1e3 * (r * centre + Vector3::from(p.tvec) - (r_true * centre + t_true)).norm());
                default_errors.1.push(angle_between(&r, r_true).to_degrees());
            }
        }
        Ok(())
    })?;
    let mut rows = Vec::new();
    for (d, (detector, _)) in DETECTORS.iter().enumerate() {
        for (s, (solver, _)) in SOLVERS.iter().enumerate() {
            let (t, r) = &mut errors[d][s];
            rows.push(Row { detector, solver, visible, posed: t.len(), t_mm: median_p95(t), r_deg: median_p95(r) });
        }
    }
    let (t, r) = &mut default_errors;
    rows.push(Row {
        detector: "OpenCV defaults",
        solver: "iterative",
        visible,
        posed: t.len(),
        t_mm: median_p95(t),
        r_deg: median_p95(r),
    });
    Ok(rows)
}

/// The field section's cameras: what the look adds, one part at a time, then all of it, all
/// of it solved as a rolling shutter (the camera file's `readout_ms`), and all of it outdoors
/// in the sun (a shadow edge and a glare across the board, an auto exposure lagging the sky):
/// (name, preset, what is set over it, lighting, rolling solve).
fn field_cameras() -> [(&'static str, Preset, Tweaks, Lighting, bool); 13] {
    let none = Tweaks::default;
    [
        ("clean", Preset::Clean, none(), Lighting::Even, false),
        ("exposure 8 ms", Preset::Clean, Tweaks { exposure_ms: Some(8.0), ..none() }, Lighting::Even, false),
        ("exposure 16 ms", Preset::Clean, Tweaks { exposure_ms: Some(16.0), ..none() }, Lighting::Even, false),
        ("exposure 30 ms", Preset::Clean, Tweaks { exposure_ms: Some(30.0), ..none() }, Lighting::Even, false),
        ("readout 10 ms", Preset::Clean, Tweaks { readout_ms: Some(10.0), ..none() }, Lighting::Even, false),
        ("readout 25 ms", Preset::Clean, Tweaks { readout_ms: Some(25.0), ..none() }, Lighting::Even, false),
        ("JPEG 60", Preset::Clean, Tweaks { jpeg_quality: Some(60), ..none() }, Lighting::Even, false),
        ("JPEG 75", Preset::Clean, Tweaks { jpeg_quality: Some(75), ..none() }, Lighting::Even, false),
        ("JPEG 90", Preset::Clean, Tweaks { jpeg_quality: Some(90), ..none() }, Lighting::Even, false),
        ("field look", Preset::Field, none(), Lighting::Even, false),
        ("field look, rolling solve", Preset::Field, none(), Lighting::Even, true),
        ("field look in the sun", Preset::Field, none(), Lighting::Sun, false),
        ("field look in the sun, rolling solve", Preset::Field, none(), Lighting::Sun, true),
    ]
}

/// A hand-held board (seed 5: rates of 6–85 °/s, median 29) of 0.1 m squares at 1.3–2.3 m,
/// `--frames` of it through each field camera: posewatch's pipeline as the detect and pose
/// stages run it (SB with tracking, ippe-lm) and OpenCV's defaults, on the frames with the
/// whole board in view; the errors against the renderer's truth, all frames and those at
/// 45 °/s or more; posewatch's time a frame (detection and pose, one thread).
fn field_section(a: &Args, camera: &Camera) -> Result<Vec<serde_json::Value>, Failure> {
    let board = Board::parse("4x5", 0.1, false).map_err(Failure::Input)?;
    let mut rows = Vec::new();
    println!("| camera | pipeline | whole board in view | with a pose | with a pose, smear ≤ {SMEAR_PX} px | t median mm | t p95 mm | r median ° | t median mm ≥ 45 °/s | mean ms | p99 ms |");
    println!("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|");
    for (name, preset, tweaks, lighting, rolling) in field_cameras() {
        let look = Look { seed: 5, lighting, ..Look::tuned(preset, &tweaks).map_err(|(_, e)| Failure::Input(e))? };
        let settings = Settings {
            near_m: 1.3,
            far_m: 2.3,
            look,
            supersample: 3,
            ..Settings::new(camera.clone(), board, Trajectory::Handheld, 30.0, a.frames as f64 / 30.0)
        };
        let solve_camera =
            Camera { readout_ms: if rolling { settings.look.readout_ms } else { 0.0 }, ..camera.clone() };
        let mut finder =
            CornerFinder::with_search(board, Detector::Sb, SUBPIX_HALF_MAX, DEFAULT_SEARCH).map_err(Failure::Run)?;
        let mut solver =
            PnpSolver::new(&solve_camera, &board, &SolverOptions::new(Solver::IppeLm)).map_err(Failure::Run)?;
        let mut default_solver = PnpSolver::new(
            camera,
            &board,
            &SolverOptions { max_rms_px: f64::MAX, ..SolverOptions::new(Solver::Iterative) },
        )
        .map_err(Failure::Run)?;
        let script = settings.script();
        let centre = Vector3::from(board.centre());
        let (mut ours, mut theirs, mut times, mut visible) = (Vec::new(), Vec::new(), Vec::new(), 0);
        // Frames whose smear is at most SMEAR_PX, and of those the ones posewatch posed.
        let (mut sharp, mut sharp_posed) = (0usize, 0usize);
        let exposure_s = settings.look.exposure_ms / 1e3;
        let mut grey = Mat::default();
        // (translation mm, rotation °, rate °/s) of a pose against the truth.
        let error =
            |rvec: [f64; 3], tvec: [f64; 3], shot: &Shot, r_true: &nalgebra::Matrix3<f64>, t_true: &Vector3<f64>| {
                let r = matrix_from_rvec(rvec);
                let rate = script.velocity_at(shot.t_s).map_or(0.0, |(w, _)| w.norm().to_degrees());
                (
                    1e3 * (r * centre + Vector3::from(tvec) - (r_true * centre + t_true)).norm(),
                    angle_between(&r, r_true).to_degrees(),
                    rate,
                )
            };
        whole_board_views(&settings, a.frames, |frame, shot, r_true, t_true| {
            visible += 1;
            let started = Instant::now();
            let pose = match finder.find(frame)? {
                Ok(_) => solver.solve(&finder.points(), finder.ids(), finder.sigma(), shot.t_s).ok(),
                Err(_) => None,
            };
            times.push(started.elapsed().as_secs_f64());
            if smear_px(camera, &board, &script, shot.t_s, exposure_s) <= SMEAR_PX {
                sharp += 1;
                sharp_posed += pose.is_some() as usize;
            }
            if let Some(p) = pose {
                ours.push(error(p.rvec, p.tvec, shot, r_true, t_true));
            }
            if let Some(corners) = opencv_defaults(frame, &board, &mut grey)? {
                let ids: Vec<u16> = (0..corners.len() as u16).collect();
                if let Ok(p) = default_solver.solve(&corners, &ids, &[], shot.t_s) {
                    theirs.push(error(p.rvec, p.tvec, shot, r_true, t_true));
                }
            }
            Ok(())
        })
        .map_err(Failure::Run)?;
        times.sort_by(f64::total_cmp);
        for (pipeline, e) in [("posewatch", &ours), ("OpenCV defaults", &theirs)] {
            let pick = |k: usize, fast: bool| {
                e.iter().filter(|x| !fast || x.2 >= 45.0).map(|x| [x.0, x.1][k]).collect::<Vec<f64>>()
            };
            let (t, r, t_fast) =
                (median_p95(&mut pick(0, false)), median_p95(&mut pick(1, false)), median_p95(&mut pick(0, true)));
            let timing = if pipeline == "posewatch" && !times.is_empty() {
                let mean = 1e3 * times.iter().sum::<f64>() / times.len() as f64;
                (format!("{mean:.2}"), format!("{:.2}", 1e3 * times[(times.len() - 1) * 99 / 100]))
            } else {
                ("".into(), "".into())
            };
            let sharp_share = if pipeline == "posewatch" {
                format!("{:.1} % of {sharp}", 100.0 * sharp_posed as f64 / sharp.max(1) as f64)
            } else {
                String::new()
            };
            println!("| {name} | {pipeline} | {visible} | {:.1} % | {sharp_share} | {:.2} | {:.2} | {:.3} | {:.2} | {} | {} |", 100.0 * e.len() as f64 / visible.max(1) as f64, t.0, t.1, r.0, t_fast.0, timing.0, timing.1);
            rows.push(json!({"camera": name, "pipeline": pipeline, "visible": visible, "posed": e.len(), "sharp": sharp, "sharp_posed": sharp_posed, "t_median_mm": t.0, "t_p95_mm": t.1, "r_median_deg": r.0, "t_median_fast_mm": t_fast.0}));
        }
    }
    println!();
    Ok(rows)
}

/// The smear the detection target allows, pixels.
const SMEAR_PX: f64 = 3.0;

/// How far the board's outer corners move in the image over an exposure of `exposure_s`
/// around `t_s`, pixels (the largest of the four), from the script's own motion.
fn smear_px(
    camera: &Camera,
    board: &Board,
    script: &posewatch_stages::synthetic::trajectory::Script,
    t_s: f64,
    exposure_s: f64,
) -> f64 {
    let (Some(a), Some(b)) = (script.pose_at(t_s - exposure_s / 2.0), script.pose_at(t_s + exposure_s / 2.0)) else {
        return 0.0;
    };
    let (w, h) = (board.cols as f64 * board.square_m, board.rows as f64 * board.square_m);
    [[0.0, 0.0], [w, 0.0], [0.0, h], [w, h]]
        .iter()
        .filter_map(|c| {
            let p = Vector3::new(c[0], c[1], 0.0);
            let (pa, pb) = (camera.project(&(a.0 * p + a.1))?, camera.project(&(b.0 * p + b.1))?);
            Some((pa[0] - pb[0]).hypot(pa[1] - pb[1]))
        })
        .fold(0.0, f64::max)
}

/// Corners as OpenCV's calibration tutorial finds them: findChessboardCorners with its
/// default flags (adaptive threshold, normalise), cornerSubPix with an 11×11 window.
fn opencv_defaults(frame: &Mat, board: &Board, grey: &mut Mat) -> Result<Option<Vec<[f32; 2]>>, String> {
    use opencv::core::{Point2f, Size, TermCriteria, Vector};
    opencv::imgproc::cvt_color(frame, grey, opencv::imgproc::COLOR_BGR2GRAY, 0).map_err(|e| e.message)?;
    let mut corners = Vector::<Point2f>::new();
    let flags = opencv::calib3d::CALIB_CB_ADAPTIVE_THRESH | opencv::calib3d::CALIB_CB_NORMALIZE_IMAGE;
    if !opencv::calib3d::find_chessboard_corners(
        &*grey,
        Size::new(board.cols as i32, board.rows as i32),
        &mut corners,
        flags,
    )
    .map_err(|e| e.message)?
    {
        return Ok(None);
    }
    let criteria = TermCriteria::new(opencv::core::TermCriteria_EPS + opencv::core::TermCriteria_COUNT, 30, 0.001)
        .map_err(|e| e.message)?;
    opencv::imgproc::corner_sub_pix(&*grey, &mut corners, Size::new(11, 11), Size::new(-1, -1), criteria)
        .map_err(|e| e.message)?;
    Ok(Some(corners.iter().map(|p| [p.x, p.y]).collect()))
}

/// Poses of views each with a bar across part of the board: (frames, position errors mm,
/// rotation errors °), through the detect stage's finder and the default solver.
fn partial(settings: &Settings, frames: u64) -> Result<(usize, Vec<f64>, Vec<f64>), String> {
    let mut seq = settings.build()?;
    let (camera, board) = (&settings.camera, &settings.board);
    let mut finder = CornerFinder::new(*board, Detector::Sb, SUBPIX_HALF_MAX)?;
    let mut solver = PnpSolver::new(camera, board, &SolverOptions::new(Solver::IppeLm))?;
    let mut frame = Mat::new_rows_cols_with_default(camera.height as i32, camera.width as i32, CV_8UC3, 0.into())
        .map_err(|e| e.message)?;
    let centre = Vector3::from(board.centre());
    let (mut n, mut t_err, mut r_err) = (0, Vec::new(), Vec::new());
    for index in 0..frames {
        let shot = seq.script.shot(index);
        let Some((r_true, t_true)) = shot.pose else { continue };
        n += 1;
        seq.renderer.render(&shot, Some(&seq.script), index, 2, frame.data_bytes_mut().map_err(|e| e.message)?)?;
        if finder.find(&frame)?.is_err() {
            continue;
        }
        let corners = finder.points();
        if let Ok(p) = solver.solve(&corners, finder.ids(), finder.sigma(), shot.t_s) {
            let r = matrix_from_rvec(p.rvec);
            t_err.push(1e3 * (r * centre + Vector3::from(p.tvec) - (r_true * centre + t_true)).norm());
            r_err.push(angle_between(&r, &r_true).to_degrees());
        }
    }
    Ok((n, t_err, r_err))
}

/// Seconds each frame without a board costs each detector.
fn empty_frames(settings: &Settings, photos: u64, stream: u64) -> Result<Vec<(String, Vec<f64>)>, String> {
    let images = render_all(settings, photos.max(stream))?;
    let no_budget = Search { budget_ms: 0.0, ..DEFAULT_SEARCH };
    let mut out = Vec::new();
    for (name, detector, search, n) in [
        ("sb", Detector::Sb, Search::default(), photos),
        ("classic", Detector::Classic, Search::default(), photos),
        ("sb, a stream, no budget", Detector::Sb, no_budget, stream),
        ("sb, a stream, 25 ms budget", Detector::Sb, DEFAULT_SEARCH, stream),
    ] {
        let mut finder = CornerFinder::with_search(settings.board, detector, SUBPIX_HALF_MAX, search)?;
        let times = images
            .iter()
            .take(n as usize)
            .map(|(img, _)| {
                let t = Instant::now();
                finder.find(img).map(|_| t.elapsed().as_secs_f64())
            })
            .collect::<Result<Vec<_>, _>>()?;
        // A stream's first RECENT_FRAMES (a second) are searched every time; after them only
        // a changed scene or every eighth frame is: both parts, and the whole.
        let first = RECENT_FRAMES as usize;
        if search.track && times.len() > first {
            out.push((format!("{name}: its first {first} frames"), times[..first].to_vec()));
            out.push((format!("{name}: after them"), times[first..].to_vec()));
        }
        out.push((name.to_string(), times));
    }
    Ok(out)
}

/// Every frame of a sequence with its shot (the truth), rendered up front so that only
/// detection is timed.
fn render_all(settings: &Settings, frames: u64) -> Result<Vec<(Mat, Shot)>, String> {
    let mut seq = settings.build()?;
    let camera = &settings.camera;
    let threads = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    (0..frames)
        .map(|index| {
            let mut frame =
                Mat::new_rows_cols_with_default(camera.height as i32, camera.width as i32, CV_8UC3, 0.into())
                    .map_err(|e| e.message)?;
            let shot = seq.script.shot(index);
            seq.renderer.render(
                &shot,
                Some(&seq.script),
                index,
                threads,
                frame.data_bytes_mut().map_err(|e| e.message)?,
            )?;
            Ok((frame, shot))
        })
        .collect()
}

/// The detect stage's default budget.
const STREAM_BUDGET_MS: f64 = 25.0;

const DEFAULT_SEARCH: Search = Search { track: true, follow: true, classic_first: true, budget_ms: STREAM_BUDGET_MS };

/// The ways of searching a video that the stream section times, side by side on the same
/// frames: the whole frame every time; a detector around the last detection (a window),
/// SB alone or the classic detector first; and the detect stage's default, the last corners
/// followed by refinement alone, with the window and then the whole frame behind it. The
/// default search is timed with each refinement, so the difference is what a fit costs.
const STREAM_SEARCHES: &[(&str, Search, Refiner)] = &[
    ("sb, whole frame", Search { track: false, follow: false, classic_first: false, budget_ms: 0.0 }, Refiner::DEFAULT),
    (
        "window: sb",
        Search { track: true, follow: false, classic_first: false, budget_ms: STREAM_BUDGET_MS },
        Refiner::DEFAULT,
    ),
    (
        "window: classic, then sb",
        Search { track: true, follow: false, classic_first: true, budget_ms: STREAM_BUDGET_MS },
        Refiner::DEFAULT,
    ),
    ("default search, refine subpix", DEFAULT_SEARCH, Refiner::Subpix),
    ("default search, refine symmetry", DEFAULT_SEARCH, Refiner::Symmetry),
    ("follow, then window: classic, then sb; refine model (default)", DEFAULT_SEARCH, Refiner::Model),
];

/// One way of searching a video: time per frame (the stage's whole work on a BGR frame,
/// grey conversion included), how each frame was found, and the pose error against truth.
struct StreamRow {
    search: &'static str,
    times: Vec<f64>,
    found: usize,
    tally: Tally,
    t_mm: Vec<f64>,
    r_deg: Vec<f64>,
}

/// Detection time per frame over a video with the board in view, for each of
/// [`STREAM_SEARCHES`]; poses by `ippe-lm` with its continuity, as the pose stage solves them.
fn stream(settings: &Settings, frames: u64) -> Result<Vec<StreamRow>, String> {
    let images = render_all(settings, frames)?;
    let (camera, board) = (&settings.camera, &settings.board);
    let centre = Vector3::from(board.centre());
    let mut out = Vec::new();
    for &(name, search, refiner) in STREAM_SEARCHES {
        let mut finder = CornerFinder::with_search(*board, Detector::Sb, SUBPIX_HALF_MAX, search)?.refining(refiner);
        let mut solver = PnpSolver::new(camera, board, &SolverOptions::new(Solver::IppeLm))?;
        let mut row = StreamRow {
            search: name,
            times: Vec::with_capacity(images.len()),
            found: 0,
            tally: Tally::default(),
            t_mm: Vec::new(),
            r_deg: Vec::new(),
        };
        for (img, shot) in &images {
            let t = Instant::now();
            let hit = finder.find(img)?.is_ok();
            row.times.push(t.elapsed().as_secs_f64());
            let Some((r_true, t_true)) = shot.pose else { continue };
            if !hit {
                continue;
            }
            row.found += 1;
            let corners = finder.points();
            if let Ok(p) = solver.solve(&corners, finder.ids(), finder.sigma(), shot.t_s) {
                let r = matrix_from_rvec(p.rvec);
                row.t_mm.push(1e3 * (r * centre + Vector3::from(p.tvec) - (r_true * centre + t_true)).norm());
                row.r_deg.push(angle_between(&r, &r_true).to_degrees());
            }
        }
        row.tally = finder.tally();
        out.push(row);
    }
    Ok(out)
}

/// The smoothing section's videos, at 2–3 m: hovering and hand-held, in the stream
/// section's look (noise σ 2) and in the noisy band's (σ 5, low contrast, blur 0.7 px).
fn smooth_videos(a: &Args, camera: &Camera, board: Board) -> Vec<Video> {
    let mut out = Vec::new();
    for (trajectory, near, name) in
        [(Trajectory::Hover, 1.95, "hover 2.0–2.5 m"), (Trajectory::Handheld, 1.9, "hand-held 2.0–2.6 m")]
    {
        for (look, how) in [
            (Look { noise: 2.0, seed: 21, ..Look::default() }, "σ 2"),
            (
                Look { noise: 5.0, blur_px: 0.7, lighting: Lighting::LowContrast, seed: 22, ..Look::default() },
                "noisy low-contrast",
            ),
        ] {
            let settings = Settings {
                near_m: near,
                far_m: near + 1.0,
                look,
                supersample: 3,
                ..Settings::new(camera.clone(), board, trajectory, 30.0, a.frames as f64 / 30.0)
            };
            out.push(Video { name: format!("{name}, {how}"), settings });
        }
    }
    out
}

fn smooth_section(a: &Args, camera: &Camera, board: Board) -> Result<Vec<serde_json::Value>, Failure> {
    let mut rows = Vec::new();
    println!("| video | track | lag s | poses | t median mm | t p95 mm | r median ° | r p95 ° | mean NEES (6) |");
    println!("|---|---|---:|---:|---:|---:|---:|---:|---:|");
    for video in smooth_videos(a, camera, board) {
        for row in smoothing(&video.settings, a.frames).map_err(Failure::Run)? {
            let (mut t, mut r) = (row.t_mm, row.r_deg);
            let (tm, rm) = (median_p95(&mut t), median_p95(&mut r));
            let nees = row.nees.iter().sum::<f64>() / row.nees.len().max(1) as f64;
            println!(
                "| {} | {} | {:.3} | {} | {:.2} | {:.2} | {:.3} | {:.3} | {nees:.2} |",
                video.name,
                row.track,
                row.lag_s,
                t.len(),
                tm.0,
                tm.1,
                rm.0,
                rm.1
            );
            rows.push(json!({"video": video.name, "track": row.track, "lag_s": row.lag_s, "poses": t.len(), "t_median_mm": tm.0, "t_p95_mm": tm.1, "r_median_deg": rm.0, "r_p95_deg": rm.1, "nees_mean": nees}));
        }
    }
    println!();
    Ok(rows)
}

struct SmoothRow {
    track: String,
    /// The longest a pose waited between its frame and its output, seconds.
    lag_s: f64,
    t_mm: Vec<f64>,
    r_deg: Vec<f64>,
    nees: Vec<f64>,
}

/// The detect and pose stages' defaults over a video, and the smoother at two lags on
/// their poses: errors against the renderer's truth, and NEES (the error's squared
/// Mahalanobis length under the pose's own covariance, 6 on average if it is right).
fn smoothing(settings: &Settings, frames: u64) -> Result<Vec<SmoothRow>, String> {
    use posewatch_stages::vision::smoother::{Motion, Smoother};
    const LAGS: [f64; 2] = [0.1, 0.2];
    let images = render_all(settings, frames)?;
    let (camera, board) = (&settings.camera, &settings.board);
    let centre = Vector3::from(board.centre());
    let mut finder = CornerFinder::with_search(*board, Detector::Sb, SUBPIX_HALF_MAX, DEFAULT_SEARCH)?;
    let mut solver =
        PnpSolver::new(camera, board, &SolverOptions { continuity_s: 1.0, ..SolverOptions::new(Solver::IppeLm) })?;
    let mut smoothers: Vec<Smoother<usize>> =
        LAGS.iter().map(|l| Smoother::new(*l, Motion::default(), 30.0)).collect::<Result<_, _>>()?;
    let mut rows: Vec<SmoothRow> = std::iter::once("raw".to_string())
        .chain(LAGS.iter().map(|l| format!("smoothed, {l} s")))
        .map(|track| SmoothRow { track, lag_s: 0.0, t_mm: Vec::new(), r_deg: Vec::new(), nees: Vec::new() })
        .collect();
    let score =
        |row: &mut SmoothRow, k: usize, r: &nalgebra::Matrix3<f64>, t: &Vector3<f64>, cov: &nalgebra::Matrix6<f64>| {
            let Some((r_true, t_true)) = images[k].1.pose else { return };
            row.t_mm.push(1e3 * (r * centre + t - (r_true * centre + t_true)).norm());
            row.r_deg.push(angle_between(r, &r_true).to_degrees());
            let rot = nalgebra::Rotation3::from_matrix_unchecked(r_true.transpose() * r).scaled_axis();
            let e = nalgebra::Vector6::new(t.x - t_true.x, t.y - t_true.y, t.z - t_true.z, rot.x, rot.y, rot.z);
            if let Some(inv) = cov.try_inverse() {
                row.nees.push((e.transpose() * inv * e)[(0, 0)]);
            }
        };
    for (k, (img, shot)) in images.iter().enumerate() {
        if finder.find(img)?.is_err() {
            continue;
        }
        let corners = finder.points();
        let Ok(p) = solver.solve(&corners, finder.ids(), finder.sigma(), shot.t_s) else { continue };
        let (r, t, cov) = (matrix_from_rvec(p.rvec), Vector3::from(p.tvec), nalgebra::Matrix6::from_row_slice(&p.cov));
        score(&mut rows[0], k, &r, &t, &cov);
        for (s, smoother) in smoothers.iter_mut().enumerate() {
            smoother.push(k, shot.t_s, r, t, &p.cov)?;
            while let Some(out) = smoother.pop() {
                rows[1 + s].lag_s = rows[1 + s].lag_s.max(shot.t_s - out.t_s);
                score(&mut rows[1 + s], out.tag, &out.rotation, &out.translation, &out.cov);
            }
        }
    }
    for (s, smoother) in smoothers.iter_mut().enumerate() {
        smoother.flush();
        while let Some(out) = smoother.pop() {
            score(&mut rows[1 + s], out.tag, &out.rotation, &out.translation, &out.cov);
        }
    }
    Ok(rows)
}

fn median_p95(v: &mut [f64]) -> (f64, f64) {
    if v.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    v.sort_by(f64::total_cmp);
    let at = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize];
    (at(0.5), at(0.95))
}
