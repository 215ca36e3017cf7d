//! Where a restarted stage carries on from. A stage's runner keeps a few counters in a small
//! file of the run's state folder, mapped into memory: a store per message, no system call,
//! and the kernel keeps the page whatever kills the process. A restarted stage reads them:
//! - a source resumes after the last frame or record it sent, so nothing is sent twice and
//!   nothing is skipped;
//! - every output carries on its count of messages, so that consumers see one unbroken
//!   sequence across the producer's lives (a gap means a message lost, never a restart);
//! - every input knows the last message it processed, so the messages a restart cost are
//!   counted, not guessed.
//!
//! (Sinks carry on their files instead, see [`crate::spec::BuildContext::open_output`].)

use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};

/// The counters of one stage, shared by all its lives.
pub struct Progress {
    map: *mut libc::c_void,
    len: usize,
    outputs: usize,
    inputs: usize,
}

// SAFETY: the mapping is only reached through the AtomicU64s it holds.
unsafe impl Send for Progress {}

/// Cell 0: a source's next sequence number. Then one cell per output, then one per input.
const FIRST_OUTPUT: usize = 1;

impl Progress {
    /// Maps `path` (made if need be) for a stage with this many outputs and inputs.
    pub fn open(path: &Path, outputs: usize, inputs: usize) -> Result<Progress, String> {
        use std::os::fd::AsRawFd;
        let len = (FIRST_OUTPUT + outputs + inputs) * 8;
        let err = |e: std::io::Error| format!("{}: {e}", path.display());
        let file = std::fs::OpenOptions::new().read(true).write(true).create(true).truncate(false).open(path).map_err(err)?;
        if file.metadata().map_err(err)?.len() < len as u64 {
            file.set_len(len as u64).map_err(err)?;
        }
        // SAFETY: a shared mapping of `len` bytes of a file we hold open, at least that long; checked below.
        let map = unsafe { libc::mmap(std::ptr::null_mut(), len, libc::PROT_READ | libc::PROT_WRITE, libc::MAP_SHARED, file.as_raw_fd(), 0) };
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

    pub fn set_seen(&self, port: usize, port_seq: u64) {
        if port < self.inputs {
            self.cell(FIRST_OUTPUT + self.outputs + port).store(port_seq, Ordering::Release);
        }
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
            p.set_seen(0, 9);
        }
        let bytes = std::fs::read(&path).unwrap();
        let cells: Vec<u64> = bytes.chunks(8).map(|c| u64::from_ne_bytes(c.try_into().unwrap())).collect();
        assert_eq!(cells, vec![42, 0, 7, 9]);
        let p = Progress::open(&path, 2, 1).unwrap();
        assert_eq!((p.next_seq(), p.port_sent(0), p.port_sent(1), p.seen(0)), (42, 0, 7, 9));
        drop(p);
        std::fs::remove_file(&path).unwrap();
    }
}
