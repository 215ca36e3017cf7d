//! Telemetry logs as ground stations write them (`.tlog`: MAVProxy, Mission Planner,
//! QGroundControl): each packet preceded by the host's time, 8 bytes big-endian, µs since
//! the Unix epoch. A damaged log loses its rhythm; the reader finds the next valid packet
//! (see [`crate::telemetry::framing`]) and takes the 8 bytes before it as its time.

use crate::telemetry::framing::{next_packet, scan, Damage, Packet, Scan};

/// Every valid packet of a tlog with its log time (µs since the epoch), in order; and what
/// was damaged. A packet with no room for a time before it gets the previous packet's time.
pub fn read(data: &[u8], mut each: impl FnMut(u64, &Packet)) -> Damage {
    let mut damage = Damage::default();
    let mut pos = 0;
    let mut last_t = 0;
    while pos < data.len() {
        if data.len() - pos > 8 {
            if let Scan::Packet(p) = scan(&data[pos + 8..]) {
                last_t = u64::from_be_bytes(data[pos..pos + 8].try_into().unwrap_or_default());
                each(last_t, &p);
                pos += 8 + p.len;
                continue;
            }
        }
        // Out of step: skip to the next valid packet, counting what lay between.
        match next_packet(data, pos + 1) {
            Some(q) if q >= pos + 8 => {
                damage.bad_bytes += (q - 8 - pos) as u64;
                damage.crc_errors += crc_failures(&data[pos..q - 8]);
                pos = q - 8;
            }
            Some(q) => {
                let Scan::Packet(p) = scan(&data[q..]) else { unreachable!("next_packet found a packet at {q}") };
                damage.bad_bytes += (q - pos) as u64;
                each(last_t, &p);
                pos = q + p.len;
            }
            None => {
                // The rest holds no packet: garbage, then perhaps a last record cut off.
                let rest = &data[pos..];
                let cut = (0..rest.len()).find(|&i| {
                    (rest[i] == mavlink::MAV_STX || rest[i] == mavlink::MAV_STX_V2)
                        && scan(&rest[i..]) == Scan::Incomplete
                });
                let start = cut.map_or(rest.len(), |i| i.saturating_sub(8));
                damage.bad_bytes += start as u64;
                damage.crc_errors += crc_failures(&rest[..start]);
                damage.truncated_bytes += (rest.len() - start) as u64;
                pos = data.len();
            }
        }
    }
    damage
}

/// Start bytes in `bytes` whose packets are whole but fail their CRC.
fn crc_failures(bytes: &[u8]) -> u64 {
    (0..bytes.len()).filter(|&i| scan(&bytes[i..]) == Scan::BadCrc).count() as u64
}

/// The length of the whole records at the start of a tlog this program wrote (every packet
/// valid): where a restarted recording carries on, after a record a crash cut off.
pub fn whole_records(data: &[u8]) -> usize {
    let mut pos = 0;
    while data.len() > pos + 8 {
        let Scan::Packet(p) = scan(&data[pos + 8..]) else { break };
        pos += 8 + p.len;
    }
    pos
}

/// One tlog record: the time (µs since the Unix epoch, big-endian) and the packet.
pub fn write_record(w: &mut impl std::io::Write, t_log_us: u64, packet: &[u8]) -> std::io::Result<()> {
    w.write_all(&t_log_us.to_be_bytes())?;
    w.write_all(packet)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Three records of a simulated drone's packets, the last cut off by a crash: a restart
    /// carries on after the two whole ones.
    #[test]
    fn whole_records_stop_before_a_record_cut_off() {
        let perfect = crate::synthetic::quad_sim::DroneError::exact(1);
        let mut sim = crate::synthetic::quad_sim::QuadSim::new(perfect, crate::synthetic::quad_sim::Hover::SWAYING);
        let mut log = Vec::new();
        let mut ends = Vec::new();
        for k in 0..3u64 {
            let mut packet = Vec::new();
            sim.step(&mut packet);
            let one = match scan(&packet) {
                Scan::Packet(p) => p.len,
                other => panic!("the simulator's packet does not frame: {other:?}"),
            };
            write_record(&mut log, 1_750_000_000_000_000 + k, &packet[..one]).unwrap();
            ends.push(log.len());
        }
        assert_eq!(whole_records(&log), ends[2]);
        assert_eq!(whole_records(&log[..ends[2] - 3]), ends[1]);
        assert_eq!(whole_records(&log[..ends[0] + 5]), ends[0], "a time stamp alone");
        assert_eq!(whole_records(&log[..4]), 0);
    }
}
