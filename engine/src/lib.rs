//! posewatch's dataflow engine.
//!
//! A graph of stages is declared in a TOML file ([`graph`]), checked against the stage kinds a
//! program registers ([`stage::spec`], [`graph::validate`]) and run either as one OS process
//! per stage over iceoryx2 shared memory ([`run::supervisor`], [`transport::ipc`]) or as one
//! thread per stage over crossbeam channels ([`run::inproc`], [`transport::inproc`]). The
//! stage code is the same in both: a stage sees [`stage::Input`]s and writes into
//! [`stage::Outputs`], and [`run::runner`] owns the loop.
//!
//! The folders are layers, each using only those listed before it (tests/layout.rs checks
//! that no module reaches back to one that reaches it):
//! [`error`] and [`message`]; [`os`] (clocks, signals, waiting, durable files);
//! [`transport`] (channels between stages); [`observe`] (status, health, latency);
//! [`recovery`] (what a restarted stage carries on from); [`stage`] (what a stage and a
//! kind are); [`graph`] (the model, its validation and its plan over hosts); [`link`]
//! (what crosses between hosts); [`run`] (supervisor, runner, threads).
//!
//! The engine knows nothing of cameras or drones.

pub mod error;
pub mod graph;
pub mod link;
pub mod message;
pub mod observe;
pub mod os;
pub mod recovery;
pub mod run;
pub mod stage;
pub mod transport;

pub use graph::diag::Diagnostic;
pub use graph::Graph;
pub use stage::spec::{KindSpec, Registry};
