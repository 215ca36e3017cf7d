//! A simulated quadcopter, loitering as in the seed's flight test: 1–2 m from where it took
//! off, its yaw stepping from 0 to 22.5 to 45°, swaying a little. Its own pose estimate is
//! the truth plus a configurable error (a bias, a random-walk drift and white noise per
//! axis, and a GPS-like delay on position), sent as real MAVLink bytes: ATTITUDE at 200 Hz and
//! LOCAL_POSITION_NED at 50 Hz, as a Pixhawk streams them. The truth is a pure function of
//! time, so later stages can be checked against it.

use mavlink::MavHeader;
use mavlink::ardupilotmega::{MavMessage, ATTITUDE_DATA, LOCAL_POSITION_NED_DATA};

use crate::maths::rng::Rng;

/// The estimate's error model, per axis (north, east, down; roll, pitch, yaw).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ErrorModel {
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
    pub seed: u64,
}

impl ErrorModel {
    /// The truth exactly: no bias, drift, noise or delay.
    pub fn exact(seed: u64) -> ErrorModel {
        ErrorModel { bias_m: [0.0; 3], bias_deg: [0.0; 3], drift_m_per_sqrt_s: 0.0, noise_m: [0.0; 3], noise_deg: [0.0; 3], wander_s: 0.0, delay_s: 0.0, attitude_delay_s: 0.0, seed }
    }
}

/// Three numbers `a,b,c` (an error per axis, as the sim's parameters and `synth` take them).
pub fn parse_triple(s: &str) -> Result<[f64; 3], String> {
    let bad = || format!("`{s}`: expected three numbers, such as 0.1,0.1,0.2");
    let v: Vec<f64> = s.split(',').map(|x| x.trim().parse::<f64>()).collect::<Result<_, _>>().map_err(|_| bad())?;
    v.try_into().map_err(|_| bad())
}

/// The truth at `t` seconds after take-off: NED position (m) and roll, pitch, yaw (rad).
pub fn truth(t: f64) -> ([f64; 3], [f64; 3]) {
    let s = |period: f64, phase: f64| (std::f64::consts::TAU * t / period + phase).sin();
    let ned = [1.5 + 0.10 * s(9.0, 0.0), 0.3 + 0.08 * s(7.0, 1.0), -1.5 + 0.05 * s(11.0, 0.5)];
    // Yaw holds 0, 22.5 and 45° for 10 s each, with 2 s turns between, and repeats.
    let phase = t.rem_euclid(36.0);
    let step = |a: f64, b: f64, from: f64| a + (b - a) * ((phase - from) / 2.0).clamp(0.0, 1.0);
    let yaw_deg = if phase < 12.0 { step(0.0, 22.5, 10.0) } else if phase < 24.0 { step(22.5, 45.0, 22.0) } else { step(45.0, 0.0, 34.0) };
    let rpy = [2.0 * s(5.0, 0.3), 2.0 * s(6.0, 1.1), yaw_deg].map(f64::to_radians);
    (ned, rpy)
}

pub const ATTITUDE_HZ: u64 = 200;
pub const POSITION_EVERY: u64 = 4;

pub struct QuadSim {
    error: ErrorModel,
    /// The drift so far, and the tick it was last advanced to.
    drift: [f64; 3],
    /// The wandering noise, in units of its σ: roll, pitch, yaw, then north, east, down;
    /// None before its first sample.
    wander: [Option<f64>; 6],
    tick: u64,
    sequence: u8,
}

impl QuadSim {
    pub fn new(error: ErrorModel) -> QuadSim {
        QuadSim { error, drift: [0.0; 3], wander: [None; 6], tick: 0, sequence: 0 }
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
        let (_, rpy) = truth((t - self.error.attitude_delay_s).max(0.0));
        let e = self.error;
        let dt = 1.0 / ATTITUDE_HZ as f64;
        let att: [f32; 3] = std::array::from_fn(|k| (rpy[k] + (e.bias_deg[k] + e.noise_deg[k] * self.noise(k, dt, &mut rng)).to_radians()) as f32);
        self.send(out, MavMessage::ATTITUDE(ATTITUDE_DATA { time_boot_ms: boot_ms, roll: att[0], pitch: att[1], yaw: att[2], ..Default::default() }));
        let step = (1.0 / ATTITUDE_HZ as f64).sqrt() * e.drift_m_per_sqrt_s;
        for d in &mut self.drift {
            *d += step * rng.normal();
        }
        if self.tick % POSITION_EVERY == 0 {
            let (ned, _) = truth((t - e.delay_s).max(0.0));
            let dt = POSITION_EVERY as f64 / ATTITUDE_HZ as f64;
            let p: [f32; 3] = std::array::from_fn(|k| (ned[k] + e.bias_m[k] + self.drift[k] + e.noise_m[k] * self.noise(3 + k, dt, &mut rng)) as f32);
            self.send(out, MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA { time_boot_ms: boot_ms, x: p[0], y: p[1], z: p[2], ..Default::default() }));
        }
        self.tick += 1;
        t
    }

    fn send(&mut self, out: &mut Vec<u8>, msg: MavMessage) {
        let header = MavHeader { system_id: 1, component_id: 1, sequence: self.sequence };
        self.sequence = self.sequence.wrapping_add(1);
        // Writing into a Vec cannot fail.
        let _ = mavlink::write_v2_msg(out, header, &msg);
    }
}
