//! `foxglove`: the running graph, live in Foxglove. It serves the Foxglove WebSocket protocol
//! on `listen` (see [`crate::foxglove`]): in Foxglove, "Open connection", "Foxglove
//! WebSocket", and the URL the run prints (`ws://127.0.0.1:8765`; beyond loopback it carries
//! the token). The topics are the MCAP files' ([`crate::ros2`]), live:
//! - every compared pose as the `mcap` stage records it: the camera's pose with its band as
//!   covariance, the drone's, their deviations, and `launch` → `body` on `/tf` (with
//!   REP-103's `map` and `base_link` on `/tf_static`);
//! - the camera's frames, JPEG at `frame_hz`, and the corners found in each as image
//!   annotations at the frame's stamp.
//!
//! Stamps are the drone's clock under the offsets of the moment, as compare sends them; a
//! frame before compare's first estimate is stamped on the camera's clock. Each pose is sent
//! once, as first compared: the poses compare sends again under a new estimate, and the
//! final ones as the run ends, are for the dashboard and the files (Foxglove would draw a
//! pose twice). Every input is a viewer's and the stage runs at idle priority; a frame is encoded
//! only while a client subscribes to the frames.

use opencv::core::Vector;
use posewatch_engine::error::StageError;
use posewatch_engine::stage::params::FilePath;
use posewatch_engine::stage::ports::{In, PortSpec};
use posewatch_engine::stage::spec::{BuildContext, StageKind};
use posewatch_engine::stage::{Input, Outputs, StageImpl, Worker};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use serde_inline_default::serde_inline_default;

use super::frame_rate::FrameRate;
use crate::dashboard::access::{check_listen, local_url, write_private, Access};
use crate::foxglove::server::Hub;
use crate::messages::{Corners, DeviationSample, FrameMeta};
use crate::ros2::{
    every_topic, record_corners, record_deviation, record_frame, record_static_frames, Stamp, CORNERS, IMAGE,
};

pub const DEVIATIONS: In<DeviationSample> = In::new(0, "deviations");
pub const FRAMES: In<FrameMeta> = In::new(1, "frames");
pub const CORNERS_IN: In<Corners> = In::new(2, "corners");

/// The parameters of `foxglove`.
#[serde_inline_default]
#[derive(Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct FoxgloveParams {
    /// IP:PORT the Foxglove WebSocket server listens on (8765 is Foxglove's usual port): 127.0.0.1 for this machine only, 0.0.0.0 for every network this machine is on (Foxglove then needs the token in the URL: see token_file); port 0 takes a free one (the URL is written to foxglove.url in the --out folder)
    #[serde_inline_default("127.0.0.1:8765".into())]
    pub listen: String,
    /// a file holding the token a client must give (16 or more letters and digits); without it a server beyond loopback makes one for the run and prints the URL that carries it
    #[serde(default)]
    pub token_file: Option<FilePath>,
    /// names this machine is reached by, besides its IP addresses and localhost: a connection naming any other host is refused
    #[serde(default)]
    pub hosts: Vec<String>,
    /// frames a second sent, by the camera's clock, while a client subscribes to them
    #[serde_inline_default(2.0)]
    pub frame_hz: f64,
    /// the frames' JPEG quality, 1 to 100
    #[serde_inline_default(80)]
    pub quality: i32,
}

pub struct Foxglove {
    hub: Hub,
    rate: FrameRate,
    quality: i32,
    /// The drone's clock minus the camera's, from the latest compared pose (0 before one).
    offset_s: f64,
    /// The camera time of the last pose sent: each pose is sent once, as first compared.
    last_camera_s: Option<f64>,
    /// The last frame sent: its index, and its stamps on the drone's and the camera's clock.
    sent: Option<(u64, u64, u64)>,
    jpeg: Vector<u8>,
    poses: u64,
    frames: u64,
    gave_way: posewatch_engine::os::priority::GiveWayOnce,
}

impl StageKind for Foxglove {
    const NAME: &'static str = "foxglove";
    const DOC: &'static str = "the run live in Foxglove: poses, bands, deviations, /tf, frames and their corners over the Foxglove WebSocket protocol on `listen`";
    const INPUTS: &'static [PortSpec] = &[DEVIATIONS.viewer_spec(), FRAMES.viewer_spec(), CORNERS_IN.viewer_spec()];
    const OUTPUTS: &'static [PortSpec] = &[];
    type Params = FoxgloveParams;

    fn check(p: &FoxgloveParams) -> Result<(), (&'static str, String)> {
        check_listen(&p.listen, &p.hosts)?;
        if !(p.frame_hz > 0.0 && p.frame_hz <= 30.0) {
            return Err(("frame_hz", format!("{}: expected frames a second above 0, at most 30", p.frame_hz)));
        }
        if !(1..=100).contains(&p.quality) {
            return Err(("quality", format!("{}: expected a JPEG quality from 1 to 100", p.quality)));
        }
        Ok(())
    }

    fn build(ctx: &BuildContext, p: FoxgloveParams) -> Result<StageImpl, StageError> {
        let access = Access::for_listen(&p.listen, p.token_file.as_ref().map(|f| f.as_path()), &p.hosts)
            .map_err(StageError::config)?;
        let token = access.token().map(|t| format!("/?token={t}")).unwrap_or_default();
        let run = ctx.out_dir.file_name().map_or(String::new(), |n| n.to_string_lossy().into_owned());
        // A port another program holds may be free on a restart.
        let mut hub =
            Hub::start(&p.listen, access, format!("posewatch {run}"), &every_topic()).map_err(StageError::device)?;
        let addr = hub.addr();
        let url = local_url("ws", addr, &token);
        eprintln!("foxglove: open a Foxglove WebSocket connection to {url}");
        std::fs::create_dir_all(ctx.out_dir)
            .map_err(|e| StageError::output(format!("{}: {e}", ctx.out_dir.display())))?;
        write_private(&ctx.out_dir.join("foxglove.url"), &format!("{url}\n")).map_err(StageError::output)?;
        // REP-103's frames beside posewatch's; the camera's and the board's are the report's.
        record_static_frames(&mut hub, Stamp::from_secs(0.0), None).map_err(StageError::output)?;
        Ok(StageImpl::Worker(Box::new(Foxglove {
            hub,
            rate: FrameRate::new(p.frame_hz),
            quality: p.quality,
            offset_s: 0.0,
            last_camera_s: None,
            sent: None,
            jpeg: Vector::new(),
            poses: 0,
            frames: 0,
            gave_way: Default::default(),
        })))
    }
}

impl Foxglove {
    fn pose(&mut self, s: &DeviationSample) -> Result<(), StageError> {
        if s.concluded != 0 || (s.in_range == 0 && s.extrapolated == 0) {
            return Ok(());
        }
        self.offset_s = s.t_drone_s - s.t_camera_s;
        // A pose compare sends again under a new estimate of the offsets: the dashboard
        // replaces its earlier sample, but Foxglove would draw both, a line back in time.
        if self.last_camera_s.is_some_and(|last| s.t_camera_s <= last) {
            return Ok(());
        }
        self.last_camera_s = Some(s.t_camera_s);
        record_deviation(&mut self.hub, s).map_err(StageError::output)?;
        self.poses += 1;
        Ok(())
    }

    fn frame(&mut self, meta: &FrameMeta, pixels: &[u8]) -> Result<(), StageError> {
        let t = meta.tag.t_s;
        let (image, corners) = (self.hub.wanted(IMAGE), self.hub.wanted(CORNERS));
        if !(image || corners) || !self.rate.due(t) {
            return Ok(());
        }
        let ns = |t: f64| Stamp::from_secs(t).ns();
        let (t_drone_ns, t_camera_ns) = (ns(t + self.offset_s), ns(t));
        self.sent = Some((meta.tag.index, t_drone_ns, t_camera_ns));
        if image {
            let (w, h, c, stride) = (meta.width, meta.height, meta.channels, meta.stride);
            crate::vision::jpeg::encode(w, h, c, stride, pixels, self.quality, &mut self.jpeg)
                .map_err(StageError::from)?;
            record_frame(&mut self.hub, t_drone_ns, t_camera_ns, self.jpeg.as_slice()).map_err(StageError::output)?;
            self.frames += 1;
        }
        Ok(())
    }

    /// The corners of the frame last sent, at its stamps; those of other frames are passed over.
    fn corners(&mut self, c: &Corners) -> Result<(), StageError> {
        match self.sent {
            Some((index, t_drone_ns, t_camera_ns)) if index == c.tag.index => {
                self.sent = None;
                record_corners(&mut self.hub, t_drone_ns, t_camera_ns, c).map_err(StageError::output)
            }
            _ => Ok(()),
        }
    }
}

impl Worker for Foxglove {
    fn process(&mut self, input: &Input, _out: &mut Outputs) -> Result<(), StageError> {
        self.gave_way.now("foxglove");
        if let Some(s) = input.on(DEVIATIONS)? {
            self.pose(s)
        } else if let Some(c) = input.on(CORNERS_IN)? {
            self.corners(c)
        } else {
            let (meta, pixels) = input.read_prefix(FRAMES)?;
            self.frame(meta, pixels)
        }
    }

    fn finish(&mut self, _out: &mut Outputs) -> Result<(), StageError> {
        self.hub.stop();
        Ok(())
    }

    fn counters(&self) -> Vec<(&'static str, u64)> {
        vec![
            ("poses", self.poses),
            ("frames", self.frames),
            ("clients", self.hub.clients() as u64),
            ("dropped", self.hub.dropped()),
        ]
    }
}
