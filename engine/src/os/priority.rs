//! A stage's helper thread that must give way to every stage (compare's re-estimates, the
//! dashboard's server): SCHED_IDLE, so that it runs only on time the graph leaves. On one
//! core a thread of normal priority preempts the stage it shares the core with; one of idle
//! priority never does.

/// Puts the calling thread at idle priority; says why if the kernel refused.
pub fn give_way() -> Result<(), String> {
    // SAFETY: sched_setscheduler on the calling thread (pid 0) with a param we own.
    let r = unsafe { libc::sched_setscheduler(0, libc::SCHED_IDLE, &libc::sched_param { sched_priority: 0 }) };
    if r == 0 {
        Ok(())
    } else {
        Err(format!("cannot lower the thread to idle priority: {}", std::io::Error::last_os_error()))
    }
}

/// A viewer stage's thread, put at idle priority on its first message: the thread that
/// builds a stage is not always the one that runs it. `who` names the stage in the warning.
#[derive(Debug, Default)]
pub struct GiveWayOnce {
    done: bool,
}

impl GiveWayOnce {
    pub fn now(&mut self, who: &str) {
        if !std::mem::replace(&mut self.done, true) {
            if let Err(e) = give_way() {
                eprintln!("{who}: {e}; it runs at normal priority");
            }
        }
    }
}

/// Puts the calling thread at real-time priority, SCHED_FIFO `level` (1–99), for a thread
/// that must run the moment it wakes (a host's link): under load, a woken thread of normal
/// priority, even at nice −20, waits milliseconds for a core, where a real-time one takes it
/// at once (BENCHMARKS.md, "Two hosts over zenoh"). Threads it then starts inherit it. The
/// kernel keeps 5 % of each second for other threads whatever a real-time one does.
pub fn real_time(level: i32) -> Result<(), String> {
    // SAFETY: sched_setscheduler on the calling thread (pid 0) with a param we own.
    let r = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &libc::sched_param { sched_priority: level }) };
    if r == 0 {
        Ok(())
    } else {
        Err(format!("cannot raise the thread to real-time priority {level} (SCHED_FIFO): {} (it needs CAP_SYS_NICE or an RLIMIT_RTPRIO of {level})", std::io::Error::last_os_error()))
    }
}
