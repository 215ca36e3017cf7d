//! The camera's own poses about the ones a clock fit reads, readable at any time between
//! two frames: what [`crate::flight::offsets`] reads at a shifted time when the drone's
//! estimate is the noisier of the two.
//!
//! Why the camera and not the drone: a fit that reads the drone's track at each camera
//! time + the offset meets other noisy drone samples at each offset it tries, so the sum of
//! their squared noise changes with the offset (by some √(2N) residual variances a
//! dimension), and the clock settles where the noise happens to be small, claiming a few
//! milliseconds (`tools/bench/clock_roughness.py`). Read the other way, the drone's samples
//! stay the same at every offset, and what moves is the camera's pose, which a camera far
//! steadier than the drone gives nearly without noise.

use std::sync::OnceLock;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

use crate::flight::track::{count_until, Observation};

/// Two frames further apart than this are a hole: no pose is made up across it.
pub const CAMERA_GAP_S: f64 = 0.1;

/// Camera poses (T_camera_board) in time order.
#[derive(Default, Clone)]
pub struct CameraTrack {
    times: Vec<f64>,
    poses: Vec<Isometry3<f64>>,
    /// From each pose to the next: the rotation vector (on the right) and the translation.
    /// Reads take every tangent from these, one logarithm a frame, not five a read.
    steps: Vec<Tangent>,
    /// Each interval's slopes at its two frames, in its first frame's tangent space, made at
    /// the first read: a clock's profile reads each interval at a dozen offsets or more, and
    /// making the slopes at every read was a fifth of a live estimate.
    slopes: OnceLock<Vec<(Tangent, Tangent)>>,
}

/// A pose relative to another: rotation vector (turned on the right), translation.
type Tangent = (Vector3<f64>, Vector3<f64>);

impl CameraTrack {
    /// Every pose of `obs` (time order).
    pub fn all(obs: &[Observation]) -> CameraTrack {
        let mut track = CameraTrack::default();
        for o in obs {
            track.push(o.t_s, o.camera_board);
        }
        track
    }

    /// The poses within `half_s` of each of the `picked` ones (indices in time order) of
    /// `n`, `pose(j)` giving pose j's time and T_camera_board: each window once.
    pub fn about(
        picked: impl Iterator<Item = usize>,
        n: usize,
        half_s: f64,
        pose: impl Fn(usize) -> (f64, Isometry3<f64>),
    ) -> CameraTrack {
        let mut track = CameraTrack::default();
        let mut next = 0;
        for i in picked {
            let t = pose(i).0;
            let mut first = i;
            while first > next && pose(first - 1).0 >= t - half_s {
                first -= 1;
            }
            for j in first.max(next)..n {
                let (tj, p) = pose(j);
                if tj > t + half_s {
                    break;
                }
                track.push(tj, p);
                next = j + 1;
            }
        }
        track
    }

    /// Adds a pose after the last (a pose not after it is dropped).
    pub fn push(&mut self, t: f64, pose: Isometry3<f64>) {
        let Some((last_t, last)) = self.times.last().zip(self.poses.last()) else {
            self.times.push(t);
            self.poses.push(pose);
            return;
        };
        if t > *last_t {
            self.slopes = OnceLock::new();
            self.steps.push((
                (last.rotation.inverse() * pose.rotation).scaled_axis(),
                pose.translation.vector - last.translation.vector,
            ));
            self.times.push(t);
            self.poses.push(pose);
        }
    }

    pub fn len(&self) -> usize {
        self.times.len()
    }

    pub fn is_empty(&self) -> bool {
        self.times.is_empty()
    }

    /// Whether every time from `from` to `to` can be read: frames at or beyond both ends and
    /// no hole between.
    pub fn covers(&self, from: f64, to: f64) -> bool {
        let t = &self.times;
        let first = t.partition_point(|x| *x <= from);
        let last = t.partition_point(|x| *x < to);
        if first == 0 || last >= t.len() {
            return false;
        }
        t[first - 1..=last].windows(2).all(|w| w[1] - w[0] <= CAMERA_GAP_S)
    }

    /// T_camera_board at `t`: the cubic (Hermite) between the two frames about `t`, in the
    /// first one's tangent space (the rotation turned on the right), its slope at each frame
    /// that of the parabola through it and its neighbours. The curve and its slope are
    /// continuous across frames: a fit's cost over the clock then has no corner at a frame or
    /// between two (the parabola through the nearest three jumped at the midpoints, and a
    /// refinement stuck there, half a frame off). None outside the track or across a hole.
    pub fn at(&self, t: f64) -> Option<Isometry3<f64>> {
        let times = &self.times;
        let j = count_until(times, t);
        if j == 0 {
            return None;
        }
        if j == times.len() {
            return (t - times[j - 1] <= 1e-9).then_some(self.poses[j - 1]);
        }
        let (a, b) = (j - 1, j);
        let h = times[b] - times[a];
        if h > CAMERA_GAP_S {
            return None;
        }
        let slopes = self.slopes.get_or_init(|| (0..self.steps.len()).map(|a| self.slopes_of(a)).collect());
        let (ma, mb) = slopes[a];
        let xb = self.steps[a];
        let s = (t - times[a]) / h;
        let (h10, h01, h11) = (s * (1.0 - s) * (1.0 - s), s * s * (3.0 - 2.0 * s), s * s * (s - 1.0));
        let r = h10 * h * ma.0 + h01 * xb.0 + h11 * h * mb.0;
        let v = h10 * h * ma.1 + h01 * xb.1 + h11 * h * mb.1;
        Some(self.moved(a, r, v))
    }

    /// The slopes of the interval from frame `a` to the next at its two frames, each from
    /// three frames about it (one-sided at an end or a hole), in frame `a`'s tangent space.
    fn slopes_of(&self, a: usize) -> (Tangent, Tangent) {
        let (times, b) = (&self.times, a + 1);
        let near = |x: usize, y: usize| times[y] - times[x] <= CAMERA_GAP_S;
        let before = (a > 0 && near(a - 1, a)).then(|| a - 1);
        let after = (b + 1 < times.len() && near(b, b + 1)).then_some(b + 1);
        let slope_at = |at: usize| {
            let left = before.map(|p| [p, a, b]);
            let right = after.map(|n| [a, b, n]);
            let nodes = if at == a { left.or(right) } else { right.or(left) };
            self.slope(a, nodes.unwrap_or([a, b, b]), at)
        };
        (slope_at(a), slope_at(b))
    }

    /// The slope at frame `at` of the parabola through frames `nodes` (the line through two
    /// when the last is repeated), in frame `base`'s tangent space: per second.
    fn slope(&self, base: usize, nodes: [usize; 3], at: usize) -> Tangent {
        let times = &self.times;
        let x = nodes.map(|k| self.tangent(base, k));
        let s = nodes.map(|k| times[k]);
        if nodes[1] == nodes[2] {
            let d = s[1] - s[0];
            return ((x[1].0 - x[0].0) / d, (x[1].1 - x[0].1) / d);
        }
        // The derivative of the Lagrange parabola through (s, x) at s_at.
        let t = times[at];
        let w: [f64; 3] = std::array::from_fn(|i| {
            let (j, k) = ((i + 1) % 3, (i + 2) % 3);
            ((t - s[j]) + (t - s[k])) / ((s[i] - s[j]) * (s[i] - s[k]))
        });
        (w[0] * x[0].0 + w[1] * x[1].0 + w[2] * x[2].0, w[0] * x[0].1 + w[1] * x[1].1 + w[2] * x[2].1)
    }

    /// Pose `to` from pose `at`: one frame either side or two after from the steps between
    /// frames (two steps' rotations added: exact for a turn about one axis, and within the
    /// square of a frame's turn otherwise, far below any camera's noise).
    fn tangent(&self, at: usize, to: usize) -> Tangent {
        let step = |k: usize| self.steps[k];
        match to as isize - at as isize {
            0 => (Vector3::zeros(), Vector3::zeros()),
            1 => step(at),
            -1 => (-step(to).0, -step(to).1),
            2 => (step(at).0 + step(at + 1).0, step(at).1 + step(at + 1).1),
            _ => {
                let (p, q) = (&self.poses[at], &self.poses[to]);
                ((p.rotation.inverse() * q.rotation).scaled_axis(), q.translation.vector - p.translation.vector)
            }
        }
    }

    fn moved(&self, at: usize, r: Vector3<f64>, v: Vector3<f64>) -> Isometry3<f64> {
        let p = &self.poses[at];
        Isometry3::from_parts(
            Translation3::from(p.translation.vector + v),
            p.rotation * UnitQuaternion::from_scaled_axis(r),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::maths::geometry::pose;

    /// A board turning at a steady rate about a fixed axis and moving along a parabola,
    /// seen at 30 fps with the 7th frame missing and a hole after 1 s: between frames the
    /// track gives the pose of the motion itself (the rotation exactly, as a steady turn is a
    /// parabola and a line in the tangent space; the position exactly), and nothing across
    /// the hole or beyond the ends.
    #[test]
    fn reads_between_frames_as_the_motion_went() {
        let axis = Vector3::new(0.3, -0.5, 0.8).normalize();
        let truth = |t: f64| {
            let p = pose([0.1 + 0.2 * t - 0.3 * t * t, -0.05, 1.8 + 0.1 * t], [180.0, 10.0, 5.0]);
            Isometry3::from_parts(p.translation, p.rotation * UnitQuaternion::from_scaled_axis(axis * 0.7 * t))
        };
        let mut track = CameraTrack::default();
        for k in (0..30).chain(40..60).filter(|k| *k != 7) {
            let t = k as f64 / 30.0;
            track.push(t, truth(t));
        }
        for t in [0.01, 0.2, 0.2166, 0.241, 0.9, 0.96, 1.34, 1.9] {
            let got = track.at(t).unwrap();
            let want = truth(t);
            let (dp, dr) =
                ((got.translation.vector - want.translation.vector).norm(), got.rotation.angle_to(&want.rotation));
            assert!(dp < 1e-12 && dr < 1e-12, "at {t} s: {dp:e} m, {dr:e} rad off");
        }
        assert!(track.at(1.0).is_none() && track.at(1.2).is_none(), "a pose across the hole");
        assert!(track.at(-0.01).is_none() && track.at(1.97).is_none(), "a pose beyond the ends");
        assert!(track.covers(0.1, 0.9) && !track.covers(0.5, 1.5) && !track.covers(1.4, 2.0));
    }

    /// A track read, then added to, reads as one built whole: the slopes made at the first
    /// read are made again, so the interval before the old end gets the slope its new
    /// neighbour gives it.
    #[test]
    fn a_track_added_to_after_a_read_reads_as_one_built_whole() {
        let at = |k: usize| {
            let t = k as f64 / 30.0;
            (t, pose([0.3 * t * t, 0.1 * t, 1.5], [180.0 + 20.0 * t * t, 5.0 * t, 0.0]))
        };
        let (mut grown, mut whole) = (CameraTrack::default(), CameraTrack::default());
        for k in 0..30 {
            let (t, p) = at(k);
            whole.push(t, p);
            if k < 20 {
                grown.push(t, p);
            }
        }
        let t = at(18).0 + 0.01;
        let before = grown.at(t).unwrap();
        for k in 20..30 {
            let (t, p) = at(k);
            grown.push(t, p);
        }
        for t in [t, at(19).0 + 0.01, at(25).0 + 0.02] {
            assert_eq!(grown.at(t), whole.at(t), "at {t} s");
        }
        assert_ne!(before, grown.at(at(18).0 + 0.01).unwrap(), "frame 20 changes the slope at frame 19");
    }

    /// Windows about every 10th of 100 poses, 0.05 s each way at 30 fps: each pose of a
    /// window once, in order, and none between the windows.
    #[test]
    fn windows_take_each_pose_once() {
        let at = |j: usize| (j as f64 / 30.0, Isometry3::translation(j as f64, 0.0, 0.0));
        let track = CameraTrack::about((0..100).step_by(10), 100, 0.05, at);
        let want: Vec<f64> = (0..100)
            .filter(|j| (0..100).step_by(10).any(|i: usize| (*j as f64 - i as f64).abs() <= 1.5))
            .map(|j| j as f64 / 30.0)
            .collect();
        assert_eq!(track.times, want);
        let dense = CameraTrack::about(0..100, 100, 0.5, at);
        assert_eq!(dense.len(), 100);
    }
}
