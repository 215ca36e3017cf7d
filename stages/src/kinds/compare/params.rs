//! The parameters of `compare`, their choices and checks.

use posewatch_engine::stage::params::{Choices, OneOf};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use serde_inline_default::serde_inline_default;

use crate::flight::frames::PoseText;
use crate::flight::live::Settings;
use crate::flight::track::{Hold, HOLDS};

/// The parameters of `compare`.
#[serde_inline_default]
#[derive(Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct CompareParams {
    /// the board's pose in the drone's body frame (FRD): X,Y,Z,ROLL,PITCH,YAW in m and deg
    pub board_mount: PoseText,
    /// the drone's pose at a camera time: interpolation, or zero-order hold (the seed's; the band then holds what the hold misses)
    #[serde(default)]
    pub hold: OneOf<Hold>,
    /// the drone's time axis: log (the host's receive time, as a tlog stamps it) or boot (the vehicle's time_boot_ms)
    #[serde(default)]
    pub quad_clock: OneOf<QuadClock>,
    /// fit: the clock offset is estimated; shared: one clock stamped camera and telemetry, the offset is time_offset_s and the drone's latency is estimated
    #[serde(default)]
    pub clock: OneOf<OffsetClock>,
    /// drone clock − camera clock, seconds: the first guess (clock = fit) or the known value (clock = shared)
    #[serde(default)]
    pub time_offset_s: f64,
    /// clock offsets are searched this far either side of the guess
    #[serde_inline_default(0.5)]
    pub time_search_s: f64,
    /// spacing of the clock offsets the search profiles
    #[serde_inline_default(0.005)]
    pub time_step_s: f64,
    /// camera seconds gathered before the first estimate, whose comparisons are provisional
    #[serde_inline_default(3.0)]
    pub warmup_s: f64,
    /// camera seconds after which the estimates are no longer provisional (if the flight pins the clock down)
    #[serde_inline_default(10.0)]
    pub settle_s: f64,
    /// camera seconds between estimates
    #[serde_inline_default(5.0)]
    pub reestimate_s: f64,
    /// inline: re-estimates run on the per-frame path, so a replay gives the same answer every time; background: on a thread of idle priority, while frames are compared with the offsets of the last estimate (a live graph on few cores)
    #[serde(default)]
    pub reestimate_in: OneOf<ReestimateIn>,
    /// leave the poses outside the error model's training range (their bands extrapolated) out of the statistics and the verdict
    #[serde(default)]
    pub in_range_only: bool,
    /// file name stem of NAME.csv and NAME.json, in the --out folder; a path in it names a folder of its own (post-a/compare: one camera post's, for `posewatch report` to combine)
    #[serde_inline_default("compare".into())]
    pub name: String,
}

impl Choices for Hold {
    const CHOICES: &'static [(&'static str, Hold)] = HOLDS;
}

/// The drone's time axis: when its samples reached the host, or its own time since boot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum QuadClock {
    Log,
    Boot,
}

impl Choices for QuadClock {
    const CHOICES: &'static [(&'static str, QuadClock)] = &[("log", QuadClock::Log), ("boot", QuadClock::Boot)];
}

/// Whether the offset between the clocks is fitted, or known because one clock stamped both.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum OffsetClock {
    Fit,
    Shared,
}

impl Choices for OffsetClock {
    const CHOICES: &'static [(&'static str, OffsetClock)] =
        &[("fit", OffsetClock::Fit), ("shared", OffsetClock::Shared)];
}

/// Where the re-estimates run: on the per-frame path, or on a thread of their own.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ReestimateIn {
    Inline,
    Background,
}

impl Choices for ReestimateIn {
    const CHOICES: &'static [(&'static str, ReestimateIn)] =
        &[("inline", ReestimateIn::Inline), ("background", ReestimateIn::Background)];
}

impl CompareParams {
    /// The name must stay inside the output folder.
    pub(super) fn check(&self) -> Result<(), (&'static str, String)> {
        let p = self;
        let inside = std::path::Path::new(&p.name).components().all(|c| matches!(c, std::path::Component::Normal(_)));
        if !inside || p.name.is_empty() {
            return Err((
                "name",
                format!("`{}`: expected a name, or a path inside the --out folder (no `..`, not absolute)", p.name),
            ));
        }
        Ok(())
    }

    /// What the comparison runs with.
    pub(super) fn settings(&self) -> Settings {
        let p = self;
        Settings {
            mount: p.board_mount.pose,
            hold: p.hold.get(),
            boot_clock: p.quad_clock.get() == QuadClock::Boot,
            shared_clock: p.clock.get() == OffsetClock::Shared,
            guess_s: p.time_offset_s,
            search_s: p.time_search_s.max(0.0),
            step_s: p.time_step_s.max(1e-4),
            warmup_s: p.warmup_s.max(1.0),
            settle_s: p.settle_s.max(p.warmup_s),
            reestimate_s: p.reestimate_s.max(0.5),
            in_range_only: p.in_range_only,
        }
    }
}
