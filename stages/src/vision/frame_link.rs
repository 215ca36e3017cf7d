//! How a frame crosses to another host: its [`FrameMeta`], then its pixels as JPEG
//! (quality 85), a few tens of kB for a VGA frame that is 300 kB as it is. The other host
//! gets a frame of the same size and channels; its rows are packed (stride = width ×
//! channels). `messages` makes this the frame's codec for the engine's links.

use opencv::core::{Mat, MatTraitConst, MatTraitConstManual, Vector};

use crate::messages::FrameMeta;

const QUALITY: i32 = 85;

#[derive(Default)]
pub struct JpegFrames {
    jpeg: Vector<u8>,
    decoded: Mat,
}

fn meta_of(bytes: &[u8]) -> Result<(FrameMeta, &[u8]), String> {
    let n = std::mem::size_of::<FrameMeta>();
    if bytes.len() < n {
        return Err(format!("a frame of {} bytes: shorter than its {n}-byte header", bytes.len()));
    }
    Ok((bytemuck::pod_read_unaligned(&bytes[..n]), &bytes[n..]))
}

/// The largest frame a link takes, pixels a side: beyond any camera posewatch runs, and small
/// enough that a header's sizes cannot overflow or ask for gigabytes.
const MAX_SIDE: u32 = 8192;

/// A header from another host, as a sender of this codec writes one: a frame of sensible
/// size, grey or BGR, its rows packed. Anything else is refused by what it says, never a
/// panic on a length that does not fit.
fn checked(meta: FrameMeta) -> Result<FrameMeta, String> {
    if meta.width == 0
        || meta.height == 0
        || meta.width > MAX_SIDE
        || meta.height > MAX_SIDE
        || !matches!(meta.channels, 1 | 3)
    {
        return Err(format!(
            "a frame's header says {}×{}×{}: expected 1 to {MAX_SIDE} pixels a side and 1 or 3 channels",
            meta.width, meta.height, meta.channels
        ));
    }
    if meta.stride != meta.width * meta.channels {
        return Err(format!("a frame's header says rows of {} bytes for {}×{} pixels: a frame across a link has its rows packed ({} bytes)", meta.stride, meta.width, meta.channels, meta.width * meta.channels));
    }
    Ok(meta)
}

/// A JPEG's width and height from its frame header (SOFn), walking the segments before it.
fn jpeg_size(bytes: &[u8]) -> Option<(u32, u32)> {
    if bytes.get(..2)? != [0xFF, 0xD8] {
        return None;
    }
    let mut at = 2;
    loop {
        let (marker, len) =
            (*bytes.get(at + 1)?, u16::from_be_bytes([*bytes.get(at + 2)?, *bytes.get(at + 3)?]) as usize);
        if *bytes.get(at)? != 0xFF || len < 2 {
            return None;
        }
        // SOF0–SOF15, but for DHT (C4), JPG (C8) and DAC (CC), which share the range.
        if (0xC0..=0xCF).contains(&marker) && !matches!(marker, 0xC4 | 0xC8 | 0xCC) {
            let h = u16::from_be_bytes([*bytes.get(at + 5)?, *bytes.get(at + 6)?]) as u32;
            let w = u16::from_be_bytes([*bytes.get(at + 7)?, *bytes.get(at + 8)?]) as u32;
            return Some((w, h));
        }
        at += 2 + len;
    }
}

/// The frame as it arrives: rows packed.
fn packed(meta: &FrameMeta) -> FrameMeta {
    FrameMeta { stride: meta.width * meta.channels, ..*meta }
}

impl JpegFrames {
    /// Appends the wire form of a frame message to `out`.
    pub fn to_wire(&mut self, payload: &[u8], out: &mut Vec<u8>) -> Result<(), String> {
        let (meta, pixels) = meta_of(payload)?;
        crate::vision::jpeg::encode(
            meta.width,
            meta.height,
            meta.channels,
            meta.stride,
            pixels,
            QUALITY,
            &mut self.jpeg,
        )?;
        out.extend_from_slice(bytemuck::bytes_of(&packed(&meta)));
        out.extend_from_slice(self.jpeg.as_slice());
        Ok(())
    }

    /// The size of the frame message `wire` decodes to.
    pub fn wire_len(&self, wire: &[u8]) -> Result<usize, String> {
        Ok(checked(meta_of(wire)?.0)?.message_bytes())
    }

    /// Decodes `wire` into a frame message of [`JpegFrames::wire_len`] bytes.
    pub fn from_wire(&mut self, wire: &[u8], payload: &mut [u8]) -> Result<(), String> {
        let (meta, jpeg) = meta_of(wire)?;
        let meta = checked(meta)?;
        // Its size is read before OpenCV decodes it: a JPEG can claim 65535×65535 pixels,
        // and imdecode would make room for them first.
        match jpeg_size(jpeg) {
            Some(size) if size == (meta.width, meta.height) => {}
            Some((w, h)) => {
                return Err(format!("a frame's JPEG is {w}×{h}, where its header says {}×{}", meta.width, meta.height))
            }
            None => return Err("a frame's JPEG has no frame header (SOF) where one belongs".into()),
        }
        let flags =
            if meta.channels == 1 { opencv::imgcodecs::IMREAD_GRAYSCALE } else { opencv::imgcodecs::IMREAD_COLOR };
        // A header over the received bytes, not a copy of them.
        let bytes = Mat::from_slice(jpeg).map_err(|e| e.message)?;
        opencv::imgcodecs::imdecode_to(&bytes, flags, &mut self.decoded)
            .map_err(|e| format!("a frame's JPEG: {}", e.message))?;
        let size = self.decoded.size().map_err(|e| e.message)?;
        if (size.width as u32, size.height as u32, self.decoded.channels() as u32)
            != (meta.width, meta.height, meta.channels)
        {
            return Err(format!(
                "a frame's JPEG decodes to {}×{}×{}, where its header says {}×{}×{}",
                size.width,
                size.height,
                self.decoded.channels(),
                meta.width,
                meta.height,
                meta.channels
            ));
        }
        let n = std::mem::size_of::<FrameMeta>();
        if payload.len() != meta.message_bytes() {
            return Err(format!("a frame of {} bytes into room for {}", meta.message_bytes(), payload.len()));
        }
        payload[..n].copy_from_slice(bytemuck::bytes_of(&meta));
        payload[n..].copy_from_slice(self.decoded.data_bytes().map_err(|e| e.message)?);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(w: u32, h: u32) -> Vec<u8> {
        let meta = FrameMeta { tag: bytemuck::Zeroable::zeroed(), width: w, height: h, channels: 1, stride: w };
        let mut bytes = bytemuck::bytes_of(&meta).to_vec();
        bytes.extend((0..w * h).map(|i| (i % 251) as u8));
        bytes
    }

    /// A header another host could send: rows not packed, a side of 100 000 pixels, five
    /// channels. Each is an error that says so; none panics (a stride unlike the width's
    /// once did, on the copy into the message).
    #[test]
    fn a_header_that_does_not_fit_its_pixels_is_refused() {
        let mut codec = JpegFrames::default();
        let mut wire = Vec::new();
        codec.to_wire(&frame(64, 48), &mut wire).unwrap();
        let mut back = vec![0u8; codec.wire_len(&wire).unwrap()];
        codec.from_wire(&wire, &mut back).unwrap();
        assert_eq!(back.len(), std::mem::size_of::<FrameMeta>() + 64 * 48);
        let n = std::mem::size_of::<FrameMeta>();
        for (field, value, says) in
            [("stride", 80u32, "packed"), ("width", 100_000, "pixels a side"), ("channels", 5, "1 or 3 channels")]
        {
            let mut meta: FrameMeta = bytemuck::pod_read_unaligned(&wire[..n]);
            match field {
                "stride" => meta.stride = value,
                "width" => meta.width = value,
                _ => meta.channels = value,
            }
            let mut bad = bytemuck::bytes_of(&meta).to_vec();
            bad.extend_from_slice(&wire[n..]);
            let e = codec.wire_len(&bad).unwrap_err();
            assert!(e.contains(says), "{field}: {e}");
            let e = codec.from_wire(&bad, &mut back).unwrap_err();
            assert!(e.contains(says), "{field}: {e}");
        }
    }
}
