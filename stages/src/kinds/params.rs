//! Parameters more than one kind takes (a board, how a recorded source is paced), and the
//! domain's tables of choices as the parameters read them.

use posewatch_engine::stage::params::Choices;

use crate::flight::frames::PoseText;
use crate::synthetic::look::{Background, Lighting, Preset, BACKGROUNDS, LIGHTINGS, LOOKS};
use crate::synthetic::quad_sim::Triple;
use crate::synthetic::trajectory::{Trajectory, TRAJECTORIES};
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

/// The JSON Schema of a type a graph file writes as one string of a form, `$pattern`: an
/// editor checks it as it is typed; `posewatch check` decodes it and says what was expected.
macro_rules! string_schema {
    ($ty:ty, $pattern:expr) => {
        impl schemars::JsonSchema for $ty {
            fn schema_name() -> std::borrow::Cow<'static, str> {
                stringify!($ty).into()
            }

            fn inline_schema() -> bool {
                true
            }

            fn json_schema(_: &mut schemars::SchemaGenerator) -> schemars::Schema {
                let pattern: String = $pattern.into();
                schemars::json_schema!({ "type": "string", "pattern": pattern })
            }
        }
    };
}
pub(crate) use string_schema;

string_schema!(BoardSize, "^(charuco:)?[0-9]+ *[xX] *[0-9]+$");
string_schema!(PoseText, numbers(6));
string_schema!(Triple, numbers(3));

/// The pattern of `n` numbers separated by commas.
fn numbers(n: usize) -> String {
    let number = " *[-+]?[0-9.]+([eE][-+]?[0-9]+)? *";
    format!("^{number}(,{number}){{{}}}$", n - 1)
}
