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
        while (self.buf.len() - HEADER.len()) % n != 0 {
            self.buf.push(0);
        }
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

#[cfg(test)]
mod tests {
    use super::*;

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
