//! Trajectory comparison as evo does it (`evo_ape tum REF EST -a --t_max_diff S`), so that
//! posewatch's figures and evo's agree: TUM files, evo's nearest-timestamp association, the
//! closed-form SE(3) alignment of Umeyama (1991); the statistics are `maths::trajectory_error`'s.

use nalgebra::{Isometry3, Matrix3, Quaternion, Translation3, UnitQuaternion, Vector3};

/// A TUM trajectory: times (s), positions (m) and orientations (APE on translation uses
/// only the positions; the relative pose error uses both).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Trajectory {
    pub t: Vec<f64>,
    pub p: Vec<Vector3<f64>>,
    pub q: Vec<UnitQuaternion<f64>>,
}

impl Trajectory {
    /// The `i`-th pose, body to world.
    pub fn pose(&self, i: usize) -> Isometry3<f64> {
        Isometry3::from_parts(Translation3::from(self.p[i]), self.q[i])
    }
}

/// Reads `t tx ty tz qx qy qz qw` lines; `#` comments and blank lines are skipped. An error
/// names the line and what was expected.
pub fn read_tum(name: &str, text: &str) -> Result<Trajectory, String> {
    let mut traj = Trajectory::default();
    for (k, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let v: Vec<f64> =
            line.split_whitespace().map(str::parse).collect::<Result<_, _>>().map_err(|_| {
                format!("{name}:{}: expected 8 numbers `t tx ty tz qx qy qz qw`, found `{line}`", k + 1)
            })?;
        if v.len() != 8 {
            return Err(format!("{name}:{}: expected 8 numbers `t tx ty tz qx qy qz qw`, found {}", k + 1, v.len()));
        }
        let q = Quaternion::new(v[7], v[4], v[5], v[6]);
        if !(q.norm() > 1e-9) {
            return Err(format!("{name}:{}: the quaternion qx qy qz qw is zero, expected a rotation", k + 1));
        }
        traj.t.push(v[0]);
        traj.p.push(Vector3::new(v[1], v[2], v[3]));
        // As evo reads it: normalised.
        traj.q.push(UnitQuaternion::from_quaternion(q));
    }
    if traj.t.is_empty() {
        return Err(format!("{name}: no poses (expected TUM lines `t tx ty tz qx qy qz qw`)"));
    }
    Ok(traj)
}

/// evo's association: the trajectory with fewer poses is walked, and each of its times is
/// matched to the nearest time of the other if within `max_diff` (ties to the earlier).
/// Returns index pairs (reference, estimate).
pub fn associate(reference: &[f64], estimate: &[f64], max_diff: f64) -> Vec<(usize, usize)> {
    let second_longer = estimate.len() > reference.len();
    let (short, long) = if second_longer { (reference, estimate) } else { (estimate, reference) };
    let sorted = long.windows(2).all(|w| w[1] >= w[0]);
    let mut pairs = Vec::new();
    for (i, &s) in short.iter().enumerate() {
        let best = if sorted {
            if s < long[0] - max_diff || s > long[long.len() - 1] + max_diff {
                continue;
            }
            let j = long.partition_point(|&x| x <= s).min(long.len() - 1);
            let ub = long[j] - s;
            let lb = if j > 0 { s - long[j - 1] } else { f64::INFINITY };
            if ub <= max_diff && ub < lb {
                j
            } else if lb <= max_diff && lb <= ub {
                j - 1
            } else {
                continue;
            }
        } else {
            let j = (0..long.len()).min_by(|&a, &b| (long[a] - s).abs().total_cmp(&(long[b] - s).abs())).unwrap_or(0);
            if (long[j] - s).abs() > max_diff {
                continue;
            }
            j
        };
        pairs.push(if second_longer { (i, best) } else { (best, i) });
    }
    pairs
}

/// The rigid motion (and, with `with_scale`, the scale) that best maps `x` onto `y` in the
/// least-squares sense: y ≈ c·R·x + t (Umeyama 1991, as evo implements it).
pub fn umeyama(x: &[Vector3<f64>], y: &[Vector3<f64>], with_scale: bool) -> (Matrix3<f64>, Vector3<f64>, f64) {
    let n = x.len() as f64;
    let mean = |v: &[Vector3<f64>]| v.iter().sum::<Vector3<f64>>() / n;
    let (mx, my) = (mean(x), mean(y));
    let sigma_x = x.iter().map(|p| (p - mx).norm_squared()).sum::<f64>() / n;
    let cov = x.iter().zip(y).map(|(a, b)| (b - my) * (a - mx).transpose()).sum::<Matrix3<f64>>() / n;
    let svd = cov.svd(true, true);
    let (u, v_t) = (svd.u.unwrap_or_else(Matrix3::identity), svd.v_t.unwrap_or_else(Matrix3::identity));
    let mut s = Matrix3::identity();
    if u.determinant() * v_t.determinant() < 0.0 {
        s[(2, 2)] = -1.0;
    }
    let r = u * s * v_t;
    let c = if with_scale { (Matrix3::from_diagonal(&svd.singular_values) * s).trace() / sigma_x } else { 1.0 };
    (r, my - c * r * mx, c)
}
