//! The one way a stage, or the supervisor, waits: an epoll set over everything that can
//! wake it (its doorbell, a live link's socket or serial port, a child's pidfd, the stop
//! request) and a timer for its next deadline. Nothing polls, and nothing sleeps with a
//! timeout in the hope that something happened: the wait ends when a watched descriptor is
//! readable, the deadline passes, or a stop is asked for.
//!
//! Level-triggered: a doorbell rung while the stage was busy is still readable when it next
//! waits, so no ring is lost between looking at the inputs and going to sleep. Whoever owns
//! a descriptor drains it after waking (see [`crate::transport::Bell::drain`]).

use std::os::fd::{AsRawFd, FromRawFd, OwnedFd, RawFd};

use crate::error::StageError;

pub struct Waiter {
    epoll: OwnedFd,
    /// A CLOCK_MONOTONIC timerfd, armed for the deadline of each wait that has one.
    timer: OwnedFd,
}

/// What ended a wait. More than one may be true at once; the caller looks at everything.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Woken {
    /// A watched descriptor (or the one given to this wait) is readable.
    pub ready: bool,
    /// The deadline passed.
    pub deadline: bool,
    /// A stop was asked for.
    pub stop: bool,
}

const TIMER: u64 = u64::MAX;
const STOP: u64 = u64::MAX - 1;

fn os_error(what: &str) -> StageError {
    StageError::from(format!("{what}: {}", std::io::Error::last_os_error()))
}

impl Waiter {
    /// A waiter that wakes on its deadlines, and on nothing else until told what to watch.
    pub fn new() -> Result<Waiter, StageError> {
        // SAFETY: plain system calls; each descriptor is owned at once.
        let (epoll, timer) = unsafe {
            let e = libc::epoll_create1(libc::EPOLL_CLOEXEC);
            if e < 0 {
                return Err(os_error("epoll_create1"));
            }
            let epoll = OwnedFd::from_raw_fd(e);
            let t = libc::timerfd_create(libc::CLOCK_MONOTONIC, libc::TFD_CLOEXEC | libc::TFD_NONBLOCK);
            if t < 0 {
                return Err(os_error("timerfd_create"));
            }
            (epoll, OwnedFd::from_raw_fd(t))
        };
        let w = Waiter { epoll, timer };
        w.add(w.timer.as_raw_fd(), TIMER)?;
        Ok(w)
    }

    /// Also wakes on a stop request, and from then on at once: for those that stop on one
    /// (sources, the supervisor), not for workers, which drain their inputs first.
    pub fn watch_stop(&self) -> Result<(), StageError> {
        self.add(crate::os::signals::stop_fd(), STOP)
    }

    /// Wakes the waiter whenever `fd` is readable, for as long as it is open.
    pub fn watch(&self, fd: RawFd) -> Result<(), StageError> {
        self.add(fd, fd as u64)
    }

    fn add(&self, fd: RawFd, token: u64) -> Result<(), StageError> {
        let mut ev = libc::epoll_event { events: libc::EPOLLIN as u32, u64: token };
        // SAFETY: epoll_ctl reads the event we own; fd is the caller's open descriptor.
        if unsafe { libc::epoll_ctl(self.epoll.as_raw_fd(), libc::EPOLL_CTL_ADD, fd, &mut ev) } != 0 {
            let e = std::io::Error::last_os_error();
            if e.raw_os_error() != Some(libc::EEXIST) {
                return Err(StageError::from(format!("cannot watch descriptor {fd}: {e}")));
            }
        }
        Ok(())
    }

    fn remove(&self, fd: RawFd) {
        // SAFETY: as in `add`; a descriptor closed meanwhile has left the set by itself.
        unsafe { libc::epoll_ctl(self.epoll.as_raw_fd(), libc::EPOLL_CTL_DEL, fd, std::ptr::null_mut()) };
    }

    /// Sleeps until a watched descriptor or `also` is readable, CLOCK_MONOTONIC passes
    /// `until_ns`, or a stop is asked for. `also` is watched for this wait only: a link's
    /// descriptor changes when it is reopened.
    pub fn wait(&self, until_ns: Option<u64>, also: Option<RawFd>) -> Result<Woken, StageError> {
        self.arm(until_ns)?;
        if let Some(fd) = also {
            self.add(fd, fd as u64)?;
        }
        let mut events = [libc::epoll_event { events: 0, u64: 0 }; 8];
        let n = loop {
            // SAFETY: epoll_wait writes at most events.len() entries into our array.
            let n = unsafe { libc::epoll_wait(self.epoll.as_raw_fd(), events.as_mut_ptr(), events.len() as i32, -1) };
            if n >= 0 {
                break n as usize;
            }
            if std::io::Error::last_os_error().raw_os_error() != Some(libc::EINTR) {
                return Err(os_error("epoll_wait"));
            }
            // A signal: its handler has rung the stop descriptor if it asked for a stop.
        };
        if let Some(fd) = also {
            self.remove(fd);
        }
        let mut woken = Woken::default();
        for ev in &events[..n] {
            match ev.u64 {
                TIMER => {
                    woken.deadline = true;
                    let mut expirations = 0u64;
                    // SAFETY: an 8-byte read from our timerfd into a u64 we own; it is non-blocking.
                    unsafe { libc::read(self.timer.as_raw_fd(), (&mut expirations as *mut u64).cast(), 8) };
                }
                STOP => woken.stop = true,
                _ => woken.ready = true,
            }
        }
        Ok(woken)
    }

    /// Sets the timer to `until_ns` (absolute), or disarms it.
    fn arm(&self, until_ns: Option<u64>) -> Result<(), StageError> {
        let at = match until_ns {
            // Zero would disarm it: a deadline already due is 1 ns after boot, long past.
            Some(t) => libc::timespec {
                tv_sec: (t.max(1) / 1_000_000_000) as libc::time_t,
                tv_nsec: (t.max(1) % 1_000_000_000) as libc::c_long,
            },
            None => libc::timespec { tv_sec: 0, tv_nsec: 0 },
        };
        let spec = libc::itimerspec { it_interval: libc::timespec { tv_sec: 0, tv_nsec: 0 }, it_value: at };
        // The system call itself, not libc's wrapper: a library preloaded to fake the wall
        // clock (libfaketime, which tests step it with) wraps timerfd_settime and moves even
        // a monotonic deadline by its offset, where a real step of the clock moves none.
        // SAFETY: timerfd_settime reads the spec we own.
        if unsafe {
            libc::syscall(
                libc::SYS_timerfd_settime,
                self.timer.as_raw_fd(),
                libc::TFD_TIMER_ABSTIME,
                &spec as *const libc::itimerspec,
                std::ptr::null_mut::<libc::itimerspec>(),
            )
        } != 0
        {
            return Err(os_error("timerfd_settime"));
        }
        Ok(())
    }
}

/// An eventfd: a doorbell between threads of one process, that a [`Waiter`] can watch.
pub struct EventFd(OwnedFd);

impl EventFd {
    pub fn new() -> Result<EventFd, StageError> {
        // SAFETY: eventfd has no preconditions; the descriptor is owned at once.
        let fd = unsafe { libc::eventfd(0, libc::EFD_CLOEXEC | libc::EFD_NONBLOCK) };
        if fd < 0 {
            return Err(os_error("eventfd"));
        }
        // SAFETY: fd is new and ours.
        Ok(EventFd(unsafe { OwnedFd::from_raw_fd(fd) }))
    }

    /// Makes it readable; rings while nobody waits fold into one wake-up.
    pub fn ring(&self) {
        let one: u64 = 1;
        // SAFETY: an 8-byte write of a u64 we own to our eventfd (non-blocking; a full
        // counter, 2^64 - 2 rings unread, would only mean it is readable already).
        unsafe { libc::write(self.0.as_raw_fd(), (&one as *const u64).cast(), 8) };
    }

    /// Makes it unreadable again, after a wake-up; whether it had been rung.
    pub fn drain(&self) -> bool {
        let mut count = 0u64;
        // SAFETY: an 8-byte read into a u64 we own; non-blocking.
        let n = unsafe { libc::read(self.0.as_raw_fd(), (&mut count as *mut u64).cast(), 8) };
        n == 8 && count > 0
    }

    pub fn fd(&self) -> RawFd {
        self.0.as_raw_fd()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::os::clock::monotonic_ns;

    #[test]
    fn a_deadline_ends_the_wait_on_time() {
        let w = Waiter::new().unwrap();
        let start = monotonic_ns();
        let woken = w.wait(Some(start + 20_000_000), None).unwrap();
        assert!(woken.deadline && !woken.ready, "{woken:?}");
        assert!(monotonic_ns() >= start + 20_000_000, "not before its deadline");
        // A deadline already past returns at once.
        assert!(w.wait(Some(1), None).unwrap().deadline);
    }

    /// A ring before the wait is not lost (level-triggered); after a drain the bell is quiet,
    /// so the next wait runs to its deadline.
    #[test]
    fn a_ring_wakes_the_waiter_once_drained() {
        let w = Waiter::new().unwrap();
        let bell = EventFd::new().unwrap();
        w.watch(bell.fd()).unwrap();
        bell.ring();
        bell.ring();
        assert!(w.wait(None, None).unwrap().ready);
        bell.drain();
        let woken = w.wait(Some(monotonic_ns() + 5_000_000), None).unwrap();
        assert!(woken.deadline && !woken.ready, "{woken:?}");
    }

    /// A ring from another thread ends a wait with no deadline.
    #[test]
    fn a_ring_from_another_thread_ends_an_open_wait() {
        let w = Waiter::new().unwrap();
        let bell = std::sync::Arc::new(EventFd::new().unwrap());
        w.watch(bell.fd()).unwrap();
        let ringer = bell.clone();
        let t = std::thread::spawn(move || {
            std::thread::sleep(std::time::Duration::from_millis(20));
            ringer.ring();
        });
        assert!(w.wait(None, None).unwrap().ready);
        t.join().unwrap();
    }

    /// A descriptor given for one wait wakes that wait, and is not watched after it.
    #[test]
    fn a_descriptor_for_one_wait_only() {
        let w = Waiter::new().unwrap();
        let link = EventFd::new().unwrap();
        link.ring();
        assert!(w.wait(Some(monotonic_ns() + 1_000_000_000), Some(link.fd())).unwrap().ready);
        let woken = w.wait(Some(monotonic_ns() + 5_000_000), None).unwrap();
        assert!(!woken.ready, "still readable, but no longer watched: {woken:?}");
    }
}
