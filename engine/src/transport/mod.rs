//! The two ways messages travel between stages. A stage never sees which one carries them:
//! the runner holds these enums, and each variant has the same four operations
//! (loan, send, receive, wait).

pub mod codec;
pub mod inproc;
pub mod ipc;
pub mod queue;
pub mod state;

use crate::error::StageError;
use crate::message::Header;
use crate::transport::queue::QueuePolicy;

/// An output port: its transport, and its count of messages sent (see [`Header::port_seq`]).
pub struct OutPort {
    link: OutLink,
    sent: u64,
}

pub enum OutLink {
    Ipc(ipc::Out),
    Inproc(inproc::Out),
}

pub enum RawLoan {
    Ipc(ipc::Loan),
    Inproc(inproc::Loan),
}

/// An input port: its transport, and an end of stream taken off the queue early (see
/// [`InPort::recv_policy`]).
pub struct InPort {
    link: InLink,
    held_end: Option<Msg>,
}

// One per port, made once: its size costs nothing, and a Box would cost a pointer chase per
// message.
#[allow(clippy::large_enum_variant)]
pub enum InLink {
    Ipc(ipc::In),
    Inproc(inproc::In),
}

pub enum Msg {
    Ipc(ipc::Msg),
    Inproc(inproc::Msg),
}

/// What a stage sleeps on between messages: rung by every producer after every send.
// One per stage, made once: as for InLink.
#[allow(clippy::large_enum_variant)]
pub enum Bell {
    Ipc(ipc::Bell),
    Inproc(inproc::Bell),
}

impl OutPort {
    pub fn new(link: OutLink) -> OutPort {
        OutPort { link, sent: 0 }
    }

    pub fn loan(&mut self, len: usize) -> Result<RawLoan, StageError> {
        match &mut self.link {
            OutLink::Ipc(o) => o.loan(len).map(RawLoan::Ipc),
            OutLink::Inproc(o) => o.loan(len).map(RawLoan::Inproc),
        }
    }

    /// Sends a loan, numbering it on this port if it carries data; an end of stream carries
    /// the number of the last one, so that a consumer can count what it never got.
    pub fn send(&mut self, loan: RawLoan, mut header: Header) -> Result<(), StageError> {
        header.port_seq = if header.is_end() { self.sent } else { self.sent + 1 };
        match (&mut self.link, loan) {
            (OutLink::Ipc(o), RawLoan::Ipc(l)) => o.send(l, header)?,
            (OutLink::Inproc(o), RawLoan::Inproc(l)) => o.send(l, header)?,
            _ => return Err("a loan was sent on a port of the other transport".into()),
        }
        if !header.is_end() {
            self.sent += 1;
        }
        Ok(())
    }

    /// Sends end of stream: an empty payload with [`crate::message::KIND_END`].
    pub fn send_end(&mut self) -> Result<(), StageError> {
        let loan = self.loan(0)?;
        self.send(loan, Header::end_of_stream())
    }

    /// Data messages sent on this port, by this life and the ones before it.
    pub fn sent(&self) -> u64 {
        self.sent
    }

    /// A restarted producer carries on the numbering of its earlier lives.
    pub fn carry_on_from(&mut self, sent: u64) {
        self.sent = sent;
    }
}

impl RawLoan {
    pub fn payload_mut(&mut self) -> &mut [u8] {
        match self {
            RawLoan::Ipc(l) => l.payload_mut(),
            RawLoan::Inproc(l) => l.payload_mut(),
        }
    }
}

impl InPort {
    pub fn new(link: InLink) -> InPort {
        InPort { link, held_end: None }
    }

    /// The next message, or `None` if none is waiting.
    pub fn recv(&mut self) -> Result<Option<Msg>, StageError> {
        if let Some(end) = self.held_end.take() {
            return Ok(Some(end));
        }
        match &mut self.link {
            InLink::Ipc(i) => Ok(i.recv()?.map(Msg::Ipc)),
            InLink::Inproc(i) => Ok(i.recv().map(Msg::Inproc)),
        }
    }

    /// Whether no message can come any more: every producer's end is gone. (Only threads can
    /// tell; a process's producer is watched by the supervisor, see `Host::upstream_finished`.)
    pub fn closed(&self) -> bool {
        match &self.link {
            _ if self.held_end.is_some() => false,
            InLink::Ipc(_) => false,
            InLink::Inproc(i) => i.closed(),
        }
    }

    /// For a `latest` input: the newest waiting data message, dropping older data, then on
    /// the next call an end of stream that came after it. The last message before an end is
    /// never passed over for it: a viewer would lose the final statistics so. Returns the
    /// message and how many were skipped.
    pub fn recv_policy(&mut self, policy: QueuePolicy) -> Result<(Option<Msg>, u64), StageError> {
        let mut newest = self.recv()?;
        let mut skipped = 0;
        if policy == QueuePolicy::Latest {
            while newest.as_ref().is_some_and(|m| !m.header().is_end()) {
                match self.recv()? {
                    Some(m) if m.header().is_end() => {
                        self.held_end = Some(m);
                        break;
                    }
                    Some(m) => {
                        newest = Some(m);
                        skipped += 1;
                    }
                    None => break,
                }
            }
        }
        Ok((newest, skipped))
    }
}

impl Msg {
    pub fn header(&self) -> &Header {
        match self {
            Msg::Ipc(m) => m.user_header(),
            Msg::Inproc(m) => &m.header,
        }
    }

    pub fn payload(&self) -> &[u8] {
        match self {
            Msg::Ipc(m) => m.payload(),
            Msg::Inproc(m) => m.payload(),
        }
    }
}

impl Bell {
    /// The descriptor a [`crate::os::wait::Waiter`] watches: readable while a ring waits.
    pub fn fd(&self) -> std::os::fd::RawFd {
        match self {
            Bell::Ipc(b) => b.fd(),
            Bell::Inproc(b) => b.fd(),
        }
    }

    /// Takes the rings waiting, and says whether there were any. After a wake-up and before
    /// looking at the inputs: a ring after that is for a message the stage has not seen.
    /// And again before sleeping on [`Bell::fd`], which only a drain that found the bell
    /// quiet makes safe: see [`ipc::Bell::drain`].
    pub fn drain(&self) -> Result<bool, StageError> {
        match self {
            Bell::Ipc(b) => b.drain(),
            Bell::Inproc(b) => Ok(b.drain()),
        }
    }
}
