//! `mcap`: every compared pose into the run's output folder as NAME.mcap, ROS 2 messages
//! that Foxglove opens as they are and `ros2 bag play` replays (topics in
//! [`crate::ros2::record_deviation`]). Live, the poses carry the offsets of the moment they
//! were compared; as the run ends, `compare` sends every pose again under its final
//! offsets (`concluded`), and those are the file: it then holds what NAME.csv of the
//! comparison holds. A run cut short keeps the live ones.
//!
//! An MCAP file is whole only once its summary is written, at the end of the run. A
//! restarted stage is journaled: it gets every pose of its earlier lives again and writes
//! the file anew, so a fault loses nothing.

use std::fs::File;
use std::io::BufWriter;

use posewatch_engine::error::StageError;
use posewatch_engine::stage::ports::{In, PortSpec};
use posewatch_engine::stage::spec::{BuildContext, Layout, StageKind};
use posewatch_engine::stage::{Input, Outputs, StageImpl, Worker};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use serde_inline_default::serde_inline_default;

use crate::messages::DeviationSample;
use crate::ros2::{record_deviation, Recording};

pub const DEVIATIONS: In<DeviationSample> = In::new(0, "deviations");

/// The parameters of `mcap`.
#[serde_inline_default]
#[derive(Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct McapParams {
    /// file name stem, in the --out folder
    #[serde_inline_default("flight".into())]
    pub name: String,
}

pub struct McapRecord {
    /// Taken at the end, to write the summary.
    recording: Option<Recording<BufWriter<File>>>,
    /// The final poses' recording, from the first concluded one on, beside the live one
    /// until the end replaces the live one with it.
    concluded: Option<Recording<BufWriter<File>>>,
    path: std::path::PathBuf,
    samples: u64,
}

impl StageKind for McapRecord {
    const NAME: &'static str = "mcap";
    const DOC: &'static str =
        "every compared pose to NAME.mcap (ROS 2 messages, for Foxglove and ros2 bag) in the run's output folder";
    const INPUTS: &'static [PortSpec] = &[DEVIATIONS.spec()];
    const OUTPUTS: &'static [PortSpec] = &[];
    type Params = McapParams;

    fn build(ctx: &BuildContext, p: McapParams) -> Result<StageImpl, StageError> {
        // Nothing of an earlier life is kept: the journal gives it all back.
        let (file, path) = ctx.open_output(&format!("{}.mcap", p.name), Layout::Records(|_| 0))?;
        Ok(StageImpl::Worker(Box::new(McapRecord {
            recording: Some(Recording::new(file, &path).map_err(StageError::output)?),
            concluded: None,
            path,
            samples: 0,
        })))
    }
}

impl McapRecord {
    /// The final recording's file until it replaces the live one.
    fn concluded_path(&self) -> std::path::PathBuf {
        self.path.with_extension("mcap.concluded")
    }

    fn take(&mut self, input: &Input) -> Result<(), StageError> {
        let s = input.read(DEVIATIONS)?;
        if s.in_range == 0 && s.extrapolated == 0 {
            // A pose withdrawn: no telemetry at its time under later offsets.
            return Ok(());
        }
        if s.concluded != 0 && self.concluded.is_none() {
            self.concluded = Some(Recording::create(&self.concluded_path()).map_err(StageError::output)?);
        }
        let rec = if s.concluded != 0 { self.concluded.as_mut() } else { self.recording.as_mut() };
        record_deviation(rec.ok_or("the recording was already finished")?, s).map_err(StageError::output)?;
        self.samples += 1;
        Ok(())
    }
}

impl Worker for McapRecord {
    fn process(&mut self, input: &Input, _out: &mut Outputs) -> Result<(), StageError> {
        self.take(input)
    }

    fn journaled(&self) -> bool {
        true
    }

    fn restore(&mut self, port: usize, payload: &[u8]) -> Result<(), StageError> {
        self.take(&Input { port, header: &Default::default(), payload })
    }

    fn finish(&mut self, _out: &mut Outputs) -> Result<(), StageError> {
        if let Some(r) = self.recording.take() {
            r.finish().map_err(StageError::output)?;
        }
        if let Some(r) = self.concluded.take() {
            r.finish().map_err(StageError::output)?;
            posewatch_engine::os::durable::rename(&self.concluded_path(), &self.path)
                .map_err(|e| StageError::output(format!("{}: {e}", self.path.display())))?;
        }
        Ok(())
    }

    fn counters(&self) -> Vec<(&'static str, u64)> {
        vec![("samples", self.samples)]
    }
}
