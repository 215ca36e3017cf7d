//! How a synthetic picture looks, apart from the board's geometry: its background and
//! lighting, and what the lens, the sensor and the encoder do to it. The renderer
//! ([`crate::synthetic::render`]) draws a look; the sensor ([`crate::synthetic::sensor`])
//! makes its noise and its JPEG.

/// What lies behind the board: gentle shading, fine high-contrast texture (the classic
/// detector's worst case), or blurred boxes, like a lab or a street.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Background {
    Smooth,
    Grass,
    Clutter,
}

/// Each background as a graph file and the command line name it; the first is the default.
pub const BACKGROUNDS: &[(&str, Background)] =
    &[("smooth", Background::Smooth), ("grass", Background::Grass), ("clutter", Background::Clutter)];

/// How the board is lit: evenly, dimly, with little contrast, with a strong brightness
/// gradient across the view, or by the sun (outdoors: a hard shadow edge and a glare across
/// the board, and an auto exposure lagging behind a sky that clouds over and clears; see
/// [`crate::synthetic::render::Sun`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Lighting {
    Even,
    Dim,
    LowContrast,
    Uneven,
    Sun,
}

/// Each lighting as a graph file and the command line name it; the first is the default.
pub const LIGHTINGS: &[(&str, Lighting)] = &[
    ("even", Lighting::Even),
    ("dim", Lighting::Dim),
    ("low-contrast", Lighting::LowContrast),
    ("uneven", Lighting::Uneven),
    ("sun", Lighting::Sun),
];

/// How the picture looks, apart from the board's geometry.
#[derive(Debug, Clone, PartialEq)]
pub struct Look {
    pub background: Background,
    pub lighting: Lighting,
    /// σ of a Gaussian blur, pixels (0: none): defocus or motion.
    pub blur_px: f64,
    /// σ of additive sensor noise, grey levels.
    pub noise: f32,
    pub seed: u64,
    /// How long each row integrates light, milliseconds (0: an instant).
    pub exposure_ms: f64,
    /// How long the rows take to be read out, first to last, milliseconds (0: a global shutter).
    pub readout_ms: f64,
    /// The sensor's analogue gain: how noisy its photon count is (0: no shot noise). See
    /// [`crate::synthetic::sensor`].
    pub gain: f64,
    /// The lens's fall-off of light at the image's corners (0: none; 0.3: 30 % darker).
    pub vignetting: f64,
    /// Radius of the lens's circle of confusion, pixels (0: in focus).
    pub defocus_px: f64,
    /// JPEG quality of the frames as the camera sends them, 1 to 100 (0: lossless).
    pub jpeg_quality: u8,
}

/// The looks a user picks by name (`--look`): `clean`, the lossless world of every earlier
/// figure, and `field`, a 640×480 USB webcam on a post in daylight: 8 ms exposure, a 25 ms
/// rolling-shutter readout, gain 4, a lens a little soft and darker at its corners, MJPEG at
/// quality 75.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Preset {
    Clean,
    Field,
}

/// Each preset as a graph file and the command line name it; the first is the default.
pub const LOOKS: &[(&str, Preset)] = &[("clean", Preset::Clean), ("field", Preset::Field)];

impl Look {
    pub fn preset(preset: Preset) -> Look {
        match preset {
            Preset::Clean => Look::default(),
            Preset::Field => Look {
                noise: 1.5,
                exposure_ms: 8.0,
                readout_ms: 25.0,
                gain: 4.0,
                vignetting: 0.35,
                defocus_px: 0.8,
                jpeg_quality: 75,
                ..Look::default()
            },
        }
    }

    /// The preset with what the user set in `t` in place of its values. Refused with the name
    /// of the setting that is wrong, as a config names it.
    pub fn tuned(preset: Preset, t: &Tweaks) -> Result<Look, (&'static str, String)> {
        let p = Look::preset(preset);
        let quality = match t.jpeg_quality {
            Some(q) => {
                check_quality(q)?;
                q as u8
            }
            None => p.jpeg_quality,
        };
        Ok(Look {
            blur_px: t.blur_px.unwrap_or(p.blur_px),
            noise: t.noise.map_or(p.noise, |v| v as f32),
            exposure_ms: t.exposure_ms.unwrap_or(p.exposure_ms),
            readout_ms: t.readout_ms.unwrap_or(p.readout_ms),
            gain: t.gain.unwrap_or(p.gain),
            vignetting: t.vignetting.unwrap_or(p.vignetting),
            defocus_px: t.defocus_px.unwrap_or(p.defocus_px),
            jpeg_quality: quality,
            ..p
        })
    }
}

/// What a user sets of a look's camera by hand, over its preset's values (None: the preset's).
#[derive(Debug, Clone, Default)]
pub struct Tweaks {
    pub blur_px: Option<f64>,
    pub noise: Option<f64>,
    pub exposure_ms: Option<f64>,
    pub readout_ms: Option<f64>,
    pub gain: Option<f64>,
    pub vignetting: Option<f64>,
    pub defocus_px: Option<f64>,
    pub jpeg_quality: Option<i64>,
}

impl Default for Look {
    fn default() -> Self {
        Look {
            background: Background::Smooth,
            lighting: Lighting::Even,
            blur_px: 0.0,
            noise: 2.0,
            seed: 1,
            exposure_ms: 0.0,
            readout_ms: 0.0,
            gain: 0.0,
            vignetting: 0.0,
            defocus_px: 0.0,
            jpeg_quality: 0,
        }
    }
}

/// A JPEG quality: 0 (no compression, the frame as rendered) or 1 to 100.
pub fn check_quality(q: i64) -> Result<(), (&'static str, String)> {
    if (0..=100).contains(&q) {
        Ok(())
    } else {
        Err(("jpeg_quality", format!("jpeg_quality {q}: expected 1 to 100 (or 0: lossless)")))
    }
}
