//! Parameters more than one kind takes (a board, how a recorded source is paced), and the
//! domain's tables of choices as the parameters read them.

use posewatch_engine::stage::params::Choices;

use crate::synthetic::look::{Background, Lighting, Preset, BACKGROUNDS, LIGHTINGS, LOOKS};
use crate::synthetic::trajectory::{Trajectory, TRAJECTORIES};
use crate::vision::board::Board;

/// The check of a kind that takes a board: it must parse, so `posewatch check` refuses a
/// symmetric one; the fault is the square's if the square is what is wrong.
pub fn check_board(board: &str, square: f64, allow_symmetric: bool) -> Result<(), (&'static str, String)> {
    Board::parse(board, square, allow_symmetric).map(|_| ()).map_err(|e| {
        if e.starts_with("square") {
            ("square", e)
        } else {
            ("board", e)
        }
    })
}

/// How a recorded source (a video, image files, a tlog) is paced: at its own rate, or as fast
/// as downstream takes it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Pacing {
    Realtime,
    Fast,
}

impl Choices for Pacing {
    const CHOICES: &'static [(&'static str, Pacing)] = &[("realtime", Pacing::Realtime), ("fast", Pacing::Fast)];
}

impl Choices for Trajectory {
    const CHOICES: &'static [(&'static str, Trajectory)] = TRAJECTORIES;
}

impl Choices for Background {
    const CHOICES: &'static [(&'static str, Background)] = BACKGROUNDS;
}

impl Choices for Preset {
    const CHOICES: &'static [(&'static str, Preset)] = LOOKS;
}

impl Choices for Lighting {
    const CHOICES: &'static [(&'static str, Lighting)] = LIGHTINGS;
}
