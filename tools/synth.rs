//! `posewatch synth`: an exact ground-truth sequence on disk. The frames come from the same
//! script and renderer as the `capture` stage's synthetic source; beside them go the truth as
//! `truth.csv` (the pose columns of poses.csv, plus what of the board can be seen and how it
//! moves) and `truth.tum` for evo. With an exposure or a rolling shutter, a frame's time and
//! truth pose are the middle of its middle row's exposure, as the renderer defines.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::Instant;

use opencv::core::{Mat, Vector, CV_8UC3};
use opencv::prelude::*;
use opencv::videoio::VideoWriter;
use posewatch_stages::synthetic::avi::MjpegAvi;
use posewatch_stages::synthetic::look::{Background, Lighting, Look, Preset, Tweaks, BACKGROUNDS, LIGHTINGS, LOOKS};
use posewatch_stages::synthetic::quad_sim::Hover;
use posewatch_stages::synthetic::quad_sim::Triple;
use posewatch_stages::synthetic::sequence::{rvec_tvec, visibility, Settings, Visibility};
use posewatch_stages::synthetic::trajectory::{Script, Shot, Trajectory, TRAJECTORIES};
use posewatch_stages::synthetic::usb::{Delivery, Fate};
use posewatch_stages::vision::board::{Board, BoardSize};
use posewatch_stages::vision::camera::Camera;
use posewatch_stages::vision::pose_files::{write_pose_columns, write_tum_line, POSE_COLUMNS};

use crate::choice;
use crate::failure::Failure;

/// What the frames are written as (`--format`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    Png,
    Video,
    Both,
    Jpeg,
    Mjpeg,
    None,
}

const FORMATS: &[(&str, Format)] = &[
    ("png", Format::Png),
    ("video", Format::Video),
    ("both", Format::Both),
    ("jpeg", Format::Jpeg),
    ("mjpeg", Format::Mjpeg),
    ("none", Format::None),
];

#[derive(clap::Args)]
pub struct Args {
    /// Camera file to render through (OpenCV FileStorage YAML), lens distortion included.
    #[arg(long)]
    pub camera: PathBuf,
    /// Board size in inner corners, COLSxROWS (such as 4x5).
    #[arg(long, default_value = "4x5", value_parser = choice::text::<BoardSize>)]
    pub board: BoardSize,
    /// Square size in metres.
    #[arg(long, default_value_t = 0.05)]
    pub square: f64,
    #[arg(long, default_value = TRAJECTORIES[0].0, value_parser = choice::of::<Trajectory>())]
    pub trajectory: Trajectory,
    #[arg(long, default_value_t = 10.0)]
    pub seconds: f64,
    #[arg(long, default_value_t = 30.0)]
    pub fps: f64,
    /// Nearest distance (m); the random trajectory spans --near to --far.
    #[arg(long, default_value_t = 1.0)]
    pub near: f64,
    #[arg(long, default_value_t = 4.0)]
    pub far: f64,
    /// Largest tilt of the random trajectory's board away from facing the camera, degrees.
    #[arg(long, default_value_t = 50.0)]
    pub max_tilt: f64,
    /// The camera's look: `clean` (lossless and still, every earlier figure) or `field` (a
    /// 640×480 USB webcam on a post: 8 ms exposure, 25 ms rolling-shutter readout, gain 4, a
    /// soft lens darker at its corners, JPEG quality 75). The options below override it.
    #[arg(long, default_value = LOOKS[0].0, value_parser = choice::of::<Preset>())]
    pub look: Preset,
    /// Gaussian blur σ in pixels [clean: 0].
    #[arg(long)]
    pub blur: Option<f64>,
    /// Read noise σ in grey levels [clean: 2].
    #[arg(long)]
    pub noise: Option<f64>,
    /// How long each row integrates light, ms [clean: 0, an instant]: the board moves during
    /// it, and the frame is the mean of the scene over it.
    #[arg(long)]
    pub exposure_ms: Option<f64>,
    /// How long the rows take to be read out, first to last, ms [clean: 0, a global shutter].
    /// A frame's time, and its truth pose, are the middle of its middle row's exposure.
    #[arg(long)]
    pub readout_ms: Option<f64>,
    /// The sensor's analogue gain: its shot noise is √(level·gain/24) grey levels [clean: 0,
    /// none].
    #[arg(long)]
    pub gain: Option<f64>,
    /// The lens's fall-off of light at the image's corners, 0 to 0.9 [clean: 0].
    #[arg(long)]
    pub vignetting: Option<f64>,
    /// Radius of the lens's circle of confusion, pixels [clean: 0, in focus].
    #[arg(long)]
    pub defocus: Option<f64>,
    /// JPEG quality of the frames as the camera sends them, 1 to 100 [clean: 0, lossless].
    /// Every format then holds the compressed frames: `jpeg` and `mjpeg` the camera's own
    /// bytes, `png` and `video` their pixels, losslessly.
    #[arg(long)]
    pub jpeg_quality: Option<i64>,
    /// The host's stamps are late by |N(0, σ)|, this σ in ms: USB transfer and scheduling.
    #[arg(long, default_value_t = 0.0)]
    pub frame_jitter_ms: f64,
    /// Share of the camera's frames that never arrive (gone from the video, the truth and
    /// FRAMES.csv).
    #[arg(long, default_value_t = 0.0)]
    pub drop: f64,
    /// Share of frames that arrive as the one before again: the same image (and truth
    /// instant) under the next slot's stamp, in place of the frame of that slot.
    #[arg(long, default_value_t = 0.0)]
    pub repeat: f64,
    /// The camera's clock runs this many parts per million fast against the host's: its
    /// frames come at --fps × (1 + ppm/10⁶) of host time, while the video claims --fps.
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    pub clock_drift_ppm: f64,
    /// How much the camera's post shakes: the RMS of its rotation, degrees (sines at 6–40 Hz;
    /// 0: still). The truth is the shaken camera's view.
    #[arg(long, default_value_t = 0.0)]
    pub vibration_deg: f64,
    /// `--trajectory flight`: how much the drone's attitude loop rocks it, degrees (sines at
    /// 1.1–6.1 Hz; 4: rates up to 60–70 °/s; 0: the slow sway alone). The telemetry, the truth
    /// and the frames all fly the same rocking.
    #[arg(long, default_value_t = 0.0)]
    pub rocking_deg: f64,
    /// `--trajectory flight`: how high the drone hovers above the launch point, metres (the
    /// camera stands 0.15 m high under it; the seed flew 1 and 2 m).
    #[arg(long, default_value_t = Hover::SWAYING.height_m)]
    pub hover_height: f64,
    /// `--trajectory flight`: the drone's yaw held for the whole flight, degrees (the seed's
    /// conditions were 0, 22.5 and 45°); without it the yaw holds each of those for 10 s in turn.
    #[arg(long, allow_hyphen_values = true)]
    pub hover_yaw: Option<f64>,
    #[arg(long, default_value = LIGHTINGS[0].0, value_parser = choice::of::<Lighting>())]
    pub lighting: Lighting,
    #[arg(long, default_value = BACKGROUNDS[0].0, value_parser = choice::of::<Background>())]
    pub background: Background,
    /// Share of frames with part of the board hidden behind a bar (0 to 1).
    #[arg(long, default_value_t = 0.0)]
    pub occlusion: f64,
    /// Share of frames without the board at all (0 to 1).
    #[arg(long, default_value_t = 0.0)]
    pub absent: f64,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Samples per pixel side.
    #[arg(long, default_value_t = 3)]
    pub supersample: usize,
    /// `png` (lossless frames in DIR/frames), `video` (DIR/video.avi, raw grey frames), both,
    /// `jpeg` (DIR/frames/*.jpg) or `mjpeg` (DIR/video.avi of JPEG frames, as a USB camera
    /// streams them); the last two need a --jpeg-quality (the field look has one).
    #[arg(long, default_value = "png", value_parser = choice::table(FORMATS))]
    pub format: Format,
    /// Also record the session by motion capture: DIR/vicon.csv (Nexus CSV, markers on the
    /// board and on the camera), DIR/camera_study.yml (the camera with --focal-error),
    /// DIR/study.toml (ready for `posewatch study accuracy`) and DIR/mocap_truth.json.
    #[arg(long)]
    pub mocap: bool,
    #[arg(long, default_value_t = 300.0)]
    pub mocap_rate: f64,
    /// Motion-capture time of the first video frame, seconds: the clock offset to recover.
    #[arg(long, default_value_t = 1.2345)]
    pub mocap_lead: f64,
    /// Marker noise σ per axis, metres.
    #[arg(long, default_value_t = 3e-4)]
    pub marker_noise: f64,
    /// Short gaps (1–10 samples) in the marker tracks.
    #[arg(long, default_value_t = 20)]
    pub mocap_gaps: usize,
    /// Add a 0.2 s gap in one board marker: too long to fill.
    #[arg(long)]
    pub mocap_long_gap: bool,
    /// Relative focal-length error of camera_study.yml (0.02: its fx and fy are 2 % long).
    #[arg(long, default_value_t = 0.02)]
    pub focal_error: f64,
    /// With --trajectory flight: the drone's own estimate (the truth plus this error, as the
    /// telemetry stage's `sim`) goes to DIR/flight.tlog, the frames' capture times to
    /// DIR/FRAMES.csv, the answers to DIR/flight.json and the truth to DIR/flight_truth.csv.
    /// Position noise σ north,east,down (m).
    #[arg(long, default_value = "0.15,0.15,0.15", value_parser = choice::text::<Triple>)]
    pub drone_noise_m: Triple,
    /// Attitude noise σ roll,pitch,yaw (deg): the seed's drone.
    #[arg(long, default_value = "3.27,1.9,2.0", value_parser = choice::text::<Triple>)]
    pub drone_noise_deg: Triple,
    /// How long the drone's error stays correlated (s): 0, white noise; else it wanders (a
    /// first-order Gauss–Markov error of that correlation time), as an estimator's does.
    #[arg(long, default_value_t = 0.0)]
    pub drone_wander_s: f64,
    /// The uncertainty the drone claims of its estimate (ODOMETRY's covariance in the tlog),
    /// as a multiple of its noise σ: 1 claims right, 0.5 half its real σ; 0 claims none.
    #[arg(long, default_value_t = 0.0)]
    pub drone_claims: f64,
    /// How late the drone's attitude and position are (s): each stream reports the truth
    /// this long before its stamp (the latencies to recover).
    #[arg(long, default_value_t = 0.0)]
    pub attitude_delay: f64,
    #[arg(long, default_value_t = 0.0)]
    pub position_delay: f64,
    /// How far the camera's clock is behind the drone's (s): the time offset to recover.
    #[arg(long, default_value_t = 0.12)]
    pub camera_lag: f64,
    /// Unix time of take-off, as the tlog stamps it.
    #[arg(long, default_value_t = 1_750_000_000.0)]
    pub t0_unix: f64,
    /// Accept a rotation-symmetric board.
    #[arg(long)]
    pub allow_symmetric: bool,
    #[arg(long)]
    pub out: PathBuf,
}

pub const TRUTH_EXTRA: &str =
    "board_present,corners_visible,occluded,distance_m,omega_x_dps,omega_y_dps,omega_z_dps,v_x_mps,v_y_mps,v_z_mps";

pub fn main(a: Args) -> Result<(), Failure> {
    let camera = Camera::load(&a.camera).map_err(Failure::Input)?;
    let board = Board::new(a.board, a.square, a.allow_symmetric).map_err(Failure::Input)?;
    let settings = settings(&a, &camera, board)?;
    let mut seq = settings.build().map_err(Failure::Input)?;
    let mut w = Writers::open(&a, &camera)?;
    let threads = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    let mut frame = Mat::new_rows_cols_with_default(camera.height as i32, camera.width as i32, CV_8UC3, 0.into())
        .map_err(|e| Failure::Run(e.message))?;
    let started = Instant::now();
    let mut last_report = Instant::now();
    let render = a.format != Format::None;
    let usb = Delivery { jitter_s: a.frame_jitter_ms / 1e3, drop: a.drop, repeat: a.repeat, seed: a.seed };
    usb.check().map_err(|(name, e)| Failure::Input(format!("--{}: {e}", name.replace('_', "-"))))?;
    // Each delivered frame's source and the host's stamp of it (seconds from the first slot).
    let mut stamps = Vec::with_capacity(seq.frames as usize);
    let mut shot = seq.script.shot(0);
    for slot in 0..seq.frames {
        let fate = usb.fate(slot);
        match fate {
            Fate::Drop => continue,
            // The frame buffer (and the renderer's JPEG) still hold the last frame.
            Fate::Repeat => {}
            Fate::Deliver => {
                shot = seq.script.shot(slot);
                if render {
                    let pixels = frame.data_bytes_mut().map_err(|e| Failure::Run(e.message))?;
                    seq.renderer.render(&shot, Some(&seq.script), slot, threads, pixels).map_err(Failure::Run)?;
                }
            }
        }
        let index = stamps.len() as u64;
        let name = frame_name(index, w.files);
        stamps.push((name.clone(), slot as f64 / settings.fps + usb.lateness_s(slot)));
        w.frame(&name, &frame, seq.renderer.jpeg().unwrap_or_default())?;
        let vis = visibility(&camera, &board, &shot).map_err(Failure::Run)?;
        w.truth(index, &name, &shot, &vis, &seq.script, fate == Fate::Repeat)?;
        if last_report.elapsed().as_secs_f64() > 1.0 {
            let rate = (slot + 1) as f64 / started.elapsed().as_secs_f64();
            eprint!("\rsynth: frame {}/{} ({rate:.0} frames/s)", slot + 1, seq.frames);
            last_report = Instant::now();
        }
    }
    w.finish()?;
    if a.mocap {
        write_study_session(&a, &settings, &seq.script)?;
    }
    if settings.trajectory == Trajectory::Flight {
        write_flight(&a, &settings, &stamps)?;
    }
    eprintln!(
        "\rsynth: {} frames of {} ({} slots) in {:.1} s → {}",
        stamps.len(),
        board,
        seq.frames,
        started.elapsed().as_secs_f64(),
        a.out.display()
    );
    Ok(())
}

/// The sequence the arguments describe.
fn settings(a: &Args, camera: &Camera, board: Board) -> Result<Settings, Failure> {
    Ok(Settings {
        camera: camera.clone(),
        board,
        trajectory: a.trajectory,
        fps: camera_rate(a)?,
        seconds: a.seconds,
        near_m: a.near,
        far_m: a.far,
        max_tilt_deg: a.max_tilt,
        absent: a.absent,
        occlusion: a.occlusion,
        supersample: a.supersample,
        look: look(a)?,
        vibration_deg: a.vibration_deg,
        hover: Hover { rocking_deg: a.rocking_deg, height_m: a.hover_height, yaw_deg: a.hover_yaw },
        post: None,
    })
}

/// Where a synthetic sequence goes: frames as files (PNG or JPEG), a video, or both, and
/// the truth beside them (truth.csv, a row per delivered frame; truth.tum).
struct Writers {
    out: PathBuf,
    frames_dir: PathBuf,
    /// The frame files' extension, if frames are written as files.
    files: Option<&'static str>,
    video: Option<Video>,
    csv: BufWriter<File>,
    tum: BufWriter<File>,
    /// The renderer draws in grey (its three channels are equal), so a PNG or a video frame
    /// keeps one: a third of the disk, and of the decoding, for the same pixels.
    grey: Mat,
}

impl Writers {
    fn open(a: &Args, camera: &Camera) -> Result<Writers, Failure> {
        let frames_dir = a.out.join("frames");
        let files = match a.format {
            Format::Png | Format::Both => Some("png"),
            Format::Jpeg => Some("jpg"),
            _ => None,
        };
        std::fs::create_dir_all(if files.is_some() { &frames_dir } else { &a.out })
            .map_err(|e| Failure::Input(format!("{}: cannot create: {e}", a.out.display())))?;
        let video = match a.format {
            Format::Video | Format::Both => Some(Video::Raw(open_video(&a.out.join("video.avi"), camera, a.fps)?)),
            Format::Mjpeg => Some(Video::Mjpeg(
                MjpegAvi::create(&a.out.join("video.avi"), camera.width, camera.height, a.fps).map_err(Failure::Run)?,
            )),
            _ => None,
        };
        let create = |name: &str| {
            File::create(a.out.join(name))
                .map(BufWriter::new)
                .map_err(|e| Failure::Run(format!("{}: {e}", a.out.join(name).display())))
        };
        let (csv, tum) = (create("truth.csv")?, create("truth.tum")?);
        let mut w = Writers { out: a.out.clone(), frames_dir, files, video, csv, tum, grey: Mat::default() };
        writeln!(w.csv, "{POSE_COLUMNS},{TRUTH_EXTRA}").map_err(|e| w.io(e))?;
        Ok(w)
    }

    fn io(&self, e: std::io::Error) -> Failure {
        Failure::Run(format!("{}: {e}", self.out.display()))
    }

    /// The frame `name`: `frame`'s pixels, or the camera's own `jpeg` of them.
    fn frame(&mut self, name: &str, frame: &Mat, jpeg: &[u8]) -> Result<(), Failure> {
        if self.files == Some("png") || matches!(self.video, Some(Video::Raw(_))) {
            opencv::imgproc::cvt_color(frame, &mut self.grey, opencv::imgproc::COLOR_BGR2GRAY, 0)
                .map_err(|e| Failure::Run(e.message))?;
        }
        let path = self.frames_dir.join(name);
        match self.files {
            Some("png") => {
                if !opencv::imgcodecs::imwrite(&path, &self.grey, &Vector::new())
                    .map_err(|e| Failure::Run(e.message))?
                {
                    return Err(Failure::Run(format!("{}: cannot write PNG", path.display())));
                }
            }
            Some(_) => std::fs::write(&path, jpeg).map_err(|e| Failure::Run(format!("{}: {e}", path.display())))?,
            None => {}
        }
        match self.video.as_mut() {
            Some(Video::Raw(v)) => v.write(&self.grey).map_err(|e| Failure::Run(format!("video: {}", e.message))),
            Some(Video::Mjpeg(v)) => v.write(jpeg).map_err(Failure::Run),
            None => Ok(()),
        }
    }

    /// Frame `index`'s truth row (its source `name`), and its TUM line unless it is a
    /// `repeat`, which shows an instant the trajectory already has.
    fn truth(
        &mut self,
        index: u64,
        name: &str,
        shot: &Shot,
        vis: &Visibility,
        script: &Script,
        repeat: bool,
    ) -> Result<(), Failure> {
        let csv = &mut self.csv;
        let Some((r, t)) = shot.pose else {
            return writeln!(csv, "{index},{name},{:.6},,,,,,,,,,0,0,0,,,,,,,", shot.t_s).map_err(|e| self.io(e));
        };
        let (rvec, tvec) = rvec_tvec(&r, &t);
        let row = write_pose_columns(csv, index, name, shot.t_s, &tvec, &rvec)
            .and_then(|_| write!(csv, ",1,{},{},{:.6}", vis.corners_visible, vis.occluded as u8, vis.distance_m))
            .and_then(|_| match script.velocity_at(shot.t_s) {
                Some((w, v)) => {
                    let d = w.map(f64::to_degrees);
                    writeln!(csv, ",{:.4},{:.4},{:.4},{:.6},{:.6},{:.6}", d.x, d.y, d.z, v.x, v.y, v.z)
                }
                None => writeln!(csv, ",,,,,,"),
            })
            .and_then(|_| if repeat { Ok(()) } else { write_tum_line(&mut self.tum, shot.t_s, &tvec, &rvec) });
        row.map_err(|e| self.io(e))
    }

    fn finish(mut self) -> Result<(), Failure> {
        self.csv.flush().and_then(|_| self.tum.flush()).map_err(|e| self.io(e))?;
        match self.video.take() {
            Some(Video::Raw(mut v)) => v.release().map_err(|e| Failure::Run(e.message)),
            Some(Video::Mjpeg(v)) => v.finish().map_err(Failure::Run),
            None => Ok(()),
        }
    }
}

/// The camera's true frame rate in host time: the nominal one, off by its clock's drift.
fn camera_rate(a: &Args) -> Result<f64, Failure> {
    if !(a.clock_drift_ppm.is_finite() && a.clock_drift_ppm.abs() <= 10_000.0) {
        return Err(Failure::Input(format!(
            "--clock-drift-ppm {}: expected −10000 to 10000 parts per million",
            a.clock_drift_ppm
        )));
    }
    Ok(a.fps * (1.0 + a.clock_drift_ppm * 1e-6))
}

/// The camera's look: the preset, with the options set over it.
fn look(a: &Args) -> Result<Look, Failure> {
    let tweaks = Tweaks {
        blur_px: a.blur,
        noise: a.noise,
        exposure_ms: a.exposure_ms,
        readout_ms: a.readout_ms,
        gain: a.gain,
        vignetting: a.vignetting,
        defocus_px: a.defocus,
        jpeg_quality: a.jpeg_quality,
    };
    let look = Look::tuned(a.look, &tweaks)
        .map_err(|(name, e)| Failure::Input(format!("--{}: {e}", name.replace('_', "-"))))?;
    if matches!(a.format, Format::Jpeg | Format::Mjpeg) && look.jpeg_quality == 0 {
        return Err(Failure::Input(format!(
            "--format {}: needs a --jpeg-quality (1 to 100), or --look field",
            choice::word(FORMATS, a.format)
        )));
    }
    Ok(Look { background: a.background, lighting: a.lighting, seed: a.seed, ..look })
}

/// The drone's side of a generated flight: its estimate as a tlog, the frames' times, the answers.
/// `stamps`: each delivered frame's source and its host stamp, seconds from the first slot.
fn write_flight(a: &Args, settings: &Settings, stamps: &[(String, f64)]) -> Result<(), Failure> {
    use posewatch_stages::flight::frames::format_pose;
    use posewatch_stages::maths::geometry::six;
    use posewatch_stages::synthetic::quad_sim::{DroneError, QuadSim};
    use posewatch_stages::synthetic::scene::Scene;
    for (name, v) in [
        ("--drone-wander-s", a.drone_wander_s),
        ("--attitude-delay", a.attitude_delay),
        ("--position-delay", a.position_delay),
    ] {
        if !(v.is_finite() && v >= 0.0) {
            return Err(Failure::Input(format!("{name} {v}: expected zero or more seconds")));
        }
    }
    if !(a.drone_claims.is_finite() && a.drone_claims >= 0.0) {
        return Err(Failure::Input(format!(
            "--drone-claims {}: expected zero or more (a multiple of the noise σ)",
            a.drone_claims
        )));
    }
    let error = DroneError {
        noise_m: a.drone_noise_m.values,
        noise_deg: a.drone_noise_deg.values,
        wander_s: a.drone_wander_s,
        delay_s: a.position_delay,
        attitude_delay_s: a.attitude_delay,
        claim_factor: a.drone_claims,
        ..DroneError::exact(a.seed)
    };
    let path = |n: &str| a.out.join(n);
    let io = |n: &str| {
        let p = path(n);
        move |e: std::io::Error| Failure::Run(format!("{}: {e}", p.display()))
    };
    // The estimate from take-off to a second past the last frame (and its clock offset).
    let mut tlog = BufWriter::new(File::create(path("flight.tlog")).map_err(io("flight.tlog"))?);
    let mut truth_csv = BufWriter::new(File::create(path("flight_truth.csv")).map_err(io("flight_truth.csv"))?);
    writeln!(truth_csv, "t_s,north_m,east_m,down_m,roll_deg,pitch_deg,yaw_deg").map_err(io("flight_truth.csv"))?;
    let mut sim = QuadSim::new(error, settings.hover);
    let mut bytes = Vec::new();
    let end = settings.seconds + a.camera_lag.abs() + 1.0;
    while sim.next_time() < end {
        bytes.clear();
        let t = sim.step(&mut bytes);
        let stamp = ((a.t0_unix + t) * 1e6).round() as u64;
        let mut rest = &bytes[..];
        while let posewatch_stages::telemetry::framing::Scan::Packet(p) =
            posewatch_stages::telemetry::framing::scan(rest)
        {
            posewatch_stages::telemetry::tlog::write_record(&mut tlog, stamp, &rest[..p.len])
                .map_err(io("flight.tlog"))?;
            rest = &rest[p.len..];
        }
        let (ned, rpy) = sim.truth(t);
        writeln!(
            truth_csv,
            "{t:.4},{},{},{},{},{},{}",
            ned[0],
            ned[1],
            ned[2],
            rpy[0].to_degrees(),
            rpy[1].to_degrees(),
            rpy[2].to_degrees()
        )
        .map_err(io("flight_truth.csv"))?;
    }
    tlog.flush().and_then(|_| truth_csv.flush()).map_err(io("flight.tlog"))?;
    let mut times = BufWriter::new(File::create(path("FRAMES.csv")).map_err(io("FRAMES.csv"))?);
    writeln!(times, "source,t_unix_s").map_err(io("FRAMES.csv"))?;
    for (source, t) in stamps {
        writeln!(times, "{source},{:.6}", a.t0_unix + t - a.camera_lag).map_err(io("FRAMES.csv"))?;
    }
    times.flush().map_err(io("FRAMES.csv"))?;
    let scene = Scene::standard(&settings.board);
    let flight = serde_json::json!({
        "board_mount": format_pose(&scene.body_board),
        "offset": six(&scene.launch_camera),
        "time_offset_s": a.camera_lag,
        "drone_noise_m": error.noise_m, "drone_noise_deg": error.noise_deg, "drone_wander_s": error.wander_s,
        "attitude_delay_s": error.attitude_delay_s, "position_delay_s": error.delay_s,
        "t0_unix_s": a.t0_unix,
    });
    std::fs::write(path("flight.json"), serde_json::to_string_pretty(&flight).expect("json")).map_err(io("flight.json"))
}

/// The motion capture of the session and everything an accuracy study of it needs.
fn write_study_session(
    a: &Args,
    settings: &Settings,
    script: &posewatch_stages::synthetic::trajectory::Script,
) -> Result<(), Failure> {
    use posewatch_stages::synthetic::mocap::{record, Placement, Settings as Mocap};
    let placement = Placement::standard(&settings.board);
    let mocap = Mocap {
        rate_hz: a.mocap_rate,
        lead_s: a.mocap_lead,
        marker_noise_m: a.marker_noise,
        short_gaps: a.mocap_gaps,
        long_gap: a.mocap_long_gap,
        seed: a.seed,
        ..Mocap::default()
    };
    let nexus = record(script, settings.seconds, &placement, &mocap).map_err(Failure::Input)?;
    let path = |n: &str| a.out.join(n);
    let io = |n: &str| {
        let p = path(n);
        move |e: std::io::Error| Failure::Run(format!("{}: {e}", p.display()))
    };
    let mut w = BufWriter::new(File::create(path("vicon.csv")).map_err(io("vicon.csv"))?);
    nexus.write(&mut w).and_then(|_| w.flush()).map_err(io("vicon.csv"))?;
    let c = &settings.camera;
    let wrong = Camera { fx: c.fx * (1.0 + a.focal_error), fy: c.fy * (1.0 + a.focal_error), ..c.clone() };
    wrong.save(&path("camera_study.yml")).map_err(Failure::Run)?;
    let b = &settings.board;
    let layout = |m: &[(String, nalgebra::Vector3<f64>)]| {
        m.iter()
            .map(|(n, p)| format!("{} = [{}, {}, {}]\n", toml::Value::from(n.as_str()), p.x, p.y, p.z))
            .collect::<String>()
    };
    let images = match a.format {
        Format::Video | Format::Mjpeg => "video = \"video.avi\"".to_string(),
        Format::Jpeg => "frames = \"frames/*.jpg\"".to_string(),
        _ => "frames = \"frames/*.png\"".to_string(),
    };
    let study = format!(
        "# The accuracy study of this synthetic session (`posewatch synth --mocap`); the answers are in\n# mocap_truth.json. Run: posewatch study accuracy study.toml --out study\nvicon = \"vicon.csv\"\n{images}\nfps = {:?}\ncamera = \"camera_study.yml\"\nboard = {{ cols = {}, rows = {}, square_m = {} }}\n\n[markers.board]\n{}\n[markers.camera]\n{}",
        a.fps, b.cols, b.rows, b.square_m, layout(&placement.board_markers), layout(&placement.camera_markers)
    );
    std::fs::write(path("study.toml"), study).map_err(io("study.toml"))?;
    let pose = crate::study::output::pose_json;
    let truth = serde_json::json!({
        "time_offset_s": a.mocap_lead,
        "fx_px": c.fx, "fy_px": c.fy, "focal_error": a.focal_error,
        "marker_camera": pose(&placement.marker_camera),
        "marker_board": pose(&placement.marker_board),
        "world_camera": pose(&placement.world_camera),
        "marker_noise_m": a.marker_noise, "short_gaps": a.mocap_gaps, "long_gap": a.mocap_long_gap,
    });
    std::fs::write(path("mocap_truth.json"), serde_json::to_string_pretty(&truth).expect("json"))
        .map_err(io("mocap_truth.json"))
}

/// A frame's source name in the truth and FRAMES.csv: its file, or its index in the video.
fn frame_name(index: u64, files: Option<&str>) -> String {
    match files {
        Some(ext) => format!("{index:06}.{ext}"),
        None => index.to_string(),
    }
}

enum Video {
    /// Raw grey frames, exact and cheap to decode.
    Raw(VideoWriter),
    /// The camera's own JPEG frames.
    Mjpeg(MjpegAvi),
}

/// An AVI of raw grey frames (fourcc Y800): exact, like the PNGs, and the cheapest video to
/// decode, as a replayed flight must be, since its decoding stands in for a camera's driver
/// on the same core (2 ms a VGA frame here, where FFV1 took 12-24 ms and MJPEG 3-7 ms). The
/// price is disk: width × height bytes a frame, 9 MB a second at VGA and 30 fps.
fn open_video(path: &Path, camera: &Camera, fps: f64) -> Result<VideoWriter, Failure> {
    let size = opencv::core::Size::new(camera.width as i32, camera.height as i32);
    let fourcc = VideoWriter::fourcc('Y', '8', '0', '0').map_err(|e| Failure::Run(e.message))?;
    if let Ok(w) = VideoWriter::new_with_backend(path, opencv::videoio::CAP_FFMPEG, fourcc, fps, size, false) {
        if w.is_opened().unwrap_or(false) {
            return Ok(w);
        }
    }
    Err(Failure::Run(format!(
        "{}: this OpenCV cannot write a raw grey AVI (it needs its FFmpeg backend)",
        path.display()
    )))
}
