//! The bytes that cross a link. A host asks the other for a port's records from a number on
//! (`KEY/log/HOST?from=N`, which also says that it holds everything before N), and the
//! answer is one batch: a head, then the records, each the engine's [`Header`] as it left
//! the producer (sequence numbers, end of stream, provenance) and the payload, or its
//! codec's form of it. Both ends are little-endian (x86-64, AArch64, ARMv7 as Linux runs
//! them); a batch from another version of posewatch is refused by its magic.

use crate::message::Header;

#[cfg(not(target_endian = "little"))]
compile_error!("posewatch's link sends headers as they are in memory, which needs a little-endian host");

const MAGIC: u32 = u32::from_le_bytes(*b"PWL1");
const HEAD: usize = 48;
const RECORD_HEAD: usize = 24 + std::mem::size_of::<Header>();

/// What a batch says besides its records.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct BatchHead {
    /// The sending host's run, so that a host that started again is not taken for the one before.
    pub run: u64,
    /// Its CLOCK_MONOTONIC when it sent the batch, and how long it held the question first:
    /// the two hosts' clock offset comes from these and the round trip.
    pub sent_ns: u64,
    pub held_ns: u64,
    /// The oldest record it still holds, and the number the next one will have.
    pub oldest: u64,
    pub next: u64,
}

/// One record of a batch, borrowed from its bytes.
#[derive(Debug, Clone, Copy)]
pub struct Record<'a> {
    pub rec: u64,
    pub header: Header,
    /// When the sending link took it, on the sending host's clock.
    pub taken_ns: u64,
    pub data: &'a [u8],
}

/// Writes a batch into `out` (reused): the head, then `records`.
pub fn write_batch<'a>(
    out: &mut Vec<u8>,
    head: BatchHead,
    records: impl Iterator<Item = (u64, &'a Header, u64, &'a [u8])>,
) {
    out.clear();
    out.extend_from_slice(&MAGIC.to_le_bytes());
    out.extend_from_slice(&0u32.to_le_bytes());
    for v in [head.run, head.sent_ns, head.held_ns, head.oldest, head.next] {
        out.extend_from_slice(&v.to_le_bytes());
    }
    let mut count = 0u32;
    for (rec, header, taken_ns, data) in records {
        out.extend_from_slice(&rec.to_le_bytes());
        out.extend_from_slice(&(data.len() as u64).to_le_bytes());
        out.extend_from_slice(&taken_ns.to_le_bytes());
        out.extend_from_slice(bytemuck::bytes_of(header));
        out.extend_from_slice(data);
        count += 1;
    }
    out[4..8].copy_from_slice(&count.to_le_bytes());
}

/// Reads a batch: its head and its records, or what is wrong with it, at which byte.
pub fn read_batch(bytes: &[u8]) -> Result<(BatchHead, Vec<Record<'_>>), String> {
    if bytes.len() < HEAD {
        return Err(format!("a link batch of {} bytes: shorter than its {HEAD}-byte head", bytes.len()));
    }
    let u32_at = |at: usize| u32::from_le_bytes(bytes[at..at + 4].try_into().expect("4 bytes"));
    let u64_at = |at: usize| u64::from_le_bytes(bytes[at..at + 8].try_into().expect("8 bytes"));
    if u32_at(0) != MAGIC {
        return Err(format!(
            "a link batch starting {:02x?}: not posewatch's link format PWL1 (another version on the other host?)",
            &bytes[..4]
        ));
    }
    let count = u32_at(4) as usize;
    let head =
        BatchHead { run: u64_at(8), sent_ns: u64_at(16), held_ns: u64_at(24), oldest: u64_at(32), next: u64_at(40) };
    let mut records = Vec::with_capacity(count.min(4096));
    let mut at = HEAD;
    for k in 0..count {
        if bytes.len() < at + RECORD_HEAD {
            return Err(format!(
                "link batch: record {k} of {count} at byte {at} is cut short ({} bytes in all)",
                bytes.len()
            ));
        }
        let rec = u64_at(at);
        let len = u64_at(at + 8) as usize;
        let taken_ns = u64_at(at + 16);
        let header: Header = bytemuck::pod_read_unaligned(&bytes[at + 24..at + RECORD_HEAD]);
        let start = at + RECORD_HEAD;
        let end = start.checked_add(len).filter(|&e| e <= bytes.len()).ok_or_else(|| {
            format!("link batch: record {k} at byte {at} says {len} bytes follow, but {} do", bytes.len() - start)
        })?;
        records.push(Record { rec, header, taken_ns, data: &bytes[start..end] });
        at = end;
    }
    if at != bytes.len() {
        return Err(format!("link batch: {} bytes after its {count} records, from byte {at}", bytes.len() - at));
    }
    Ok((head, records))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_batch_reads_back_as_written() {
        let mut h = Header::data(7, 1234);
        h.port_seq = 3;
        h.push_hop(crate::message::Hop { stage: 2, _pad: 0, t_in_ns: 5, t_out_ns: 9 });
        let end = Header { port_seq: 3, ..Header::end_of_stream() };
        let head = BatchHead { run: 42, sent_ns: 99, held_ns: 7, oldest: 1, next: 3 };
        let mut bytes = Vec::new();
        write_batch(&mut bytes, head, [(1, &h, 5, &b"pose"[..]), (2, &end, 6, &b""[..])].into_iter());
        let (back, records) = read_batch(&bytes).unwrap();
        assert_eq!(back, head);
        assert_eq!(records.len(), 2);
        assert_eq!((records[0].rec, records[0].header, records[0].taken_ns, records[0].data), (1, h, 5, &b"pose"[..]));
        assert!(records[1].header.is_end() && records[1].data.is_empty());
    }

    /// Every cut of a batch, and a foreign one, is an error that says where; none panics.
    #[test]
    fn a_damaged_batch_is_refused_with_where() {
        let mut bytes = Vec::new();
        let h = Header::data(1, 1);
        write_batch(&mut bytes, BatchHead::default(), [(1, &h, 0, &[1u8, 2, 3][..])].into_iter());
        for cut in 0..bytes.len() {
            assert!(read_batch(&bytes[..cut]).is_err(), "cut at {cut}");
        }
        let mut longer = bytes.clone();
        longer.push(0);
        assert!(read_batch(&longer).unwrap_err().contains("1 bytes after its 1 records"));
        bytes[0] = b'X';
        assert!(read_batch(&bytes).unwrap_err().contains("not posewatch's link format"));
    }
}
