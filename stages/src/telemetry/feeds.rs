//! Where the drone's packets come from, behind one trait: a tlog replayed, an onboard log's
//! pose parts, a live link here; the simulated quadcopter in [`crate::synthetic::sim_feed`].
//! A feed hands out each packet where it lies (in the log in memory, in the link's buffer),
//! so none is copied on its way to shared memory; who takes it paces and stamps it.

use std::time::Instant;

use crate::telemetry::beacon::Beacon;
use crate::telemetry::framing::{scan, Damage, Scan};
use crate::telemetry::links::{Link, Wake};
use crate::telemetry::quad_pose::PosePart;

/// What a feed has next.
pub enum Next<'a> {
    /// A packet from a log, at its logged time (µs).
    Logged {
        t_us: u64,
        bytes: &'a [u8],
    },
    /// A packet that arrived just now, to be stamped by the clock of the run.
    Arrived(&'a [u8]),
    /// Pose part `index` of an onboard log, at the vehicle's ms.
    Part {
        index: u64,
        t_ms: u32,
        part: PosePart,
    },
    /// Nothing yet: wait for what `wake` says, or until `beacon_due` to say the next HEARTBEAT.
    Idle {
        wake: Wake,
        beacon_due: Option<Instant>,
    },
    Ended,
}

/// What a feed has counted.
#[derive(Default, Clone, Copy)]
pub struct FeedCounts {
    pub damage: Damage,
    pub reopened: u64,
    pub heartbeats: u64,
    pub requests: u64,
}

/// A decoded message heard, as a live link's beacon listens for its vehicle.
pub struct Heard {
    pub sysid: u8,
    pub compid: u8,
    pub msg: mavlink::ardupilotmega::MavMessage,
    pub carries_pose: bool,
}

pub trait PacketFeed: Send {
    /// The recording time (ns) the next item is due at, when it is paced at its recorded
    /// pace; None: due at once (a live link, the rest of a simulator's tick).
    fn due_ns(&self) -> Option<u64>;

    /// Whether the recording's clock starts at 0 whenever its first item comes (a simulator),
    /// rather than at the first item's time.
    fn starts_at_zero(&self) -> bool {
        false
    }

    fn next(&mut self) -> Result<Next<'_>, String>;

    /// Carries on after the first `next` items an earlier life sent; the recording time due
    /// now, if the feed is paced from there.
    fn resume(&mut self, next: u64) -> Option<u64>;

    /// A message decoded from this feed's packets (a live link's beacon answers its vehicle).
    fn heard(&mut self, _heard: &Heard) {}

    fn counts(&self) -> FeedCounts;
}

/// A tlog in memory, and where each of its valid packets is: (time µs, offset, length).
pub struct Replay {
    data: Vec<u8>,
    records: Vec<(u64, usize, usize)>,
    next: usize,
    damage: Damage,
}

impl Replay {
    pub fn open(path: &str) -> Result<Replay, String> {
        let data = std::fs::read(path).map_err(|e| format!("{path}: {e}"))?;
        let mut records = Vec::new();
        let damage = crate::telemetry::tlog::read(&data, |t, p| {
            let offset = p.payload.as_ptr() as usize - data.as_ptr() as usize;
            let header = if p.version == mavlink::MavlinkVersion::V1 { 6 } else { 10 };
            records.push((t, offset - header, p.len));
        });
        if records.is_empty() {
            return Err(format!("{path}: no MAVLink packet in {} bytes: not a telemetry log (.tlog)", data.len()));
        }
        Ok(Replay { data, records, next: 0, damage })
    }
}

impl PacketFeed for Replay {
    fn due_ns(&self) -> Option<u64> {
        self.records.get(self.next).map(|r| r.0 * 1000)
    }

    fn next(&mut self) -> Result<Next<'_>, String> {
        let Some(&(t, offset, len)) = self.records.get(self.next) else { return Ok(Next::Ended) };
        self.next += 1;
        let n = len.min(mavlink::MAX_FRAME_SIZE);
        Ok(Next::Logged { t_us: t, bytes: &self.data[offset..offset + n] })
    }

    fn resume(&mut self, next: u64) -> Option<u64> {
        self.next = next as usize;
        None
    }

    fn counts(&self) -> FeedCounts {
        FeedCounts { damage: self.damage, ..FeedCounts::default() }
    }
}

/// An onboard log's pose parts, in order: (vehicle ms, attitude or position).
pub struct Onboard {
    parts: Vec<(u32, PosePart)>,
    next: usize,
}

impl Onboard {
    /// An ArduPilot DataFlash log (`bin`) or a PX4 ULog.
    pub fn open(path: &str, bin: bool) -> Result<Onboard, String> {
        let parts = if bin {
            crate::telemetry::dataflash::pose_parts(path)?
        } else {
            crate::telemetry::ulog::pose_parts(path)?
        };
        Ok(Onboard { parts, next: 0 })
    }
}

impl PacketFeed for Onboard {
    fn due_ns(&self) -> Option<u64> {
        self.parts.get(self.next).map(|p| p.0 as u64 * 1_000_000)
    }

    fn next(&mut self) -> Result<Next<'_>, String> {
        let Some(&(t_ms, part)) = self.parts.get(self.next) else { return Ok(Next::Ended) };
        self.next += 1;
        Ok(Next::Part { index: self.next as u64 - 1, t_ms, part })
    }

    fn resume(&mut self, next: u64) -> Option<u64> {
        self.next = next as usize;
        None
    }

    fn counts(&self) -> FeedCounts {
        FeedCounts::default()
    }
}

/// A live link, the bytes read from it not yet framed (`buf[start..end]`), and what the
/// stage says on it (its HEARTBEAT, stream requests), written through `said`.
pub struct Live {
    link: Link,
    buf: Vec<u8>,
    start: usize,
    end: usize,
    beacon: Option<Beacon>,
    said: Vec<u8>,
    damage: Damage,
}

impl Live {
    pub fn new(link: Link, beacon: Option<Beacon>) -> Live {
        Live {
            link,
            buf: vec![0; 1 << 16],
            start: 0,
            end: 0,
            beacon,
            said: Vec::with_capacity(128),
            damage: Damage::default(),
        }
    }

    /// Reads what the link has, saying the beacon first if it is due; false if nothing came.
    fn fill(&mut self) -> bool {
        self.buf.copy_within(self.start..self.end, 0);
        self.end -= self.start;
        self.start = 0;
        if let Some(b) = self.beacon.as_mut() {
            let now = Instant::now();
            if now >= b.next_due() {
                b.due(now, &mut self.said);
                self.link.write(&self.said);
            }
        }
        let n = self.link.read(&mut self.buf[self.end..]);
        self.end += n;
        n > 0
    }
}

impl PacketFeed for Live {
    fn due_ns(&self) -> Option<u64> {
        None
    }

    /// The next whole packet, reading as it needs to; damaged bytes counted and skipped.
    fn next(&mut self) -> Result<Next<'_>, String> {
        loop {
            match scan(&self.buf[self.start..self.end]) {
                Scan::Packet(p) => {
                    let from = self.start;
                    self.start += p.len;
                    return Ok(Next::Arrived(&self.buf[from..self.start]));
                }
                Scan::Garbage => {
                    self.damage.bad_bytes += 1;
                    self.start += 1;
                }
                Scan::BadCrc => {
                    self.damage.bad_bytes += 1;
                    self.damage.crc_errors += 1;
                    self.start += 1;
                }
                Scan::Incomplete => {
                    if !self.fill() {
                        let beacon_due = self.beacon.as_ref().map(Beacon::next_due);
                        return Ok(Next::Idle { wake: self.link.wake(), beacon_due });
                    }
                }
            }
        }
    }

    /// A live link goes on with what arrives now.
    fn resume(&mut self, _next: u64) -> Option<u64> {
        None
    }

    fn heard(&mut self, h: &Heard) {
        if let Some(b) = self.beacon.as_mut() {
            b.heard(h.sysid, h.compid, &h.msg, h.carries_pose);
        }
    }

    fn counts(&self) -> FeedCounts {
        FeedCounts {
            damage: self.damage,
            reopened: self.link.reopened,
            heartbeats: self.beacon.as_ref().map_or(0, |b| b.heartbeats),
            requests: self.beacon.as_ref().map_or(0, |b| b.requests),
        }
    }
}
