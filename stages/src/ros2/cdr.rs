//! The CDR encoding ROS 2 puts on the wire and in its bags (OMG XCDR1, little endian): a
//! 4-byte encapsulation header, then each field at an offset (counted from after that
//! header) that is a multiple of its own size; a string is its length with the NUL, its
//! bytes and the NUL; a fixed array is its elements, with no length.

pub struct Cdr {
    buf: Vec<u8>,
}

/// CDR_LE: representation 0x0001, options 0.
const HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

impl Default for Cdr {
    fn default() -> Self {
        Cdr { buf: HEADER.to_vec() }
    }
}

impl Cdr {
    fn align(&mut self, n: usize) {
        while !(self.buf.len() - HEADER.len()).is_multiple_of(n) {
            self.buf.push(0);
        }
    }

    pub fn u8(&mut self, v: u8) -> &mut Self {
        self.buf.push(v);
        self
    }

    pub fn i32(&mut self, v: i32) -> &mut Self {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }

    pub fn u32(&mut self, v: u32) -> &mut Self {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }

    pub fn f64(&mut self, v: f64) -> &mut Self {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }

    pub fn f64s(&mut self, v: &[f64]) -> &mut Self {
        v.iter().for_each(|x| {
            self.f64(*x);
        });
        self
    }

    pub fn string(&mut self, s: &str) -> &mut Self {
        self.u32(s.len() as u32 + 1);
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
        self
    }

    /// A `uint8[]` sequence: its length, then its bytes.
    pub fn bytes(&mut self, b: &[u8]) -> &mut Self {
        self.u32(b.len() as u32);
        self.buf.extend_from_slice(b);
        self
    }

    /// Empties the buffer for the next message, keeping its memory.
    pub fn reset(&mut self) {
        self.buf.truncate(HEADER.len());
    }

    pub fn as_bytes(&self) -> &[u8] {
        &self.buf
    }
}

/// Reads what [`Cdr`] writes, field by field, at the same offsets; a field cut short is an
/// error that says at which byte.
pub struct Reader<'a> {
    buf: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    pub fn new(buf: &'a [u8]) -> Result<Self, String> {
        match buf.get(..HEADER.len()) {
            Some(h) if h == HEADER => Ok(Reader { buf, at: HEADER.len() }),
            Some(h) => Err(format!("CDR encapsulation {h:02x?}: expected little-endian CDR {HEADER:02x?}")),
            None => Err(format!("a CDR message of {} bytes, shorter than its header", buf.len())),
        }
    }

    fn take(&mut self, align: usize, n: usize) -> Result<&'a [u8], String> {
        let start = HEADER.len() + (self.at - HEADER.len()).div_ceil(align) * align;
        let end = start
            .checked_add(n)
            .filter(|&e| e <= self.buf.len())
            .ok_or_else(|| format!("CDR: {n} bytes wanted at byte {start} of {}", self.buf.len()))?;
        self.at = end;
        Ok(&self.buf[start..end])
    }

    pub fn u8(&mut self) -> Result<u8, String> {
        Ok(self.take(1, 1)?[0])
    }

    pub fn f64(&mut self) -> Result<f64, String> {
        Ok(f64::from_le_bytes(self.take(8, 8)?.try_into().expect("8 bytes")))
    }

    pub fn f64s<const N: usize>(&mut self) -> Result<[f64; N], String> {
        let mut v = [0.0; N];
        for x in &mut v {
            *x = self.f64()?;
        }
        Ok(v)
    }

    pub fn i32(&mut self) -> Result<i32, String> {
        Ok(i32::from_le_bytes(self.take(4, 4)?.try_into().expect("4 bytes")))
    }

    pub fn u32(&mut self) -> Result<u32, String> {
        Ok(u32::from_le_bytes(self.take(4, 4)?.try_into().expect("4 bytes")))
    }

    pub fn string(&mut self) -> Result<&'a str, String> {
        let at = self.at;
        let n = self.u32()? as usize;
        let bytes = self.take(1, n)?;
        match bytes.split_last() {
            Some((0, text)) => std::str::from_utf8(text).map_err(|e| format!("CDR: the string at byte {at}: {e}")),
            _ => Err(format!("CDR: the string at byte {at} does not end in NUL")),
        }
    }

    pub fn bytes(&mut self) -> Result<&'a [u8], String> {
        let n = self.u32()? as usize;
        self.take(1, n)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// What the writer writes, the reader reads back, alignment and all; cut anywhere, it errs.
    #[test]
    fn the_reader_reads_what_the_writer_wrote() {
        let mut c = Cdr::default();
        c.i32(-7).u32(9).string("camera").string("jpeg").bytes(&[1, 2, 3]);
        let mut r = Reader::new(c.as_bytes()).unwrap();
        assert_eq!((r.i32().unwrap(), r.u32().unwrap()), (-7, 9));
        assert_eq!(
            (r.string().unwrap(), r.string().unwrap(), r.bytes().unwrap()),
            ("camera", "jpeg", &[1u8, 2, 3][..])
        );
        for cut in 0..c.as_bytes().len() {
            let mut r = match Reader::new(&c.as_bytes()[..cut]) {
                Ok(r) => r,
                Err(_) => continue,
            };
            let whole =
                r.i32().and_then(|_| r.u32()).and_then(|_| r.string()).and_then(|_| r.string()).and_then(|_| r.bytes());
            assert!(whole.is_err(), "cut at {cut}");
        }
    }

    /// A header (time, frame id "map") then a float64: the string's 4 bytes of text and NUL
    /// leave the offset at 16, already a multiple of 8; with "mp" it is 15 and takes a pad
    /// byte. Laid out by hand from the XCDR1 rules.
    #[test]
    fn fields_align_to_their_size_after_the_encapsulation_header() {
        let mut c = Cdr::default();
        c.i32(7).u32(9).string("map").f64(1.5);
        let mut want = vec![0, 1, 0, 0, 7, 0, 0, 0, 9, 0, 0, 0, 4, 0, 0, 0, b'm', b'a', b'p', 0];
        want.extend_from_slice(&1.5f64.to_le_bytes());
        assert_eq!(c.as_bytes(), want);
        c.reset();
        c.i32(7).u32(9).string("mp").f64(1.5);
        let mut want = vec![0, 1, 0, 0, 7, 0, 0, 0, 9, 0, 0, 0, 3, 0, 0, 0, b'm', b'p', 0, 0];
        want.extend_from_slice(&1.5f64.to_le_bytes());
        assert_eq!(c.as_bytes(), want);
    }
}
