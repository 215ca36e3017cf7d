//! Parameters more than one kind takes (a board, how a recorded source is paced), and the
//! domain's tables of choices as the parameters read them.

use posewatch_engine::stage::params::Choices;

use crate::synthetic::look::{Background, Lighting, Preset, BACKGROUNDS, LIGHTINGS, LOOKS};
use crate::synthetic::trajectory::{Trajectory, TRAJECTORIES};
use schemars::{json_schema, JsonSchema, Schema, SchemaGenerator};

use crate::flight::frames::PoseText;
use crate::synthetic::quad_sim::Triple;
use crate::telemetry::signing::{Policy, POLICIES};
use crate::vision::board::{Board, BoardSize};

/// The check of a kind that takes a board: it must parse, so `posewatch check` refuses a
/// symmetric one; the fault is the square's if the square is what is wrong.
pub fn check_board(board: BoardSize, square: f64, allow_symmetric: bool) -> Result<(), (&'static str, String)> {
    Board::new(board, square, allow_symmetric).map(|_| ()).map_err(|e| {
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

impl Choices for Policy {
    const CHOICES: &'static [(&'static str, Policy)] = POLICIES;
}

/// A string of the form `pattern`, as a graph file's schema says it (an editor checks it as
/// it is typed; `posewatch check` decodes it and says what was expected).
fn pattern(pattern: &str) -> Schema {
    json_schema!({ "type": "string", "pattern": pattern })
}

impl JsonSchema for BoardSize {
    fn schema_name() -> std::borrow::Cow<'static, str> {
        "BoardSize".into()
    }

    fn inline_schema() -> bool {
        true
    }

    fn json_schema(_: &mut SchemaGenerator) -> Schema {
        pattern("^(charuco:)?[0-9]+ *[xX] *[0-9]+$")
    }
}

impl JsonSchema for PoseText {
    fn schema_name() -> std::borrow::Cow<'static, str> {
        "PoseText".into()
    }

    fn inline_schema() -> bool {
        true
    }

    fn json_schema(_: &mut SchemaGenerator) -> Schema {
        numbers(6)
    }
}

impl JsonSchema for Triple {
    fn schema_name() -> std::borrow::Cow<'static, str> {
        "Triple".into()
    }

    fn inline_schema() -> bool {
        true
    }

    fn json_schema(_: &mut SchemaGenerator) -> Schema {
        numbers(3)
    }
}

/// `n` numbers separated by commas.
fn numbers(n: usize) -> Schema {
    let number = " *[-+]?[0-9.]+([eE][-+]?[0-9]+)? *";
    pattern(&format!("^{number}(,{number}){{{}}}$", n - 1))
}
