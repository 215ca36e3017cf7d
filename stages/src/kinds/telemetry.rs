//! `telemetry`: the flight controller's MAVLink, from a live link (`serial:PATH:BAUD`,
//! `udp:HOST:PORT`, `tcp:HOST:PORT`), a telemetry log (`tlog:PATH`, at the recorded pace
//! or as fast as downstream takes it), an onboard log with no MAVLink packets to send (an
//! ArduPilot DataFlash log, `bin:PATH`: ATT for attitude, POS or else GPS with a 3D fix for
//! position; a PX4 ULog, `ulog:PATH`: vehicle_attitude, vehicle_local_position or else
//! vehicle_global_position) or a simulated quadcopter (`sim`, see
//! [`crate::synthetic::quad_sim`]; its truth goes to `sim_truth.csv` in the output folder). Sends every valid packet as it came (`packets`, for
//! recording) and the drone's merged pose estimate (`quad`).

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::PathBuf;

use posewatch_engine::error::StageError;
use posewatch_engine::os::clock::monotonic_ns;
use posewatch_engine::stage::pacing::Pacer;
use posewatch_engine::stage::params::{FilePath, OneOf};
use posewatch_engine::stage::ports::{Out, PortSpec};
use posewatch_engine::stage::spec::{BuildContext, StageKind};
use posewatch_engine::stage::{Outputs, Poll, Source, StageImpl};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use serde_inline_default::serde_inline_default;

use crate::messages::{MavPacket, QuadPose};
use crate::synthetic::quad_sim::{DroneError, Hover, QuadSim};
use crate::telemetry::beacon::Beacon;
use crate::telemetry::framing::{scan, Damage, Scan};
use crate::telemetry::links::{Address, Link, Wake};
use crate::telemetry::quad_pose::{Merger, PosePart, Rejected};
use crate::telemetry::signing::{read_key, Dropped, Policy, Signing};
use crate::telemetry::vehicle::VehicleFilter;

/// Every valid packet as it came, for recording.
pub const PACKETS: Out<MavPacket> = Out::new(0, "packets");

/// The drone's merged pose estimate.
pub const QUAD: Out<QuadPose> = Out::new(1, "quad");

/// The parameters of `telemetry`.
#[serde_inline_default]
#[derive(Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct TelemetryParams {
    /// serial:PATH:BAUD, udp:HOST:PORT (listen), tcp:HOST:PORT (connect), tlog:PATH, bin:PATH (DataFlash), ulog:PATH (PX4) or sim
    pub source: String,
    /// end after this many seconds (0: at the end of a tlog, or never for a live link)
    #[serde(default)]
    pub duration_s: f64,
    /// sim: position bias north,east,down, metres
    #[serde_inline_default("0,0,0".into())]
    pub sim_bias_m: String,
    /// sim: position noise σ north,east,down, metres
    #[serde_inline_default("0.15,0.15,0.15".into())]
    pub sim_noise_m: String,
    /// sim: attitude bias roll,pitch,yaw, degrees
    #[serde_inline_default("0,0,0".into())]
    pub sim_bias_deg: String,
    /// sim: attitude noise σ roll,pitch,yaw, degrees (the seed's drone)
    #[serde_inline_default("3.27,1.9,2.0".into())]
    pub sim_noise_deg: String,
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
    /// sim: seed of the noise
    #[serde_inline_default(1)]
    pub sim_seed: u64,
    /// sim: how much the drone's attitude loop rocks it, degrees (0: the slow sway alone; 4: rates up to 60–70 °/s); a synthetic capture of the same flight needs the same `rocking_deg`
    #[serde(default)]
    pub sim_rocking_deg: f64,
    /// a tlog at its recorded pace, or as fast as downstream takes it
    #[serde(default)]
    pub pacing: OneOf<super::params::Pacing>,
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
    #[serde_inline_default("off".into())]
    pub signing: String,
    /// the signing key: a file of 64 hex digits (32 bytes)
    #[serde(default)]
    pub signing_key: Option<FilePath>,
}

enum Feed {
    /// A tlog in memory, and where each of its valid packets is: (time µs, offset, length).
    Replay { data: Vec<u8>, records: Vec<(u64, usize, usize)>, next: usize },
    /// A live link, and the bytes read from it not yet framed (`buf[start..end]`).
    /// `beacon`: what the stage says on the link (its HEARTBEAT, stream requests), written
    /// through `said`.
    Live { link: Link, buf: Vec<u8>, start: usize, end: usize, beacon: Option<Beacon>, said: Vec<u8> },
    /// An onboard log's pose parts, in order: (vehicle ms, attitude or position).
    Onboard { parts: Vec<(u32, PosePart)>, next: usize },
    /// The simulated quadcopter: the wire bytes of its current tick not yet sent, and its truth.
    /// `truth_until`: the time of the last truth row on disk, from an earlier life (one
    /// killed after a tick's row and before it stored the tick's first packet as sent
    /// resumes into that tick, which has its row already).
    Sim {
        sim: QuadSim,
        bytes: Vec<u8>,
        start: usize,
        t_s: f64,
        truth: BufWriter<File>,
        truth_path: PathBuf,
        truth_until: f64,
    },
}

/// The sim's error model from the stage's parameters, or the parameter at fault.
fn sim_error(p: &TelemetryParams) -> Result<DroneError, (&'static str, String)> {
    let triple = |name: &'static str, text: &str| crate::synthetic::quad_sim::parse_triple(text).map_err(|e| (name, e));
    for (name, v) in [
        ("sim_drift", p.sim_drift),
        ("sim_delay_s", p.sim_delay_s),
        ("sim_attitude_delay_s", p.sim_attitude_delay_s),
        ("sim_wander_s", p.sim_wander_s),
    ] {
        if !(v.is_finite() && v >= 0.0) {
            return Err((name, format!("{v}: expected zero or more")));
        }
    }
    Ok(DroneError {
        bias_m: triple("sim_bias_m", &p.sim_bias_m)?,
        noise_m: triple("sim_noise_m", &p.sim_noise_m)?,
        bias_deg: triple("sim_bias_deg", &p.sim_bias_deg)?,
        noise_deg: triple("sim_noise_deg", &p.sim_noise_deg)?,
        drift_m_per_sqrt_s: p.sim_drift,
        wander_s: p.sim_wander_s,
        delay_s: p.sim_delay_s,
        attitude_delay_s: p.sim_attitude_delay_s,
        seed: p.sim_seed,
    })
}

pub const SIM_TRUTH_HEADER: &str = "t_s,time_boot_ms,north_m,east_m,down_m,roll_deg,pitch_deg,yaw_deg";

pub struct Telemetry {
    feed: Feed,
    /// A recording at its own pace (`pacing = "realtime"`); the simulator's clock from 0.
    pacer: Pacer,
    merger: Merger,
    vehicle: VehicleFilter,
    signing: Signing,
    /// Packets dropped by signing, by [`Dropped::ALL`]'s order.
    unsigned: [u64; Dropped::ALL.len()],
    /// Pose parts left out for values no vehicle can have, by [`Rejected::ALL`]'s order.
    rejected: [u64; Rejected::ALL.len()],
    damage: Damage,
    packets: u64,
    undecodable: u64,
    /// When to end, CLOCK_MONOTONIC ns, if a duration was given.
    end_ns: Option<u64>,
    /// A sim ends after this many simulated seconds, whatever the pacing.
    sim_end_s: Option<f64>,
}

impl StageKind for Telemetry {
    const NAME: &'static str = "telemetry";
    const DOC: &'static str = "MAVLink from a serial port, UDP, TCP or a tlog, or an onboard log (DataFlash, ULog): packets and the drone's pose estimate";
    const INPUTS: &'static [PortSpec] = &[];
    const OUTPUTS: &'static [PortSpec] = &[PACKETS.spec(), QUAD.spec()];
    type Params = TelemetryParams;

    fn check(p: &TelemetryParams) -> Result<(), (&'static str, String)> {
        let s = p.source.as_str();
        let policy = Policy::parse(&p.signing).map_err(|e| ("signing", e))?;
        if policy != Policy::Off && p.signing_key.is_none() {
            return Err((
                "signing_key",
                format!(
                    "none given, with signing = \"{}\": give the file holding the vehicle's key (64 hex digits)",
                    p.signing
                ),
            ));
        }
        if p.request_streams && !p.heartbeat {
            return Err(("request_streams", "true with heartbeat = false: a vehicle answers stream requests only from a ground station it hears; turn heartbeat on".into()));
        }
        if !(1..=400).contains(&p.stream_hz) {
            return Err(("stream_hz", format!("{}: expected 1 to 400 Hz", p.stream_hz)));
        }
        if s == "sim" {
            Hover { rocking_deg: p.sim_rocking_deg }.check().map_err(|e| ("sim_rocking_deg", e))?;
            return sim_error(p).map(|_| ());
        }
        if ["tlog:", "bin:", "ulog:"].iter().any(|p| s.starts_with(p)) {
            Ok(())
        } else {
            Address::parse(s).map(|_| ()).map_err(|e| ("source", e))
        }
    }

    fn build(ctx: &BuildContext, p: TelemetryParams) -> Result<StageImpl, String> {
        let duration_s = p.duration_s;
        if !(duration_s.is_finite() && duration_s >= 0.0) {
            return Err(format!("duration_s {duration_s}: expected zero or more seconds"));
        }
        let realtime = p.pacing.get() == super::params::Pacing::Realtime;
        let mut t = if p.source == "sim" {
            let error = sim_error(&p).map_err(|(name, e)| format!("{name}: {e}"))?;
            let (truth, truth_path) = ctx.open_output(
                "sim_truth.csv",
                posewatch_engine::stage::spec::Layout::Lines { header: Some(SIM_TRUTH_HEADER) },
            )?;
            let truth_until = if ctx.attempt > 0 { last_truth_time(&truth_path)? } else { f64::NEG_INFINITY };
            let feed = Feed::Sim {
                sim: QuadSim::new(error, Hover { rocking_deg: p.sim_rocking_deg }),
                bytes: Vec::with_capacity(512),
                start: 0,
                t_s: 0.0,
                truth,
                truth_path,
                truth_until,
            };
            Telemetry::with_feed(feed, realtime, Damage::default())
        } else {
            Telemetry::new(&p.source, realtime)?
        };
        t.vehicle = VehicleFilter::new(p.sysid, p.compid);
        t.signing = match (Policy::parse(&p.signing)?, &p.signing_key) {
            (Policy::Off, _) | (_, None) => Signing::off(),
            (policy, Some(key)) => Signing::new(policy, read_key(key.as_path())?),
        };
        if let Feed::Live { beacon, .. } = &mut t.feed {
            *beacon = p.heartbeat.then(|| Beacon::new(p.request_streams.then_some(p.stream_hz)));
        }
        t.resume(ctx.resume);
        t.sim_end_s = (duration_s > 0.0).then_some(duration_s);
        // A sim's duration is simulated time (it may run faster than real time); a link's is real.
        if !matches!(t.feed, Feed::Sim { .. }) {
            t.end_ns = (duration_s > 0.0).then(|| monotonic_ns() + (duration_s * 1e9) as u64);
        }
        Ok(StageImpl::Source(Box::new(t)))
    }
}

/// The time of the last row of a truth file an earlier life wrote (cut back to whole rows
/// by `open_output`); minus infinity if it has only its header.
fn last_truth_time(path: &std::path::Path) -> Result<f64, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let Some((n, last)) = text.lines().enumerate().last().filter(|(n, _)| *n > 0) else { return Ok(f64::NEG_INFINITY) };
    let field = last.split(',').next().unwrap_or_default();
    field.parse().map_err(|_| format!("{}:{}: `{field}`: expected the row's time in seconds", path.display(), n + 1))
}

impl Telemetry {
    pub fn new(source: &str, realtime: bool) -> Result<Telemetry, String> {
        let onboard = match (source.strip_prefix("bin:"), source.strip_prefix("ulog:")) {
            (Some(path), _) => Some(crate::telemetry::dataflash::pose_parts(path)?),
            (_, Some(path)) => Some(crate::telemetry::ulog::pose_parts(path)?),
            _ => None,
        };
        if let Some(parts) = onboard {
            return Ok(Telemetry::with_feed(Feed::Onboard { parts, next: 0 }, realtime, Damage::default()));
        }
        let (feed, damage) = match source.strip_prefix("tlog:") {
            Some(path) => {
                let data = std::fs::read(path).map_err(|e| format!("{path}: {e}"))?;
                let mut records = Vec::new();
                let damage = crate::telemetry::tlog::read(&data, |t, p| {
                    let offset = p.payload.as_ptr() as usize - data.as_ptr() as usize;
                    let header = if p.version == mavlink::MavlinkVersion::V1 { 6 } else { 10 };
                    records.push((t, offset - header, p.len));
                });
                if records.is_empty() {
                    return Err(format!(
                        "{path}: no MAVLink packet in {} bytes: not a telemetry log (.tlog)",
                        data.len()
                    ));
                }
                (Feed::Replay { data, records, next: 0 }, damage)
            }
            None => (
                Feed::Live {
                    link: Link::open(Address::parse(source)?)?,
                    buf: vec![0; 1 << 16],
                    start: 0,
                    end: 0,
                    beacon: None,
                    said: Vec::with_capacity(128),
                },
                Damage::default(),
            ),
        };
        Ok(Telemetry::with_feed(feed, realtime, damage))
    }

    /// After a restart: carries on after the last packet an earlier life sent (`next` is its
    /// sequence number plus one). A log goes on from its next record; the simulator, which is
    /// deterministic, is stepped unsent up to it, its pacing going on from there; a live
    /// link goes on with what arrives now.
    fn resume(&mut self, next: u64) {
        if next == 0 {
            return;
        }
        self.packets = next;
        match &mut self.feed {
            Feed::Replay { next: n, .. } | Feed::Onboard { next: n, .. } => *n = next as usize,
            Feed::Sim { sim, bytes, start, t_s, .. } => {
                let mut skipped = 0;
                while skipped < next {
                    bytes.clear();
                    *start = 0;
                    *t_s = sim.step(bytes);
                    while let (true, Scan::Packet(p)) = (skipped < next, scan(&bytes[*start..])) {
                        *start += p.len;
                        skipped += 1;
                    }
                }
                self.pacer.pin((*t_s * 1e9) as u64);
            }
            Feed::Live { .. } => {}
        }
    }

    /// A stage on `feed` that has sent nothing yet; `damage` is what reading a log found.
    fn with_feed(feed: Feed, realtime: bool, damage: Damage) -> Telemetry {
        let pacer = match feed {
            Feed::Sim { .. } => Pacer::new(realtime).starting_at(0),
            _ => Pacer::new(realtime),
        };
        Telemetry {
            feed,
            pacer,
            merger: Merger::default(),
            vehicle: VehicleFilter::default(),
            signing: Signing::off(),
            unsigned: [0; Dropped::ALL.len()],
            rejected: [0; Rejected::ALL.len()],
            damage,
            packets: 0,
            undecodable: 0,
            end_ns: None,
            sim_end_s: None,
        }
    }

    fn send(&mut self, out: &mut Outputs, t_log_us: u64, bytes: &[u8]) -> Result<(), StageError> {
        out.set_origin(self.packets, monotonic_ns());
        self.packets += 1;
        if let Err(why) = self.signing.check(bytes) {
            self.unsigned[why.slot()] += 1;
            return Ok(());
        }
        out.send(PACKETS, &MavPacket::new(t_log_us, bytes))?;
        let Scan::Packet(p) = scan(bytes) else { return Ok(()) };
        let decoded = p.decode();
        if let (Some(msg), Feed::Live { beacon: Some(b), .. }) = (&decoded, &mut self.feed) {
            b.heard(p.sysid, p.compid, msg, Merger::carries_pose(msg));
        }
        match decoded {
            Some(msg) if Merger::carries_pose(&msg) && !self.vehicle.admits(p.sysid, p.compid) => {}
            Some(msg) => {
                let merged = self.merger.update(t_log_us, &msg);
                self.merged(out, merged)?;
            }
            None => self.undecodable += 1,
        }
        Ok(())
    }

    /// Sends a merged pose, or counts why a part was left out.
    fn merged(&mut self, out: &mut Outputs, merged: Result<Option<QuadPose>, Rejected>) -> Result<(), StageError> {
        match merged {
            Ok(Some(q)) => out.send(QUAD, &q)?,
            Ok(None) => {}
            Err(why) => self.rejected[why.slot()] += 1,
        }
        Ok(())
    }
}

impl Telemetry {
    /// The next packet of a tlog in memory, at its recorded pace.
    fn poll_replay(&mut self, out: &mut Outputs) -> Result<Poll, StageError> {
        let Feed::Replay { data, records, next } = &mut self.feed else { unreachable!("poll_replay on another feed") };
        let Some(&(t, offset, len)) = records.get(*next) else { return Ok(Poll::Ended) };
        if let Some(due) = self.pacer.wait(t * 1000) {
            return Ok(Poll::WaitUntil(due));
        }
        *next += 1;
        // The packet is copied out of the file buffer so that `send` may borrow self.
        let mut bytes = [0u8; mavlink::MAX_FRAME_SIZE];
        let n = len.min(bytes.len());
        bytes[..n].copy_from_slice(&data[offset..offset + n]);
        self.send(out, t, &bytes[..n])?;
        Ok(Poll::Ready)
    }

    /// The next pose part of an onboard log, at its recorded pace.
    fn poll_onboard(&mut self, out: &mut Outputs) -> Result<Poll, StageError> {
        let Feed::Onboard { parts, next } = &mut self.feed else { unreachable!("poll_onboard on another feed") };
        let Some(&(t, part)) = parts.get(*next) else { return Ok(Poll::Ended) };
        if let Some(due) = self.pacer.wait(t as u64 * 1_000_000) {
            return Ok(Poll::WaitUntil(due));
        }
        out.set_origin(*next as u64, monotonic_ns());
        *next += 1;
        let merged = self.merger.part(t, part);
        self.merged(out, merged)?;
        Ok(Poll::Ready)
    }

    /// The simulator's next packet; at a new tick, its truth row first.
    fn poll_sim(&mut self, out: &mut Outputs) -> Result<Poll, StageError> {
        let Feed::Sim { sim, bytes, start, t_s, truth, truth_path, truth_until } = &mut self.feed else {
            unreachable!("poll_sim on another feed")
        };
        if *start >= bytes.len() {
            // The next tick: its packets, and its truth beside them.
            let next_t = sim.next_time();
            if self.sim_end_s.is_some_and(|end| next_t >= end) {
                truth.flush().map_err(|e| StageError(format!("{}: {e}", truth_path.display())))?;
                return Ok(Poll::Ended);
            }
            if let Some(due) = self.pacer.wait((next_t * 1e9) as u64) {
                return Ok(Poll::WaitUntil(due));
            }
            bytes.clear();
            *start = 0;
            *t_s = sim.step(bytes);
            // Rows are written to the microsecond, ticks 5 ms apart.
            if *t_s - *truth_until > 1e-6 {
                let (ned, rpy) = sim.truth(*t_s);
                let d = rpy.map(f64::to_degrees);
                writeln!(
                    truth,
                    "{:.6},{},{},{},{},{},{},{}",
                    t_s,
                    (*t_s * 1e3).round() as u32,
                    ned[0],
                    ned[1],
                    ned[2],
                    d[0],
                    d[1],
                    d[2]
                )
                .and_then(|_| truth.flush())
                .map_err(|e| StageError(format!("{}: {e}", truth_path.display())))?;
            }
        }
        let Scan::Packet(p) = scan(&bytes[*start..]) else {
            return Err(StageError("the simulator wrote a packet that does not frame".into()));
        };
        let len = p.len;
        let mut packet = [0u8; mavlink::MAX_FRAME_SIZE];
        packet[..len].copy_from_slice(&bytes[*start..*start + len]);
        *start += len;
        self.send(out, posewatch_engine::os::clock::wall_us(), &packet[..len])?;
        Ok(Poll::Ready)
    }

    /// The next whole packet from a live link, reading (and saying the beacon) as it needs to.
    fn poll_live(&mut self, out: &mut Outputs) -> Result<Poll, StageError> {
        let Feed::Live { link, buf, start, end, beacon, said } = &mut self.feed else {
            unreachable!("poll_live on another feed")
        };
        loop {
            match scan(&buf[*start..*end]) {
                Scan::Packet(p) => {
                    let len = p.len;
                    let mut bytes = [0u8; mavlink::MAX_FRAME_SIZE];
                    bytes[..len].copy_from_slice(&buf[*start..*start + len]);
                    *start += len;
                    self.send(out, posewatch_engine::os::clock::wall_us(), &bytes[..len])?;
                    return Ok(Poll::Ready);
                }
                Scan::Garbage => {
                    self.damage.bad_bytes += 1;
                    *start += 1;
                }
                Scan::BadCrc => {
                    self.damage.bad_bytes += 1;
                    self.damage.crc_errors += 1;
                    *start += 1;
                }
                Scan::Incomplete => {
                    buf.copy_within(*start..*end, 0);
                    *end -= *start;
                    *start = 0;
                    if let Some(b) = beacon.as_mut() {
                        let now = std::time::Instant::now();
                        if now >= b.next_due() {
                            b.due(now, said);
                            link.write(said);
                        }
                    }
                    let n = link.read(&mut buf[*end..]);
                    if n == 0 {
                        // Woken for the next HEARTBEAT too, if it comes before anything else.
                        let said_next = beacon.as_ref().map(|b| {
                            monotonic_ns()
                                + b.next_due().saturating_duration_since(std::time::Instant::now()).as_nanos() as u64
                        });
                        let until_ns = [self.end_ns, said_next].into_iter().flatten().min();
                        return Ok(match link.wake() {
                            Wake::Readable(fd) => Poll::WaitReadable { fd, until_ns },
                            Wake::At(t) => {
                                let t = monotonic_ns()
                                    + t.saturating_duration_since(std::time::Instant::now()).as_nanos() as u64;
                                Poll::WaitUntil(until_ns.map_or(t, |e| e.min(t)))
                            }
                        });
                    }
                    *end += n;
                }
            }
        }
    }
}

impl Source for Telemetry {
    fn capacity(&self, _port: usize) -> usize {
        std::mem::size_of::<MavPacket>()
    }

    fn poll(&mut self, out: &mut Outputs) -> Result<Poll, StageError> {
        if self.end_ns.is_some_and(|end| monotonic_ns() >= end) {
            return Ok(Poll::Ended);
        }
        match self.feed {
            Feed::Replay { .. } => self.poll_replay(out),
            Feed::Onboard { .. } => self.poll_onboard(out),
            Feed::Sim { .. } => self.poll_sim(out),
            Feed::Live { .. } => self.poll_live(out),
        }
    }

    fn counters(&self) -> Vec<(&'static str, u64)> {
        let reopened = if let Feed::Live { link, .. } = &self.feed { link.reopened } else { 0 };
        let beacon = if let Feed::Live { beacon: Some(b), .. } = &self.feed { Some(b) } else { None };
        vec![
            ("packets", self.packets),
            ("bad_bytes", self.damage.bad_bytes),
            ("crc_errors", self.damage.crc_errors),
            ("undecodable", self.undecodable),
            ("reopened", reopened),
            ("other_vehicles", self.vehicle.left_out()),
            ("heartbeats_sent", beacon.map_or(0, |b| b.heartbeats)),
            ("stream_requests_sent", beacon.map_or(0, |b| b.requests)),
        ]
        .into_iter()
        .chain(Rejected::ALL.iter().zip(self.rejected).map(|(r, n)| (r.counter(), n)))
        .chain(Dropped::ALL.iter().zip(self.unsigned).map(|(d, n)| (d.counter(), n)))
        .collect()
    }

    /// What was left out of the drone's pose, if anything: other vehicles' messages and
    /// values no vehicle can have.
    fn summary(&self) -> Option<String> {
        let mut parts: Vec<String> = Rejected::ALL
            .iter()
            .zip(self.rejected)
            .filter(|(_, n)| *n > 0)
            .map(|(r, n)| format!("{n} {}", r.words()))
            .collect();
        if self.vehicle.left_out() > 0 {
            let (s, c) = self.vehicle.chosen().unwrap_or_default();
            parts.push(format!("{} from vehicles other than system {s}, component {c}", self.vehicle.left_out()));
        }
        let mut lines: Vec<String> = Vec::new();
        if self.unsigned.iter().any(|n| *n > 0) {
            lines.push(format!("telemetry: packets dropped by signing: {}", Dropped::tally(self.unsigned)));
        }
        if !parts.is_empty() {
            lines.push(format!("telemetry: pose messages left out: {}", parts.join(", ")));
        }
        (!lines.is_empty()).then(|| lines.join("\n"))
    }
}
