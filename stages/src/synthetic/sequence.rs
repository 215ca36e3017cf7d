//! A synthetic sequence: a script (what each frame shows) and the renderer (how it looks), as
//! both the `capture` stage's `synthetic` source and `posewatch synth` make them, from the
//! same settings, so the engine's frames and the files a user renders are the same frames.

use crate::synthetic::quad_sim::Hover;
use nalgebra::{Isometry3, Matrix3, Vector3};
use opencv::core::{Point2f, Point3f, Vector};

use crate::maths::geometry::rvec_from_matrix;
use crate::messages::SourceTag;
use crate::synthetic::look::Look;
use crate::synthetic::render::Renderer;
use crate::synthetic::trajectory::{Script, Shot, Trajectory};
use crate::vision::board::Board;
use crate::vision::camera::Camera;
use crate::vision::sources::{FrameFeed, Grabbed};

#[derive(Debug, Clone)]
pub struct Settings {
    pub camera: Camera,
    pub board: Board,
    pub trajectory: Trajectory,
    pub fps: f64,
    pub seconds: f64,
    pub near_m: f64,
    pub far_m: f64,
    pub max_tilt_deg: f64,
    pub absent: f64,
    pub occlusion: f64,
    pub supersample: usize,
    pub look: Look,
    /// The flight trajectory's camera, T_launch_camera; None: the standard scene's.
    pub post: Option<Isometry3<f64>>,
    /// How much the camera's post shakes, RMS of its rotation in degrees (0: still).
    pub vibration_deg: f64,
    /// How the flight trajectory's drone hovers (its attitude loop's rocking).
    pub hover: Hover,
}

pub struct Sequence {
    pub script: Script,
    pub renderer: Renderer,
    pub frames: u64,
}

/// The `capture` stage's `synthetic` source: each frame rendered into the buffer given.
impl FrameFeed for Sequence {
    fn size(&self) -> (u32, u32) {
        (self.renderer.width, self.renderer.height)
    }

    /// A repeat (`shown` < `index`) is the earlier frame rendered again to the same pixels.
    fn grab(&mut self, index: u64, shown: u64, t_s: f64, pixels: &mut [u8]) -> Result<Grabbed, String> {
        if index >= self.frames {
            return Ok(Grabbed::Ended);
        }
        self.renderer.render(&self.script.shot(shown), Some(&self.script), shown, 1, pixels)?;
        Ok(Grabbed::Frame(SourceTag::numbered(index, t_s)))
    }
}

impl Settings {
    pub fn build(&self) -> Result<Sequence, String> {
        if !(self.fps.is_finite() && self.fps > 0.0) {
            return Err(format!("fps {}: expected a positive frame rate", self.fps));
        }
        if !(self.seconds.is_finite() && self.seconds >= 0.0) {
            return Err(format!("seconds {}: expected a length of zero or more", self.seconds));
        }
        if !(self.near_m > 0.1 && self.far_m >= self.near_m && self.far_m < 100.0) {
            return Err(format!("distances {}–{} m: expected 0.1 m < near ≤ far < 100 m", self.near_m, self.far_m));
        }
        if !(0.0..=85.0).contains(&self.max_tilt_deg) {
            return Err(format!("max tilt {}°: expected 0 to 85 degrees", self.max_tilt_deg));
        }
        for (name, v) in [("absent", self.absent), ("occlusion", self.occlusion)] {
            if !(0.0..=1.0).contains(&v) {
                return Err(format!("{name} {v}: expected a share of frames from 0 to 1"));
            }
        }
        if !(self.vibration_deg.is_finite() && (0.0..=5.0).contains(&self.vibration_deg)) {
            return Err(format!("vibration {}°: expected an RMS of 0 to 5 degrees", self.vibration_deg));
        }
        self.hover.check()?;
        if !(1..=8).contains(&self.supersample) {
            return Err(format!("supersample {}: expected 1 to 8", self.supersample));
        }
        check_shutter(self.look.exposure_ms, self.look.readout_ms, self.fps).map_err(|(_, e)| e)?;
        let renderer = Renderer::new(&self.camera, self.board, self.supersample, &self.look)?;
        Ok(Sequence { script: self.script(), renderer, frames: (self.seconds * self.fps).round() as u64 })
    }

    /// What each frame shows; cheap, so a test can ask for the truth of any frame.
    pub fn script(&self) -> Script {
        let c = &self.camera;
        Script {
            trajectory: self.trajectory,
            board: self.board,
            fps: self.fps,
            near_m: self.near_m,
            far_m: self.far_m,
            half_fov: [c.width as f64 / (2.0 * c.fx), c.height as f64 / (2.0 * c.fy)],
            max_tilt_deg: self.max_tilt_deg,
            absent: self.absent,
            occlusion: self.occlusion,
            seed: self.look.seed,
            post: self.post,
            vibration_deg: self.vibration_deg,
            hover: self.hover,
        }
    }

    /// The capture stage's defaults: 1 m near, 4 m far, 50° tilt, even light, σ 2 noise.
    pub fn new(camera: Camera, board: Board, trajectory: Trajectory, fps: f64, seconds: f64) -> Settings {
        Settings {
            camera,
            board,
            trajectory,
            fps,
            seconds,
            near_m: 1.0,
            far_m: 4.0,
            max_tilt_deg: 50.0,
            absent: 0.0,
            occlusion: 0.0,
            supersample: 2,
            look: Look::default(),
            post: None,
            vibration_deg: 0.0,
            hover: Hover::SWAYING,
        }
    }
}

/// A camera's exposure and readout must fit in its frame period: a row is read once a frame,
/// and it cannot integrate light for longer than the time between two frames. Names the
/// setting at fault for `check`.
pub fn check_shutter(exposure_ms: f64, readout_ms: f64, fps: f64) -> Result<(), (&'static str, String)> {
    let period_ms = 1000.0 / fps;
    if !(exposure_ms.is_finite() && (0.0..=period_ms).contains(&exposure_ms)) {
        return Err((
            "exposure_ms",
            format!("exposure {exposure_ms} ms: expected 0 to the frame period, {period_ms:.1} ms at {fps} frames/s"),
        ));
    }
    if !(readout_ms.is_finite() && readout_ms >= 0.0 && readout_ms < period_ms) {
        return Err(("readout_ms", format!("readout {readout_ms} ms: expected 0 to less than the frame period, {period_ms:.1} ms at {fps} frames/s")));
    }
    Ok(())
}

/// What is true of one rendered frame beyond its pose: how much of the board shows.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Visibility {
    /// Inner corners inside the image and not behind the occluder.
    pub corners_visible: usize,
    pub occluded: bool,
    /// Distance from the camera to the board's centre, metres.
    pub distance_m: f64,
}

/// Projects the board's corners through the camera to count those that can be seen.
pub fn visibility(camera: &Camera, board: &Board, shot: &Shot) -> Result<Visibility, String> {
    let Some((r, t)) = shot.pose else {
        return Ok(Visibility { corners_visible: 0, occluded: false, distance_m: 0.0 });
    };
    let object: Vector<Point3f> = (0..board.corners())
        .map(|k| {
            let p = board.object_point(k);
            Point3f::new(p[0] as f32, p[1] as f32, 0.0)
        })
        .collect();
    let mut image = Vector::<Point2f>::new();
    let rv = rvec_from_matrix(&r);
    let rvec = opencv::core::Mat::from_slice(&rv).map_err(|e| e.message)?;
    let tvec = opencv::core::Mat::from_slice(t.as_slice()).map_err(|e| e.message)?;
    opencv::calib3d::project_points(
        &object,
        &rvec,
        &tvec,
        &camera.matrix(),
        &camera.dist_mat(),
        &mut image,
        &mut opencv::core::no_array(),
        0.0,
    )
    .map_err(|e| format!("projectPoints: {}", e.message))?;
    let (w, h) = (camera.width as f32, camera.height as f32);
    let corners_visible = (0..board.corners())
        .filter(|&k| {
            let p = image.get(k).unwrap_or_default();
            let camera_side = (r * Vector3::from(board.object_point(k)) + t).z > 0.0;
            let hidden = shot.occluder.is_some_and(|o| o.covers([board.object_point(k)[0], board.object_point(k)[1]]));
            camera_side && p.x >= 0.0 && p.y >= 0.0 && p.x <= w - 1.0 && p.y <= h - 1.0 && !hidden
        })
        .count();
    let centre = r * Vector3::from(board.centre()) + t;
    Ok(Visibility { corners_visible, occluded: shot.occluder.is_some(), distance_m: centre.norm() })
}

/// The pose of a shot as (rvec, tvec), the form poses.csv and the pose message use.
pub fn rvec_tvec(r: &Matrix3<f64>, t: &Vector3<f64>) -> ([f64; 3], [f64; 3]) {
    (rvec_from_matrix(r), [t.x, t.y, t.z])
}
