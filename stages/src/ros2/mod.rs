//! ROS 2 messages in MCAP recordings, which Foxglove opens as they are and `ros2 bag play`
//! replays: each topic a channel of CDR-encoded messages (see [`cdr`]) whose schema, the
//! message definition with every type it uses, is in the file (`ros2msg` encoding).
//!
//! Frames and units are ROS's: metres, quaternions (x, y, z, w), covariance row-major over
//! (x, y, z, rotation about X, Y, Z) in m² and rad².

pub mod cdr;

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{BufWriter, Seek, Write};
use std::path::{Path, PathBuf};

use cdr::Cdr;
use nalgebra::UnitQuaternion;

use crate::messages::DeviationSample;

/// A ROS 2 time: seconds and nanoseconds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Stamp {
    pub sec: i32,
    pub nanosec: u32,
}

impl Stamp {
    pub fn from_secs(t: f64) -> Stamp {
        let ns = (t * 1e9).round().max(0.0) as u64;
        Stamp { sec: (ns / 1_000_000_000) as i32, nanosec: (ns % 1_000_000_000) as u32 }
    }

    pub fn ns(&self) -> u64 {
        self.sec.max(0) as u64 * 1_000_000_000 + self.nanosec as u64
    }
}

/// A position (m) and an orientation, a unit quaternion as ROS orders it: x, y, z, w.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    pub position: [f64; 3],
    pub orientation: [f64; 4],
}

/// The messages posewatch records, each as its ROS 2 type.
#[derive(Debug, Clone, Copy)]
pub enum Message<'a> {
    /// `geometry_msgs/msg/PoseStamped`
    Pose { stamp: Stamp, frame_id: &'a str, pose: Pose },
    /// `geometry_msgs/msg/PoseWithCovarianceStamped`
    PoseWithCovariance { stamp: Stamp, frame_id: &'a str, pose: Pose, covariance: &'a [f64; 36] },
    /// `geometry_msgs/msg/Vector3Stamped`
    Vector3 { stamp: Stamp, frame_id: &'a str, vector: [f64; 3] },
    /// `sensor_msgs/msg/CompressedImage`: `format` "jpeg" or "png", `data` the encoded image.
    CompressedImage { stamp: Stamp, frame_id: &'a str, format: &'a str, data: &'a [u8] },
    /// `tf2_msgs/msg/TFMessage`: frames as children of others, all at one stamp.
    Transforms { stamp: Stamp, transforms: &'a [Transform<'a>] },
}

/// One `geometry_msgs/TransformStamped`: where `child` is in `parent` (its origin and the
/// rotation taking child vectors into the parent).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transform<'a> {
    pub parent: &'a str,
    pub child: &'a str,
    pub pose: Pose,
}

const SEPARATOR: &str = "================================================================================\n";
const HEADER: &str = "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n";
const TIME: &str = "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n";
const POSE: &str = "MSG: geometry_msgs/Pose\ngeometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n";
const POINT: &str = "MSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z\n";
const QUATERNION: &str = "MSG: geometry_msgs/Quaternion\nfloat64 x\nfloat64 y\nfloat64 z\nfloat64 w\n";
const POSE_WITH_COVARIANCE: &str =
    "MSG: geometry_msgs/PoseWithCovariance\ngeometry_msgs/Pose pose\nfloat64[36] covariance\n";
const VECTOR3: &str = "MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n";
const TRANSFORM_STAMPED: &str =
    "MSG: geometry_msgs/TransformStamped\nstd_msgs/Header header\nstring child_frame_id\ngeometry_msgs/Transform transform\n";
const TRANSFORM: &str =
    "MSG: geometry_msgs/Transform\ngeometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation\n";

/// A definition followed by those of the types it uses, as `ros2 bag record` writes them.
fn definition(top: &str, uses: &[&str]) -> String {
    uses.iter().fold(top.to_string(), |d, u| d + SEPARATOR + u)
}

impl Message<'_> {
    pub fn type_name(&self) -> &'static str {
        match self {
            Message::Pose { .. } => "geometry_msgs/msg/PoseStamped",
            Message::PoseWithCovariance { .. } => "geometry_msgs/msg/PoseWithCovarianceStamped",
            Message::Vector3 { .. } => "geometry_msgs/msg/Vector3Stamped",
            Message::CompressedImage { .. } => "sensor_msgs/msg/CompressedImage",
            Message::Transforms { .. } => "tf2_msgs/msg/TFMessage",
        }
    }

    fn schema(&self) -> String {
        match self {
            Message::Pose { .. } => definition(
                "std_msgs/Header header\ngeometry_msgs/Pose pose\n",
                &[HEADER, TIME, POSE, POINT, QUATERNION],
            ),
            Message::PoseWithCovariance { .. } => definition(
                "std_msgs/Header header\ngeometry_msgs/PoseWithCovariance pose\n",
                &[HEADER, TIME, POSE_WITH_COVARIANCE, POSE, POINT, QUATERNION],
            ),
            Message::Vector3 { .. } => {
                definition("std_msgs/Header header\ngeometry_msgs/Vector3 vector\n", &[HEADER, TIME, VECTOR3])
            }
            Message::CompressedImage { .. } => {
                definition("std_msgs/Header header\nstring format\nuint8[] data\n", &[HEADER, TIME])
            }
            Message::Transforms { .. } => definition(
                "geometry_msgs/TransformStamped[] transforms\n",
                &[TRANSFORM_STAMPED, HEADER, TIME, TRANSFORM, VECTOR3, QUATERNION],
            ),
        }
    }

    pub fn stamp(&self) -> Stamp {
        match self {
            Message::Pose { stamp, .. }
            | Message::PoseWithCovariance { stamp, .. }
            | Message::Vector3 { stamp, .. }
            | Message::CompressedImage { stamp, .. }
            | Message::Transforms { stamp, .. } => *stamp,
        }
    }

    fn encode(&self, c: &mut Cdr) {
        let header = |c: &mut Cdr, stamp: &Stamp, frame_id: &str| {
            c.i32(stamp.sec).u32(stamp.nanosec).string(frame_id);
        };
        let pose = |c: &mut Cdr, p: &Pose| {
            c.f64s(&p.position).f64s(&p.orientation);
        };
        match self {
            Message::Pose { stamp, frame_id, pose: p } => {
                header(c, stamp, frame_id);
                pose(c, p);
            }
            Message::PoseWithCovariance { stamp, frame_id, pose: p, covariance } => {
                header(c, stamp, frame_id);
                pose(c, p);
                c.f64s(&covariance[..]);
            }
            Message::Vector3 { stamp, frame_id, vector } => {
                header(c, stamp, frame_id);
                c.f64s(vector);
            }
            Message::CompressedImage { stamp, frame_id, format, data } => {
                header(c, stamp, frame_id);
                c.string(format).bytes(data);
            }
            Message::Transforms { stamp, transforms } => {
                c.u32(transforms.len() as u32);
                for t in transforms.iter() {
                    header(c, stamp, t.parent);
                    c.string(t.child);
                    pose(c, &t.pose);
                }
            }
        }
    }
}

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

    /// Writes `msg`, logged and published at its stamp.
    pub fn write(&mut self, topic: &str, msg: &Message) -> Result<(), String> {
        self.write_published(topic, msg, msg.stamp().ns())
    }

    /// Writes `msg`, logged at its stamp and published at `publish_ns` (on another clock).
    pub fn write_published(&mut self, topic: &str, msg: &Message, publish_ns: u64) -> Result<(), String> {
        let fail = |e: mcap::McapError| format!("{}: topic {topic}: {e}", self.name.display());
        let channel = match self.channels.get(topic) {
            Some(&c) => c,
            None => {
                let schema =
                    self.writer.add_schema(msg.type_name(), "ros2msg", msg.schema().as_bytes()).map_err(fail)?;
                let qos = BTreeMap::from([("offered_qos_profiles".to_string(), offered_qos(topic == TF_STATIC))]);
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

    /// Writes the summary and index; until then the file is not a complete MCAP.
    pub fn finish(mut self) -> Result<(), String> {
        let name = self.name.display().to_string();
        self.writer.finish().map_err(|e| format!("{name}: cannot finish the MCAP file: {e}"))?;
        self.writer.into_inner().flush().map_err(|e| format!("{name}: {e}"))
    }
}

/// The topics of a compared pose, in posewatch's launch frame (frame id `launch`), on the
/// drone's clock:
/// - `/posewatch/camera`: the camera-derived body pose, PoseWithCovarianceStamped, its
///   covariance the camera's σ² on the diagonal (rotation about X, Y, Z taken as roll,
///   pitch, yaw, which is right for errors this small; the terms off the diagonal are 0);
/// - `/posewatch/drone`: the drone's estimate, PoseStamped;
/// - `/posewatch/deviation/position` (m) and `/posewatch/deviation/orientation` (roll,
///   pitch, yaw in rad): the drone's estimate minus the camera's, Vector3Stamped.
pub const CAMERA: &str = "/posewatch/camera";
pub const DRONE: &str = "/posewatch/drone";
pub const DEVIATION_POSITION: &str = "/posewatch/deviation/position";
pub const DEVIATION_ORIENTATION: &str = "/posewatch/deviation/orientation";
/// The camera's frames, `sensor_msgs/CompressedImage` (JPEG) in frame `camera`, on the
/// drone's clock like the poses; each message's publish time is the frame's camera time.
pub const IMAGE: &str = "/posewatch/camera/image/compressed";

/// The frames as transforms (`tf2_msgs/TFMessage`), as Foxglove's 3D panel and ROS tools
/// take them: on [`TF`] with every compared pose, `launch` → `body` (the drone's estimate);
/// on [`TF_STATIC`] once, `launch` → `camera` (the fitted offset) and `body` → `board` (the
/// mount), with REP-103's frames beside posewatch's NED and FRD: `map` (ENU) → `launch` and
/// `body` → `base_link` (FLU). So a display in `map` and `base_link` is ENU and FLU, one in
/// `launch` and `body` is NED and FRD.
pub const TF: &str = "/tf";
pub const TF_STATIC: &str = "/tf_static";

/// The QoS a channel's publisher offered, as rosbag2 records it (`offered_qos_profiles`, a
/// YAML list): reliable, keep-last of unknown depth; volatile, or transient-local for
/// [`TF_STATIC`] (a late subscriber still gets the static frames); no deadline, lifespan or
/// lease (rmw's "infinite", 2⁶³ − 1 ns).
fn offered_qos(latched: bool) -> String {
    let infinite = "\n    sec: 9223372036\n    nsec: 854775807";
    format!(
        "- history: 3\n  depth: 0\n  reliability: 1\n  durability: {}\n  deadline:{infinite}\n  lifespan:{infinite}\n  liveliness: 1\n  liveliness_lease_duration:{infinite}\n  avoid_ros_namespace_conventions: false\n",
        if latched { 1 } else { 2 }
    )
}

/// A pose of x, y, z (m) and roll, pitch, yaw (deg; R = Rz·Ry·Rx) as ROS carries it.
fn ros_pose(p: &[f64; 6]) -> Pose {
    let q = UnitQuaternion::from_euler_angles(p[3].to_radians(), p[4].to_radians(), p[5].to_radians());
    Pose { position: [p[0], p[1], p[2]], orientation: [q.i, q.j, q.k, q.w] }
}

/// Writes one compared pose on its four topics, and the drone's body frame on [`TF`].
pub fn record_deviation<W: Write + Seek>(rec: &mut Recording<W>, s: &DeviationSample) -> Result<(), String> {
    let (stamp, frame_id) = (Stamp::from_secs(s.t_drone_s), "launch");
    let mut covariance = [0.0; 36];
    for d in 0..6 {
        let sigma = if d < 3 { s.sigma[d] } else { s.sigma[d].to_radians() };
        covariance[d * 7] = sigma * sigma;
    }
    let dev = &s.deviation;
    rec.write(
        CAMERA,
        &Message::PoseWithCovariance { stamp, frame_id, pose: ros_pose(&s.camera), covariance: &covariance },
    )?;
    rec.write(DRONE, &Message::Pose { stamp, frame_id, pose: ros_pose(&s.drone) })?;
    rec.write(DEVIATION_POSITION, &Message::Vector3 { stamp, frame_id, vector: [dev[0], dev[1], dev[2]] })?;
    rec.write(
        DEVIATION_ORIENTATION,
        &Message::Vector3 { stamp, frame_id, vector: [dev[3].to_radians(), dev[4].to_radians(), dev[5].to_radians()] },
    )?;
    let body = Transform { parent: "launch", child: "body", pose: ros_pose(&s.drone) };
    rec.write(TF, &Message::Transforms { stamp, transforms: &[body] })
}

/// Writes [`TF_STATIC`]'s frames at `stamp`: the camera in the launch frame and the board on
/// the body (x, y, z in m; roll, pitch, yaw in deg), and the ENU and FLU frames of REP-103.
pub fn record_static_frames<W: Write + Seek>(
    rec: &mut Recording<W>,
    stamp: Stamp,
    launch_camera: &[f64; 6],
    body_board: &[f64; 6],
) -> Result<(), String> {
    let transforms = [
        // ENU from NED: east, north and up are NED's y, x and −z, a half turn about (1, 1, 0)/√2.
        Transform { parent: "map", child: "launch", pose: quaternion_pose([0.5f64.sqrt(), 0.5f64.sqrt(), 0.0, 0.0]) },
        Transform { parent: "launch", child: "camera", pose: ros_pose(launch_camera) },
        Transform { parent: "body", child: "board", pose: ros_pose(body_board) },
        // FLU in FRD: a half turn about x.
        Transform { parent: "body", child: "base_link", pose: quaternion_pose([1.0, 0.0, 0.0, 0.0]) },
    ];
    rec.write(TF_STATIC, &Message::Transforms { stamp, transforms: &transforms })
}

/// A rotation alone, its quaternion x, y, z, w.
fn quaternion_pose(orientation: [f64; 4]) -> Pose {
    Pose { position: [0.0; 3], orientation }
}

/// Writes one frame, a JPEG, logged at `t_drone_ns` on [`IMAGE`] and published at its
/// camera time `t_camera_ns`. Nanoseconds as integers: times near 1.75e9 s (a camera's Unix
/// time) are 256 ns apart as f64 nanoseconds, and the report must stamp a frame again exactly.
pub fn record_frame<W: Write + Seek>(
    rec: &mut Recording<W>,
    t_drone_ns: u64,
    t_camera_ns: u64,
    jpeg: &[u8],
) -> Result<(), String> {
    let stamp = Stamp { sec: (t_drone_ns / 1_000_000_000) as i32, nanosec: (t_drone_ns % 1_000_000_000) as u32 };
    let msg = Message::CompressedImage { stamp, frame_id: "camera", format: "jpeg", data: jpeg };
    rec.write_published(IMAGE, &msg, t_camera_ns)
}

/// A frame as [`record_frame`] wrote it: its stamp, its format and the encoded image.
pub fn read_frame(cdr: &[u8]) -> Result<(Stamp, &str, &[u8]), String> {
    let mut r = cdr::Reader::new(cdr)?;
    let stamp = Stamp { sec: r.i32()?, nanosec: r.u32()? };
    let _frame_id = r.string()?;
    Ok((stamp, r.string()?, r.bytes()?))
}
