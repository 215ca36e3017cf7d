//! The drone's side: MAVLink bytes from links and logs, and the pose stream they carry.
//!
//! - [`framing`]: MAVLink v1/v2 packets out of a byte stream, damaged bytes counted and skipped;
//! - [`links`]: serial, UDP and TCP links that reopen after a fault;
//! - [`tlog`]: ground-station telemetry logs (`.tlog`);
//! - [`dataflash`]: ArduPilot's onboard logs (`.bin`);
//! - [`quad_pose`]: ATTITUDE and LOCAL_POSITION_NED merged into one pose stream.

pub mod dataflash;
pub mod framing;
pub mod links;
pub mod quad_pose;
pub mod tlog;
