//! A recording replayed at the pace it was recorded: a video's frames, a tlog's packets, a
//! simulator's ticks. The first item is due when it is first asked for; each later one as
//! long after it as it was recorded after it. A source returns the deadline as
//! [`crate::stage::Poll::WaitUntil`], and the runner sleeps until then.

use crate::os::clock::monotonic_ns;

pub struct Pacer {
    realtime: bool,
    /// The recording time (ns) due at the first call, if not the first item's own.
    origin: Option<u64>,
    /// A recording time, and the monotonic time it was due.
    pinned: Option<(u64, u64)>,
}

impl Pacer {
    /// Paced if `realtime`; otherwise every item is due at once.
    pub fn new(realtime: bool) -> Pacer {
        Pacer { realtime, origin: None, pinned: None }
    }

    /// At the first call, the recording time `t_ns` is due, not the first item's (a simulator's
    /// clock starts at 0 whenever its first tick comes).
    pub fn starting_at(self, t_ns: u64) -> Pacer {
        Pacer { origin: Some(t_ns), ..self }
    }

    /// The item recorded at `t_ns` is due now (a restarted source carrying on mid-recording).
    pub fn pin(&mut self, t_ns: u64) {
        self.pinned = Some((t_ns, monotonic_ns()));
    }

    /// Until when the item recorded at `t_ns` must wait (monotonic ns), if it is not due yet.
    pub fn wait(&mut self, t_ns: u64) -> Option<u64> {
        let origin = self.origin.unwrap_or(t_ns);
        let (t0, at) = *self.pinned.get_or_insert_with(|| (origin, monotonic_ns()));
        let due = at + t_ns.saturating_sub(t0);
        (self.realtime && monotonic_ns() < due).then_some(due)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Items 10 ms apart in the recording are due 10 ms apart from the first one asked for;
    /// not paced, nothing waits.
    #[test]
    fn items_are_due_as_far_apart_as_they_were_recorded() {
        let mut p = Pacer::new(true);
        assert_eq!(p.wait(5_000_000), None, "the first item is due at once");
        let (_, at) = p.pinned.unwrap();
        assert_eq!(p.wait(15_000_000), Some(at + 10_000_000));
        assert_eq!(p.wait(1_000_000), None, "an item recorded before the first is late, not early");
        let mut from_zero = Pacer::new(true).starting_at(0);
        let before = monotonic_ns();
        let due = from_zero.wait(20_000_000).expect("20 ms after the recording's start");
        let after = monotonic_ns();
        assert!((before + 20_000_000..=after + 20_000_000).contains(&due), "{before} {due} {after}");
        let mut fast = Pacer::new(false);
        assert_eq!(fast.wait(0), None);
        assert_eq!(fast.wait(u64::MAX / 2), None);
    }
}
