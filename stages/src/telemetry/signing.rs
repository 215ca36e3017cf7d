//! MAVLink 2 message signing, checked as a careful ground station checks it. A signed
//! packet ends in 13 bytes: the link id, a 48-bit timestamp (10 µs units since 2015) and the
//! first 6 bytes of SHA-256(secret key ‖ the packet from its start byte to its CRC ‖ link id
//! ‖ timestamp). A signature is good if it is that, and new if its timestamp is past the last
//! one taken from the same system, component and link id (a replayed packet is not).
//!
//! `signing = "required"` takes only packets with a good, new signature; `"accepted"` takes
//! unsigned ones too but drops a signed one that fails; `"off"` looks at nothing. What is
//! dropped is counted by kind and never reaches the pose stream or the recording.

use std::collections::HashMap;
use std::path::Path;

use sha2::{Digest, Sha256};

/// The start byte of a MAVLink 2 packet, its header's length, and the signed flag.
const V2_START: u8 = 0xFD;
const V2_HEADER: usize = 10;
const SIGNED: u8 = 0x01;
const SIGNATURE: usize = 13;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Policy {
    Off,
    Accepted,
    Required,
}

/// The policies by the words a graph file and the command line name them with.
pub const POLICIES: &[(&str, Policy)] =
    &[("off", Policy::Off), ("accepted", Policy::Accepted), ("required", Policy::Required)];

/// Why a packet was dropped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dropped {
    /// No signature (or MAVLink 1, which cannot carry one) where one is required.
    Unsigned,
    /// A signature that is not the key's.
    BadSignature,
    /// A good signature whose timestamp is not past the last one from its sender.
    Replayed,
}

impl Dropped {
    pub const ALL: [Dropped; 3] = [Dropped::Unsigned, Dropped::BadSignature, Dropped::Replayed];

    /// Its place in [`Dropped::ALL`], where a count of it is kept.
    pub fn slot(self) -> usize {
        self as usize
    }

    pub fn counter(self) -> &'static str {
        match self {
            Dropped::Unsigned => "unsigned_dropped",
            Dropped::BadSignature => "bad_signature_dropped",
            Dropped::Replayed => "replayed_dropped",
        }
    }

    /// What a count of them is, in a summary: "3 unsigned".
    pub fn words(self) -> &'static str {
        match self {
            Dropped::Unsigned => "unsigned",
            Dropped::BadSignature => "with a bad signature",
            Dropped::Replayed => "replayed",
        }
    }

    /// "N unsigned, N with a bad signature, N replayed", of counts in [`Dropped::ALL`]'s order.
    pub fn tally(counts: impl IntoIterator<Item = u64>) -> String {
        Dropped::ALL.iter().zip(counts).map(|(d, n)| format!("{n} {}", d.words())).collect::<Vec<_>>().join(", ")
    }
}

pub struct Signing {
    policy: Policy,
    key: [u8; 32],
    /// The last timestamp taken per (system, component, link id).
    last: HashMap<(u8, u8, u8), u64>,
}

impl Signing {
    /// No checks: every packet is taken.
    pub fn off() -> Signing {
        Signing { policy: Policy::Off, key: [0; 32], last: HashMap::new() }
    }

    pub fn new(policy: Policy, key: [u8; 32]) -> Signing {
        Signing { policy, key, last: HashMap::new() }
    }

    /// Whether the whole packet `bytes` (as framed: start byte to the end of its signature, if
    /// any) is taken.
    pub fn check(&mut self, bytes: &[u8]) -> Result<(), Dropped> {
        if self.policy == Policy::Off {
            return Ok(());
        }
        let signed = bytes.first() == Some(&V2_START)
            && bytes.get(2).is_some_and(|f| f & SIGNED != 0)
            && bytes.len() >= V2_HEADER + 2 + SIGNATURE;
        if !signed {
            return if self.policy == Policy::Required { Err(Dropped::Unsigned) } else { Ok(()) };
        }
        let (signed_part, signature) = bytes.split_at(bytes.len() - 6);
        let mut h = Sha256::new();
        h.update(self.key);
        h.update(signed_part);
        let digest = h.finalize();
        // Compared in time that does not depend on where the two first differ.
        if digest[..6].iter().zip(signature).fold(0u8, |d, (a, b)| d | (a ^ b)) != 0 {
            return Err(Dropped::BadSignature);
        }
        let tail = &bytes[bytes.len() - SIGNATURE..];
        let link_id = tail[0];
        let mut stamp = [0u8; 8];
        stamp[..6].copy_from_slice(&tail[1..7]);
        let timestamp = u64::from_le_bytes(stamp);
        let last = self.last.entry((bytes[5], bytes[6], link_id)).or_insert(0);
        if timestamp <= *last {
            return Err(Dropped::Replayed);
        }
        *last = timestamp;
        Ok(())
    }
}

/// The secret key from a file of 64 hex digits (32 bytes), as `signing_key` names it.
pub fn read_key(path: &Path) -> Result<[u8; 32], String> {
    let what = format!("signing_key `{}`", path.display());
    let how = format!("write the 32-byte key as 64 hex digits on one line (from a MAVProxy passphrase: `printf %s PASSPHRASE | sha256sum | cut -c1-64 > {}`)", path.display());
    let text = std::fs::read_to_string(path).map_err(|e| format!("{what}: {e}; {how}"))?;
    let hex = text.trim();
    if hex.len() != 64 || !hex.bytes().all(|b| b.is_ascii_hexdigit()) {
        return Err(format!(
            "{what}: holds {} characters{}; expected 64 hex digits: {how}",
            hex.chars().count(),
            if hex.bytes().all(|b| b.is_ascii_hexdigit()) { "" } else { " that are not all hex digits" }
        ));
    }
    let mut key = [0u8; 32];
    for (k, byte) in key.iter_mut().enumerate() {
        *byte = u8::from_str_radix(&hex[2 * k..2 * k + 2], 16).map_err(|e| format!("{what}: {e}"))?;
    }
    Ok(key)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A signature made here by the spec's recipe verifies, once: the same bytes again are a
    /// replay, a flipped payload byte or another key a bad signature, and an unsigned packet
    /// passes only where signing is accepted, not required. (Against pymavlink's signing:
    /// tests/telemetry_links.rs.)
    #[test]
    fn a_signature_verifies_once_and_only_with_its_key() {
        let key = [7u8; 32];
        let mut packet = vec![V2_START, 2, SIGNED, 0, 9, 1, 1, 30, 0, 0, 0xAA, 0xBB, 0x12, 0x34];
        packet.push(3); // link id
        packet.extend_from_slice(&[1, 0, 0, 0, 0, 0]); // timestamp 1
        let mut h = Sha256::new();
        h.update(key);
        h.update(&packet);
        packet.extend_from_slice(&h.finalize()[..6]);
        let mut s = Signing::new(Policy::Required, key);
        assert_eq!(s.check(&packet), Ok(()));
        assert_eq!(s.check(&packet), Err(Dropped::Replayed));
        let mut flipped = packet.clone();
        flipped[10] ^= 1;
        assert_eq!(Signing::new(Policy::Required, key).check(&flipped), Err(Dropped::BadSignature));
        assert_eq!(Signing::new(Policy::Accepted, [8; 32]).check(&packet), Err(Dropped::BadSignature));
        let unsigned = [V2_START, 2, 0, 0, 9, 1, 1, 30, 0, 0, 0xAA, 0xBB, 0x12, 0x34];
        assert_eq!(Signing::new(Policy::Required, key).check(&unsigned), Err(Dropped::Unsigned));
        assert_eq!(Signing::new(Policy::Accepted, key).check(&unsigned), Ok(()));
        assert_eq!(Signing::off().check(&flipped), Ok(()));
    }

    #[test]
    fn a_key_file_must_hold_64_hex_digits() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("key");
        std::fs::write(&path, "abc\n").unwrap();
        let e = read_key(&path).unwrap_err();
        assert!(e.contains("holds 3 characters") && e.contains("64 hex digits") && e.contains("sha256sum"), "{e}");
        std::fs::write(&path, format!("{}\n", "0f".repeat(32))).unwrap();
        assert_eq!(read_key(&path).unwrap(), [0x0f; 32]);
        let e = read_key(&dir.path().join("none")).unwrap_err();
        assert!(e.contains("none") && e.contains("64 hex digits"), "{e}");
    }
}
