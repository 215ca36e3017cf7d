//! What a run says about itself: each stage's status and report ([`status`]), the run's
//! health as viewers see it ([`health`], in shared memory through [`board`]), and latency
//! from capture to each stage ([`latency`]).

pub mod board;
pub mod feed;
pub mod health;
pub mod latency;
pub mod status;
