//! The simulated quadcopter as a packet feed (the `telemetry` stage's `sim` source): each
//! tick's packets in turn, and beside them its truth, a row a tick, flushed as it is written.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::PathBuf;

use crate::synthetic::quad_sim::QuadSim;
use crate::telemetry::feeds::{FeedCounts, Next, PacketFeed};
use crate::telemetry::framing::{scan, Scan};

pub const SIM_TRUTH_HEADER: &str = "t_s,time_boot_ms,north_m,east_m,down_m,roll_deg,pitch_deg,yaw_deg";

/// The time of the last row of a truth file an earlier life wrote (cut back to whole rows
/// by `open_output`); minus infinity if it has only its header.
pub fn last_truth_time(path: &std::path::Path) -> Result<f64, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let Some((n, last)) = text.lines().enumerate().last().filter(|(n, _)| *n > 0) else { return Ok(f64::NEG_INFINITY) };
    let field = last.split(',').next().unwrap_or_default();
    field.parse().map_err(|_| format!("{}:{}: `{field}`: expected the row's time in seconds", path.display(), n + 1))
}

/// The simulator, the wire bytes of its current tick not yet handed out (`bytes[start..]`),
/// and its truth file.
pub struct SimFeed {
    sim: QuadSim,
    bytes: Vec<u8>,
    start: usize,
    t_s: f64,
    truth: BufWriter<File>,
    truth_path: PathBuf,
    /// The time of the last truth row on disk, from an earlier life (one killed after a
    /// tick's row and before it stored the tick's first packet as sent resumes into that
    /// tick, which has its row already).
    truth_until: f64,
    /// The simulated time it ends at, if it does.
    end_s: Option<f64>,
}

impl SimFeed {
    pub fn new(sim: QuadSim, truth: (BufWriter<File>, PathBuf), truth_until: f64, end_s: Option<f64>) -> SimFeed {
        let (truth, truth_path) = truth;
        SimFeed { sim, bytes: Vec::with_capacity(512), start: 0, t_s: 0.0, truth, truth_path, truth_until, end_s }
    }

    fn at_tick_end(&self) -> bool {
        self.start >= self.bytes.len()
    }

    /// The next tick: its packets, and its truth row (rows to the microsecond, ticks 5 ms apart).
    fn tick(&mut self) -> std::io::Result<()> {
        self.step();
        if self.t_s - self.truth_until <= 1e-6 {
            return Ok(());
        }
        let (ned, rpy) = self.sim.truth(self.t_s);
        let d = rpy.map(f64::to_degrees);
        let t = self.t_s;
        let ms = (t * 1e3).round() as u32;
        writeln!(self.truth, "{t:.6},{ms},{},{},{},{},{},{}", ned[0], ned[1], ned[2], d[0], d[1], d[2])?;
        self.truth.flush()
    }

    /// The simulator's next tick, its packets not yet handed out.
    fn step(&mut self) {
        self.bytes.clear();
        self.start = 0;
        self.t_s = self.sim.step(&mut self.bytes);
    }

    fn io(&self, e: std::io::Error) -> String {
        format!("{}: {e}", self.truth_path.display())
    }
}

impl PacketFeed for SimFeed {
    /// A tick is due at its simulated time; the packets within it at once.
    fn due_ns(&self) -> Option<u64> {
        let t = self.sim.next_time();
        (self.at_tick_end() && !self.end_s.is_some_and(|end| t >= end)).then_some((t * 1e9) as u64)
    }

    fn starts_at_zero(&self) -> bool {
        true
    }

    fn next(&mut self) -> Result<Next<'_>, String> {
        if self.at_tick_end() {
            if self.end_s.is_some_and(|end| self.sim.next_time() >= end) {
                self.truth.flush().map_err(|e| self.io(e))?;
                return Ok(Next::Ended);
            }
            self.tick().map_err(|e| self.io(e))?;
        }
        let Scan::Packet(p) = scan(&self.bytes[self.start..]) else {
            return Err("the simulator wrote a packet that does not frame".into());
        };
        let from = self.start;
        self.start += p.len;
        Ok(Next::Arrived(&self.bytes[from..self.start]))
    }

    /// The simulator is deterministic: stepped unsent up to the packet after the last an
    /// earlier life sent, its pacing going on from there.
    fn resume(&mut self, next: u64) -> Option<u64> {
        let mut skipped = 0;
        while skipped < next {
            self.step();
            while let (true, Scan::Packet(p)) = (skipped < next, scan(&self.bytes[self.start..])) {
                self.start += p.len;
                skipped += 1;
            }
        }
        Some((self.t_s * 1e9) as u64)
    }

    fn counts(&self) -> FeedCounts {
        FeedCounts::default()
    }
}
