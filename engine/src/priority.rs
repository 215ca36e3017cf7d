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
