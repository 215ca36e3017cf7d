//! `mcap-frames`: the camera's frames, as JPEG at a few a second, into NAME.mcap in the run's
//! output folder, on the topic [`crate::ros2::IMAGE`] (`sensor_msgs/CompressedImage`), for
//! Foxglove to show beside the `mcap` stage's poses, and the corners found in each on
//! [`crate::ros2::CORNERS`] (`foxglove_msgs/ImageAnnotations`, at the frame's stamp). A frame is stamped on the drone's clock
//! as they are: its camera time plus the clock offset of the latest compared pose. Frames
//! before compare's first estimate wait for it, a bounded few; the camera's own time is each
//! message's publish time, from which `posewatch report --mcap` stamps them again with the
//! final offset.
//!
//! Both inputs are a viewer's (`latest`) and the stage runs at idle priority: recording the
//! frames never holds back the graph. Frames are chosen by their camera time, so a replay
//! at any pace records the same ones. A restarted stage starts a new file
//! (NAME-restartN.mcap): an MCAP file is whole only once its summary is written.

use opencv::core::{Vector, VectorToVec};
use posewatch_engine::error::StageError;
use posewatch_engine::stage::ports::{In, PortSpec};
use posewatch_engine::stage::spec::{BuildContext, StageKind};
use posewatch_engine::stage::{Input, Outputs, StageImpl, Worker};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use serde_inline_default::serde_inline_default;

use super::frame_rate::FrameRate;
use crate::messages::{Corners, DeviationSample, FrameMeta};
use crate::ros2::{record_corners, record_frame, Recording, Stamp};

pub const FRAMES: In<FrameMeta> = In::new(0, "frames");
pub const DEVIATIONS: In<DeviationSample> = In::new(1, "deviations");
pub const CORNERS: In<Corners> = In::new(2, "corners");

/// Frames held while no clock offset is known: 30 s at 2 a second, a few MB.
const MAX_WAITING: usize = 60;

struct Waiting {
    t: f64,
    jpeg: Vec<u8>,
    corners: Option<Box<Corners>>,
}

/// The parameters of `mcap-frames`.
#[serde_inline_default]
#[derive(Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct McapFramesParams {
    /// file name stem, in the --out folder
    #[serde_inline_default("frames".into())]
    pub name: String,
    /// frames a second to record, by the camera's clock
    #[serde_inline_default(2.0)]
    pub hz: f64,
    /// JPEG quality, 1 to 100
    #[serde_inline_default(80)]
    pub quality: i32,
}

pub struct McapFrames {
    recording: Option<Recording<std::io::BufWriter<std::fs::File>>>,
    rate: FrameRate,
    quality: i32,
    /// The drone's clock minus the camera's, from the latest compared pose.
    offset_s: Option<f64>,
    /// Frames taken before any offset was known: camera time, JPEG, and the corners once
    /// they come.
    waiting: Vec<Waiting>,
    /// The last frame taken: its index, and its stamps on both clocks once written.
    taken: Option<(u64, Option<(u64, u64)>)>,
    jpeg: Vector<u8>,
    written: u64,
    /// Frames taken but never written: more than [`MAX_WAITING`] waited, or none had an offset.
    unstamped: u64,
    gave_way: posewatch_engine::os::priority::GiveWayOnce,
}

impl StageKind for McapFrames {
    const NAME: &'static str = "mcap-frames";
    const DOC: &'static str = "the camera's frames, JPEG at `hz` a second, to NAME.mcap (sensor_msgs/CompressedImage on the drone's clock, for Foxglove beside the mcap stage's poses)";
    const INPUTS: &'static [PortSpec] = &[FRAMES.viewer_spec(), DEVIATIONS.viewer_spec(), CORNERS.viewer_spec()];
    const OUTPUTS: &'static [PortSpec] = &[];
    type Params = McapFramesParams;

    fn check(p: &McapFramesParams) -> Result<(), (&'static str, String)> {
        if !(p.hz > 0.0 && p.hz.is_finite()) {
            return Err(("hz", format!("{}: expected frames a second above 0", p.hz)));
        }
        if !(1..=100).contains(&p.quality) {
            return Err(("quality", format!("{}: expected a JPEG quality from 1 to 100", p.quality)));
        }
        Ok(())
    }

    fn build(ctx: &BuildContext, p: McapFramesParams) -> Result<StageImpl, StageError> {
        let name = if ctx.attempt == 0 {
            format!("{}.mcap", p.name)
        } else {
            format!("{}-restart{}.mcap", p.name, ctx.attempt)
        };
        std::fs::create_dir_all(ctx.out_dir)
            .map_err(|e| StageError::output(format!("{}: {e}", ctx.out_dir.display())))?;
        let recording = Recording::create(&ctx.out_dir.join(name)).map_err(StageError::output)?;
        Ok(StageImpl::Worker(Box::new(McapFrames {
            recording: Some(recording),
            rate: FrameRate::new(p.hz),
            quality: p.quality,
            offset_s: None,
            waiting: Vec::new(),
            taken: None,
            jpeg: Vector::new(),
            written: 0,
            unstamped: 0,
            gave_way: Default::default(),
        })))
    }
}

impl McapFrames {
    fn frame(&mut self, meta: &FrameMeta, pixels: &[u8]) -> Result<(), StageError> {
        let t = meta.tag.t_s;
        if !self.rate.due(t) {
            return Ok(());
        }
        crate::vision::jpeg::encode(
            meta.width,
            meta.height,
            meta.channels,
            meta.stride,
            pixels,
            self.quality,
            &mut self.jpeg,
        )
        .map_err(StageError::from)?;
        // Its corners, when they come, go with it: at its stamps, or kept while it waits.
        self.taken = match self.offset_s {
            Some(offset) => Some((meta.tag.index, Some(self.write(t, offset, None)?))),
            None if self.waiting.len() < MAX_WAITING => {
                self.waiting.push(Waiting { t, jpeg: self.jpeg.to_vec(), corners: None });
                Some((meta.tag.index, None))
            }
            None => {
                self.unstamped += 1;
                None
            }
        };
        Ok(())
    }

    /// Writes the frame at camera time `t`, `held` or the one just encoded; its stamps on
    /// the drone's clock and the camera's.
    fn write(&mut self, t: f64, offset: f64, held: Option<&[u8]>) -> Result<(u64, u64), StageError> {
        let rec = self.recording.as_mut().ok_or("the recording was already finished")?;
        let jpeg = held.unwrap_or(self.jpeg.as_slice());
        let ns = |t: f64| Stamp::from_secs(t).ns();
        let stamps = (ns(t + offset), ns(t));
        record_frame(rec, stamps.0, stamps.1, jpeg).map_err(StageError::output)?;
        self.written += 1;
        Ok(stamps)
    }

    /// The corners of the frame last taken, at its stamps (or kept with it while it waits).
    fn corners(&mut self, c: &Corners) -> Result<(), StageError> {
        let Some((index, stamps)) = self.taken else { return Ok(()) };
        if index != c.tag.index {
            return Ok(());
        }
        self.taken = None;
        match stamps {
            Some((t_drone_ns, t_camera_ns)) => {
                let rec = self.recording.as_mut().ok_or("the recording was already finished")?;
                record_corners(rec, t_drone_ns, t_camera_ns, c).map_err(StageError::output)
            }
            None => {
                if let Some(w) = self.waiting.last_mut() {
                    w.corners = Some(Box::new(*c));
                }
                Ok(())
            }
        }
    }

    fn offset(&mut self, s: &DeviationSample) -> Result<(), StageError> {
        let first = self.offset_s.is_none();
        let offset = s.t_drone_s - s.t_camera_s;
        self.offset_s = Some(offset);
        if first {
            let mut last = None;
            for w in std::mem::take(&mut self.waiting) {
                let stamps = self.write(w.t, offset, Some(&w.jpeg))?;
                if let Some(c) = w.corners {
                    let rec = self.recording.as_mut().ok_or("the recording was already finished")?;
                    record_corners(rec, stamps.0, stamps.1, &c).map_err(StageError::output)?;
                }
                last = Some(stamps);
            }
            // A frame taken whose corners are still to come waited last: they go at its stamps.
            if let (Some((index, None)), Some(stamps)) = (self.taken, last) {
                self.taken = Some((index, Some(stamps)));
            }
        }
        Ok(())
    }
}

impl Worker for McapFrames {
    fn process(&mut self, input: &Input, _out: &mut Outputs) -> Result<(), StageError> {
        self.gave_way.now("mcap-frames");
        if let Some(s) = input.on(DEVIATIONS)? {
            return self.offset(s);
        }
        if let Some(c) = input.on(CORNERS)? {
            return self.corners(c);
        }
        let (meta, pixels) = input.read_prefix(FRAMES)?;
        self.frame(meta, pixels)
    }

    fn finish(&mut self, _out: &mut Outputs) -> Result<(), StageError> {
        self.unstamped += self.waiting.len() as u64;
        self.waiting.clear();
        match self.recording.take() {
            Some(r) => r.finish().map_err(StageError::output),
            None => Ok(()),
        }
    }

    fn counters(&self) -> Vec<(&'static str, u64)> {
        vec![("frames", self.written), ("unstamped", self.unstamped)]
    }

    fn summary(&self) -> Option<String> {
        (self.unstamped > 0).then(|| {
            format!("{} frames taken were not recorded: no compared pose gave their clock offset", self.unstamped)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::messages::SourceTag;

    fn stage(dir: &std::path::Path) -> McapFrames {
        McapFrames {
            recording: Some(Recording::create(&dir.join("frames.mcap")).unwrap()),
            rate: FrameRate::new(2.0),
            quality: 80,
            offset_s: None,
            waiting: Vec::new(),
            taken: None,
            jpeg: Vector::new(),
            written: 0,
            unstamped: 0,
            gave_way: Default::default(),
        }
    }

    fn corners_of(index: u64) -> Corners {
        Corners { found: 1, count: 1, ..Corners::empty(SourceTag::new(index, index as f64, "")) }
    }

    /// Before any offset, a waiting frame keeps its own corners; one taken when no more may
    /// wait is not recorded, and its corners are not put on another frame.
    #[test]
    fn corners_stay_with_their_frame_while_frames_wait() {
        let dir = tempfile::tempdir().unwrap();
        let mut s = stage(dir.path());
        let pixels = [128u8; 64];
        for k in 0..=MAX_WAITING as u64 {
            let meta = FrameMeta { tag: SourceTag::new(k, k as f64, ""), width: 8, height: 8, channels: 1, stride: 8 };
            s.frame(&meta, &pixels).unwrap();
            s.corners(&corners_of(k)).unwrap();
        }
        assert_eq!((s.waiting.len(), s.unstamped), (MAX_WAITING, 1));
        assert!(s.waiting.iter().all(|w| w.corners.is_some()));
        // The last one waiting took its own corners, not the unrecorded frame's after it.
        assert_eq!(s.waiting.last().unwrap().corners.as_ref().unwrap().tag.index, MAX_WAITING as u64 - 1);
    }
}
