//! MCAP files of ROS 2 messages: a channel per topic, made with its schema on first use.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{BufWriter, Seek, Write};
use std::path::{Path, PathBuf};

use super::cdr::Cdr;
use super::{latched, Message, Sink};

/// An MCAP file being written: a channel per topic, made with its schema on first use;
/// each message logged at its stamp.
pub struct Recording<W: Write + Seek> {
    writer: mcap::Writer<W>,
    channels: HashMap<String, u16>,
    sequence: u32,
    cdr: Cdr,
    name: PathBuf,
}

impl Recording<BufWriter<File>> {
    pub fn create(path: &Path) -> Result<Self, String> {
        let file = File::create(path).map_err(|e| format!("{}: {e}", path.display()))?;
        Recording::new(BufWriter::new(file), path)
    }
}

impl<W: Write + Seek> Recording<W> {
    /// `name`: the file, for errors.
    pub fn new(w: W, name: &Path) -> Result<Self, String> {
        let writer = mcap::WriteOptions::new()
            .profile("ros2")
            .library(concat!("posewatch ", env!("CARGO_PKG_VERSION")))
            .create(w)
            .map_err(|e| format!("{}: cannot start an MCAP file: {e}", name.display()))?;
        Ok(Recording { writer, channels: HashMap::new(), sequence: 0, cdr: Cdr::default(), name: name.to_path_buf() })
    }

    /// Writes the summary and index; until then the file is not a complete MCAP.
    pub fn finish(mut self) -> Result<(), String> {
        let name = self.name.display().to_string();
        self.writer.finish().map_err(|e| format!("{name}: cannot finish the MCAP file: {e}"))?;
        self.writer.into_inner().flush().map_err(|e| format!("{name}: {e}"))
    }
}

impl<W: Write + Seek> Sink for Recording<W> {
    fn publish(&mut self, topic: &str, msg: &Message, publish_ns: u64) -> Result<(), String> {
        let fail = |e: mcap::McapError| format!("{}: topic {topic}: {e}", self.name.display());
        let channel = match self.channels.get(topic) {
            Some(&c) => c,
            None => {
                let schema =
                    self.writer.add_schema(msg.type_name(), "ros2msg", msg.schema().as_bytes()).map_err(fail)?;
                let qos = BTreeMap::from([("offered_qos_profiles".to_string(), offered_qos(latched(topic)))]);
                let c = self.writer.add_channel(schema, topic, "cdr", &qos).map_err(fail)?;
                self.channels.insert(topic.to_string(), c);
                c
            }
        };
        self.cdr.reset();
        msg.encode(&mut self.cdr);
        self.sequence += 1;
        let t = msg.stamp().ns();
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: self.sequence,
            log_time: t,
            publish_time: publish_ns,
        };
        self.writer
            .write_to_known_channel(&header, self.cdr.as_bytes())
            .map_err(|e| format!("{}: topic {topic}: {e}", self.name.display()))
    }
}

/// The QoS a channel's publisher offered, as rosbag2 records it (`offered_qos_profiles`, a
/// YAML list): reliable, keep-last of unknown depth; volatile, or transient-local for
/// [`super::TF_STATIC`] (a late subscriber still gets the static frames); no deadline, lifespan or
/// lease (rmw's "infinite", 2⁶³ − 1 ns).
fn offered_qos(latched: bool) -> String {
    let infinite = "\n    sec: 9223372036\n    nsec: 854775807";
    format!(
        "- history: 3\n  depth: 0\n  reliability: 1\n  durability: {}\n  deadline:{infinite}\n  lifespan:{infinite}\n  liveliness: 1\n  liveliness_lease_duration:{infinite}\n  avoid_ros_namespace_conventions: false\n",
        if latched { 1 } else { 2 }
    )
}
