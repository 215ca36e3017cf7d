//! The contract between the engine and a stage: a stage is a struct built once from its
//! parameters, then called with one message at a time. The engine owns scheduling, waiting,
//! timestamps and end of stream; the stage owns only its logic (as in copper-rs).
//!
//! - [`ports`]: a kind's ports, typed by their messages;
//! - this module: what a stage is ([`Source`], [`Worker`]) and what it sees ([`Input`],
//!   [`Outputs`]);
//! - [`params`]: typed parameters, with errors at their line and column;
//! - [`spec`]: a kind's declaration, how it is built, and the registry of kinds;
//! - [`pacing`]: a recording replayed at its own pace.

pub mod pacing;
pub mod params;
pub mod ports;
pub mod spec;

use crate::error::StageError;
use crate::message::Header;
use crate::observe::latency::EndToEnd;
use crate::stage::ports::{In, Message, Out};
use crate::transport::{OutPort, RawLoan};

/// A stage as built from its parameters.
pub enum StageImpl {
    /// A stage with no inputs: it is polled for its next message.
    Source(Box<dyn Source>),
    /// A stage with inputs: it is called once per message.
    Worker(Box<dyn Worker>),
}

/// What a source did when polled.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Poll {
    /// It sent something (or skipped something) and can be polled again at once.
    Ready,
    /// Nothing to do before this CLOCK_MONOTONIC time (pacing, or a device to retry).
    WaitUntil(u64),
    /// Nothing to do until `fd` (a live link's socket or serial port) has bytes to read, or
    /// until `until_ns` if given.
    WaitReadable { fd: std::os::fd::RawFd, until_ns: Option<u64> },
    /// It has nothing more: the engine sends end of stream downstream.
    Ended,
}

pub trait Source: Send {
    /// The largest payload, in bytes, the source will send on output `port`; asked once,
    /// before the ports are opened, for ports whose message type has no fixed size.
    fn capacity(&self, port: usize) -> usize;
    fn poll(&mut self, out: &mut Outputs) -> Result<Poll, StageError>;
    /// The time between its frames, ns, which every message derived from one carries
    /// ([`Header::period_ns`]): 0 for a source without a frame rate.
    fn period_ns(&self) -> u64 {
        0
    }
    /// Counts of the stage's own, for its report (frames read, files skipped, ...).
    fn counters(&self) -> Vec<(&'static str, u64)> {
        Vec::new()
    }
    /// As [`Worker::summary`].
    fn summary(&self) -> Option<String> {
        None
    }
}

pub trait Worker: Send {
    /// As [`Source::capacity`]; only for variable-size output ports.
    fn capacity(&self, _port: usize) -> usize {
        0
    }
    fn process(&mut self, input: &Input, out: &mut Outputs) -> Result<(), StageError>;
    /// Every input has ended: flush what is held. End of stream is sent after this returns.
    fn finish(&mut self, _out: &mut Outputs) -> Result<(), StageError> {
        Ok(())
    }
    /// As [`Source::counters`].
    fn counters(&self) -> Vec<(&'static str, u64)> {
        Vec::new()
    }
    /// What the stage found over the run, in words, printed last (after `finish`).
    fn summary(&self) -> Option<String> {
        None
    }
    /// A stage whose state is built from all it has seen (the comparison) asks for its
    /// inputs to be journaled, so that a restart can rebuild that state.
    fn journaled(&self) -> bool {
        false
    }
    /// After a restart, before live input: one input an earlier life took, to rebuild the
    /// state from. Nothing is sent; the live inputs that follow carry on.
    fn restore(&mut self, _port: usize, _payload: &[u8]) -> Result<(), StageError> {
        Ok(())
    }
}

/// One received message, read in place (shared memory or a pooled buffer).
pub struct Input<'a> {
    pub port: usize,
    pub header: &'a Header,
    pub payload: &'a [u8],
}

impl Input<'_> {
    /// The message, if it came on `port`; None if it came on another input.
    pub fn on<M: Message>(&self, port: In<M>) -> Result<Option<&M>, StageError> {
        match self.port == port.index {
            true => self.view(port.name).map(Some),
            false => Ok(None),
        }
    }

    /// The message on `port`, for a stage with that one input.
    pub fn read<M: Message>(&self, port: In<M>) -> Result<&M, StageError> {
        self.on(port)?.ok_or_else(|| self.elsewhere(port.name))
    }

    /// A variable-size message on `port`: its header and the bytes after it (a frame's pixels).
    pub fn read_prefix<M: Message>(&self, port: In<M>) -> Result<(&M, &[u8]), StageError> {
        if self.port != port.index {
            return Err(self.elsewhere(port.name));
        }
        crate::message::view_prefix(self.payload).ok_or_else(|| self.mismatch::<M>(port.name))
    }

    /// A message on another input than the one the stage reads.
    fn elsewhere(&self, name: &str) -> StageError {
        StageError::input(format!("a message on input {} where only `{name}` was expected", self.port))
    }

    fn view<M: Message>(&self, name: &str) -> Result<&M, StageError> {
        crate::message::view(self.payload).ok_or_else(|| self.mismatch::<M>(name))
    }

    fn mismatch<M: Message>(&self, name: &str) -> StageError {
        StageError::input(format!(
            "input `{name}`: payload of {} bytes is not a {} message ({} bytes): producer and consumer are different versions",
            self.payload.len(),
            M::NAME,
            std::mem::size_of::<M>()
        ))
    }
}

/// Where a stage writes. Messages inherit the sequence number, capture time and hops of the
/// message being processed; a source sets them with [`Outputs::set_origin`].
pub struct Outputs<'a> {
    pub(crate) ports: &'a mut [OutPort],
    pub(crate) header: Header,
    pub(crate) stage: u32,
    pub(crate) t_in_ns: u64,
    pub(crate) sent: u64,
    /// Of `sent`, per port (see [`crate::observe::status::StageStatus::port_sent`]).
    pub(crate) port_sent: [u64; crate::observe::status::STATUS_PORTS],
    /// A worker's record of when frames are done here: at the first message sent from each.
    pub(crate) end_to_end: Option<&'a mut EndToEnd>,
}

impl<'a> Outputs<'a> {
    pub(crate) fn new(ports: &'a mut [OutPort], stage: u32, origin: Header, t_in_ns: u64) -> Self {
        Outputs {
            ports,
            header: origin,
            stage,
            t_in_ns,
            sent: 0,
            port_sent: [0; crate::observe::status::STATUS_PORTS],
            end_to_end: None,
        }
    }

    /// A worker's outputs, which count when each frame is done.
    pub(crate) fn timed(mut self, end_to_end: &'a mut EndToEnd) -> Self {
        self.end_to_end = Some(end_to_end);
        self
    }

    /// For sources: the frame (or packet) the next messages describe.
    pub fn set_origin(&mut self, seq: u64, t_capture_ns: u64) {
        self.header = Header { period_ns: self.header.period_ns, ..Header::data(seq, t_capture_ns) };
        self.t_in_ns = t_capture_ns;
    }

    /// Loans `len` bytes on `port`, to be written in place (the message's header, then what
    /// follows it) and sent.
    pub fn loan<M: Message>(&mut self, port: Out<M>, len: usize) -> Result<Loan<'_>, StageError> {
        self.loan_at(port.index, len)
    }

    fn loan_at(&mut self, port: usize, len: usize) -> Result<Loan<'_>, StageError> {
        let (header, t_in_ns) = (self.header, self.t_in_ns);
        self.loan_from(port, len, header, t_in_ns)
    }

    fn loan_from(&mut self, port: usize, len: usize, header: Header, t_in_ns: u64) -> Result<Loan<'_>, StageError> {
        let out = self.ports.get_mut(port).ok_or_else(|| StageError::from(format!("no output port {port}")))?;
        let raw = out.loan(len)?;
        let counted = &mut self.port_sent[port.min(crate::observe::status::STATUS_PORTS - 1)];
        Ok(Loan {
            raw,
            header,
            port: out,
            stage: self.stage,
            t_in_ns,
            sent: &mut self.sent,
            port_sent: counted,
            end_to_end: self.end_to_end.as_deref_mut(),
        })
    }

    /// Sends a fixed-size message (a small copy into the loaned memory; never a frame).
    pub fn send<M: Message>(&mut self, port: Out<M>, value: &M) -> Result<(), StageError> {
        let (header, t_in_ns) = (self.header, self.t_in_ns);
        self.send_as(header, t_in_ns, port, value)
    }

    /// Sends a fixed-size message that restates an earlier result (a deviation restamped
    /// under a new clock offset). It goes out as the input being processed's, but carries no
    /// capture time: no frame is done by it, here or downstream, so it stays out of every
    /// end-to-end latency (a telemetry packet's restamps counted as frames at compare).
    pub fn send_again<M: Message>(&mut self, port: Out<M>, value: &M) -> Result<(), StageError> {
        let header = Header { t_capture_ns: 0, ..self.header };
        self.send_as(header, self.t_in_ns, port, value)
    }

    /// Says that the stage's warm-up is over: from now on it keeps up with its input. Frames
    /// captured from now are also reported apart ([`crate::observe::status::StageReport::settled`]),
    /// so that frames held through the warm-up do not hide the steady latency (nor the
    /// other way round: the figures over every frame stay).
    pub fn settled(&mut self) {
        if let Some(e) = self.end_to_end.as_deref_mut() {
            e.settle(crate::os::clock::monotonic_ns());
        }
    }

    /// The input being processed, for a stage that holds it and sends what it derives later
    /// ([`Outputs::send_from`]).
    pub fn origin(&self) -> Origin {
        Origin { header: self.header, t_in_ns: self.t_in_ns }
    }

    /// Sends a fixed-size message derived from an earlier input than the one being processed:
    /// one held until it could be completed. It carries that input's frame, capture time and
    /// route, and its hop here starts when that input arrived, so its latency counts the
    /// time it was held.
    pub fn send_from<M: Message>(&mut self, origin: &Origin, port: Out<M>, value: &M) -> Result<(), StageError> {
        self.send_as(origin.header, origin.t_in_ns, port, value)
    }

    fn send_as<M: Message>(&mut self, header: Header, t_in_ns: u64, port: Out<M>, value: &M) -> Result<(), StageError> {
        let bytes = bytemuck::bytes_of(value);
        let mut loan = self.loan_from(port.index, bytes.len(), header, t_in_ns)?;
        loan.payload_mut().copy_from_slice(bytes);
        loan.send()
    }

    pub fn sent(&self) -> u64 {
        self.sent
    }
}

/// Where a held message came from: its input's header and when the stage took it.
#[derive(Debug, Clone, Copy)]
pub struct Origin {
    header: Header,
    t_in_ns: u64,
}

/// A loaned message: `loan → write → send`. Dropping it unsent gives the memory back.
pub struct Loan<'o> {
    raw: RawLoan,
    header: Header,
    port: &'o mut OutPort,
    stage: u32,
    t_in_ns: u64,
    sent: &'o mut u64,
    port_sent: &'o mut u64,
    end_to_end: Option<&'o mut EndToEnd>,
}

impl Loan<'_> {
    pub fn payload_mut(&mut self) -> &mut [u8] {
        self.raw.payload_mut()
    }

    /// For sources: the frame became complete now (after a read or a render), which is when
    /// its latency starts.
    pub fn stamp_capture(&mut self, t_capture_ns: u64) {
        self.header.t_capture_ns = t_capture_ns;
        self.t_in_ns = t_capture_ns;
    }

    pub fn send(mut self) -> Result<(), StageError> {
        let now = crate::os::clock::monotonic_ns();
        self.header.push_hop(crate::message::Hop { stage: self.stage, _pad: 0, t_in_ns: self.t_in_ns, t_out_ns: now });
        self.port.send(self.raw, self.header)?;
        *self.sent += 1;
        *self.port_sent += 1;
        if let Some(e) = self.end_to_end {
            e.done(&self.header, now);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::transport::inproc as chan;
    use crate::transport::queue::QueuePolicy;
    use crate::transport::OutLink;

    #[repr(C)]
    #[derive(Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
    struct Num(u64);
    impl Message for Num {
        const NAME: &'static str = "num";
    }
    const NUMS: Out<Num> = Out::new(0, "nums");

    /// One in-process output port and the input that reads it.
    fn one_port() -> (Vec<OutPort>, chan::In) {
        let (tx, rx) = chan::queue(4);
        let bell = std::sync::Arc::new(crate::os::wait::EventFd::new().unwrap());
        let link = chan::Link { tx, rx: rx.clone(), policy: QueuePolicy::All, bell };
        (vec![OutPort::new(OutLink::Inproc(chan::Out::new(8, vec![link])))], chan::In::new(rx))
    }

    /// A message held back and sent while a later input is processed carries the frame,
    /// capture time and arrival of the input it came from, and its latency is counted then.
    #[test]
    fn a_held_message_keeps_its_own_provenance() {
        let (mut ports, mut input) = one_port();
        let mut e2e = EndToEnd::default();
        let first = Header { seq: 7, t_capture_ns: 1_000, period_ns: u64::MAX / 2, ..Default::default() };
        let held = Outputs::new(&mut ports, 3, first, 2_000).origin();
        let later = Header { seq: 8, t_capture_ns: 5_000, ..Default::default() };
        let mut out = Outputs::new(&mut ports, 3, later, 6_000).timed(&mut e2e);
        out.send_from(&held, NUMS, &Num(70)).unwrap();
        out.send(NUMS, &Num(80)).unwrap();
        let a = input.recv().expect("the held message");
        assert_eq!((a.header.seq, a.header.t_capture_ns), (7, 1_000));
        assert_eq!(a.header.hops()[0].t_in_ns, 2_000, "its hop starts when its input arrived");
        let b = input.recv().expect("the current one");
        assert_eq!((b.header.seq, b.header.t_capture_ns), (8, 5_000));
        assert_eq!(b.header.hops()[0].t_in_ns, 6_000);
        // One frame each; the first within its (huge) period, the second has none.
        assert_eq!(e2e.count(), 2);
        assert_eq!(e2e.within_period, 1);
    }

    /// A result sent again (a restamp) is no frame done: not counted here, and it carries no
    /// capture time for a stage downstream to count; a new result after it still is.
    #[test]
    fn a_result_sent_again_is_no_frame_done() {
        let (mut ports, mut input) = one_port();
        let mut e2e = EndToEnd::default();
        let now = Header { seq: 9, t_capture_ns: 1_000, period_ns: u64::MAX / 2, ..Default::default() };
        let mut out = Outputs::new(&mut ports, 3, now, 2_000).timed(&mut e2e);
        out.send_again(NUMS, &Num(1)).unwrap();
        let again = input.recv().expect("the restated result");
        assert_eq!((again.header.seq, again.header.t_capture_ns), (9, 0));
        assert_eq!(e2e.count(), 0, "a restatement is not the frame done");
        let mut out = Outputs::new(&mut ports, 3, now, 2_000).timed(&mut e2e);
        out.send(NUMS, &Num(2)).unwrap();
        assert_eq!(e2e.count(), 1);
    }
}
