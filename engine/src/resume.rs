//! Where a restarted stage carries on from. A source's runner marks, after every message it
//! sends, that message's sequence number in a small file of the run's state folder, mapped
//! into memory: a store, no system call, and the kernel keeps the page whatever kills the
//! process. A restarted source reads it and resumes after that frame or record, so nothing
//! is sent twice and nothing is skipped. (Sinks carry on their files instead, see
//! [`crate::spec::BuildContext::open_output`].)

use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};

/// The last sequence number sent, plus one (0: nothing sent yet).
pub struct Mark {
    map: *mut libc::c_void,
}

// SAFETY: the mapping is only reached through the AtomicU64 it holds.
unsafe impl Send for Mark {}

const SIZE: usize = 8;

impl Mark {
    /// Maps `path` (made if need be): the mark of one stage, shared by all its lives.
    pub fn open(path: &Path) -> Result<Mark, String> {
        use std::os::fd::AsRawFd;
        let file = std::fs::OpenOptions::new().read(true).write(true).create(true).truncate(false).open(path).map_err(|e| format!("{}: {e}", path.display()))?;
        if file.metadata().map_err(|e| format!("{}: {e}", path.display()))?.len() < SIZE as u64 {
            file.set_len(SIZE as u64).map_err(|e| format!("{}: {e}", path.display()))?;
        }
        // SAFETY: a shared mapping of 8 bytes of a file we hold open; checked below.
        let map = unsafe { libc::mmap(std::ptr::null_mut(), SIZE, libc::PROT_READ | libc::PROT_WRITE, libc::MAP_SHARED, file.as_raw_fd(), 0) };
        if map == libc::MAP_FAILED {
            return Err(format!("{}: cannot map: {}", path.display(), std::io::Error::last_os_error()));
        }
        Ok(Mark { map })
    }

    fn cell(&self) -> &AtomicU64 {
        // SAFETY: the mapping is page-aligned, 8 bytes long and lives as long as self.
        unsafe { &*(self.map as *const AtomicU64) }
    }

    /// The sequence number after the last one sent, by this life or an earlier one.
    pub fn next(&self) -> u64 {
        self.cell().load(Ordering::Acquire)
    }

    pub fn sent(&self, seq: u64) {
        self.cell().store(seq + 1, Ordering::Release);
    }
}

impl Drop for Mark {
    fn drop(&mut self) {
        // SAFETY: unmapping what open() mapped, once.
        unsafe { libc::munmap(self.map, SIZE) };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A second life reads what the first one marked, through the file alone.
    #[test]
    fn a_mark_outlives_its_mapping() {
        let path = std::env::temp_dir().join(format!("posewatch-mark-test-{}", std::process::id()));
        let _ = std::fs::remove_file(&path);
        {
            let m = Mark::open(&path).unwrap();
            assert_eq!(m.next(), 0);
            m.sent(41);
        }
        assert_eq!(std::fs::read(&path).unwrap(), 42u64.to_ne_bytes());
        assert_eq!(Mark::open(&path).unwrap().next(), 42);
        std::fs::remove_file(&path).unwrap();
    }
}
