//! A simulated quadcopter, loitering as in the seed's flight test: 1–2 m from where it took
//! off, its yaw stepping from 0 to 22.5 to 45°, swaying a little. Its own pose estimate is
//! the truth plus a configurable error (a bias, a random-walk drift and white noise per
//! axis, and a GPS-like delay on position), sent as real MAVLink bytes: ATTITUDE at 200 Hz and
//! LOCAL_POSITION_NED at 50 Hz, as a Pixhawk streams them. The truth is a pure function of
//! time, so later stages can be checked against it.

use mavlink::ardupilotmega::{MavFrame, MavMessage, ATTITUDE_DATA, LOCAL_POSITION_NED_DATA, ODOMETRY_DATA};
use mavlink::MavHeader;

use crate::maths::rng::Rng;

/// How the simulated drone's estimate errs, per axis (north, east, down; roll, pitch, yaw).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DroneError {
    pub bias_m: [f64; 3],
    pub bias_deg: [f64; 3],
    /// Random-walk drift, m/√s: after t seconds its σ is this × √t.
    pub drift_m_per_sqrt_s: f64,
    pub noise_m: [f64; 3],
    pub noise_deg: [f64; 3],
    /// How long the noise stays correlated (s): 0, white (a new draw every sample); else a
    /// first-order Gauss–Markov error of that correlation time and the same σ, wandering as
    /// an estimator's error does.
    pub wander_s: f64,
    /// How late the position is: the estimate at t reports the truth at t − delay.
    pub delay_s: f64,
    /// How late the attitude is, likewise: each stream has its own latency.
    pub attitude_delay_s: f64,
    /// What the drone claims of its own uncertainty, as a multiple of its noise σ: 1 claims
    /// right, 0.5 claims half its real σ; 0 sends no claim. Sent as ODOMETRY's pose
    /// covariance with each position.
    pub claim_factor: f64,
    pub seed: u64,
}

impl DroneError {
    /// The truth exactly: no bias, drift, noise or delay.
    pub fn exact(seed: u64) -> DroneError {
        DroneError {
            bias_m: [0.0; 3],
            bias_deg: [0.0; 3],
            drift_m_per_sqrt_s: 0.0,
            noise_m: [0.0; 3],
            noise_deg: [0.0; 3],
            wander_s: 0.0,
            delay_s: 0.0,
            attitude_delay_s: 0.0,
            claim_factor: 0.0,
            seed,
        }
    }
}

/// Three numbers `a,b,c` (an error per axis, as the sim's parameters and `synth` take them).
fn parse_triple(s: &str) -> Result<[f64; 3], String> {
    let bad = || format!("`{s}`: expected three numbers, such as 0.1,0.1,0.2");
    let v: Vec<f64> = s.split(',').map(|x| x.trim().parse::<f64>()).collect::<Result<_, _>>().map_err(|_| bad())?;
    v.try_into().map_err(|_| bad())
}

/// Three numbers `a,b,c` as a graph file writes them (the sim's biases and noises): decoded
/// once, where the graph is read, keeping the text they were written as.
#[derive(Debug, Clone, PartialEq, serde::Deserialize, serde::Serialize)]
#[serde(try_from = "String", into = "String")]
pub struct Triple {
    text: String,
    pub values: [f64; 3],
}

impl Triple {
    /// A triple the code writes (a default).
    pub fn written(text: &str) -> Triple {
        Triple::try_from(text.to_string()).expect("a triple written in the code is three numbers")
    }
}

impl TryFrom<String> for Triple {
    type Error = String;

    fn try_from(text: String) -> Result<Triple, String> {
        Ok(Triple { values: parse_triple(&text)?, text })
    }
}

impl From<Triple> for String {
    fn from(t: Triple) -> String {
        t.text
    }
}

/// How the drone hovers: the seed's slow sway (always), and the rocking of its attitude loop
/// against gusts and the propellers' unevenness (`rocking_deg`, 0 for none): per axis three
/// sines at 1.3–6.1 Hz, where a quadcopter's attitude loop leaves its errors, with amplitudes
/// `rocking_deg` × (0.55, 0.3, 0.15) in roll and pitch and a third of that in yaw. At 4° the
/// roll and pitch rates peak at about 60 and 73 °/s (RMS 25 and 30 °/s), as a small quadcopter's gyros show
/// in a breeze. The position's answer to the rocking (g·tilt/ω², about 1 mm at 2 Hz and 1°)
/// is left out.
///
/// `height_m` is how high the hover point is (the seed flew at 1 and 2 m), and `yaw_deg`, when
/// set, holds the yaw there for the whole flight (one of the seed's conditions per flight)
/// instead of the schedule through 0, 22.5 and 45°.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hover {
    pub rocking_deg: f64,
    pub height_m: f64,
    pub yaw_deg: Option<f64>,
}

impl Default for Hover {
    fn default() -> Hover {
        Hover::SWAYING
    }
}

/// The rocking's sines per axis (roll, pitch, yaw): (share of `rocking_deg`, Hz, phase rad).
const ROCKING: [[(f64, f64, f64); 3]; 3] = [
    [(0.55, 1.3, 0.4), (0.3, 2.9, 2.1), (0.15, 5.3, 4.0)],
    [(0.55, 1.7, 1.3), (0.3, 3.4, 5.2), (0.15, 6.1, 0.7)],
    [(0.18, 1.1, 2.6), (0.1, 2.3, 0.2), (0.05, 4.7, 3.3)],
];

impl Hover {
    /// The seed's hover: the slow sway alone.
    pub const SWAYING: Hover = Hover { rocking_deg: 0.0, height_m: 1.5, yaw_deg: None };

    pub fn check(&self) -> Result<(), String> {
        if !(self.rocking_deg.is_finite() && (0.0..=15.0).contains(&self.rocking_deg)) {
            return Err(format!("rocking {}°: expected 0 to 15 degrees", self.rocking_deg));
        }
        // The camera stands 0.15 m high under the hover point and the board hangs 8 cm under
        // the body; past 4 m a 640×480 camera no longer finds the README's board.
        if !(self.height_m.is_finite() && (0.6..=4.0).contains(&self.height_m)) {
            return Err(format!("hover height {} m: expected 0.6 to 4 m", self.height_m));
        }
        if let Some(y) = self.yaw_deg.filter(|y| !(y.is_finite() && (-180.0..=180.0).contains(y))) {
            return Err(format!("hover yaw {y}°: expected −180 to 180 degrees"));
        }
        Ok(())
    }

    /// The truth at `t` seconds after take-off: NED position (m) and roll, pitch, yaw (rad).
    pub fn truth(&self, t: f64) -> ([f64; 3], [f64; 3]) {
        let (ned, mut rpy) = sway(t, self.height_m, self.yaw_deg);
        if self.rocking_deg > 0.0 {
            for (angle, sines) in rpy.iter_mut().zip(&ROCKING) {
                *angle += sines
                    .iter()
                    .map(|&(share, hz, phase)| {
                        share * self.rocking_deg.to_radians() * (std::f64::consts::TAU * hz * t + phase).sin()
                    })
                    .sum::<f64>();
            }
        }
        (ned, rpy)
    }
}

/// The seed's slow sway about a hover point `height` m up: NED position (m) and roll, pitch,
/// yaw (rad) at `t`, the yaw held at `yaw_deg` or following the seed's schedule.
fn sway(t: f64, height: f64, yaw_deg: Option<f64>) -> ([f64; 3], [f64; 3]) {
    let s = |period: f64, phase: f64| (std::f64::consts::TAU * t / period + phase).sin();
    let ned = [1.5 + 0.10 * s(9.0, 0.0), 0.3 + 0.08 * s(7.0, 1.0), -height + 0.05 * s(11.0, 0.5)];
    let yaw_deg = yaw_deg.unwrap_or_else(|| scheduled_yaw_deg(t));
    let rpy = [2.0 * s(5.0, 0.3), 2.0 * s(6.0, 1.1), yaw_deg].map(f64::to_radians);
    (ned, rpy)
}

/// The seed's yaw: holding 0, 22.5 and 45° for 10 s each, with 2 s turns between, and repeating.
fn scheduled_yaw_deg(t: f64) -> f64 {
    let phase = t.rem_euclid(36.0);
    let step = |a: f64, b: f64, from: f64| a + (b - a) * ((phase - from) / 2.0).clamp(0.0, 1.0);
    if phase < 12.0 {
        step(0.0, 22.5, 10.0)
    } else if phase < 24.0 {
        step(22.5, 45.0, 22.0)
    } else {
        step(45.0, 0.0, 34.0)
    }
}

pub const ATTITUDE_HZ: u64 = 200;
pub const POSITION_EVERY: u64 = 4;

pub struct QuadSim {
    error: DroneError,
    hover: Hover,
    /// The drift so far, and the tick it was last advanced to.
    drift: [f64; 3],
    /// The wandering noise, in units of its σ: roll, pitch, yaw, then north, east, down;
    /// None before its first sample.
    wander: [Option<f64>; 6],
    tick: u64,
    sequence: u8,
}

impl QuadSim {
    pub fn new(error: DroneError, hover: Hover) -> QuadSim {
        QuadSim { error, hover, drift: [0.0; 3], wander: [None; 6], tick: 0, sequence: 0 }
    }

    /// The next unit noise of axis `k` (0–2 attitude, 3–5 position), `dt` after its last:
    /// white, or wandering with the model's correlation time.
    fn noise(&mut self, k: usize, dt: f64, rng: &mut Rng) -> f64 {
        let n = rng.normal();
        if self.error.wander_s <= 0.0 {
            return n;
        }
        let a = (-dt / self.error.wander_s).exp();
        let e = self.wander[k].map_or(n, |e| a * e + (1.0 - a * a).sqrt() * n);
        self.wander[k] = Some(e);
        e
    }

    /// The truth the simulator flies at `t` seconds.
    pub fn truth(&self, t: f64) -> ([f64; 3], [f64; 3]) {
        self.hover.truth(t)
    }

    /// The time of the next tick, seconds.
    pub fn next_time(&self) -> f64 {
        self.tick as f64 / ATTITUDE_HZ as f64
    }

    /// The packets of tick `self.tick` (at 200 Hz), appended to `out` as wire bytes, and the
    /// tick's time in seconds; then moves to the next tick.
    pub fn step(&mut self, out: &mut Vec<u8>) -> f64 {
        let t = self.tick as f64 / ATTITUDE_HZ as f64;
        let boot_ms = (t * 1e3).round() as u32;
        let mut rng = Rng::new(self.error.seed, self.tick);
        let (_, rpy) = self.hover.truth((t - self.error.attitude_delay_s).max(0.0));
        let e = self.error;
        let dt = 1.0 / ATTITUDE_HZ as f64;
        let att: [f32; 3] = std::array::from_fn(|k| {
            (rpy[k] + (e.bias_deg[k] + e.noise_deg[k] * self.noise(k, dt, &mut rng)).to_radians()) as f32
        });
        self.send(
            out,
            MavMessage::ATTITUDE(ATTITUDE_DATA {
                time_boot_ms: boot_ms,
                roll: att[0],
                pitch: att[1],
                yaw: att[2],
                ..Default::default()
            }),
        );
        let step = (1.0 / ATTITUDE_HZ as f64).sqrt() * e.drift_m_per_sqrt_s;
        for d in &mut self.drift {
            *d += step * rng.normal();
        }
        if self.tick.is_multiple_of(POSITION_EVERY) {
            let (ned, _) = self.hover.truth((t - e.delay_s).max(0.0));
            let dt = POSITION_EVERY as f64 / ATTITUDE_HZ as f64;
            let p: [f32; 3] = std::array::from_fn(|k| {
                (ned[k] + e.bias_m[k] + self.drift[k] + e.noise_m[k] * self.noise(3 + k, dt, &mut rng)) as f32
            });
            self.send(
                out,
                MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
                    time_boot_ms: boot_ms,
                    x: p[0],
                    y: p[1],
                    z: p[2],
                    ..Default::default()
                }),
            );
            if e.claim_factor > 0.0 {
                let odometry = self.odometry(t, p, att);
                self.send(out, odometry);
            }
        }
        self.tick += 1;
        t
    }

    /// ODOMETRY at `t` s with the pose just sent and the covariance the drone claims: its
    /// noise σ times `claim_factor`, per axis, no cross terms.
    fn odometry(&self, t: f64, p: [f32; 3], rpy: [f32; 3]) -> MavMessage {
        let e = self.error;
        let sigma: [f64; 6] = std::array::from_fn(|k| {
            e.claim_factor * if k < 3 { e.noise_m[k] } else { e.noise_deg[k - 3].to_radians() }
        });
        let mut pose_covariance = [0f32; 21];
        for (k, i) in [0, 6, 11, 15, 18, 20].into_iter().enumerate() {
            pose_covariance[i] = (sigma[k] * sigma[k]) as f32;
        }
        let q = nalgebra::UnitQuaternion::from_euler_angles(rpy[0] as f64, rpy[1] as f64, rpy[2] as f64);
        MavMessage::ODOMETRY(ODOMETRY_DATA {
            time_usec: (t * 1e6).round() as u64,
            x: p[0],
            y: p[1],
            z: p[2],
            q: [q.w as f32, q.i as f32, q.j as f32, q.k as f32],
            pose_covariance,
            velocity_covariance: [f32::NAN; 21],
            frame_id: MavFrame::MAV_FRAME_LOCAL_NED,
            child_frame_id: MavFrame::MAV_FRAME_BODY_FRD,
            ..Default::default()
        })
    }

    fn send(&mut self, out: &mut Vec<u8>, msg: MavMessage) {
        let header = MavHeader { system_id: 1, component_id: 1, sequence: self.sequence };
        self.sequence = self.sequence.wrapping_add(1);
        // Writing into a Vec cannot fail.
        let _ = mavlink::write_v2_msg(out, header, &msg);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The rocking against its description, by central differences of the truth at 1 kHz
    /// over a minute: at 4° the roll and pitch rates peak at 55–75 °/s (about 60 and 73) with an RMS of 24–30
    /// °/s, and yaw rocks a third as far; the hover without rocking turns at under 3 °/s; and the
    /// position is the sway's whatever the rocking.
    #[test]
    fn a_rocking_drone_turns_as_fast_as_its_attitude_loop_lets_it() {
        let rates = |hover: Hover| {
            let dt = 1e-3;
            let (mut peak, mut sum2, n) = ([0.0f64; 3], [0.0f64; 3], 60_000);
            for k in 0..n {
                let t = 5.0 + k as f64 * dt;
                let (a, b) = (hover.truth(t - dt / 2.0).1, hover.truth(t + dt / 2.0).1);
                for d in 0..3 {
                    let w = ((b[d] - a[d]) / dt).to_degrees();
                    peak[d] = peak[d].max(w.abs());
                    sum2[d] += w * w;
                }
            }
            (peak, sum2.map(|s| (s / n as f64).sqrt()))
        };
        let (peak, rms) = rates(Hover { rocking_deg: 4.0, ..Hover::SWAYING });
        for d in 0..2 {
            assert!(
                (55.0..75.0).contains(&peak[d]) && (24.0..30.0).contains(&rms[d]),
                "axis {d}: peak {:.1} °/s, RMS {:.1}",
                peak[d],
                rms[d]
            );
        }
        // Yaw rocks a third as far: its excursion from the sway at most a third of 4°.
        let yaw = (0..60_000)
            .map(|k| k as f64 * 1e-3)
            .map(|t| {
                (Hover { rocking_deg: 4.0, ..Hover::SWAYING }.truth(t).1[2] - Hover::SWAYING.truth(t).1[2])
                    .to_degrees()
                    .abs()
            })
            .fold(0.0, f64::max);
        assert!((0.8..=4.0 / 3.0).contains(&yaw), "yaw rocks by {yaw:.2}°");
        // Yaw's 2 s turns of 22.5° are the sway's fastest motion (11 °/s); roll and pitch sway slowly.
        let (still, _) = rates(Hover::SWAYING);
        assert!(still[0] < 3.0 && still[1] < 3.0, "{still:?}");
        assert_eq!(Hover { rocking_deg: 4.0, ..Hover::SWAYING }.truth(7.3).0, Hover::SWAYING.truth(7.3).0);
        let bad = |h: Hover| h.check().is_err();
        assert!(
            bad(Hover { rocking_deg: -1.0, ..Hover::SWAYING })
                && bad(Hover { rocking_deg: f64::NAN, ..Hover::SWAYING })
        );
        assert!(
            bad(Hover { height_m: 0.3, ..Hover::SWAYING }) && bad(Hover { yaw_deg: Some(f64::NAN), ..Hover::SWAYING })
        );
    }

    /// One of the seed's conditions for a whole flight: at 2 m and yaw 45° the drone stays
    /// within the sway's 5 cm of 2 m up and its yaw is 45° throughout, while roll and pitch
    /// sway as at the standard hover.
    #[test]
    fn a_held_condition_holds_for_the_whole_flight() {
        let held = Hover { height_m: 2.0, yaw_deg: Some(45.0), ..Hover::SWAYING };
        held.check().unwrap();
        for k in 0..400 {
            let t = k as f64 * 0.1;
            let ((ned, rpy), (_, standard)) = (held.truth(t), Hover::SWAYING.truth(t));
            assert!((ned[2] + 2.0).abs() <= 0.05 + 1e-12, "t {t}: down {}", ned[2]);
            assert!((rpy[2].to_degrees() - 45.0).abs() < 1e-9, "t {t}: yaw {}", rpy[2].to_degrees());
            assert_eq!(rpy[..2], standard[..2]);
        }
    }
}
