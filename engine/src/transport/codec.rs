//! How a message that is not sent as its own bytes crosses a link: a frame, too large for a
//! radio link as it is, goes compressed. The message type names its codec
//! ([`crate::stage::ports::Message::link_codec`]); the link calls it without knowing what it holds.

pub trait Codec: Send {
    /// Appends the wire form of `payload` to `out` (reused from message to message).
    fn encode(&mut self, payload: &[u8], out: &mut Vec<u8>) -> Result<(), String>;
    /// The size of the payload that `wire` decodes to, from its own header: the receiving
    /// end sizes its shared memory by the first message, and checks every one after it.
    fn decoded_len(&mut self, wire: &[u8]) -> Result<usize, String>;
    /// Decodes `wire` into `payload`, of [`Codec::decoded_len`] bytes.
    fn decode(&mut self, wire: &[u8], payload: &mut [u8]) -> Result<(), String>;
}
