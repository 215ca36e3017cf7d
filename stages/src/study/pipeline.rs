//! The study's pipeline: the camera system's own accuracy against motion capture, end to end (the seed's Chapters 3 and 4). Corners are detected once; every
//! later step works on them: synchronisation, the two marker offsets in closed form, the
//! joint refinement of intrinsics, offsets and time, the errors, their statistics, and the
//! RBF error model. `posewatch study accuracy` runs it and writes what it found.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::maths::geometry::{euler_from_matrix, six};
use crate::maths::resample::Regular;
use crate::study::mocap::{rigid_body, Nexus};
use crate::study::model::{self, Fitted, NetworkSize};
use crate::study::motion;
use crate::study::reference::{body_noise, marker_sigma, reference_cov};
use crate::study::refine::{self, Estimate, Frame, Refined};
use crate::study::sample::{MeasuredWith, Sample, Training};
use crate::study::stats::{summarise, Summary};
use crate::study::{handeye, sync};
use crate::vision::board::Board;
use crate::vision::camera::Camera;
use crate::vision::detector::{Detector, Search, Tally, SUBPIX_HALF_MAX};
use crate::vision::{CornerFinder, PnpSolver, Solver, SolverOptions};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use opencv::core::Mat;
use opencv::prelude::*;
use opencv::videoio::{self, VideoCapture};
use serde::Deserialize;

/// How a study failed: its input will not do (a file, a setting, or a session that cannot
/// give a model), or something failed while it ran. The command line says the first with
/// exit 2, the second with exit 1.
#[derive(Debug, Clone, PartialEq)]
pub enum StudyError {
    Input(String),
    Run(String),
}

impl std::fmt::Display for StudyError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            StudyError::Input(m) | StudyError::Run(m) => f.write_str(m),
        }
    }
}

impl std::error::Error for StudyError {}

// ---- The study file ----

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// Nexus CSV export.
    pub vicon: String,
    /// A glob of frames (sorted by name) or one video.
    pub frames: Option<String>,
    pub video: Option<String>,
    /// CSV `source,t_unix_s`: each frame's capture time, row by row. Without it, a video's
    /// own timestamps are used, and index / fps only for frames without either.
    pub frame_times: Option<String>,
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
    pub training: Training,
    #[serde(default)]
    pub networks: NetworksConfig,
    /// The camera's poses smoothed at this lag, seconds, before their errors are measured
    /// and the error model built (`pose --smooth`'s track); 0: per frame, as the seed.
    #[serde(default)]
    pub smooth_s: f64,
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

#[derive(Debug, Deserialize, Clone, Copy)]
#[serde(deny_unknown_fields)]
pub struct NetworkConfig {
    pub spread: f64,
    pub neurons: usize,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NetworksConfig {
    /// `validation`: spread and size chosen by validation MSE over the sweep; `seed`: the
    /// seed's 0.8 / 85 (position) and 0.9 / 60 (orientation); `given`: `position` and
    /// `orientation` below.
    pub preset: String,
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
            preset: "validation".into(),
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
        if !["validation", "seed", "given"].contains(&config.networks.preset.as_str()) {
            return bad(format!(
                "networks.preset = \"{}\": expected \"validation\", \"seed\" or \"given\"",
                config.networks.preset
            ));
        }
        let t = &config.training;
        if !(t.min_p > 0.0 && t.min_p < 1.0) {
            return bad(format!(
                "training.min_p = {}: expected a χ² p-value between 0 and 1 (the seed's 0.45)",
                t.min_p
            ));
        }
        if t.bins < 2 || t.min_samples < 2 * t.bins || t.samples < t.min_samples {
            return bad(format!("training: samples = {}, min_samples = {}, bins = {}: expected bins ≥ 2, min_samples ≥ 2 × bins and samples ≥ min_samples", t.samples, t.min_samples, t.bins));
        }
        if !(config.training.block_s.is_finite() && config.training.block_s > 0.0) {
            return bad(format!(
                "training.block_s = {}: expected a positive number of seconds",
                config.training.block_s
            ));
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
    /// σ of one marker coordinate, pooled over the board's fits, and what it gives the board's pose.
    pub marker_sigma_m: f64,
    pub board_noise: crate::study::reference::BodyNoise,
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
            return Err(format!(
                "{name}:3: no marker `{n}` (named in {}); the export has {}",
                study.name,
                nexus.names.join(", ")
            ));
        }
    }
    let max_gap = (study.config.mocap.max_gap_s * nexus.rate_hz).round() as usize;
    let filled = nexus.fill_gaps(max_gap);
    let frames = nexus.frames();
    let used: Vec<&str> = board_names.iter().chain(&cam_names).copied().collect();
    let inner: Vec<&(String, usize, usize)> = filled
        .refused
        .iter()
        .filter(|(m, start, len)| used.contains(&m.as_str()) && *start > 0 && start + len < frames)
        .collect();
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
    let tracks: Vec<&[Option<Vector3<f64>>]> =
        cam_names.iter().map(|n| nexus.marker(n).expect("checked above")).collect();
    let mut means = Vec::new();
    for (n, t) in cam_names.iter().zip(&tracks) {
        let seen: Vec<Vector3<f64>> = t.iter().flatten().copied().collect();
        if seen.is_empty() {
            return Err(format!("{name}: camera marker {n} is never seen"));
        }
        means.push(seen.iter().sum::<Vector3<f64>>() / seen.len() as f64);
    }
    let marker_sigma_m =
        marker_sigma(poses.iter().flatten().filter(|p| p.rms_m <= max_rms).map(|p| (p.rms_m, p.markers)))
            .ok_or_else(|| format!("{name}: no frame shows three markers of the board"))?;
    let board_noise = body_noise(&board_layout, marker_sigma_m)
        .ok_or_else(|| format!("{}: [markers.board] lie on a line: their rotation is not determined", study.name))?;
    let camera_motion_m = tracks
        .iter()
        .zip(&means)
        .flat_map(|(t, m)| t.iter().flatten().map(move |p| (p - m).norm()))
        .fold(0.0, f64::max);
    if camera_motion_m > study.config.mocap.max_camera_motion_m {
        return Err(format!("{name}: a camera marker moves {:.1} mm from its mean position: the camera must stay still during a study (mocap.max_camera_motion_m = {} m)", camera_motion_m * 1e3, study.config.mocap.max_camera_motion_m));
    }
    let (r, t, _) = crate::study::align::umeyama(&cam_layout, &means, false);
    Ok(Mocap {
        board,
        world_camera_markers: iso(&r, &t),
        samples: frames,
        filled: filled.samples,
        open_gaps: inner.len(),
        bad_fits,
        camera_motion_m,
        marker_sigma_m,
        board_noise,
    })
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
    /// Each corner's σ from its refinement, pixels.
    pub sigma: Vec<f32>,
}

/// Where the frames' times came from, as study.json says.
pub const TIMES_FROM: [&str; 3] = ["frame_times", "video timestamps", "index / fps"];

/// Frames go to the detectors in chunks of at least this many: each chunk starts its own
/// tracking (one whole-frame search, 50–70 ms at VGA), so chunks are long against that. A
/// chunk of files is only their names, so files go in a few chunks per core: on 2700
/// frames, 8 whole-frame searches instead of 90.
const CHUNK: usize = 30;
const CHUNKS_PER_CORE: usize = 4;
/// A video's frames are decoded by the reader, so its chunks are bounded by their bytes, to
/// hold the few in flight to a few hundred MB: each frame made grey (all the detector
/// reads), about 170 frames at 640×480, 16 whole-frame searches in 2700 frames. Chunks of 30
/// BGR frames made 90, a third of a study's CPU from a video.
const VIDEO_CHUNK_BYTES: usize = 50 << 20;

/// One frame to detect in: decoded already (a video, which can only be read in order) or a
/// file for the detector's thread to decode (so that decoding, too, uses both cores).
struct Work {
    index: usize,
    name: String,
    image: Result<Mat, PathBuf>,
    /// The container's own time of the frame, ms.
    stamp: Option<f64>,
}

/// What detection found in one frame.
struct Seen {
    index: usize,
    name: String,
    stamp: Option<f64>,
    corners: Option<(Vec<[f32; 2]>, Vec<u16>, Vec<f32>)>,
}

/// Every frame's corners, detected once, on every core: a reader thread hands out chunks of
/// frames in order, a detector per core takes them as it is free, following the board
/// through its chunk (cornerSubPix from the last frames, the detector around the last box,
/// the whole frame only to start). Each frame's time is its row of `frame_times`, else the
/// video's own timestamp, else index / fps, relative to the first frame. Returns the
/// detections in order, the frames read, and which of TIMES_FROM was used.
fn detect_all(study: &Study, progress: &Progress) -> Result<(Vec<Detection>, usize, &'static str), String> {
    let times = match &study.config.frame_times {
        Some(f) => Some(crate::vision::frame_files::read_frame_times(&study.path(f))?),
        None => None,
    };
    let source = match (&study.config.frames, &study.config.video) {
        (Some(glob), _) => {
            let pattern = study.path(glob).display().to_string();
            Source::Files(
                crate::vision::frame_files::images(&pattern)
                    .map_err(|e| format!("{}: frames = \"{glob}\": {e}", study.name))?,
            )
        }
        (_, Some(video)) => Source::Video(study.path(video)),
        _ => unreachable!("checked by Study::load"),
    };
    let cores = std::thread::available_parallelism().map_or(2, |n| n.get()).clamp(1, 8);
    let (tx, rx) = crossbeam_channel::bounded::<Result<Vec<Work>, String>>(cores);
    let done = std::sync::atomic::AtomicUsize::new(0);
    let mut seen: Vec<Seen> = std::thread::scope(|scope| -> Result<Vec<Seen>, String> {
        let reader = scope.spawn(move || source.read(&tx, cores));
        let workers: Vec<_> = (0..cores)
            .map(|w| {
                let (rx, done) = (rx.clone(), &done);
                scope.spawn(move || -> Result<(Vec<Seen>, Tally), String> {
                    let mut out = Vec::new();
                    let mut tally = Tally::default();
                    let mut shown = Instant::now();
                    for chunk in rx {
                        let mut finder = CornerFinder::with_search(study.board, Detector::Sb, SUBPIX_HALF_MAX, Search { track: true, follow: true, classic_first: true, budget_ms: 0.0 })?;
                        let chunk = chunk?;
                        let len = chunk.len();
                        for work in chunk {
                            let image = match work.image {
                                Ok(m) => m,
                                Err(path) => crate::vision::frame_files::read_image(&path, true)?,
                            };
                            let c = &study.camera;
                            if (image.cols() as u32, image.rows() as u32) != (c.width, c.height) {
                                return Err(format!("{}: frame {} is {}×{} pixels, but the camera file {} is calibrated at {}×{}: give the camera file of this camera at this size", study.name, work.name, image.cols(), image.rows(), study.config.camera, c.width, c.height));
                            }
                            let corners = finder.find(&image)?.is_ok().then(|| (finder.points(), finder.ids().to_vec(), finder.sigma().to_vec()));
                            out.push(Seen { index: work.index, name: work.name, stamp: work.stamp, corners });
                        }
                        tally += finder.tally();
                        let n = done.fetch_add(len, std::sync::atomic::Ordering::Relaxed) + len;
                        if w == 0 && shown.elapsed().as_secs_f64() > 2.0 {
                            progress.step(&format!("  corners: about {n} frames read"));
                            shown = Instant::now();
                        }
                    }
                    Ok((out, tally))
                })
            })
            .collect();
        drop(rx);
        let mut all = Vec::new();
        let mut tally = Tally::default();
        for w in workers {
            let (seen, t) = w.join().map_err(|_| "a corner detector panicked".to_string())??;
            all.extend(seen);
            tally += t;
        }
        progress.step(&format!("  corners on {cores} cores: {} followed from the frames before, {} found around the last box, {} by a whole-frame search", tally.followed, tally.tracked, tally.searched));
        reader.join().map_err(|_| "the frame reader panicked".to_string())??;
        Ok(all)
    })?;
    seen.sort_by_key(|s| s.index);
    let total = seen.len();
    if let Some(rows) = times.as_ref().filter(|r| r.len() != total) {
        return Err(format!(
            "{}: {} rows for {total} frames: expected one row per frame",
            study.config.frame_times.as_deref().unwrap_or_default(),
            rows.len()
        ));
    }
    let from = match (&times, study.config.video.is_some() && seen.iter().all(|s| s.stamp.is_some())) {
        (Some(_), _) => TIMES_FROM[0],
        (None, true) => TIMES_FROM[1],
        (None, false) => TIMES_FROM[2],
    };
    let time = |s: &Seen| match (&times, s.stamp) {
        (Some(rows), _) => rows[s.index].1,
        (None, Some(ms)) if from == TIMES_FROM[1] => ms / 1e3,
        _ => s.index as f64 / study.config.fps,
    };
    let t0 = seen.first().map_or(0.0, time);
    let mut last = f64::NEG_INFINITY;
    let mut found = Vec::new();
    for s in &seen {
        let t = time(s);
        if t <= last {
            return Err(format!(
                "{}: frame {} has a timestamp ({t} s) not after the one before; give the frames' times as frame_times",
                study.config.video.as_deref().unwrap_or_default(),
                s.index
            ));
        }
        last = t;
        if let Some((corners, ids, sigma)) = &s.corners {
            found.push(Detection {
                source: s.name.clone(),
                t_s: t - t0,
                corners: corners.clone(),
                ids: ids.clone(),
                sigma: sigma.clone(),
            });
        }
    }
    Ok((found, total, from))
}

enum Source {
    Files(Vec<PathBuf>),
    Video(PathBuf),
}

impl Source {
    /// Sends the frames in chunks (see CHUNK), in order; an error ends the stream.
    fn read(self, tx: &crossbeam_channel::Sender<Result<Vec<Work>, String>>, cores: usize) -> Result<(), String> {
        // A video's chunk is sized at its first frame.
        let mut size = match &self {
            Source::Files(files) => files.len().div_ceil(cores * CHUNKS_PER_CORE).max(CHUNK),
            Source::Video(_) => CHUNK,
        };
        let mut chunk = Vec::with_capacity(size);
        let send = |chunk: &mut Vec<Work>, size: usize, last: bool| -> bool {
            // A full chunk goes, and the last one if it holds anything; else keep filling.
            let goes = chunk.len() >= size || (last && !chunk.is_empty());
            if !goes {
                return true;
            }
            tx.send(Ok(std::mem::replace(chunk, Vec::with_capacity(size)))).is_ok()
        };
        match self {
            Source::Files(files) => {
                for (index, f) in files.into_iter().enumerate() {
                    let name = f.file_name().map(|n| n.to_string_lossy().to_string()).unwrap_or_default();
                    chunk.push(Work { index, name, image: Err(f), stamp: None });
                    if !send(&mut chunk, size, false) {
                        return Ok(());
                    }
                }
            }
            Source::Video(path) => {
                let name = path.display().to_string();
                let mut cap =
                    VideoCapture::from_file(&name, videoio::CAP_ANY).map_err(|e| format!("{name}: {}", e.message))?;
                if !cap.is_opened().unwrap_or(false) {
                    let _ = tx.send(Err(format!("{name}: OpenCV cannot open it as a video")));
                    return Ok(());
                }
                for index in 0.. {
                    let mut frame = Mat::default();
                    if !cap.read(&mut frame).map_err(|e| format!("{name}: {}", e.message))? {
                        break;
                    }
                    // The container's own time of this frame (ms); not every backend has one.
                    let stamp = cap
                        .get(videoio::CAP_PROP_POS_MSEC)
                        .ok()
                        .filter(|ms| ms.is_finite() && (*ms > 0.0 || index == 0));
                    let grey = if frame.channels() == 1 {
                        frame
                    } else {
                        let mut grey = Mat::default();
                        opencv::imgproc::cvt_color_def(&frame, &mut grey, opencv::imgproc::COLOR_BGR2GRAY)
                            .map_err(|e| format!("{name}: frame {index}: {}", e.message))?;
                        grey
                    };
                    if index == 0 {
                        size = (VIDEO_CHUNK_BYTES / grey.total().max(1)).max(CHUNK);
                    }
                    chunk.push(Work { index, name: index.to_string(), image: Ok(grey), stamp });
                    if !send(&mut chunk, size, false) {
                        return Ok(());
                    }
                }
            }
        }
        send(&mut chunk, size, true);
        Ok(())
    }
}

/// A camera pose, T_camera_board, and the σ of its error from its own covariance (m, deg).
#[derive(Clone, Copy)]
pub struct Solved {
    pub pose: Isometry3<f64>,
    pub sigma: [f64; 6],
    /// The pose's covariance, as [`crate::vision::solver::Solved::cov`].
    pub cov: [f64; 36],
}

/// The pose of every detection through `camera`, in order (the ambiguity of a planar pose
/// resolved by continuity over one second, as in a video), on every core: the detections
/// in one run of frames per core, each solver first run through the LEAD_IN memories before
/// its run, so that it chooses between the two planar poses with the memory a single solver
/// would have there (the past decays as exp(−t/1 s): after 5 s it weighs 0.7 %).
fn solve_all(camera: &Camera, board: &Board, found: &[Detection]) -> Result<Vec<Option<Solved>>, String> {
    const CONTINUITY_S: f64 = 1.0;
    const LEAD_IN: f64 = 5.0;
    on_every_core(found.len(), |start, end| {
        let mut solver = PnpSolver::new(
            camera,
            board,
            &SolverOptions { continuity_s: CONTINUITY_S, ..SolverOptions::new(Solver::IppeLm) },
        )?;
        let from = found.get(start).map_or(0.0, |d| d.t_s - LEAD_IN * CONTINUITY_S);
        let lead = found[..start].iter().rposition(|d| d.t_s < from).map_or(0, |k| k + 1);
        let mut out = Vec::with_capacity(end - start);
        for (k, d) in found[lead..end].iter().enumerate() {
            let s = solver.solve(&d.corners, &d.ids, &d.sigma, d.t_s).ok();
            if lead + k >= start {
                out.push(s.map(solved));
            }
        }
        Ok(out)
    })
}

/// The poses of the same detections through another camera (the refined one), each found
/// by LM from its pose through the first (`first`), on every core. The refinement moves
/// the camera by a fraction of a pixel, so each pose stays on the branch the first solve's
/// continuity chose, and no IPPE or second candidate is needed.
fn refine_all(
    camera: &Camera,
    board: &Board,
    found: &[Detection],
    first: &[Option<Solved>],
) -> Result<Vec<Option<Solved>>, String> {
    on_every_core(found.len(), |start, end| {
        let mut solver = PnpSolver::new(camera, board, &SolverOptions::new(Solver::IppeLm))?;
        Ok((start..end)
            .map(|k| {
                let p = first[k]?.pose;
                let (r, t) = (p.rotation.scaled_axis(), p.translation.vector);
                solver
                    .refine(&found[k].corners, &found[k].ids, &found[k].sigma, [r.x, r.y, r.z], [t.x, t.y, t.z])
                    .ok()
                    .map(solved)
            })
            .collect())
    })
}

/// A pose as the study keeps it, with σ exactly as the error-model stage reads it from a
/// pose's covariance.
fn solved(s: crate::vision::solver::Solved) -> Solved {
    Solved::of(Isometry3::new(Vector3::from(s.tvec), Vector3::from(s.rvec)), s.cov)
}

impl Solved {
    fn of(pose: Isometry3<f64>, cov: [f64; 36]) -> Solved {
        Solved { pose, sigma: crate::study::error_model::pose_sigma(&cov), cov }
    }
}

/// The poses smoothed at `lag_s` as the pose stage's `smooth_s` smooths a video, each with
/// its smoothed covariance; frames without a pose stay without one.
fn smooth_all(
    found: &[Detection],
    poses: &[Option<Solved>],
    lag_s: f64,
    fps: f64,
) -> Result<Vec<Option<Solved>>, String> {
    use crate::vision::smoother::{Motion, Smoother};
    let mut smoother = Smoother::new(lag_s, Motion::default(), fps).map_err(|e| format!("smooth_s: {e}"))?;
    let mut out = poses.to_vec();
    let mut take = |smoother: &mut Smoother<usize>| {
        while let Some(s) = smoother.pop() {
            out[s.tag] = Some(Solved::of(iso(&s.rotation, &s.translation), s.cov_rows()));
        }
    };
    for (k, p) in poses.iter().enumerate() {
        let Some(p) = p else { continue };
        smoother.push(
            k,
            found[k].t_s,
            p.pose.rotation.to_rotation_matrix().into_inner(),
            p.pose.translation.vector,
            &p.cov,
        )?;
        take(&mut smoother);
    }
    smoother.flush();
    take(&mut smoother);
    Ok(out)
}

/// `work(start, end)` over `n` items in one run per core, the runs' results in order.
fn on_every_core<T: Send>(
    n: usize,
    work: impl Fn(usize, usize) -> Result<Vec<T>, String> + Sync,
) -> Result<Vec<T>, String> {
    let cores = std::thread::available_parallelism().map_or(2, |n| n.get()).clamp(1, 8);
    let run = n.div_ceil(cores).max(1);
    let parts = std::thread::scope(|scope| {
        let work = &work;
        let handles: Vec<_> =
            (0..n).step_by(run).map(|start| scope.spawn(move || work(start, (start + run).min(n)))).collect();
        handles
            .into_iter()
            .map(|h| h.join().map_err(|_| "a pose solver panicked".to_string())?)
            .collect::<Result<Vec<_>, String>>()
    })?;
    Ok(parts.into_iter().flatten().collect())
}

fn poses_only(solved: &[Option<Solved>]) -> Vec<Option<Isometry3<f64>>> {
    solved.iter().map(|s| s.map(|s| s.pose)).collect()
}

// ---- Errors ----

/// One frame's camera pose, reference pose and error, each as x, y, z (m), roll, pitch, yaw
/// (deg); the σ of the pose's own covariance and of the reference's noise, likewise.
pub struct Row {
    pub source: String,
    pub t_s: f64,
    pub cam: [f64; 6],
    pub reference: [f64; 6],
    pub err: [f64; 6],
    pub distance_m: f64,
    pub pose_sigma: [f64; 6],
    pub ref_sigma: [f64; 6],
}

/// The error of a camera pose against its reference, in the one definition (docs/method.md):
/// t_cam − t_ref in the camera frame; the Euler angles of R_ref⁻¹·R_cam (deg).
pub fn pose_error(cam: &Isometry3<f64>, reference: &Isometry3<f64>) -> [f64; 6] {
    let dp = cam.translation.vector - reference.translation.vector;
    let dr = euler_from_matrix((reference.rotation.inverse() * cam.rotation).to_rotation_matrix().matrix());
    [dp.x, dp.y, dp.z, dr[0].to_degrees(), dr[1].to_degrees(), dr[2].to_degrees()]
}

type Reference<'a> = &'a dyn Fn(f64) -> Option<(Isometry3<f64>, [f64; 6])>;

fn error_rows(found: &[Detection], cam: &[Option<Solved>], reference: Reference) -> Vec<Row> {
    found
        .iter()
        .zip(cam)
        .filter_map(|(d, c)| {
            let (c, (r, ref_sigma)) = ((*c)?, reference(d.t_s)?);
            Some(Row {
                source: d.source.clone(),
                t_s: d.t_s,
                cam: six(&c.pose),
                reference: six(&r),
                err: pose_error(&c.pose, &r),
                distance_m: c.pose.translation.vector.norm(),
                pose_sigma: c.sigma,
                ref_sigma,
            })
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

fn model_settings(study: &Study) -> model::Settings {
    let n = &study.config.networks;
    let size = |c: NetworkConfig| NetworkSize { spread: c.spread, neurons: c.neurons };
    model::Settings {
        training: study.config.training.clone(),
        fixed: match n.preset.as_str() {
            "seed" => Some(model::SEED_SIZES),
            "given" => Some([size(n.position), size(n.orientation)]),
            _ => None,
        },
        goal: n.goal,
        sweep_spreads: n.sweep_spreads.clone(),
        sweep_neurons: n.sweep_neurons.clone(),
    }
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
    /// Where the frames' times came from (one of TIMES_FROM).
    pub times_from: &'static str,
    /// σ of the error per dimension as measured, and with the reference's noise taken out;
    /// and the reference's own (RMS of its per-frame σ).
    pub error_sigma: [f64; 6],
    pub camera_sigma: [f64; 6],
    pub reference_sigma: [f64; 6],
    pub fitted: Fitted,
    pub seconds: f64,
}

pub fn run(config: &Path, quiet: bool) -> Result<Outcome, StudyError> {
    let progress = Progress { quiet, started: Instant::now() };
    let study = Study::load(config).map_err(StudyError::Input)?;
    let mocap = read_mocap(&study).map_err(StudyError::Input)?;
    progress.step(&format!(
        "motion capture: {} samples, {} filled, {} gaps left open, {} fits over {} mm, camera still within {:.2} mm",
        mocap.samples,
        mocap.filled,
        mocap.open_gaps,
        mocap.bad_fits,
        study.config.mocap.max_marker_rms_m * 1e3,
        mocap.camera_motion_m * 1e3
    ));
    let (found, frames_total, times_from) = detect_all(&study, &progress).map_err(StudyError::Input)?;
    progress.step(&format!("corners: board in {} of {frames_total} frames (times from {times_from})", found.len()));
    let initial_solved = solve_all(&study.camera, &study.board, &found).map_err(StudyError::Run)?;
    let initial_poses = poses_only(&initial_solved);
    progress.step(&format!("poses: {} of {} frames solved", initial_poses.iter().flatten().count(), found.len()));
    let sync = synchronise(&study, &mocap, &found, &initial_poses, frames_total)?;
    progress.step(&format!(
        "sync ({}): first frame at motion-capture time {:.4} s (score {:.3})",
        study.config.sync.method, sync.offset_s, sync.score
    ));
    let (initial, pairs) = hand_eye(&study, &mocap, &found, &initial_poses, &sync)?;
    progress.step(&format!("AX = ZB: {pairs} frame pairs"));
    let refined = refine_all_at_once(&study, &mocap, &found, &initial)?;
    let e = refined.estimate.clone();
    progress.step(&format!(
        "refined ({} evaluations): fx {:.2} fy {:.2} px, offset {:.4} s, reprojection {:.2} → {:.3} px",
        refined.evaluations, e.fx, e.fy, e.offset_s, refined.rms_before_px, refined.rms_after_px
    ));
    let refined_camera = e.camera(&study.camera);
    let reference = References {
        mocap: &mocap,
        frame_s: 1.0 / study.config.fps,
        average: study.config.resample == "average",
        sigma_t: refined.sigma.offset_s.max(0.0),
    };
    let before = error_rows(&found, &initial_solved, &|t| reference.at(&initial, t).map(|r| (r, [0.0; 6])));
    let poses = refine_all(&refined_camera, &study.board, &found, &initial_solved).map_err(StudyError::Run)?;
    let poses = if study.config.smooth_s > 0.0 {
        smooth_all(&found, &poses, study.config.smooth_s, study.config.fps).map_err(StudyError::Input)?
    } else {
        poses
    };
    let rows = error_rows(&found, &poses, &|t| reference.with_noise(&e, t));
    if rows.len() < 20 {
        return Err(StudyError::Input(format!(
            "{}: only {} frames have both a camera pose and a reference: too few for a study",
            study.name,
            rows.len()
        )));
    }
    let summary = summarise(&rows.iter().map(|r| r.err).collect::<Vec<_>>());
    let (rms_before, rms_after) = (rms_error(&before), rms_error(&rows));
    progress.step(&format!(
        "errors over {} frames: RMS {:.2} mm / {:.3}° (before refinement {:.2} mm / {:.3}°)",
        rows.len(),
        rms_after.0 * 1e3,
        rms_after.1,
        rms_before.0 * 1e3,
        rms_before.1
    ));
    let (error_sigma, reference_sigma, camera_sigma) = sigmas(&rows, &summary);
    progress.step(&format!(
        "reference noise: markers σ {:.3} mm; σ of the reference {} (m, deg)",
        mocap.marker_sigma_m * 1e3,
        fmt6(&reference_sigma)
    ));
    let fitted = model::fit(&samples(&study, &refined_camera, &rows), &model_settings(&study))
        .map_err(|e| StudyError::Input(format!("{}: error model: {e}", study.name)))?;
    for line in crate::study::summary::model_lines(&fitted) {
        progress.step(&line);
    }
    let marker_camera = mocap.world_camera_markers.inverse() * e.world_camera;
    Ok(Outcome {
        seconds: progress.started.elapsed().as_secs_f64(),
        sync_method: study.config.sync.method.clone(),
        study,
        mocap,
        frames_total,
        found,
        sync,
        initial,
        refined,
        refined_camera,
        marker_camera,
        rows,
        rms_before,
        rms_after,
        summary,
        times_from,
        error_sigma,
        camera_sigma,
        reference_sigma,
        fitted,
    })
}

/// The first frame's time on the motion capture's clock, by the study file's method: the
/// correlation of the two rotation rates, a tilt both saw, or a fixed offset.
fn synchronise(
    study: &Study,
    mocap: &Mocap,
    found: &[Detection],
    poses: &[Option<Isometry3<f64>>],
    frames_total: usize,
) -> Result<sync::Sync, StudyError> {
    let cam_rotations: Vec<sync::Rotation> =
        found.iter().zip(poses).filter_map(|(d, p)| p.map(|p| (d.t_s, p.rotation))).collect();
    let frame_s = 1.0 / study.config.fps;
    let video_s = frames_total as f64 * frame_s;
    let mocap_s = mocap.samples as f64 * mocap.board.dt;
    let s = &study.config.sync;
    match s.method.as_str() {
        "tilt" => sync::by_tilt(&cam_rotations, &mocap.board, s.tilt_threshold_deg),
        "fixed" => {
            Ok(sync::Sync { offset_s: s.offset_s.expect("checked by Study::load"), score: f64::NAN, samples: 0 })
        }
        _ => {
            let range = s.range_s.map_or((-video_s / 2.0, mocap_s - video_s / 2.0), |r| (r[0], r[1]));
            sync::by_correlation(&cam_rotations, frame_s, &mocap.board, range)
        }
    }
    .map_err(|e| StudyError::Input(format!("{}: synchronisation ({}): {e}", study.name, s.method)))
}

/// The two unknown offsets in closed form (AX = ZB) from every frame with both poses, as the
/// refinement's start: the estimate, and how many frame pairs gave it.
fn hand_eye(
    study: &Study,
    mocap: &Mocap,
    found: &[Detection],
    poses: &[Option<Isometry3<f64>>],
    sync: &sync::Sync,
) -> Result<(Estimate, usize), StudyError> {
    let (a, b): (Vec<Isometry3<f64>>, Vec<Isometry3<f64>>) =
        found.iter().zip(poses).filter_map(|(d, p)| Some((mocap.board.at(d.t_s + sync.offset_s)?, (*p)?))).unzip();
    let (marker_board, world_camera) =
        handeye::solve(&a, &b).map_err(|e| StudyError::Input(format!("{}: {e}", study.name)))?;
    let c = &study.camera;
    let estimate =
        Estimate { fx: c.fx, fy: c.fy, cx: c.cx, cy: c.cy, world_camera, marker_board, offset_s: sync.offset_s };
    Ok((estimate, a.len()))
}

/// Intrinsics, both offsets and the clock refined together on every frame's corners.
fn refine_all_at_once(
    study: &Study,
    mocap: &Mocap,
    found: &[Detection],
    initial: &Estimate,
) -> Result<Refined, StudyError> {
    let frames: Vec<Frame> = found
        .iter()
        .map(|d| Frame {
            t_s: d.t_s,
            image: d.corners.iter().map(|p| [p[0] as f64, p[1] as f64]).collect(),
            object: d.ids.iter().map(|&i| Vector3::from(study.board.object_point(i as usize))).collect(),
        })
        .collect();
    let options = refine::Options {
        principal_point: study.config.refine.principal_point,
        max_iterations: study.config.refine.max_iterations,
        block_s: study.config.training.block_s,
        ..Default::default()
    };
    refine::refine(&study.camera, &frames, &mocap.board, initial, options)
        .map_err(|e| StudyError::Input(format!("{}: refinement: {e}", study.name)))
}

/// The reference T_camera_board of a frame: motion capture through both offsets, sampled at
/// the frame's time or averaged over its period, and the σ of its noise.
struct References<'a> {
    mocap: &'a Mocap,
    frame_s: f64,
    average: bool,
    /// σ of the clock offset (s), which the reference's speed turns into pose noise.
    sigma_t: f64,
}

impl References<'_> {
    fn at(&self, est: &Estimate, t: f64) -> Option<Isometry3<f64>> {
        let board = &self.mocap.board;
        let at = if self.average {
            board.window_mean(t + est.offset_s, self.frame_s)?
        } else {
            board.at(t + est.offset_s)?
        };
        Some(est.world_camera.inverse() * at * est.marker_board)
    }

    /// The reference with the σ of its noise: the marker fits' (averaged by the resampling)
    /// and what the clock's uncertainty leaves, the reference's speed times σ of the offset.
    fn with_noise(&self, est: &Estimate, t: f64) -> Option<(Isometry3<f64>, [f64; 6])> {
        let (board, frame_s) = (&self.mocap.board, self.frame_s);
        let r = self.at(est, t)?;
        let x = (t + est.offset_s - board.t0) / board.dt;
        let f = x - x.floor();
        let factor = if self.average { (board.dt / frame_s).min(1.0) } else { (1.0 - f).powi(2) + f * f };
        let cov = reference_cov(
            &est.world_camera,
            &board.at(t + est.offset_s)?,
            &est.marker_board,
            &self.mocap.board_noise,
            factor,
        );
        let h = frame_s / 2.0;
        let speed = match (self.at(est, t - h), self.at(est, t + h)) {
            (Some(a), Some(b)) => pose_error(&b, &a).map(|v| v / (2.0 * h)),
            _ => [0.0; 6],
        };
        let sigma = std::array::from_fn(|k| {
            let unit = if k < 3 { 1.0 } else { 1f64.to_degrees() };
            (cov[(k, k)] * unit * unit + (speed[k] * self.sigma_t).powi(2)).sqrt()
        });
        Some((r, sigma))
    }
}

/// σ of the error per dimension as measured, of the reference (RMS of its per-frame σ), and
/// of the camera alone: the reference's noise variance taken out.
fn sigmas(rows: &[Row], summary: &Summary<6>) -> ([f64; 6], [f64; 6], [f64; 6]) {
    let ms = |f: &dyn Fn(&Row) -> f64| rows.iter().map(f).sum::<f64>() / rows.len() as f64;
    let error_sigma = summary.std;
    let reference_sigma: [f64; 6] = std::array::from_fn(|d| ms(&|r| r.ref_sigma[d].powi(2)).sqrt());
    let camera_sigma: [f64; 6] =
        std::array::from_fn(|d| (error_sigma[d].powi(2) - reference_sigma[d].powi(2)).max(0.0).sqrt());
    (error_sigma, reference_sigma, camera_sigma)
}

/// The error model's samples: each row's pose, error and σ, with the board's image speed.
fn samples(study: &Study, camera: &Camera, rows: &[Row]) -> Vec<Sample> {
    let speeds = motion::speeds(&MeasuredWith::of(&study.board, camera), rows.iter().map(|r| (r.t_s, r.cam)));
    rows.iter()
        .zip(speeds)
        .map(|(r, speed_px_s)| Sample {
            t_s: r.t_s,
            x: r.cam,
            err: r.err,
            pose_sigma: r.pose_sigma,
            ref_sigma: r.ref_sigma,
            speed_px_s,
        })
        .collect()
}

fn fmt6(v: &[f64; 6]) -> String {
    v.iter().map(|x| format!("{x:.4}")).collect::<Vec<_>>().join(" ")
}
