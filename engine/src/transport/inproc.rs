//! Crossbeam channels between stage threads of one process (`--inproc`).
//!
//! Payloads live in a fixed pool of buffers per output port, allocated once; a message is a
//! reference-counted handle to one of them, so fan-out and hand-over copy no payload and
//! allocate nothing. A buffer is free again when every consumer has dropped its handle.

use std::cell::UnsafeCell;
use std::sync::Arc;
use std::time::{Duration, Instant};

use crossbeam_channel::{bounded, Receiver, Sender, TrySendError};

use crate::graph::QueuePolicy;
use crate::message::Header;
use crate::stage::StageError;
use crate::wait::EventFd;
use crate::transport::ipc::BACKPRESSURE_DEADLINE;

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
    slot: Arc<Slot>,
    len: usize,
}

impl Msg {
    pub fn payload(&self) -> &[u8] {
        self.slot.bytes(self.len)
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
        let pool = (0..slots).map(|_| Arc::new(Slot { words: UnsafeCell::new(vec![0u64; words].into_boxed_slice()) })).collect();
        Out { pool, capacity, links }
    }

    pub fn loan(&mut self, len: usize) -> Result<Loan, StageError> {
        if len > self.capacity {
            return Err(StageError(format!("cannot loan {len} bytes: this port was opened for at most {}", self.capacity)));
        }
        let deadline = Instant::now() + BACKPRESSURE_DEADLINE;
        loop {
            if let Some(slot) = self.pool.iter().find(|s| Arc::strong_count(s) == 1) {
                // The count is read relaxed; the fence orders this stage's writes into the
                // buffer after every read by the consumer whose drop freed it (a Release).
                std::sync::atomic::fence(std::sync::atomic::Ordering::Acquire);
                return Ok(Loan { slot: slot.clone(), len });
            }
            // Every buffer is queued or held. Latest-only consumers give up their oldest.
            let mut freed = false;
            for link in self.links.iter().filter(|l| l.policy == QueuePolicy::Latest) {
                freed |= link.rx.try_recv().is_ok();
            }
            if !freed {
                if Instant::now() > deadline {
                    return Err(StageError(format!("no free buffer for {:?}: consumers hold every one", BACKPRESSURE_DEADLINE)));
                }
                std::thread::sleep(Duration::from_micros(200));
            }
        }
    }

    pub fn send(&mut self, loan: Loan, header: Header) -> Result<(), StageError> {
        for link in &self.links {
            let msg = Msg { header, slot: loan.slot.clone(), len: loan.len };
            match link.policy {
                QueuePolicy::Latest => {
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
