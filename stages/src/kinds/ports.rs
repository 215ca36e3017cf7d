//! The message types as the engine carries them between stages: each type's name, which graph
//! errors and the schema say (the Rust type is the identity), and how a frame crosses to
//! another host. The types themselves are plain data in [`crate::messages`].

use posewatch_engine::stage::ports::Message;
use posewatch_engine::transport::codec::Codec;

use crate::messages::{Banded, Corners, DeviationSample, DeviationStats, FrameMeta, MavPacket, Pose, QuadPose};
use crate::vision::frame_link::JpegFrames;

// Each type's name, as graph errors and the schema say it; the Rust type is the identity.

impl Message for FrameMeta {
    const NAME: &'static str = "frame";
    /// A frame is its FrameMeta, then its pixels.
    const VARIABLE: bool = true;
    /// To another host as JPEG, when a graph asks for frames to cross (`link_hz`).
    fn link_codec() -> Option<Box<dyn Codec>> {
        Some(Box::<JpegFrames>::default())
    }
}

impl Codec for JpegFrames {
    fn encode(&mut self, payload: &[u8], out: &mut Vec<u8>) -> Result<(), String> {
        self.to_wire(payload, out)
    }

    fn decoded_len(&mut self, wire: &[u8]) -> Result<usize, String> {
        self.wire_len(wire)
    }

    fn decode(&mut self, wire: &[u8], payload: &mut [u8]) -> Result<(), String> {
        self.from_wire(wire, payload)
    }
}

impl Message for Corners {
    const NAME: &'static str = "corners";
}

impl Message for Pose {
    const NAME: &'static str = "pose";
}

impl Message for MavPacket {
    const NAME: &'static str = "mavlink";
}

impl Message for QuadPose {
    const NAME: &'static str = "quad-pose";
}

impl Message for Banded {
    const NAME: &'static str = "banded-pose";
}

impl Message for DeviationStats {
    const NAME: &'static str = "deviation-stats";
}

impl Message for DeviationSample {
    const NAME: &'static str = "deviation";
}
