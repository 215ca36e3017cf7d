//! The drone's own pose estimate from the MAVLink messages that carry its parts, merged into
//! one [`QuadPose`] stream (DESIGN.md: ATTITUDE is body FRD against NED, radians;
//! LOCAL_POSITION_NED is north-east-down from the EKF origin).

use mavlink::ardupilotmega::MavMessage;
use nalgebra::{Quaternion, UnitQuaternion};

use crate::maths::geometry::euler_from_matrix;
use crate::messages::{QuadPose, FRESH_ATTITUDE, FRESH_POSITION};

/// Mean Earth radius (m), for north-east offsets around the first fix: over the few hundred
/// metres of a flight test the flat-Earth error is below a millimetre per metre.
const EARTH_RADIUS_M: f64 = 6_371_000.0;

/// A part of the drone's pose as an onboard log (DataFlash, ULog) records it, by itself.
#[derive(Debug, Clone, Copy)]
pub enum PosePart {
    /// Roll, pitch, yaw in radians.
    Attitude([f64; 3]),
    /// North, east, down (m) from the EKF's origin.
    Local([f64; 3]),
    /// Latitude, longitude (degrees), altitude (m).
    Fix([f64; 3]),
}

#[derive(Debug, Default)]
pub struct Merger {
    attitude: Option<(u32, [f64; 3])>,
    position: Option<(u32, [f64; 3])>,
    /// Whether LOCAL_POSITION_NED has been seen: then GLOBAL_POSITION_INT is not used.
    local_seen: bool,
    /// The first GPS fix: latitude, longitude (rad), altitude (m).
    origin: Option<[f64; 3]>,
}

impl Merger {
    /// The sample a message makes, if it carries a pose part.
    pub fn update(&mut self, t_log_us: u64, msg: &MavMessage) -> Option<QuadPose> {
        match msg {
            MavMessage::ATTITUDE(m) => Some(self.attitude(t_log_us, m.time_boot_ms, [m.roll as f64, m.pitch as f64, m.yaw as f64])),
            MavMessage::ATTITUDE_QUATERNION(m) => {
                let q = UnitQuaternion::from_quaternion(Quaternion::new(m.q1 as f64, m.q2 as f64, m.q3 as f64, m.q4 as f64));
                Some(self.attitude(t_log_us, m.time_boot_ms, euler_from_matrix(q.to_rotation_matrix().matrix())))
            }
            MavMessage::LOCAL_POSITION_NED(m) => Some(self.local(t_log_us, m.time_boot_ms, [m.x as f64, m.y as f64, m.z as f64])),
            MavMessage::GLOBAL_POSITION_INT(m) => self.global(t_log_us, m.time_boot_ms, m.lat as f64 * 1e-7, m.lon as f64 * 1e-7, m.alt as f64 * 1e-3),
            _ => None,
        }
    }

    /// The sample an onboard log's part makes, at the vehicle's `t` ms (such a log has no
    /// host time: `t_log_us` is 0).
    pub fn part(&mut self, t: u32, part: PosePart) -> Option<QuadPose> {
        match part {
            PosePart::Attitude(rpy) => Some(self.attitude(0, t, rpy)),
            PosePart::Local(ned) => Some(self.local(0, t, ned)),
            PosePart::Fix(f) => self.global(0, t, f[0], f[1], f[2]),
        }
    }

    /// An attitude (rad), at the vehicle's `t` ms.
    pub fn attitude(&mut self, t_log_us: u64, t: u32, rpy: [f64; 3]) -> QuadPose {
        self.attitude = Some((t, rpy));
        self.sample(t_log_us, t, FRESH_ATTITUDE)
    }

    /// A position north-east-down (m) from the EKF origin.
    pub fn local(&mut self, t_log_us: u64, t: u32, ned: [f64; 3]) -> QuadPose {
        self.local_seen = true;
        self.position = Some((t, ned));
        self.sample(t_log_us, t, FRESH_POSITION)
    }

    /// A GPS fix (degrees, metres), used only while no local position has been seen.
    pub fn global(&mut self, t_log_us: u64, t: u32, lat_deg: f64, lon_deg: f64, alt_m: f64) -> Option<QuadPose> {
        if self.local_seen {
            return None;
        }
        let here = [lat_deg.to_radians(), lon_deg.to_radians(), alt_m];
        let o = *self.origin.get_or_insert(here);
        let ned = [(here[0] - o[0]) * EARTH_RADIUS_M, (here[1] - o[1]) * EARTH_RADIUS_M * o[0].cos(), -(here[2] - o[2])];
        self.position = Some((t, ned));
        Some(self.sample(t_log_us, t, FRESH_POSITION))
    }

    fn sample(&self, t_log_us: u64, t: u32, fresh: u32) -> QuadPose {
        let age = |part: Option<(u32, [f64; 3])>| part.map_or(-1.0, |(at, _)| t.wrapping_sub(at) as i32 as f64);
        QuadPose {
            t_log_us,
            time_boot_ms: t,
            fresh,
            rpy: self.attitude.map_or([0.0; 3], |a| a.1),
            ned: self.position.map_or([0.0; 3], |p| p.1),
            attitude_age_ms: age(self.attitude),
            position_age_ms: age(self.position),
            position_from_gps: (!self.local_seen && self.position.is_some()) as u32,
            _pad: 0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::ardupilotmega::{ATTITUDE_DATA, GLOBAL_POSITION_INT_DATA, LOCAL_POSITION_NED_DATA};

    #[test]
    fn parts_merge_with_their_ages_and_gps_becomes_local_ned() {
        let mut m = Merger::default();
        let att = MavMessage::ATTITUDE(ATTITUDE_DATA { time_boot_ms: 1000, roll: 0.1, pitch: -0.2, yaw: 1.5, ..Default::default() });
        let s = m.update(1, &att).unwrap();
        assert_eq!((s.fresh, s.attitude_age_ms, s.position_age_ms), (FRESH_ATTITUDE, 0.0, -1.0));
        // 1e-5° of latitude north is 1.112 m; of longitude at 60° N, half that east.
        let fix = |t, lat: i32, lon: i32, alt| MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA { time_boot_ms: t, lat, lon, alt, ..Default::default() });
        m.update(2, &fix(1100, 600_000_000, 100_000_000, 50_000));
        let s = m.update(3, &fix(1200, 600_000_100, 100_000_100, 49_000)).unwrap();
        assert_eq!((s.fresh, s.attitude_age_ms, s.position_from_gps), (FRESH_POSITION, 200.0, 1));
        assert!((s.ned[0] - 1.11195).abs() < 1e-4 && (s.ned[1] - 0.55597).abs() < 1e-4 && (s.ned[2] - 1.0).abs() < 1e-9, "{:?}", s.ned);
        assert!((s.rpy[2] - 1.5).abs() < 1e-7);
        // Once the EKF's local position arrives, it is the position.
        let local = MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA { time_boot_ms: 1300, x: 3.0, y: 4.0, z: -2.0, ..Default::default() });
        let s = m.update(4, &local).unwrap();
        assert_eq!((s.ned, s.position_from_gps), ([3.0, 4.0, -2.0], 0));
        assert!(m.update(5, &fix(1400, 600_001_000, 100_000_000, 40_000)).is_none());
    }

    #[test]
    fn attitude_quaternion_gives_the_same_angles_as_attitude() {
        use mavlink::ardupilotmega::ATTITUDE_QUATERNION_DATA;
        let (roll, pitch, yaw) = (0.3f64, -0.2f64, 2.5f64);
        let q = UnitQuaternion::from_euler_angles(roll, pitch, yaw);
        let msg = MavMessage::ATTITUDE_QUATERNION(ATTITUDE_QUATERNION_DATA { time_boot_ms: 10, q1: q.w as f32, q2: q.i as f32, q3: q.j as f32, q4: q.k as f32, ..Default::default() });
        let s = Merger::default().update(1, &msg).unwrap();
        for (got, want) in s.rpy.iter().zip([roll, pitch, yaw]) {
            assert!((got - want).abs() < 1e-6, "{:?}", s.rpy);
        }
    }
}
