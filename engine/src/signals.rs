//! SIGINT and SIGTERM as a request to stop, read by polling a counter: the runner and the
//! supervisor wake at least every 100 ms, so a stop is noticed promptly without busy-waiting.
//! The first request stops the sources and lets every other stage drain and finish; a
//! second one (a second Ctrl-C) asks the supervisor to stop at once.

use std::sync::atomic::{AtomicU32, Ordering};

static STOPS: AtomicU32 = AtomicU32::new(0);

extern "C" fn on_signal(_: libc::c_int) {
    STOPS.fetch_add(1, Ordering::SeqCst);
}

pub fn install() {
    // SAFETY: the handler only adds to an atomic, which is async-signal-safe.
    unsafe {
        libc::signal(libc::SIGINT, on_signal as *const () as libc::sighandler_t);
        libc::signal(libc::SIGTERM, on_signal as *const () as libc::sighandler_t);
    }
}

pub fn stop_requested() -> bool {
    STOPS.load(Ordering::SeqCst) > 0
}

/// A stop was asked for twice: do not wait for the stages to finish.
pub fn stop_now() -> bool {
    STOPS.load(Ordering::SeqCst) > 1
}

/// For in-process runs and tests: ask every stage of this process to stop.
pub fn request_stop() {
    STOPS.fetch_add(1, Ordering::SeqCst);
}
