//! Running a graph: one OS process per stage under a supervisor ([`supervisor`]), or one thread
//! per stage in one process ([`inproc`]); in both, the loop that drives a stage is
//! [`runner`]'s.

pub mod inproc;
pub mod runner;
pub mod supervisor;
