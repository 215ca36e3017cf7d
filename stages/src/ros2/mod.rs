//! ROS 2 messages, which Foxglove opens as they are and `ros2 bag play` replays: each topic
//! a channel of CDR-encoded messages (see [`cdr`]) whose schema, the message definition with
//! every type it uses, goes with it (`ros2msg` encoding). They go to a [`Sink`]: an MCAP
//! file ([`Recording`]) or Foxglove's live connection ([`crate::foxglove`]).
//!
//! Frames and units are ROS's: metres, quaternions (x, y, z, w), covariance row-major over
//! (x, y, z, rotation about X, Y, Z) in m² and rad².

pub mod cdr;
mod message;
mod recording;
mod topics;

pub use message::{Message, Pose, Stamp, Transform};
pub use recording::Recording;
pub use topics::*;

/// Where messages go: each one on a topic, logged at its stamp and published at
/// `publish_ns` (on another clock, or the same).
pub trait Sink {
    fn publish(&mut self, topic: &str, msg: &Message, publish_ns: u64) -> Result<(), String>;

    /// Writes `msg`, logged and published at its stamp.
    fn write(&mut self, topic: &str, msg: &Message) -> Result<(), String> {
        self.publish(topic, msg, msg.stamp().ns())
    }
}

/// A sink that keeps the last message's CDR: what a writer wrote, to read back.
#[derive(Default)]
pub struct LastMessage(pub Vec<u8>);

impl Sink for LastMessage {
    fn publish(&mut self, _topic: &str, msg: &Message, _publish_ns: u64) -> Result<(), String> {
        let mut c = cdr::Cdr::default();
        msg.encode(&mut c);
        self.0 = c.as_bytes().to_vec();
        Ok(())
    }
}

/// Whether a topic's messages hold for a subscriber that comes later ("transient local" in
/// ROS 2's terms): the static frames do, the rest are of their moment.
pub fn latched(topic: &str) -> bool {
    topic == TF_STATIC
}
