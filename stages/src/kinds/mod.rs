//! The stage kinds: one file per kind a graph file names, each holding the kind's parameters,
//! its ports and the struct the runner drives, and nothing else. The numerics a kind runs live
//! in the domain folders, so a one-shot command or a test calls exactly what a stage runs.
//!
//! Sources: [`capture`] (frames), [`telemetry`] (the drone's MAVLink).
//! Workers: [`detect`] (corners), [`pose`] (PnP), [`error_model`] (σ and bands), [`compare`].
//! Sinks: [`record`] (camera poses), [`quad_record`] (the drone's poses), [`tlog`] (MAVLink),
//! [`mcap`] (compared poses as ROS 2 messages). Viewers: [`dashboard`] (the run in a browser).
//!
//! Shared by several kinds: [`params`] (a board, pacing) and [`ports`] (the messages as the
//! engine carries them). A new kind is a file here and one line in [`registry`].

pub mod capture;
pub mod compare;
pub mod dashboard;
pub mod detect;
pub mod error_model;
pub mod foxglove;
mod frame_rate;
pub mod mcap;
pub mod mcap_frames;
pub mod params;
pub mod ports;
pub mod pose;
pub mod quad_record;
pub mod record;
pub mod telemetry;
pub mod tlog;

use posewatch_engine::stage::spec::KindSpec;
use posewatch_engine::Registry;

/// Every stage kind posewatch knows, for graph validation and for building stages.
pub fn registry() -> Registry {
    Registry::new(vec![
        KindSpec::of::<capture::Capture>(),
        KindSpec::of::<detect::Detect>(),
        KindSpec::of::<pose::PoseStage>(),
        KindSpec::of::<error_model::ErrorModelStage>(),
        KindSpec::of::<compare::Compare>(),
        KindSpec::of::<record::Record>(),
        KindSpec::of::<telemetry::Telemetry>(),
        KindSpec::of::<tlog::TlogRecord>(),
        KindSpec::of::<quad_record::QuadRecord>(),
        KindSpec::of::<mcap::McapRecord>(),
        KindSpec::of::<mcap_frames::McapFrames>(),
        KindSpec::of::<dashboard::Dashboard>(),
        KindSpec::of::<foxglove::Foxglove>(),
    ])
}
