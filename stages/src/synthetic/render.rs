//! An exact renderer of a chessboard seen through a camera model, lens distortion included:
//! every pixel is the average of supersampled rays, each traced back through the inverse of
//! the distortion (OpenCV's `undistortPoints`, once, at start-up) to the board plane. The
//! poses it renders are exact, so what the pipeline measures can be checked against them.
//! The rest of the picture (background, lighting, occluders, blur, noise) is the [`Look`].

use nalgebra::{Matrix3, Vector3};
use opencv::core::{Mat, Point2f, Size, Vector, CV_32FC1};
use opencv::imgproc;
use opencv::prelude::*;

use crate::maths::rng::Rng;
use crate::synthetic::trajectory::Shot;
use crate::vision::board::Board;
use crate::vision::camera::Camera;

/// The white border around the squares, in squares: detectors need one.
const MARGIN_SQUARES: f64 = 0.8;

pub const BACKGROUNDS: &[&str] = &["smooth", "grass", "clutter"];
pub const LIGHTINGS: &[&str] = &["even", "dim", "low-contrast", "uneven"];

/// How the picture looks, apart from the board's geometry.
#[derive(Debug, Clone, PartialEq)]
pub struct Look {
    /// `smooth` (gentle shading), `grass` (fine high-contrast texture, the classic detector's
    /// worst case) or `clutter` (blurred boxes, like a lab or a street).
    pub background: String,
    /// `even`, `dim`, `low-contrast` or `uneven` (a strong brightness gradient across the view).
    pub lighting: String,
    /// σ of a Gaussian blur, pixels (0: none): defocus or motion.
    pub blur_px: f64,
    /// σ of additive sensor noise, grey levels.
    pub noise: f32,
    pub seed: u64,
}

impl Default for Look {
    fn default() -> Self {
        Look { background: "smooth".into(), lighting: "even".into(), blur_px: 0.0, noise: 2.0, seed: 1 }
    }
}

/// Grey levels of the board's black and white squares, and the gradient across the image.
struct Light {
    black: f32,
    white: f32,
    gradient: f32,
}

impl Light {
    fn parse(s: &str) -> Result<Light, String> {
        Ok(match s {
            "even" => Light { black: 25.0, white: 225.0, gradient: 0.0 },
            "dim" => Light { black: 12.0, white: 70.0, gradient: 0.0 },
            "low-contrast" => Light { black: 95.0, white: 160.0, gradient: 0.0 },
            "uneven" => Light { black: 25.0, white: 225.0, gradient: 0.7 },
            other => return Err(format!("lighting `{other}`: expected one of {}", LIGHTINGS.join(", "))),
        })
    }
}

pub struct Renderer {
    pub width: u32,
    pub height: u32,
    optics: Optics,
    blur_px: f64,
    noise: f32,
    seed: u64,
    /// Grey levels of the frame being made, and the blurred copy: reused frame to frame.
    grey: Mat,
    blurred: Mat,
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
        opencv::calib3d::undistort_points(&pts, &mut out, &camera.matrix(), &camera.dist_mat(), &Mat::default(), &Mat::default())
            .map_err(|e| format!("undistortPoints: {}", e.message))?;
        let rays = out.iter().map(|p| [p.x, p.y]).collect();
        let light = Light::parse(&look.lighting)?;
        let background = background(&look.background, w, h, look.seed)?;
        let zeros = || Mat::zeros(h as i32, w as i32, CV_32FC1).and_then(|m| m.to_mat()).map_err(|e| e.message);
        if !(look.blur_px.is_finite() && (0.0..=20.0).contains(&look.blur_px)) {
            return Err(format!("blur {}: expected a σ of 0 to 20 pixels", look.blur_px));
        }
        if !(look.noise.is_finite() && (0.0..=100.0).contains(&look.noise)) {
            return Err(format!("noise {}: expected a σ of 0 to 100 grey levels", look.noise));
        }
        Ok(Renderer {
            width: camera.width,
            height: camera.height,
            optics: Optics { board, width: w, ss, rays, background, light, texture: texture(&board)? },
            blur_px: look.blur_px,
            noise: look.noise,
            seed: look.seed,
            grey: zeros()?,
            blurred: zeros()?,
        })
    }

    /// Renders frame `index` of a script into `bgr` (rows of `width * 3` bytes), on `threads`
    /// threads. Noise is seeded by the look's seed and `index`: a frame renders the same every time.
    pub fn render(&mut self, shot: &Shot, index: u64, threads: usize, bgr: &mut [u8]) -> Result<(), String> {
        let w = self.width as usize;
        let grey: &mut [f32] = self.grey.data_typed_mut().map_err(|e| e.message)?;
        let rows_per = (self.height as usize).div_ceil(threads.max(1));
        let scene = Scene::new(&self.optics, shot);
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
        let src = if self.blur_px > 0.0 {
            imgproc::gaussian_blur(&self.grey, &mut self.blurred, Size::new(0, 0), self.blur_px, self.blur_px, opencv::core::BORDER_REFLECT)
                .map_err(|e| format!("blur: {}", e.message))?;
            &self.blurred
        } else {
            &self.grey
        };
        let grey: &[f32] = src.data_typed().map_err(|e| e.message)?;
        let seed = self.seed.wrapping_mul(0x2545_F491_4F6C_DD1D) ^ index;
        for (p, (px, v)) in bgr.chunks_exact_mut(3).zip(grey).enumerate() {
            let mut v = *v;
            if self.noise > 0.0 {
                v += self.noise * gaussian(seed, p as u64);
            }
            let b = v.round().clamp(0.0, 255.0) as u8;
            px.copy_from_slice(&[b, b, b]);
        }
        Ok(())
    }
}

/// One frame's geometry, precomputed for the ray loop.
struct Scene<'a> {
    r: &'a Optics,
    shot: &'a Shot,
    /// Board plane normal, and the board axes scaled to squares.
    n: Vector3<f64>,
    ex: Vector3<f64>,
    ey: Vector3<f64>,
    n_dot_t: f64,
    ex_t: f64,
    ey_t: f64,
}

impl<'a> Scene<'a> {
    fn new(r: &'a Optics, shot: &'a Shot) -> Scene<'a> {
        let (rot, t) = shot.pose.unwrap_or((Matrix3::identity(), Vector3::new(0.0, 0.0, -1.0)));
        let sq = r.board.square_m;
        let n = rot.column(2).into_owned();
        let ex = rot.column(0).into_owned() / sq;
        let ey = rot.column(1).into_owned() / sq;
        Scene { r, shot, n_dot_t: n.dot(&t), ex_t: ex.dot(&t), ey_t: ey.dot(&t), n, ex, ey }
    }

    /// Grey levels of the pixels from `first` on, as many as `out` holds.
    fn trace(&self, first: usize, out: &mut [f32]) {
        let r = self.r;
        let per_pixel = r.ss * r.ss;
        let w = r.width;
        for (k, v) in out.iter_mut().enumerate() {
            let p = first + k;
            let bg = r.background[p];
            let mut acc = 0.0f32;
            for ray in &r.rays[p * per_pixel..(p + 1) * per_pixel] {
                acc += self.sample(ray, bg);
            }
            let gain = 1.0 + r.light.gradient * ((p % w) as f32 / w as f32 - 0.5);
            *v = gain * acc / per_pixel as f32;
        }
    }

    /// What one ray sees. The ray d = (x, y, 1) meets the board plane n·(s d - t) = 0 at
    /// s = n·t / n·d; the hit in board coordinates is (ex·(s d - t), ey·(s d - t)), in squares,
    /// so the square index is a floor. f64 throughout: the renderer is the truth.
    fn sample(&self, ray: &[f32; 2], bg: f32) -> f32 {
        if self.shot.pose.is_none() {
            return bg;
        }
        let (dx, dy) = (ray[0] as f64, ray[1] as f64);
        let n = &self.n;
        let denom = n.x * dx + n.y * dy + n.z;
        let s = if denom.abs() > 1e-12 { self.n_dot_t / denom } else { -1.0 };
        if s <= 0.0 {
            return bg;
        }
        let bx = s * (self.ex.x * dx + self.ex.y * dy + self.ex.z) - self.ex_t;
        let by = s * (self.ey.x * dx + self.ey.y * dy + self.ey.z) - self.ey_t;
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
        if bx >= -1.0 && bx < x_hi && by >= -1.0 && by < y_hi {
            if let Some((texels, width)) = &self.r.texture {
                let (u, v) = (((bx + 1.0) * TEXTURE_PX as f64) as usize, ((by + 1.0) * TEXTURE_PX as f64) as usize);
                let t = texels.get(v * width + u).copied().unwrap_or(255) as f32 / 255.0;
                return light.black + (light.white - light.black) * t;
            }
            // Black where the square indices sum to an even number: the square diagonally
            // outside the origin corner (-1, -1) is black, as DESIGN.md says.
            let even = (bx.floor() as i64 + by.floor() as i64) % 2 == 0;
            if even { light.black } else { light.white }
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
fn background(kind: &str, w: usize, h: usize, seed: u64) -> Result<Vec<f32>, String> {
    match kind {
        "smooth" => Ok((0..w * h).map(|p| smooth(p % w, p / w)).collect()),
        "grass" => grass(w, h, seed).map_err(|e| format!("grass background: {}", e.message)),
        "clutter" => clutter(w, h, seed).map_err(|e| format!("clutter background: {}", e.message)),
        other => Err(format!("background `{other}`: expected one of {}", BACKGROUNDS.join(", "))),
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
    let mut rng = Rng::new(seed, 0x6772_6173_73);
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
        imgproc::line(&mut img, opencv::core::Point::new(x as i32, y as i32), end, opencv::core::Scalar::all(80.0 * rng.normal()), 1, imgproc::LINE_8, 0)?;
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
