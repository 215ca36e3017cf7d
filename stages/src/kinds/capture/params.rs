//! The parameters of `capture`, and their checks.

use posewatch_engine::stage::params::{Choices, FilePath, OneOf};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use serde_inline_default::serde_inline_default;

pub use super::source::FrameSource;
use crate::flight::frames::PoseText;
use crate::kinds::params::{check_board, Pacing};
use crate::synthetic::look::{Background, Lighting, Look, Preset, Tweaks};
use crate::synthetic::quad_sim::Hover;
use crate::synthetic::sequence::{check_shutter, Settings};
use crate::synthetic::trajectory::Trajectory;
use crate::synthetic::usb::Delivery;
use crate::vision::board::{Board, BoardSize};
use crate::vision::camera::Camera;

/// The parameters of `capture`.
#[serde_inline_default]
#[derive(Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct CaptureParams {
    /// synthetic, images:GLOB, video:PATH or camera:INDEX
    pub source: FrameSource,
    /// realtime: at the source's frame rate; fast: as fast as downstream takes them
    #[serde(default)]
    pub pacing: OneOf<Pacing>,
    /// CSV `source,t_unix_s`: each frame's capture time on the host clock, row by row (a recorded video's frames, for comparison with a tlog)
    #[serde(default)]
    pub frame_times: Option<FilePath>,
    /// frame rate of images and synthetic frames (a video's own rate wins if it has one)
    #[serde_inline_default(30.0)]
    pub fps: f64,
    /// length of a synthetic sequence
    #[serde_inline_default(20.0)]
    pub seconds: f64,
    /// camera file (OpenCV YAML) the synthetic renderer images through
    #[serde(default)]
    pub camera: Option<FilePath>,
    /// synthetic board, inner corners COLSxROWS
    #[serde_inline_default(BoardSize { cols: 4, rows: 5, charuco: false })]
    pub board: BoardSize,
    /// synthetic board square size, metres
    #[serde_inline_default(0.05)]
    pub square: f64,
    /// synthetic board motion
    #[serde(default)]
    pub trajectory: OneOf<Trajectory>,
    /// synthetic: nearest distance, metres (the random trajectory spans near to far)
    #[serde_inline_default(1.0)]
    pub near: f64,
    /// synthetic: farthest distance of the random trajectory, metres
    #[serde_inline_default(4.0)]
    pub far: f64,
    /// synthetic: largest tilt of the random trajectory's board, degrees
    #[serde_inline_default(50.0)]
    pub max_tilt: f64,
    /// synthetic: share of frames without the board
    #[serde(default)]
    pub absent: f64,
    /// synthetic: share of frames with part of the board hidden
    #[serde(default)]
    pub occlusion: f64,
    /// synthetic background
    #[serde(default)]
    pub background: OneOf<Background>,
    /// synthetic lighting
    #[serde(default)]
    pub lighting: OneOf<Lighting>,
    /// synthetic: the camera's look, `clean` (lossless, still: every earlier figure) or `field` (a 640×480 USB webcam on a post: 8 ms exposure, 25 ms rolling-shutter readout, gain 4, a soft lens darker at its corners, JPEG quality 75); the parameters below, where set, override it
    #[serde(default)]
    pub look: OneOf<Preset>,
    /// synthetic: Gaussian blur, σ in pixels (clean: 0)
    pub blur: Option<f64>,
    /// synthetic: read noise, σ in grey levels (clean: 2)
    pub noise: Option<f64>,
    /// synthetic: how long each row integrates light, ms (clean: 0, an instant); the board moves during it
    pub exposure_ms: Option<f64>,
    /// synthetic: how long the rows take to be read out, first to last, ms (clean: 0, a global shutter)
    pub readout_ms: Option<f64>,
    /// synthetic: the sensor's analogue gain, how noisy its photon count is (clean: 0, no shot noise)
    pub gain: Option<f64>,
    /// synthetic: the lens's fall-off of light at the image's corners, 0 to 0.9 (clean: 0)
    pub vignetting: Option<f64>,
    /// synthetic: radius of the lens's circle of confusion, pixels (clean: 0, in focus)
    pub defocus: Option<f64>,
    /// synthetic: JPEG quality of the frames as the camera sends them, 1 to 100 (clean: 0, lossless)
    pub jpeg_quality: Option<i64>,
    /// synthetic: how much the camera's post shakes, the RMS of its rotation in degrees (0: still; sines at 6–40 Hz)
    #[serde(default)]
    pub vibration_deg: f64,
    /// synthetic flight: how much the drone's attitude loop rocks it, degrees (0: the slow sway alone; 4: rates up to 60–70 °/s); the sim telemetry of the same flight needs the same `sim_rocking_deg`
    #[serde(default)]
    pub rocking_deg: f64,
    /// synthetic: share of frames the camera never delivers (0 to < 0.5)
    #[serde(default)]
    pub drop: f64,
    /// synthetic: share of frames delivered as the frame before again, under their own stamp (0 to < 0.5)
    #[serde(default)]
    pub repeat: f64,
    /// synthetic: the frames' stamps are late by |N(0, σ)|, this σ in ms (USB transfer and scheduling)
    #[serde(default)]
    pub frame_jitter_ms: f64,
    /// synthetic: seed of the noise, background and random poses
    #[serde_inline_default(1)]
    pub seed: u64,
    /// synthetic samples per pixel side
    #[serde_inline_default(2)]
    pub supersample: usize,
    /// synthetic flight: the camera's post, its pose in the drone's launch frame (NED) as X,Y,Z,ROLL,PITCH,YAW in m and deg, the camera's axes x right, y down, z out of the lens; default the standard post under the hover point, 1.5,0.3,-0.15,181,1,22.5
    pub post: Option<PoseText>,
}

impl CaptureParams {
    /// How the synthetic camera delivers its frames.
    pub(super) fn delivery(&self) -> Delivery {
        Delivery { jitter_s: self.frame_jitter_ms / 1e3, drop: self.drop, repeat: self.repeat, seed: self.seed }
    }

    /// The synthetic source's board must be one it can render, with one orientation, and its
    /// look and delivery ones it can have.
    pub(super) fn check(&self) -> Result<(), (&'static str, String)> {
        if self.source != FrameSource::Synthetic {
            return Ok(());
        }
        check_board(self.board, self.square, false)?;
        let look = self.look()?;
        check_shutter(look.exposure_ms, look.readout_ms, self.fps).map_err(|(name, e)| {
            // A preset's shutter that does not fit this frame rate is the look's fault.
            let set = if name == "exposure_ms" { self.exposure_ms.is_some() } else { self.readout_ms.is_some() };
            if set {
                (name, e)
            } else {
                ("look", format!("{e} (the `{}` look's; set {name} to override it)", self.look.get().word()))
            }
        })?;
        crate::synthetic::sensor::check(&look)?;
        self.delivery().check()?;
        Hover { rocking_deg: self.rocking_deg, ..Hover::SWAYING }.check().map_err(|e| ("rocking_deg", e))?;
        Ok(())
    }

    /// The synthetic sequence these parameters describe, imaged through `camera`.
    pub(super) fn synthetic(&self, camera: Camera) -> Result<Settings, String> {
        Ok(Settings {
            camera,
            board: Board::new(self.board, self.square, false)?,
            trajectory: self.trajectory.get(),
            fps: self.fps,
            seconds: self.seconds,
            near_m: self.near,
            far_m: self.far,
            max_tilt_deg: self.max_tilt,
            absent: self.absent,
            occlusion: self.occlusion,
            supersample: self.supersample,
            vibration_deg: self.vibration_deg,
            hover: Hover { rocking_deg: self.rocking_deg, ..Hover::SWAYING },
            post: self.post.as_ref().map(|p| p.pose),
            look: self.look().map_err(|(_, e)| e)?,
        })
    }

    /// The synthetic camera's look: the preset, with what is set here over it.
    pub(super) fn look(&self) -> Result<Look, (&'static str, String)> {
        let tweaks = Tweaks {
            blur_px: self.blur,
            noise: self.noise,
            exposure_ms: self.exposure_ms,
            readout_ms: self.readout_ms,
            gain: self.gain,
            vignetting: self.vignetting,
            defocus_px: self.defocus,
            jpeg_quality: self.jpeg_quality,
        };
        let look = Look::tuned(self.look.get(), &tweaks)?;
        Ok(Look { background: self.background.get(), lighting: self.lighting.get(), seed: self.seed, ..look })
    }
}
