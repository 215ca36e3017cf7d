//! The accuracy study's numerics (the seed's Chapters 3 and 4), done as estimation rather
//! than brute force: clocks synchronised by correlation, the two unknown marker offsets in
//! closed form (AX = ZB), then one least-squares problem over intrinsics, offsets and time,
//! on corners detected once. [`pipeline`] runs them end to end on a session, and
//! `posewatch study accuracy` runs the pipeline and writes what it found.

pub mod align;
pub mod coverage;
pub mod domain;
pub mod error_model;
pub mod extrapolation;
pub mod handeye;
pub mod mocap;
pub mod model;
pub mod motion;
pub mod pipeline;
pub mod rbf;
pub mod reference;
pub mod refine;
pub mod roles;
pub mod sample;
pub mod selection;
pub mod stats;
pub mod summary;
pub mod sync;
