//! ArduPilot DataFlash logs (`.bin`), the onboard logs users actually have. Each record is
//! 0xA3 0x95, a type byte and a payload whose layout an earlier FMT record (type 128) gave:
//! its length, name, field formats and column names. Values are scaled as ArduPilot and
//! pymavlink scale them (`c` centi-units, `L` 1e-7 degrees, …). A damaged record is skipped
//! byte by byte to the next header of a known type, and counted.

use super::quad_pose::PosePart;

/// A record layout, from an FMT record.
#[derive(Debug, Clone, PartialEq)]
pub struct Format {
    pub name: String,
    /// Bytes of the whole record, header included.
    pub len: usize,
    pub format: Vec<u8>,
    pub columns: Vec<String>,
}

/// One record, borrowed from the log.
pub struct Record<'a> {
    pub format: &'a Format,
    payload: &'a [u8],
}

const HEAD: [u8; 2] = [0xA3, 0x95];
const FMT_TYPE: u8 = 128;
const FMT_LEN: usize = 89;

impl Record<'_> {
    /// A numeric column, scaled; None if the column is missing or not a number.
    pub fn get(&self, column: &str) -> Option<f64> {
        let index = self.format.columns.iter().position(|c| c == column)?;
        // A damaged FMT can name more columns than it gives formats for.
        let kind = *self.format.format.get(index)?;
        let mut at = 0;
        for &f in &self.format.format[..index] {
            at += size_of(f)?;
        }
        let b = self.payload.get(at..at + size_of(kind)?)?;
        let le = |n: usize| -> [u8; 8] {
            let mut v = [0u8; 8];
            v[..n].copy_from_slice(&b[..n]);
            v
        };
        Some(match kind {
            b'b' => b[0] as i8 as f64,
            b'B' | b'M' => b[0] as f64,
            b'h' => i16::from_le_bytes([b[0], b[1]]) as f64,
            b'H' => u16::from_le_bytes([b[0], b[1]]) as f64,
            b'c' => i16::from_le_bytes([b[0], b[1]]) as f64 / 100.0,
            b'C' => u16::from_le_bytes([b[0], b[1]]) as f64 / 100.0,
            b'i' => i32::from_le_bytes(b[..4].try_into().ok()?) as f64,
            b'I' => u32::from_le_bytes(b[..4].try_into().ok()?) as f64,
            b'e' => i32::from_le_bytes(b[..4].try_into().ok()?) as f64 / 100.0,
            b'E' => u32::from_le_bytes(b[..4].try_into().ok()?) as f64 / 100.0,
            b'L' => i32::from_le_bytes(b[..4].try_into().ok()?) as f64 * 1e-7,
            b'f' => f32::from_le_bytes(b[..4].try_into().ok()?) as f64,
            b'd' => f64::from_le_bytes(le(8)),
            b'q' => i64::from_le_bytes(le(8)) as f64,
            b'Q' => u64::from_le_bytes(le(8)) as f64,
            _ => return None,
        })
    }
}

/// Bytes of one field of format character `f`.
fn size_of(f: u8) -> Option<usize> {
    Some(match f {
        b'b' | b'B' | b'M' => 1,
        b'h' | b'H' | b'c' | b'C' => 2,
        b'i' | b'I' | b'e' | b'E' | b'L' | b'f' | b'n' => 4,
        b'd' | b'q' | b'Q' => 8,
        b'N' => 16,
        b'Z' | b'a' => 64,
        _ => return None,
    })
}

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes.split(|b| *b == 0).next().unwrap_or_default()).to_string()
}

/// What a log held besides records.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Damage {
    pub bad_bytes: u64,
}

/// True if `data` starts like a DataFlash log (its first record is an FMT).
pub fn looks_like(data: &[u8]) -> bool {
    data.len() >= 3 && data[..2] == HEAD && data[2] == FMT_TYPE
}

/// Every record of a log, in order.
pub fn read(data: &[u8], mut each: impl FnMut(&Record)) -> Damage {
    let mut formats: Vec<Option<Format>> = vec![None; 256];
    let mut damage = Damage::default();
    let mut pos = 0;
    while pos + 3 <= data.len() {
        let kind = data[pos + 2];
        let known = data[pos..pos + 2] == HEAD && (kind == FMT_TYPE || formats[kind as usize].is_some());
        let len = if kind == FMT_TYPE { FMT_LEN } else { formats[kind as usize].as_ref().map_or(0, |f| f.len) };
        if !known || len < 3 || pos + len > data.len() {
            damage.bad_bytes += 1;
            pos += 1;
            continue;
        }
        let body = &data[pos + 3..pos + len];
        if kind == FMT_TYPE {
            let f = Format {
                len: body[1] as usize,
                name: text(&body[2..6]),
                format: body[6..22].split(|b| *b == 0).next().unwrap_or_default().to_vec(),
                columns: text(&body[22..86]).split(',').map(String::from).collect(),
            };
            formats[body[0] as usize] = Some(f);
        } else if let Some(format) = &formats[kind as usize] {
            each(&Record { format, payload: body });
        }
        pos += len;
    }
    damage.bad_bytes += (data.len() - pos) as u64;
    damage
}

/// The pose parts of a DataFlash log, by vehicle ms: ATT, and POS if the log has it, else GPS.
pub fn pose_parts(path: &str) -> Result<Vec<(u32, PosePart)>, String> {
    let data = std::fs::read(path).map_err(|e| format!("{path}: {e}"))?;
    if !looks_like(&data) {
        return Err(format!("{path}: not an ArduPilot DataFlash log (it does not start with an FMT record)"));
    }
    let mut has_pos = false;
    read(&data, |r| has_pos |= r.format.name == "POS");
    let fix = if has_pos { "POS" } else { "GPS" };
    let mut parts = Vec::new();
    read(&data, |r| {
        // Old logs' GPS TimeMS is GPS time of week; their boot time is `T`.
        let boot = if r.format.name == "GPS" { r.get("T") } else { None };
        let t = boot.or_else(|| r.get("TimeMS")).or_else(|| r.get("TimeUS").map(|us| (us / 1000.0).floor()));
        let three = |a: &str, b: &str, c: &str| Some([r.get(a)?, r.get(b)?, r.get(c)?]);
        // A GPS record counts only with a 3D fix (Status 3 or more).
        let fixed = r.format.name != "GPS" || r.get("Status").is_some_and(|s| s >= 3.0);
        let part = match r.format.name.as_str() {
            "ATT" => three("Roll", "Pitch", "Yaw").map(|d| PosePart::Attitude(d.map(f64::to_radians))),
            name if name == fix && fixed => three("Lat", "Lng", "Alt").map(PosePart::Fix),
            _ => None,
        };
        if let (Some(t), Some(part)) = (t, part) {
            parts.push((t as u32, part));
        }
    });
    if parts.is_empty() {
        return Err(format!("{path}: no ATT, POS or GPS records"));
    }
    Ok(parts)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An FMT record as ArduPilot writes it: type, length, name, formats, columns.
    fn fmt(kind: u8, len: u8, name: &str, format: &str, columns: &str) -> Vec<u8> {
        let mut r = vec![HEAD[0], HEAD[1], FMT_TYPE, kind, len];
        let pad = |s: &str, n: usize| s.bytes().chain(std::iter::repeat(0)).take(n).collect::<Vec<u8>>();
        r.extend(pad(name, 4));
        r.extend(pad(format, 16));
        r.extend(pad(columns, 64));
        assert_eq!(r.len(), FMT_LEN);
        r
    }

    /// Found by `posewatch bench fuzz` (seed 7): an FMT that names more columns than it gives
    /// formats for panicked on the column past the last format. Now that column is missing.
    #[test]
    fn a_column_without_a_format_is_missing_not_a_panic() {
        let mut log = fmt(200, 4, "TST", "B", "A,B,C");
        log.extend([HEAD[0], HEAD[1], 200, 42]);
        let mut got = Vec::new();
        let damage = read(&log, |r| got.push((r.get("A"), r.get("C"))));
        assert_eq!(got, vec![(Some(42.0), None)]);
        assert_eq!(damage.bad_bytes, 0);
    }
}
