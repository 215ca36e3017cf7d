//! The flight test (seed Chapter 5): its frames, the comparison of the drone's estimate with
//! the camera's, and the verdict on which knows the pose better.
//!
//! - [`frames`]: the board mount, the drone's body pose from MAVLink, the pose text form;
//! - [`offsets`]: the camera's pose in the launch frame and the clocks; [`background`]: their
//!   estimate on a thread of its own, for a live comparison;
//! - [`track`]: the drone's samples as they arrived, read at any time, and the camera's poses;
//! - [`comparison`]: each sample's deviation with its band; [`live`]: the comparison as the
//!   `compare` stage runs it, pose by pose, and its final pass;
//! - [`posts`]: several camera posts' deviations fused instant by instant into one better camera;
//! - [`verdict`]: the drone's own σ once the camera's share is taken out, with its interval;
//! - [`campaign`]: over many flights, whether a condition changes the drone's σ;
//! - [`store`]: append-only arrays in mapped files, so that a long flight is kept on disk;
//! - [`rows`]: compare.csv's rows, and [`summary`]: the table the run ends with.

pub mod background;
pub mod camera_track;
pub mod campaign;
pub mod comparison;
pub mod frames;
pub mod live;
pub mod offsets;
pub mod posts;
pub mod rows;
pub mod store;
pub mod summary;
pub mod track;
pub mod verdict;
