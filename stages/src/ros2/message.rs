//! The ROS 2 types posewatch writes: each as its definition (`ros2msg`, with every type it
//! uses, as `ros2 bag record` writes them) and its CDR encoding.

use super::cdr::Cdr;

/// A ROS 2 time: seconds and nanoseconds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Stamp {
    pub sec: i32,
    pub nanosec: u32,
}

impl Stamp {
    pub fn from_secs(t: f64) -> Stamp {
        Stamp::from_ns((t * 1e9).round().max(0.0) as u64)
    }

    pub fn from_ns(ns: u64) -> Stamp {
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
    /// `foxglove_msgs/msg/ImageAnnotations`, as Foxglove's image panel draws them over the
    /// image of the same stamp: `points` (pixels, from the top-left corner of the top-left
    /// pixel) as dots `size` pixels across, in `color` (red, green, blue, alpha, 0 to 1).
    ImageAnnotations { stamp: Stamp, points: &'a [[f64; 2]], color: [f64; 4], size: f64 },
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
const IMAGE_ANNOTATIONS: &str = "foxglove_msgs/CircleAnnotation[] circles\nfoxglove_msgs/PointsAnnotation[] points\nfoxglove_msgs/TextAnnotation[] texts\n";
const CIRCLE_ANNOTATION: &str = "MSG: foxglove_msgs/CircleAnnotation\nbuiltin_interfaces/Time timestamp\nfoxglove_msgs/Point2 position\nfloat64 diameter\nfloat64 thickness\nfoxglove_msgs/Color fill_color\nfoxglove_msgs/Color outline_color\n";
const POINTS_ANNOTATION: &str = "MSG: foxglove_msgs/PointsAnnotation\nbuiltin_interfaces/Time timestamp\nuint8 UNKNOWN=0\nuint8 POINTS=1\nuint8 LINE_LOOP=2\nuint8 LINE_STRIP=3\nuint8 LINE_LIST=4\nuint8 type\nfoxglove_msgs/Point2[] points\nfoxglove_msgs/Color outline_color\nfoxglove_msgs/Color[] outline_colors\nfoxglove_msgs/Color fill_color\nfloat64 thickness\n";
const TEXT_ANNOTATION: &str = "MSG: foxglove_msgs/TextAnnotation\nbuiltin_interfaces/Time timestamp\nfoxglove_msgs/Point2 position\nstring text\nfloat64 font_size\nfoxglove_msgs/Color text_color\nfoxglove_msgs/Color background_color\n";
const POINT2: &str = "MSG: foxglove_msgs/Point2\nfloat64 x\nfloat64 y\n";
const COLOR: &str = "MSG: foxglove_msgs/Color\nfloat64 r\nfloat64 g\nfloat64 b\nfloat64 a\n";
/// `PointsAnnotation.type`: each point a dot.
const POINTS: u8 = 1;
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
            Message::ImageAnnotations { .. } => "foxglove_msgs/msg/ImageAnnotations",
        }
    }

    /// The definition, with every type it uses after it.
    pub fn schema(&self) -> String {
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
            Message::ImageAnnotations { .. } => definition(
                IMAGE_ANNOTATIONS,
                &[CIRCLE_ANNOTATION, TIME, POINT2, COLOR, POINTS_ANNOTATION, TEXT_ANNOTATION],
            ),
        }
    }

    pub fn stamp(&self) -> Stamp {
        match self {
            Message::Pose { stamp, .. }
            | Message::PoseWithCovariance { stamp, .. }
            | Message::Vector3 { stamp, .. }
            | Message::CompressedImage { stamp, .. }
            | Message::Transforms { stamp, .. }
            | Message::ImageAnnotations { stamp, .. } => *stamp,
        }
    }

    /// The message's CDR, after what `c` holds.
    pub fn encode(&self, c: &mut Cdr) {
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
            Message::ImageAnnotations { stamp, points, color, size } => {
                // No circles; one points annotation; no texts.
                c.u32(0).u32(1);
                c.i32(stamp.sec).u32(stamp.nanosec).u8(POINTS).u32(points.len() as u32);
                points.iter().for_each(|p| {
                    c.f64s(p);
                });
                // Its outline colour, none per point, no fill; the dots' size.
                c.f64s(color).u32(0).f64s(&[0.0; 4]).f64(*size);
                c.u32(0);
            }
        }
    }
}
