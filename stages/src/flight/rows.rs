//! The comparison's rows: each camera pose kept for the final pass, and its line of
//! compare.csv.

use std::io::Write;

use bytemuck::{Pod, Zeroable};

use crate::flight::comparison::Deviation;
use crate::flight::track::Observation;
use crate::messages::SourceTag;

/// A camera pose kept for the final pass, with the half-width of its band in σ.
#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
pub struct Kept {
    pub tag: SourceTag,
    pub obs: Observation,
    pub k: f64,
    /// 1: inside the error model's training range; 1 in `extrapolated`: outside, with the
    /// model's extrapolated band (u32, not bool: any bytes are a `Kept`).
    pub in_range: u32,
    pub extrapolated: u32,
}

pub const CSV_HEADER: &str = "source,t_camera_s,in_range,drone_x_m,drone_y_m,drone_z_m,drone_roll_deg,drone_pitch_deg,drone_yaw_deg,camera_x_m,camera_y_m,camera_z_m,camera_roll_deg,camera_pitch_deg,camera_yaw_deg,dev_x_m,dev_y_m,dev_z_m,dev_roll_deg,dev_pitch_deg,dev_yaw_deg,band_x_m,band_y_m,band_z_m,band_roll_deg,band_pitch_deg,band_yaw_deg,inside_x,inside_y,inside_z,inside_roll,inside_pitch,inside_yaw,sigma_x_m,sigma_y_m,sigma_z_m,sigma_roll_deg,sigma_pitch_deg,sigma_yaw_deg,extrapolated";

pub fn row(w: &mut impl Write, k: &Kept, d: &Deviation) -> std::io::Result<()> {
    write!(w, "{},{:.6},{}", k.tag.name(), k.obs.t_s, k.in_range)?;
    for v in d.drone.iter().chain(&d.camera).chain(&d.deviation).chain(&d.band) {
        write!(w, ",{v:.6}")?;
    }
    for i in d.inside {
        write!(w, ",{}", i as u8)?;
    }
    // Last, so that readers by position of the columns before keep working; seven
    // significant digits, since a position's σ is a fraction of a millimetre.
    for v in &d.sigma {
        write!(w, ",{v:.6e}")?;
    }
    writeln!(w, ",{}", k.extrapolated)
}
