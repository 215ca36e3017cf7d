//! Maths every domain shares: rotations and frames as docs/method.md fixes them, Levenberg–Marquardt,
//! resampling of poses, a seeded random stream, χ² tails, and a trajectory's errors as evo reports them.

pub mod geometry;
pub mod least_squares;
pub mod probability;
pub mod resample;
pub mod rng;
pub mod trajectory_error;
