//! The OpenCV numerics the detect and pose stages run, as plain structs over plain data, so a
//! test or a one-shot command calls exactly what a live stage runs. Buffers are owned and
//! reused from frame to frame.
//!
//! - [`board`], [`charuco`]: the boards, by inner corners and square size;
//! - [`camera`], [`opencv_yaml`]: intrinsics, from the OpenCV YAML files users have;
//! - [`sources`]: frames from image files, videos and V4L2 cameras, behind one trait;
//! - [`frame_files`], [`pose_files`]: frames from image files and frame times; poses.csv and TUM;
//! - [`frame_view`]: a frame message's pixels as an OpenCV image, read in place;
//! - [`jpeg`]: a frame as JPEG (the dashboard's preview, frames in MCAP); [`frame_link`]: a
//!   frame across a link to another host, as JPEG;
//! - [`calibration`]: OpenCV's calibrateCamera over chessboard views, with uncertainties;
//! - [`detector`]: chessboard corners (OpenCV's SB or classic detector);
//! - [`local_contrast`]: a frame stretched to its local range, for boards in the sun;
//! - [`refine`]: their sub-pixel refinement, with each corner's σ;
//! - [`orientation`]: puts any detector's corners in the one order docs/method.md fixes;
//! - [`solver`]: the pose from the corners, with its covariance; [`repeats`]: a frame handed
//!   over again, known by its corners;
//! - [`rolling`]: the pose of a moving board through a rolling shutter;
//! - [`branches`]: continuity between the two planar poses over a video;
//! - [`smoother`]: a video's track smoothed on SE(3) at a fixed lag, with its covariance.

pub mod board;
pub mod branches;
pub mod calibration;
pub mod camera;
pub mod charuco;
pub mod detector;
pub mod frame_files;
pub mod frame_link;
pub mod frame_view;
pub mod jpeg;
pub mod local_contrast;
pub mod opencv_yaml;
pub mod orientation;
pub mod pose_files;
pub mod refine;
pub mod repeats;
pub mod rolling;
pub mod scene;
pub mod smoother;
pub mod solver;
pub mod sources;

pub use detector::{CornerFinder, DETECTORS};
pub use solver::{PnpSolver, Solved, Solver, SolverOptions, SOLVERS};

pub fn cv(e: opencv::Error) -> String {
    format!("OpenCV: {}", e.message)
}
