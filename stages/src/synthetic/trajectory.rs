//! Scripted board motion for synthetic sequences: the exact pose at every frame, and which
//! frames have the board absent or partly hidden, so that what the pipeline measures can be
//! checked against the truth. Every frame is a pure function of (script, index): a frame
//! renders the same whether it is the first one asked for or the thousandth.

use nalgebra::{Isometry3, Matrix3, Vector3};

use crate::maths::geometry::matrix_from_euler;
use crate::maths::rng::Rng;
use crate::vision::board::Board;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Trajectory {
    /// A board under a hovering drone, 1.0–1.6 m from the camera, swaying a little.
    Hover,
    /// The board turning ±40° in yaw while it drifts across the view.
    Orbit,
    /// A board held in a hand and waved around: slow wandering with a fast tremor.
    Handheld,
    /// Independent random poses, frame by frame, anywhere in view between `near` and `far`,
    /// tilted up to `max_tilt_deg` and turned any way in its own plane.
    Random,
    /// An accuracy-study session as the seed recorded one: the board held still, tilted
    /// forward once at 1.2 s (the synchronisation signal), then from 2.5 s waved by hand
    /// across the view, between `near` and `far`, turned up to about 30° each way.
    Study,
    /// The board under the simulated drone of [`crate::synthetic::quad_sim`] (its true pose), seen from
    /// the camera below it in the standard [`crate::synthetic::scene::Scene`].
    Flight,
}

/// Each trajectory as a graph file and the command line name it; the first is the default.
pub const TRAJECTORIES: &[(&str, Trajectory)] = &[
    ("hover", Trajectory::Hover),
    ("orbit", Trajectory::Orbit),
    ("handheld", Trajectory::Handheld),
    ("random", Trajectory::Random),
    ("study", Trajectory::Study),
    ("flight", Trajectory::Flight),
];

/// A rectangle in board coordinates (m), in front of the board: a hand, a leg, a cable.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Occluder {
    pub x: [f64; 2],
    pub y: [f64; 2],
}

impl Occluder {
    pub fn covers(&self, p: [f64; 2]) -> bool {
        p[0] >= self.x[0] && p[0] < self.x[1] && p[1] >= self.y[0] && p[1] < self.y[1]
    }
}

/// What one frame shows.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Shot {
    pub t_s: f64,
    /// T_camera_board, or None for a frame without the board.
    pub pose: Option<(Matrix3<f64>, Vector3<f64>)>,
    pub occluder: Option<Occluder>,
}

/// A whole synthetic sequence, as a function of the frame index.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Script {
    pub trajectory: Trajectory,
    pub board: Board,
    pub fps: f64,
    /// Distance range of the random trajectory, metres; the others scale theirs to `near`.
    pub near_m: f64,
    pub far_m: f64,
    /// Half the field of view as tangents (x, y), so random poses stay mostly in view.
    pub half_fov: [f64; 2],
    /// Largest tilt of the random trajectory's board away from facing the camera, degrees.
    pub max_tilt_deg: f64,
    /// Share of frames without the board, and of frames with part of it hidden.
    pub absent: f64,
    pub occlusion: f64,
    pub seed: u64,
    /// The flight trajectory's camera, T_launch_camera; None: the standard scene's.
    pub post: Option<Isometry3<f64>>,
    /// How much the camera's post shakes: the RMS of its rotation, degrees (0: still).
    pub vibration_deg: f64,
    /// How the flight trajectory's drone hovers (its attitude loop's rocking).
    pub hover: crate::synthetic::quad_sim::Hover,
}

/// Sines per axis of the post's shake, and the band they are drawn from, Hz: a mast's or a
/// tripod's first modes, excited by wind and rotor wash.
const SHAKE_SINES: usize = 4;
const SHAKE_HZ: [f64; 2] = [6.0, 40.0];

impl Script {
    pub fn shot(&self, index: u64) -> Shot {
        let t_s = index as f64 / self.fps;
        let mut rng = Rng::new(self.seed, index);
        if rng.uniform() < self.absent {
            return Shot { t_s, pose: None, occluder: None };
        }
        let (centre, euler_deg) = self.centre_and_attitude(t_s, &mut rng);
        let r = matrix_from_euler(euler_deg.map(f64::to_radians));
        let t = centre - r * Vector3::from(self.board.centre());
        let occluder = (rng.uniform() < self.occlusion).then(|| self.occluder(&mut rng));
        Shot { t_s, pose: Some(self.shaken(t_s, (r, t))), occluder }
    }

    /// T_camera_board as the camera on its shaking post sees it at `t_s`: the camera turned
    /// by the shake's inverse, so the board by the shake.
    fn shaken(&self, t_s: f64, (r, t): (Matrix3<f64>, Vector3<f64>)) -> (Matrix3<f64>, Vector3<f64>) {
        match self.shake(t_s) {
            Some(q) => (q * r, q * t),
            None => (r, t),
        }
    }

    /// The post's rotation at `t_s`: per axis a sum of [`SHAKE_SINES`] sines of frequencies
    /// and phases drawn once for the session (from the seed), RMS `vibration_deg` in all
    /// (each sine's amplitude v/√(3·SHAKE_SINES/2)). None for a still post.
    pub fn shake(&self, t_s: f64) -> Option<Matrix3<f64>> {
        if self.vibration_deg <= 0.0 {
            return None;
        }
        let mut rng = Rng::new(self.seed, 0x5045_5354);
        let amplitude = self.vibration_deg.to_radians() / (3.0 * SHAKE_SINES as f64 / 2.0).sqrt();
        let mut w = Vector3::zeros();
        for axis in 0..3 {
            for _ in 0..SHAKE_SINES {
                let hz = SHAKE_HZ[0] + (SHAKE_HZ[1] - SHAKE_HZ[0]) * rng.uniform();
                let phase = std::f64::consts::TAU * rng.uniform();
                w[axis] += amplitude * (std::f64::consts::TAU * hz * t_s + phase).sin();
            }
        }
        Some(nalgebra::Rotation3::new(w).into_inner())
    }

    /// T_camera_board at any time, before the first frame too, for the trajectories that are
    /// smooth functions of time (all but `random`): what motion capture records.
    pub fn pose_at(&self, t_s: f64) -> Option<(Matrix3<f64>, Vector3<f64>)> {
        if self.trajectory == Trajectory::Random {
            return None;
        }
        let (centre, euler_deg) = self.centre_and_attitude(t_s, &mut Rng::new(0, 0));
        let r = matrix_from_euler(euler_deg.map(f64::to_radians));
        Some(self.shaken(t_s, (r, centre - r * Vector3::from(self.board.centre()))))
    }

    /// How the board moves at `t_s`, in the camera's frame: its angular velocity (rad/s) and
    /// its centre's velocity (m/s), by central differences over ±1 ms (the trajectories'
    /// fastest parts, the post's shake at up to 40 Hz, change over 25 ms). None for `random`.
    pub fn velocity_at(&self, t_s: f64) -> Option<(Vector3<f64>, Vector3<f64>)> {
        const H: f64 = 1e-3;
        let ((r0, t0), (r1, t1)) = (self.pose_at(t_s - H)?, self.pose_at(t_s + H)?);
        let turn = nalgebra::Rotation3::from_matrix_unchecked(r1 * r0.transpose()).scaled_axis();
        let c = Vector3::from(self.board.centre());
        Some((turn / (2.0 * H), ((r1 * c + t1) - (r0 * c + t0)) / (2.0 * H)))
    }

    /// The board centre in camera coordinates and its roll, pitch, yaw in degrees.
    fn centre_and_attitude(&self, t: f64, rng: &mut Rng) -> (Vector3<f64>, [f64; 3]) {
        let s = |period: f64, phase: f64| (std::f64::consts::TAU * t / period + phase).sin();
        let d = self.near_m;
        match self.trajectory {
            Trajectory::Hover => (
                Vector3::new(0.12 * s(7.0, 0.0), 0.07 * s(5.0, 1.0), d + 0.3 + 0.25 * s(11.0, 0.5)),
                [10.0 * s(6.0, 0.3), 10.0 * s(8.0, 1.2), 15.0 * s(9.0, 0.0)],
            ),
            Trajectory::Orbit => (
                Vector3::new(0.2 * s(10.0, 0.0), 0.05 * s(6.0, 0.0), d + 0.5 + 0.2 * s(13.0, 0.0)),
                [5.0 * s(7.0, 0.0), 40.0 * s(10.0, 0.7), 10.0 * s(9.0, 0.0)],
            ),
            Trajectory::Handheld => {
                // Slow wandering (periods of seconds) plus a tremor near 8 Hz, 1–2 mm and 0.3°.
                let tremor = |k: f64| (std::f64::consts::TAU * 8.3 * t + k).sin();
                let hand = Hand::of(self.seed, self.near_m, self.far_m);
                let tau = hand.pace(t);
                let w = |d: usize| {
                    hand.sways[d]
                        .iter()
                        .map(|c| c.amplitude * (std::f64::consts::TAU * tau / c.period_s + c.phase).sin())
                        .sum::<f64>()
                };
                (
                    Vector3::new(
                        w(0) + 0.002 * tremor(0.0),
                        w(1) + 0.002 * tremor(1.3),
                        hand.depth_m + w(2) + 0.001 * tremor(2.1),
                    ),
                    [w(3) + 0.3 * tremor(0.7), w(4) + 0.3 * tremor(2.9), w(5)],
                )
            }
            Trajectory::Random => {
                let z = self.near_m + (self.far_m - self.near_m) * rng.uniform();
                let x = z * self.half_fov[0] * 0.8 * rng.signed();
                let y = z * self.half_fov[1] * 0.8 * rng.signed();
                // A tilt about a random axis in the board plane, uniform over the cap of
                // directions within max_tilt_deg; then any in-plane turn.
                let tilt = self.max_tilt_deg * rng.uniform().sqrt();
                let axis = 360.0 * rng.uniform();
                let (roll, pitch) = (tilt * axis.to_radians().cos(), tilt * axis.to_radians().sin());
                (Vector3::new(x, y, z), [roll, pitch, 360.0 * rng.uniform() - 180.0])
            }
            Trajectory::Flight => {
                let (ned, rpy) = self.hover.truth(t.max(0.0));
                let scene = crate::synthetic::scene::Scene::standard(&self.board);
                let scene =
                    crate::synthetic::scene::Scene { launch_camera: self.post.unwrap_or(scene.launch_camera), ..scene };
                let cb = scene.camera_board(&crate::synthetic::scene::launch_body(ned, rpy));
                let centre = cb * nalgebra::Point3::from(Vector3::from(self.board.centre()));
                let e = crate::maths::geometry::six(&cb);
                (centre.coords, [e[3], e[4], e[5]])
            }
            Trajectory::Study => {
                // Still, the tilt at 1.2 s, then the waving fades in over 2.5–4 s (smoothly:
                // a jump would be a false synchronisation signal). The waving sweeps like a
                // triangle wave with rounded turns, so that every part of each range is
                // visited about equally (a sine dwells at its ends), as the error model's
                // uniform training set needs.
                let wave = ((t - 2.5) / 1.5).clamp(0.0, 1.0);
                let wave = (wave * std::f64::consts::FRAC_PI_2).sin().powi(2);
                // Another seed is another path through the same ranges: the waves' phases move
                // (by nothing for the default seed, 1).
                let shift = (self.seed.wrapping_sub(1) % 1000) as f64 * 0.77;
                let tri = |period: f64, phase: f64| (0.97 * s(period, phase + shift * period)).asin() / 0.97f64.asin();
                let tilt = 35.0 * (-((t - 1.2) / 0.25).powi(2)).exp();
                let tremor = |k: f64| (std::f64::consts::TAU * 8.3 * t + k).sin();
                let z = (self.near_m + self.far_m) / 2.0 + wave * (self.far_m - self.near_m) / 2.0 * tri(8.9, 0.9);
                let x = wave * z * self.half_fov[0] * 0.4 * tri(6.1, 0.2);
                let y = wave * z * self.half_fov[1] * 0.35 * tri(4.7, 2.0);
                (
                    Vector3::new(x + 0.001 * tremor(0.0), y + 0.001 * tremor(1.3), z),
                    [
                        tilt + wave * 25.0 * tri(5.3, 0.0) + 0.2 * tremor(0.7),
                        wave * 28.0 * tri(7.1, 1.4) + 0.2 * tremor(2.9),
                        wave * 30.0 * tri(9.7, 0.6),
                    ],
                )
            }
        }
    }

    /// A bar across 25–50 % of the board, from one of its four sides.
    fn occluder(&self, rng: &mut Rng) -> Occluder {
        let sq = self.board.square_m;
        // The printed area, margins excluded: squares from -1 to cols (rows) in corner units.
        let (x0, x1) = (-sq, self.board.cols as f64 * sq);
        let (y0, y1) = (-sq, self.board.rows as f64 * sq);
        let share = 0.25 + 0.25 * rng.uniform();
        let big = 10.0;
        match (4.0 * rng.uniform()) as u32 {
            0 => Occluder { x: [x0 - big, x0 + share * (x1 - x0)], y: [y0 - big, y1 + big] },
            1 => Occluder { x: [x1 - share * (x1 - x0), x1 + big], y: [y0 - big, y1 + big] },
            2 => Occluder { x: [x0 - big, x1 + big], y: [y0 - big, y0 + share * (y1 - y0)] },
            _ => Occluder { x: [x0 - big, x1 + big], y: [y1 - share * (y1 - y0), y1 + big] },
        }
    }
}

/// One sine of a hand's wandering: amplitude (m or deg), period (s), phase (rad).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Sway {
    amplitude: f64,
    period_s: f64,
    phase: f64,
}

/// How a hand waves the board: per dimension (x, y, z offset, roll, pitch, yaw) a sum of
/// slow sines, run at the hand's own pace.
struct Hand {
    sways: [[Sway; 3]; 6],
    /// The board's mean distance, m; the z sways are about it.
    depth_m: f64,
    /// The pace: the sines run at 1 + pause·sin(2πt / pause_period_s) of real time, so the
    /// hand lingers on some poses and sweeps fast through others.
    pause: f64,
    pause_period_s: f64,
}

impl Hand {
    /// Seed 1 is the path this trajectory always had (the benchmarks' videos: one or two
    /// sines a dimension at a steady pace, filling each range from end to end). Any other
    /// seed is another hand, as a person waves one: each dimension's span split over three
    /// sines of its own periods (2.5–12 s) and phases, at a pace that lingers and rushes
    /// (0.15–1.85× every 3–6 s), between `near_m` and `far_m`. The middle of each range is
    /// visited often and its ends rarely, and some poses are swept through in a few frames:
    /// not a uniform session.
    fn of(seed: u64, near_m: f64, far_m: f64) -> Hand {
        let sway = |amplitude: f64, period_s: f64, phase: f64| Sway { amplitude, period_s, phase };
        let none = sway(0.0, 1.0, 0.0);
        if seed == 1 {
            let sways = [
                [sway(0.25, 6.1, 0.2), sway(0.08, 2.3, 1.0), none],
                [sway(0.15, 4.7, 2.0), sway(0.05, 1.9, 0.4), none],
                [sway(0.3, 8.9, 0.9), none, none],
                [sway(25.0, 5.3, 0.0), none, none],
                [sway(30.0, 7.1, 1.4), none, none],
                [sway(40.0, 9.7, 0.6), none, none],
            ];
            return Hand { sways, depth_m: near_m + 0.4, pause: 0.0, pause_period_s: 1.0 };
        }
        let mut rng = Rng::new(seed, u64::MAX);
        let spans = [0.33, 0.2, (far_m - near_m) / 2.0, 25.0, 30.0, 40.0];
        let sways = spans.map(|span| {
            let weights: [f64; 3] = std::array::from_fn(|_| 0.3 + rng.uniform());
            let total: f64 = weights.iter().sum();
            weights.map(|w| sway(span * w / total, 2.5 + 9.5 * rng.uniform(), std::f64::consts::TAU * rng.uniform()))
        });
        Hand { sways, depth_m: (near_m + far_m) / 2.0, pause: 0.85, pause_period_s: 3.0 + 3.0 * rng.uniform() }
    }

    /// The hand's own time at real time `t`: the integral of its pace.
    fn pace(&self, t: f64) -> f64 {
        let w = std::f64::consts::TAU / self.pause_period_s;
        t + self.pause * (1.0 - (w * t).cos()) / w
    }
}

#[cfg(test)]
mod tests {
    //! The post's shake against its definition: a rotation of RMS `vibration_deg`, in the
    //! 6–40 Hz band, and the same in a frame's shot as in the motion between frames.
    use super::*;

    fn script(vibration_deg: f64) -> Script {
        let board = Board::parse("4x5", 0.1, false).unwrap();
        Script {
            trajectory: Trajectory::Handheld,
            board,
            fps: 30.0,
            near_m: 1.3,
            far_m: 2.3,
            half_fov: [0.58, 0.43],
            max_tilt_deg: 50.0,
            absent: 0.0,
            occlusion: 0.0,
            seed: 3,
            post: None,
            vibration_deg,
            hover: crate::synthetic::quad_sim::Hover::SWAYING,
        }
    }

    /// Over 20 s the shake's angle has an RMS within 5 % of the 0.2° asked (the sines' cross
    /// terms average out over > 100 periods of the slowest beat), its rate an RMS between what
    /// all-6 Hz and all-40 Hz sines would give, and a frame shows the motion's pose.
    #[test]
    fn the_post_shakes_by_its_rms_in_its_band() {
        let (still, shaking) = (script(0.0), script(0.2));
        assert!(still.shake(1.0).is_none());
        let (mut angle2, mut rate2, n) = (0.0, 0.0, 20_000);
        for k in 0..n {
            let t = k as f64 * 1e-3;
            let (a, b) = (still.pose_at(t).unwrap(), shaking.pose_at(t).unwrap());
            angle2 += crate::maths::geometry::angle_between(&a.0, &b.0).powi(2);
            let q = |t: f64| nalgebra::Rotation3::from_matrix_unchecked(shaking.shake(t).unwrap());
            rate2 += ((q(t + 1e-4) * q(t - 1e-4).inverse()).angle() / 2e-4).powi(2);
        }
        let (rms, rate) = ((angle2 / n as f64).sqrt().to_degrees(), (rate2 / n as f64).sqrt().to_degrees());
        assert!((rms / 0.2 - 1.0).abs() < 0.05, "RMS {rms:.4}°, asked 0.2°");
        let tau = std::f64::consts::TAU;
        assert!(
            rate > tau * 6.0 * 0.2 && rate < tau * 40.0 * 0.2,
            "rate RMS {rate:.1}°/s: not within a 6–40 Hz shake of 0.2°"
        );
        for i in [0, 17, 299] {
            let shot = shaking.shot(i).pose.unwrap();
            let at = shaking.pose_at(i as f64 / 30.0).unwrap();
            assert!(
                (shot.0 - at.0).norm() < 1e-12 && (shot.1 - at.1).norm() < 1e-12,
                "frame {i}'s shot is not the motion's pose"
            );
        }
    }
}
