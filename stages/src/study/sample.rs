//! What the error model is made from: one frame of the study as a [`Sample`], the names of its
//! six inputs, the board and camera it was measured with, and the `[training]` table that
//! says how a training set is drawn. Every other file of the study builds on these.

use serde::{Deserialize, Serialize};

use crate::vision::board::Board;
use crate::vision::camera::Camera;

/// The camera pose's six dimensions, as the networks take them and files name them.
pub const INPUTS: [&str; 6] = ["cam_tx_m", "cam_ty_m", "cam_tz_m", "cam_roll_deg", "cam_pitch_deg", "cam_yaw_deg"];

/// The largest relative difference in focal length between the study's camera and the one a
/// model is applied with before the model refuses.
pub const FOCAL_TOLERANCE: f64 = 0.05;

/// One frame of the study: the camera's pose (the networks' inputs), its error against the
/// reference, the pose's own σ and the reference's σ, each x, y, z (m), roll, pitch, yaw (deg).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    pub t_s: f64,
    pub x: [f64; 6],
    pub err: [f64; 6],
    pub pose_sigma: [f64; 6],
    pub ref_sigma: [f64; 6],
    /// The board's image speed (px/s) from the pose before ([`crate::study::motion`]); None
    /// for the first pose after a gap.
    pub speed_px_s: Option<f64>,
}

/// The training set and the split, as a study file's `[training]` table gives them.
#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Training {
    /// Training samples (the seed: 300); fewer, down to `min_samples`, if a set that many
    /// cannot be uniform.
    pub samples: usize,
    pub min_samples: usize,
    /// Bins per dimension of the χ² uniformity check, and the p it must reach.
    pub bins: usize,
    pub min_p: f64,
    pub seed: u64,
    /// The frames are split into blocks of this many seconds, dealt to training, validation
    /// and test three, one and one of five.
    pub block_s: f64,
    /// Refuse a session whose whole range holds no uniform set, rather than train in the
    /// largest box that does (the seed's rule, and this study's before boxes).
    pub strict: bool,
    /// Widen each pose's σ with the board's image speed where the training blocks show the
    /// error growing with it ([`crate::study::motion`]); false: a model of the pose alone.
    pub motion: bool,
}

impl Default for Training {
    fn default() -> Self {
        Training {
            samples: 300,
            min_samples: 100,
            bins: 10,
            min_p: 0.45,
            seed: 1,
            block_s: 2.0,
            strict: false,
            motion: true,
        }
    }
}

/// What the model was measured with: a model of one board and camera says nothing of another
/// (a board half the size at the same distance has about twice the error).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MeasuredWith {
    pub board_cols: u32,
    pub board_rows: u32,
    pub square_m: f64,
    pub image_width: u32,
    pub image_height: u32,
    pub fx: f64,
    pub fy: f64,
}

impl MeasuredWith {
    /// The board and camera of a pipeline, as an error model records its own.
    pub fn of(board: &Board, camera: &Camera) -> MeasuredWith {
        MeasuredWith {
            board_cols: board.cols,
            board_rows: board.rows,
            square_m: board.square_m,
            image_width: camera.width,
            image_height: camera.height,
            fx: camera.fx,
            fy: camera.fy,
        }
    }

    /// None if `other` is what the model was measured with; otherwise what differs.
    pub fn differs(&self, other: &MeasuredWith) -> Option<String> {
        let mut d = Vec::new();
        if (self.board_cols, self.board_rows) != (other.board_cols, other.board_rows)
            || (self.square_m - other.square_m).abs() > 1e-6 * self.square_m
        {
            d.push(format!(
                "board {}x{} of {} m squares, not {}x{} of {} m",
                self.board_cols, self.board_rows, self.square_m, other.board_cols, other.board_rows, other.square_m
            ));
        }
        if (self.image_width, self.image_height) != (other.image_width, other.image_height) {
            d.push(format!(
                "images {}×{}, not {}×{}",
                self.image_width, self.image_height, other.image_width, other.image_height
            ));
        }
        if (other.fx / self.fx - 1.0).abs() > FOCAL_TOLERANCE || (other.fy / self.fy - 1.0).abs() > FOCAL_TOLERANCE {
            d.push(format!(
                "focal length {:.1}/{:.1} px, not {:.1}/{:.1} (more than {:.0} % apart)",
                self.fx,
                self.fy,
                other.fx,
                other.fy,
                FOCAL_TOLERANCE * 100.0
            ));
        }
        (!d.is_empty()).then(|| d.join("; "))
    }
}
