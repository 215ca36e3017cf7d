//! `capture`: frames into shared memory. Sources: `synthetic` (the exact renderer on a
//! scripted path), `images:GLOB`, `video:PATH` and `camera:INDEX` (V4L2), through OpenCV.
//! Each frame is written once, into the loaned message, and read in place downstream.

use crate::synthetic::quad_sim::Hover;
use std::path::PathBuf;

use opencv::core::{Mat, CV_8UC3};
use opencv::prelude::*;
use opencv::videoio::{self, VideoCapture};
use posewatch_engine::error::StageError;
use posewatch_engine::os::clock::monotonic_ns;
use posewatch_engine::stage::pacing::Pacer;
use posewatch_engine::stage::params::{Choices, FilePath, OneOf};
use posewatch_engine::stage::ports::{Out, PortSpec};
use posewatch_engine::stage::spec::{BuildContext, StageKind};
use posewatch_engine::stage::{Outputs, Poll, Source, StageImpl};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use serde_inline_default::serde_inline_default;

use crate::flight::frames::parse_pose;
use crate::messages::{FrameMeta, SourceTag};
use crate::synthetic::look::{Background, Lighting, Look, Preset, Tweaks, BACKGROUNDS, LIGHTINGS, LOOKS};
use crate::synthetic::sequence::{check_shutter, Sequence, Settings};
use crate::synthetic::trajectory::{Trajectory, TRAJECTORIES};
use crate::synthetic::usb::{Delivery, Fate};
use crate::vision::board::Board;
use crate::vision::camera::Camera;
use crate::vision::frame_files::{images, read_frame_times, read_image};

/// Frames: a FrameMeta, then the pixels, written once into the loaned message.
pub const FRAMES: Out<FrameMeta> = Out::new(0, "frames");

/// The parameters of `capture`.
#[serde_inline_default]
#[derive(Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct CaptureParams {
    /// synthetic, images:GLOB, video:PATH or camera:INDEX
    pub source: FrameSource,
    /// realtime: at the source's frame rate; fast: as fast as downstream takes them
    #[serde(default)]
    pub pacing: OneOf<super::params::Pacing>,
    /// CSV `source,t_unix_s`: each frame's capture time on the host clock, row by row (a recorded video's frames, for comparison with a tlog)
    #[serde(default)]
    pub frame_times: Option<FilePath>,
    /// frame rate of images and synthetic frames (a video's own rate wins if it has one)
    #[serde_inline_default(30.0)]
    pub fps: f64,
    /// length of a synthetic sequence
    #[serde_inline_default(20.0)]
    pub seconds: f64,
    /// camera file (OpenCV YAML) the synthetic renderer images through
    #[serde(default)]
    pub camera: Option<FilePath>,
    /// synthetic board, inner corners COLSxROWS
    #[serde_inline_default("4x5".into())]
    pub board: String,
    /// synthetic board square size, metres
    #[serde_inline_default(0.05)]
    pub square: f64,
    /// synthetic board motion
    #[serde(default)]
    pub trajectory: OneOf<Trajectory>,
    /// synthetic: nearest distance, metres (the random trajectory spans near to far)
    #[serde_inline_default(1.0)]
    pub near: f64,
    /// synthetic: farthest distance of the random trajectory, metres
    #[serde_inline_default(4.0)]
    pub far: f64,
    /// synthetic: largest tilt of the random trajectory's board, degrees
    #[serde_inline_default(50.0)]
    pub max_tilt: f64,
    /// synthetic: share of frames without the board
    #[serde(default)]
    pub absent: f64,
    /// synthetic: share of frames with part of the board hidden
    #[serde(default)]
    pub occlusion: f64,
    /// synthetic background
    #[serde(default)]
    pub background: OneOf<Background>,
    /// synthetic lighting
    #[serde(default)]
    pub lighting: OneOf<Lighting>,
    /// synthetic: the camera's look, `clean` (lossless, still: every earlier figure) or `field` (a 640×480 USB webcam on a post: 8 ms exposure, 25 ms rolling-shutter readout, gain 4, a soft lens darker at its corners, JPEG quality 75); the parameters below, where set, override it
    #[serde(default)]
    pub look: OneOf<Preset>,
    /// synthetic: Gaussian blur, σ in pixels (clean: 0)
    pub blur: Option<f64>,
    /// synthetic: read noise, σ in grey levels (clean: 2)
    pub noise: Option<f64>,
    /// synthetic: how long each row integrates light, ms (clean: 0, an instant); the board moves during it
    pub exposure_ms: Option<f64>,
    /// synthetic: how long the rows take to be read out, first to last, ms (clean: 0, a global shutter)
    pub readout_ms: Option<f64>,
    /// synthetic: the sensor's analogue gain, how noisy its photon count is (clean: 0, no shot noise)
    pub gain: Option<f64>,
    /// synthetic: the lens's fall-off of light at the image's corners, 0 to 0.9 (clean: 0)
    pub vignetting: Option<f64>,
    /// synthetic: radius of the lens's circle of confusion, pixels (clean: 0, in focus)
    pub defocus: Option<f64>,
    /// synthetic: JPEG quality of the frames as the camera sends them, 1 to 100 (clean: 0, lossless)
    pub jpeg_quality: Option<i64>,
    /// synthetic: how much the camera's post shakes, the RMS of its rotation in degrees (0: still; sines at 6–40 Hz)
    #[serde(default)]
    pub vibration_deg: f64,
    /// synthetic flight: how much the drone's attitude loop rocks it, degrees (0: the slow sway alone; 4: rates up to 60–70 °/s); the sim telemetry of the same flight needs the same `sim_rocking_deg`
    #[serde(default)]
    pub rocking_deg: f64,
    /// synthetic: share of frames the camera never delivers (0 to < 0.5)
    #[serde(default)]
    pub drop: f64,
    /// synthetic: share of frames delivered as the frame before again, under their own stamp (0 to < 0.5)
    #[serde(default)]
    pub repeat: f64,
    /// synthetic: the frames' stamps are late by |N(0, σ)|, this σ in ms (USB transfer and scheduling)
    #[serde(default)]
    pub frame_jitter_ms: f64,
    /// synthetic: seed of the noise, background and random poses
    #[serde_inline_default(1)]
    pub seed: u64,
    /// synthetic samples per pixel side
    #[serde_inline_default(2)]
    pub supersample: usize,
    /// synthetic flight: the camera's post, its pose in the drone's launch frame (NED) as X,Y,Z,ROLL,PITCH,YAW in m and deg, the camera's axes x right, y down, z out of the lens; default the standard post under the hover point, 1.5,0.3,-0.15,181,1,22.5
    pub post: Option<String>,
}

impl CaptureParams {
    /// How the synthetic camera delivers its frames.
    fn delivery(&self) -> Delivery {
        Delivery { jitter_s: self.frame_jitter_ms / 1e3, drop: self.drop, repeat: self.repeat, seed: self.seed }
    }

    /// The synthetic camera's look: the preset, with what is set here over it.
    fn look(&self) -> Result<Look, (&'static str, String)> {
        let tweaks = Tweaks {
            blur_px: self.blur,
            noise: self.noise,
            exposure_ms: self.exposure_ms,
            readout_ms: self.readout_ms,
            gain: self.gain,
            vignetting: self.vignetting,
            defocus_px: self.defocus,
            jpeg_quality: self.jpeg_quality,
        };
        let look = Look::tuned(self.look.get(), &tweaks)?;
        Ok(Look { background: self.background.get(), lighting: self.lighting.get(), seed: self.seed, ..look })
    }
}

impl Choices for Trajectory {
    const CHOICES: &'static [(&'static str, Trajectory)] = TRAJECTORIES;
}

impl Choices for Background {
    const CHOICES: &'static [(&'static str, Background)] = BACKGROUNDS;
}

impl Choices for Preset {
    const CHOICES: &'static [(&'static str, Preset)] = LOOKS;
}

impl Choices for Lighting {
    const CHOICES: &'static [(&'static str, Lighting)] = LIGHTINGS;
}

/// Where the frames come from, as a graph's `source` writes it: decoded once, where the graph
/// is read, and refused there with what was expected.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(try_from = "String", into = "String")]
pub enum FrameSource {
    Synthetic,
    Images(String),
    Video(String),
    /// A V4L2 device's index (`/dev/videoN`).
    Camera(i32),
}

impl TryFrom<String> for FrameSource {
    type Error = String;

    fn try_from(text: String) -> Result<FrameSource, String> {
        match text.split_once(':').unwrap_or((&text, "")) {
            ("synthetic", "") => Ok(FrameSource::Synthetic),
            ("images", glob) if !glob.is_empty() => Ok(FrameSource::Images(glob.to_string())),
            ("video", path) if !path.is_empty() => Ok(FrameSource::Video(path.to_string())),
            ("camera", index) => index
                .parse()
                .map(FrameSource::Camera)
                .map_err(|_| format!("`camera:{index}`: expected a device index, such as camera:0")),
            _ => Err(format!("`{text}` is not a source")),
        }
    }
}

impl From<FrameSource> for String {
    fn from(s: FrameSource) -> String {
        match s {
            FrameSource::Synthetic => "synthetic".to_string(),
            FrameSource::Images(glob) => format!("images:{glob}"),
            FrameSource::Video(path) => format!("video:{path}"),
            FrameSource::Camera(i) => format!("camera:{i}"),
        }
    }
}

impl JsonSchema for FrameSource {
    fn schema_name() -> std::borrow::Cow<'static, str> {
        "FrameSource".into()
    }

    fn inline_schema() -> bool {
        true
    }

    fn json_schema(_: &mut schemars::SchemaGenerator) -> schemars::Schema {
        schemars::json_schema!({ "type": "string", "pattern": "^(synthetic|images:.+|video:.+|camera:[0-9]+)$" })
    }
}

enum Feed {
    Synthetic(Box<Sequence>),
    Images { paths: Vec<PathBuf> },
    Video { cap: VideoCapture, live: bool },
}

pub struct Capture {
    feed: Feed,
    /// Frame times from `frame_times`: (source, seconds), and the file for messages.
    times: Option<(Vec<(String, f64)>, PathBuf)>,
    /// A recording at its frame rate (`pacing = "realtime"`), from the first frame polled.
    pacer: Pacer,
    fps: f64,
    width: u32,
    height: u32,
    next: u64,
    /// The first frame of this life: 0, or after the last one an earlier life sent.
    first: u64,
    skipped: u64,
    /// The synthetic camera's delivery ([`Delivery::perfect`] for the other sources), and the
    /// frames it dropped and repeated.
    delivery: Delivery,
    dropped: u64,
    repeated: u64,
}

impl StageKind for Capture {
    const NAME: &'static str = "capture";
    const DOC: &'static str = "frames from a camera, a video, image files or the synthetic renderer";
    const INPUTS: &'static [PortSpec] = &[];
    const OUTPUTS: &'static [PortSpec] = &[FRAMES.spec()];
    type Params = CaptureParams;

    /// The synthetic source's board must be one it can render, with one orientation.
    fn check(p: &CaptureParams) -> Result<(), (&'static str, String)> {
        match p.source {
            FrameSource::Synthetic => {
                super::params::check_board(&p.board, p.square, false)?;
                let look = p.look()?;
                check_shutter(look.exposure_ms, look.readout_ms, p.fps).map_err(|(name, e)| {
                    // A preset's shutter that does not fit this frame rate is the look's fault.
                    let set = if name == "exposure_ms" { p.exposure_ms.is_some() } else { p.readout_ms.is_some() };
                    if set {
                        (name, e)
                    } else {
                        ("look", format!("{e} (the `{}` look's; set {name} to override it)", p.look.get().word()))
                    }
                })?;
                crate::synthetic::sensor::check(&look)?;
                p.delivery().check()?;
                Hover { rocking_deg: p.rocking_deg }.check().map_err(|e| ("rocking_deg", e))?;
                p.post.as_deref().map_or(Ok(()), |s| parse_pose(s).map(|_| ()).map_err(|e| ("post", e)))
            }
            _ => Ok(()),
        }
    }

    fn build(ctx: &BuildContext, p: CaptureParams) -> Result<StageImpl, String> {
        Ok(StageImpl::Source(Box::new(Capture::new(&p, ctx.resume)?)))
    }
}

impl Capture {
    /// A capture from `p`, carrying on after frame `resume` − 1 (0: from the start).
    pub fn new(p: &CaptureParams, resume: u64) -> Result<Capture, String> {
        let source = String::from(p.source.clone());
        let mut fps = p.fps;
        if !(fps.is_finite() && fps > 0.0) {
            return Err(format!("fps {fps}: expected a positive frame rate"));
        }
        let (mut feed, width, height) = match &p.source {
            FrameSource::Synthetic => {
                let Some(cam_path) = &p.camera else {
                    return Err("the synthetic source needs `camera`, a camera file to render through".into());
                };
                let settings = Settings {
                    camera: Camera::load(cam_path.as_path())?,
                    board: Board::parse(&p.board, p.square, false)?,
                    trajectory: p.trajectory.get(),
                    fps,
                    seconds: p.seconds,
                    near_m: p.near,
                    far_m: p.far,
                    max_tilt_deg: p.max_tilt,
                    absent: p.absent,
                    occlusion: p.occlusion,
                    supersample: p.supersample,
                    vibration_deg: p.vibration_deg,
                    hover: Hover { rocking_deg: p.rocking_deg },
                    post: p.post.as_deref().map(parse_pose).transpose().map_err(|e| format!("post {e}"))?,
                    look: p.look().map_err(|(_, e)| e)?,
                };
                let sequence = settings.build()?;
                (Feed::Synthetic(Box::new(sequence)), settings.camera.width, settings.camera.height)
            }
            FrameSource::Images(pattern) => {
                let paths = images(pattern)?;
                let first = read_image(&paths[0], false)?;
                (Feed::Images { paths }, first.cols() as u32, first.rows() as u32)
            }
            FrameSource::Video(path) => {
                if !std::path::Path::new(path).is_file() {
                    return Err(format!("{path}: video file not found"));
                }
                let cap =
                    VideoCapture::from_file(path, videoio::CAP_ANY).map_err(|e| format!("{path}: {}", e.message))?;
                if !cap.is_opened().unwrap_or(false) {
                    return Err(format!("{path}: OpenCV cannot open it as a video"));
                }
                let own = cap.get(videoio::CAP_PROP_FPS).unwrap_or(0.0);
                if own.is_finite() && own > 0.0 {
                    fps = own;
                }
                let (w, h) = size_of(&cap);
                (Feed::Video { cap, live: false }, w, h)
            }
            &FrameSource::Camera(i) => {
                let cap = VideoCapture::new(i, videoio::CAP_V4L2).map_err(|e| format!("camera {i}: {}", e.message))?;
                if !cap.is_opened().unwrap_or(false) {
                    return Err(format!("camera {i} (/dev/video{i}): cannot be opened through V4L2"));
                }
                let (w, h) = size_of(&cap);
                (Feed::Video { cap, live: true }, w, h)
            }
        };
        if width == 0 || height == 0 {
            return Err(format!("source `{source}` reports a frame size of {width}x{height}"));
        }
        let live = matches!(feed, Feed::Video { live: true, .. });
        let times = match &p.frame_times {
            None => None,
            Some(t) => Some((read_frame_times(t.as_path())?, t.as_path().to_path_buf())),
        };
        // A restart carries on after the last frame sent: a file's next frame, a live
        // camera's next (its frames are stamped by the wall clock anyway).
        let first = resume;
        if let Feed::Video { cap, live: false } = &mut feed {
            if first > 0 && !cap.set(videoio::CAP_PROP_POS_FRAMES, first as f64).unwrap_or(false) {
                for _ in 0..first {
                    cap.grab().map_err(|e| format!("{source}: {}", e.message))?;
                }
            }
        }
        let delivery = if matches!(feed, Feed::Synthetic(_)) { p.delivery() } else { Delivery::perfect() };
        delivery.check().map_err(|(_, e)| e)?;
        Ok(Capture {
            feed,
            times,
            pacer: Pacer::new(p.pacing.get() == super::params::Pacing::Realtime && !live),
            fps,
            width,
            height,
            next: first,
            first,
            skipped: 0,
            delivery,
            dropped: 0,
            repeated: 0,
        })
    }

    /// The frame's time from `frame_times`, if given: its row by index, checked by name for
    /// image files.
    fn retime(&self, tag: SourceTag) -> Result<SourceTag, StageError> {
        let Some((times, path)) = &self.times else { return Ok(tag) };
        let Some((src, t)) = times.get(tag.index as usize) else {
            return Err(StageError(format!(
                "{}: {} rows, but the source has more frames",
                path.display(),
                times.len()
            )));
        };
        if matches!(self.feed, Feed::Images { .. }) && src != tag.name() {
            return Err(StageError(format!(
                "{}:{}: source `{src}`, but frame {} is `{}`",
                path.display(),
                tag.index + 2,
                tag.index,
                tag.name()
            )));
        }
        Ok(SourceTag::new(tag.index, *t, tag.name()))
    }

    fn meta(&self, tag: SourceTag) -> FrameMeta {
        FrameMeta { tag, width: self.width, height: self.height, channels: 3, stride: self.width * 3 }
    }
}

/// The capture time of the frame just read from a V4L2 camera: its buffer timestamp, which
/// OpenCV's V4L2 backend gives as CAP_PROP_POS_MSEC, and which the driver takes on
/// CLOCK_MONOTONIC (V4L2_BUF_FLAG_TIMESTAMP_MONOTONIC, the default of current drivers) at
/// the end of exposure or of the frame's transfer. `None` if it is not plausible, a time
/// in the future or more than a second old (a driver on another clock): then the time it
/// reached memory stands in.
fn driver_time_ns(cap: &VideoCapture, now_ns: u64) -> Option<u64> {
    plausible_capture_ns(cap.get(videoio::CAP_PROP_POS_MSEC).ok()?, now_ns)
}

/// A driver's buffer time (`ms`, as OpenCV gives it; 0 before the first frame) as
/// CLOCK_MONOTONIC ns, if it is one: not in the future, and less than a second old.
fn plausible_capture_ns(ms: f64, now_ns: u64) -> Option<u64> {
    if !(ms.is_finite() && ms > 0.0) {
        return None;
    }
    let t = (ms * 1e6).round() as u64;
    (t <= now_ns && now_ns - t < 1_000_000_000).then_some(t)
}

fn size_of(cap: &VideoCapture) -> (u32, u32) {
    let w = cap.get(videoio::CAP_PROP_FRAME_WIDTH).unwrap_or(0.0);
    let h = cap.get(videoio::CAP_PROP_FRAME_HEIGHT).unwrap_or(0.0);
    (w.max(0.0) as u32, h.max(0.0) as u32)
}

impl Source for Capture {
    fn capacity(&self, _port: usize) -> usize {
        self.meta(SourceTag::new(0, 0.0, "")).message_bytes()
    }

    fn period_ns(&self) -> u64 {
        (1e9 / self.fps) as u64
    }

    fn poll(&mut self, out: &mut Outputs) -> Result<Poll, StageError> {
        if let Some(due) = self.pacer.wait((self.next as f64 * 1e9 / self.fps) as u64) {
            return Ok(Poll::WaitUntil(due));
        }
        let index = self.next;
        let fate = self.delivery.fate(index);
        if fate == Fate::Drop {
            self.dropped += 1;
            self.next += 1;
            return Ok(Poll::Ready);
        }
        // Stamped when it arrives: late by the transfer (0 but for the synthetic camera's jitter).
        let t_s = index as f64 / self.fps + self.delivery.lateness_s(index);
        out.set_origin(index, monotonic_ns());
        let meta = self.meta(SourceTag::new(index, t_s, ""));
        let mut loan = out.loan(FRAMES, meta.message_bytes())?;
        let (head, pixels) = loan.payload_mut().split_at_mut(std::mem::size_of::<FrameMeta>());
        let tag = match &mut self.feed {
            Feed::Synthetic(seq) => {
                if index >= seq.frames {
                    return Ok(Poll::Ended);
                }
                // A repeat is the last frame delivered, rendered again to the same pixels.
                let shown = if fate == Fate::Repeat { self.delivery.last_delivered(index) } else { index };
                self.repeated += (shown != index) as u64;
                seq.renderer.render(&seq.script.shot(shown), Some(&seq.script), shown, 1, pixels)?;
                SourceTag::numbered(index, t_s)
            }
            Feed::Images { paths } => {
                let Some(path) = paths.get(index as usize) else { return Ok(Poll::Ended) };
                let name = path.file_name().map(|n| n.to_string_lossy().to_string()).unwrap_or_default();
                match read_image(path, false) {
                    Ok(m) if m.cols() as u32 == self.width && m.rows() as u32 == self.height && m.is_continuous() => {
                        pixels.copy_from_slice(m.data_bytes().map_err(|e| StageError(e.message))?);
                    }
                    Ok(m) => {
                        eprintln!(
                            "capture: skipping {}: {}x{} where the first image is {}x{}",
                            path.display(),
                            m.cols(),
                            m.rows(),
                            self.width,
                            self.height
                        );
                        self.skipped += 1;
                        self.next += 1;
                        return Ok(Poll::Ready);
                    }
                    Err(e) => {
                        eprintln!("capture: skipping {e}");
                        self.skipped += 1;
                        self.next += 1;
                        return Ok(Poll::Ready);
                    }
                }
                SourceTag::new(index, t_s, &name)
            }
            Feed::Video { cap, live } => {
                // A Mat header over the loaned memory: the decoder writes the frame straight into it.
                let mut mat = unsafe {
                    Mat::new_rows_cols_with_data_unsafe_def(
                        self.height as i32,
                        self.width as i32,
                        CV_8UC3,
                        pixels.as_mut_ptr().cast(),
                    )
                }
                .map_err(|e| StageError(e.message))?;
                let ptr = pixels.as_ptr();
                if !cap.read(&mut mat).map_err(|e| StageError(e.message))? {
                    return Ok(Poll::Ended);
                }
                if mat.data() != ptr {
                    return Err(StageError(format!(
                        "frame {index}: the video changed size to {}x{}",
                        mat.cols(),
                        mat.rows()
                    )));
                }
                // A live camera's frames carry the host's wall clock, as the run anchored it
                // (which also stamps live telemetry): the comparison then needs only a small
                // clock offset, and a step of the system clock moves neither.
                let t = if *live {
                    posewatch_engine::os::clock::wall_us() as f64 / 1e6
                } else {
                    cap.get(videoio::CAP_PROP_POS_MSEC).unwrap_or(t_s * 1e3) / 1e3
                };
                SourceTag::numbered(index, t)
            }
        };
        let tag = self.retime(tag)?;
        head.copy_from_slice(bytemuck::bytes_of(&self.meta(tag)));
        // Latency counts from the frame's capture: a V4L2 camera's own buffer time if it
        // gives a plausible one, else the moment the frame is whole in memory.
        let now = monotonic_ns();
        let driver = match &self.feed {
            Feed::Video { cap, live: true } => driver_time_ns(cap, now),
            _ => None,
        };
        loan.stamp_capture(driver.unwrap_or(now));
        loan.send()?;
        self.next += 1;
        Ok(Poll::Ready)
    }

    fn counters(&self) -> Vec<(&'static str, u64)> {
        vec![
            ("frames", self.next - self.first - self.skipped - self.dropped),
            ("skipped", self.skipped),
            ("dropped", self.dropped),
            ("repeated", self.repeated),
            ("resumed_at", self.first),
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::plausible_capture_ns;

    /// The camera's own time is taken when it is on this machine's monotonic clock: a frame
    /// exposed 12.5 ms ago comes out at that ns; OpenCV's 0 before the first frame, a time
    /// ahead of now, one from a driver on the wall clock (decades off) or a second stale
    /// fall back to the time the frame reached memory.
    #[test]
    fn a_driver_time_counts_only_if_it_is_on_the_monotonic_clock() {
        let now_ns = 5_000_000_000_000; // 5000 s since boot
        let exposed_ms = (now_ns - 12_500_000) as f64 / 1e6;
        assert_eq!(plausible_capture_ns(exposed_ms, now_ns), Some(now_ns - 12_500_000));
        assert_eq!(plausible_capture_ns(0.0, now_ns), None);
        assert_eq!(plausible_capture_ns(f64::NAN, now_ns), None);
        assert_eq!(plausible_capture_ns((now_ns + 1_000_000) as f64 / 1e6, now_ns), None);
        assert_eq!(plausible_capture_ns(1.7e12, now_ns), None, "wall-clock ms since 1970");
        assert_eq!(plausible_capture_ns((now_ns - 1_000_000_000) as f64 / 1e6, now_ns), None);
    }
}
