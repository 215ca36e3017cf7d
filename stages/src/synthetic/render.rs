//! An exact renderer of a chessboard seen through a camera model, lens distortion included:
//! every pixel is the average of supersampled rays, each traced back through the inverse of
//! the distortion (OpenCV's `undistortPoints`, once, at start-up) to the board plane. The
//! poses it renders are exact, so what the pipeline measures can be checked against them.
//! The rest of the picture (background, lighting, occluders) is the [`crate::synthetic::look::Look`]; what the
//! camera's lens, sensor and encoder make of the light is [`crate::synthetic::sensor`].
//!
//! A camera sees a moving board over its exposure, and a rolling shutter reads its rows out one
//! after another: row r (of H) is exposed over [t + (r + ½ − H/2)·ρ − E/2, … + E/2], with ρ the
//! readout per row and E the exposure, so that the frame's time t is the middle of the middle
//! row's exposure, the instant its truth pose describes. Over that interval the board's pose
//! comes from a [`Motion`] (the script's smooth trajectory) at sub-instants close enough that
//! no corner moves more than [`SMEAR_STEP_PX`] between two of them.

use nalgebra::{Matrix3, Vector3};
use opencv::core::{Mat, Point2f, Size, Vector, CV_32FC1};
use opencv::imgproc;
use opencv::prelude::*;

use crate::maths::rng::Rng;
use crate::synthetic::look::{Background, Lighting, Look};
use crate::synthetic::sensor::Sensor;
use crate::synthetic::trajectory::Shot;
use crate::vision::board::Board;
use crate::vision::camera::Camera;

/// The white border around the squares, in squares: detectors need one.
const MARGIN_SQUARES: f64 = 0.8;

/// Grey levels of the board's black and white squares, and the gradient across the image.
struct Light {
    black: f32,
    white: f32,
    gradient: f32,
    sun: Option<Sun>,
}

/// Sunlight on a board outdoors, fixed in the board's frame (the sun is far and turns slowly):
///
/// - a **hard shadow** (of a drone's arm, a mast) over the part of the board beyond a straight
///   edge, where the light falls to `shade` of the lit part's;
/// - a **glare**, the sun's reflection off the print, added to black and white alike (a
///   specular sheen does not care what ink is under it), Gaussian around a point of the board;
/// - an **auto exposure** that follows the sky's brightness with a first-order lag: a sky
///   whose log brightness is Σ aᵢ·sin(ωᵢ t) (clouds passing) reaches the picture as the part the
///   exposure has not yet caught up with, Σ aᵢ·(sin(ωᵢ t) − gᵢ·sin(ωᵢ t − φᵢ)), gᵢ = 1/√(1 +
///   (ωᵢτ)²), φᵢ = atan(ωᵢτ): the lag's exact answer to a sine, so no state is carried frame
///   to frame and any frame can be rendered alone.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sun {
    /// The shadow's edge, in board squares: points with nx·x + ny·y > c are in shadow.
    pub edge: [f64; 3],
    pub shade: f32,
    /// The glare's centre (squares), its σ (squares) and its peak (grey levels).
    pub glare: [f64; 3],
    pub glare_peak: f32,
    /// The sky's log-brightness sines: (amplitude, period s) each; and the exposure's lag, s.
    pub sky: [(f64, f64); 2],
    pub lag_s: f64,
}

impl Sun {
    /// A board of `cols` × `rows` squares in an afternoon's sun: the shadow over about a third
    /// of it along a slanted edge, the glare on the lit part, clouds that brighten and darken
    /// the sky by up to ±40 % over 7 and 23 s, an exposure that catches up in 0.7 s.
    pub fn afternoon(cols: f64, rows: f64) -> Sun {
        let (nx, ny) = (0.8f64, 0.6f64);
        let c = 0.65 * (nx * cols + ny * rows) - 0.5;
        Sun {
            edge: [nx, ny, c],
            shade: 0.35,
            glare: [0.3 * cols, 0.35 * rows, 0.7],
            glare_peak: 140.0,
            sky: [(0.25, 23.0), (0.12, 7.3)],
            lag_s: 0.7,
        }
    }

    /// How much brighter the picture is at `t_s` than the exposure meant: the sky's change the
    /// auto exposure has not yet followed.
    pub fn exposure_error(&self, t_s: f64) -> f32 {
        let log: f64 = self
            .sky
            .iter()
            .map(|&(a, period)| {
                let w = std::f64::consts::TAU / period;
                let (g, phi) = (1.0 / (1.0 + (w * self.lag_s).powi(2)).sqrt(), (w * self.lag_s).atan());
                a * ((w * t_s).sin() - g * (w * t_s - phi).sin())
            })
            .sum();
        log.exp() as f32
    }

    /// The light at board point (x, y) squares of a print whose unlit level there is `level`.
    fn light(&self, level: f32, x: f64, y: f64) -> f32 {
        let [nx, ny, c] = self.edge;
        let lit = if nx * x + ny * y > c { level * self.shade } else { level };
        let [gx, gy, gs] = self.glare;
        lit + self.glare_peak * (-((x - gx).powi(2) + (y - gy).powi(2)) / (2.0 * gs * gs)).exp() as f32
    }
}

impl Light {
    fn of(lighting: Lighting, board: &Board) -> Light {
        match lighting {
            Lighting::Even => Light { black: 25.0, white: 225.0, gradient: 0.0, sun: None },
            Lighting::Dim => Light { black: 12.0, white: 70.0, gradient: 0.0, sun: None },
            Lighting::LowContrast => Light { black: 95.0, white: 160.0, gradient: 0.0, sun: None },
            Lighting::Uneven => Light { black: 25.0, white: 225.0, gradient: 0.7, sun: None },
            // Lit white at 200, not 225: a sunlit print metered for the sky leaves headroom.
            Lighting::Sun => Light {
                black: 22.0,
                white: 200.0,
                gradient: 0.0,
                sun: Some(Sun::afternoon(board.cols as f64, board.rows as f64)),
            },
        }
    }
}

/// The board's pose at any instant near a frame's, for exposure and readout.
pub trait Motion {
    /// T_camera_board at `t_s`, or None where the motion is not a function of time (then the
    /// frame is rendered still, at its shot's pose).
    fn pose_at(&self, t_s: f64) -> Option<(Matrix3<f64>, Vector3<f64>)>;
}

impl Motion for crate::synthetic::trajectory::Script {
    fn pose_at(&self, t_s: f64) -> Option<(Matrix3<f64>, Vector3<f64>)> {
        crate::synthetic::trajectory::Script::pose_at(self, t_s)
    }
}

/// The largest move of a board corner between two sub-instants of an exposure, pixels: fine
/// enough that a smear is a smooth ramp rather than a staircase of ghosts.
pub const SMEAR_STEP_PX: f64 = 0.25;
/// At most this many sub-instants per exposure (a 16 px smear at [`SMEAR_STEP_PX`]).
const MAX_SUB_INSTANTS: usize = 64;

pub struct Renderer {
    pub width: u32,
    pub height: u32,
    optics: Optics,
    sensor: Sensor,
    exposure_s: f64,
    readout_s: f64,
    /// The light of the frame being made, in grey levels: reused frame to frame.
    grey: Mat,
    /// The board's geometry at each sub-instant of the frame being made, row by row: reused,
    /// so it grows to the largest frame's need and then allocates no more.
    instants: Vec<Geometry>,
}

/// What the ray loop reads: fixed for the whole sequence.
struct Optics {
    board: Board,
    width: usize,
    ss: usize,
    /// Normalised, undistorted ray directions (x/z, y/z), `ss²` per pixel, row-major.
    rays: Vec<[f32; 2]>,
    /// The background's grey level per pixel, made once.
    background: Vec<f32>,
    light: Light,
    /// A ChArUco board's printed face, row-major, TEXTURE_PX texels to a square.
    texture: Option<(Vec<u8>, usize)>,
    /// The larger focal length, pixels: how far a move in normalised coordinates goes.
    focal_px: f64,
}

/// Texels per square of a ChArUco texture: a 4×4 marker's bit is 14 texels, finer than
/// any rendered pixel at working range.
const TEXTURE_PX: i32 = 100;

impl Renderer {
    /// `supersample`: samples per pixel side (2 → 4 samples per pixel).
    pub fn new(camera: &Camera, board: Board, supersample: usize, look: &Look) -> Result<Renderer, String> {
        let ss = supersample.max(1);
        let (w, h) = (camera.width as usize, camera.height as usize);
        let mut pts = Vector::<Point2f>::with_capacity(w * h * ss * ss);
        for y in 0..h {
            for x in 0..w {
                for sy in 0..ss {
                    for sx in 0..ss {
                        // Pixel centres are at integer coordinates, as in OpenCV.
                        let fx = x as f32 - 0.5 + (sx as f32 + 0.5) / ss as f32;
                        let fy = y as f32 - 0.5 + (sy as f32 + 0.5) / ss as f32;
                        pts.push(Point2f::new(fx, fy));
                    }
                }
            }
        }
        let mut out = Vector::<Point2f>::new();
        opencv::calib3d::undistort_points(
            &pts,
            &mut out,
            &camera.matrix(),
            &camera.dist_mat(),
            &Mat::default(),
            &Mat::default(),
        )
        .map_err(|e| format!("undistortPoints: {}", e.message))?;
        let rays = out.iter().map(|p| [p.x, p.y]).collect();
        let light = Light::of(look.lighting, &board);
        let background = background(look.background, w, h, look.seed)?;
        let zeros = || Mat::zeros(h as i32, w as i32, CV_32FC1).and_then(|m| m.to_mat()).map_err(|e| e.message);
        for (name, v) in [("exposure", look.exposure_ms), ("readout", look.readout_ms)] {
            if !(v.is_finite() && (0.0..=1000.0).contains(&v)) {
                return Err(format!("{name} {v} ms: expected 0 to 1000 milliseconds"));
            }
        }
        Ok(Renderer {
            width: camera.width,
            height: camera.height,
            optics: Optics {
                board,
                width: w,
                ss,
                rays,
                background,
                light,
                texture: texture(&board)?,
                focal_px: camera.fx.max(camera.fy),
            },
            sensor: Sensor::new(look, camera.width, camera.height)?,
            exposure_s: look.exposure_ms / 1e3,
            readout_s: look.readout_ms / 1e3,
            grey: zeros()?,
            instants: Vec::new(),
        })
    }

    /// The board's geometry at every sub-instant of the frame, row by row, into `instants`;
    /// returns how many sub-instants each row has and whether the rows differ. A still frame
    /// (no motion, or a camera that sees an instant all at once) has one geometry for all.
    fn plan(&mut self, shot: &Shot, motion: Option<&dyn Motion>) -> (usize, bool) {
        self.instants.clear();
        let still = Geometry::of(shot.pose, &self.optics.board);
        let moving = motion.filter(|_| shot.pose.is_some() && (self.exposure_s > 0.0 || self.readout_s > 0.0));
        let Some(motion) = moving.filter(|m| m.pose_at(shot.t_s).is_some()) else {
            self.instants.push(still);
            return (1, false);
        };
        let half = self.exposure_s / 2.0;
        let moved = self.smear_px(motion, shot.t_s - half, shot.t_s + half);
        let k = ((moved / SMEAR_STEP_PX).ceil() as usize).clamp(1, MAX_SUB_INSTANTS);
        let rows = if self.readout_s > 0.0 { self.height as usize } else { 1 };
        let per_row = self.readout_s / self.height as f64;
        for r in 0..rows {
            let centre =
                if rows == 1 { shot.t_s } else { shot.t_s + (r as f64 + 0.5 - self.height as f64 / 2.0) * per_row };
            for j in 0..k {
                let t = centre + self.exposure_s * ((j as f64 + 0.5) / k as f64 - 0.5);
                self.instants.push(Geometry::of(motion.pose_at(t).or(shot.pose), &self.optics.board));
            }
        }
        (k, rows > 1)
    }

    /// How far the printed board's outer corners move in the image from `t0` to `t1`, pixels
    /// (in the pinhole image; the lens's distortion changes it by a few per cent at most).
    fn smear_px(&self, motion: &dyn Motion, t0: f64, t1: f64) -> f64 {
        let (Some(a), Some(b)) = (motion.pose_at(t0), motion.pose_at(t1)) else { return 0.0 };
        let b_ = &self.optics.board;
        let (s, w, h) = (b_.square_m, b_.cols as f64, b_.rows as f64);
        let image = |(r, t): &(Matrix3<f64>, Vector3<f64>), c: [f64; 2]| {
            let p = r * Vector3::new(c[0], c[1], 0.0) + t;
            [p.x / p.z, p.y / p.z]
        };
        [[-s, -s], [w * s, -s], [-s, h * s], [w * s, h * s]]
            .iter()
            .map(|&c| {
                let (p, q) = (image(&a, c), image(&b, c));
                self.optics.focal_px * ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt()
            })
            .fold(0.0, f64::max)
    }

    /// Renders frame `index` of a script into `bgr` (rows of `width * 3` bytes), on `threads`
    /// threads: the shot, over the look's exposure and readout along `motion` (None: still, at
    /// the shot's pose). Noise is seeded by the look's seed and `index`: a frame renders the
    /// same every time.
    pub fn render(
        &mut self,
        shot: &Shot,
        motion: Option<&dyn Motion>,
        index: u64,
        threads: usize,
        bgr: &mut [u8],
    ) -> Result<(), String> {
        let w = self.width as usize;
        let (per_row, rows_differ) = self.plan(shot, motion);
        let grey: &mut [f32] = self.grey.data_typed_mut().map_err(|e| e.message)?;
        let rows_per = (self.height as usize).div_ceil(threads.max(1));
        let scene = Scene { r: &self.optics, shot, instants: &self.instants, per_row, rows_differ };
        if threads <= 1 {
            scene.trace(0, grey);
        } else {
            std::thread::scope(|s| {
                for (k, chunk) in grey.chunks_mut(rows_per * w).enumerate() {
                    let scene = &scene;
                    s.spawn(move || scene.trace(k * rows_per * w, chunk));
                }
            });
        }
        self.sensor.expose(&mut self.grey, index, bgr)
    }

    /// The last frame as the camera sent it, a JPEG, when the look compresses.
    pub fn jpeg(&self) -> Option<&[u8]> {
        self.sensor.jpeg()
    }
}

/// The board's geometry at one instant, precomputed for the ray loop.
#[derive(Debug, Clone, Copy)]
struct Geometry {
    present: bool,
    /// Board plane normal, and the board axes scaled to squares.
    n: Vector3<f64>,
    ex: Vector3<f64>,
    ey: Vector3<f64>,
    n_dot_t: f64,
    ex_t: f64,
    ey_t: f64,
}

impl Geometry {
    fn of(pose: Option<(Matrix3<f64>, Vector3<f64>)>, board: &Board) -> Geometry {
        let (rot, t) = pose.unwrap_or((Matrix3::identity(), Vector3::new(0.0, 0.0, -1.0)));
        let sq = board.square_m;
        let n = rot.column(2).into_owned();
        let ex = rot.column(0).into_owned() / sq;
        let ey = rot.column(1).into_owned() / sq;
        Geometry { present: pose.is_some(), n_dot_t: n.dot(&t), ex_t: ex.dot(&t), ey_t: ey.dot(&t), n, ex, ey }
    }
}

/// One frame, for the ray loop: the optics, the shot's occluder, and the board's geometry at
/// `per_row` sub-instants for each row (or for all rows, when they do not differ).
struct Scene<'a> {
    r: &'a Optics,
    shot: &'a Shot,
    instants: &'a [Geometry],
    per_row: usize,
    rows_differ: bool,
}

impl Scene<'_> {
    /// Grey levels of the pixels from `first` on, as many as `out` holds: each the mean over
    /// its supersampled rays and its row's sub-instants.
    fn trace(&self, first: usize, out: &mut [f32]) {
        let r = self.r;
        let per_pixel = r.ss * r.ss;
        let w = r.width;
        let samples = (per_pixel * self.per_row) as f32;
        let exposure = r.light.sun.map_or(1.0, |s| s.exposure_error(self.shot.t_s));
        for (k, v) in out.iter_mut().enumerate() {
            let p = first + k;
            let row = if self.rows_differ { p / w } else { 0 };
            let bg = r.background[p];
            let mut acc = 0.0f32;
            for g in &self.instants[row * self.per_row..(row + 1) * self.per_row] {
                for ray in &r.rays[p * per_pixel..(p + 1) * per_pixel] {
                    acc += self.sample(g, ray, bg);
                }
            }
            let gain = exposure * (1.0 + r.light.gradient * ((p % w) as f32 / w as f32 - 0.5));
            *v = gain * acc / samples;
        }
    }

    /// What one ray sees of the board at geometry `g`. The ray d = (x, y, 1) meets the board
    /// plane n·(s d - t) = 0 at s = n·t / n·d; the hit in board coordinates is
    /// (ex·(s d - t), ey·(s d - t)), in squares, so the square index is a floor. f64
    /// throughout: the renderer is the truth.
    fn sample(&self, g: &Geometry, ray: &[f32; 2], bg: f32) -> f32 {
        if !g.present {
            return bg;
        }
        let (dx, dy) = (ray[0] as f64, ray[1] as f64);
        let n = &g.n;
        let denom = n.x * dx + n.y * dy + n.z;
        let s = if denom.abs() > 1e-12 { g.n_dot_t / denom } else { -1.0 };
        if s <= 0.0 {
            return bg;
        }
        let bx = s * (g.ex.x * dx + g.ex.y * dy + g.ex.z) - g.ex_t;
        let by = s * (g.ey.x * dx + g.ey.y * dy + g.ey.z) - g.ey_t;
        let (x_hi, y_hi) = (self.r.board.cols as f64, self.r.board.rows as f64);
        let m = MARGIN_SQUARES;
        let on_card = bx >= -1.0 - m && bx < x_hi + m && by >= -1.0 - m && by < y_hi + m;
        if !on_card {
            return bg;
        }
        let sq = self.r.board.square_m;
        if let Some(o) = &self.shot.occluder {
            if o.covers([bx * sq, by * sq]) {
                // A dark sleeve with some shading of its own.
                return 60.0 + 15.0 * ((bx * 3.1).sin() * (by * 2.3).cos()) as f32;
            }
        }
        let light = &self.r.light;
        let level = self.print(bx, by, x_hi, y_hi);
        match &light.sun {
            Some(sun) => sun.light(level, bx, by),
            None => level,
        }
    }

    /// The print's grey level at board point (bx, by) squares, under the look's even light.
    fn print(&self, bx: f64, by: f64, x_hi: f64, y_hi: f64) -> f32 {
        let light = &self.r.light;
        if bx >= -1.0 && bx < x_hi && by >= -1.0 && by < y_hi {
            if let Some((texels, width)) = &self.r.texture {
                let (u, v) = (((bx + 1.0) * TEXTURE_PX as f64) as usize, ((by + 1.0) * TEXTURE_PX as f64) as usize);
                let t = texels.get(v * width + u).copied().unwrap_or(255) as f32 / 255.0;
                return light.black + (light.white - light.black) * t;
            }
            // Black where the square indices sum to an even number: the square diagonally
            // outside the origin corner (-1, -1) is black, as docs/method.md says.
            let even = (bx.floor() as i64 + by.floor() as i64) % 2 == 0;
            if even {
                light.black
            } else {
                light.white
            }
        } else {
            light.white
        }
    }
}

/// A ChArUco board's texture, or None for a chessboard (whose squares are computed).
fn texture(board: &Board) -> Result<Option<(Vec<u8>, usize)>, String> {
    if !board.charuco {
        return Ok(None);
    }
    let img = crate::vision::charuco::Charuco::new(board)?.texture(TEXTURE_PX)?;
    let bytes = img.data_bytes().map_err(|e| e.message)?.to_vec();
    Ok(Some((bytes, img.cols() as usize)))
}

/// The background's grey levels, row-major.
fn background(kind: Background, w: usize, h: usize, seed: u64) -> Result<Vec<f32>, String> {
    match kind {
        Background::Smooth => Ok((0..w * h).map(|p| smooth(p % w, p / w)).collect()),
        Background::Grass => grass(w, h, seed).map_err(|e| format!("grass background: {}", e.message)),
        Background::Clutter => clutter(w, h, seed).map_err(|e| format!("clutter background: {}", e.message)),
    }
}

/// Gentle shading, so that the board is not alone on a flat field.
fn smooth(x: usize, y: usize) -> f32 {
    let (x, y) = (x as f32, y as f32);
    110.0 + 25.0 * (x * 0.021).sin() * (y * 0.017).cos() + 10.0 * ((x + y) * 0.005).sin()
}

/// Lawn: noise at four scales plus thousands of thin blades, clipped hard. It is full of
/// dark and light blobs meeting at corners, which is what makes a chessboard search slow.
fn grass(w: usize, h: usize, seed: u64) -> opencv::Result<Vec<f32>> {
    let mut rng = Rng::new(seed, 0x67_72_61_73_73);
    let mut img = Mat::zeros(h as i32, w as i32, CV_32FC1)?.to_mat()?;
    for (scale, amp) in [(2usize, 60.0), (4, 50.0), (8, 40.0), (16, 30.0)] {
        let (sw, sh) = (w / scale + 2, h / scale + 2);
        let coarse: Vec<f32> = (0..sw * sh).map(|_| (amp * rng.normal()) as f32).collect();
        let coarse = Mat::new_rows_cols_with_data(sh as i32, sw as i32, &coarse)?;
        let mut up = Mat::default();
        imgproc::resize(&coarse, &mut up, Size::new(w as i32, h as i32), 0.0, 0.0, imgproc::INTER_CUBIC)?;
        let mut sum = Mat::default();
        opencv::core::add(&img, &up, &mut sum, &opencv::core::no_array(), -1)?;
        img = sum;
    }
    for _ in 0..(w * h / 100) {
        let (x, y) = (rng.uniform() * w as f64, rng.uniform() * h as f64);
        let len = 5.0 + 20.0 * rng.uniform();
        let angle = -std::f64::consts::FRAC_PI_2 + 0.3 * rng.normal();
        let end = opencv::core::Point::new((x + len * angle.cos()) as i32, (y + len * angle.sin()) as i32);
        imgproc::line(
            &mut img,
            opencv::core::Point::new(x as i32, y as i32),
            end,
            opencv::core::Scalar::all(80.0 * rng.normal()),
            1,
            imgproc::LINE_8,
            0,
        )?;
    }
    Ok(img.data_typed::<f32>()?.iter().map(|v| (v + 110.0).clamp(0.0, 255.0)).collect())
}

/// Clutter: sixty boxes of random grey, softened by a blur of 2 pixels.
fn clutter(w: usize, h: usize, seed: u64) -> opencv::Result<Vec<f32>> {
    let mut rng = Rng::new(seed, 0x636c_7574);
    let mut img = Mat::new_rows_cols_with_default(h as i32, w as i32, CV_32FC1, opencv::core::Scalar::all(120.0))?;
    for _ in 0..60 {
        let (x, y) = ((rng.uniform() * w as f64) as i32, (rng.uniform() * h as f64) as i32);
        let (bw, bh) = ((10.0 + 110.0 * rng.uniform()) as i32, (10.0 + 110.0 * rng.uniform()) as i32);
        let rect = opencv::core::Rect::new(x, y, bw, bh);
        imgproc::rectangle(&mut img, rect, opencv::core::Scalar::all(255.0 * rng.uniform()), -1, imgproc::LINE_8, 0)?;
    }
    let mut soft = Mat::default();
    imgproc::gaussian_blur(&img, &mut soft, Size::new(0, 0), 2.0, 2.0, opencv::core::BORDER_REFLECT)?;
    Ok(soft.data_typed::<f32>()?.to_vec())
}

#[cfg(test)]
mod tests {
    //! The exposure and the rolling shutter against the pinhole camera worked by hand: a board
    //! facing the camera squarely, sliding sideways at a constant speed, has its vertical edges
    //! at u = fx·(X + tx + v·t)/Z + cx, so a smear is fx·v·E/Z pixels long and a rolling
    //! shutter shifts row r by fx·v·(r + ½ − H/2)·ρ/Z. No helper of the renderer's is used to
    //! find where the edges should be.
    use super::*;

    const FX: f64 = 300.0;
    const Z: f64 = 1.47; // squares of 20.4 px: the edges fall at different sub-pixel phases
    const SPEED: f64 = 1.0; // m/s sideways: 204 px/s in the image

    struct Sliding {
        t0: Vector3<f64>,
    }

    impl Motion for Sliding {
        fn pose_at(&self, t_s: f64) -> Option<(Matrix3<f64>, Vector3<f64>)> {
            Some((Matrix3::identity(), self.t0 + Vector3::new(SPEED * t_s, 0.0, 0.0)))
        }
    }

    fn camera() -> Camera {
        Camera { width: 320, height: 240, fx: FX, fy: FX, cx: 159.5, cy: 119.5, dist: vec![0.0; 5], readout_ms: 0.0 }
    }

    fn board() -> Board {
        Board::parse("4x5", 0.1, false).unwrap()
    }

    /// The board's centre on the optical axis at t = 0.
    fn sliding() -> Sliding {
        let c = board().centre();
        Sliding { t0: Vector3::new(-c[0], -c[1], Z) }
    }

    /// Frame 0 (t = 0) through a camera of `exposure_ms` and `readout_ms`, noiseless, 8×8 rays
    /// a pixel (so a still edge is placed to 1/16 px), as grey levels row by row.
    fn frame(exposure_ms: f64, readout_ms: f64) -> Vec<f32> {
        let look = Look { noise: 0.0, exposure_ms, readout_ms, ..Look::default() };
        let mut r = Renderer::new(&camera(), board(), 8, &look).unwrap();
        let m = sliding();
        let shot = Shot { t_s: 0.0, pose: m.pose_at(0.0), occluder: None };
        let mut bgr = vec![0u8; 320 * 240 * 3];
        r.render(&shot, Some(&m), 0, 2, &mut bgr).unwrap();
        bgr.chunks_exact(3).map(|p| p[0] as f32).collect()
    }

    /// The board's inner vertical edges at t = 0 by hand, pixels: X = k·square, k = 0…cols−1.
    fn edges_at_rest() -> Vec<f64> {
        let (b, m) = (board(), sliding());
        (0..b.cols).map(|k| FX * (k as f64 * b.square_m + m.t0.x) / Z + 159.5).collect()
    }

    /// Image rows inside a row of squares (their board y at least 0.2 of a square from an edge).
    fn rows_inside_squares() -> Vec<usize> {
        let (b, m) = (board(), sliding());
        (0..240)
            .filter(|&r| {
                let y = ((r as f64 - 119.5) * Z / FX - m.t0.y) / b.square_m;
                y > -1.0 && y < b.rows as f64 && (0.2..0.8).contains(&(y - y.floor()))
            })
            .collect()
    }

    /// The centroid and variance (pixels, px²) of |∂I/∂x| along `row` within ±10 px of `near`:
    /// an edge's position and its spread.
    fn edge(grey: &[f32], row: usize, near: f64) -> (f64, f64) {
        let (mut w, mut m1, mut m2) = (0.0, 0.0, 0.0);
        for x in (near - 10.0).round() as usize..(near + 10.0).round() as usize {
            let g = (grey[row * 320 + x + 1] - grey[row * 320 + x]).abs() as f64;
            let at = x as f64 + 0.5;
            (w, m1, m2) = (w + g, m1 + g * at, m2 + g * at * at);
        }
        let mean = m1 / w;
        (mean, m2 / w - mean * mean)
    }

    /// An exposure of 40 ms smears each edge into a ramp fx·v·E/Z = 8.16 px long: the
    /// gradient's variance grows by L²/12 over a still frame's (a uniform smear convolved with
    /// the pixel). Within 2 %: the sub-instants (33 for 8.2 px) make the smear a comb whose
    /// variance is L²(1 − 1/K²)/12, 0.1 % short, and the u8 grey levels round by ½ in 200.
    #[test]
    fn the_smear_is_the_image_velocity_times_the_exposure() {
        let (still, smeared) = (frame(0.0, 0.0), frame(40.0, 0.0));
        let want = FX * SPEED * 0.040 / Z;
        let rows = rows_inside_squares();
        assert!(rows.len() > 50, "{} rows inside squares", rows.len());
        for u in edges_at_rest() {
            let var = |g: &[f32]| rows.iter().map(|&r| edge(g, r, u).1).sum::<f64>() / rows.len() as f64;
            let length = (12.0 * (var(&smeared) - var(&still))).sqrt();
            assert!((length / want - 1.0).abs() < 0.02, "edge at {u:.2} px: smear {length:.3} px, want {want:.3}");
        }
    }

    /// A 25 ms readout of 240 rows shears the sliding board: row r is seen (r + ½ − 120)·ρ
    /// later than the middle, so its edges sit fx·v·ρ/Z = 0.0868 px further per row, 20.8 px
    /// over the frame. The slope of the edges' place against the row, fitted over ~90 rows,
    /// within 1 %; each row's place within 0.07 px of the hand's (8×8 rays place a still
    /// edge to 1/16 px).
    #[test]
    fn a_rolling_shutter_shears_a_sideways_moving_board() {
        let grey = frame(0.0, 25.0);
        let per_row = FX * SPEED * (0.025 / 240.0) / Z;
        let rows = rows_inside_squares();
        for u in edges_at_rest() {
            let points: Vec<(f64, f64)> =
                rows.iter().map(|&r| (r as f64, edge(&grey, r, u + per_row * (r as f64 + 0.5 - 120.0)).0)).collect();
            for &(r, x) in &points {
                let want = u + per_row * (r + 0.5 - 120.0);
                assert!((x - want).abs() < 0.07, "edge {u:.2} px, row {r}: at {x:.3} px, want {want:.3}");
            }
            let n = points.len() as f64;
            let (mr, mx) = (points.iter().map(|p| p.0).sum::<f64>() / n, points.iter().map(|p| p.1).sum::<f64>() / n);
            let slope = points.iter().map(|p| (p.0 - mr) * (p.1 - mx)).sum::<f64>()
                / points.iter().map(|p| (p.0 - mr).powi(2)).sum::<f64>();
            assert!((slope / per_row - 1.0).abs() < 0.01, "edge {u:.2} px: shear {slope:.5} px/row, want {per_row:.5}");
        }
    }

    /// With both, the frame's time is the middle of its middle row's exposure: the smeared,
    /// sheared edges, extrapolated to the image's middle (between rows 119 and 120), are where
    /// the board is at t = 0, within 0.03 px, where the start of the exposure would be 4 px
    /// off and the first row's instant 10 px.
    #[test]
    fn a_frame_shows_its_truth_pose_at_the_middle_of_the_middle_row() {
        let grey = frame(40.0, 25.0);
        let per_row = FX * SPEED * (0.025 / 240.0) / Z;
        let rows = rows_inside_squares();
        for u in edges_at_rest() {
            // Each row's edge moved back to the middle row's instant, then averaged.
            let at_middle = rows.iter().map(|&r| edge(&grey, r, u).0 - per_row * (r as f64 + 0.5 - 120.0)).sum::<f64>()
                / rows.len() as f64;
            assert!((at_middle - u).abs() < 0.03, "edge at {u:.3} px at t = 0; the frame shows it at {at_middle:.3}");
        }
    }

    /// A still frame (no motion given, or a camera without exposure or readout) is the same
    /// image as before either existed, byte for byte.
    #[test]
    fn a_camera_without_exposure_renders_as_before() {
        let look = Look { noise: 0.0, ..Look::default() };
        let m = sliding();
        let shot = Shot { t_s: 0.0, pose: m.pose_at(0.0), occluder: None };
        let render = |motion: Option<&dyn Motion>| {
            let mut r = Renderer::new(&camera(), board(), 2, &look).unwrap();
            let mut bgr = vec![0u8; 320 * 240 * 3];
            r.render(&shot, motion, 0, 1, &mut bgr).unwrap();
            bgr
        };
        assert!(render(None) == render(Some(&m)));
        assert!(frame(0.0, 0.0) != frame(40.0, 0.0), "an exposure changes nothing");
    }

    /// The sun by hand, on a board facing the camera at rest (frame 0, no noise): a point of
    /// the print maps to pixel u = fx·(x·sq + t0x)/Z + cx. The middle of a white square in the
    /// shadow is `shade` × 200 plus the glare's tail there; a lit white one far from the glare
    /// is 200; the black square under the glare's centre is 22 plus its peak; each times the
    /// exposure's error at t = 0.
    #[test]
    fn the_sun_shades_and_glares_where_the_hand_says() {
        let look = Look { noise: 0.0, lighting: Lighting::Sun, ..Look::default() };
        let (b, m) = (board(), sliding());
        let sun = Sun::afternoon(b.cols as f64, b.rows as f64);
        let mut r = Renderer::new(&camera(), b, 4, &look).unwrap();
        let shot = Shot { t_s: 0.0, pose: m.pose_at(0.0), occluder: None };
        let mut bgr = vec![0u8; 320 * 240 * 3];
        r.render(&shot, None, 0, 1, &mut bgr).unwrap();
        let at = |x: f64, y: f64| {
            let (u, v) = (FX * (x * b.square_m + m.t0.x) / Z + 159.5, FX * (y * b.square_m + m.t0.y) / Z + 119.5);
            bgr[(v.round() as usize * 320 + u.round() as usize) * 3] as f32
        };
        let k = sun.exposure_error(0.0);
        // Square (3, 4) is white ((3 + 4) odd), beyond the edge 0.8x + 0.6y > c.
        let (x, y) = (3.5, 4.5);
        assert!(0.8 * x + 0.6 * y > sun.edge[2]);
        let [gx, gy, gs] = sun.glare;
        let tail = sun.glare_peak * (-((x - gx).powi(2) + (y - gy).powi(2)) / (2.0 * gs * gs)).exp() as f32;
        let want = k * (200.0 * sun.shade + tail);
        assert!((at(x, y) - want).abs() <= 1.0, "shadowed white {} against {want}", at(x, y));
        // The lit white square (−1, 4), far from the glare, is 200 · k; the glare's centre
        // saturates.
        let lit_tail = sun.glare_peak * (-((-0.5 - gx).powi(2) + (4.5 - gy).powi(2)) / (2.0 * gs * gs)).exp() as f32;
        assert!(0.8 * -0.5 + 0.6 * 4.5 < sun.edge[2] && lit_tail < 0.5);
        assert!((at(-0.5, 4.5) - k * (200.0 + lit_tail)).abs() <= 1.0, "lit white {}", at(-0.5, 4.5));
        // At the glare's centre the ink is black ((1 + 1) even) and the sheen adds to it.
        assert!((at(gx, gy) - k * (22.0 + sun.glare_peak)).abs() <= 1.0, "glare on black {}", at(gx, gy));
    }

    /// The exposure's error against the lag integrated step by step: dL_e/dt = (L − L_e)/τ
    /// from a minute before, by Euler steps of 0.1 ms; the closed form agrees to 1e-4 in log
    /// brightness at every second of a minute, and the picture does brighten and darken
    /// (by more than 10 % somewhere).
    #[test]
    fn the_auto_exposure_lags_the_sky_as_a_first_order_loop() {
        let sun = Sun::afternoon(4.0, 5.0);
        let sky = |t: f64| sun.sky.iter().map(|&(a, p)| a * (std::f64::consts::TAU * t / p).sin()).sum::<f64>();
        let (dt, mut t, mut exposure) = (1e-4, -60.0, sky(-60.0));
        let mut widest = 0.0f64;
        for second in 0..=60 {
            while t < second as f64 - 1e-9 {
                exposure += dt * (sky(t) - exposure) / sun.lag_s;
                t += dt;
            }
            let want = sky(t) - exposure;
            let got = (sun.exposure_error(t) as f64).ln();
            assert!((got - want).abs() < 1e-4, "t {t:.1} s: log error {got:.5}, integrated {want:.5}");
            widest = widest.max(want.abs());
        }
        assert!(widest > 0.1f64.ln_1p(), "the sky never moved the picture: {widest}");
    }

    #[test]
    fn a_shutter_that_does_not_fit_its_frame_is_refused() {
        use crate::synthetic::sequence::check_shutter;
        assert!(check_shutter(8.0, 25.0, 30.0).is_ok());
        let (name, why) = check_shutter(8.0, 40.0, 30.0).unwrap_err();
        assert_eq!(name, "readout_ms");
        assert!(why.contains("33.3 ms"), "{why}");
        assert_eq!(check_shutter(-1.0, 0.0, 30.0).unwrap_err().0, "exposure_ms");
        assert_eq!(check_shutter(f64::NAN, 0.0, 30.0).unwrap_err().0, "exposure_ms");
        let look = Look { exposure_ms: -2.0, ..Look::default() };
        assert!(Renderer::new(&camera(), board(), 1, &look).err().unwrap().contains("exposure -2 ms"));
    }
}
