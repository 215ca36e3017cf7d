//! SIGINT and SIGTERM as a request to stop, read by polling a flag: the runner and the
//! supervisor wake at least every 100 ms, so a stop is noticed promptly without busy-waiting.

use std::sync::atomic::{AtomicBool, Ordering};

static STOP: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_: libc::c_int) {
    STOP.store(true, Ordering::SeqCst);
}

pub fn install() {
    // SAFETY: the handler only stores to an atomic, which is async-signal-safe.
    unsafe {
        libc::signal(libc::SIGINT, on_signal as *const () as libc::sighandler_t);
        libc::signal(libc::SIGTERM, on_signal as *const () as libc::sighandler_t);
    }
}

pub fn stop_requested() -> bool {
    STOP.load(Ordering::SeqCst)
}

/// For in-process runs and tests: ask every stage of this process to stop.
pub fn request_stop() {
    STOP.store(true, Ordering::SeqCst);
}
