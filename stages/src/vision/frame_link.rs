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

/// The frame as it arrives: rows packed.
fn packed(meta: &FrameMeta) -> FrameMeta {
    FrameMeta { stride: meta.width * meta.channels, ..*meta }
}

impl JpegFrames {
    /// Appends the wire form of a frame message to `out`.
    pub fn to_wire(&mut self, payload: &[u8], out: &mut Vec<u8>) -> Result<(), String> {
        let (meta, pixels) = meta_of(payload)?;
        crate::vision::jpeg::encode(meta.width, meta.height, meta.channels, meta.stride, pixels, QUALITY, &mut self.jpeg)?;
        out.extend_from_slice(bytemuck::bytes_of(&packed(&meta)));
        out.extend_from_slice(self.jpeg.as_slice());
        Ok(())
    }

    /// The size of the frame message `wire` decodes to.
    pub fn wire_len(&self, wire: &[u8]) -> Result<usize, String> {
        Ok(meta_of(wire)?.0.message_bytes())
    }

    /// Decodes `wire` into a frame message of [`JpegFrames::wire_len`] bytes.
    pub fn from_wire(&mut self, wire: &[u8], payload: &mut [u8]) -> Result<(), String> {
        let (meta, jpeg) = meta_of(wire)?;
        let flags = if meta.channels == 1 { opencv::imgcodecs::IMREAD_GRAYSCALE } else { opencv::imgcodecs::IMREAD_COLOR };
        // A header over the received bytes, not a copy of them.
        let bytes = Mat::from_slice(jpeg).map_err(|e| e.message)?;
        opencv::imgcodecs::imdecode_to(&bytes, flags, &mut self.decoded).map_err(|e| format!("a frame's JPEG: {}", e.message))?;
        let size = self.decoded.size().map_err(|e| e.message)?;
        if (size.width as u32, size.height as u32, self.decoded.channels() as u32) != (meta.width, meta.height, meta.channels) {
            return Err(format!("a frame's JPEG decodes to {}×{}×{}, where its header says {}×{}×{}", size.width, size.height, self.decoded.channels(), meta.width, meta.height, meta.channels));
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
