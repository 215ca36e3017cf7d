//! `telemetry`: the flight controller's MAVLink, from a live link (`serial:PATH:BAUD`,
//! `udp:HOST:PORT`, `tcp:HOST:PORT`), a telemetry log (`tlog:PATH`, at the recorded pace
//! or as fast as downstream takes it), an onboard log with no MAVLink packets to send (an
//! ArduPilot DataFlash log, `bin:PATH`: ATT for attitude, POS or else GPS with a 3D fix for
//! position; a PX4 ULog, `ulog:PATH`: vehicle_attitude, vehicle_local_position or else
//! vehicle_global_position) or a simulated quadcopter (`sim`, see
//! [`crate::synthetic::quad_sim`]; its truth goes to `sim_truth.csv` in the output folder). Sends every valid packet as it came (`packets`, for
//! recording) and the drone's merged pose estimate (`quad`).

mod params;
mod source;

use posewatch_engine::error::StageError;
use posewatch_engine::os::clock::{monotonic_ns, wall_us};
use posewatch_engine::stage::pacing::Pacer;
use posewatch_engine::stage::ports::{Out, PortSpec};
use posewatch_engine::stage::spec::{BuildContext, Layout, StageKind};
use posewatch_engine::stage::{Outputs, Poll, Source, StageImpl};
use std::time::Instant;

use crate::messages::{MavPacket, QuadPose};
use crate::synthetic::quad_sim::{Hover, QuadSim};
use crate::synthetic::sim_feed::{last_truth_time, SimFeed, SIM_TRUTH_HEADER};
use crate::telemetry::beacon::Beacon;
use crate::telemetry::feeds::{Live, Next, Onboard, PacketFeed, Replay};
use crate::telemetry::intake::Intake;
use crate::telemetry::links::{Link, Wake};
use crate::telemetry::signing::{read_key, Policy, Signing};
use crate::telemetry::vehicle::VehicleFilter;
pub use params::{PacketSource, TelemetryParams};

/// Every valid packet as it came, for recording.
pub const PACKETS: Out<MavPacket> = Out::new(0, "packets");

/// The drone's merged pose estimate.
pub const QUAD: Out<QuadPose> = Out::new(1, "quad");

pub struct Telemetry {
    feed: Box<dyn PacketFeed>,
    /// A recording at its own pace (`pacing = "realtime"`); the simulator's clock from 0.
    pacer: Pacer,
    intake: Intake,
    packets: u64,
    /// When to end, CLOCK_MONOTONIC ns, if a duration was given (a sim's is its own).
    end_ns: Option<u64>,
}

impl StageKind for Telemetry {
    const NAME: &'static str = "telemetry";
    const DOC: &'static str = "MAVLink from a serial port, UDP, TCP or a tlog, or an onboard log (DataFlash, ULog): packets and the drone's pose estimate";
    const INPUTS: &'static [PortSpec] = &[];
    const OUTPUTS: &'static [PortSpec] = &[PACKETS.spec(), QUAD.spec()];
    type Params = TelemetryParams;

    fn check(p: &TelemetryParams) -> Result<(), (&'static str, String)> {
        p.check()
    }

    fn build(ctx: &BuildContext, p: TelemetryParams) -> Result<StageImpl, StageError> {
        let duration_s = p.duration_s;
        if !(duration_s.is_finite() && duration_s >= 0.0) {
            return Err(StageError::config(format!("duration_s {duration_s}: expected zero or more seconds")));
        }
        let end_s = (duration_s > 0.0).then_some(duration_s);
        let feed: Box<dyn PacketFeed> = match &p.source {
            PacketSource::Sim => {
                let error = p.sim_error().map_err(|(name, e)| StageError::config(format!("{name}: {e}")))?;
                let truth = ctx.open_output("sim_truth.csv", Layout::Lines { header: Some(SIM_TRUTH_HEADER) })?;
                let truth_until = if ctx.attempt > 0 { last_truth_time(&truth.1)? } else { f64::NEG_INFINITY };
                let sim = QuadSim::new(error, Hover { rocking_deg: p.sim_rocking_deg, ..Hover::SWAYING });
                // A sim's duration is simulated time (it may run faster than real time).
                Box::new(SimFeed::new(sim, truth, truth_until, end_s))
            }
            PacketSource::Bin(path) => Box::new(Onboard::open(path, true).map_err(StageError::config)?),
            PacketSource::Ulog(path) => Box::new(Onboard::open(path, false).map_err(StageError::config)?),
            PacketSource::Tlog(path) => Box::new(Replay::open(path).map_err(StageError::config)?),
            PacketSource::Link(address) => {
                let beacon = p.heartbeat.then(|| Beacon::new(p.request_streams.then_some(p.stream_hz)));
                Box::new(Live::new(Link::open(address.clone()).map_err(StageError::device)?, beacon))
            }
        };
        let signing = match (p.signing.get(), &p.signing_key) {
            (Policy::Off, _) | (_, None) => Signing::off(),
            (policy, Some(key)) => Signing::new(policy, read_key(key.as_path()).map_err(StageError::config)?),
        };
        let intake = Intake::new(VehicleFilter::new(p.sysid, p.compid), signing);
        let mut t = Telemetry::on(feed, intake, p.pacing.get() == super::params::Pacing::Realtime);
        t.resume(ctx.resume);
        if p.source != PacketSource::Sim {
            t.end_ns = end_s.map(|d| monotonic_ns() + (d * 1e9) as u64);
        }
        Ok(StageImpl::Source(Box::new(t)))
    }
}

impl Telemetry {
    /// A stage on `feed` (without signing, every vehicle's pose taken) that has sent nothing yet.
    pub fn on(feed: Box<dyn PacketFeed>, intake: Intake, realtime: bool) -> Telemetry {
        let pacer = if feed.starts_at_zero() { Pacer::new(realtime).starting_at(0) } else { Pacer::new(realtime) };
        Telemetry { feed, pacer, intake, packets: 0, end_ns: None }
    }

    /// After a restart: carries on after the last packet an earlier life sent (`next` is its
    /// sequence number plus one), the feed paced on from there.
    fn resume(&mut self, next: u64) {
        if next == 0 {
            return;
        }
        self.packets = next;
        if let Some(t) = self.feed.resume(next) {
            self.pacer.pin(t);
        }
    }
}

/// CLOCK_MONOTONIC ns of an instant.
fn monotonic_at(t: Instant) -> u64 {
    monotonic_ns() + t.saturating_duration_since(Instant::now()).as_nanos() as u64
}

impl Source for Telemetry {
    fn capacity(&self, _port: usize) -> usize {
        std::mem::size_of::<MavPacket>()
    }

    fn poll(&mut self, out: &mut Outputs) -> Result<Poll, StageError> {
        if self.end_ns.is_some_and(|end| monotonic_ns() >= end) {
            return Ok(Poll::Ended);
        }
        if let Some(due) = self.feed.due_ns().and_then(|t| self.pacer.wait(t)) {
            return Ok(Poll::WaitUntil(due));
        }
        let (t_us, bytes) = match self.feed.next().map_err(StageError::from)? {
            Next::Logged { t_us, bytes } => (t_us, bytes),
            Next::Arrived(bytes) => (wall_us(), bytes),
            Next::Part { index, t_ms, part } => {
                out.set_origin(index, monotonic_ns());
                if let Some(q) = self.intake.part(t_ms, part) {
                    out.send(QUAD, &q)?;
                }
                return Ok(Poll::Ready);
            }
            Next::Idle { wake, beacon_due } => {
                // Woken for the next HEARTBEAT too, if it comes before anything else.
                let until_ns = [self.end_ns, beacon_due.map(monotonic_at)].into_iter().flatten().min();
                return Ok(match wake {
                    Wake::Readable(fd) => Poll::WaitReadable { fd, until_ns },
                    Wake::At(t) => Poll::WaitUntil(until_ns.map_or(monotonic_at(t), |e| e.min(monotonic_at(t)))),
                });
            }
            Next::Ended => return Ok(Poll::Ended),
        };
        out.set_origin(self.packets, monotonic_ns());
        self.packets += 1;
        let taken = self.intake.packet(t_us, bytes);
        if taken.record {
            out.send(PACKETS, &MavPacket::new(t_us, bytes))?;
        }
        if let Some(heard) = &taken.heard {
            self.feed.heard(heard);
        }
        if let Some(q) = taken.pose {
            out.send(QUAD, &q)?;
        }
        Ok(Poll::Ready)
    }

    fn counters(&self) -> Vec<(&'static str, u64)> {
        let c = self.feed.counts();
        vec![
            ("packets", self.packets),
            ("bad_bytes", c.damage.bad_bytes),
            ("crc_errors", c.damage.crc_errors),
            ("undecodable", self.intake.undecodable),
            ("reopened", c.reopened),
            ("other_vehicles", self.intake.vehicle.left_out()),
            ("heartbeats_sent", c.heartbeats),
            ("stream_requests_sent", c.requests),
        ]
        .into_iter()
        .chain(self.intake.counters())
        .collect()
    }

    fn summary(&self) -> Option<String> {
        self.intake.summary()
    }
}
