//! The errors of one trajectory against another as evo reports them: their statistics, and
//! the relative pose error (`evo_rpe`), how wrong an estimate's motion is over a span,
//! whatever its drift before. For a pair of poses (i, j) of the reference Q and
//! the estimate P, the error pose is E = (Qᵢ⁻¹·Qⱼ)⁻¹·(Pᵢ⁻¹·Pⱼ); its translation's length and
//! its rotation's angle are the errors. The pairs are chosen on the estimate, as evo does
//! (its default), by a span in frames, in metres travelled, or in seconds.

use nalgebra::Isometry3;

/// How far apart the two poses of a pair are.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Delta {
    /// This many poses (evo's `--delta_unit f`).
    Frames(usize),
    /// This path length travelled by the estimate, m (evo's `--delta_unit m`).
    Metres(f64),
    /// This much time, s: posewatch's own, for a drone that hovers (and so travels no path).
    Seconds(f64),
}

impl Delta {
    /// The span, checked: a positive whole number of frames, a positive length or time.
    pub fn new(value: f64, unit: DeltaUnit) -> Result<Delta, String> {
        let positive = value.is_finite() && value > 0.0;
        match unit {
            DeltaUnit::Frames if positive && value.fract() == 0.0 => Ok(Delta::Frames(value as usize)),
            DeltaUnit::Frames => Err(format!("delta {value}: expected a positive whole number of frames")),
            DeltaUnit::Metres if positive => Ok(Delta::Metres(value)),
            DeltaUnit::Seconds if positive => Ok(Delta::Seconds(value)),
            _ => Err(format!("delta {value}: expected a positive span")),
        }
    }

    pub fn value(self) -> f64 {
        match self {
            Delta::Frames(n) => n as f64,
            Delta::Metres(v) | Delta::Seconds(v) => v,
        }
    }
}

/// The unit of a [`Delta`], as the command line names it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DeltaUnit {
    Frames,
    Metres,
    Seconds,
}

/// Each unit as `--unit` names it (evo's letters for the two it has).
pub const DELTA_UNITS: &[(&str, DeltaUnit)] =
    &[("f", DeltaUnit::Frames), ("m", DeltaUnit::Metres), ("s", DeltaUnit::Seconds)];

/// evo's tolerance on a span in all-pairs mode, as a share of the span.
const REL_TOL: f64 = 0.1;

/// The index pairs (i, j) of `estimate` (poses at times `t`) that are `delta` apart:
/// consecutive spans (each pair starts where the last ended), or with `all_pairs` one pair
/// from every pose whose span comes within 10 % of `delta`. As evo's
/// `id_pairs_from_delta`; seconds as metres, with time for path.
pub fn pairs(estimate: &[Isometry3<f64>], t: &[f64], delta: Delta, all_pairs: bool) -> Vec<(usize, usize)> {
    let n = estimate.len();
    match delta {
        Delta::Frames(d) if all_pairs => (0..n.saturating_sub(d)).map(|i| (i, i + d)).collect(),
        Delta::Frames(d) => {
            let ids: Vec<usize> = (0..n).step_by(d).collect();
            ids.windows(2).map(|w| (w[0], w[1])).collect()
        }
        Delta::Metres(d) => by_span(&path_lengths(estimate), d, all_pairs),
        Delta::Seconds(d) => by_span(t, d, all_pairs),
    }
}

/// The path travelled up to each pose, m.
fn path_lengths(poses: &[Isometry3<f64>]) -> Vec<f64> {
    let mut s = 0.0;
    let mut out = Vec::with_capacity(poses.len());
    for (k, p) in poses.iter().enumerate() {
        if k > 0 {
            s += (p.translation.vector - poses[k - 1].translation.vector).norm();
        }
        out.push(s);
    }
    out
}

/// Pairs along a growing measure `s` (path length or time), `d` apart: evo's
/// `filter_pairs_by_path`. Consecutive: the span since the last pair's end is summed step by
/// step until it reaches `d`. All pairs: from each pose, the later one whose span is nearest
/// `d`, kept if within `d`·[`REL_TOL`].
fn by_span(s: &[f64], d: f64, all_pairs: bool) -> Vec<(usize, usize)> {
    if all_pairs {
        let tol = d * REL_TOL;
        let sorted = s.windows(2).all(|w| w[1] >= w[0]);
        return (0..s.len().saturating_sub(1))
            .filter_map(|i| {
                let j = if sorted { nearest_sorted(s, i, d) } else { nearest(s, i, d) }?;
                (((s[j] - s[i]) - d).abs() <= tol).then_some((i, j))
            })
            .collect();
    }
    let mut ids = vec![0];
    let mut span = 0.0;
    for k in 1..s.len() {
        span += s[k] - s[k - 1];
        if span >= d {
            ids.push(k);
            span = 0.0;
        }
    }
    ids.windows(2).map(|w| (w[0], w[1])).collect()
}

/// The later pose whose span from pose `i` is nearest `d`, the first of equally near ones
/// (as numpy's argmin, which evo uses, takes it): a search of every later pose.
fn nearest(s: &[f64], i: usize, d: f64) -> Option<usize> {
    let err = |j: usize| ((s[j] - s[i]) - d).abs();
    (i + 1..s.len()).min_by(|&a, &b| err(a).total_cmp(&err(b)).then(a.cmp(&b)))
}

/// [`nearest`] where `s` never falls (path lengths always; times in order), by bisection:
/// the span less `d` then only grows, so the nearest is the last below `d` or the first at
/// or above it, each taken at the first pose of the same span. An hour's flight has 10⁵ poses;
/// the search of every later pose was 10¹⁰ steps.
fn nearest_sorted(s: &[f64], i: usize, d: f64) -> Option<usize> {
    let gap = |j: usize| (s[j] - s[i]) - d;
    let later = &s[i + 1..];
    let first_with = |below: &dyn Fn(f64) -> bool| i + 1 + later.partition_point(|&x| below((x - s[i]) - d));
    let hi = first_with(&|g| g < 0.0);
    let lo = (hi > i + 1).then(|| {
        let g = gap(hi - 1);
        first_with(&|x| x < g)
    });
    match (lo, (hi < s.len()).then_some(hi)) {
        (Some(lo), Some(hi)) => Some(if gap(lo).abs() <= gap(hi).abs() { lo } else { hi }),
        (lo, hi) => lo.or(hi),
    }
}

/// The relative pose errors of `estimate` against `reference` (pose k of one with pose k of
/// the other) over `pairs`: translation (m) and rotation (degrees), with their statistics.
#[derive(Debug, Clone, PartialEq)]
pub struct Rpe {
    pub pairs: Vec<(usize, usize)>,
    pub translation_m: Vec<f64>,
    pub rotation_deg: Vec<f64>,
}

impl Rpe {
    pub fn of(reference: &[Isometry3<f64>], estimate: &[Isometry3<f64>], pairs: Vec<(usize, usize)>) -> Rpe {
        let errors: Vec<Isometry3<f64>> = pairs
            .iter()
            .map(|&(i, j)| {
                let q = reference[i].inverse() * reference[j];
                let p = estimate[i].inverse() * estimate[j];
                q.inverse() * p
            })
            .collect();
        Rpe {
            translation_m: errors.iter().map(|e| e.translation.vector.norm()).collect(),
            rotation_deg: errors.iter().map(|e| e.rotation.angle().to_degrees()).collect(),
            pairs,
        }
    }

    /// The statistics of the translation and the rotation errors; None without pairs.
    pub fn stats(&self) -> Option<(Stats, Stats)> {
        (!self.pairs.is_empty()).then(|| (stats(&self.translation_m), stats(&self.rotation_deg)))
    }
}

/// Statistics of errors, as evo's APE and RPE report them (std over the population).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Stats {
    pub rmse: f64,
    pub mean: f64,
    pub median: f64,
    pub std: f64,
    pub min: f64,
    pub max: f64,
    pub sse: f64,
}

pub fn stats(e: &[f64]) -> Stats {
    let n = e.len() as f64;
    let mean = e.iter().sum::<f64>() / n;
    let sse = e.iter().map(|x| x * x).sum::<f64>();
    let mut sorted = e.to_vec();
    sorted.sort_by(f64::total_cmp);
    let m = sorted.len();
    let median = if m % 2 == 1 { sorted[m / 2] } else { (sorted[m / 2 - 1] + sorted[m / 2]) / 2.0 };
    Stats {
        rmse: (sse / n).sqrt(),
        mean,
        median,
        std: (e.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n).sqrt(),
        min: sorted[0],
        max: sorted[m - 1],
        sse,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion, Vector3};

    fn at(x: f64, yaw_deg: f64) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(x, 0.0, 0.0),
            UnitQuaternion::from_euler_angles(0.0, 0.0, yaw_deg.to_radians()),
        )
    }

    /// An estimate that moves 1.1 m for every metre and turns 2° more per step than the
    /// reference: by hand, each 1-frame span's error is 0.1 m (rotated, its length is
    /// unchanged) and 2°, whatever the drift before.
    #[test]
    fn a_scaled_turning_estimate_errs_by_what_it_adds_per_span() {
        let reference: Vec<_> = (0..10).map(|k| at(k as f64, 10.0 * k as f64)).collect();
        let estimate: Vec<_> = (0..10).map(|k| at(1.1 * k as f64, 12.0 * k as f64)).collect();
        let t: Vec<f64> = (0..10).map(|k| k as f64 * 0.5).collect();
        let rpe = Rpe::of(&reference, &estimate, pairs(&estimate, &t, Delta::Frames(1), false));
        assert_eq!(rpe.pairs.len(), 9);
        // Pose i of the reference at yaw 10i°, a 1 m step along its own x? No: along the
        // world's x, so the step seen from pose i is turned by −10i°; the estimate's by −12i°.
        // Seen from pose i, the reference's step along the world's x is turned by −10i°
        // (q), the estimate's by −12i° and 10 % longer (p); E = Qrel⁻¹·Prel then moves by
        // R(−10°)·(p − q), of the length |p − q|, and turns by 12° − 10°.
        for (k, (&e, &r)) in rpe.translation_m.iter().zip(&rpe.rotation_deg).enumerate() {
            let i = k as f64;
            let q = Vector3::new((-10f64 * i).to_radians().cos(), (-10f64 * i).to_radians().sin(), 0.0);
            let p = 1.1 * Vector3::new((-12f64 * i).to_radians().cos(), (-12f64 * i).to_radians().sin(), 0.0);
            assert!((e - (p - q).norm()).abs() < 1e-12, "pair {k}: {e} vs {}", (p - q).norm());
            assert!((r - 2.0).abs() < 1e-9, "pair {k}: {r}°");
        }
    }

    /// The bisection finds the pose the search of every later pose finds, on measures with
    /// flat stretches (a drone that stops; equal stamps) and spans that fall between poses
    /// and on them.
    #[test]
    fn bisection_finds_what_the_full_search_finds() {
        let mut rng = crate::maths::rng::Rng::new(5, 0);
        for trial in 0..200 {
            let mut s = vec![0.0];
            for _ in 0..60 {
                let step = if rng.uniform() < 0.3 { 0.0 } else { (10.0 * rng.uniform()).round() / 10.0 };
                s.push(s[s.len() - 1] + step);
            }
            for d in [0.3, 1.0, 2.5, 7.0] {
                for i in 0..s.len() {
                    assert_eq!(nearest_sorted(&s, i, d), nearest(&s, i, d), "trial {trial}, d {d}, from {i}: {s:?}");
                }
            }
        }
    }

    /// Spans in seconds and metres pick the poses a hand count gives.
    #[test]
    fn spans_pick_the_pairs_counted_by_hand() {
        let est: Vec<_> = (0..7).map(|k| at(0.4 * k as f64, 0.0)).collect();
        let t = [0.0, 0.3, 0.6, 1.05, 1.35, 1.65, 2.1];
        // 1 s is reached at the third step of each span: 0.3 + 0.3 + 0.45.
        assert_eq!(pairs(&est, &t, Delta::Seconds(1.0), false), vec![(0, 3), (3, 6)]);
        // 0.4 m a step: 1 m is reached at the third step.
        assert_eq!(pairs(&est, &t, Delta::Metres(1.0), false), vec![(0, 3), (3, 6)]);
        // All pairs within 10 % of 1 s: 0→3, 1→4, 2→5, 3→6 (1.05 s each); from 4 on, the
        // nearest span is 0.75 s or shorter.
        assert_eq!(pairs(&est, &t, Delta::Seconds(1.0), true), vec![(0, 3), (1, 4), (2, 5), (3, 6)]);
        assert_eq!(pairs(&est, &t, Delta::Frames(3), false), vec![(0, 3), (3, 6)]);
        assert_eq!(pairs(&est, &t, Delta::Frames(5), true), vec![(0, 5), (1, 6)]);
        assert!(Delta::new(1.5, DeltaUnit::Frames).is_err());
        assert!(Delta::new(-1.0, DeltaUnit::Metres).is_err());
    }
}
