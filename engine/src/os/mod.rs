//! What the operating system gives a stage: clocks, signals, waiting on descriptors with a
//! deadline, thread priorities, and files made durable.

pub mod clock;
pub mod durable;
pub mod priority;
pub mod signals;
pub mod wait;
