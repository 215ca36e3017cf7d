//! `tlog`: MAVLink packets into the run's output folder as a standard telemetry log, each
//! after its 8-byte big-endian time (µs since the Unix epoch), as pymavlink and MAVProxy read
//! it. Every record is flushed as it is written, so a crash loses nothing already recorded.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::PathBuf;

use posewatch_engine::error::StageError;
use posewatch_engine::stage::ports::{In, PortSpec};
use posewatch_engine::stage::spec::{BuildContext, StageKind};
use posewatch_engine::stage::{Input, Outputs, StageImpl, Worker};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use serde_inline_default::serde_inline_default;

use crate::messages::MavPacket;

pub const PACKETS: In<MavPacket> = In::new(0, "packets");

/// The parameters of `tlog`.
#[serde_inline_default]
#[derive(Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct TlogRecordParams {
    /// file name stem, in the --out folder
    #[serde_inline_default("telemetry".into())]
    pub name: String,
}

pub struct TlogRecord {
    file: BufWriter<File>,
    path: PathBuf,
    records: u64,
}

impl StageKind for TlogRecord {
    const NAME: &'static str = "tlog";
    const DOC: &'static str = "MAVLink packets to NAME.tlog in the run's output folder";
    const INPUTS: &'static [PortSpec] = &[PACKETS.spec()];
    const OUTPUTS: &'static [PortSpec] = &[];
    type Params = TlogRecordParams;

    fn build(ctx: &BuildContext, p: TlogRecordParams) -> Result<StageImpl, StageError> {
        let (file, path) = ctx.open_output(
            &format!("{}.tlog", p.name),
            posewatch_engine::stage::spec::Layout::Records(crate::telemetry::tlog::whole_records),
        )?;
        Ok(StageImpl::Worker(Box::new(TlogRecord { file, path, records: 0 })))
    }
}

impl Worker for TlogRecord {
    fn process(&mut self, input: &Input, _out: &mut Outputs) -> Result<(), StageError> {
        let p = input.read(PACKETS)?;
        crate::telemetry::tlog::write_record(&mut self.file, p.t_log_us, p.packet())
            .and_then(|_| self.file.flush())
            .map_err(|e| StageError::output(format!("{}: {e}", self.path.display())))?;
        self.records += 1;
        Ok(())
    }

    fn counters(&self) -> Vec<(&'static str, u64)> {
        vec![("records", self.records)]
    }
}
