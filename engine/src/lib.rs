//! posewatch's dataflow engine.
//!
//! A graph of stages is declared in a TOML file ([`graph`]), checked against the stage kinds a
//! program registers ([`spec`], [`validate`]) and run either as one OS process per stage over
//! iceoryx2 shared memory ([`supervisor`], [`transport::ipc`]) or as one thread per stage over
//! crossbeam channels ([`inproc`], [`transport::inproc`]). The stage code is the same in both:
//! a stage sees [`stage::Input`]s and writes into [`stage::Outputs`], and [`runner`] owns the loop.
//!
//! The engine knows nothing of cameras or drones.

pub mod clock;
pub mod diag;
pub mod durable;
pub mod graph;
pub mod health;
pub mod inproc;
pub mod journal;
pub mod latency;
pub mod ledger;
pub mod link;
pub mod message;
pub mod params;
pub mod priority;
pub mod resume;
pub mod runner;
pub mod schema;
pub mod signals;
pub mod spec;
pub mod stage;
pub mod status;
pub mod supervisor;
pub mod transport;
pub mod validate;
pub mod wait;

pub use diag::Diagnostic;
pub use graph::Graph;
pub use spec::{KindSpec, Registry};
