//! The inputs of a stateful stage, kept so that a restart can rebuild its state. A worker
//! that asks for one ([`crate::stage::Worker::journaled`]) has every message it takes
//! appended here, one whole record per write, before it processes it; a restarted life
//! first gives the recorded ones back to [`crate::stage::Worker::restore`], then goes on with
//! live input. A record cut off by a crash is dropped.

use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};

/// A record: the input port and the payload's length (u32 each, native order), then the payload.
const HEAD: usize = 8;

pub struct Journal {
    file: File,
    path: PathBuf,
    buf: Vec<u8>,
    /// What an earlier life recorded, until it is restored.
    earlier: Vec<u8>,
}

impl Journal {
    /// Opens `path`: afresh on a first start, carried on (after its whole records) on a restart.
    pub fn open(path: &Path, restart: bool) -> Result<Journal, String> {
        let fail = |e: std::io::Error| format!("{}: {e}", path.display());
        let earlier = if restart {
            std::fs::read(path).or_else(|e| {
                if e.kind() == std::io::ErrorKind::NotFound {
                    Ok(Vec::new())
                } else {
                    Err(fail(e))
                }
            })?
        } else {
            Vec::new()
        };
        let whole = whole(&earlier);
        let file = std::fs::OpenOptions::new().create(true).write(true).truncate(!restart).open(path).map_err(fail)?;
        file.set_len(whole as u64).map_err(fail)?;
        let mut j = Journal { file, path: path.to_path_buf(), buf: Vec::with_capacity(4096), earlier };
        j.earlier.truncate(whole);
        std::io::Seek::seek(&mut j.file, std::io::SeekFrom::End(0)).map_err(fail)?;
        Ok(j)
    }

    /// Appends one input in a single write, so that a crash leaves whole records but the last.
    pub fn record(&mut self, port: usize, payload: &[u8]) -> Result<(), String> {
        self.buf.clear();
        self.buf.extend_from_slice(&(port as u32).to_ne_bytes());
        self.buf.extend_from_slice(&(payload.len() as u32).to_ne_bytes());
        self.buf.extend_from_slice(payload);
        self.file.write_all(&self.buf).map_err(|e| format!("{}: {e}", self.path.display()))
    }

    /// Takes what an earlier life recorded: (port, payload) records, in order.
    pub fn take_earlier(&mut self) -> Vec<u8> {
        std::mem::take(&mut self.earlier)
    }
}

/// The records of `bytes`, in order.
pub fn records(bytes: &[u8]) -> impl Iterator<Item = (usize, &[u8])> {
    let mut at = 0;
    std::iter::from_fn(move || {
        let (port, len) = head(bytes.get(at..)?)?;
        let payload = bytes.get(at + HEAD..at + HEAD + len)?;
        at += HEAD + len;
        Some((port, payload))
    })
}

fn head(b: &[u8]) -> Option<(usize, usize)> {
    let port = u32::from_ne_bytes(b.get(0..4)?.try_into().ok()?) as usize;
    let len = u32::from_ne_bytes(b.get(4..8)?.try_into().ok()?) as usize;
    Some((port, len))
}

/// The length of the whole records at the start of `bytes`.
fn whole(bytes: &[u8]) -> usize {
    let mut at = 0;
    while let Some((_, len)) = bytes.get(at..).and_then(head) {
        if bytes.len() < at + HEAD + len {
            break;
        }
        at += HEAD + len;
    }
    at
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A restart reads back what was recorded, but for a record a crash cut off; and goes on
    /// appending after it.
    #[test]
    fn a_restart_reads_back_whole_records() {
        let path = std::env::temp_dir().join(format!("posewatch-journal-test-{}", std::process::id()));
        {
            let mut j = Journal::open(&path, false).unwrap();
            j.record(0, b"first").unwrap();
            j.record(1, b"second one").unwrap();
            j.record(0, b"cut").unwrap();
        }
        let len = std::fs::metadata(&path).unwrap().len();
        std::fs::OpenOptions::new().write(true).open(&path).unwrap().set_len(len - 2).unwrap();
        let mut j = Journal::open(&path, true).unwrap();
        let earlier = j.take_earlier();
        assert_eq!(records(&earlier).collect::<Vec<_>>(), vec![(0, &b"first"[..]), (1, &b"second one"[..])]);
        j.record(1, b"after").unwrap();
        drop(j);
        let all = std::fs::read(&path).unwrap();
        assert_eq!(records(&all).map(|r| r.1).collect::<Vec<_>>(), vec![&b"first"[..], b"second one", b"after"]);
        assert!(Journal::open(&path, false).unwrap().take_earlier().is_empty(), "a first start begins afresh");
        std::fs::remove_file(&path).unwrap();
    }
}
