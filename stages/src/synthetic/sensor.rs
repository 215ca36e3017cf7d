//! What a camera's sensor and its encoder make of the light the renderer traced: the lens's
//! fall-off and defocus, the sensor's shot and read noise, 8-bit quantisation, and the JPEG
//! that a USB camera sends (MJPEG is a JPEG a frame). In that order, as in a camera:
//!
//! light → vignetting → defocus (a disc) → blur (a Gaussian) → shot noise → read noise →
//! quantisation → JPEG.
//!
//! The levels are what auto exposure made of the scene: the renderer's grey levels stand. The
//! gain is how much amplification that took, and so how noisy it is: a level v holds
//! v·[`ELECTRONS_PER_LEVEL`]/gain photo-electrons, whose Poisson count has a σ of
//! √(v·gain/[`ELECTRONS_PER_LEVEL`]) levels.

use opencv::core::{Mat, Size, Vector, CV_32FC1, CV_8UC1};
use opencv::imgproc;
use opencv::prelude::*;

use crate::synthetic::look::{check_quality, Look};

/// Photo-electrons per grey level at a gain of 1: 255 levels hold about 6,100 electrons, a
/// small webcam pixel's (1.4–3 µm) full well.
pub const ELECTRONS_PER_LEVEL: f32 = 24.0;

/// A look's sensor settings, checked: each is refused with the range it must lie in, and the
/// name a config gives it.
pub fn check(look: &Look) -> Result<(), (&'static str, String)> {
    let ranges: [(&str, f64, f64, f64, &str); 5] = [
        ("blur", look.blur_px, 0.0, 20.0, "a σ of 0 to 20 pixels"),
        ("noise", look.noise as f64, 0.0, 100.0, "a σ of 0 to 100 grey levels"),
        ("gain", look.gain, 0.0, 64.0, "0 (no shot noise) to 64"),
        ("vignetting", look.vignetting, 0.0, 0.9, "a fall-off of 0 to 0.9 at the corners"),
        ("defocus", look.defocus_px, 0.0, 20.0, "a disc of 0 to 20 pixels' radius"),
    ];
    for (name, v, lo, hi, what) in ranges {
        if !(v.is_finite() && (lo..=hi).contains(&v)) {
            return Err((name, format!("{name} {v}: expected {what}")));
        }
    }
    check_quality(look.jpeg_quality as i64)
}

pub struct Sensor {
    width: usize,
    blur_px: f64,
    /// The defocus disc, normalised, or None for a lens in focus.
    disc: Option<Mat>,
    /// Each pixel's share of the light the lens lets through, or None for none lost.
    vignette: Option<Vec<f32>>,
    gain: f32,
    noise: f32,
    seed: u64,
    jpeg_quality: i32,
    /// Working frames, reused frame to frame: float light, and the 8-bit frame.
    light: [Mat; 2],
    levels: Mat,
    jpeg: Vector<u8>,
}

impl Sensor {
    pub fn new(look: &Look, width: u32, height: u32) -> Result<Sensor, String> {
        check(look).map_err(|(_, e)| e)?;
        let (w, h) = (width as i32, height as i32);
        let zeros = |kind| Mat::zeros(h, w, kind).and_then(|m| m.to_mat()).map_err(|e| e.message);
        Ok(Sensor {
            width: width as usize,
            blur_px: look.blur_px,
            disc: if look.defocus_px > 0.0 { Some(disc(look.defocus_px)?) } else { None },
            vignette: (look.vignetting > 0.0)
                .then(|| vignette(look.vignetting as f32, width as usize, height as usize)),
            gain: look.gain as f32,
            noise: look.noise,
            seed: look.seed,
            jpeg_quality: look.jpeg_quality as i32,
            light: [zeros(CV_32FC1)?, zeros(CV_32FC1)?],
            levels: zeros(CV_8UC1)?,
            jpeg: Vector::new(),
        })
    }

    /// Frame `index`'s light (grey levels, f32, `light` overwritten) as the camera delivers it,
    /// into `bgr` (three equal channels). Noise is seeded by the look's seed and `index`.
    pub fn expose(&mut self, light: &mut Mat, index: u64, bgr: &mut [u8]) -> Result<(), String> {
        let cv = |what: &'static str| move |e: opencv::Error| format!("{what}: {}", e.message);
        if let Some(v) = &self.vignette {
            for (p, f) in light.data_typed_mut::<f32>().map_err(|e| e.message)?.iter_mut().zip(v) {
                *p *= f;
            }
        }
        // Defocus then blur, each from `light` into a spare and swapped back, so `light` ends
        // with the result whatever ran.
        if let Some(k) = &self.disc {
            imgproc::filter_2d(
                light,
                &mut self.light[0],
                -1,
                k,
                opencv::core::Point::new(-1, -1),
                0.0,
                opencv::core::BORDER_REFLECT,
            )
            .map_err(cv("defocus"))?;
            std::mem::swap(light, &mut self.light[0]);
        }
        if self.blur_px > 0.0 {
            imgproc::gaussian_blur(
                light,
                &mut self.light[1],
                Size::new(0, 0),
                self.blur_px,
                self.blur_px,
                opencv::core::BORDER_REFLECT,
            )
            .map_err(cv("blur"))?;
            std::mem::swap(light, &mut self.light[1]);
        }
        let seed = self.seed.wrapping_mul(0x2545_F491_4F6C_DD1D) ^ index;
        let levels: &mut [u8] = self.levels.data_typed_mut().map_err(|e| e.message)?;
        for (p, (out, v)) in levels.iter_mut().zip(light.data_typed::<f32>().map_err(|e| e.message)?).enumerate() {
            let mut v = *v;
            if self.gain > 0.0 {
                // Poisson as a Gaussian: at ≥ 24/gain electrons a level the two agree closely.
                v += (v.max(0.0) * self.gain / ELECTRONS_PER_LEVEL).sqrt() * gaussian(seed ^ 0x5107, p as u64);
            }
            if self.noise > 0.0 {
                v += self.noise * gaussian(seed, p as u64);
            }
            *out = v.round().clamp(0.0, 255.0) as u8;
        }
        if self.jpeg_quality > 0 {
            let params = Vector::<i32>::from_slice(&[opencv::imgcodecs::IMWRITE_JPEG_QUALITY, self.jpeg_quality]);
            opencv::imgcodecs::imencode(".jpg", &self.levels, &mut self.jpeg, &params).map_err(cv("JPEG encoding"))?;
            opencv::imgcodecs::imdecode_to(&self.jpeg, opencv::imgcodecs::IMREAD_GRAYSCALE, &mut self.levels)
                .map_err(cv("JPEG decoding"))?;
        }
        let levels: &[u8] = self.levels.data_typed().map_err(|e| e.message)?;
        debug_assert_eq!(levels.len() * 3, bgr.len(), "a frame of {} pixels a row", self.width);
        for (px, &b) in bgr.chunks_exact_mut(3).zip(levels) {
            px.copy_from_slice(&[b, b, b]);
        }
        Ok(())
    }

    /// The last frame as the camera sent it, a JPEG, when the look compresses.
    pub fn jpeg(&self) -> Option<&[u8]> {
        (self.jpeg_quality > 0).then(|| self.jpeg.as_slice())
    }
}

/// A lens out of focus spreads a point into a disc of the circle of confusion: a pillbox of
/// `radius` pixels, its rim pixels weighted by the share of them inside (8×8 samples).
fn disc(radius: f64) -> Result<Mat, String> {
    let half = radius.ceil() as i32;
    let n = 2 * half + 1;
    let mut k = vec![0f32; (n * n) as usize];
    for (i, w) in k.iter_mut().enumerate() {
        let (x, y) = ((i as i32 % n - half) as f64, (i as i32 / n - half) as f64);
        let inside = (0..64).filter(|s| {
            let (dx, dy) = ((s % 8) as f64 + 0.5, (s / 8) as f64 + 0.5);
            (x - 0.5 + dx / 8.0).powi(2) + (y - 0.5 + dy / 8.0).powi(2) <= radius * radius
        });
        *w = inside.count() as f32;
    }
    let sum: f32 = k.iter().sum();
    k.iter_mut().for_each(|w| *w /= sum);
    Mat::new_rows_cols_with_data(n, n, &k).and_then(|m| m.try_clone()).map_err(|e| e.message)
}

/// cos⁴-like fall-off, as a lens's: 1 at the centre, 1 − `corner` at the image's corners,
/// quadratic in the distance from the centre between.
fn vignette(corner: f32, w: usize, h: usize) -> Vec<f32> {
    let (cx, cy) = ((w as f32 - 1.0) / 2.0, (h as f32 - 1.0) / 2.0);
    let r2 = cx * cx + cy * cy;
    (0..w * h).map(|p| 1.0 - corner * (((p % w) as f32 - cx).powi(2) + ((p / w) as f32 - cy).powi(2)) / r2).collect()
}

/// A deterministic, roughly standard-normal number for (seed, index): the sum of four uniform
/// hashes, centred and scaled (Irwin–Hall), cheap enough for every pixel.
fn gaussian(seed: u64, index: u64) -> f32 {
    let mut h = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ index.wrapping_mul(0xC2B2_AE3D_27D4_EB4F);
    let mut sum = 0.0f32;
    for _ in 0..4 {
        h ^= h >> 33;
        h = h.wrapping_mul(0xFF51_AFD7_ED55_8CCD);
        h ^= h >> 29;
        sum += (h >> 40) as f32 / (1u64 << 24) as f32;
    }
    (sum - 2.0) * (3.0f32).sqrt()
}

#[cfg(test)]
mod tests {
    //! The sensor against what is known of its parts without it: a Poisson count's variance is
    //! its mean, a uniform quantiser adds 1/12 level², a disc's blur of a step spreads its
    //! gradient with a variance of R²/4 (the disc's projection on an axis is a semicircle), and
    //! a JPEG's pixels are what libjpeg decodes of it.
    use super::*;

    const W: usize = 320;
    const H: usize = 240;

    /// The sensor's frame of a light field `f(x, y)`, as grey levels.
    fn expose(look: &Look, f: impl Fn(usize, usize) -> f32) -> (Vec<u8>, Sensor) {
        let mut s = Sensor::new(look, W as u32, H as u32).unwrap();
        let px: Vec<f32> = (0..W * H).map(|p| f(p % W, p / W)).collect();
        let mut light = Mat::new_rows_cols_with_data(H as i32, W as i32, &px).unwrap().try_clone().unwrap();
        let mut bgr = vec![0u8; W * H * 3];
        s.expose(&mut light, 3, &mut bgr).unwrap();
        (bgr.chunks_exact(3).map(|p| p[0]).collect(), s)
    }

    fn mean_var(v: &[u8]) -> (f64, f64) {
        let n = v.len() as f64;
        let m = v.iter().map(|&x| x as f64).sum::<f64>() / n;
        (m, v.iter().map(|&x| (x as f64 - m).powi(2)).sum::<f64>() / n)
    }

    /// Shot noise grows with the level and the gain as a Poisson count's, and read noise adds
    /// to it in quadrature. 76,800 pixels estimate a variance to ±0.5 % (1σ); within 4 %.
    #[test]
    fn shot_noise_is_a_photon_count_and_read_noise_adds_to_it() {
        for (level, gain, read) in [(40.0f32, 4.0, 0.0f32), (200.0, 4.0, 0.0), (120.0, 16.0, 0.0), (120.0, 2.0, 3.0)] {
            let look = Look { noise: read, gain, ..Look::default() };
            let (v, _) = expose(&look, |_, _| level);
            let (m, var) = mean_var(&v);
            let want = level as f64 * gain / ELECTRONS_PER_LEVEL as f64 + (read as f64).powi(2) + 1.0 / 12.0;
            assert!((m - level as f64).abs() < 0.05, "level {level}: mean {m:.3}");
            assert!(
                (var / want - 1.0).abs() < 0.04,
                "level {level}, gain {gain}, read {read}: variance {var:.3}, want {want:.3}"
            );
        }
    }

    /// Vignetting darkens the corners by its fall-off and leaves the centre.
    #[test]
    fn vignetting_darkens_the_corners_by_its_fall_off() {
        let look = Look { noise: 0.0, vignetting: 0.35, ..Look::default() };
        let (v, _) = expose(&look, |_, _| 200.0);
        assert_eq!(v[(H / 2) * W + W / 2], 200);
        for p in [0, W - 1, (H - 1) * W, H * W - 1] {
            assert_eq!(v[p], 130, "corner {p}: 200 × (1 − 0.35) is 130");
        }
    }

    /// A disc of radius R spreads a vertical pixel step's gradient over the columns as its
    /// area falls in them: column x holds (F(x + ½) − F(x − ½))/πR² of it, with
    /// F(a) = a√(R² − a²) + R²·asin(a/R) + πR²/2 the disc's area left of a. The gradient's variance against that
    /// sum, within 1.5 % over R = 1.5…4 (the kernel samples its rim 8×8 a pixel, 0.6 % off at
    /// most, and the levels round to integers).
    #[test]
    fn defocus_spreads_an_edge_over_its_disc() {
        for radius in [1.5f64, 2.5, 4.0] {
            let look = Look { noise: 0.0, defocus_px: radius, ..Look::default() };
            let (v, _) = expose(&look, |x, _| if x < W / 2 { 30.0 } else { 230.0 });
            let row = &v[(H / 2) * W..(H / 2 + 1) * W];
            let (mut w, mut m1, mut m2) = (0.0, 0.0, 0.0);
            for x in W / 2 - 12..W / 2 + 12 {
                let g = row[x + 1] as f64 - row[x] as f64;
                (w, m1, m2) = (w + g, m1 + g * x as f64, m2 + g * (x as f64).powi(2));
            }
            let var = m2 / w - (m1 / w).powi(2);
            let area_left = |a: f64| {
                let a = a.clamp(-radius, radius);
                a * (radius * radius - a * a).sqrt()
                    + radius * radius * (a / radius).asin()
                    + std::f64::consts::PI * radius * radius / 2.0
            };
            let reach = radius.ceil() as i32 + 1;
            let want = (-reach..=reach)
                .map(|x| (x * x) as f64 * (area_left(x as f64 + 0.5) - area_left(x as f64 - 0.5)))
                .sum::<f64>()
                / (std::f64::consts::PI * radius * radius);
            assert!((var / want - 1.0).abs() < 0.015, "radius {radius}: gradient variance {var:.4}, want {want:.4}");
        }
    }

    /// With a quality, the frame is what libjpeg decodes of the JPEG the camera sent: those
    /// bytes come out with it, and lower qualities lose more.
    #[test]
    fn a_compressed_frame_is_its_jpeg_decoded() {
        let scene = |x: usize, y: usize| if (x / 16 + y / 16).is_multiple_of(2) { 25.0 } else { 225.0 };
        let (lossless, s) = expose(&Look { noise: 2.0, ..Look::default() }, scene);
        assert!(s.jpeg().is_none());
        let mut last = 0.0;
        for q in [95, 75, 40] {
            let (v, s) = expose(&Look { noise: 2.0, jpeg_quality: q, ..Look::default() }, scene);
            let jpeg = s.jpeg().expect("a JPEG");
            assert_eq!(&jpeg[..2], &[0xFF, 0xD8], "a JPEG starts with SOI");
            let decoded =
                opencv::imgcodecs::imdecode(&Vector::<u8>::from_slice(jpeg), opencv::imgcodecs::IMREAD_GRAYSCALE)
                    .unwrap();
            assert_eq!(decoded.data_bytes().unwrap(), &v[..], "quality {q}: the frame is not its JPEG");
            let rms = (v.iter().zip(&lossless).map(|(a, b)| (*a as f64 - *b as f64).powi(2)).sum::<f64>()
                / v.len() as f64)
                .sqrt();
            assert!(
                rms > last,
                "quality {q}: {rms:.2} levels from the lossless frame, no more than at a higher quality ({last:.2})"
            );
            last = rms;
        }
    }

    #[test]
    fn a_setting_out_of_its_range_is_refused_by_name() {
        assert_eq!(check(&Look { jpeg_quality: 101, ..Look::default() }).unwrap_err().0, "jpeg_quality");
        assert_eq!(check_quality(-1).unwrap_err().1, "jpeg_quality -1: expected 1 to 100 (or 0: lossless)");
        assert_eq!(check(&Look { gain: -1.0, ..Look::default() }).unwrap_err().0, "gain");
        assert_eq!(check(&Look { vignetting: 1.0, ..Look::default() }).unwrap_err().0, "vignetting");
        assert_eq!(check(&Look { defocus_px: f64::NAN, ..Look::default() }).unwrap_err().0, "defocus");
        assert!(check(&Look::preset(crate::synthetic::look::Preset::Field)).is_ok());
    }
}
