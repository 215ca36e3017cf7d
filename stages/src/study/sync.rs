//! Time synchronisation of camera poses with motion capture.
//!
//! Both methods use only the board's rotation *relative to itself*, which is the same in the
//! camera's frame and in the motion-capture frame whatever the two unknown constant offsets
//! are: R_cam(t) = A·R_mocap(t)·B gives R_cam(a)ᵀR_cam(b) = Bᵀ·R_mocap(a)ᵀR_mocap(b)·B, of
//! the same angle.
//!
//! - [`by_tilt`] is the seed's: the board is tilted forward at the start and the two peaks of
//!   that tilt are matched.
//! - [`by_correlation`] needs no gesture: it maximises the correlation of the angle turned
//!   between consecutive video frames with the angle motion capture turned over the same
//!   interval, shifted by the offset (first scanned roughly on the summed arc, then exactly
//!   around the best). Motion capture is interpolated at the shifted frame times, so the two series measure exactly the same quantity and there is no half-frame
//!   bias from differencing at two different rates.

use nalgebra::UnitQuaternion;

use crate::maths::resample::Regular;

/// A camera-measured board rotation at a video time (s from the first frame).
pub type Rotation = (f64, UnitQuaternion<f64>);

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sync {
    /// Motion-capture time of video time zero: t_mocap = t_video + offset_s.
    pub offset_s: f64,
    /// The correlation at the offset (by_correlation) or the tilt peak in degrees (by_tilt).
    pub score: f64,
    /// Frame pairs (by_correlation) or samples (by_tilt) that the score rests on.
    pub samples: usize,
}

/// Consecutive camera frames (at most 1.5 frame periods apart) and the angle between them.
fn steps(cam: &[Rotation], frame_s: f64) -> Vec<(f64, f64, f64)> {
    cam.windows(2)
        .filter(|w| w[1].0 - w[0].0 < 1.5 * frame_s)
        .map(|w| (w[0].0, w[1].0, w[0].1.angle_to(&w[1].1)))
        .collect()
}

/// Pearson correlation of pairs (x, y); None if fewer than `min_pairs` (at least 3).
fn pearson(pairs: impl Iterator<Item = (f64, f64)>, min_pairs: usize) -> Option<(f64, usize)> {
    let (mut n, mut sx, mut sy, mut sxx, mut syy, mut sxy) = (0usize, 0.0, 0.0, 0.0, 0.0, 0.0);
    for (x, y) in pairs {
        n += 1;
        (sx, sy, sxx, syy, sxy) = (sx + x, sy + y, sxx + x * x, syy + y * y, sxy + x * y);
    }
    if n < min_pairs.max(3) {
        return None;
    }
    let nf = n as f64;
    let cov = sxy - sx * sy / nf;
    let var = (sxx - sx * sx / nf) * (syy - sy * sy / nf);
    (var > 0.0).then(|| (cov / var.sqrt(), n))
}

/// Correlation of the camera's step angles with motion capture's over the same intervals
/// shifted by `offset`, motion capture interpolated exactly.
fn correlation(steps: &[(f64, f64, f64)], mocap: &Regular, offset: f64, min_pairs: usize) -> Option<(f64, usize)> {
    let pairs = steps
        .iter()
        .filter_map(|&(a, b, x)| Some((x, mocap.at(a + offset)?.rotation.angle_to(&mocap.at(b + offset)?.rotation))));
    pearson(pairs, min_pairs)
}

/// Motion capture's angle turned since its first sample, summed sample to sample, for a
/// cheap first scan: the angle over an interval is then a difference of two interpolations,
/// with no rotation computed. It is the arc, a little more than the angle between the ends
/// the exact scan uses, so it only places the peak to within the coarse step.
struct Turned {
    t0: f64,
    dt: f64,
    /// Cumulative angle at each sample (rad), and the holes before it.
    angle: Vec<f64>,
    holes: Vec<u32>,
}

impl Turned {
    fn of(mocap: &Regular) -> Turned {
        let (mut angle, mut holes) = (Vec::with_capacity(mocap.poses.len()), Vec::with_capacity(mocap.poses.len()));
        let (mut sum, mut missing) = (0.0, 0u32);
        for (k, p) in mocap.poses.iter().enumerate() {
            match (k.checked_sub(1).and_then(|j| mocap.poses[j]), p) {
                (Some(a), Some(b)) => sum += a.rotation.angle_to(&b.rotation),
                (_, None) => missing += 1,
                (None, Some(_)) => {}
            }
            angle.push(sum);
            holes.push(missing);
        }
        Turned { t0: mocap.t0, dt: mocap.dt, angle, holes }
    }

    /// The angle turned from `a` to `b` (s), None across a hole or outside the recording.
    fn between(&self, a: f64, b: f64) -> Option<f64> {
        let (xa, xb) = ((a - self.t0) / self.dt, (b - self.t0) / self.dt);
        let (ka, kb) = (xa.floor(), xb.floor() + 1.0);
        if !(ka >= 0.0) || kb >= self.angle.len() as f64 {
            return None;
        }
        let (ka, kb) = (ka as usize, kb as usize);
        let present = self.holes[ka] == ka.checked_sub(1).map_or(0, |j| self.holes[j]);
        if !present || self.holes[kb] != self.holes[ka] {
            return None;
        }
        let at = |x: f64, k: usize| self.angle[k] + (x - k as f64) * (self.angle[k + 1] - self.angle[k]);
        Some(at(xb, kb - 1) - at(xa, ka))
    }
}

/// The offset in `range` (s) that best correlates the camera's angular speed with motion
/// capture's: a coarse scan at half a frame period, a fine one at the motion-capture period
/// around the best, then the vertex of a parabola fitted to the fine scan's nine values
/// around its peak. (Searching the correlation itself between samples would not do: the
/// interpolated motion capture is slightly smoother between samples than at them, which
/// pulls a flat peak onto a sample.) At least half of the camera's frame pairs must overlap
/// the recording at any offset considered.
pub fn by_correlation(cam: &[Rotation], frame_s: f64, mocap: &Regular, range: (f64, f64)) -> Result<Sync, String> {
    let steps = steps(cam, frame_s);
    if steps.len() < 10 {
        return Err(format!("{} pairs of consecutive frames with a pose: too few to correlate (need 10)", steps.len()));
    }
    let min_pairs = steps.len() / 2;
    let score = |o: f64| correlation(&steps, mocap, o, min_pairs).map_or(f64::NEG_INFINITY, |c| c.0);
    let turned = Turned::of(mocap);
    let rough = |o: f64| {
        pearson(steps.iter().filter_map(|&(a, b, x)| Some((x, turned.between(a + o, b + o)?))), min_pairs)
            .map_or(f64::NEG_INFINITY, |c| c.0)
    };
    let scan = |lo: f64, hi: f64, step: f64, score: &dyn Fn(f64) -> f64| {
        let n = ((hi - lo) / step).ceil().max(0.0) as usize;
        (0..=n)
            .map(|k| lo + k as f64 * step)
            .map(|o| (o, score(o)))
            .max_by(|a, b| a.1.total_cmp(&b.1))
            .unwrap_or((lo, f64::NEG_INFINITY))
    };
    let coarse = (frame_s / 2.0).max(mocap.dt);
    let (best, s) = scan(range.0, range.1, coarse, &rough);
    if !s.is_finite() {
        return Err(format!(
            "no offset from {:.2} s to {:.2} s overlaps half of the video with motion capture",
            range.0, range.1
        ));
    }
    let (best, _) = scan(best - 2.0 * coarse, best + 2.0 * coarse, mocap.dt, &score);
    let offset = best
        + mocap.dt
            * parabola_vertex(&(-4..=4).map(|k| score(best + k as f64 * mocap.dt)).collect::<Vec<_>>()).unwrap_or(0.0);
    let (score, samples) = correlation(&steps, mocap, offset, min_pairs).unwrap_or((f64::NAN, 0));
    Ok(Sync { offset_s: offset, score, samples })
}

/// The vertex, in samples from the middle one, of the least-squares parabola through
/// equally spaced values; None if they do not curve downwards or a value is missing.
fn parabola_vertex(y: &[f64]) -> Option<f64> {
    if y.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let h = (y.len() / 2) as f64;
    // Normal equations of y = a + b·x + c·x² on symmetric x: b and c decouple from a's odd part.
    let xs: Vec<f64> = (0..y.len()).map(|k| k as f64 - h).collect();
    let (s0, s2, s4) =
        (y.len() as f64, xs.iter().map(|x| x * x).sum::<f64>(), xs.iter().map(|x| x.powi(4)).sum::<f64>());
    let (sy, sxy, sx2y) = (
        y.iter().sum::<f64>(),
        xs.iter().zip(y).map(|(x, v)| x * v).sum::<f64>(),
        xs.iter().zip(y).map(|(x, v)| x * x * v).sum::<f64>(),
    );
    let b = sxy / s2;
    let c = (s0 * sx2y - s2 * sy) / (s0 * s4 - s2 * s2);
    (c < 0.0).then(|| (-b / (2.0 * c)).clamp(-h, h))
}

/// The time of the first tilt away from the series' first rotation by more than
/// `threshold_deg`: the top of that excursion, refined by a parabola through its three
/// highest samples. Returns (time, peak angle in degrees).
fn first_tilt_peak(series: &[Rotation], threshold_deg: f64) -> Option<(f64, f64)> {
    let first = series.first()?.1;
    let angle: Vec<f64> = series.iter().map(|s| s.1.angle_to(&first).to_degrees()).collect();
    let start = angle.iter().position(|a| *a > threshold_deg)?;
    let end = start + angle[start..].iter().position(|a| *a <= threshold_deg).unwrap_or(angle.len() - start);
    let k = (start..end).max_by(|a, b| angle[*a].total_cmp(&angle[*b]))?;
    if k == 0 || k + 1 >= series.len() {
        return Some((series[k].0, angle[k]));
    }
    let (y0, y1, y2) = (angle[k - 1], angle[k], angle[k + 1]);
    let denom = y0 - 2.0 * y1 + y2;
    let shift = if denom < 0.0 { (0.5 * (y0 - y2) / denom).clamp(-1.0, 1.0) } else { 0.0 };
    // Samples may be unevenly spaced (a lost frame): interpolate the time on the side taken.
    let t = if shift >= 0.0 {
        series[k].0 + shift * (series[k + 1].0 - series[k].0)
    } else {
        series[k].0 + shift * (series[k].0 - series[k - 1].0)
    };
    Some((t, y1))
}

/// The seed's synchronisation: the first forward tilt beyond `threshold_deg` in each series,
/// peaks matched.
pub fn by_tilt(cam: &[Rotation], mocap: &Regular, threshold_deg: f64) -> Result<Sync, String> {
    let (tc, peak) = first_tilt_peak(cam, threshold_deg).ok_or_else(|| format!("the camera never sees the board tilt by more than {threshold_deg}° from its first pose: no synchronisation gesture"))?;
    let moc: Vec<Rotation> =
        mocap.poses.iter().enumerate().filter_map(|(k, p)| p.map(|p| (mocap.time(k), p.rotation))).collect();
    let (tm, _) = first_tilt_peak(&moc, threshold_deg).ok_or_else(|| {
        format!("motion capture never sees the board tilt by more than {threshold_deg}° from its first pose")
    })?;
    Ok(Sync { offset_s: tm - tc, score: peak, samples: cam.len() })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Isometry3, Translation3, Vector3};

    /// A board rotating irregularly (three incommensurate sines), seen by a 30 Hz camera from
    /// another frame (fixed rotations on both sides) and by 300 Hz motion capture that started
    /// 1.2345 s earlier. Correlation recovers the offset to 0.2 ms noise-free, 2 ms with 0.3°
    /// of camera noise (the step angles then carry ~0.4° of noise against steps of ~2°);
    /// the tilt peak to within a third of a frame period.
    #[test]
    fn both_methods_find_a_known_offset() {
        let truth = 1.2345;
        let rot = |t: f64| {
            let pulse = 35f64.to_radians() * (-((t - 2.0) / 0.25).powi(2)).exp();
            let wave = ((t - 3.5).clamp(0.0, 1.0) * std::f64::consts::PI / 2.0).sin().powi(2);
            UnitQuaternion::from_euler_angles(
                pulse + wave * 0.4 * (1.3 * t).sin(),
                wave * 0.5 * (0.7 * t + 1.0).sin(),
                wave * 0.6 * (2.9 * t).sin(),
            )
        };
        let mocap = Regular {
            t0: 0.0,
            dt: 1.0 / 300.0,
            poses: (0..300 * 40)
                .map(|k| Some(Isometry3::from_parts(Translation3::identity(), rot(k as f64 / 300.0 - truth))))
                .collect(),
        };
        let a = UnitQuaternion::from_euler_angles(0.3, -1.2, 2.0);
        let b = UnitQuaternion::from_euler_angles(-0.1, 0.05, 0.2);
        let mut rng = crate::maths::rng::Rng::new(7, 0);
        for (noise_deg, tol) in [(0.0f64, 2e-4), (0.3, 2e-3)] {
            let cam: Vec<Rotation> = (0..900)
                .map(|i| {
                    let t = i as f64 / 30.0;
                    let n = Vector3::new(rng.normal(), rng.normal(), rng.normal()) * noise_deg.to_radians();
                    (t, a * rot(t) * b * UnitQuaternion::from_scaled_axis(n))
                })
                .collect();
            let s = by_correlation(&cam, 1.0 / 30.0, &mocap, (-5.0, 10.0)).unwrap();
            assert!((s.offset_s - truth).abs() < tol, "noise {noise_deg}°: offset {} against {truth}", s.offset_s);
            assert!(s.score > 0.9);
            let t = by_tilt(&cam, &mocap, 15.0).unwrap();
            assert!((t.offset_s - truth).abs() < 0.011, "tilt: {} against {truth}", t.offset_s);
        }
    }

    /// The summed arc of a steady turn (0.5 rad/s about one axis) over an interval is the
    /// rate times its length, between samples too; an interval over a missing sample, or
    /// past the end, has none.
    #[test]
    fn the_summed_arc_is_the_angle_turned_and_stops_at_holes() {
        let (dt, rate) = (0.01, 0.5);
        let mut poses: Vec<Option<Isometry3<f64>>> = (0..200)
            .map(|k| {
                Some(Isometry3::from_parts(
                    Translation3::identity(),
                    UnitQuaternion::from_euler_angles(0.0, 0.0, rate * k as f64 * dt),
                ))
            })
            .collect();
        poses[150] = None;
        let turned = Turned::of(&Regular { t0: 1.0, dt, poses });
        for (a, b) in [(1.0, 1.5), (1.123, 1.4567), (1.0034, 1.0071)] {
            let got = turned.between(a, b).unwrap();
            assert!((got - rate * (b - a)).abs() < 1e-9, "{a}..{b}: {got} against {}", rate * (b - a));
        }
        assert_eq!(turned.between(2.45, 2.52), None, "across the hole at 2.50 s");
        assert_eq!(turned.between(2.50, 2.52), None, "from the hole");
        assert!(turned.between(2.515, 2.6).is_some(), "after the hole");
        assert_eq!(turned.between(2.9, 3.1), None, "past the end");
        assert_eq!(turned.between(0.9, 1.1), None, "before the start");
    }
}
