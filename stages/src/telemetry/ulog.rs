//! PX4's onboard logs (ULog, `.ulg`), as PX4's own `pyulog` reads them.
//!
//! A file is a 16-byte header (magic, version, start time) and then messages, each a 3-byte
//! header (payload size `u16`, type `u8`) and a payload. `F` defines a topic's layout
//! (`name:type field;…`, types may be arrays and other topics), `A` subscribes a message id
//! to a topic instance, `D` is one sample of a subscribed topic, whose first field is its
//! timestamp (µs since boot). A log whose `B` flags say so has data appended at given file
//! offsets: what would run past an offset is dropped, and reading goes on at it. A message
//! that cannot be one (type 0, size 0, or above 10000 bytes of a type the spec does not
//! define, as pyulog judges) is skipped a byte at a time and counted; a sample of no
//! subscription, or of the wrong size, is counted.

use std::collections::HashMap;

use nalgebra::{Quaternion, UnitQuaternion};

use super::quad_pose::{horizontal_claim, PosePart, POSE_COVARIANCE_DIAGONAL};
use crate::maths::geometry::euler_from_matrix;

const MAGIC: &[u8; 7] = b"ULog\x01\x12\x35";
const HEADER_LEN: usize = 16;
/// pyulog's bound on a message of a type it does not know: anything larger is damage.
const MAX_MESSAGE: usize = 10_000;
/// The longest layout a sample can have: its message's payload, less the message id.
const MAX_LAYOUT: usize = u16::MAX as usize - 2;
/// The message types of the ULog spec.
const KNOWN: &[u8] = b"BFIMPQARDLCSO";

/// A scalar field type of a ULog format.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    I64,
    U64,
    F32,
    F64,
    Bool,
    Char,
}

impl Scalar {
    fn parse(name: &str) -> Option<Scalar> {
        Some(match name {
            "int8_t" => Scalar::I8,
            "uint8_t" => Scalar::U8,
            "int16_t" => Scalar::I16,
            "uint16_t" => Scalar::U16,
            "int32_t" => Scalar::I32,
            "uint32_t" => Scalar::U32,
            "int64_t" => Scalar::I64,
            "uint64_t" => Scalar::U64,
            "float" => Scalar::F32,
            "double" => Scalar::F64,
            "bool" => Scalar::Bool,
            "char" => Scalar::Char,
            _ => return None,
        })
    }

    fn size(self) -> usize {
        match self {
            Scalar::I8 | Scalar::U8 | Scalar::Bool | Scalar::Char => 1,
            Scalar::I16 | Scalar::U16 => 2,
            Scalar::I32 | Scalar::U32 | Scalar::F32 => 4,
            Scalar::I64 | Scalar::U64 | Scalar::F64 => 8,
        }
    }

    fn read(self, b: &[u8]) -> f64 {
        let a = |n: usize| -> [u8; 8] {
            let mut v = [0u8; 8];
            v[..n].copy_from_slice(&b[..n]);
            v
        };
        match self {
            Scalar::I8 => b[0] as i8 as f64,
            Scalar::U8 | Scalar::Bool | Scalar::Char => b[0] as f64,
            Scalar::I16 => i16::from_le_bytes([b[0], b[1]]) as f64,
            Scalar::U16 => u16::from_le_bytes([b[0], b[1]]) as f64,
            Scalar::I32 => i32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            Scalar::U32 => u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            Scalar::F32 => f32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            Scalar::I64 => i64::from_le_bytes(a(8)) as f64,
            Scalar::U64 => u64::from_le_bytes(a(8)) as f64,
            Scalar::F64 => f64::from_le_bytes(a(8)),
        }
    }
}

/// One scalar of a topic's flattened layout: `q[0]`, `x`, `esc[2].rpm`.
#[derive(Debug, Clone, PartialEq)]
pub struct Field {
    pub name: String,
    pub kind: Scalar,
    pub offset: usize,
}

/// A topic's layout, flattened as pyulog flattens it.
#[derive(Debug, Clone, PartialEq)]
pub struct Topic {
    pub name: String,
    pub fields: Vec<Field>,
    /// A sample is at least this long (trailing padding may be left out) and at most `max_len`.
    pub min_len: usize,
    pub max_len: usize,
}

impl Topic {
    pub fn field(&self, name: &str) -> Option<&Field> {
        self.fields.iter().find(|f| f.name == name)
    }
}

/// One sample of a topic instance, borrowed from the log.
pub struct Sample<'a> {
    pub topic: &'a Topic,
    pub multi_id: u8,
    payload: &'a [u8],
}

impl Sample<'_> {
    /// A field by its flattened name, as a number; None if the topic has no such field.
    pub fn get(&self, name: &str) -> Option<f64> {
        self.topic.field(name).map(|f| self.at(f))
    }

    pub fn at(&self, f: &Field) -> f64 {
        f.kind.read(&self.payload[f.offset..])
    }

    /// The sample's timestamp, µs since boot (0 if its topic has none). PX4's is a
    /// `uint64_t`, read exactly; a format that types it otherwise is read as a number.
    pub fn timestamp_us(&self) -> u64 {
        let Some(f) = self.topic.field("timestamp") else { return 0 };
        match (f.kind, self.payload.get(f.offset..f.offset + 8)) {
            (Scalar::U64, Some(b)) => u64::from_le_bytes(b.try_into().unwrap_or_default()),
            _ => self.at(f).max(0.0) as u64,
        }
    }
}

/// What a log held besides samples.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Damage {
    /// Bytes skipped because no message could start there.
    pub bad_bytes: u64,
    /// Samples of a message id nobody subscribed, or longer or shorter than their topic.
    pub bad_samples: u64,
    /// Bytes cut off at the end (a message whose payload the file does not hold).
    pub truncated_bytes: u64,
}

/// True if `data` starts with the ULog magic.
pub fn looks_like(data: &[u8]) -> bool {
    data.len() >= MAGIC.len() && data[..MAGIC.len()] == MAGIC[..]
}

/// The raw definition of one format: `(type, array length, field name)` per field.
type Definition = Vec<(String, usize, String)>;

fn parse_definition(text: &str) -> Option<(String, Definition)> {
    let (name, body) = text.split_once(':')?;
    let mut fields = Vec::new();
    for item in body.split(';').filter(|s| !s.is_empty()) {
        let (kind, field) = item.split_once(' ')?;
        let (kind, len) = match kind.split_once('[') {
            Some((k, n)) => (k, n.strip_suffix(']')?.parse().ok()?),
            None => (kind, 0),
        };
        fields.push((kind.to_string(), len, field.to_string()));
    }
    Some((name.to_string(), fields))
}

/// Flattens `name`'s definition onto `out` from byte `offset`; returns the offset after it.
/// None if a type is undefined or the nesting loops.
fn flatten(
    defs: &HashMap<String, Definition>,
    name: &str,
    prefix: &str,
    mut offset: usize,
    depth: usize,
    visits: &mut usize,
    out: &mut Vec<Field>,
) -> Option<usize> {
    if depth > 16 {
        return None;
    }
    for (kind, len, field) in defs.get(name)? {
        // A sample is one message, at most 64 KiB: a longer layout is a damaged format (and
        // an array of billions would otherwise be billions of names).
        if offset + *len > MAX_LAYOUT {
            return None;
        }
        let names: Vec<String> = if *len == 0 {
            vec![format!("{prefix}{field}")]
        } else {
            (0..*len).map(|i| format!("{prefix}{field}[{i}]")).collect()
        };
        for n in names {
            // Types of no fields take no bytes, so the layout's size cannot bound them: an
            // array of 1000 of a type holding 1000 of another, 16 deep, would be walked for
            // ever. Each name walked counts; a sample has at most a 64 KiB message's fields.
            *visits += 1;
            if *visits > MAX_LAYOUT {
                return None;
            }
            offset = match Scalar::parse(kind) {
                Some(s) => {
                    out.push(Field { name: n, kind: s, offset });
                    offset + s.size()
                }
                None => flatten(defs, kind, &format!("{n}."), offset, depth + 1, visits, out)?,
            };
            if offset > MAX_LAYOUT {
                return None;
            }
        }
    }
    Some(offset)
}

/// The layout of topic `name`, with trailing padding dropped as pyulog drops it.
fn topic(defs: &HashMap<String, Definition>, name: &str) -> Option<Topic> {
    let mut fields = Vec::new();
    let max_len = flatten(defs, name, "", 0, 0, &mut 0, &mut fields)?;
    while fields.last().is_some_and(|f| f.name.starts_with("_padding")) {
        fields.pop();
    }
    let min_len = fields.last().map_or(0, |f| f.offset + f.kind.size());
    Some(Topic { name: name.to_string(), fields, min_len, max_len })
}

/// Every sample of a log, in file order. An error (naming the byte offset) only if the file
/// is not a ULog at all; damage after the header is counted and skipped.
pub fn read(data: &[u8], mut each: impl FnMut(&Sample)) -> Result<Damage, String> {
    if data.len() < HEADER_LEN || !looks_like(data) {
        return Err(format!(
            "byte 0: expected the ULog magic `ULog` 01 12 35 and a 16-byte header, found {} bytes that do not start so",
            data.len().min(HEADER_LEN)
        ));
    }
    let mut defs: HashMap<String, Definition> = HashMap::new();
    let mut subscriptions: HashMap<u16, (Topic, u8)> = HashMap::new();
    let mut appended: Vec<usize> = Vec::new();
    let mut damage = Damage::default();
    let mut pos = HEADER_LEN;
    while pos + 3 <= data.len() {
        let size = u16::from_le_bytes([data[pos], data[pos + 1]]) as usize;
        let kind = data[pos + 2];
        // pyulog's test of a message that cannot be one; a known type may be of any size.
        if kind == 0 || size == 0 || (size > MAX_MESSAGE && !KNOWN.contains(&kind)) {
            damage.bad_bytes += 1;
            pos += 1;
            continue;
        }
        let end = pos + 3 + size;
        if end > data.len() {
            damage.truncated_bytes += (data.len() - pos) as u64;
            return Ok(damage);
        }
        // Data appended at an offset replaces what would have run past it.
        if let Some(&at) = appended.first() {
            if end > at {
                appended.remove(0);
                if at <= pos || at > data.len() {
                    // An offset behind us or past the end: a damaged flags message.
                    continue;
                }
                pos = at;
                continue;
            }
        }
        let body = &data[pos + 3..end];
        match kind {
            b'B' if body.len() >= 40 => {
                // incompat_flags[0] bit 0: data appended at up to three offsets.
                if body[8] & 1 != 0 {
                    appended = (0..3)
                        .map(|k| u64::from_le_bytes(body[16 + 8 * k..24 + 8 * k].try_into().unwrap()) as usize)
                        .filter(|&o| o != 0)
                        .collect();
                }
            }
            b'F' => {
                if let Some((name, def)) = parse_definition(&String::from_utf8_lossy(body)) {
                    defs.insert(name, def);
                }
            }
            b'A' if body.len() > 3 => {
                let multi_id = body[0];
                let id = u16::from_le_bytes([body[1], body[2]]);
                let name = String::from_utf8_lossy(&body[3..]).to_string();
                if let Some(t) = topic(&defs, &name) {
                    subscriptions.insert(id, (t, multi_id));
                }
            }
            b'D' if body.len() >= 2 => {
                let id = u16::from_le_bytes([body[0], body[1]]);
                match subscriptions.get(&id) {
                    Some((topic, multi_id)) if (topic.min_len..=topic.max_len).contains(&(body.len() - 2)) => {
                        each(&Sample { topic, multi_id: *multi_id, payload: &body[2..] })
                    }
                    _ => damage.bad_samples += 1,
                }
            }
            _ => {}
        }
        pos = end;
    }
    damage.truncated_bytes += (data.len() - pos) as u64;
    Ok(damage)
}

/// The topics that carry the drone's pose.
pub const ATTITUDE: &str = "vehicle_attitude";
pub const LOCAL: &str = "vehicle_local_position";
pub const GLOBAL: &str = "vehicle_global_position";
/// The estimator's odometry: its variances claim attitude as well as position.
pub const ODOMETRY: &str = "vehicle_odometry";

/// What a pose topic's sample says: attitude from the quaternion `q` ([w, x, y, z], body FRD
/// to NED) as roll, pitch, yaw of R = Rz·Ry·Rx; local position `x, y, z` (NED, m); global
/// position `lat, lon` (degrees) and `alt` (m). Only instance 0 of a topic: the estimator
/// the vehicle flies on. None for any other sample.
pub fn pose_part(s: &Sample) -> Option<PosePart> {
    if s.multi_id != 0 {
        return None;
    }
    let three = |a: &str, b: &str, c: &str| Some([s.get(a)?, s.get(b)?, s.get(c)?]);
    match s.topic.name.as_str() {
        ATTITUDE => {
            let [w, x] = [s.get("q[0]")?, s.get("q[1]")?];
            let [y, z] = [s.get("q[2]")?, s.get("q[3]")?];
            let q = UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z));
            Some(PosePart::Attitude(euler_from_matrix(q.to_rotation_matrix().matrix())))
        }
        LOCAL => three("x", "y", "z").map(PosePart::Local),
        GLOBAL => three("lat", "lon", "alt").map(PosePart::Fix),
        _ => None,
    }
}

/// What a sample claims of the drone's own uncertainty (σ in m and rad, NaN where nothing is
/// claimed): a local position's `eph` = √(σ_n² + σ_e²) and `epv` = σ_d (m), as PX4's
/// estimator writes them ([`horizontal_claim`]); an odometry's `position_variance` and `orientation_variance`
/// (PX4 1.14 on) or the diagonal of its `pose_covariance` (before). None for any other sample.
pub fn claim_part(s: &Sample) -> Option<PosePart> {
    if s.multi_id != 0 {
        return None;
    }
    match s.topic.name.as_str() {
        LOCAL => Some(PosePart::Claim(horizontal_claim(s.get("eph")?, s.get("epv")?))),
        ODOMETRY => {
            let names: [String; 6] = if s.topic.field("position_variance[0]").is_some() {
                std::array::from_fn(|k| {
                    if k < 3 {
                        format!("position_variance[{k}]")
                    } else {
                        format!("orientation_variance[{}]", k - 3)
                    }
                })
            } else {
                POSE_COVARIANCE_DIAGONAL.map(|i| format!("pose_covariance[{i}]"))
            };
            let sigma = names.map(|n| s.get(&n).filter(|v| v.is_finite() && *v >= 0.0).map_or(f64::NAN, f64::sqrt));
            sigma.iter().any(|v| v.is_finite()).then_some(PosePart::Claim(sigma))
        }
        _ => None,
    }
}

/// The pose parts of a ULog file, by vehicle ms (its µs / 1000), in log order: attitude, and
/// the local position if the log has one (each after what it claims of its uncertainty),
/// else the global position.
pub fn pose_parts(path: &str) -> Result<Vec<(u32, PosePart)>, String> {
    let data = std::fs::read(path).map_err(|e| format!("{path}: {e}"))?;
    let mut parts = Vec::new();
    let mut odometry_claims = false;
    read(&data, |s| {
        let t = (s.timestamp_us() / 1000) as u32;
        if let Some(c) = claim_part(s) {
            odometry_claims |= s.topic.name == ODOMETRY;
            parts.push((t, c, s.topic.name == ODOMETRY));
        }
        if let Some(p) = pose_part(s) {
            parts.push((t, p, false));
        }
    })
    .map_err(|e| format!("{path}: {e}"))?;
    // The odometry's claims, where the log has them, are the estimator's own split of what
    // the local position's eph sums: the local position's then claim nothing.
    let mut parts: Vec<(u32, PosePart)> = parts
        .into_iter()
        .filter(|(_, p, from_odometry)| !(odometry_claims && matches!(p, PosePart::Claim(_)) && !from_odometry))
        .map(|(t, p, _)| (t, p))
        .collect();
    if parts.iter().any(|p| matches!(p.1, PosePart::Local(_))) {
        parts.retain(|p| !matches!(p.1, PosePart::Fix(_)));
    }
    if parts.iter().all(|p| matches!(p.1, PosePart::Claim(_))) {
        return Err(format!("{path}: no {ATTITUDE}, {LOCAL} or {GLOBAL} samples"));
    }
    Ok(parts)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn message(kind: u8, body: &[u8]) -> Vec<u8> {
        let mut m = (body.len() as u16).to_le_bytes().to_vec();
        m.push(kind);
        m.extend_from_slice(body);
        m
    }

    fn header() -> Vec<u8> {
        let mut h = MAGIC.to_vec();
        h.push(1);
        h.extend_from_slice(&0u64.to_le_bytes());
        h
    }

    /// Types with no fields, nested in arrays 16 deep, take no bytes: a log of them is refused
    /// as a damaged format (it was walked for 1000^16 names, so without the bound this test
    /// does not end).
    #[test]
    fn empty_nested_types_are_refused_at_once() {
        let mut defs: HashMap<String, Definition> = HashMap::new();
        defs.insert("t0".into(), vec![]);
        for k in 1..=16 {
            defs.insert(format!("t{k}"), vec![(format!("t{}", k - 1), 1000, "f".into())]);
        }
        assert!(topic(&defs, "t16").is_none());
    }

    /// A nested, padded topic flattens to pyulog's names and offsets, and a sample reads back
    /// the values written at them; a sample of an unknown id and a run of garbage are counted.
    #[test]
    fn nested_arrays_and_padding_flatten_as_pyulog_flattens_them() {
        let mut log = header();
        log.extend(message(b'F', b"pair:float a;uint8_t b;uint8_t[3] _padding0;"));
        log.extend(message(b'F', b"t:uint64_t timestamp;pair[2] p;int16_t[2] k;uint8_t[4] _padding0;"));
        log.extend(message(b'A', b"\x00\x07\x00t"));
        let mut sample = vec![7, 0];
        sample.extend_from_slice(&1234u64.to_le_bytes());
        for (a, b) in [(1.5f32, 9u8), (-2.25, 200)] {
            sample.extend_from_slice(&a.to_le_bytes());
            sample.extend_from_slice(&[b, 0, 0, 0]);
        }
        sample.extend_from_slice(&(-3i16).to_le_bytes());
        sample.extend_from_slice(&(4i16).to_le_bytes());
        log.extend(message(b'D', &sample));
        log.extend([0u8, 0, 0, 0]);
        log.extend(message(b'D', &[9, 0, 1, 2]));
        let mut got = Vec::new();
        let damage = read(&log, |s| {
            let names: Vec<&str> = s.topic.fields.iter().map(|f| f.name.as_str()).collect();
            assert_eq!(
                names,
                [
                    "timestamp",
                    "p[0].a",
                    "p[0].b",
                    "p[0]._padding0[0]",
                    "p[0]._padding0[1]",
                    "p[0]._padding0[2]",
                    "p[1].a",
                    "p[1].b",
                    "p[1]._padding0[0]",
                    "p[1]._padding0[1]",
                    "p[1]._padding0[2]",
                    "k[0]",
                    "k[1]"
                ]
            );
            assert_eq!((s.topic.min_len, s.topic.max_len), (28, 32));
            got.push((
                s.timestamp_us(),
                s.get("p[0].a"),
                s.get("p[1].b"),
                s.get("p[1].a"),
                s.get("k[0]"),
                s.get("k[1]"),
            ));
        })
        .unwrap();
        assert_eq!(got, vec![(1234, Some(1.5), Some(200.0), Some(-2.25), Some(-3.0), Some(4.0))]);
        assert_eq!(damage, Damage { bad_bytes: 4, bad_samples: 1, truncated_bytes: 0 });
    }

    /// Found by `posewatch bench fuzz --target ulog` (seed 20261217): a format with an array
    /// of billions tried to name every element, and aborted for want of 5.8 TB. A layout
    /// longer than a message can carry is now no topic, and its samples are counted.
    #[test]
    fn a_layout_longer_than_a_message_is_no_topic() {
        let mut log = header();
        log.extend(message(b'F', b"big:uint64_t timestamp;float[999999999] v;"));
        log.extend(message(b'F', b"deep:uint64_t timestamp;big[1000] b;"));
        log.extend(message(b'A', b"\x00\x01\x00big"));
        log.extend(message(b'A', b"\x00\x02\x00deep"));
        log.extend(message(b'D', &[1, 0, 0, 0, 0, 0, 0, 0, 0, 0]));
        log.extend(message(b'D', &[2, 0, 0, 0, 0, 0, 0, 0, 0, 0]));
        let mut samples = 0;
        let damage = read(&log, |_| samples += 1).unwrap();
        assert_eq!((samples, damage.bad_samples), (0, 2));
    }

    /// Found in review: a topic whose timestamp is a `uint32_t` ends 4 bytes after it, and
    /// reading 8 there would have run past the sample.
    #[test]
    fn a_narrow_timestamp_is_read_as_its_own_type() {
        let mut log = header();
        log.extend(message(b'F', b"t:uint32_t timestamp;"));
        log.extend(message(b'A', b"\x00\x01\x00t"));
        log.extend(message(b'D', &[1, 0, 0x40, 0x42, 0x0f, 0]));
        let mut got = Vec::new();
        read(&log, |s| got.push(s.timestamp_us())).unwrap();
        assert_eq!(got, [1_000_000]);
    }

    /// A vehicle_odometry of PX4 1.14 claims its variances' square roots, one of PX4 1.13 its
    /// pose covariance's diagonal; a NaN variance claims nothing.
    #[test]
    fn an_odometry_claims_its_variances() {
        let mut log = header();
        log.extend(message(
            b'F',
            b"vehicle_odometry:uint64_t timestamp;float[3] position_variance;float[3] orientation_variance;",
        ));
        log.extend(message(b'F', b"old:uint64_t timestamp;float[21] pose_covariance;"));
        log.extend(message(b'A', b"\x00\x01\x00vehicle_odometry"));
        log.extend(message(b'A', b"\x00\x02\x00old"));
        let mut sample = vec![1, 0];
        sample.extend_from_slice(&5000u64.to_le_bytes());
        for v in [0.01f32, 0.04, 0.09, 1e-4, f32::NAN, 4e-4] {
            sample.extend_from_slice(&v.to_le_bytes());
        }
        log.extend(message(b'D', &sample));
        let mut old = vec![2, 0];
        old.extend_from_slice(&5000u64.to_le_bytes());
        for i in 0..21 {
            let v = match i {
                0 => 0.25f32,
                6 => 0.36,
                11 => 0.49,
                15 => 1e-6,
                18 => 4e-6,
                20 => 9e-6,
                _ => 7.0,
            };
            old.extend_from_slice(&v.to_le_bytes());
        }
        log.extend(message(b'D', &old));
        let mut claims = Vec::new();
        read(&log, |s| {
            // The old layout under its real name: the reader picks it by its fields.
            let topic = Topic { name: ODOMETRY.into(), ..s.topic.clone() };
            claims.push(claim_part(&Sample { topic: &topic, ..*s }));
        })
        .unwrap();
        let close = |got: &Option<PosePart>, want: [f64; 6]| match got {
            Some(PosePart::Claim(c)) => {
                c.iter().zip(want).all(|(a, b)| (a.is_nan() && b.is_nan()) || (a - b).abs() < 1e-6)
            }
            _ => false,
        };
        assert!(close(&claims[0], [0.1, 0.2, 0.3, 0.01, f64::NAN, 0.02]), "{:?}", claims[0]);
        assert!(close(&claims[1], [0.5, 0.6, 0.7, 0.001, 0.002, 0.003]), "{:?}", claims[1]);
    }

    #[test]
    fn a_file_that_is_no_ulog_is_refused_at_byte_0() {
        let e = read(b"GARBAGE GARBAGE GARBAGE", |_| {}).err().unwrap();
        assert!(e.starts_with("byte 0: expected the ULog magic"), "{e}");
    }
}
