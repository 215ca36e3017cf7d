//! `error-model`: every camera pose gets the study's predicted error band in the six
//! dimensions (seed §4, Figure 5.2). The band's half-width is `band_sigma` standard
//! deviations: the networks predict the expected size of the error, E|e|, which for a normal
//! error is σ·√(2/π), so σ = E|e|·√(π/2). Poses outside the range the networks were trained
//! on are marked (`in_range = 0`), or dropped with `outside = "drop"`. No allocation per pose.

use std::path::Path;

use posewatch_engine::spec::{BuildContext, KindSpec, ParamSpec, ParamType, PortSpec};
use posewatch_engine::stage::{Input, Outputs, StageError, StageImpl, Worker};

use crate::error_model::{Compiled, ErrorModel, Range};
use crate::messages::{Banded, Pose, BANDED, POSE};

pub const SPEC: KindSpec = KindSpec {
    name: "error-model",
    doc: "each camera pose with the error model's band (x, y, z in m; roll, pitch, yaw in deg)",
    params: &[
        ParamSpec { name: "model", ty: ParamType::Path, default: None, doc: "error_model.json from `posewatch study accuracy`" },
        ParamSpec { name: "band_sigma", ty: ParamType::Float, default: Some("2.0"), doc: "half-width of the band in standard deviations of the predicted error" },
        ParamSpec { name: "outside", ty: ParamType::OneOf(&["mark", "drop"]), default: Some("\"mark\""), doc: "poses outside the model's training range: mark them (in_range = 0) or drop them" },
    ],
    inputs: &[PortSpec { name: "poses", msg: POSE }],
    outputs: &[PortSpec { name: "bands", msg: BANDED }],
    check: None,
    build,
};

/// The band of one pose: what the stage computes, for the offline command and the tests.
pub struct Bander {
    position: Compiled,
    orientation: Compiled,
    range: Range,
    band_sigma: f64,
}

impl Bander {
    pub fn load(path: &Path, band_sigma: f64) -> Result<Bander, String> {
        let model = ErrorModel::load(path)?;
        if model.targets != "absolute" {
            return Err(format!("{}: a model of {} errors: a band needs one of error sizes (train it with training.targets = \"absolute\")", path.display(), model.targets));
        }
        if !(band_sigma.is_finite() && band_sigma > 0.0) {
            return Err(format!("band_sigma {band_sigma}: expected a positive number of standard deviations"));
        }
        let compile = |n| Compiled::new(n).map_err(|e| format!("{}: {e}", path.display()));
        Ok(Bander { position: compile(&model.position.network)?, orientation: compile(&model.orientation.network)?, range: model.training_range, band_sigma })
    }

    /// The band of a found pose: its half-widths, the predicted σ, and whether the pose is
    /// inside the training range.
    pub fn band(&self, pose: &Pose) -> Banded {
        let x = [pose.tvec[0], pose.tvec[1], pose.tvec[2], pose.euler[0].to_degrees(), pose.euler[1].to_degrees(), pose.euler[2].to_degrees()];
        let (p, o) = (self.position.predict(&x), self.orientation.predict(&x));
        // A network may dip below zero between its centres; an error size cannot.
        let sigma: [f64; 6] = std::array::from_fn(|k| std::f64::consts::FRAC_PI_2.sqrt() * if k < 3 { p[k] } else { o[k - 3] }.abs());
        Banded { pose: *pose, band: sigma.map(|s| s * self.band_sigma), sigma, in_range: self.range.contains(&x) as u32, _pad: 0 }
    }
}

pub struct ErrorModelStage {
    bander: Bander,
    drop_outside: bool,
    outside: u64,
    banded: u64,
}

fn build(ctx: &BuildContext) -> Result<StageImpl, String> {
    let p = ctx.params;
    let bander = Bander::load(&p.path("model"), p.float("band_sigma"))?;
    Ok(StageImpl::Worker(Box::new(ErrorModelStage { bander, drop_outside: p.str("outside") == "drop", outside: 0, banded: 0 })))
}

impl Worker for ErrorModelStage {
    fn process(&mut self, input: &Input, out: &mut Outputs) -> Result<(), StageError> {
        let pose: &Pose = input.pod()?;
        if pose.found == 0 {
            return out.send_pod(0, &Banded { pose: *pose, band: [0.0; 6], sigma: [0.0; 6], in_range: 0, _pad: 0 });
        }
        let banded = self.bander.band(pose);
        if banded.in_range == 0 {
            self.outside += 1;
            if self.drop_outside {
                return Ok(());
            }
        }
        self.banded += 1;
        out.send_pod(0, &banded)
    }

    fn counters(&self) -> Vec<(&'static str, u64)> {
        vec![("banded", self.banded), ("outside_range", self.outside)]
    }
}
