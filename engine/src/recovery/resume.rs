//! Where a restarted stage carries on from. A stage's runner keeps a few counters in a small
//! file of the run's state folder, mapped into memory: a store per message, no system call,
//! and the kernel keeps the page whatever kills the process. A restarted stage reads them:
//! - a source resumes after the last frame or record it sent, so nothing is sent twice and
//!   nothing is skipped;
//! - every output carries on its count of messages, so that consumers see one unbroken
//!   sequence across the producer's lives (a gap means a message lost, never a restart);
//! - every input knows the last message it processed and where it came from, so the
//!   messages a restart cost are counted, not guessed, and a source's message sent again
//!   is dropped even when the consumer was restarted too (see [`crate::recovery::ledger`]).
//!
//! (Sinks carry on their files instead, see [`crate::stage::spec::BuildContext::open_output`].)

use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};

use crate::recovery::ledger::Origin;

/// The counters of one stage, shared by all its lives.
pub struct Progress {
    map: *mut libc::c_void,
    len: usize,
    outputs: usize,
    inputs: usize,
}

// SAFETY: the mapping is only reached through the AtomicU64s it holds.
unsafe impl Send for Progress {}

/// Cell 0: a source's next sequence number. Then one cell per output, one per input (the
/// last message's number), and two per input (its origin: source sequence number, stage).
const FIRST_OUTPUT: usize = 1;
const CELLS_PER_INPUT: usize = 3;

impl Progress {
    /// Maps `path` (made if need be) for a stage with this many outputs and inputs.
    pub fn open(path: &Path, outputs: usize, inputs: usize) -> Result<Progress, String> {
        use std::os::fd::AsRawFd;
        let len = (FIRST_OUTPUT + outputs + CELLS_PER_INPUT * inputs) * 8;
        let err = |e: std::io::Error| format!("{}: {e}", path.display());
        let file =
            std::fs::OpenOptions::new().read(true).write(true).create(true).truncate(false).open(path).map_err(err)?;
        if file.metadata().map_err(err)?.len() < len as u64 {
            file.set_len(len as u64).map_err(err)?;
        }
        // SAFETY: a shared mapping of `len` bytes of a file we hold open, at least that long; checked below.
        let map = unsafe {
            libc::mmap(
                std::ptr::null_mut(),
                len,
                libc::PROT_READ | libc::PROT_WRITE,
                libc::MAP_SHARED,
                file.as_raw_fd(),
                0,
            )
        };
        if map == libc::MAP_FAILED {
            return Err(format!("{}: cannot map: {}", path.display(), std::io::Error::last_os_error()));
        }
        Ok(Progress { map, len, outputs, inputs })
    }

    fn cell(&self, i: usize) -> &AtomicU64 {
        assert!(i * 8 < self.len, "progress cell {i} of {}", self.len / 8);
        // SAFETY: the mapping is page-aligned, `len` bytes long and lives as long as self.
        unsafe { &*(self.map as *const AtomicU64).add(i) }
    }

    /// A source's sequence number after the last one sent, by this life or an earlier one.
    pub fn next_seq(&self) -> u64 {
        self.cell(0).load(Ordering::Acquire)
    }

    pub fn sent_seq(&self, seq: u64) {
        self.cell(0).store(seq + 1, Ordering::Release);
    }

    /// Messages sent on output `port` so far, over every life.
    pub fn port_sent(&self, port: usize) -> u64 {
        self.cell(FIRST_OUTPUT + port.min(self.outputs.saturating_sub(1))).load(Ordering::Acquire)
    }

    pub fn set_port_sent(&self, port: usize, n: u64) {
        if port < self.outputs {
            self.cell(FIRST_OUTPUT + port).store(n, Ordering::Release);
        }
    }

    /// The port sequence number of the last message processed from input `port`.
    pub fn seen(&self, port: usize) -> u64 {
        if port < self.inputs {
            self.cell(FIRST_OUTPUT + self.outputs + port).load(Ordering::Acquire)
        } else {
            0
        }
    }

    /// Where the last message processed from input `port` came from.
    pub fn seen_origin(&self, port: usize) -> Origin {
        if port < self.inputs {
            let at = self.origin_cell(port);
            (self.cell(at).load(Ordering::Acquire), self.cell(at + 1).load(Ordering::Acquire) as u32)
        } else {
            crate::recovery::ledger::NO_ORIGIN
        }
    }

    /// Input `port`'s last message processed: its number and its origin. The origin is
    /// stored first: killed between the two stores, a restarted life knows an origin one
    /// message ahead of the number, which matches no repeat (the message is processed again,
    /// as it would be without the origin), never the other way round.
    pub fn set_seen(&self, port: usize, port_seq: u64, origin: Origin) {
        if port < self.inputs {
            let at = self.origin_cell(port);
            self.cell(at).store(origin.0, Ordering::Release);
            self.cell(at + 1).store(u64::from(origin.1), Ordering::Release);
            self.cell(FIRST_OUTPUT + self.outputs + port).store(port_seq, Ordering::Release);
        }
    }

    fn origin_cell(&self, port: usize) -> usize {
        FIRST_OUTPUT + self.outputs + self.inputs + 2 * port
    }
}

impl Drop for Progress {
    fn drop(&mut self) {
        // SAFETY: unmapping what open() mapped, once.
        unsafe { libc::munmap(self.map, self.len) };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A second life reads what the first one stored, through the file alone.
    #[test]
    fn progress_outlives_its_mapping() {
        let path = std::env::temp_dir().join(format!("posewatch-progress-test-{}", std::process::id()));
        let _ = std::fs::remove_file(&path);
        {
            let p = Progress::open(&path, 2, 1).unwrap();
            assert_eq!((p.next_seq(), p.port_sent(1), p.seen(0)), (0, 0, 0));
            p.sent_seq(41);
            p.set_port_sent(1, 7);
            p.set_seen(0, 9, (12, 3));
        }
        let bytes = std::fs::read(&path).unwrap();
        let cells: Vec<u64> = bytes.chunks(8).map(|c| u64::from_ne_bytes(c.try_into().unwrap())).collect();
        assert_eq!(cells, vec![42, 0, 7, 9, 12, 3]);
        let p = Progress::open(&path, 2, 1).unwrap();
        assert_eq!((p.next_seq(), p.port_sent(0), p.port_sent(1), p.seen(0), p.seen_origin(0)), (42, 0, 7, 9, (12, 3)));
        drop(p);
        std::fs::remove_file(&path).unwrap();
    }

    /// A consumer and its source killed together: the source sends its last frame again,
    /// under the same number, and the consumer's next life, built from what the file kept,
    /// drops it. Without the origin, the next life would take it.
    #[test]
    fn a_restarted_consumer_drops_its_restarted_sources_repeat() {
        use crate::message::Header;
        use crate::recovery::ledger::{Arrival, Ledger, NO_ORIGIN};
        use crate::transport::queue::QueuePolicy;
        let path = std::env::temp_dir().join(format!("posewatch-progress-origin-test-{}", std::process::id()));
        let _ = std::fs::remove_file(&path);
        let mut frame = Header { port_seq: 200, ..Header::data(200, 1_000) };
        frame.hops[0].stage = 0;
        frame.n_hops = 1;
        {
            let first_life = Progress::open(&path, 1, 1).unwrap();
            let mut ledger = Ledger::new(QueuePolicy::All);
            assert_eq!(ledger.arrived(&frame, 0), Arrival::New);
            first_life.set_seen(0, frame.port_seq, ledger.last_origin());
        }
        let again = Header { t_capture_ns: 9_999, ..frame };
        let p = Progress::open(&path, 1, 1).unwrap();
        let mut next_life = Ledger::after_restart(QueuePolicy::All, p.seen(0), p.seen_origin(0));
        assert_eq!(next_life.arrived(&again, 0), Arrival::Repeat);
        assert_eq!(Ledger::after_restart(QueuePolicy::All, p.seen(0), NO_ORIGIN).arrived(&again, 0), Arrival::New);
        drop(p);
        std::fs::remove_file(&path).unwrap();
    }
}
