//! The one clock every timestamp in posewatch comes from: CLOCK_MONOTONIC, in nanoseconds.
//! It is shared by all processes on the machine, so a timestamp taken in one stage process can
//! be subtracted from one taken in another.

pub fn monotonic_ns() -> u64 {
    read(libc::CLOCK_MONOTONIC)
}

/// CPU time used so far by this process, every thread of it (OpenCV's pool included).
pub fn process_cpu_ns() -> u64 {
    read(libc::CLOCK_PROCESS_CPUTIME_ID)
}

/// CPU time used so far by the calling thread.
pub fn thread_cpu_ns() -> u64 {
    read(libc::CLOCK_THREAD_CPUTIME_ID)
}

fn read(clock: libc::clockid_t) -> u64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: clock_gettime writes into the timespec we own; these clocks always exist on Linux.
    unsafe { libc::clock_gettime(clock, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Wall-clock time as Unix seconds, read now: for a file's date, not for stamping data.
pub fn unix_s() -> f64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs_f64()).unwrap_or(0.0)
}

/// The environment variable through which a run's supervisor gives its stage processes the
/// run's wall-clock anchor, so that every process of a run stamps on the same time axis.
pub const WALL_ANCHOR_ENV: &str = "POSEWATCH_WALL_ANCHOR_NS";

/// The run's wall-clock anchor: Unix time minus CLOCK_MONOTONIC, in ns, read once per run
/// (a stage process takes its supervisor's, from [`WALL_ANCHOR_ENV`]).
pub fn wall_anchor_ns() -> i128 {
    static ANCHOR: std::sync::OnceLock<i128> = std::sync::OnceLock::new();
    *ANCHOR.get_or_init(|| {
        std::env::var(WALL_ANCHOR_ENV).ok().and_then(|v| v.parse().ok()).unwrap_or_else(|| {
            let wall =
                std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_nanos() as i128);
            wall - monotonic_ns() as i128
        })
    })
}

/// Now on the wall clock as the run's start read it, in µs since the Unix epoch: what live
/// data is stamped with. It is the monotonic clock shifted by [`wall_anchor_ns`], so a step
/// of the system clock during a run (NTP arriving on a board computer without a real-time
/// clock, which is the usual case) moves no stamp: a step back would otherwise make every
/// later sample look older than the last, and a step forward open a gap.
pub fn wall_us() -> u64 {
    ((wall_anchor_ns() + monotonic_ns() as i128) / 1000).max(0) as u64
}
