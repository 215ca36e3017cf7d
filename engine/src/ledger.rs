//! Every message an input was sent, counted once. Producers number their messages on each
//! port, over all their lives ([`crate::message::Header::port_seq`]); a consumer that sees
//! number n after number m knows that n − m − 1 messages between them never reached it, and
//! by its queue policy and its own restarts it knows why.

use crate::graph::QueuePolicy;
use crate::status::InputReport;

#[derive(Debug, Clone)]
pub struct Ledger {
    policy: QueuePolicy,
    /// The number of the last message taken from the queue (processed or passed over).
    last: u64,
    /// The next message is the first since this stage restarted: a gap before it is what the
    /// restart cost, not a loss of the transport.
    restarting: bool,
    pub counts: InputReport,
}

impl Ledger {
    pub fn new(policy: QueuePolicy) -> Ledger {
        Ledger { policy, last: 0, restarting: false, counts: InputReport::default() }
    }

    /// A restarted stage: `last` is the number of the last message its earlier lives processed.
    pub fn after_restart(policy: QueuePolicy, last: u64) -> Ledger {
        Ledger { policy, last, restarting: true, counts: InputReport::default() }
    }

    /// Message `port_seq` is about to be processed; `passed_over` older ones were taken from
    /// the queue and dropped for it (a `latest` input).
    pub fn arrived(&mut self, port_seq: u64, passed_over: u64) {
        self.counts.processed += 1;
        self.counts.skipped += passed_over;
        if port_seq == 0 {
            return;
        }
        // A producer restarted from counts stored a little before it died numbers a few
        // messages again; that is no gap, and counting carries on from there.
        let missing = port_seq.saturating_sub(self.last + 1).saturating_sub(passed_over);
        self.gap(missing);
        self.restarting = false;
        self.last = port_seq;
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
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_unbroken_sequence_loses_nothing() {
        let mut l = Ledger::new(QueuePolicy::All);
        (1..=5).for_each(|n| l.arrived(n, 0));
        assert_eq!(l.counts, InputReport { processed: 5, ..Default::default() });
    }

    #[test]
    fn a_gap_is_lost_on_all_and_skipped_on_latest() {
        let mut all = Ledger::new(QueuePolicy::All);
        let mut latest = Ledger::new(QueuePolicy::Latest);
        for n in [1, 2, 6, 7] {
            all.arrived(n, 0);
            latest.arrived(n, 0);
        }
        assert_eq!((all.counts.lost, all.counts.skipped), (3, 0));
        assert_eq!((latest.counts.lost, latest.counts.skipped), (0, 3));
    }

    /// 3 then 9, with 2 of 4..=8 passed over in the queue: 3 more were overwritten there.
    #[test]
    fn passed_over_messages_are_not_counted_twice() {
        let mut l = Ledger::new(QueuePolicy::Latest);
        (1..=3).for_each(|n| l.arrived(n, 0));
        l.arrived(9, 2);
        assert_eq!(l.counts.skipped, 2 + 3);
    }

    #[test]
    fn the_first_gap_after_a_restart_is_its_cost() {
        let mut l = Ledger::after_restart(QueuePolicy::All, 100);
        l.arrived(111, 0);
        l.arrived(113, 0);
        assert_eq!((l.counts.restart_cost, l.counts.lost), (10, 1));
    }

    /// The last messages before an end of stream are counted: passed over for it, or never
    /// taken (overwritten on a `latest` queue, given up on an `all` one).
    #[test]
    fn what_an_end_of_stream_passed_over_is_counted() {
        let mut latest = Ledger::new(QueuePolicy::Latest);
        (1..=4).for_each(|n| latest.arrived(n, 0));
        latest.ended(7, 1);
        assert_eq!((latest.counts.processed, latest.counts.skipped, latest.counts.lost), (4, 3, 0));
        let mut all = Ledger::new(QueuePolicy::All);
        (1..=4).for_each(|n| all.arrived(n, 0));
        all.ended(5, 0);
        assert_eq!((all.counts.skipped, all.counts.lost), (0, 1));
        let mut whole = Ledger::new(QueuePolicy::All);
        (1..=4).for_each(|n| whole.arrived(n, 0));
        whole.ended(4, 0);
        assert_eq!(whole.counts, InputReport { processed: 4, ..Default::default() });
    }

    #[test]
    fn a_number_seen_again_is_no_gap() {
        let mut l = Ledger::new(QueuePolicy::All);
        (1..=10).for_each(|n| l.arrived(n, 0));
        l.arrived(8, 0);
        l.arrived(9, 0);
        assert_eq!((l.counts.lost, l.counts.processed), (0, 12));
        assert_eq!(l.last(), 9);
    }
}
