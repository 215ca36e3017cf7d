//! An exact renderer of a chessboard seen through a camera model, lens distortion included:
//! every pixel is the average of supersampled rays, each traced back through the inverse of
//! the distortion (OpenCV's `undistortPoints`, once, at start-up) to the board plane. The
//! poses it renders are exact, so what the pipeline measures can be checked against them.

use nalgebra::{Matrix3, Vector3};
use opencv::core::{Mat, Point2f, Vector};

use crate::board::Board;
use crate::camera::Camera;

const BLACK: f32 = 25.0;
const WHITE: f32 = 225.0;
/// The white border around the squares, in squares: detectors need one.
const MARGIN_SQUARES: f64 = 0.8;

pub struct Renderer {
    pub width: u32,
    pub height: u32,
    board: Board,
    ss: usize,
    /// Normalised, undistorted ray directions (x/z, y/z), `ss²` per pixel, row-major.
    rays: Vec<[f32; 2]>,
    /// The background's grey level per pixel, computed once (it has sines in it).
    background: Vec<f32>,
}

impl Renderer {
    /// `supersample`: samples per pixel side (2 → 4 samples per pixel).
    pub fn new(camera: &Camera, board: Board, supersample: usize) -> Result<Renderer, String> {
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
        let background = (0..w * h).map(|p| background(p % w, p / w)).collect();
        Ok(Renderer { width: camera.width, height: camera.height, board, ss, rays, background })
    }

    /// Bytes of one BGR frame.
    pub fn frame_bytes(&self) -> usize {
        self.width as usize * self.height as usize * 3
    }

    /// Renders T_camera_board into `bgr` (rows of `width * 3` bytes). `noise` is the σ of
    /// additive grey-level noise, seeded by `seed` so that a frame renders the same every time.
    pub fn render(&self, r: &Matrix3<f64>, t: &Vector3<f64>, noise: f32, seed: u64, bgr: &mut [u8]) {
        // The ray d = (x, y, 1) meets the board plane n·(s d - t) = 0 at s = n·t / n·d; the hit
        // in board coordinates is (ex·(s d - t), ey·(s d - t)). Board coordinates are in
        // squares, so the square index is a floor. f64 throughout: the renderer is the truth.
        let n = r.column(2).into_owned();
        let sq = self.board.square_m;
        let ex = r.column(0).into_owned() / sq;
        let ey = r.column(1).into_owned() / sq;
        let n_dot_t = n.dot(t);
        let (ex_t, ey_t) = (ex.dot(t), ey.dot(t));
        let (x_hi, y_hi) = (self.board.cols as f64, self.board.rows as f64);
        let m = MARGIN_SQUARES;
        let per_pixel = self.ss * self.ss;
        let w = self.width as usize;
        for (p, px) in bgr.chunks_exact_mut(3).enumerate().take(w * self.height as usize) {
            let mut acc = 0.0f32;
            let bg = self.background[p];
            for ray in &self.rays[p * per_pixel..(p + 1) * per_pixel] {
                let (dx, dy) = (ray[0] as f64, ray[1] as f64);
                let denom = n.x * dx + n.y * dy + n.z;
                let s = if denom.abs() > 1e-12 { n_dot_t / denom } else { -1.0 };
                acc += if s <= 0.0 {
                    bg
                } else {
                    let bx = s * (ex.x * dx + ex.y * dy + ex.z) - ex_t;
                    let by = s * (ey.x * dx + ey.y * dy + ey.z) - ey_t;
                    if bx >= -1.0 && bx < x_hi && by >= -1.0 && by < y_hi {
                        // Black where the square indices sum to an even number: the square
                        // diagonally outside the origin corner (-1, -1) is black, as DESIGN.md says.
                        let even = (bx.floor() as i64 + by.floor() as i64) % 2 == 0;
                        if even { BLACK } else { WHITE }
                    } else if bx >= -1.0 - m && bx < x_hi + m && by >= -1.0 - m && by < y_hi + m {
                        WHITE
                    } else {
                        bg
                    }
                };
            }
            let mut v = acc / per_pixel as f32;
            if noise > 0.0 {
                v += noise * gaussian(seed, p as u64);
            }
            let b = v.round().clamp(0.0, 255.0) as u8;
            px.copy_from_slice(&[b, b, b]);
        }
    }
}

/// A smooth, structured grey background, so that the board is not alone on a flat field.
fn background(x: usize, y: usize) -> f32 {
    let (x, y) = (x as f32, y as f32);
    110.0 + 25.0 * (x * 0.021).sin() * (y * 0.017).cos() + 10.0 * ((x + y) * 0.005).sin()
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
