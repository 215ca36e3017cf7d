//! The stage kinds: one file per kind a graph file names, each holding the kind's parameters,
//! its ports and the struct the runner drives, and nothing else. The numerics a kind runs live
//! in the domain folders, so a one-shot command or a test calls exactly what a stage runs.
//!
//! Sources: [`capture`] (frames), [`telemetry`] (the drone's MAVLink).
//! Workers: [`detect`] (corners), [`pose`] (PnP), [`error_model`] (σ and bands), [`compare`].
//! Sinks: [`record`] (camera poses), [`quad_record`] (the drone's poses), [`tlog`] (MAVLink).
//!
//! A new kind is a file here and one line in [`registry`].

pub mod capture;
pub mod compare;
pub mod detect;
pub mod error_model;
pub mod pose;
pub mod quad_record;
pub mod record;
pub mod telemetry;
pub mod tlog;

use posewatch_engine::Registry;

/// Every stage kind posewatch knows, for graph validation and for building stages.
pub fn registry() -> Registry {
    Registry::new(vec![capture::SPEC, detect::SPEC, pose::SPEC, error_model::SPEC, compare::SPEC, record::SPEC, telemetry::SPEC, tlog::SPEC, quad_record::SPEC])
}
