//! Where a run's shared memory and iceoryx2's files live, and the sweeping of what a killed
//! run left behind.

use std::os::unix::fs::DirBuilderExt;
use std::path::{Path, PathBuf};

/// Where iceoryx2 keeps the shared memory of a run, each file named with the run's prefix.
/// (Its node and service files are in the run's state folder, see [`iceoryx_root`].)
const SHM: &str = "/dev/shm";
const STATE_PREFIX: &str = "posewatch-";

/// The run's state folder, private to this user, and new: a folder someone made in advance
/// is refused.
pub fn make_state_dir(prefix: &str) -> Result<PathBuf, String> {
    let dir = state_dir_of(prefix);
    std::fs::DirBuilder::new()
        .mode(0o700)
        .create(&dir)
        .map_err(|e| format!("cannot create the run's state folder {}: {e}", dir.display()))?;
    Ok(dir)
}

/// Where the state folder of the run with this prefix is.
pub fn state_dir_of(prefix: &str) -> PathBuf {
    state_base().join(format!("{STATE_PREFIX}{prefix}"))
}

/// iceoryx2's root (its node and service files) inside a run's state folder.
pub fn iceoryx_root(state_dir: &Path) -> PathBuf {
    state_dir.join("iceoryx2")
}

/// Where runs keep their state folders: the user's runtime folder (private, in memory) if
/// there is one, else the temporary folder.
fn state_base() -> PathBuf {
    std::env::var_os("XDG_RUNTIME_DIR").map(PathBuf::from).filter(|d| d.is_dir()).unwrap_or_else(std::env::temp_dir)
}

/// The names in one folder (empty if it cannot be read).
fn names(dir: &Path) -> Vec<(String, PathBuf)> {
    std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .flatten()
        .map(|e| (e.file_name().to_string_lossy().to_string(), e.path()))
        .collect()
}

/// Shared memory files whose name starts with `prefix`, and the run's state folder.
pub fn leftovers(prefix: &str) -> Vec<PathBuf> {
    let mut found: Vec<PathBuf> =
        names(Path::new(SHM)).into_iter().filter(|(n, _)| n.starts_with(prefix)).map(|(_, p)| p).collect();
    found.extend(
        names(&state_base())
            .into_iter()
            .filter(|(n, _)| n.strip_prefix(STATE_PREFIX).is_some_and(|r| r.starts_with(prefix)))
            .map(|(_, p)| p),
    );
    found
}

/// Last resort after iceoryx2's own cleanup: whatever still carries this run's prefix goes
/// (iceoryx2 leaves some files behind even after a clean exit, its global management one).
pub fn sweep_prefix(prefix: &str) {
    for path in leftovers(prefix) {
        let _ = std::fs::remove_dir_all(&path).or_else(|_| std::fs::remove_file(&path));
    }
}

/// Removes what earlier runs left behind when their supervisor itself was killed: their
/// prefix names the supervisor's pid, and a pid that is gone cannot be cleaning up any more.
pub fn sweep_stale_runs() {
    let mut prefixes = std::collections::BTreeSet::new();
    let mut seen = |name: &str| {
        if let Some(prefix) = run_prefix(name) {
            prefixes.insert(prefix);
        }
    };
    names(Path::new(SHM)).iter().for_each(|(n, _)| seen(n));
    for (n, _) in names(&state_base()) {
        if let Some(rest) = n.strip_prefix(STATE_PREFIX) {
            seen(rest);
        }
    }
    for (prefix, pid) in prefixes {
        // SAFETY: kill with signal 0 only checks whether the process exists.
        let alive =
            unsafe { libc::kill(pid, 0) } == 0 || std::io::Error::last_os_error().raw_os_error() != Some(libc::ESRCH);
        if !alive {
            sweep_prefix(&prefix);
        }
    }
}

/// `pw1234_abcd_...` → (`pw1234_abcd_`, 1234).
fn run_prefix(name: &str) -> Option<(String, libc::pid_t)> {
    let rest = name.strip_prefix("pw")?;
    let (pid, rest) = rest.split_once('_')?;
    let (tag, _) = rest.split_once('_')?;
    if tag.is_empty() || !tag.chars().all(|c| c.is_ascii_hexdigit()) {
        return None;
    }
    let pid = pid.parse().ok()?;
    Some((format!("pw{pid}_{tag}_"), pid))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn run_prefix_names_the_supervisor() {
        assert_eq!(run_prefix("pw42_1f_abc.service"), Some(("pw42_1f_".to_string(), 42)));
        assert_eq!(run_prefix("iox2_abc"), None);
        assert_eq!(run_prefix("pwx_1f_"), None);
    }
}
