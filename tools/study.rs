//! `posewatch study accuracy STUDY.toml --out DIR`: the camera system's own accuracy against
//! motion capture, end to end (the seed's Chapters 3 and 4). Corners are detected once; every
//! later step works on them: synchronisation, the two marker offsets in closed form, the
//! joint refinement of intrinsics, offsets and time, the errors, their statistics, and the
//! RBF error model. The outputs are written by [`crate::study_output`].

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use nalgebra::{DMatrix, Isometry3, Translation3, UnitQuaternion, Vector3};
use opencv::core::Mat;
use opencv::prelude::*;
use opencv::videoio::{self, VideoCapture};
use posewatch_stages::board::Board;
use posewatch_stages::camera::Camera;
use posewatch_stages::geometry::{euler_from_matrix, six};
use posewatch_stages::mocap::{rigid_body, Nexus};
use posewatch_stages::rbf::{self, Network};
use posewatch_stages::resample::Regular;
use posewatch_stages::study::refine::{self, Estimate, Frame, Refined};
use posewatch_stages::study::selection::{self, Selection};
use posewatch_stages::study::stats::{summarise, Summary};
use posewatch_stages::study::{handeye, sync};
use posewatch_stages::vision::detector::{Detector, Search, SUBPIX_HALF_MAX};
use posewatch_stages::vision::{CornerFinder, PnpSolver, SolverOptions};
use serde::Deserialize;

use crate::Failure;

#[derive(clap::Subcommand)]
pub enum Command {
    /// The camera system's accuracy against motion capture: synchronisation, marker offsets,
    /// refined intrinsics, error statistics, plots and the RBF error model.
    Accuracy {
        /// The study's TOML file; its paths are relative to it.
        config: PathBuf,
        #[arg(long)]
        out: PathBuf,
        /// No progress lines.
        #[arg(long)]
        quiet: bool,
    },
}

// ---- The study file ----

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// Nexus CSV export.
    pub vicon: String,
    /// A glob of frames (sorted by name) or one video.
    pub frames: Option<String>,
    pub video: Option<String>,
    pub fps: f64,
    /// Initial intrinsics, OpenCV FileStorage YAML.
    pub camera: String,
    pub board: BoardConfig,
    pub markers: Markers,
    #[serde(default)]
    pub mocap: MocapConfig,
    #[serde(default)]
    pub sync: SyncConfig,
    #[serde(default)]
    pub refine: RefineConfig,
    /// How motion capture becomes one pose per frame: `interpolate` (at the frame's time) or
    /// `average` (the seed's block mean over one frame period, centred on it).
    #[serde(default = "default_resample")]
    pub resample: String,
    #[serde(default)]
    pub training: TrainingConfig,
    #[serde(default)]
    pub networks: NetworksConfig,
}

fn default_resample() -> String {
    "interpolate".into()
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoardConfig {
    pub cols: u32,
    pub rows: u32,
    pub square_m: f64,
    #[serde(default)]
    pub charuco: bool,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Markers {
    /// Nominal marker positions (m) in the board-marker frame, by `Subject:Marker`.
    pub board: BTreeMap<String, [f64; 3]>,
    /// Nominal marker positions (m) in the camera-marker frame.
    pub camera: BTreeMap<String, [f64; 3]>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MocapConfig {
    /// Gaps up to this long are filled by interpolation (the seed's repair).
    pub max_gap_s: f64,
    /// A longer gap inside the recording: `error` (stop and name it) or `skip` (leave it
    /// open; frames then need three other markers of the body).
    pub long_gaps: String,
    /// Frames whose markers fit their layout worse than this (RMS, m) are not used.
    pub max_marker_rms_m: f64,
    /// The camera must stay still: the largest wander of a camera marker from its mean (m).
    pub max_camera_motion_m: f64,
}

impl Default for MocapConfig {
    fn default() -> Self {
        MocapConfig { max_gap_s: 0.05, long_gaps: "error".into(), max_marker_rms_m: 0.005, max_camera_motion_m: 0.01 }
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SyncConfig {
    /// `auto` (angular-speed correlation), `tilt` (the seed's tilt peaks) or `fixed`.
    pub method: String,
    /// The offset for `fixed`: motion-capture time of the first frame, s.
    pub offset_s: Option<f64>,
    /// Offsets `auto` considers, s (default: any that overlaps half the video).
    pub range_s: Option<[f64; 2]>,
    pub tilt_threshold_deg: f64,
}

impl Default for SyncConfig {
    fn default() -> Self {
        SyncConfig { method: "auto".into(), offset_s: None, range_s: None, tilt_threshold_deg: 15.0 }
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RefineConfig {
    /// Also refine the principal point (it is poorly determined by a board held facing the
    /// camera; off by default, as in the seed).
    pub principal_point: bool,
    pub max_iterations: usize,
}

impl Default for RefineConfig {
    fn default() -> Self {
        RefineConfig { principal_point: false, max_iterations: 50 }
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainingConfig {
    /// Training and validation samples (the seed: 300 each); fewer if the study has fewer.
    pub samples: usize,
    pub validation: usize,
    /// Bins per dimension of the χ² uniformity check, and the p it must reach.
    pub bins: usize,
    pub min_p: f64,
    pub seed: u64,
    /// `absolute`: the networks learn |error| (the size of the band); `signed`: the error.
    pub targets: String,
}

impl Default for TrainingConfig {
    fn default() -> Self {
        TrainingConfig { samples: 300, validation: 300, bins: 10, min_p: 0.45, seed: 1, targets: "absolute".into() }
    }
}

#[derive(Debug, Deserialize, Clone, Copy)]
#[serde(deny_unknown_fields)]
pub struct NetworkConfig {
    pub spread: f64,
    pub neurons: usize,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NetworksConfig {
    pub position: NetworkConfig,
    pub orientation: NetworkConfig,
    pub goal: f64,
    /// The sweep scored on the validation set.
    pub sweep_spreads: Vec<f64>,
    pub sweep_neurons: Vec<usize>,
}

impl Default for NetworksConfig {
    fn default() -> Self {
        NetworksConfig {
            position: NetworkConfig { spread: 0.8, neurons: 85 },
            orientation: NetworkConfig { spread: 0.9, neurons: 60 },
            goal: 0.0,
            sweep_spreads: vec![0.4, 0.6, 0.8, 0.9, 1.0, 1.2, 1.5, 2.0],
            sweep_neurons: vec![5, 10, 20, 40, 60, 85, 120],
        }
    }
}

/// The study file, read and checked, with its paths resolved.
pub struct Study {
    pub config: Config,
    pub dir: PathBuf,
    pub name: String,
    pub board: Board,
    pub camera: Camera,
}

impl Study {
    pub fn load(path: &Path) -> Result<Study, String> {
        let name = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| format!("{name}: {e}"))?;
        let config: Config = toml::from_str(&text).map_err(|e| format!("{name}: {e}"))?;
        let dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
        let bad = |what: String| Err(format!("{name}: {what}"));
        if config.frames.is_some() == config.video.is_some() {
            return bad("expected one of `frames` (a glob of images) and `video` (one file)".into());
        }
        if !(config.fps.is_finite() && config.fps > 0.0) {
            return bad(format!("fps = {}: expected the camera's frame rate, a positive number", config.fps));
        }
        for (what, m) in [("markers.board", &config.markers.board), ("markers.camera", &config.markers.camera)] {
            if m.len() < 3 {
                return bad(format!("[{what}] has {} markers: a rigid body needs 3 or more", m.len()));
            }
        }
        if !["interpolate", "average"].contains(&config.resample.as_str()) {
            return bad(format!("resample = \"{}\": expected \"interpolate\" or \"average\"", config.resample));
        }
        if !["error", "skip"].contains(&config.mocap.long_gaps.as_str()) {
            return bad(format!("mocap.long_gaps = \"{}\": expected \"error\" or \"skip\"", config.mocap.long_gaps));
        }
        match (config.sync.method.as_str(), config.sync.offset_s) {
            ("auto" | "tilt", _) | ("fixed", Some(_)) => {}
            ("fixed", None) => return bad("sync.method = \"fixed\" needs sync.offset_s".into()),
            (m, _) => return bad(format!("sync.method = \"{m}\": expected \"auto\", \"tilt\" or \"fixed\"")),
        }
        if !["absolute", "signed"].contains(&config.training.targets.as_str()) {
            return bad(format!("training.targets = \"{}\": expected \"absolute\" or \"signed\"", config.training.targets));
        }
        let b = &config.board;
        let size = format!("{}{}x{}", if b.charuco { "charuco:" } else { "" }, b.cols, b.rows);
        let board = Board::parse(&size, b.square_m, false).map_err(|e| format!("{name}: board: {e}"))?;
        let camera = Camera::load(&dir.join(&config.camera)).map_err(|e| format!("{name}: camera: {e}"))?;
        camera.projectable().map_err(|e| format!("{name}: camera: {e}"))?;
        Ok(Study { config, dir, name, board, camera })
    }

    fn path(&self, p: &str) -> PathBuf {
        self.dir.join(p)
    }
}

// ---- Progress ----

pub struct Progress {
    quiet: bool,
    started: Instant,
}

impl Progress {
    pub fn step(&self, what: &str) {
        if !self.quiet {
            eprintln!("study [{:5.1} s] {what}", self.started.elapsed().as_secs_f64());
        }
    }
}

// ---- Motion capture ----

pub struct Mocap {
    /// T_world_boardmarkers at the capture rate, None where the board was not seen well.
    pub board: Regular,
    /// T_world_cameramarkers, from the camera markers' mean positions.
    pub world_camera_markers: Isometry3<f64>,
    pub samples: usize,
    pub filled: usize,
    pub open_gaps: usize,
    pub bad_fits: usize,
    pub camera_motion_m: f64,
}

fn layout(m: &BTreeMap<String, [f64; 3]>) -> (Vec<&str>, Vec<Vector3<f64>>) {
    m.iter().map(|(n, p)| (n.as_str(), Vector3::from(*p))).unzip()
}

fn read_mocap(study: &Study) -> Result<Mocap, String> {
    let path = study.path(&study.config.vicon);
    let name = path.display().to_string();
    let text = std::fs::read_to_string(&path).map_err(|e| format!("{name}: {e}"))?;
    let mut nexus = Nexus::parse(&name, &text)?;
    let (board_names, board_layout) = layout(&study.config.markers.board);
    let (cam_names, cam_layout) = layout(&study.config.markers.camera);
    for n in board_names.iter().chain(&cam_names) {
        if nexus.marker(n).is_none() {
            return Err(format!("{name}:3: no marker `{n}` (named in {}); the export has {}", study.name, nexus.names.join(", ")));
        }
    }
    let max_gap = (study.config.mocap.max_gap_s * nexus.rate_hz).round() as usize;
    let filled = nexus.fill_gaps(max_gap);
    let frames = nexus.frames();
    let used: Vec<&str> = board_names.iter().chain(&cam_names).copied().collect();
    let inner: Vec<&(String, usize, usize)> = filled.refused.iter().filter(|(m, start, len)| used.contains(&m.as_str()) && *start > 0 && start + len < frames).collect();
    if study.config.mocap.long_gaps == "error" {
        if let Some((m, start, len)) = inner.first() {
            return Err(format!(
                "{name}:{}: marker {m} is lost for {len} samples ({:.3} s) from frame {}: longer than mocap.max_gap_s = {} s, too long to fill; set mocap.long_gaps = \"skip\" in {} to leave such gaps open ({} in all)",
                start + 6, *len as f64 / nexus.rate_hz, start + 1, study.config.mocap.max_gap_s, study.name, inner.len()
            ));
        }
    }
    let poses = rigid_body(&nexus, &board_names, &board_layout)?;
    let max_rms = study.config.mocap.max_marker_rms_m;
    let bad_fits = poses.iter().flatten().filter(|p| p.rms_m > max_rms).count();
    let board = Regular {
        t0: 0.0,
        dt: 1.0 / nexus.rate_hz,
        poses: poses.iter().map(|p| p.filter(|p| p.rms_m <= max_rms).map(|p| iso(&p.r, &p.t))).collect(),
    };
    // The camera is still: its markers' mean positions, one fit.
    let tracks: Vec<&[Option<Vector3<f64>>]> = cam_names.iter().map(|n| nexus.marker(n).expect("checked above")).collect();
    let mut means = Vec::new();
    for (n, t) in cam_names.iter().zip(&tracks) {
        let seen: Vec<Vector3<f64>> = t.iter().flatten().copied().collect();
        if seen.is_empty() {
            return Err(format!("{name}: camera marker {n} is never seen"));
        }
        means.push(seen.iter().sum::<Vector3<f64>>() / seen.len() as f64);
    }
    let camera_motion_m = tracks.iter().zip(&means).flat_map(|(t, m)| t.iter().flatten().map(move |p| (p - m).norm())).fold(0.0, f64::max);
    if camera_motion_m > study.config.mocap.max_camera_motion_m {
        return Err(format!("{name}: a camera marker moves {:.1} mm from its mean position: the camera must stay still during a study (mocap.max_camera_motion_m = {} m)", camera_motion_m * 1e3, study.config.mocap.max_camera_motion_m));
    }
    let (r, t, _) = posewatch_stages::align::umeyama(&cam_layout, &means, false);
    Ok(Mocap { board, world_camera_markers: iso(&r, &t), samples: frames, filled: filled.samples, open_gaps: inner.len(), bad_fits, camera_motion_m })
}

pub fn iso(r: &nalgebra::Matrix3<f64>, t: &Vector3<f64>) -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::from(*t), UnitQuaternion::from_matrix(r))
}

// ---- Corners, detected once ----

pub struct Detection {
    pub source: String,
    pub t_s: f64,
    pub corners: Vec<[f32; 2]>,
    pub ids: Vec<u16>,
}

/// Frames in order from the glob or the video, decoded on a thread of their own while this
/// one detects (on two cores, decoding and detection then overlap).
fn detect_all(study: &Study, progress: &Progress) -> Result<(Vec<Detection>, usize), String> {
    let (tx, rx) = std::sync::mpsc::sync_channel::<Result<(String, Mat), String>>(8);
    let source = match (&study.config.frames, &study.config.video) {
        (Some(glob), _) => {
            let pattern = study.path(glob).display().to_string();
            Source::Files(posewatch_stages::capture::images(&pattern).map_err(|e| format!("{}: frames = \"{glob}\": {e}", study.name))?)
        }
        (_, Some(video)) => Source::Video(study.path(video)),
        _ => unreachable!("checked by Study::load"),
    };
    let reader = std::thread::spawn(move || source.read(&tx));
    let search = Search { track: true, budget_ms: 0.0 };
    let mut finder = CornerFinder::with_search(study.board, Detector::Sb, SUBPIX_HALF_MAX, search)?;
    let mut found = Vec::new();
    let mut total = 0;
    let mut shown = Instant::now();
    for item in rx {
        let (source, image) = item?;
        let t_s = total as f64 / study.config.fps;
        total += 1;
        if finder.find(&image)?.is_ok() {
            let corners = finder.corners().iter().map(|p| [p.x, p.y]).collect();
            found.push(Detection { source, t_s, corners, ids: finder.ids().to_vec() });
        }
        if shown.elapsed().as_secs_f64() > 2.0 {
            progress.step(&format!("  corners: frame {total}, board in {}", found.len()));
            shown = Instant::now();
        }
    }
    reader.join().map_err(|_| "the frame reader panicked".to_string())??;
    Ok((found, total))
}

enum Source {
    Files(Vec<PathBuf>),
    Video(PathBuf),
}

impl Source {
    fn read(self, tx: &std::sync::mpsc::SyncSender<Result<(String, Mat), String>>) -> Result<(), String> {
        match self {
            Source::Files(files) => {
                for f in files {
                    let image = match posewatch_stages::capture::read_image(&f) {
                        Ok(image) => image,
                        Err(e) => {
                            let _ = tx.send(Err(e));
                            return Ok(());
                        }
                    };
                    let name = f.file_name().map(|n| n.to_string_lossy().to_string()).unwrap_or_default();
                    if tx.send(Ok((name, image))).is_err() {
                        return Ok(());
                    }
                }
            }
            Source::Video(path) => {
                let name = path.display().to_string();
                let mut cap = VideoCapture::from_file(&name, videoio::CAP_ANY).map_err(|e| format!("{name}: {}", e.message))?;
                if !cap.is_opened().unwrap_or(false) {
                    let _ = tx.send(Err(format!("{name}: OpenCV cannot open it as a video")));
                    return Ok(());
                }
                for index in 0.. {
                    let mut frame = Mat::default();
                    if !cap.read(&mut frame).map_err(|e| format!("{name}: {}", e.message))? {
                        break;
                    }
                    if tx.send(Ok((index.to_string(), frame))).is_err() {
                        break;
                    }
                }
            }
        }
        Ok(())
    }
}

/// T_camera_board of every detection through `camera`, in order (the ambiguity of a planar
/// pose resolved by continuity over one second, as in a video).
fn solve_all(camera: &Camera, board: &Board, found: &[Detection]) -> Result<Vec<Option<Isometry3<f64>>>, String> {
    let mut solver = PnpSolver::new(camera, board, &SolverOptions { continuity_s: 1.0, ..SolverOptions::new("ippe-lm") })?;
    Ok(found.iter().map(|d| solver.solve(&d.corners, &d.ids, d.t_s).ok().map(|s| Isometry3::new(Vector3::from(s.tvec), Vector3::from(s.rvec)))).collect())
}

// ---- Errors ----

/// One frame's camera pose, reference pose and error, each as x, y, z (m), roll, pitch, yaw (deg).
pub struct Row {
    pub source: String,
    pub t_s: f64,
    pub cam: [f64; 6],
    pub reference: [f64; 6],
    pub err: [f64; 6],
    pub distance_m: f64,
}

fn error_rows(found: &[Detection], cam: &[Option<Isometry3<f64>>], reference: &dyn Fn(f64) -> Option<Isometry3<f64>>) -> Vec<Row> {
    found
        .iter()
        .zip(cam)
        .filter_map(|(d, c)| {
            let (c, r) = ((*c)?, reference(d.t_s)?);
            let dp = c.translation.vector - r.translation.vector;
            let dr = euler_from_matrix((r.rotation.inverse() * c.rotation).to_rotation_matrix().matrix());
            Some(Row { source: d.source.clone(), t_s: d.t_s, cam: six(&c), reference: six(&r), err: [dp.x, dp.y, dp.z, dr[0].to_degrees(), dr[1].to_degrees(), dr[2].to_degrees()], distance_m: c.translation.vector.norm() })
        })
        .collect()
}

/// RMS position error (m) and RMS rotation error (deg) over rows.
fn rms_error(rows: &[Row]) -> (f64, f64) {
    let n = rows.len().max(1) as f64;
    let p = rows.iter().map(|r| r.err[..3].iter().map(|v| v * v).sum::<f64>()).sum::<f64>() / n;
    let a = rows.iter().map(|r| r.err[3..].iter().map(|v| v * v).sum::<f64>()).sum::<f64>() / n;
    (p.sqrt(), a.sqrt())
}

// ---- The error model ----

pub struct Trained {
    pub network: Network,
    pub config: NetworkConfig,
    pub train_mse: f64,
    pub validation_mse: f64,
    /// (spread, neurons, train MSE, validation MSE) over the sweep.
    pub sweep: Vec<(f64, usize, f64, f64)>,
}

fn matrix(rows: &[usize], f: impl Fn(usize) -> Vec<f64>, dims: usize) -> DMatrix<f64> {
    let mut m = DMatrix::zeros(dims, rows.len());
    for (c, &i) in rows.iter().enumerate() {
        for (r, v) in f(i).into_iter().enumerate() {
            m[(r, c)] = v;
        }
    }
    m
}

fn train_network(x: &DMatrix<f64>, y: &DMatrix<f64>, vx: &DMatrix<f64>, vy: &DMatrix<f64>, cfg: NetworkConfig, nets: &NetworksConfig) -> Result<Trained, String> {
    let settings = |spread: f64, neurons: usize| rbf::Settings { goal: nets.goal, spread, max_neurons: neurons, minmax: true };
    let most = nets.sweep_neurons.iter().copied().max().unwrap_or(0);
    let mut sweep = Vec::new();
    for &spread in &nets.sweep_spreads {
        let (net, validation) = rbf::train_validated(x, y, settings(spread, most), Some((vx, vy)))?;
        for &n in &nets.sweep_neurons {
            let k = n.min(net.mse_history.len() - 1);
            sweep.push((spread, n, net.mse_history[k], validation[k]));
        }
    }
    let (network, validation) = rbf::train_validated(x, y, settings(cfg.spread, cfg.neurons), Some((vx, vy)))?;
    Ok(Trained { train_mse: *network.mse_history.last().expect("at least the zero-neuron MSE"), validation_mse: *validation.last().expect("validation history"), network, config: cfg, sweep })
}

// ---- The whole study ----

pub struct Outcome {
    pub study: Study,
    pub mocap: Mocap,
    pub frames_total: usize,
    pub found: Vec<Detection>,
    pub sync_method: String,
    pub sync: sync::Sync,
    pub initial: Estimate,
    pub refined: Refined,
    pub refined_camera: Camera,
    /// T_cameramarkers_camera, the first unknown offset.
    pub marker_camera: Isometry3<f64>,
    pub rows: Vec<Row>,
    /// RMS pose error (m, deg) with the initial intrinsics and offsets, and with the refined.
    pub rms_before: (f64, f64),
    pub rms_after: (f64, f64),
    pub summary: Summary<6>,
    pub selection: Selection,
    pub position: Trained,
    pub orientation: Trained,
    pub seconds: f64,
}

pub fn run(config: &Path, quiet: bool) -> Result<Outcome, Failure> {
    let progress = Progress { quiet, started: Instant::now() };
    let study = Study::load(config).map_err(Failure::Input)?;
    let mocap = read_mocap(&study).map_err(Failure::Input)?;
    progress.step(&format!("motion capture: {} samples, {} filled, {} gaps left open, {} fits over {} mm, camera still within {:.2} mm", mocap.samples, mocap.filled, mocap.open_gaps, mocap.bad_fits, study.config.mocap.max_marker_rms_m * 1e3, mocap.camera_motion_m * 1e3));
    let (found, frames_total) = detect_all(&study, &progress).map_err(Failure::Input)?;
    progress.step(&format!("corners: board in {} of {frames_total} frames", found.len()));
    let initial_poses = solve_all(&study.camera, &study.board, &found).map_err(Failure::Run)?;
    let cam_rotations: Vec<sync::Rotation> = found.iter().zip(&initial_poses).filter_map(|(d, p)| p.map(|p| (d.t_s, p.rotation))).collect();
    let frame_s = 1.0 / study.config.fps;
    let video_s = frames_total as f64 * frame_s;
    let mocap_s = mocap.samples as f64 * mocap.board.dt;
    let s = &study.config.sync;
    let sync_method = s.method.clone();
    let sync = match s.method.as_str() {
        "tilt" => sync::by_tilt(&cam_rotations, &mocap.board, s.tilt_threshold_deg),
        "fixed" => Ok(sync::Sync { offset_s: s.offset_s.expect("checked by Study::load"), score: f64::NAN, samples: 0 }),
        _ => {
            let range = s.range_s.map_or((-video_s / 2.0, mocap_s - video_s / 2.0), |r| (r[0], r[1]));
            sync::by_correlation(&cam_rotations, frame_s, &mocap.board, range)
        }
    }
    .map_err(|e| Failure::Input(format!("{}: synchronisation ({}): {e}", study.name, s.method)))?;
    progress.step(&format!("sync ({}): first frame at motion-capture time {:.4} s (score {:.3})", s.method, sync.offset_s, sync.score));

    // The two offsets in closed form, from every frame with both poses.
    let (a, b): (Vec<Isometry3<f64>>, Vec<Isometry3<f64>>) = found.iter().zip(&initial_poses).filter_map(|(d, p)| Some((mocap.board.at(d.t_s + sync.offset_s)?, (*p)?))).unzip();
    let (marker_board, world_camera) = handeye::solve(&a, &b).map_err(|e| Failure::Input(format!("{}: {e}", study.name)))?;
    let c = &study.camera;
    let initial = Estimate { fx: c.fx, fy: c.fy, cx: c.cx, cy: c.cy, world_camera, marker_board, offset_s: sync.offset_s };
    progress.step(&format!("AX = ZB: {} frame pairs", a.len()));

    let frames: Vec<Frame> = found.iter().map(|d| Frame { t_s: d.t_s, image: d.corners.iter().map(|p| [p[0] as f64, p[1] as f64]).collect(), object: d.ids.iter().map(|&i| Vector3::from(study.board.object_point(i as usize))).collect() }).collect();
    let refined = refine::refine(c, &frames, &mocap.board, &initial, refine::Options { principal_point: study.config.refine.principal_point, max_iterations: study.config.refine.max_iterations, ..Default::default() }).map_err(|e| Failure::Input(format!("{}: refinement: {e}", study.name)))?;
    let e = refined.estimate.clone();
    progress.step(&format!("refined ({} evaluations): fx {:.2} fy {:.2} px, offset {:.4} s, reprojection {:.2} → {:.3} px", refined.evaluations, e.fx, e.fy, e.offset_s, refined.rms_before_px, refined.rms_after_px));

    let refined_camera = e.camera(c);
    let average = study.config.resample == "average";
    // The reference T_camera_board of a frame: motion capture through both offsets.
    let reference = |est: &Estimate, t: f64| -> Option<Isometry3<f64>> {
        let at = if average { mocap.board.window_mean(t + est.offset_s, frame_s)? } else { mocap.board.at(t + est.offset_s)? };
        Some(est.world_camera.inverse() * at * est.marker_board)
    };
    let before = error_rows(&found, &initial_poses, &|t| reference(&initial, t));
    let poses = solve_all(&refined_camera, &study.board, &found).map_err(Failure::Run)?;
    let rows = error_rows(&found, &poses, &|t| reference(&e, t));
    if rows.len() < 20 {
        return Err(Failure::Input(format!("{}: only {} frames have both a camera pose and a reference: too few for a study", study.name, rows.len())));
    }
    let summary = summarise(&rows.iter().map(|r| r.err).collect::<Vec<_>>());
    let (rms_before, rms_after) = (rms_error(&before), rms_error(&rows));
    progress.step(&format!("errors over {} frames: RMS {:.2} mm / {:.3}° (before refinement {:.2} mm / {:.3}°)", rows.len(), rms_after.0 * 1e3, rms_after.1, rms_before.0 * 1e3, rms_before.1));

    let t = &study.config.training;
    let inputs: Vec<[f64; 6]> = rows.iter().map(|r| r.cam).collect();
    let selection = selection::select(&inputs, t.samples, t.validation, t.bins, t.seed).map_err(|e| Failure::Input(format!("{}: training set: {e}", study.name)))?;
    let target = |i: usize, range: std::ops::Range<usize>| rows[i].err[range].iter().map(|v| if t.targets == "absolute" { v.abs() } else { *v }).collect::<Vec<_>>();
    let x = matrix(&selection.train, |i| rows[i].cam.to_vec(), 6);
    let vx = matrix(&selection.validation, |i| rows[i].cam.to_vec(), 6);
    let nets = &study.config.networks;
    let (pos, ori) = std::thread::scope(|scope| {
        let job = |range: std::ops::Range<usize>, cfg: NetworkConfig| {
            let (x, vx) = (&x, &vx);
            let selection = &selection;
            let target = &target;
            scope.spawn(move || {
                let y = matrix(&selection.train, |i| target(i, range.clone()), 3);
                let vy = matrix(&selection.validation, |i| target(i, range.clone()), 3);
                train_network(x, &y, vx, &vy, cfg, nets)
            })
        };
        let p = job(0..3, nets.position);
        let o = job(3..6, nets.orientation);
        (p.join(), o.join())
    });
    let position = pos.map_err(|_| Failure::Run("position network training panicked".into()))?.map_err(Failure::Run)?;
    let orientation = ori.map_err(|_| Failure::Run("orientation network training panicked".into()))?.map_err(Failure::Run)?;
    progress.step(&format!(
        "error model: {} training samples (χ² p ≥ {:.2}), {} validation; position MSE {:.3e}/{:.3e}, orientation {:.3e}/{:.3e} (train/validation)",
        selection.train.len(),
        selection.p_values.iter().cloned().fold(f64::INFINITY, f64::min),
        selection.validation.len(),
        position.train_mse,
        position.validation_mse,
        orientation.train_mse,
        orientation.validation_mse
    ));
    let marker_camera = mocap.world_camera_markers.inverse() * e.world_camera;
    Ok(Outcome { seconds: progress.started.elapsed().as_secs_f64(), study, mocap, frames_total, found, sync_method, sync, initial, refined, refined_camera, marker_camera, rows, rms_before, rms_after, summary, selection, position, orientation })
}

pub fn main(c: Command) -> Result<(), Failure> {
    let Command::Accuracy { config, out, quiet } = c;
    let outcome = run(&config, quiet)?;
    crate::study_output::write(&outcome, &out).map_err(Failure::Run)?;
    if !quiet {
        eprintln!("study: {} frames used, fx {:.2} fy {:.2} px, offset {:.4} s, in {:.1} s → {}", outcome.rows.len(), outcome.refined.estimate.fx, outcome.refined.estimate.fy, outcome.refined.estimate.offset_s, outcome.seconds, out.display());
    }
    Ok(())
}
