//! `record`: poses into the run's output folder, as `poses.csv` (a row per frame with a pose)
//! and `poses.tum` (for evo). Each row is flushed as it is written, so a crash loses nothing
//! already recorded.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::PathBuf;

use nalgebra::{UnitQuaternion, Vector3};
use posewatch_engine::clock::monotonic_ns;
use posewatch_engine::spec::{BuildContext, KindSpec, ParamSpec, ParamType, PortSpec};
use posewatch_engine::stage::{Input, Outputs, StageError, StageImpl, Worker};

use crate::geometry::wrap_deg;
use crate::messages::{Pose, POSE};

pub const POSES_CSV_HEADER: &str = "frame,source,t_capture_s,tx_m,ty_m,tz_m,rvec_x,rvec_y,rvec_z,roll_deg,pitch_deg,yaw_deg,reproj_rms_px,n_corners,latency_ms";

pub const SPEC: KindSpec = KindSpec {
    name: "record",
    doc: "poses to poses.csv and poses.tum in the run's output folder",
    params: &[ParamSpec { name: "name", ty: ParamType::Str, default: Some("\"poses\""), doc: "file name stem, in the --out folder" }],
    inputs: &[PortSpec { name: "poses", msg: POSE }],
    outputs: &[],
    build,
};

pub struct Record {
    csv: BufWriter<File>,
    tum: BufWriter<File>,
    csv_path: PathBuf,
    rows: u64,
    without_pose: u64,
}

fn build(ctx: &BuildContext) -> Result<StageImpl, String> {
    let stem = ctx.params.str("name");
    std::fs::create_dir_all(ctx.out_dir).map_err(|e| format!("{}: cannot create output folder: {e}", ctx.out_dir.display()))?;
    let open = |ext: &str| -> Result<(BufWriter<File>, PathBuf), String> {
        let path = ctx.out_dir.join(format!("{stem}.{ext}"));
        let f = File::create(&path).map_err(|e| format!("{}: {e}", path.display()))?;
        Ok((BufWriter::new(f), path))
    };
    let (mut csv, csv_path) = open("csv")?;
    let (tum, _) = open("tum")?;
    writeln!(csv, "{POSES_CSV_HEADER}").and_then(|_| csv.flush()).map_err(|e| format!("{}: {e}", csv_path.display()))?;
    Ok(StageImpl::Worker(Box::new(Record { csv, tum, csv_path, rows: 0, without_pose: 0 })))
}

impl Worker for Record {
    fn process(&mut self, input: &Input, _out: &mut Outputs) -> Result<(), StageError> {
        let p: &Pose = input.pod()?;
        if p.found != 1 {
            self.without_pose += 1;
            return Ok(());
        }
        let latency_ms = monotonic_ns().saturating_sub(input.header.t_capture_ns) as f64 / 1e6;
        let e = p.euler.map(|a| wrap_deg(a.to_degrees()));
        let fail = |e: std::io::Error| StageError(format!("{}: {e}", self.csv_path.display()));
        writeln!(
            self.csv,
            "{},{},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.4},{:.4},{:.4},{:.4},{},{:.3}",
            p.tag.index, p.tag.name(), p.tag.t_s, p.tvec[0], p.tvec[1], p.tvec[2], p.rvec[0], p.rvec[1], p.rvec[2], e[0], e[1], e[2], p.reproj_rms_px, p.n_corners, latency_ms
        )
        .and_then(|_| self.csv.flush())
        .map_err(fail)?;
        let q = UnitQuaternion::from_scaled_axis(Vector3::from(p.rvec));
        writeln!(self.tum, "{:.6} {:.6} {:.6} {:.6} {:.9} {:.9} {:.9} {:.9}", p.tag.t_s, p.tvec[0], p.tvec[1], p.tvec[2], q.i, q.j, q.k, q.w)
            .and_then(|_| self.tum.flush())
            .map_err(fail)?;
        self.rows += 1;
        Ok(())
    }

    fn counters(&self) -> Vec<(&'static str, u64)> {
        vec![("rows", self.rows), ("frames_without_pose", self.without_pose)]
    }
}
