//! posewatch's topics and what each carries, written to any [`Sink`].

use nalgebra::UnitQuaternion;

use super::{cdr, Message, Pose, Sink, Stamp, Transform};
use crate::messages::{Corners, DeviationSample};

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
/// The corners found in each frame of [`IMAGE`], `foxglove_msgs/ImageAnnotations` at its
/// stamp: green where they made a pose, orange where too few of them were found.
pub const CORNERS: &str = "/posewatch/camera/corners";

/// The frames as transforms (`tf2_msgs/TFMessage`), as Foxglove's 3D panel and ROS tools
/// take them: on [`TF`] with every compared pose, `launch` → `body` (the drone's estimate);
/// on [`TF_STATIC`] once, `launch` → `camera` (the fitted offset) and `body` → `board` (the
/// mount), with REP-103's frames beside posewatch's NED and FRD: `map` (ENU) → `launch` and
/// `body` → `base_link` (FLU). So a display in `map` and `base_link` is ENU and FLU, one in
/// `launch` and `body` is NED and FRD.
pub const TF: &str = "/tf";
pub const TF_STATIC: &str = "/tf_static";

/// A pose of x, y, z (m) and roll, pitch, yaw (deg; R = Rz·Ry·Rx) as ROS carries it.
fn ros_pose(p: &[f64; 6]) -> Pose {
    let q = UnitQuaternion::from_euler_angles(p[3].to_radians(), p[4].to_radians(), p[5].to_radians());
    Pose { position: [p[0], p[1], p[2]], orientation: [q.i, q.j, q.k, q.w] }
}

/// Writes one compared pose on its four topics, and the drone's body frame on [`TF`].
pub fn record_deviation(rec: &mut impl Sink, s: &DeviationSample) -> Result<(), String> {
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

/// Writes [`TF_STATIC`]'s frames at `stamp`: the ENU and FLU frames of REP-103 and, where
/// they are `measured`, the camera in the launch frame and the board on the body (x, y, z in
/// m; roll, pitch, yaw in deg).
pub fn record_static_frames(
    rec: &mut impl Sink,
    stamp: Stamp,
    measured: Option<(&[f64; 6], &[f64; 6])>,
) -> Result<(), String> {
    let rep103 = [
        // ENU from NED: east, north and up are NED's y, x and −z, a half turn about (1, 1, 0)/√2.
        Transform { parent: "map", child: "launch", pose: quaternion_pose([0.5f64.sqrt(), 0.5f64.sqrt(), 0.0, 0.0]) },
        // FLU in FRD: a half turn about x.
        Transform { parent: "body", child: "base_link", pose: quaternion_pose([1.0, 0.0, 0.0, 0.0]) },
    ];
    let mut transforms: heapless::Vec<Transform, 4> = rep103.into_iter().collect();
    if let Some((launch_camera, body_board)) = measured {
        let _ = transforms.push(Transform { parent: "launch", child: "camera", pose: ros_pose(launch_camera) });
        let _ = transforms.push(Transform { parent: "body", child: "board", pose: ros_pose(body_board) });
    }
    rec.write(TF_STATIC, &Message::Transforms { stamp, transforms: &transforms })
}

/// A rotation alone, its quaternion x, y, z, w.
fn quaternion_pose(orientation: [f64; 4]) -> Pose {
    Pose { position: [0.0; 3], orientation }
}

/// Writes one frame, a JPEG, logged at `t_drone_ns` on [`IMAGE`] and published at its
/// camera time `t_camera_ns`. Nanoseconds as integers: times near 1.75e9 s (a camera's Unix
/// time) are 256 ns apart as f64 nanoseconds, and the report must stamp a frame again exactly.
pub fn record_frame(rec: &mut impl Sink, t_drone_ns: u64, t_camera_ns: u64, jpeg: &[u8]) -> Result<(), String> {
    let msg =
        Message::CompressedImage { stamp: Stamp::from_ns(t_drone_ns), frame_id: "camera", format: "jpeg", data: jpeg };
    rec.publish(IMAGE, &msg, t_camera_ns)
}

/// A frame as [`record_frame`] wrote it: its stamp, its format and the encoded image.
pub fn read_frame(cdr: &[u8]) -> Result<(Stamp, &str, &[u8]), String> {
    let mut r = cdr::Reader::new(cdr)?;
    let stamp = Stamp { sec: r.i32()?, nanosec: r.u32()? };
    let _frame_id = r.string()?;
    Ok((stamp, r.string()?, r.bytes()?))
}

/// Writes the corners of the frame [`record_frame`] wrote at `t_drone_ns` and `t_camera_ns`.
pub fn record_corners(rec: &mut impl Sink, t_drone_ns: u64, t_camera_ns: u64, c: &Corners) -> Result<(), String> {
    // OpenCV's pixel (0, 0) is the centre of the top-left pixel, Foxglove's its corner.
    let points: heapless::Vec<[f64; 2], { crate::messages::MAX_CORNERS }> =
        c.points[..c.count as usize].iter().map(|p| [p[0] as f64 + 0.5, p[1] as f64 + 0.5]).collect();
    let color = if c.found != 0 { FOUND } else { PARTIAL };
    let msg = Message::ImageAnnotations { stamp: Stamp::from_ns(t_drone_ns), points: &points, color, size: DOT_PX };
    rec.publish(CORNERS, &msg, t_camera_ns)
}

/// The corners' colours (red, green, blue, alpha) and their dots' size in pixels.
const FOUND: [f64; 4] = [0.1, 0.9, 0.2, 1.0];
const PARTIAL: [f64; 4] = [1.0, 0.6, 0.0, 1.0];
const DOT_PX: f64 = 6.0;

/// Corners as [`record_corners`] wrote them: their stamp, whether they made a pose, and the
/// points in OpenCV's pixels.
pub fn read_corners(cdr: &[u8]) -> Result<(Stamp, bool, Vec<[f32; 2]>), String> {
    let mut r = cdr::Reader::new(cdr)?;
    let (circles, annotations) = (r.u32()?, r.u32()?);
    if circles != 0 || annotations != 1 {
        return Err(format!("{circles} circles and {annotations} point annotations, where posewatch writes 0 and 1"));
    }
    let stamp = Stamp { sec: r.i32()?, nanosec: r.u32()? };
    let _type = r.u8()?;
    let n = r.u32()? as usize;
    if n > crate::messages::MAX_CORNERS {
        return Err(format!("{n} corners, more than a board has ({})", crate::messages::MAX_CORNERS));
    }
    let mut points = Vec::with_capacity(n);
    for _ in 0..n {
        points.push([(r.f64()? - 0.5) as f32, (r.f64()? - 0.5) as f32]);
    }
    let color = r.f64s::<4>()?;
    // Per-point colours, the fill and the size are posewatch's own: read past, to the texts.
    for _ in 0..r.u32()? {
        r.f64s::<4>()?;
    }
    r.f64s::<5>()?;
    if r.u32()? != 0 {
        return Err("text annotations, where posewatch writes none".into());
    }
    Ok((stamp, color == FOUND, points))
}

/// Every topic above with a message of its type, for a live sink to advertise before the
/// first message: a client must see a topic to subscribe, and no frame is encoded for none.
pub fn every_topic() -> [(&'static str, Message<'static>); 8] {
    let stamp = Stamp::from_secs(0.0);
    let pose = Pose { position: [0.0; 3], orientation: [0.0, 0.0, 0.0, 1.0] };
    let (frame_id, vector) = ("launch", [0.0; 3]);
    [
        (CAMERA, Message::PoseWithCovariance { stamp, frame_id, pose, covariance: &[0.0; 36] }),
        (DRONE, Message::Pose { stamp, frame_id, pose }),
        (DEVIATION_POSITION, Message::Vector3 { stamp, frame_id, vector }),
        (DEVIATION_ORIENTATION, Message::Vector3 { stamp, frame_id, vector }),
        (TF, Message::Transforms { stamp, transforms: &[] }),
        (TF_STATIC, Message::Transforms { stamp, transforms: &[] }),
        (IMAGE, Message::CompressedImage { stamp, frame_id: "camera", format: "jpeg", data: &[] }),
        (CORNERS, Message::ImageAnnotations { stamp, points: &[], color: FOUND, size: DOT_PX }),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Corners written are read back as they were, found or not, half a pixel moved there
    /// and back; the decoder's own layout is the peer's to check (tests/flight.rs).
    #[test]
    fn corners_read_back_as_written() {
        let mut c = Corners::empty(bytemuck::Zeroable::zeroed());
        c.count = 3;
        c.points[..3].copy_from_slice(&[[0.0, 0.0], [321.125, 17.75], [639.5, 479.9]]);
        for found in [1, 0] {
            c.found = found;
            let mut kept = super::super::LastMessage::default();
            record_corners(&mut kept, 2_500_000_001, 7, &c).unwrap();
            let (stamp, was_found, points) = read_corners(&kept.0).unwrap();
            assert_eq!(
                (stamp, was_found, points.as_slice()),
                (Stamp { sec: 2, nanosec: 500_000_001 }, found == 1, &c.points[..3])
            );
            assert!(read_corners(&kept.0[..kept.0.len() - 1]).is_err());
        }
    }
}
