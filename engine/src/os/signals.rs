//! SIGINT and SIGTERM as a request to stop. The handler counts the request and makes one
//! eventfd readable for good, so that whoever waits (every stage's [`crate::os::wait::Waiter`],
//! the supervisor's) wakes at once, with no race between looking at the count and sleeping.
//! The first request stops the sources and lets every other stage drain and finish; a
//! second one (a second Ctrl-C) asks the supervisor to stop at once.

use std::sync::atomic::{AtomicI32, AtomicU32, Ordering};

static STOPS: AtomicU32 = AtomicU32::new(0);
/// The eventfd a stop makes readable (-1 until [`install`] or [`stop_fd`] makes it).
static STOP_FD: AtomicI32 = AtomicI32::new(-1);

extern "C" fn on_signal(_: libc::c_int) {
    request_stop();
}

/// The handlers for SIGINT and SIGTERM.
pub fn install() {
    stop_fd();
    // SAFETY: the handler only adds to an atomic and writes to an eventfd, both async-signal-safe.
    unsafe {
        libc::signal(libc::SIGINT, on_signal as *const () as libc::sighandler_t);
        libc::signal(libc::SIGTERM, on_signal as *const () as libc::sighandler_t);
    }
}

/// The file descriptor that becomes readable, and stays so, once a stop is requested.
pub fn stop_fd() -> libc::c_int {
    let fd = STOP_FD.load(Ordering::SeqCst);
    if fd >= 0 {
        return fd;
    }
    // SAFETY: eventfd has no preconditions; the descriptor lives as long as the process.
    let made = unsafe { libc::eventfd(0, libc::EFD_CLOEXEC | libc::EFD_NONBLOCK) };
    match STOP_FD.compare_exchange(-1, made, Ordering::SeqCst, Ordering::SeqCst) {
        Ok(_) => {
            if STOPS.load(Ordering::SeqCst) > 0 {
                ring(made);
            }
            made
        }
        Err(other) => {
            // SAFETY: ours, never shared: another thread made the one kept.
            unsafe { libc::close(made) };
            other
        }
    }
}

fn ring(fd: libc::c_int) {
    if fd >= 0 {
        let one: u64 = 1;
        // SAFETY: an 8-byte write to an eventfd; async-signal-safe.
        unsafe { libc::write(fd, (&one as *const u64).cast(), 8) };
    }
}

pub fn stop_requested() -> bool {
    STOPS.load(Ordering::SeqCst) > 0
}

/// A stop was asked for twice: do not wait for the stages to finish.
pub fn stop_now() -> bool {
    STOPS.load(Ordering::SeqCst) > 1
}

/// Ask every stage of this process to stop (a signal does this; so do in-process runs and tests).
pub fn request_stop() {
    STOPS.fetch_add(1, Ordering::SeqCst);
    ring(STOP_FD.load(Ordering::SeqCst));
}
