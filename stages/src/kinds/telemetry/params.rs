//! The parameters of `telemetry`, and their checks.

use posewatch_engine::stage::params::{Choices, FilePath, OneOf};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use serde_inline_default::serde_inline_default;

pub use super::source::PacketSource;
use crate::kinds::params::Pacing;
use crate::synthetic::quad_sim::{DroneError, Hover, Triple};
use crate::telemetry::signing::Policy;

/// The parameters of `telemetry`.
#[serde_inline_default]
#[derive(Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct TelemetryParams {
    /// serial:PATH:BAUD, udp:HOST:PORT (listen), tcp:HOST:PORT (connect), tlog:PATH, bin:PATH (DataFlash), ulog:PATH (PX4) or sim
    pub source: PacketSource,
    /// end after this many seconds (0: at the end of a tlog, or never for a live link)
    #[serde(default)]
    pub duration_s: f64,
    /// sim: position bias north,east,down, metres
    #[serde_inline_default(Triple::written("0,0,0"))]
    pub sim_bias_m: Triple,
    /// sim: position noise σ north,east,down, metres
    #[serde_inline_default(Triple::written("0.15,0.15,0.15"))]
    pub sim_noise_m: Triple,
    /// sim: attitude bias roll,pitch,yaw, degrees
    #[serde_inline_default(Triple::written("0,0,0"))]
    pub sim_bias_deg: Triple,
    /// sim: attitude noise σ roll,pitch,yaw, degrees (the seed's drone)
    #[serde_inline_default(Triple::written("3.27,1.9,2.0"))]
    pub sim_noise_deg: Triple,
    /// sim: random-walk drift of position, m/√s
    #[serde(default)]
    pub sim_drift: f64,
    /// sim: how late the position is, seconds (a GPS-like lag)
    #[serde(default)]
    pub sim_delay_s: f64,
    /// sim: how late the attitude is, seconds (each stream has its own latency)
    #[serde(default)]
    pub sim_attitude_delay_s: f64,
    /// sim: how long the noise stays correlated, seconds (0: white; else it wanders, as an estimator's error does)
    #[serde(default)]
    pub sim_wander_s: f64,
    /// sim: the uncertainty the drone claims (ODOMETRY's covariance), as a multiple of its noise σ (1: right; 0: it claims none)
    #[serde(default)]
    pub sim_claim: f64,
    /// sim: seed of the noise
    #[serde_inline_default(1)]
    pub sim_seed: u64,
    /// sim: how much the drone's attitude loop rocks it, degrees (0: the slow sway alone; 4: rates up to 60–70 °/s); a synthetic capture of the same flight needs the same `rocking_deg`
    #[serde(default)]
    pub sim_rocking_deg: f64,
    /// a tlog at its recorded pace, or as fast as downstream takes it
    #[serde(default)]
    pub pacing: OneOf<Pacing>,
    /// the MAVLink system id whose pose messages are the drone's (0: the first heard sending one); others are counted and left out
    #[serde(default)]
    pub sysid: u8,
    /// the component id within it (0: the first heard sending a pose)
    #[serde(default)]
    pub compid: u8,
    /// a live link: send a ground station's HEARTBEAT a second (system 255, component 190), which a router or a vehicle on udpout: waits for before it sends
    #[serde_inline_default(true)]
    pub heartbeat: bool,
    /// a live link: ask the vehicle heard for its attitude and position streams (REQUEST_DATA_STREAM, as a ground station does), for an ArduPilot whose stream rates are 0; needs heartbeat
    #[serde(default)]
    pub request_streams: bool,
    /// the rate asked for with request_streams, Hz
    #[serde_inline_default(50)]
    pub stream_hz: u16,
    /// MAVLink 2 signing: `required` takes only packets signed with signing_key (a good signature, newer than the last from its sender), `accepted` also takes unsigned ones but drops a bad signature, `off` checks nothing; what is dropped is counted by kind and reaches neither the pose nor the recording
    #[serde(default)]
    pub signing: OneOf<Policy>,
    /// the signing key: a file of 64 hex digits (32 bytes)
    #[serde(default)]
    pub signing_key: Option<FilePath>,
}

impl TelemetryParams {
    /// The source must be one there is, and signing, the beacon and the sim ones it can have.
    pub(super) fn check(&self) -> Result<(), (&'static str, String)> {
        let p = self;
        if p.signing.get() != Policy::Off && p.signing_key.is_none() {
            return Err((
                "signing_key",
                format!(
                    "none given, with signing = \"{}\": give the file holding the vehicle's key (64 hex digits)",
                    p.signing.get().word()
                ),
            ));
        }
        if p.request_streams && !p.heartbeat {
            return Err(("request_streams", "true with heartbeat = false: a vehicle answers stream requests only from a ground station it hears; turn heartbeat on".into()));
        }
        if !(1..=400).contains(&p.stream_hz) {
            return Err(("stream_hz", format!("{}: expected 1 to 400 Hz", p.stream_hz)));
        }
        if p.source == PacketSource::Sim {
            Hover { rocking_deg: p.sim_rocking_deg, ..Hover::SWAYING }.check().map_err(|e| ("sim_rocking_deg", e))?;
            p.sim_error()?;
        }
        Ok(())
    }

    /// The sim's error model from the stage's parameters, or the parameter at fault.
    pub(super) fn sim_error(&self) -> Result<DroneError, (&'static str, String)> {
        let p = self;
        for (name, v) in [
            ("sim_drift", p.sim_drift),
            ("sim_delay_s", p.sim_delay_s),
            ("sim_attitude_delay_s", p.sim_attitude_delay_s),
            ("sim_wander_s", p.sim_wander_s),
            ("sim_claim", p.sim_claim),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err((name, format!("{v}: expected zero or more")));
            }
        }
        Ok(DroneError {
            bias_m: p.sim_bias_m.values,
            noise_m: p.sim_noise_m.values,
            bias_deg: p.sim_bias_deg.values,
            noise_deg: p.sim_noise_deg.values,
            drift_m_per_sqrt_s: p.sim_drift,
            wander_s: p.sim_wander_s,
            delay_s: p.sim_delay_s,
            attitude_delay_s: p.sim_attitude_delay_s,
            claim_factor: p.sim_claim,
            seed: p.sim_seed,
        })
    }
}
