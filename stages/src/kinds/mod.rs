//! The stage kinds: one file per kind a graph file names, each holding the kind's parameters,
//! its ports and the struct the runner drives, and nothing else. The numerics a kind runs live
//! in the domain folders, so a one-shot command or a test calls exactly what a stage runs.
//!
//! Sources: [`capture`] (frames), [`telemetry`] (the drone's MAVLink).
//! Workers: [`detect`] (corners), [`pose`] (PnP), [`error_model`] (σ and bands), [`compare`].
//! Sinks: [`record`] (camera poses), [`quad_record`] (the drone's poses), [`tlog`] (MAVLink),
//! [`mcap`] (compared poses as ROS 2 messages). Viewers: [`dashboard`] (the run in a browser).
//!
//! A new kind is a file here and one line in [`registry`].

pub mod capture;
pub mod compare;
pub mod dashboard;
pub mod detect;
pub mod error_model;
pub mod mcap;
pub mod mcap_frames;
pub mod pose;
pub mod quad_record;
pub mod record;
pub mod telemetry;
pub mod tlog;

use posewatch_engine::params::Choices;
use posewatch_engine::spec::KindSpec;
use posewatch_engine::Registry;

use crate::vision::board::Board;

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
    ])
}

/// The check of a kind that takes a board: it must parse, so `posewatch check` refuses a
/// symmetric one; the fault is the square's if the square is what is wrong.
fn check_board(board: &str, square: f64, allow_symmetric: bool) -> Result<(), (&'static str, String)> {
    Board::parse(board, square, allow_symmetric).map(|_| ()).map_err(|e| {
        if e.starts_with("square") {
            ("square", e)
        } else {
            ("board", e)
        }
    })
}

/// How a recorded source (a video, image files, a tlog) is paced: at its own rate, or as fast
/// as downstream takes it.
pub struct Pacings;
impl Choices for Pacings {
    const NAMES: &'static [&'static str] = &["realtime", "fast"];
}
