//! MAVLink framing over a byte stream, v1 and v2, that never loses a valid packet to the
//! garbage before it. A byte is only taken as the start of a packet if the whole packet is
//! there and its CRC (with the message's CRC_EXTRA, ardupilotmega dialect) is right; when it
//! is not, only that one byte is skipped, so a valid packet that starts inside the bytes a
//! bad header claimed is still found. The messages themselves are decoded by the mavlink
//! crate.

use mavlink::ardupilotmega::MavMessage;
use mavlink::{MavlinkVersion, Message, MAV_STX, MAV_STX_V2};

/// One framed packet, borrowed from the buffer it was found in.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Packet<'a> {
    pub version: MavlinkVersion,
    pub msgid: u32,
    pub sysid: u8,
    pub compid: u8,
    pub payload: &'a [u8],
    /// The packet's length on the wire, header to signature.
    pub len: usize,
}

impl Packet<'_> {
    pub fn decode(&self) -> Option<MavMessage> {
        MavMessage::parse(self.version, self.msgid, self.payload).ok()
    }
}

/// What the bytes at the start of a buffer are.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Scan<'a> {
    Packet(Packet<'a>),
    /// Not the start of a packet: skip one byte.
    Garbage,
    /// A start byte whose packet fails its CRC (or has an unknown message id): skip one byte.
    BadCrc,
    /// A start byte whose packet is not all there yet.
    Incomplete,
}

/// Looks for a packet at the very start of `buf`.
pub fn scan(buf: &[u8]) -> Scan<'_> {
    let Some(&stx) = buf.first() else { return Scan::Incomplete };
    let (version, header, msgid, sysid, compid, len) = match stx {
        MAV_STX => {
            if buf.len() < 6 {
                return Scan::Incomplete;
            }
            (MavlinkVersion::V1, 6, buf[5] as u32, buf[3], buf[4], buf[1] as usize)
        }
        MAV_STX_V2 => {
            if buf.len() < 10 {
                return Scan::Incomplete;
            }
            if buf[2] & !0x01 != 0 {
                // An incompatibility flag we do not know: not a packet we can read.
                return Scan::BadCrc;
            }
            let msgid = buf[7] as u32 | (buf[8] as u32) << 8 | (buf[9] as u32) << 16;
            (MavlinkVersion::V2, 10, msgid, buf[5], buf[6], buf[1] as usize)
        }
        _ => return Scan::Garbage,
    };
    let signature = if version == MavlinkVersion::V2 && buf[2] & 0x01 != 0 { 13 } else { 0 };
    let total = header + len + 2 + signature;
    if buf.len() < total {
        return Scan::Incomplete;
    }
    let crc = u16::from_le_bytes([buf[header + len], buf[header + len + 1]]);
    let extra = MavMessage::extra_crc(msgid);
    if mavlink::calculate_crc(&buf[1..header + len], extra) != crc
        || MavMessage::default_message_from_id(msgid).is_none()
    {
        return Scan::BadCrc;
    }
    Scan::Packet(Packet { version, msgid, sysid, compid, payload: &buf[header..header + len], len: total })
}

/// What a stream held besides packets.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Damage {
    /// Bytes that belong to no valid packet (start bytes of bad packets included).
    pub bad_bytes: u64,
    /// Start bytes whose whole packet was there but failed its CRC.
    pub crc_errors: u64,
    /// Bytes at the end of the stream that could be the start of a packet cut short.
    pub truncated_bytes: u64,
}

/// Every valid packet in `buf`, in order, with its offset; and what was not a packet.
pub fn packets(buf: &[u8], mut each: impl FnMut(usize, &Packet)) -> Damage {
    let mut damage = Damage::default();
    let mut pos = 0;
    while pos < buf.len() {
        match scan(&buf[pos..]) {
            Scan::Packet(p) => {
                each(pos, &p);
                pos += p.len;
            }
            Scan::Garbage => {
                damage.bad_bytes += 1;
                pos += 1;
            }
            Scan::BadCrc => {
                damage.crc_errors += 1;
                damage.bad_bytes += 1;
                pos += 1;
            }
            Scan::Incomplete => {
                // Cut short, unless a valid packet starts further on.
                match next_packet(buf, pos + 1) {
                    Some(q) => {
                        damage.bad_bytes += (q - pos) as u64;
                        pos = q;
                    }
                    None => {
                        damage.truncated_bytes += (buf.len() - pos) as u64;
                        pos = buf.len();
                    }
                }
            }
        }
    }
    damage
}

/// The offset of the first valid packet at or after `from`.
pub fn next_packet(buf: &[u8], from: usize) -> Option<usize> {
    (from..buf.len())
        .find(|&q| (buf[q] == MAV_STX || buf[q] == MAV_STX_V2) && matches!(scan(&buf[q..]), Scan::Packet(_)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::maths::rng::Rng;
    use mavlink::ardupilotmega::ATTITUDE_DATA;
    use mavlink::MavHeader;

    fn packet(version: MavlinkVersion, seq: u8, t: u32) -> Vec<u8> {
        let msg = MavMessage::ATTITUDE(ATTITUDE_DATA {
            time_boot_ms: t,
            roll: t as f32 * 1e-3,
            pitch: -0.5,
            yaw: 1.25,
            rollspeed: 0.0,
            pitchspeed: 0.0,
            yawspeed: 0.0,
        });
        let header = MavHeader { system_id: 1, component_id: 1, sequence: seq };
        let mut out = Vec::new();
        match version {
            MavlinkVersion::V1 => mavlink::write_v1_msg(&mut out, header, &msg).unwrap(),
            MavlinkVersion::V2 => mavlink::write_v2_msg(&mut out, header, &msg).unwrap(),
        };
        out
    }

    /// Property: valid packets of both versions with random garbage between them (start
    /// bytes included, and headers of packets cut off) come out all, in order, and nothing
    /// else does. 200 random streams.
    #[test]
    fn every_valid_packet_survives_any_garbage_between() {
        for case in 0..200u64 {
            let mut rng = Rng::new(7, case);
            let mut stream = Vec::new();
            let mut sent = Vec::new();
            for k in 0..30u32 {
                let n = (rng.uniform() * 12.0) as usize;
                for _ in 0..n {
                    // Garbage that is often a start byte, sometimes a real header cut short.
                    match (rng.uniform() * 4.0) as u32 {
                        0 => stream.push(MAV_STX),
                        1 => stream.push(MAV_STX_V2),
                        2 => stream.extend_from_slice(&packet(MavlinkVersion::V2, 9, 99)[..5]),
                        _ => stream.push(rng.next_u64() as u8),
                    }
                }
                let version = if rng.uniform() < 0.5 { MavlinkVersion::V1 } else { MavlinkVersion::V2 };
                stream.extend(packet(version, k as u8, 1000 + k));
                sent.push(1000 + k);
            }
            let mut got = Vec::new();
            packets(&stream, |_, p| {
                if let Some(MavMessage::ATTITUDE(a)) = p.decode() {
                    got.push(a.time_boot_ms);
                }
            });
            // Garbage may by chance form a valid ATTITUDE (a 1 in 65536 CRC): none here.
            assert_eq!(got, sent, "case {case}");
        }
    }

    #[test]
    fn a_bad_crc_and_a_truncated_tail_are_counted() {
        let mut stream = packet(MavlinkVersion::V2, 0, 1);
        let mut bad = packet(MavlinkVersion::V1, 1, 2);
        let last = bad.len() - 1;
        bad[last] ^= 0xFF;
        stream.extend(&bad);
        stream.extend(packet(MavlinkVersion::V1, 2, 3));
        let tail = packet(MavlinkVersion::V2, 3, 4);
        stream.extend(&tail[..tail.len() - 3]);
        let mut got = Vec::new();
        let damage = packets(&stream, |_, p| got.push(p.msgid));
        assert_eq!(got, vec![30, 30]);
        assert_eq!(damage.crc_errors, 1);
        assert_eq!(damage.bad_bytes, bad.len() as u64);
        assert_eq!(damage.truncated_bytes, (tail.len() - 3) as u64);
    }
}
