//! What a run writes survives a power cut (the normal end of a battery on a post).
//!
//! - A sink's rows: every file [`crate::stage::spec::BuildContext::open_output`] opens is synced to
//!   the disk every `sync_s` (1 s unless the graph's `[graph]` says) by one thread of the stage's process, off the stage's
//!   hot path (an fsync on an SD card can take a tenth of a second), and once more when the
//!   stage ends ([`sync_now`]). A sink flushes whole rows to the kernel as it writes them, so
//!   a cut loses at most the last interval's rows, and a restart cuts a torn last row back.
//! - A file written whole at the end (compare.json, a report): [`write`] puts it beside its
//!   place, syncs it, renames it over, and syncs the folder, so a cut leaves the old file or
//!   the new one, never a torn one.

use std::fs::File;
use std::io::Write;
use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Mutex, OnceLock};
use std::time::Duration;

/// How often a sink's rows are made durable (s), unless the graph's `sync_s` says otherwise:
/// a power cut loses at most this.
pub const DEFAULT_SYNC_S: f64 = 1.0;

/// How often a sink's rows are made durable, ms: the graph's `sync_s` ([`set_interval`]).
static INTERVAL_MS: AtomicU64 = AtomicU64::new((DEFAULT_SYNC_S * 1e3) as u64);

/// Syncs every `seconds` from now on (a stage's process sets its graph's `sync_s`).
pub fn set_interval(seconds: f64) {
    INTERVAL_MS.store((seconds * 1e3).round().max(10.0) as u64, Ordering::Relaxed);
}

/// Files kept synced at once in one process: a stage has a few.
const MAX_KEPT: usize = 256;

/// Every file kept synced in this process, and the thread that does it.
fn kept() -> &'static Mutex<Vec<File>> {
    static KEPT: OnceLock<Mutex<Vec<File>>> = OnceLock::new();
    KEPT.get_or_init(|| {
        let started = std::thread::Builder::new().name("durable-sync".into()).spawn(|| loop {
            std::thread::sleep(Duration::from_millis(INTERVAL_MS.load(Ordering::Relaxed)));
            sync_now();
        });
        if let Err(e) = started {
            eprintln!("posewatch: cannot start the thread that syncs output files ({e}); they are synced when each stage ends");
        }
        Mutex::new(Vec::new())
    })
}

/// Keeps `file` synced to the disk from now on (a handle of its own, so the caller's writer
/// is not touched).
pub fn keep_synced(file: &File) -> std::io::Result<()> {
    let own = file.try_clone()?;
    let mut files = kept().lock().unwrap_or_else(|p| p.into_inner());
    // A process that runs graph after graph (a study) would otherwise hold every file it
    // ever wrote open: the oldest, long finished and synced, go.
    if files.len() >= MAX_KEPT {
        files.remove(0);
    }
    files.push(own);
    Ok(())
}

/// Syncs every file kept, now. A file that cannot be synced (a full disk, a pulled stick) is
/// said once here; its writer meets the same fault and fails the stage by name.
pub fn sync_now() {
    let files = kept().lock().unwrap_or_else(|p| p.into_inner());
    for f in files.iter() {
        let _ = f.sync_data();
    }
}

/// Writes `bytes` to `path` so that a power cut leaves either the old file or the new one.
pub fn write(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let tmp = tmp_beside(path);
    let mut f = File::create(&tmp)?;
    f.write_all(bytes)?;
    f.sync_all()?;
    drop(f);
    rename(&tmp, path)
}

/// Renames a finished file `tmp` over `path` durably: the data first, then the name.
pub fn rename(tmp: &Path, path: &Path) -> std::io::Result<()> {
    File::open(tmp)?.sync_all()?;
    std::fs::rename(tmp, path)?;
    let folder = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    File::open(folder)?.sync_all()
}

fn tmp_beside(path: &Path) -> std::path::PathBuf {
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(".tmp");
    path.with_file_name(name)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_whole_file_replaces_the_old_one_and_leaves_no_temporary() {
        let dir = std::env::temp_dir().join(format!("posewatch-durable-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("compare.json");
        write(&path, b"{\"old\": 1}").unwrap();
        write(&path, b"{\"new\": 2}").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"{\"new\": 2}");
        assert!(!dir.join("compare.json.tmp").exists());
        let kept_before = kept().lock().unwrap().len();
        keep_synced(&File::open(&path).unwrap()).unwrap();
        assert_eq!(kept().lock().unwrap().len(), kept_before + 1);
        sync_now();
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
