//! The message types that cross stage boundaries, all in one place. Each is a fixed-size
//! `#[repr(C)]` plain-old-data type (read in place from shared memory), except the frame,
//! which is a [`FrameMeta`] followed by the pixels.

use bytemuck::{Pod, Zeroable};

/// The largest board posewatch handles, in inner corners (a 20 × 20 board).
pub const MAX_CORNERS: usize = 400;
const NAME_BYTES: usize = 56;

/// Which frame a message is about: its index, its time in the source, and its name.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable, PartialEq)]
pub struct SourceTag {
    /// The frame's index in its source, from 0.
    pub index: u64,
    /// The frame's time in its source, in seconds: index / fps for images and synthetic
    /// frames, the stream position for a video, time since the first frame for a camera.
    pub t_s: f64,
    pub name_len: u32,
    pub _pad: u32,
    name: [u8; NAME_BYTES],
}

impl SourceTag {
    /// `name` is cut at NAME_BYTES on a character boundary; it is for people, not for lookup.
    pub fn new(index: u64, t_s: f64, name: &str) -> Self {
        let mut tag = SourceTag { index, t_s, name_len: 0, _pad: 0, name: [0; NAME_BYTES] };
        let mut n = name.len().min(NAME_BYTES);
        while !name.is_char_boundary(n) {
            n -= 1;
        }
        tag.name[..n].copy_from_slice(&name.as_bytes()[..n]);
        tag.name_len = n as u32;
        tag
    }

    /// A tag named by its index, as video and synthetic frames are; allocates nothing.
    pub fn numbered(index: u64, t_s: f64) -> Self {
        use core::fmt::Write;
        let mut name = heapless::String::<24>::new();
        let _ = write!(name, "{index}");
        SourceTag::new(index, t_s, &name)
    }

    pub fn name(&self) -> &str {
        std::str::from_utf8(&self.name[..(self.name_len as usize).min(NAME_BYTES)]).unwrap_or("?")
    }
}

/// The head of a frame message; `height * stride` bytes of pixels follow it.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
pub struct FrameMeta {
    pub tag: SourceTag,
    pub width: u32,
    pub height: u32,
    /// 1 (grey) or 3 (BGR, OpenCV's order).
    pub channels: u32,
    /// Bytes per row.
    pub stride: u32,
}

impl FrameMeta {
    pub fn pixel_bytes(&self) -> usize {
        self.height as usize * self.stride as usize
    }

    /// The size of a whole frame message with these pixels.
    pub fn message_bytes(&self) -> usize {
        std::mem::size_of::<FrameMeta>() + self.pixel_bytes()
    }
}

#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
pub struct Corners {
    pub tag: SourceTag,
    /// 1 if enough of the board was found for a pose: all of a chessboard, or enough corners
    /// of a ChArUco board. `points` then holds `count` corners and `ids` their lattice indices
    /// (row by row from the board's origin; 0, 1, 2, … for a whole chessboard).
    pub found: u32,
    pub count: u32,
    /// The size of the frame the corners were found in, pixels (0: not known): a camera file
    /// calibrated at another size does not describe them.
    pub image_width: u32,
    pub image_height: u32,
    pub points: [[f32; 2]; MAX_CORNERS],
    /// Each corner's standard deviation, pixels, from its refinement's fit (0: not known);
    /// the pose weighs the corners by it.
    pub sigma_px: [f32; MAX_CORNERS],
    pub ids: [u16; MAX_CORNERS],
}

impl Corners {
    pub fn empty(tag: SourceTag) -> Self {
        Corners {
            tag,
            found: 0,
            count: 0,
            image_width: 0,
            image_height: 0,
            points: [[0.0; 2]; MAX_CORNERS],
            sigma_px: [0.0; MAX_CORNERS],
            ids: [0; MAX_CORNERS],
        }
    }

    pub fn sigma_px(&self) -> &[f32] {
        &self.sigma_px[..(self.count as usize).min(MAX_CORNERS)]
    }

    pub fn points(&self) -> &[[f32; 2]] {
        &self.points[..(self.count as usize).min(MAX_CORNERS)]
    }

    pub fn ids(&self) -> &[u16] {
        &self.ids[..(self.count as usize).min(MAX_CORNERS)]
    }
}

#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable, PartialEq)]
pub struct Pose {
    pub tag: SourceTag,
    /// 1 if the board was found and a pose solved; the other fields are meaningful only then.
    pub found: u32,
    pub n_corners: u32,
    /// T_camera_board: the board's origin in camera coordinates (m), and its rotation.
    pub tvec: [f64; 3],
    pub rvec: [f64; 3],
    /// Roll, pitch, yaw in radians, R = Rz(yaw)·Ry(pitch)·Rx(roll).
    pub euler: [f64; 3],
    pub reproj_rms_px: f64,
    /// Covariance of the pose's error, translation (m, camera frame) then the board-frame
    /// perturbation (rad), row-major (see vision::solver::Solved::cov).
    pub cov: [f64; 36],
}

impl Pose {
    pub fn not_found(tag: SourceTag) -> Self {
        Pose {
            tag,
            found: 0,
            n_corners: 0,
            tvec: [0.0; 3],
            rvec: [0.0; 3],
            euler: [0.0; 3],
            reproj_rms_px: 0.0,
            cov: [0.0; 36],
        }
    }

    /// Standard deviations of the pose's error, m and rad (see `cov`).
    pub fn sigma(&self) -> [f64; 6] {
        std::array::from_fn(|k| self.cov[k * 7].max(0.0).sqrt())
    }
}

/// One MAVLink packet as it came off the link, with its host time.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
pub struct MavPacket {
    /// Host time, µs since the Unix epoch: the tlog's own for a replay, the receive time live.
    pub t_log_us: u64,
    pub len: u32,
    pub _pad: u32,
    pub bytes: [u8; mavlink::MAX_FRAME_SIZE],
}

impl MavPacket {
    pub fn new(t_log_us: u64, packet: &[u8]) -> Self {
        let mut p = MavPacket {
            t_log_us,
            len: packet.len().min(mavlink::MAX_FRAME_SIZE) as u32,
            _pad: 0,
            bytes: [0; mavlink::MAX_FRAME_SIZE],
        };
        p.bytes[..p.len as usize].copy_from_slice(&packet[..p.len as usize]);
        p
    }

    pub fn packet(&self) -> &[u8] {
        &self.bytes[..(self.len as usize).min(mavlink::MAX_FRAME_SIZE)]
    }
}

/// Which parts of a [`QuadPose`] a sample carries.
pub const FRESH_ATTITUDE: u32 = 1;
pub const FRESH_POSITION: u32 = 2;

/// The drone's own pose estimate, merged from the messages that carry its parts: attitude
/// (ATTITUDE or ATTITUDE_QUATERNION) and position (LOCAL_POSITION_NED, or GLOBAL_POSITION_INT
/// turned into north-east-down around the first fix). A sample is sent for every message
/// with a part; it says which part is new and how old the other is.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable, PartialEq)]
pub struct QuadPose {
    /// Host time of the message that made this sample, µs since the Unix epoch.
    pub t_log_us: u64,
    /// The vehicle's clock at that message.
    pub time_boot_ms: u32,
    /// FRESH_ATTITUDE and/or FRESH_POSITION: the parts this message brought.
    pub fresh: u32,
    /// Roll, pitch, yaw (rad) of body FRD against NED.
    pub rpy: [f64; 3],
    /// Position north, east, down (m) from the EKF origin or the first fix.
    pub ned: [f64; 3],
    /// Vehicle milliseconds since each part was last measured (-1: never seen yet).
    pub attitude_age_ms: f64,
    pub position_age_ms: f64,
    /// The σ the drone claims for its own estimate, from the last ODOMETRY or
    /// LOCAL_POSITION_NED_COV it sent: north, east, down (m), roll, pitch, yaw (rad); NaN
    /// where it has claimed none.
    pub claimed_sigma: [f64; 6],
    /// 1 if `ned` comes from GLOBAL_POSITION_INT (no LOCAL_POSITION_NED seen).
    pub position_from_gps: u32,
    pub _pad: u32,
}

/// A camera pose with the error model's band: the expected error size per dimension (x, y,
/// z in m in the camera frame; roll, pitch, yaw in deg of T_camera_board), as half-widths.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable, PartialEq)]
pub struct Banded {
    pub pose: Pose,
    /// The band's half-widths, `band_sigma` × `sigma`.
    pub band: [f64; 6],
    /// The predicted σ of the camera's error.
    pub sigma: [f64; 6],
    /// 1 if the pose lies inside the model's training range; 1 in `extrapolated` if it lies
    /// outside, its band then the model's extrapolation. Both 0: no band (no pose found).
    pub in_range: u32,
    pub extrapolated: u32,
}

/// The drone's deviation from the camera so far, per dimension (x, y, z in m; roll, pitch,
/// yaw in deg; launch frame), and the offsets it rests on.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable, PartialEq)]
pub struct DeviationStats {
    /// Camera time of the latest sample, s.
    pub t_s: f64,
    pub samples: u64,
    pub mean: [f64; 6],
    pub std: [f64; 6],
    pub inside_band: [f64; 6],
    /// T_launch_camera as x, y, z (m), roll, pitch, yaw (deg), and the clock offset (s).
    pub offset: [f64; 6],
    pub time_offset_s: f64,
    /// The verdict so far ([`crate::flight::verdict`]): the drone's own σ, its 95 % interval,
    /// the camera's σ, and which is more accurate (+1 the camera, −1 the drone, 0 undecided).
    pub drone_sigma: [f64; 6],
    pub drone_sigma_ci95: [[f64; 2]; 6],
    pub camera_sigma: [f64; 6],
    pub more_accurate: [i32; 6],
    /// 1 in the message sent at the end: every figure from the final offsets, as NAME.json has them.
    pub concluded: u32,
    /// 1 while the offsets are provisional: early in the flight, or with a clock the flight
    /// does not pin down.
    pub provisional: u32,
}

/// One compared camera pose: the drone's estimate and the camera-derived body pose at its
/// time, their difference, and the camera's σ carried into the launch frame (x, y, z in m;
/// roll, pitch, yaw in deg), under the offsets of the moment it was compared.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable, PartialEq)]
pub struct DeviationSample {
    /// The camera's time plus the clock offset: the drone's clock, s.
    pub t_drone_s: f64,
    /// The frame's time on the camera's clock, s: `t_drone_s` less the offset of the moment.
    pub t_camera_s: f64,
    pub drone: [f64; 6],
    pub camera: [f64; 6],
    pub deviation: [f64; 6],
    pub sigma: [f64; 6],
    /// The band's half-widths, in the same frame and units.
    pub band: [f64; 6],
    /// 1 if the camera's pose lies inside the error model's training range; 1 in
    /// `extrapolated` if outside it, its band the model's extrapolation.
    pub in_range: u32,
    pub extrapolated: u32,
    /// The estimate of the offsets this sample was compared under (1, 2, …): a pose sent
    /// again under a later estimate replaces its earlier sample, and one sent with neither
    /// `in_range` nor `extrapolated` withdraws it (it has no telemetry under the later
    /// offsets); `concluded`: the final estimate's, sent for every pose as the run ends.
    pub revision: u32,
    pub concluded: u32,
}
