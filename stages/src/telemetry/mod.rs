//! The drone's side: MAVLink bytes from links and logs, and the pose stream they carry.
//!
//! - [`framing`]: MAVLink v1/v2 packets out of a byte stream, damaged bytes counted and skipped;
//! - [`feeds`]: where packets come from (a tlog, an onboard log, a live link), behind one trait;
//! - [`intake`]: what becomes of each packet: signature, vehicle, pose, each fault counted;
//! - [`links`]: serial, UDP and TCP links that reopen after a fault;
//! - [`beacon`]: the HEARTBEAT and stream requests posewatch sends on a live link, as a ground station;
//! - [`tlog`]: ground-station telemetry logs (`.tlog`);
//! - [`dataflash`]: ArduPilot's onboard logs (`.bin`);
//! - [`ulog`]: PX4's onboard logs (`.ulg`);
//! - [`quad_pose`]: attitude and position, from MAVLink or an onboard log, merged into one
//!   pose stream, every value checked;
//! - [`vehicle`]: which system's pose messages are the drone's;
//! - [`signing`]: MAVLink 2 signatures, checked.

pub mod beacon;
pub mod dataflash;
pub mod feeds;
pub mod framing;
pub mod intake;
pub mod links;
pub mod quad_pose;
pub mod signing;
pub mod tlog;
pub mod ulog;
pub mod vehicle;
