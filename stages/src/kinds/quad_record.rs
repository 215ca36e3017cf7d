//! `quad-record`: the drone's merged pose estimate into the run's output folder, as
//! `NAME.csv` (a row per sample) and `NAME.tum` (position and attitude, for evo). Each row is
//! flushed as it is written.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::PathBuf;

use nalgebra::UnitQuaternion;
use posewatch_engine::error::StageError;
use posewatch_engine::stage::ports::{In, PortSpec};
use posewatch_engine::stage::spec::{BuildContext, StageKind};
use posewatch_engine::stage::{Input, Outputs, StageImpl, Worker};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use serde_inline_default::serde_inline_default;

use crate::messages::{QuadPose, FRESH_ATTITUDE, FRESH_POSITION};

pub const QUAD: In<QuadPose> = In::new(0, "quad");

pub const QUAD_CSV_HEADER: &str = "t_log_us,time_boot_ms,fresh,roll_rad,pitch_rad,yaw_rad,north_m,east_m,down_m,attitude_age_ms,position_age_ms,position_from_gps,claimed_north_m,claimed_east_m,claimed_down_m,claimed_roll_rad,claimed_pitch_rad,claimed_yaw_rad";

/// The parameters of `quad-record`.
#[serde_inline_default]
#[derive(Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct QuadRecordParams {
    /// file name stem, in the --out folder
    #[serde_inline_default("quad".into())]
    pub name: String,
}

pub struct QuadRecord {
    csv: BufWriter<File>,
    tum: BufWriter<File>,
    path: PathBuf,
    rows: u64,
}

impl StageKind for QuadRecord {
    const NAME: &'static str = "quad-record";
    const DOC: &'static str = "the drone's pose estimate to NAME.csv and NAME.tum in the run's output folder";
    const INPUTS: &'static [PortSpec] = &[QUAD.spec()];
    const OUTPUTS: &'static [PortSpec] = &[];
    type Params = QuadRecordParams;

    fn build(ctx: &BuildContext, p: QuadRecordParams) -> Result<StageImpl, StageError> {
        let stem = &p.name;
        let (csv, path) = ctx.open_output(
            &format!("{stem}.csv"),
            posewatch_engine::stage::spec::Layout::Lines { header: Some(QUAD_CSV_HEADER) },
        )?;
        let (tum, _) =
            ctx.open_output(&format!("{stem}.tum"), posewatch_engine::stage::spec::Layout::Lines { header: None })?;
        Ok(StageImpl::Worker(Box::new(QuadRecord { csv, tum, path, rows: 0 })))
    }
}

impl Worker for QuadRecord {
    fn process(&mut self, input: &Input, _out: &mut Outputs) -> Result<(), StageError> {
        let q = input.read(QUAD)?;
        let fail = |e: std::io::Error| StageError::output(format!("{}: {e}", self.path.display()));
        writeln!(
            self.csv,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            q.t_log_us,
            q.time_boot_ms,
            q.fresh,
            q.rpy[0],
            q.rpy[1],
            q.rpy[2],
            q.ned[0],
            q.ned[1],
            q.ned[2],
            q.attitude_age_ms,
            q.position_age_ms,
            q.position_from_gps,
            q.claimed_sigma[0],
            q.claimed_sigma[1],
            q.claimed_sigma[2],
            q.claimed_sigma[3],
            q.claimed_sigma[4],
            q.claimed_sigma[5]
        )
        .and_then(|_| self.csv.flush())
        .map_err(fail)?;
        // A TUM line needs both parts; the vehicle's clock is its time axis.
        if q.fresh & (FRESH_ATTITUDE | FRESH_POSITION) != 0 && q.attitude_age_ms >= 0.0 && q.position_age_ms >= 0.0 {
            let r = UnitQuaternion::from_euler_angles(q.rpy[0], q.rpy[1], q.rpy[2]);
            writeln!(
                self.tum,
                "{:.3} {} {} {} {} {} {} {}",
                q.time_boot_ms as f64 / 1e3,
                q.ned[0],
                q.ned[1],
                q.ned[2],
                r.i,
                r.j,
                r.k,
                r.w
            )
            .and_then(|_| self.tum.flush())
            .map_err(fail)?;
        }
        self.rows += 1;
        Ok(())
    }

    fn counters(&self) -> Vec<(&'static str, u64)> {
        vec![("rows", self.rows)]
    }
}
