//! Maths every domain shares: rotations and frames as docs/method.md fixes them, Levenberg–Marquardt,
//! resampling of poses, and a seeded random stream.

pub mod geometry;
pub mod least_squares;
pub mod resample;
pub mod rng;
