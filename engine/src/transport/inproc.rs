//! Crossbeam channels between stage threads of one process (`--inproc`).
//!
//! Payloads live in a fixed pool of buffers per output port, allocated once; a message is a
//! reference-counted handle to one of them, so fan-out and hand-over copy no payload and
//! allocate nothing. A buffer is free again when every consumer has dropped its handle; a
//! producer that finds none free sleeps until a consumer's drop wakes it.

use std::cell::UnsafeCell;
use std::mem::ManuallyDrop;
use std::sync::atomic::{fence, AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::Thread;
use std::time::Instant;

use crossbeam_channel::{bounded, Receiver, Sender, TrySendError};

use crate::error::StageError;
use crate::message::Header;
use crate::os::wait::EventFd;
use crate::transport::ipc::BACKPRESSURE_DEADLINE;
use crate::transport::queue::QueuePolicy;

struct Slot {
    // u64 words, so that every payload is 8-byte aligned like an iceoryx2 one.
    words: UnsafeCell<Box<[u64]>>,
}

// SAFETY: a slot is written only through a Loan, which exists only while the pool is the sole
// other owner (strong count 2, checked in `loan`); after send it is only read.
unsafe impl Sync for Slot {}
unsafe impl Send for Slot {}

impl Slot {
    fn bytes(&self, len: usize) -> &[u8] {
        // SAFETY: see the Sync impl; len was checked against capacity at loan time.
        unsafe { &bytemuck::cast_slice::<u64, u8>(&*self.words.get())[..len] }
    }
}

pub struct Loan {
    slot: Arc<Slot>,
    len: usize,
}

impl Loan {
    pub fn payload_mut(&mut self) -> &mut [u8] {
        // SAFETY: this loan is the only handle besides the pool's, which never reads or writes.
        unsafe { &mut bytemuck::cast_slice_mut::<u64, u8>(&mut *self.slot.words.get())[..self.len] }
    }
}

pub struct Msg {
    pub header: Header,
    // Dropped by hand, before `freed` is told (see `Drop`).
    slot: ManuallyDrop<Arc<Slot>>,
    len: usize,
    freed: Arc<Freed>,
}

impl Msg {
    pub fn payload(&self) -> &[u8] {
        self.slot.bytes(self.len)
    }
}

impl Drop for Msg {
    fn drop(&mut self) {
        // SAFETY: the field is not touched again; `Drop` runs once.
        unsafe { ManuallyDrop::drop(&mut self.slot) };
        self.freed.wake();
    }
}

/// Where a producer whose buffers are all held sleeps until a consumer lets one go. The
/// flag keeps a consumer's drop to one load when nobody waits; the fences on both sides make
/// sure that either the producer sees the buffer free or the consumer sees it waiting.
struct Freed {
    waiting: AtomicBool,
    producer: Mutex<Option<Thread>>,
}

impl Freed {
    fn new() -> Freed {
        Freed { waiting: AtomicBool::new(false), producer: Mutex::new(None) }
    }

    /// The calling thread is about to look once more and then park.
    fn expect(&self) {
        *self.producer.lock().unwrap_or_else(|e| e.into_inner()) = Some(std::thread::current());
        self.waiting.store(true, Ordering::Relaxed);
        fence(Ordering::SeqCst);
    }

    fn done(&self) {
        self.waiting.store(false, Ordering::Relaxed);
    }

    /// Called after a handle was dropped: wakes the producer if it waits.
    fn wake(&self) {
        fence(Ordering::SeqCst);
        if self.waiting.load(Ordering::Relaxed) {
            if let Some(t) = self.producer.lock().unwrap_or_else(|e| e.into_inner()).as_ref() {
                t.unpark();
            }
        }
    }
}

/// One consumer's end of an output port, as the producer sees it.
pub struct Link {
    pub tx: Sender<Msg>,
    /// Kept so that a `latest` producer can drop the oldest message from a full queue.
    pub rx: Receiver<Msg>,
    pub policy: QueuePolicy,
    pub bell: Arc<EventFd>,
}

pub struct Out {
    pool: Vec<Arc<Slot>>,
    capacity: usize,
    links: Vec<Link>,
    freed: Arc<Freed>,
}

/// A consumer's queue: the two ends of one bounded channel.
pub fn queue(depth: usize) -> (Sender<Msg>, Receiver<Msg>) {
    bounded(depth)
}

impl Out {
    pub fn new(capacity: usize, links: Vec<Link>) -> Out {
        // Enough buffers for every queue to be full, each consumer to hold one, and one loan.
        let slots: usize = links.iter().map(|l| l.tx.capacity().unwrap_or(1) + 2).sum::<usize>() + 2;
        let words = capacity.div_ceil(8).max(1);
        let pool = (0..slots)
            .map(|_| Arc::new(Slot { words: UnsafeCell::new(vec![0u64; words].into_boxed_slice()) }))
            .collect();
        Out { pool, capacity, links, freed: Arc::new(Freed::new()) }
    }

    fn free_slot(&self, len: usize) -> Option<Loan> {
        let slot = self.pool.iter().find(|s| Arc::strong_count(s) == 1)?;
        // The count is read relaxed; the fence orders this stage's writes into the buffer
        // after every read by the consumer whose drop freed it (a Release).
        fence(Ordering::Acquire);
        Some(Loan { slot: slot.clone(), len })
    }

    pub fn loan(&mut self, len: usize) -> Result<Loan, StageError> {
        if len > self.capacity {
            return Err(StageError::from(format!(
                "cannot loan {len} bytes: this port was opened for at most {}",
                self.capacity
            )));
        }
        let deadline = Instant::now() + BACKPRESSURE_DEADLINE;
        loop {
            if let Some(loan) = self.free_slot(len) {
                return Ok(loan);
            }
            // Every buffer is queued or held. Consumers that drop their oldest give it up.
            let mut freed = false;
            for link in self.links.iter().filter(|l| l.policy.overwrites()) {
                freed |= link.rx.try_recv().is_ok();
            }
            if freed {
                continue;
            }
            // The rest are held by consumers that keep every message: sleep until one lets go.
            self.freed.expect();
            if let Some(loan) = self.free_slot(len) {
                self.freed.done();
                return Ok(loan);
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                self.freed.done();
                return Err(StageError::from(format!(
                    "no free buffer for {:?}: consumers hold every one",
                    BACKPRESSURE_DEADLINE
                )));
            }
            std::thread::park_timeout(left);
            self.freed.done();
        }
    }

    pub fn send(&mut self, loan: Loan, header: Header) -> Result<(), StageError> {
        for link in &self.links {
            let msg =
                Msg { header, slot: ManuallyDrop::new(loan.slot.clone()), len: loan.len, freed: self.freed.clone() };
            match link.policy {
                QueuePolicy::Latest | QueuePolicy::Ring => {
                    if let Err(TrySendError::Full(msg)) = link.tx.try_send(msg) {
                        let _ = link.rx.try_recv();
                        let _ = link.tx.try_send(msg);
                    }
                }
                QueuePolicy::All => {
                    // Given up after the deadline: the consumer sees the gap in the port's
                    // numbering and counts the message as lost.
                    let _ = link.tx.send_timeout(msg, BACKPRESSURE_DEADLINE);
                }
            }
            link.bell.ring();
        }
        Ok(())
    }
}

pub struct In {
    rx: Receiver<Msg>,
    closed: bool,
}

impl In {
    pub fn new(rx: Receiver<Msg>) -> In {
        In { rx, closed: false }
    }

    pub fn recv(&mut self) -> Option<Msg> {
        match self.rx.try_recv() {
            Ok(m) => Some(m),
            Err(e) => {
                self.closed |= e.is_disconnected();
                None
            }
        }
    }

    /// The last receive found the queue empty and the producer's thread gone.
    pub fn closed(&self) -> bool {
        self.closed
    }
}

/// A stage thread's doorbell: an eventfd its producers ring, which its waiter watches.
pub type Bell = Arc<EventFd>;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::transport::ipc::tests::voluntary_switches;
    use crate::transport::{InLink, InPort, OutLink, OutPort};
    use std::time::Duration;

    /// A `ring` consumer of depth 4 that takes nothing while 10 messages are sent then has
    /// the newest four, in order, each taken in turn (none passed over for a newer one, as
    /// `latest` would), and its ledger counts the six dropped as skipped, not lost. The
    /// producer never waited for it.
    #[test]
    fn a_ring_keeps_the_newest_in_order_and_counts_what_it_dropped() {
        let (tx, rx) = queue(4);
        let link = Link { tx, rx: rx.clone(), policy: QueuePolicy::Ring, bell: Arc::new(EventFd::new().unwrap()) };
        let mut out = OutPort::new(OutLink::Inproc(Out::new(8, vec![link])));
        let before = voluntary_switches();
        for b in 0..10u8 {
            let mut loan = out.loan(1).unwrap();
            loan.payload_mut()[0] = b;
            out.send(loan, Header::default()).unwrap();
        }
        assert!(voluntary_switches() - before < 3, "the producer slept while sending");
        let mut input = InPort::new(InLink::Inproc(In::new(rx)));
        let mut ledger = crate::recovery::ledger::Ledger::new(QueuePolicy::Ring);
        let mut got = Vec::new();
        while let (Some(m), passed_over) = input.recv_policy(QueuePolicy::Ring).unwrap() {
            let _ = ledger.arrived(m.header(), passed_over);
            got.push(m.payload()[0]);
        }
        assert_eq!(got, [6, 7, 8, 9]);
        assert_eq!((ledger.counts.processed, ledger.counts.skipped, ledger.counts.lost), (4, 6, 0));
    }

    /// A `latest` input passes over older data for the newest, but never the last data
    /// message for the end of stream behind it: a viewer gets compare's final statistics.
    #[test]
    fn latest_gives_the_last_message_before_its_end() {
        let (tx, rx) = queue(8);
        let link = Link { tx, rx: rx.clone(), policy: QueuePolicy::Latest, bell: Arc::new(EventFd::new().unwrap()) };
        let mut out = OutPort::new(OutLink::Inproc(Out::new(8, vec![link])));
        for b in 1..=3u8 {
            let mut loan = out.loan(1).unwrap();
            loan.payload_mut()[0] = b;
            out.send(loan, Header::default()).unwrap();
        }
        out.send_end().unwrap();
        let mut input = InPort::new(InLink::Inproc(In::new(rx)));
        let (m, skipped) = input.recv_policy(QueuePolicy::Latest).unwrap();
        let m = m.expect("the newest data");
        assert_eq!((m.payload()[0], m.header().is_end(), skipped), (3, false, 2));
        assert!(!input.closed(), "its end is still to come");
        let (end, skipped) = input.recv_policy(QueuePolicy::Latest).unwrap();
        assert!(end.expect("the end").header().is_end());
        assert_eq!(skipped, 0);
        assert!(input.recv_policy(QueuePolicy::Latest).unwrap().0.is_none());
    }

    /// A producer whose every buffer is held by a `keep all` consumer sleeps until the
    /// consumer drops one, and is woken by that drop. (It used to look every 200 µs: some
    /// 1500 sleeps in the 300 ms below.)
    #[test]
    fn a_producer_with_every_buffer_held_sleeps_until_one_is_dropped() {
        let (tx, rx) = queue(1);
        let link = Link { tx, rx: rx.clone(), policy: QueuePolicy::All, bell: Arc::new(EventFd::new().unwrap()) };
        let mut out = Out::new(8, vec![link]);
        let mut held = Vec::new();
        // Take each message as it is sent, until the one in the queue is the pool's last.
        while out.pool.iter().any(|s| Arc::strong_count(s) == 1) {
            let mut loan = out.loan(1).unwrap();
            loan.payload_mut()[0] = held.len() as u8;
            out.send(loan, Header::default()).unwrap();
            if out.pool.iter().any(|s| Arc::strong_count(s) == 1) {
                held.push(rx.try_recv().unwrap());
            }
        }
        let dropper = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(300));
            let first = held.remove(0);
            assert_eq!(first.payload()[0], 0);
            drop(first);
            held
        });
        let (before, t0) = (voluntary_switches(), Instant::now());
        let loan = out.loan(1).unwrap();
        let (slept, blocked) = (voluntary_switches() - before, t0.elapsed());
        let held = dropper.join().unwrap();
        assert!(blocked >= Duration::from_millis(250), "a buffer was loaned after {blocked:?}, before one was dropped");
        assert!(
            blocked < BACKPRESSURE_DEADLINE,
            "the loan waited out its deadline ({blocked:?}): the drop did not wake it"
        );
        assert!(slept < 20, "the waiting loan went to sleep {slept} times in {blocked:?}: it polls");
        // The buffer it got is the one dropped, not one still held or queued.
        assert!(held.iter().all(|m| !Arc::ptr_eq(&m.slot, &loan.slot)));
        assert!(!Arc::ptr_eq(&rx.try_recv().unwrap().slot, &loan.slot));
    }
}
