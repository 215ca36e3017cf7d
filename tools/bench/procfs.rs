//! What the benches read of other processes in /proc: their parents and their CPU time.

/// /proc/PID/stat after the command name (which is in parentheses and may hold spaces), or
/// None if the process is gone.
fn stat_fields(pid: u32) -> Option<Vec<String>> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    Some(stat.rsplit_once(')')?.1.split_whitespace().map(str::to_string).collect())
}

/// The processes whose parent is `pid`.
pub fn children(pid: u32) -> Vec<u32> {
    let mut found = Vec::new();
    for e in std::fs::read_dir("/proc").into_iter().flatten().flatten() {
        let Ok(p) = e.file_name().to_string_lossy().parse::<u32>() else { continue };
        if stat_fields(p).and_then(|f| f.get(1).and_then(|s| s.parse::<u32>().ok())) == Some(pid) {
            found.push(p);
        }
    }
    found
}

/// User and system time of a process, every thread, in clock ticks (0 if it is gone).
pub fn cpu_ticks(pid: u32) -> u64 {
    // After the command name: state, ppid, ... utime is the 12th field, stime the 13th.
    stat_fields(pid)
        .map(|f| {
            f.get(11).and_then(|u| u.parse::<u64>().ok()).unwrap_or(0)
                + f.get(12).and_then(|s| s.parse::<u64>().ok()).unwrap_or(0)
        })
        .unwrap_or(0)
}

/// Clock ticks a second, the unit of [`cpu_ticks`].
pub fn ticks_per_s() -> f64 {
    // SAFETY: sysconf has no preconditions.
    unsafe { libc::sysconf(libc::_SC_CLK_TCK) }.max(1) as f64
}

#[cfg(test)]
mod tests {
    use super::{cpu_ticks, ticks_per_s};

    /// /proc's ticks agree with the process CPU clock, read by another road, within a few
    /// ticks (10 ms each), after a spin long enough to tell a wrong field from the right one.
    #[test]
    fn cpu_ticks_agree_with_the_process_clock() {
        let thread = posewatch_engine::os::clock::thread_cpu_ns;
        let (from, mut x) = (thread(), 0u64);
        while thread() - from < 300_000_000 {
            x = std::hint::black_box(x.wrapping_mul(6364136223846793005).wrapping_add(1));
        }
        let clock = posewatch_engine::os::clock::process_cpu_ns() as f64 * 1e-9;
        let proc = cpu_ticks(std::process::id()) as f64 / ticks_per_s();
        assert!(clock >= 0.3 && (proc - clock).abs() < 0.05, "/proc {proc} s, clock {clock} s");
    }
}
