//! The comparison in a table for the terminal, as the run ends.

use crate::flight::comparison::Running;
use crate::flight::offsets::Offset;
use crate::flight::verdict::Verdict;

/// The drone's pose error per dimension, as the run ends.
pub fn summary_table(r: &Running, o: &Offset, v: &Verdict, in_range_only: bool) -> String {
    let (mean, std, cam, inside) = (r.mean, r.std(), r.camera_sigma(), r.inside_fraction());
    let which = if in_range_only {
        "in the error model's range"
    } else {
        "in the error model's range or with its extrapolated band"
    };
    let mut t = format!("compare: the drone's pose error over {} samples {which} (its estimate minus the camera's, launch frame; clock offset {:+.3} s, σ {:.1} ms)\n", r.n, o.time_offset_s, 1e3 * o.time_offset_sigma_s());
    if let Some(advice) = o.clock.and_then(|c| c.advice()) {
        t += &format!("  warning: {advice}\n");
    }
    t += "  dimension    mean   deviation σ  drone σ [95 % interval]   camera σ  inside band  more accurate\n";
    for (k, name) in ["x (m)", "y (m)", "z (m)", "roll (°)", "pitch (°)", "yaw (°)"].iter().enumerate() {
        let ci = v.drone_sigma_ci95[k];
        t += &format!(
            "  {name:<9} {:>+8.3} {:>9.3} {:>9.3} [{:.3}, {:.3}] {:>10.4} {:>10.0} %   {}\n",
            mean[k],
            std[k],
            v.drone_sigma[k],
            ci[0],
            ci[1],
            cam[k],
            100.0 * inside[k],
            v.more_accurate[k]
        );
    }
    t
}
