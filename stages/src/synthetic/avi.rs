//! An MJPEG AVI made of given JPEG frames, byte for byte, as a USB camera streams them: the
//! video a user records from a webcam, without a second encoder's losses on top of the
//! camera's. OpenCV's own MJPEG writer would encode the frames again (with its own encoder),
//! so the frames a reader decodes would not be the ones the truth was measured on.
//!
//! The layout is the classic AVI 1.0 RIFF (Microsoft's AVI RIFF reference): `hdrl` (`avih`,
//! one `strl` of `strh` and a BITMAPINFOHEADER `strf`), `movi` of `00dc` chunks, then the
//! `idx1` index; sizes and frame counts are patched in when the file is finished. AVI 1.0
//! holds up to 1 GiB, about 8 hours of VGA at quality 75; a longer video is refused.

use std::fs::File;
use std::io::{BufWriter, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

/// The largest file AVI 1.0 readers are sure to take.
const MAX_BYTES: u64 = 1 << 30;

pub struct MjpegAvi {
    out: BufWriter<File>,
    path: PathBuf,
    /// Where the `movi` fourcc is: the index's offsets count from it.
    movi: u64,
    /// (offset from `movi`, size) of every frame.
    index: Vec<(u32, u32)>,
    largest: u32,
    written: u64,
}

/// Byte offsets of the fields patched when the file is finished.
const RIFF_SIZE: u64 = 4;
const AVIH_TOTAL_FRAMES: u64 = 48;
const AVIH_BUFFER: u64 = 60;
const STRH_LENGTH: u64 = 140;
const STRH_BUFFER: u64 = 144;
const MOVI_SIZE: u64 = 216;

impl MjpegAvi {
    pub fn create(path: &Path, width: u32, height: u32, fps: f64) -> Result<MjpegAvi, String> {
        let io = |e: std::io::Error| format!("{}: {e}", path.display());
        if !(fps.is_finite() && fps > 0.0) {
            return Err(format!("{}: frame rate {fps}: expected a positive number", path.display()));
        }
        let mut h = Vec::with_capacity(224);
        let (scale, rate) = (1000u32, (fps * 1000.0).round() as u32);
        h.extend_from_slice(b"RIFF\0\0\0\0AVI LIST");
        h.extend_from_slice(&(4 + 64 + 12 + 64 + 48u32).to_le_bytes());
        h.extend_from_slice(b"hdrlavih");
        // avih: µs a frame, max bytes/s, padding, flags (has an index), frames, initial
        // frames, streams, buffer, width, height, 4 reserved.
        for v in [56, (1e6 / fps).round() as u32, 0, 0, 0x10, 0, 0, 1, 0, width, height, 0, 0, 0, 0] {
            h.extend_from_slice(&u32::to_le_bytes(v));
        }
        h.extend_from_slice(b"LIST");
        h.extend_from_slice(&(4 + 64 + 48u32).to_le_bytes());
        h.extend_from_slice(b"strlstrh");
        h.extend_from_slice(&56u32.to_le_bytes());
        h.extend_from_slice(b"vidsMJPG");
        // strh: flags, priority and language (two u16 as one 0), initial frames, scale, rate,
        // start, length, buffer, quality (−1: default), sample size (0: varies).
        for v in [0, 0, 0, scale, rate, 0, 0, 0, u32::MAX, 0] {
            h.extend_from_slice(&u32::to_le_bytes(v));
        }
        for v in [0u16, 0, width as u16, height as u16] {
            h.extend_from_slice(&v.to_le_bytes());
        }
        h.extend_from_slice(b"strf");
        h.extend_from_slice(&40u32.to_le_bytes());
        // BITMAPINFOHEADER: size, width, height, planes 1 and 24 bits (u16 each), MJPG, image
        // size, and four zeros.
        for v in [40, width, height, 1 | (24 << 16)] {
            h.extend_from_slice(&u32::to_le_bytes(v));
        }
        h.extend_from_slice(b"MJPG");
        for v in [width * height * 3, 0, 0, 0, 0] {
            h.extend_from_slice(&u32::to_le_bytes(v));
        }
        h.extend_from_slice(b"LIST\0\0\0\0movi");
        debug_assert_eq!(h.len(), 224);
        let mut out = BufWriter::new(File::create(path).map_err(io)?);
        out.write_all(&h).map_err(io)?;
        Ok(MjpegAvi {
            out,
            path: path.to_path_buf(),
            movi: MOVI_SIZE + 4,
            index: Vec::new(),
            largest: 0,
            written: h.len() as u64,
        })
    }

    /// Appends one frame, a whole JPEG file's bytes.
    pub fn write(&mut self, jpeg: &[u8]) -> Result<(), String> {
        let pad = jpeg.len() % 2;
        let grows = 8 + jpeg.len() as u64 + pad as u64 + 16;
        if self.written + grows + 8 > MAX_BYTES {
            return Err(format!(
                "{}: frame {} would take the video past AVI 1.0's 1 GiB: make it shorter",
                self.path.display(),
                self.index.len()
            ));
        }
        let size = jpeg.len() as u32;
        self.index.push(((self.written - self.movi) as u32, size));
        self.largest = self.largest.max(size);
        let io = |e: std::io::Error| format!("{}: {e}", self.path.display());
        self.out
            .write_all(b"00dc")
            .and_then(|_| self.out.write_all(&size.to_le_bytes()))
            .and_then(|_| self.out.write_all(jpeg))
            .map_err(io)?;
        if pad == 1 {
            self.out.write_all(&[0]).map_err(io)?;
        }
        self.written += 8 + jpeg.len() as u64 + pad as u64;
        Ok(())
    }

    /// Writes the index and the sizes and counts the header left open.
    pub fn finish(mut self) -> Result<(), String> {
        let io = |e: std::io::Error| format!("{}: {e}", self.path.display());
        let movi_size = (self.written - self.movi) as u32;
        self.out
            .write_all(b"idx1")
            .and_then(|_| self.out.write_all(&(16 * self.index.len() as u32).to_le_bytes()))
            .map_err(io)?;
        for &(offset, size) in &self.index {
            for v in [u32::from_le_bytes(*b"00dc"), 0x10, offset, size] {
                self.out.write_all(&v.to_le_bytes()).map_err(io)?;
            }
        }
        let total = self.written + 8 + 16 * self.index.len() as u64;
        let frames = self.index.len() as u32;
        for (at, v) in [
            (RIFF_SIZE, total as u32 - 8),
            (AVIH_TOTAL_FRAMES, frames),
            (AVIH_BUFFER, self.largest),
            (STRH_LENGTH, frames),
            (STRH_BUFFER, self.largest),
            (MOVI_SIZE, movi_size),
        ] {
            self.out.seek(SeekFrom::Start(at)).and_then(|_| self.out.write_all(&v.to_le_bytes())).map_err(io)?;
        }
        self.out.flush().map_err(io)
    }
}

#[cfg(test)]
mod tests {
    //! The AVI read back by OpenCV's FFmpeg reader, a demuxer and decoder that share nothing
    //! with the writer: every frame is there, in order, and decodes to its JPEG's pixels
    //! within 1 grey level (FFmpeg's IDCT and its YUV → BGR step round differently from
    //! libjpeg's), where the neighbouring frame is ≥ 5 levels off.
    use super::*;
    use opencv::core::{Mat, Vector, CV_8UC1};
    use opencv::prelude::*;
    use opencv::{imgcodecs, videoio};

    #[test]
    fn an_mjpeg_avi_reads_back_frame_for_frame() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("v.avi");
        let (w, h) = (64, 48);
        let mut avi = MjpegAvi::create(&path, w, h, 30.0).unwrap();
        let mut jpegs = Vec::new();
        for f in 0..7u32 {
            let px: Vec<u8> = (0..w * h).map(|p| ((p % w) * 3 + (p / w) * f * 5) as u8).collect();
            let img = Mat::new_rows_cols_with_data(h as i32, w as i32, &px).unwrap().try_clone().unwrap();
            let mut jpeg = Vector::<u8>::new();
            imgcodecs::imencode(
                ".jpg",
                &img,
                &mut jpeg,
                &Vector::from_slice(&[imgcodecs::IMWRITE_JPEG_QUALITY, 40 + 7 * f as i32]),
            )
            .unwrap();
            avi.write(jpeg.as_slice()).unwrap();
            jpegs.push(jpeg);
        }
        avi.finish().unwrap();
        let mut cap = videoio::VideoCapture::from_file(path.to_str().unwrap(), videoio::CAP_FFMPEG).unwrap();
        assert!(cap.is_opened().unwrap());
        assert_eq!(cap.get(videoio::CAP_PROP_FRAME_COUNT).unwrap(), 7.0);
        assert!((cap.get(videoio::CAP_PROP_FPS).unwrap() - 30.0).abs() < 1e-6);
        let mut frame = Mat::default();
        let decoded: Vec<Vec<u8>> = jpegs
            .iter()
            .map(|j| imgcodecs::imdecode(j, imgcodecs::IMREAD_GRAYSCALE).unwrap().data_bytes().unwrap().to_vec())
            .collect();
        let apart = |a: &[u8], b: &[u8]| a.iter().zip(b).map(|(x, y)| x.abs_diff(*y)).max().unwrap();
        for f in 0..jpegs.len() {
            assert!(cap.read(&mut frame).unwrap(), "frame {f} is missing");
            let mut grey = Mat::default();
            opencv::imgproc::cvt_color(&frame, &mut grey, opencv::imgproc::COLOR_BGR2GRAY, 0).unwrap();
            assert_eq!(grey.typ(), CV_8UC1);
            let got = grey.data_bytes().unwrap();
            assert!(apart(got, &decoded[f]) <= 1, "frame {f}: {} grey levels from its JPEG", apart(got, &decoded[f]));
            if f > 0 {
                assert!(apart(got, &decoded[f - 1]) >= 5, "frame {f} is frame {}", f - 1);
            }
        }
        assert!(!cap.read(&mut frame).unwrap(), "a frame past the end");
    }
}
