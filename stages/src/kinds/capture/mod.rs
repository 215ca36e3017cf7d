//! `capture`: frames into shared memory. Sources: `synthetic` (the exact renderer on a
//! scripted path), `images:GLOB`, `video:PATH` and `camera:INDEX` (V4L2), through OpenCV.
//! Each frame is written once, into the loaned message, and read in place downstream.

mod params;
mod source;

use posewatch_engine::error::StageError;
use posewatch_engine::os::clock::{monotonic_ns, wall_us};
use posewatch_engine::stage::pacing::Pacer;
use posewatch_engine::stage::ports::{Out, PortSpec};
use posewatch_engine::stage::spec::{BuildContext, StageKind};
use posewatch_engine::stage::{Outputs, Poll, Source, StageImpl};

use crate::messages::{FrameMeta, SourceTag};
use crate::synthetic::usb::{Delivery, Fate};
use crate::vision::camera::Camera;
use crate::vision::frame_files::FrameTimes;
use crate::vision::sources::{FrameFeed, Grabbed, ImageFiles, Video};
pub use params::{CaptureParams, FrameSource};

/// Frames: a FrameMeta, then the pixels, written once into the loaned message.
pub const FRAMES: Out<FrameMeta> = Out::new(0, "frames");

pub struct Capture {
    feed: Box<dyn FrameFeed>,
    /// Each frame's time, if `frame_times` gives them.
    times: Option<FrameTimes>,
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

    fn check(p: &CaptureParams) -> Result<(), (&'static str, String)> {
        p.check()
    }

    fn build(ctx: &BuildContext, p: CaptureParams) -> Result<StageImpl, StageError> {
        Ok(StageImpl::Source(Box::new(Capture::new(&p, ctx.resume)?)))
    }
}

/// The source `p` names, opened.
/// A file that will not open is the configuration's fault (a restart finds it the same);
/// a camera that will not open may be found on a restart.
fn open(p: &CaptureParams) -> Result<Box<dyn FrameFeed>, StageError> {
    Ok(match &p.source {
        FrameSource::Synthetic => {
            let Some(cam_path) = &p.camera else {
                return Err(StageError::config("the synthetic source needs `camera`, a camera file to render through"));
            };
            let camera = Camera::load(cam_path.as_path()).map_err(StageError::config)?;
            Box::new(p.synthetic(camera).and_then(|s| s.build()).map_err(StageError::config)?)
        }
        FrameSource::Images(pattern) => Box::new(ImageFiles::open(pattern).map_err(StageError::config)?),
        FrameSource::Video(path) => Box::new(Video::open_file(path).map_err(StageError::config)?),
        &FrameSource::Camera(i) => Box::new(Video::open_camera(i).map_err(StageError::device)?),
    })
}

impl Capture {
    /// A capture from `p`, carrying on after frame `resume` − 1 (0: from the start).
    pub fn new(p: &CaptureParams, resume: u64) -> Result<Capture, StageError> {
        if !(p.fps.is_finite() && p.fps > 0.0) {
            return Err(StageError::config(format!("fps {}: expected a positive frame rate", p.fps)));
        }
        let source = String::from(p.source.clone());
        let mut feed = open(p)?;
        let (width, height) = feed.size();
        if width == 0 || height == 0 {
            return Err(StageError::input(format!("source `{source}` reports a frame size of {width}x{height}")));
        }
        let times =
            p.frame_times.as_ref().map(|t| FrameTimes::read(t.as_path())).transpose().map_err(StageError::config)?;
        // A restart carries on after the last frame sent: a file's next frame, a live
        // camera's next (its frames are stamped by the wall clock anyway).
        feed.seek(resume).map_err(|e| StageError::input(format!("{source}: {e}")))?;
        let delivery = if p.source == FrameSource::Synthetic { p.delivery() } else { Delivery::perfect() };
        delivery.check().map_err(|(_, e)| StageError::config(e))?;
        Ok(Capture {
            pacer: Pacer::new(p.pacing.get() == super::params::Pacing::Realtime && !feed.live()),
            fps: feed.own_fps().unwrap_or(p.fps),
            feed,
            times,
            width,
            height,
            next: resume,
            first: resume,
            skipped: 0,
            delivery,
            dropped: 0,
            repeated: 0,
        })
    }

    fn meta(&self, tag: SourceTag) -> FrameMeta {
        FrameMeta { tag, width: self.width, height: self.height, channels: 3, stride: self.width * 3 }
    }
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
        // Stamped when it arrives: late by the transfer (0 but for the synthetic camera's
        // jitter); a live camera's frames, once read, by the host's wall clock as the run
        // anchored it (which also stamps live telemetry): the comparison then needs only a
        // small clock offset, and a step of the system clock moves neither.
        let t_s = index as f64 / self.fps + self.delivery.lateness_s(index);
        out.set_origin(index, monotonic_ns());
        let meta = self.meta(SourceTag::new(index, t_s, ""));
        let mut loan = out.loan(FRAMES, meta.message_bytes())?;
        let (head, pixels) = loan.payload_mut().split_at_mut(std::mem::size_of::<FrameMeta>());
        // A repeat is the last frame delivered again.
        let shown = if fate == Fate::Repeat { self.delivery.last_delivered(index) } else { index };
        // A camera that fails is a device at fault; a file that does, the input.
        let live = self.feed.live();
        let fault = |e: String| if live { StageError::device(e) } else { StageError::input(e) };
        let tag = match self.feed.grab(index, shown, t_s, pixels).map_err(fault)? {
            Grabbed::Frame(tag) => tag,
            Grabbed::Ended => return Ok(Poll::Ended),
            Grabbed::Skipped(why) => {
                eprintln!("capture: skipping {why}");
                self.skipped += 1;
                self.next += 1;
                return Ok(Poll::Ready);
            }
        };
        self.repeated += (shown != index) as u64;
        let tag = match &self.times {
            Some(times) => times.retime(tag, self.feed.names_files()).map_err(StageError::config)?,
            None if self.feed.live() => SourceTag::new(index, wall_us() as f64 / 1e6, tag.name()),
            None => tag,
        };
        head.copy_from_slice(bytemuck::bytes_of(&self.meta(tag)));
        // Latency counts from the frame's capture: a V4L2 camera's own buffer time if it
        // gives a plausible one, else the moment the frame is whole in memory.
        let now = monotonic_ns();
        loan.stamp_capture(self.feed.captured_ns(now).unwrap_or(now));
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
