//! posewatch's stage kinds and the numerics they run.
//!
//! - [`kinds`]: the stage kinds a graph file names, one file each, and their [`kinds::registry`];
//! - [`messages`]: the types that cross between stages;
//! - one folder per domain, plain functions over plain data that know neither the engine nor
//!   the command line: [`vision`] (board, camera, corners, PnP), [`telemetry`] (MAVLink links
//!   and logs), [`study`] (the accuracy study and its error model), [`flight`] (the comparison
//!   and its verdict), [`ros2`] (ROS 2 messages, to MCAP recordings or Foxglove) and
//!   [`synthetic`] (the world where every answer is known);
//! - [`maths`]: what the domains share;
//! - [`dashboard`]: the live page and its server, which shows the engine's health beside
//!   the domains' figures (so it is the one folder that knows the engine), and [`foxglove`],
//!   the live connection Foxglove makes to a running graph (its access is the dashboard's).
//!
//! ARCHITECTURE.md, at the top of the repository, walks through them.

pub mod dashboard;
pub mod flight;
pub mod foxglove;
pub mod kinds;
pub mod maths;
pub mod messages;
pub mod ros2;
pub mod study;
pub mod synthetic;
pub mod telemetry;
pub mod vision;

pub use kinds::registry;

/// ARCHITECTURE.md's example stage kind, compiled and type-checked as a doctest so the page
/// cannot drift from the API it teaches.
#[cfg(doctest)]
#[doc = include_str!("../../ARCHITECTURE.md")]
pub struct Architecture;
