//! posewatch's stages and the numerics they share.
//!
//! One module per stage kind (capture, detect, pose, record); the message types that cross
//! processes in [`messages`]; plain numerics (board, camera, geometry, rendering, vision) that
//! know neither the engine nor the command line.

pub mod align;
pub mod bands;
pub mod board;
pub mod calibration;
pub mod camera;
pub mod capture;
pub mod charuco;
pub mod compare;
pub mod comparison;
pub mod dataflash;
pub mod error_model;
pub mod detect;
pub mod flight;
pub mod geometry;
pub mod least_squares;
pub mod links;
pub mod mavlink_framing;
pub mod messages;
pub mod mocap;
pub mod opencv_yaml;
pub mod pose;
pub mod quad;
pub mod quad_record;
pub mod quad_sim;
pub mod rbf;
pub mod record;
pub mod resample;
pub mod render;
pub mod study;
pub mod synthetic;
pub mod synthetic_mocap;
pub mod telemetry;
pub mod tlog;
pub mod tlog_record;
pub mod trajectory;
pub mod verdict;
pub mod vision;

use posewatch_engine::Registry;

/// Every stage kind posewatch knows, for graph validation and for building stages.
pub fn registry() -> Registry {
    Registry::new(vec![capture::SPEC, detect::SPEC, pose::SPEC, bands::SPEC, compare::SPEC, record::SPEC, telemetry::SPEC, tlog_record::SPEC, quad_record::SPEC])
}
