//! `record`: poses into the run's output folder, as `poses.csv` (a row per frame with a pose)
//! and `poses.tum` (for evo). Each row is flushed as it is written, so a crash loses nothing
//! already recorded.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::PathBuf;

use posewatch_engine::error::StageError;
use posewatch_engine::os::clock::monotonic_ns;
use posewatch_engine::stage::ports::{In, PortSpec};
use posewatch_engine::stage::spec::{BuildContext, Layout, StageKind};
use posewatch_engine::stage::{Input, Outputs, StageImpl, Worker};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use serde_inline_default::serde_inline_default;

use crate::messages::Pose;
use crate::vision::pose_files::{write_pose_columns, write_tum_line, POSES_CSV_HEADER};

pub const POSES: In<Pose> = In::new(0, "poses");

/// The parameters of `record`.
#[serde_inline_default]
#[derive(Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct RecordParams {
    /// file name stem, in the --out folder
    #[serde_inline_default("poses".into())]
    pub name: String,
}

pub struct Record {
    csv: BufWriter<File>,
    tum: BufWriter<File>,
    csv_path: PathBuf,
    tum_path: PathBuf,
    rows: u64,
    without_pose: u64,
}

impl StageKind for Record {
    const NAME: &'static str = "record";
    const DOC: &'static str = "poses to poses.csv and poses.tum in the run's output folder";
    const INPUTS: &'static [PortSpec] = &[POSES.spec()];
    const OUTPUTS: &'static [PortSpec] = &[];
    type Params = RecordParams;

    fn build(ctx: &BuildContext, p: RecordParams) -> Result<StageImpl, StageError> {
        let stem = &p.name;
        let (csv, csv_path) =
            ctx.open_output(&format!("{stem}.csv"), Layout::Lines { header: Some(POSES_CSV_HEADER) })?;
        let (tum, tum_path) = ctx.open_output(&format!("{stem}.tum"), Layout::Lines { header: None })?;
        Ok(StageImpl::Worker(Box::new(Record { csv, tum, csv_path, tum_path, rows: 0, without_pose: 0 })))
    }
}

/// A write that failed (a full disk), named by its file.
fn failed(path: &std::path::Path, e: std::io::Error) -> StageError {
    StageError::output(format!("{}: {e}", path.display()))
}

impl Worker for Record {
    fn process(&mut self, input: &Input, _out: &mut Outputs) -> Result<(), StageError> {
        let p = input.read(POSES)?;
        if p.found != 1 {
            self.without_pose += 1;
            return Ok(());
        }
        let latency_ms = monotonic_ns().saturating_sub(input.header.t_capture_ns) as f64 / 1e6;
        write_pose_columns(&mut self.csv, p.tag.index, p.tag.name(), p.tag.t_s, &p.tvec, &p.rvec)
            .and_then(|_| write!(self.csv, ",{:.4},{},{:.3}", p.reproj_rms_px, p.n_corners, latency_ms))
            .and_then(|_| {
                let s = p.sigma();
                writeln!(
                    self.csv,
                    ",{:.6},{:.6},{:.6},{:.4},{:.4},{:.4}",
                    s[0],
                    s[1],
                    s[2],
                    s[3].to_degrees(),
                    s[4].to_degrees(),
                    s[5].to_degrees()
                )
            })
            .and_then(|_| self.csv.flush())
            .map_err(|e| failed(&self.csv_path, e))?;
        write_tum_line(&mut self.tum, p.tag.t_s, &p.tvec, &p.rvec)
            .and_then(|_| self.tum.flush())
            .map_err(|e| failed(&self.tum_path, e))?;
        self.rows += 1;
        Ok(())
    }

    fn counters(&self) -> Vec<(&'static str, u64)> {
        vec![("rows", self.rows), ("frames_without_pose", self.without_pose)]
    }
}
