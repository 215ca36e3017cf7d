//! Every message an input was sent, counted once. Producers number their messages on each
//! port, over all their lives ([`crate::message::Header::port_seq`]); a consumer that sees
//! number n after number m knows that n − m − 1 messages between them never reached it, and
//! by its queue policy and its own restarts it knows why.
//!
//! A source killed after it sent a frame and before it stored that it had resumes from that
//! frame, under the same number: the ledger knows the message it took last, and says when
//! the same one comes again, so that no stage sees a frame twice.

use crate::message::Header;
use crate::observe::status::InputReport;
use crate::transport::queue::QueuePolicy;

/// What a message taken from an input is, to the stage that took it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Arrival {
    New,
    /// The message processed last, again: drop it.
    Repeat,
}

/// The frame or record a message derives from: its source's sequence number and the
/// source stage (the first hop). Not its capture time, which a source sending a file's
/// frame again stamps anew.
pub type Origin = (u64, u32);

/// No message yet.
pub const NO_ORIGIN: Origin = (0, u32::MAX);

fn origin(h: &Header) -> Origin {
    (h.seq, h.hops().first().map_or(u32::MAX, |hop| hop.stage))
}

#[derive(Debug, Clone)]
pub struct Ledger {
    policy: QueuePolicy,
    /// The number of the last message taken from the queue (processed or passed over).
    last: u64,
    /// Where the last message processed came from ([`origin`]).
    last_origin: Origin,
    /// The next message is the first since this stage restarted: a gap before it is what the
    /// restart cost, not a loss of the transport.
    restarting: bool,
    pub counts: InputReport,
}

impl Ledger {
    pub fn new(policy: QueuePolicy) -> Ledger {
        Ledger { policy, last: 0, last_origin: NO_ORIGIN, restarting: false, counts: InputReport::default() }
    }

    /// A restarted stage: `last` is the number of the last message its earlier lives
    /// processed, `last_origin` where it came from. With both, a repeat is dropped even when
    /// this stage and its source were restarted together.
    pub fn after_restart(policy: QueuePolicy, last: u64, last_origin: Origin) -> Ledger {
        Ledger { policy, last, last_origin, restarting: true, counts: InputReport::default() }
    }

    /// A message was taken from the queue, `passed_over` older ones dropped for it (a
    /// `latest` input). [`Arrival::Repeat`] if it is the last one processed, sent again by a
    /// restarted source: the caller drops it, and it is counted as `repeated`. (A number
    /// given again with another origin is a restarted worker's next message: new.)
    pub fn arrived(&mut self, header: &Header, passed_over: u64) -> Arrival {
        let (port_seq, origin) = (header.port_seq, origin(header));
        self.counts.skipped += passed_over;
        if port_seq != 0 && port_seq == self.last && origin == self.last_origin {
            self.counts.repeated += 1;
            return Arrival::Repeat;
        }
        self.counts.processed += 1;
        self.last_origin = origin;
        if port_seq == 0 {
            return Arrival::New;
        }
        // A producer restarted from counts stored a little before it died numbers a few
        // messages again; that is no gap, and counting carries on from there.
        let missing = port_seq.saturating_sub(self.last + 1).saturating_sub(passed_over);
        self.gap(missing);
        self.restarting = false;
        self.last = port_seq;
        Arrival::New
    }

    /// The input's end of stream came, after `passed_over` data messages taken and dropped
    /// for it (a `latest` input), from a producer that had sent `sent` in all: those after the
    /// last one taken never reached this stage, and are counted as a gap before a message
    /// would be. (Without this, the last messages before an end were counted nowhere.)
    pub fn ended(&mut self, sent: u64, passed_over: u64) {
        self.counts.skipped += passed_over;
        let missing = sent.saturating_sub(self.last).saturating_sub(passed_over);
        self.gap(missing);
        self.last = self.last.max(sent);
    }

    /// Messages that never reached this stage, counted by why: its own restart, its queue's
    /// policy (overwritten), or the transport (given up on).
    fn gap(&mut self, missing: u64) {
        if self.restarting {
            self.counts.restart_cost += missing;
        } else if self.policy.overwrites() {
            self.counts.skipped += missing;
        } else {
            self.counts.lost += missing;
        }
    }

    pub fn last(&self) -> u64 {
        self.last
    }

    pub fn last_origin(&self) -> Origin {
        self.last_origin
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Message `n` of a port, of source frame `n`.
    fn msg(n: u64) -> Header {
        Header { port_seq: n, ..Header::data(n, 1000 * n) }
    }

    #[test]
    fn an_unbroken_sequence_loses_nothing() {
        let mut l = Ledger::new(QueuePolicy::All);
        for n in 1..=5 {
            l.arrived(&msg(n), 0);
        }
        assert_eq!(l.counts, InputReport { processed: 5, ..Default::default() });
    }

    #[test]
    fn a_gap_is_lost_on_all_and_skipped_on_latest() {
        let mut all = Ledger::new(QueuePolicy::All);
        let mut latest = Ledger::new(QueuePolicy::Latest);
        for n in [1, 2, 6, 7] {
            all.arrived(&msg(n), 0);
            latest.arrived(&msg(n), 0);
        }
        assert_eq!((all.counts.lost, all.counts.skipped), (3, 0));
        assert_eq!((latest.counts.lost, latest.counts.skipped), (0, 3));
    }

    /// 3 then 9, with 2 of 4..=8 passed over in the queue: 3 more were overwritten there.
    #[test]
    fn passed_over_messages_are_not_counted_twice() {
        let mut l = Ledger::new(QueuePolicy::Latest);
        for n in 1..=3 {
            l.arrived(&msg(n), 0);
        }
        l.arrived(&msg(9), 2);
        assert_eq!(l.counts.skipped, 2 + 3);
    }

    #[test]
    fn the_first_gap_after_a_restart_is_its_cost() {
        let mut l = Ledger::after_restart(QueuePolicy::All, 100, NO_ORIGIN);
        l.arrived(&msg(111), 0);
        l.arrived(&msg(113), 0);
        assert_eq!((l.counts.restart_cost, l.counts.lost), (10, 1));
    }

    /// The last messages before an end of stream are counted: passed over for it, or never
    /// taken (overwritten on a `latest` queue, given up on an `all` one).
    #[test]
    fn what_an_end_of_stream_passed_over_is_counted() {
        let mut latest = Ledger::new(QueuePolicy::Latest);
        for n in 1..=4 {
            latest.arrived(&msg(n), 0);
        }
        latest.ended(7, 1);
        assert_eq!((latest.counts.processed, latest.counts.skipped, latest.counts.lost), (4, 3, 0));
        let mut all = Ledger::new(QueuePolicy::All);
        for n in 1..=4 {
            all.arrived(&msg(n), 0);
        }
        all.ended(5, 0);
        assert_eq!((all.counts.skipped, all.counts.lost), (0, 1));
        let mut whole = Ledger::new(QueuePolicy::All);
        for n in 1..=4 {
            whole.arrived(&msg(n), 0);
        }
        whole.ended(4, 0);
        assert_eq!(whole.counts, InputReport { processed: 4, ..Default::default() });
    }

    #[test]
    fn a_number_seen_again_is_no_gap() {
        let mut l = Ledger::new(QueuePolicy::All);
        for n in 1..=10 {
            l.arrived(&msg(n), 0);
        }
        l.arrived(&msg(8), 0);
        l.arrived(&msg(9), 0);
        assert_eq!((l.counts.lost, l.counts.processed), (0, 12));
        assert_eq!(l.last(), 9);
    }

    /// A source killed between sending frame 7 and storing that it had sends it again,
    /// numbered 7 again and stamped anew: dropped and counted. A restarted worker's next
    /// message, numbered 8 again, is new: it is of another frame, or of the same frame
    /// number from another source.
    #[test]
    fn a_message_sent_again_is_dropped_once() {
        let mut l = Ledger::new(QueuePolicy::All);
        for n in 1..=7 {
            assert_eq!(l.arrived(&msg(n), 0), Arrival::New);
        }
        assert_eq!(l.arrived(&Header { t_capture_ns: 7777, ..msg(7) }, 0), Arrival::Repeat);
        assert_eq!(l.arrived(&msg(8), 0), Arrival::New);
        assert_eq!(l.counts, InputReport { processed: 8, repeated: 1, ..Default::default() });
        assert_eq!(l.arrived(&Header { port_seq: 8, ..msg(9) }, 0), Arrival::New);
        let mut other_source = Header { port_seq: 8, ..msg(9) };
        other_source.hops[0].stage = 3;
        other_source.n_hops = 1;
        assert_eq!(l.arrived(&other_source, 0), Arrival::New);
        assert_eq!((l.counts.processed, l.counts.repeated, l.counts.lost), (10, 1, 0));
    }
}
