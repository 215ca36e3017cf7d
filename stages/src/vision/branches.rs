//! Continuity for the planar ambiguity. A plane seen from afar has two poses that reproject
//! almost equally well, related by a reflection about the line of sight; on a small board at
//! 4 m they are ~20° apart and noise alone picks the wrong one in one frame of ten. One frame
//! cannot tell them apart, a video can: the two branches move smoothly, and the true one
//! reprojects better on average. So each branch keeps a running cost, the decayed sum of its
//! frames' reprojection χ² (SSE / σ̂²), and the branch with the lower cost wins.

use nalgebra::Matrix3;

use crate::maths::geometry::angle_between;

/// Candidates closer than this are at the fold: the same pose, as far as continuity can tell.
const FOLD_RAD: f64 = 0.07;

/// A frame whose worse candidate has this many times the other's sum of squared residuals
/// (twice the RMS) decides by itself.
const CLEAR_RATIO: f64 = 4.0;

/// One branch: its latest rotation and its cost.
#[derive(Debug, Clone, Copy)]
struct Branch {
    r: Matrix3<f64>,
    cost: f64,
}

pub struct Branches {
    /// How long a branch's past counts (the decay time), and the gap after which it is forgotten.
    memory_s: f64,
    state: Option<([Branch; 2], f64)>,
}

impl Branches {
    pub fn new(memory_s: f64) -> Branches {
        Branches { memory_s, state: None }
    }

    /// Chooses between two candidates, rotations with their sums of squared residuals, given
    /// σ̂² per coordinate. Returns the index of the chosen one. Without memory, the lower SSE.
    pub fn choose(&mut self, t_s: f64, r: [Matrix3<f64>; 2], sse: [f64; 2], sigma2: f64) -> usize {
        let chi2 = sse.map(|s| s / sigma2.max(1e-12));
        let lower = if chi2[0] <= chi2[1] { 0 } else { 1 };
        if self.memory_s <= 0.0 {
            return lower;
        }
        // Near the fold, where the two poses meet, which is which cannot be followed; both
        // are nearly right there, so the branches start afresh. And a frame that tells the
        // two apart by itself overrules any history (the history may be of another view).
        let clear = sse[1 - lower] > CLEAR_RATIO * sse[lower];
        if angle_between(&r[0], &r[1]) < FOLD_RAD || clear {
            self.state = None;
        }
        // map[k]: the candidate that continues branch k.
        let (branches, map) = match self.state {
            Some((b, t_last)) if t_s > t_last && t_s - t_last <= self.memory_s => {
                let decay = (-(t_s - t_last) / self.memory_s).exp();
                // The candidates continue the branches they are nearer to, as a pair.
                let straight = angle_between(&b[0].r, &r[0]) + angle_between(&b[1].r, &r[1]);
                let crossed = angle_between(&b[0].r, &r[1]) + angle_between(&b[1].r, &r[0]);
                let map = if straight <= crossed { [0, 1] } else { [1, 0] };
                let next = |k: usize| Branch { r: r[map[k]], cost: decay * b[k].cost + chi2[map[k]] };
                ([next(0), next(1)], map)
            }
            _ => ([Branch { r: r[0], cost: chi2[0] }, Branch { r: r[1], cost: chi2[1] }], [0, 1]),
        };
        self.state = Some((branches, t_s));
        if clear {
            return lower;
        }
        map[if branches[0].cost <= branches[1].cost { 0 } else { 1 }]
    }

    /// A frame with one pose only (a clear view): both branches restart from it.
    pub fn reset(&mut self) {
        self.state = None;
    }
}
