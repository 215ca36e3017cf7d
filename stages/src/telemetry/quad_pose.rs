//! The drone's own pose estimate from the MAVLink messages that carry its parts, merged into
//! one [`QuadPose`] stream (docs/method.md: ATTITUDE is body FRD against NED, radians;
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
    /// The σ the drone claims of its estimate from now on: north, east, down (m), roll,
    /// pitch, yaw (rad); NaN where this part claims nothing.
    Claim([f64; 6]),
}

/// Why a pose part was left out. Each is counted by the telemetry stage; none reaches compare.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rejected {
    /// A NaN or an infinity, or a quaternion far from unit length (one of zeros normalises to
    /// NaN).
    NotFinite,
    /// Finite but impossible: an angle beyond a whole turn, a position over 100 km from the
    /// EKF's origin, a latitude beyond ±90°.
    OutOfRange,
    /// A GPS position of exactly 0°, 0°: what an autopilot sends before its first fix.
    NoFix,
    /// A `time_boot_ms` that jumps from the vehicle's clock so far and is not confirmed by the
    /// next message (one corrupted packet, not a reboot).
    TimeJump,
}

impl Rejected {
    pub const ALL: [Rejected; 4] = [Rejected::NotFinite, Rejected::OutOfRange, Rejected::NoFix, Rejected::TimeJump];

    /// Its place in [`Rejected::ALL`], where a count of it is kept.
    pub fn slot(self) -> usize {
        self as usize
    }

    /// What it is, in a summary's words.
    pub fn words(self) -> &'static str {
        match self {
            Rejected::NotFinite => "not finite (NaN, or a quaternion far from unit length)",
            Rejected::OutOfRange => "out of range",
            Rejected::NoFix => "GPS positions before a fix (0°, 0°)",
            Rejected::TimeJump => "with a time_boot_ms that jumped",
        }
    }

    /// Its name among the stage's counters.
    pub fn counter(self) -> &'static str {
        match self {
            Rejected::NotFinite => "rejected_not_finite",
            Rejected::OutOfRange => "rejected_out_of_range",
            Rejected::NoFix => "rejected_no_fix",
            Rejected::TimeJump => "rejected_time_jump",
        }
    }
}

/// Where the variances of north, east, down, roll, pitch and yaw sit in ODOMETRY's
/// `pose_covariance` (the upper triangle of x, y, z, roll, pitch, yaw, row by row) and in
/// LOCAL_POSITION_NED_COV's `covariance` (x, y, z, then velocities and accelerations: no
/// attitude).
const ODOMETRY_VARIANCES: [Option<usize>; 6] = {
    let d = POSE_COVARIANCE_DIAGONAL;
    [Some(d[0]), Some(d[1]), Some(d[2]), Some(d[3]), Some(d[4]), Some(d[5])]
};
/// The variances' places in a pose covariance's upper triangle (x, y, z, roll, pitch, yaw,
/// row by row), as MAVLink's ODOMETRY and PX4's older vehicle_odometry store it.
pub const POSE_COVARIANCE_DIAGONAL: [usize; 6] = [0, 6, 11, 15, 18, 20];
const LOCAL_COV_VARIANCES: [Option<usize>; 6] = [Some(0), Some(9), Some(17), None, None, None];

/// How far a part's time may step from the last one taken, ms, before the next must confirm
/// it: forward over a link's dropout of up to 10 s, back over parts that arrive out of order.
const MAX_STEP_FORWARD_MS: i32 = 10_000;
const MAX_STEP_BACK_MS: i32 = 2_000;
/// The farthest from the EKF's origin a local position may be, metres.
const MAX_LOCAL_M: f64 = 100_000.0;
/// How far from unit length a quaternion may be: a float's rounding, with room to spare.
const MAX_QUATERNION_NORM_ERROR: f64 = 0.05;

#[derive(Debug, Default)]
pub struct Merger {
    attitude: Option<(u32, [f64; 3])>,
    position: Option<(u32, [f64; 3])>,
    /// Whether LOCAL_POSITION_NED has been seen: then GLOBAL_POSITION_INT is not used.
    local_seen: bool,
    /// The σ the drone last claimed (m; rad), each dimension None until claimed.
    claimed: [Option<f64>; 6],
    /// Whether the estimator has claimed a position σ (ODOMETRY, LOCAL_POSITION_NED_COV):
    /// then the GPS receiver's accuracy, a claim of the raw fix and not of the estimate, is not used.
    estimator_claimed: bool,
    /// The first GPS fix: latitude, longitude (rad), altitude (m).
    origin: Option<[f64; 3]>,
    /// The vehicle's time of the last part taken, and a jump from it that waits for the next
    /// part to confirm it.
    last_t: Option<u32>,
    jumped_to: Option<u32>,
}

impl Merger {
    /// Whether `msg` is one of the messages that carry a part of the pose.
    pub fn carries_pose(msg: &MavMessage) -> bool {
        matches!(
            msg,
            MavMessage::ATTITUDE(_)
                | MavMessage::ATTITUDE_QUATERNION(_)
                | MavMessage::LOCAL_POSITION_NED(_)
                | MavMessage::GLOBAL_POSITION_INT(_)
        )
    }

    /// The sample a message makes, if it carries a pose part; a part whose values cannot be
    /// true is left out and says why.
    pub fn update(&mut self, t_log_us: u64, msg: &MavMessage) -> Result<Option<QuadPose>, Rejected> {
        let (t, part) = match msg {
            MavMessage::ATTITUDE(m) => {
                (m.time_boot_ms, PosePart::Attitude([m.roll as f64, m.pitch as f64, m.yaw as f64]))
            }
            MavMessage::ATTITUDE_QUATERNION(m) => {
                let q = Quaternion::new(m.q1 as f64, m.q2 as f64, m.q3 as f64, m.q4 as f64);
                if !((q.norm() - 1.0).abs() <= MAX_QUATERNION_NORM_ERROR) {
                    return Err(Rejected::NotFinite);
                }
                (
                    m.time_boot_ms,
                    PosePart::Attitude(euler_from_matrix(
                        UnitQuaternion::from_quaternion(q).to_rotation_matrix().matrix(),
                    )),
                )
            }
            MavMessage::LOCAL_POSITION_NED(m) => {
                (m.time_boot_ms, PosePart::Local([m.x as f64, m.y as f64, m.z as f64]))
            }
            MavMessage::GLOBAL_POSITION_INT(m) => {
                (m.time_boot_ms, PosePart::Fix([m.lat as f64 * 1e-7, m.lon as f64 * 1e-7, m.alt as f64 * 1e-3]))
            }
            _ => {
                match claim_of(msg) {
                    Some(Claimed { sigma, by: Claimant::Estimator, .. }) => {
                        self.estimator_claimed |= sigma[..3].iter().any(|s| s.is_finite());
                        self.claim(sigma);
                    }
                    Some(Claimed { sigma, by: Claimant::Receiver, .. }) if !self.estimator_claimed => self.claim(sigma),
                    _ => {}
                }
                return Ok(None);
            }
        };
        self.take(t_log_us, t, part)
    }

    /// The sample an onboard log's part makes, at the vehicle's `t` ms (such a log has no
    /// host time: `t_log_us` is 0).
    pub fn part(&mut self, t: u32, part: PosePart) -> Result<Option<QuadPose>, Rejected> {
        self.take(0, t, part)
    }

    fn take(&mut self, t_log_us: u64, t: u32, part: PosePart) -> Result<Option<QuadPose>, Rejected> {
        check(&part)?;
        self.check_time(t)?;
        Ok(match part {
            PosePart::Attitude(rpy) => Some(self.attitude(t_log_us, t, rpy)),
            PosePart::Local(ned) => Some(self.local(t_log_us, t, ned)),
            PosePart::Fix(f) => self.global(t_log_us, t, f[0], f[1], f[2]),
            PosePart::Claim(sigma) => {
                self.claim(sigma);
                None
            }
        })
    }

    /// A part's time must follow the vehicle's clock so far. A jump is taken only when the
    /// next part agrees with it: an autopilot that rebooted, or a link back after a long
    /// dropout, costs one part; one packet with a wild time costs only itself.
    fn check_time(&mut self, t: u32) -> Result<(), Rejected> {
        let near = |from: u32| (-MAX_STEP_BACK_MS..=MAX_STEP_FORWARD_MS).contains(&(t.wrapping_sub(from) as i32));
        match self.last_t {
            Some(last) if !near(last) => {
                if self.jumped_to.is_some_and(near) {
                    self.jumped_to = None;
                    self.last_t = Some(t);
                    return Ok(());
                }
                self.jumped_to = Some(t);
                Err(Rejected::TimeJump)
            }
            _ => {
                self.jumped_to = None;
                self.last_t =
                    Some(self.last_t.map_or(t, |last| if (t.wrapping_sub(last) as i32) > 0 { t } else { last }));
                Ok(())
            }
        }
    }

    /// An attitude (rad), at the vehicle's `t` ms.
    fn attitude(&mut self, t_log_us: u64, t: u32, rpy: [f64; 3]) -> QuadPose {
        self.attitude = Some((t, rpy));
        self.sample(t_log_us, t, FRESH_ATTITUDE)
    }

    /// A position north-east-down (m) from the EKF origin.
    fn local(&mut self, t_log_us: u64, t: u32, ned: [f64; 3]) -> QuadPose {
        self.local_seen = true;
        self.position = Some((t, ned));
        self.sample(t_log_us, t, FRESH_POSITION)
    }

    /// A GPS fix (degrees, metres), used only while no local position has been seen.
    fn global(&mut self, t_log_us: u64, t: u32, lat_deg: f64, lon_deg: f64, alt_m: f64) -> Option<QuadPose> {
        if self.local_seen {
            return None;
        }
        let here = [lat_deg.to_radians(), lon_deg.to_radians(), alt_m];
        let o = *self.origin.get_or_insert(here);
        let ned =
            [(here[0] - o[0]) * EARTH_RADIUS_M, (here[1] - o[1]) * EARTH_RADIUS_M * o[0].cos(), -(here[2] - o[2])];
        self.position = Some((t, ned));
        Some(self.sample(t_log_us, t, FRESH_POSITION))
    }

    /// A claim of the drone's own uncertainty (σ, NaN where it claims nothing): each
    /// dimension it claims stands from now on; the others keep the last claim.
    fn claim(&mut self, sigma: [f64; 6]) {
        for (claimed, s) in self.claimed.iter_mut().zip(sigma) {
            if s.is_finite() && s >= 0.0 {
                *claimed = Some(s);
            }
        }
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
            claimed_sigma: self.claimed.map(|c| c.unwrap_or(f64::NAN)),
            position_from_gps: (!self.local_seen && self.position.is_some()) as u32,
            _pad: 0,
        }
    }
}

/// Who claims an uncertainty: the estimator of the pose, or the GPS receiver of its raw fix.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Claimant {
    Estimator,
    Receiver,
}

/// What a message claims of the drone's uncertainty: σ of north, east, down (m), roll,
/// pitch, yaw (rad), NaN where it claims nothing; at the vehicle's ms.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Claimed {
    pub time_boot_ms: u32,
    pub sigma: [f64; 6],
    pub by: Claimant,
}

/// The claim of ODOMETRY, LOCAL_POSITION_NED_COV or GPS_RAW_INT, if it claims anything.
pub fn claim_of(msg: &MavMessage) -> Option<Claimed> {
    let ms = |us: u64| (us / 1000) as u32;
    let (time_boot_ms, sigma, by) = match msg {
        MavMessage::ODOMETRY(m) => {
            (ms(m.time_usec), claimed(&m.pose_covariance, &ODOMETRY_VARIANCES), Claimant::Estimator)
        }
        MavMessage::LOCAL_POSITION_NED_COV(m) => {
            (ms(m.time_usec), claimed(&m.covariance, &LOCAL_COV_VARIANCES), Claimant::Estimator)
        }
        MavMessage::GPS_RAW_INT(m) => (ms(m.time_usec), gps_claimed(m.h_acc, m.v_acc), Claimant::Receiver),
        _ => return None,
    };
    sigma.iter().any(|s| s.is_finite()).then_some(Claimed { time_boot_ms, sigma, by })
}

/// The σ a MAVLink covariance claims: the square roots of the variances at `at` (the index
/// of each of north, east, down, roll, pitch, yaw; None where the message has none). A
/// covariance whose first element is NaN is unknown (MAVLink's convention), and a variance
/// that is negative or not finite claims nothing.
fn claimed(covariance: &[f32], at: &[Option<usize>; 6]) -> [f64; 6] {
    if covariance.first().is_none_or(|c| c.is_nan()) {
        return [f64::NAN; 6];
    }
    at.map(|i| {
        let v = i.and_then(|i| covariance.get(i)).map_or(f64::NAN, |&v| v as f64);
        if v.is_finite() && v >= 0.0 {
            v.sqrt()
        } else {
            f64::NAN
        }
    })
}

/// The claim of a horizontal σ (m) as PX4's eph and GPS_RAW_INT's h_acc give it,
/// √(σ_n² + σ_e²), and a down σ: north and east each claim horizontal/√2 (exact when the two
/// are equal; neither keeps the split); no attitude.
pub fn horizontal_claim(horizontal_m: f64, down_m: f64) -> [f64; 6] {
    let h = horizontal_m / std::f64::consts::SQRT_2;
    [h, h, down_m, f64::NAN, f64::NAN, f64::NAN]
}

/// The σ GPS_RAW_INT's accuracies claim (mm, 0 for unknown).
fn gps_claimed(h_acc_mm: u32, v_acc_mm: u32) -> [f64; 6] {
    let m = |mm: u32| if mm == 0 { f64::NAN } else { mm as f64 * 1e-3 };
    horizontal_claim(m(h_acc_mm), m(v_acc_mm))
}

/// Whether a part's values can be true (a little beyond each range, for rounding).
fn check(part: &PosePart) -> Result<(), Rejected> {
    use std::f64::consts::TAU;
    let values = match part {
        PosePart::Attitude(v) | PosePart::Local(v) | PosePart::Fix(v) => v,
        // A σ claimed is NaN (nothing claimed) or zero or more.
        PosePart::Claim(s) if s.iter().all(|v| v.is_nan() || (v.is_finite() && *v >= 0.0)) => return Ok(()),
        PosePart::Claim(_) => return Err(Rejected::OutOfRange),
    };
    if !values.iter().all(|v| v.is_finite()) {
        return Err(Rejected::NotFinite);
    }
    let slack = 1e-3;
    let fine = match part {
        // Angles come wrapped in more than one way: yaw as −π…π or 0…2π, and a real
        // ArduCopter log that flipped has rolls of −181° (tests/telemetry.rs). So an angle is
        // only impossible beyond a whole turn either way: garbage, not a representation.
        PosePart::Attitude(rpy) => rpy.iter().all(|a| a.abs() <= TAU + slack),
        PosePart::Local(ned) => ned.iter().all(|v| v.abs() <= MAX_LOCAL_M),
        PosePart::Claim(_) => true,
        PosePart::Fix([lat, lon, alt]) => {
            if *lat == 0.0 && *lon == 0.0 {
                return Err(Rejected::NoFix);
            }
            lat.abs() <= 90.0 && lon.abs() <= 180.0 && (-1_000.0..=50_000.0).contains(alt)
        }
    };
    if fine {
        Ok(())
    } else {
        Err(Rejected::OutOfRange)
    }
}

#[cfg(test)]
mod tests {
    /// A kind's slot is its place in ALL, so each count sits under its own name.
    #[test]
    fn each_kind_counts_in_its_own_slot() {
        for (i, r) in super::Rejected::ALL.iter().enumerate() {
            assert_eq!(r.slot(), i, "{r:?}");
        }
        for (i, d) in crate::telemetry::signing::Dropped::ALL.iter().enumerate() {
            assert_eq!(d.slot(), i, "{d:?}");
        }
    }

    use super::*;
    use mavlink::ardupilotmega::{ATTITUDE_DATA, GLOBAL_POSITION_INT_DATA, GPS_RAW_INT_DATA, LOCAL_POSITION_NED_DATA};

    #[test]
    fn parts_merge_with_their_ages_and_gps_becomes_local_ned() {
        let mut m = Merger::default();
        let att = MavMessage::ATTITUDE(ATTITUDE_DATA {
            time_boot_ms: 1000,
            roll: 0.1,
            pitch: -0.2,
            yaw: 1.5,
            ..Default::default()
        });
        let s = m.update(1, &att).unwrap().unwrap();
        assert_eq!((s.fresh, s.attitude_age_ms, s.position_age_ms), (FRESH_ATTITUDE, 0.0, -1.0));
        // 1e-5° of latitude north is 1.112 m; of longitude at 60° N, half that east.
        let fix = |t, lat: i32, lon: i32, alt| {
            MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
                time_boot_ms: t,
                lat,
                lon,
                alt,
                ..Default::default()
            })
        };
        m.update(2, &fix(1100, 600_000_000, 100_000_000, 50_000)).unwrap();
        let s = m.update(3, &fix(1200, 600_000_100, 100_000_100, 49_000)).unwrap().unwrap();
        assert_eq!((s.fresh, s.attitude_age_ms, s.position_from_gps), (FRESH_POSITION, 200.0, 1));
        assert!(
            (s.ned[0] - 1.11195).abs() < 1e-4 && (s.ned[1] - 0.55597).abs() < 1e-4 && (s.ned[2] - 1.0).abs() < 1e-9,
            "{:?}",
            s.ned
        );
        assert!((s.rpy[2] - 1.5).abs() < 1e-7);
        // Once the EKF's local position arrives, it is the position.
        let local = MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
            time_boot_ms: 1300,
            x: 3.0,
            y: 4.0,
            z: -2.0,
            ..Default::default()
        });
        let s = m.update(4, &local).unwrap().unwrap();
        assert_eq!((s.ned, s.position_from_gps), ([3.0, 4.0, -2.0], 0));
        assert_eq!(m.update(5, &fix(1400, 600_001_000, 100_000_000, 40_000)), Ok(None));
    }

    #[test]
    fn attitude_quaternion_gives_the_same_angles_as_attitude() {
        use mavlink::ardupilotmega::ATTITUDE_QUATERNION_DATA;
        let (roll, pitch, yaw) = (0.3f64, -0.2f64, 2.5f64);
        let q = UnitQuaternion::from_euler_angles(roll, pitch, yaw);
        let msg = MavMessage::ATTITUDE_QUATERNION(ATTITUDE_QUATERNION_DATA {
            time_boot_ms: 10,
            q1: q.w as f32,
            q2: q.i as f32,
            q3: q.j as f32,
            q4: q.k as f32,
            ..Default::default()
        });
        let s = Merger::default().update(1, &msg).unwrap().unwrap();
        for (got, want) in s.rpy.iter().zip([roll, pitch, yaw]) {
            assert!((got - want).abs() < 1e-6, "{:?}", s.rpy);
        }
    }

    /// Values no vehicle can have, each told by hand: a NaN roll, a quaternion of zeros
    /// (which would normalise to NaN), a pitch of 400°, a position 1000 km out, a fix at
    /// 0°, 0°, a latitude of 91°. Each is refused by kind, and the merged pose is untouched.
    #[test]
    fn impossible_values_are_refused_by_kind() {
        use mavlink::ardupilotmega::ATTITUDE_QUATERNION_DATA;
        let mut m = Merger::default();
        let att = |t, roll: f32, pitch: f32| {
            MavMessage::ATTITUDE(ATTITUDE_DATA { time_boot_ms: t, roll, pitch, yaw: 0.5, ..Default::default() })
        };
        let good = m.update(1, &att(1000, 0.1, 0.2)).unwrap().unwrap();
        assert_eq!(m.update(2, &att(1010, f32::NAN, 0.2)), Err(Rejected::NotFinite));
        assert_eq!(m.update(2, &att(1010, 0.1, f32::INFINITY)), Err(Rejected::NotFinite));
        let zeros =
            MavMessage::ATTITUDE_QUATERNION(ATTITUDE_QUATERNION_DATA { time_boot_ms: 1020, ..Default::default() });
        assert_eq!(m.update(3, &zeros), Err(Rejected::NotFinite));
        assert_eq!(m.update(4, &att(1030, 0.1, 7.0)), Err(Rejected::OutOfRange));
        let local =
            |x| MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA { time_boot_ms: 1040, x, ..Default::default() });
        assert_eq!(m.update(5, &local(1.0e6)), Err(Rejected::OutOfRange));
        let fix = |lat, lon| {
            MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
                time_boot_ms: 1050,
                lat,
                lon,
                alt: 10_000,
                ..Default::default()
            })
        };
        assert_eq!(m.update(6, &fix(0, 0)), Err(Rejected::NoFix));
        assert_eq!(m.update(7, &fix(910_000_000, 0)), Err(Rejected::OutOfRange));
        let next = m.update(8, &att(1060, 0.1, 0.2)).unwrap().unwrap();
        assert_eq!((next.rpy, next.position_age_ms), (good.rpy, -1.0), "nothing refused entered the pose");
        assert!(m.update(9, &att(1070, -3.16, 0.2)).is_ok(), "a roll of −181°, as a flipped ArduCopter logs it");
    }

    /// One packet with a wild time is left out and the clock goes on; a jump that the next
    /// message confirms (the autopilot rebooted) is taken, at the cost of one message.
    #[test]
    fn a_time_jump_counts_only_when_the_next_message_agrees() {
        let mut m = Merger::default();
        let att = |t| MavMessage::ATTITUDE(ATTITUDE_DATA { time_boot_ms: t, roll: 0.1, ..Default::default() });
        for t in [5_000, 5_020, 5_010, 5_040] {
            assert!(m.update(0, &att(t)).is_ok(), "{t}: out of order by a little is fine");
        }
        assert_eq!(m.update(0, &att(4_000_000_000)), Err(Rejected::TimeJump));
        assert_eq!(m.update(0, &att(5_060)).unwrap().unwrap().time_boot_ms, 5_060);
        assert_eq!(
            m.update(0, &att(5_080 + 10_001)),
            Err(Rejected::TimeJump),
            "a dropout over 10 s waits for a second message"
        );
        assert!(m.update(0, &att(5_080 + 10_021)).is_ok());
        // A reboot: the clock starts again near 0.
        assert_eq!(m.update(0, &att(30)), Err(Rejected::TimeJump));
        assert_eq!(m.update(0, &att(50)).unwrap().unwrap().time_boot_ms, 50);
        assert!(m.update(0, &att(70)).is_ok());
    }

    /// ODOMETRY's pose covariance and LOCAL_POSITION_NED_COV's covariance become the σ the
    /// next samples carry, from their diagonals (by hand: variance 0.04 m² is σ 0.2 m); a
    /// covariance marked unknown (NaN first) and a negative variance leave the last claim.
    #[test]
    fn claimed_covariances_ride_on_the_next_samples() {
        use mavlink::ardupilotmega::{LOCAL_POSITION_NED_COV_DATA, ODOMETRY_DATA};
        let mut m = Merger::default();
        let att = |t| MavMessage::ATTITUDE(ATTITUDE_DATA { time_boot_ms: t, ..Default::default() });
        assert!(m.update(0, &att(10)).unwrap().unwrap().claimed_sigma.iter().all(|s| s.is_nan()));
        let mut pose_covariance = [0f32; 21];
        for (i, v) in [(0, 0.04), (6, 0.09), (11, 0.16), (15, 1e-4), (18, 4e-4), (20, 9e-4), (1, 7.0)] {
            pose_covariance[i] = v;
        }
        let odometry = MavMessage::ODOMETRY(ODOMETRY_DATA { pose_covariance, ..Default::default() });
        assert_eq!(m.update(0, &odometry), Ok(None));
        let s = m.update(0, &att(20)).unwrap().unwrap().claimed_sigma;
        for (got, want) in s.iter().zip([0.2, 0.3, 0.4, 0.01, 0.02, 0.03]) {
            assert!((got - want).abs() < 1e-6, "{s:?}");
        }
        let mut covariance = [0f32; 45];
        covariance[0] = f32::NAN;
        let unknown =
            MavMessage::LOCAL_POSITION_NED_COV(LOCAL_POSITION_NED_COV_DATA { covariance, ..Default::default() });
        assert_eq!(m.update(0, &unknown), Ok(None));
        assert_eq!(m.update(0, &att(30)).unwrap().unwrap().claimed_sigma, s);
        let (mut covariance, x, y, z) = ([0f32; 45], 0, 9, 17);
        (covariance[x], covariance[y], covariance[z]) = (0.25, -1.0, 1.0);
        let local =
            MavMessage::LOCAL_POSITION_NED_COV(LOCAL_POSITION_NED_COV_DATA { covariance, ..Default::default() });
        assert_eq!(m.update(0, &local), Ok(None));
        let after = m.update(0, &att(40)).unwrap().unwrap().claimed_sigma;
        assert!((after[0] - 0.5).abs() < 1e-6 && after[1] == s[1] && (after[2] - 1.0).abs() < 1e-6, "{after:?}");
        assert_eq!(after[3..], s[3..], "no attitude in LOCAL_POSITION_NED_COV");
        // The GPS receiver's accuracy is not the estimator's: once the estimator claims, it is left.
        let gps = MavMessage::GPS_RAW_INT(GPS_RAW_INT_DATA { h_acc: 1414, v_acc: 2000, ..Default::default() });
        assert_eq!(m.update(0, &gps), Ok(None));
        assert_eq!(m.update(0, &att(50)).unwrap().unwrap().claimed_sigma, after);
    }

    /// Without the estimator's covariance, GPS_RAW_INT's h_acc and v_acc (mm) claim north and
    /// east h_acc/√2 and down v_acc (by hand: 1414 mm is 1.0 m each); 0 claims nothing.
    #[test]
    fn a_gps_claims_its_accuracy_when_the_estimator_does_not() {
        let mut m = Merger::default();
        let att = |t| MavMessage::ATTITUDE(ATTITUDE_DATA { time_boot_ms: t, ..Default::default() });
        let gps = |h, v| MavMessage::GPS_RAW_INT(GPS_RAW_INT_DATA { h_acc: h, v_acc: v, ..Default::default() });
        assert_eq!(m.update(0, &gps(0, 0)), Ok(None));
        assert!(m.update(0, &att(10)).unwrap().unwrap().claimed_sigma.iter().all(|s| s.is_nan()));
        assert_eq!(m.update(0, &gps(1414, 2500)), Ok(None));
        let s = m.update(0, &att(20)).unwrap().unwrap().claimed_sigma;
        assert!((s[0] - 1.0).abs() < 1e-3 && (s[1] - 1.0).abs() < 1e-3 && (s[2] - 2.5).abs() < 1e-9, "{s:?}");
        assert!(s[3..].iter().all(|v| v.is_nan()), "{s:?}");
    }
}
