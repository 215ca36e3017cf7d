//! What travels with every message, whatever the transport: a fixed-size header with the
//! capture time and one timestamp pair per stage the message passed through, so the sink can
//! tell end-to-end and per-stage latency without asking anyone.

use iceoryx2::prelude::ZeroCopySend;

/// How many stages a message can pass through and still carry a timestamp for each.
pub const MAX_HOPS: usize = 8;

#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct Hop {
    /// The stage's index in the graph.
    pub stage: u32,
    pub _pad: u32,
    /// CLOCK_MONOTONIC ns when the stage took the message that caused this one.
    pub t_in_ns: u64,
    /// CLOCK_MONOTONIC ns when the stage sent this message.
    pub t_out_ns: u64,
}

/// `Header::kind` of an ordinary message.
pub const KIND_DATA: u32 = 0;
/// `Header::kind` of the last message on a port: the producer has no more.
pub const KIND_END: u32 = 1;
/// `Header::kind` of the transport's own handshake, never seen by a stage (see `ipc::Out::open`).
pub const KIND_HELLO: u32 = 2;

/// Plain data with no padding (bytemuck checks), so that a link can send it as its bytes.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct Header {
    /// The source's sequence number of the frame (or packet) this message derives from.
    pub seq: u64,
    /// CLOCK_MONOTONIC ns when that frame was captured.
    pub t_capture_ns: u64,
    /// The source's frame period (ns): the time a frame has to pass through the graph before
    /// the next one comes. 0 for a source without one (telemetry).
    pub period_ns: u64,
    /// This message's number on its port, from 1, counted over every life of the producer:
    /// a consumer that sees a gap knows how many it never received. On an end of stream, the
    /// number of the last data message the port sent (0 if none).
    pub port_seq: u64,
    /// [`KIND_DATA`] or [`KIND_END`]; a plain integer, since shared memory can hold any bits.
    pub kind: u32,
    pub n_hops: u32,
    pub hops: [Hop; MAX_HOPS],
}

// SAFETY: Header is repr(C), holds only plain integers and no pointers, so it means the same in every process that maps it.
unsafe impl ZeroCopySend for Header {}

impl Header {
    pub fn data(seq: u64, t_capture_ns: u64) -> Self {
        Header { seq, t_capture_ns, ..Default::default() }
    }

    pub fn end_of_stream() -> Self {
        Header { kind: KIND_END, ..Default::default() }
    }

    pub fn hello() -> Self {
        Header { kind: KIND_HELLO, ..Default::default() }
    }

    pub fn is_end(&self) -> bool {
        self.kind == KIND_END
    }

    pub fn hops(&self) -> &[Hop] {
        &self.hops[..(self.n_hops as usize).min(MAX_HOPS)]
    }

    /// Appends this stage's hop; a message past [`MAX_HOPS`] stages keeps the first ones.
    pub fn push_hop(&mut self, hop: Hop) {
        if (self.n_hops as usize) < MAX_HOPS {
            self.hops[self.n_hops as usize] = hop;
            self.n_hops += 1;
        }
    }
}

/// Alignment of every payload, so that fixed-size messages can be read in place.
pub const PAYLOAD_ALIGN: usize = 8;

/// Reads a fixed-size message in place. `None` if the bytes are not a `T` (wrong size or
/// alignment), which only a producer of another version could cause.
pub fn view<T: bytemuck::Pod>(payload: &[u8]) -> Option<&T> {
    bytemuck::try_from_bytes(payload).ok()
}

/// Reads a fixed-size message prefix of a larger payload in place (a frame's metadata).
pub fn view_prefix<T: bytemuck::Pod>(payload: &[u8]) -> Option<(&T, &[u8])> {
    let n = std::mem::size_of::<T>();
    if payload.len() < n {
        return None;
    }
    let (head, rest) = payload.split_at(n);
    Some((bytemuck::try_from_bytes(head).ok()?, rest))
}
