//! What becomes of each packet the drone sends: its signature checked, the vehicle it is
//! from, its pose parts checked and merged into the drone's pose stream, and all that is
//! left out counted by why.

use crate::messages::QuadPose;
use crate::telemetry::feeds::Heard;
use crate::telemetry::framing::{scan, Scan};
use crate::telemetry::quad_pose::{Merger, PosePart, Rejected};
use crate::telemetry::signing::{Dropped, Signing};
use crate::telemetry::vehicle::VehicleFilter;

pub struct Intake {
    merger: Merger,
    pub vehicle: VehicleFilter,
    signing: Signing,
    /// Packets dropped by signing, by [`Dropped::ALL`]'s order.
    unsigned: [u64; Dropped::ALL.len()],
    /// Pose parts left out for values no vehicle can have, by [`Rejected::ALL`]'s order.
    rejected: [u64; Rejected::ALL.len()],
    pub undecodable: u64,
}

/// What one packet gave.
pub struct Taken {
    /// Whether it goes on as it came (to be recorded): not dropped by signing.
    pub record: bool,
    /// The drone's pose, if the packet completed one.
    pub pose: Option<QuadPose>,
    /// The message decoded, for the feed to hear (a live link's beacon answers its vehicle).
    pub heard: Option<Heard>,
}

impl Intake {
    pub fn new(vehicle: VehicleFilter, signing: Signing) -> Intake {
        Intake {
            merger: Merger::default(),
            vehicle,
            signing,
            unsigned: [0; Dropped::ALL.len()],
            rejected: [0; Rejected::ALL.len()],
            undecodable: 0,
        }
    }

    /// One packet, logged or arrived at `t_us`.
    pub fn packet(&mut self, t_us: u64, bytes: &[u8]) -> Taken {
        let passed = Taken { record: true, pose: None, heard: None };
        if let Err(why) = self.signing.check(bytes) {
            self.unsigned[why.slot()] += 1;
            return Taken { record: false, ..passed };
        }
        let Scan::Packet(p) = scan(bytes) else { return passed };
        let Some(msg) = p.decode() else {
            self.undecodable += 1;
            return passed;
        };
        let carries_pose = Merger::carries_pose(&msg);
        let pose = if carries_pose && !self.vehicle.admits(p.sysid, p.compid) {
            None
        } else {
            let merged = self.merger.update(t_us, &msg);
            self.merged(merged)
        };
        Taken { pose, heard: Some(Heard { sysid: p.sysid, compid: p.compid, msg, carries_pose }), ..passed }
    }

    /// One pose part of an onboard log, at the vehicle's `t_ms`.
    pub fn part(&mut self, t_ms: u32, part: PosePart) -> Option<QuadPose> {
        let merged = self.merger.part(t_ms, part);
        self.merged(merged)
    }

    fn merged(&mut self, merged: Result<Option<QuadPose>, Rejected>) -> Option<QuadPose> {
        merged.unwrap_or_else(|why| {
            self.rejected[why.slot()] += 1;
            None
        })
    }

    /// Counters of what was left out, by kind.
    pub fn counters(&self) -> impl Iterator<Item = (&'static str, u64)> + '_ {
        let rejected = Rejected::ALL.iter().zip(self.rejected).map(|(r, n)| (r.counter(), n));
        rejected.chain(Dropped::ALL.iter().zip(self.unsigned).map(|(d, n)| (d.counter(), n)))
    }

    /// What was left out of the drone's pose, if anything: packets dropped by signing, other
    /// vehicles' messages and values no vehicle can have.
    pub fn summary(&self) -> Option<String> {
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
