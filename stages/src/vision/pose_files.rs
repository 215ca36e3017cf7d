//! Pose files as posewatch writes them: `poses.csv` (a row per frame with a pose, degrees only
//! here, at the edge) and TUM trajectories (`t tx ty tz qx qy qz qw`, as evo reads them); a
//! synthetic sequence's `truth.csv` starts with the same columns.

use std::io::Write;

use nalgebra::{UnitQuaternion, Vector3};

use crate::maths::geometry::{euler_from_matrix, matrix_from_rvec, wrap_deg};

/// The columns every pose file starts with: poses.csv, and a synthetic sequence's truth.csv.
pub const POSE_COLUMNS: &str =
    "frame,source,t_capture_s,tx_m,ty_m,tz_m,rvec_x,rvec_y,rvec_z,roll_deg,pitch_deg,yaw_deg";

pub const POSES_CSV_HEADER: &str = "frame,source,t_capture_s,tx_m,ty_m,tz_m,rvec_x,rvec_y,rvec_z,roll_deg,pitch_deg,yaw_deg,reproj_rms_px,n_corners,latency_ms,sigma_tx_m,sigma_ty_m,sigma_tz_m,sigma_roll_deg,sigma_pitch_deg,sigma_yaw_deg";

/// The [`POSE_COLUMNS`] of one pose, without a line end. Degrees only here, at the edge.
pub fn write_pose_columns(
    w: &mut impl Write,
    index: u64,
    name: &str,
    t_s: f64,
    tvec: &[f64; 3],
    rvec: &[f64; 3],
) -> std::io::Result<()> {
    let e = euler_from_matrix(&matrix_from_rvec(*rvec)).map(|a| wrap_deg(a.to_degrees()));
    write!(
        w,
        "{index},{name},{t_s:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6},{:.4},{:.4},{:.4}",
        tvec[0], tvec[1], tvec[2], rvec[0], rvec[1], rvec[2], e[0], e[1], e[2]
    )
}

/// One line of a TUM trajectory (evo's format): `t tx ty tz qx qy qz qw`.
pub fn write_tum_line(w: &mut impl Write, t_s: f64, tvec: &[f64; 3], rvec: &[f64; 3]) -> std::io::Result<()> {
    let q = UnitQuaternion::from_scaled_axis(Vector3::from(*rvec));
    writeln!(w, "{:.6} {:.6} {:.6} {:.6} {:.9} {:.9} {:.9} {:.9}", t_s, tvec[0], tvec[1], tvec[2], q.i, q.j, q.k, q.w)
}
