//! What the operating system gives a stage: clocks, its memory's peak, signals, waiting on
//! descriptors with a deadline, thread priorities, and files made durable.

pub mod clock;
pub mod durable;
pub mod memory;
pub mod priority;
pub mod signals;
pub mod wait;
