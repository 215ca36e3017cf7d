//! Sub-pixel refinement of a chessboard's corners, three ways, measured side by side in
//! `posewatch bench vision` (BENCHMARKS.md, "Vision: corner refinement"):
//!
//! - `subpix`: OpenCV's cornerSubPix (every gradient in the window is orthogonal to the
//!   line from the corner), in a window of 0.4 of the smallest square.
//! - `symmetry`: a checkerboard corner is point-symmetric, I(c + d) = I(c − d), and no other
//!   point near it is. Gauss–Newton on Σ (I(c + d) − I(c − d))² over a disc of half a square
//!   (after Schöps et al., CVPR 2020, without their homography: within half a square the
//!   perspective's departure from an affine map is far below the noise).
//! - `model`: the window's pixels fitted by a blurred corner, I = a + b·tanh(d₁/s)·tanh(d₂/s),
//!   dᵢ the signed distance to each of the two edges through the corner: 7 parameters (the
//!   corner, the edges' two angles, offset, gain, blur) by Levenberg–Marquardt. The edges
//!   start along the lattice, from the neighbouring corners. It uses every pixel of the disc
//!   as evidence with its own noise, where cornerSubPix weighs each by its gradient.
//!
//! The two fits each give a corner its standard deviation in pixels, from the curvature of
//! its cost and the noise left in its residuals: the solver weighs corners by it. The model's
//! is calibrated (tested); the symmetry fit's is 2–3× small, its Jacobian being made of noisy
//! gradients, and serves as a relative weight only. cornerSubPix gives none (0). Both fits start from cornerSubPix's answer and keep it where they fail
//! (too near the image's edge, the fit running off, no contrast).

use nalgebra::{Matrix2, SMatrix, SVector, Vector2};
use opencv::core::{Mat, Point2f, Size, TermCriteria, Vector, CV_8UC1};
use opencv::imgproc;
use opencv::prelude::*;

use super::cv;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Refiner {
    Subpix,
    Symmetry,
    Model,
}

impl Refiner {
    /// What `pose`, `calibrate`, the study and the detect stage use unless told otherwise:
    /// the most accurate on the renderer's truth (BENCHMARKS.md).
    pub const DEFAULT: Refiner = Refiner::Model;

    /// The refinement as [`REFINERS`] names it.
    pub fn name(self) -> &'static str {
        REFINERS.iter().find(|(_, r)| *r == self).map_or("?", |(w, _)| w)
    }
}

/// Each refinement as a graph file and the command line name it; the first is
/// [`Refiner::DEFAULT`].
pub const REFINERS: &[(&str, Refiner)] =
    &[("model", Refiner::Model), ("symmetry", Refiner::Symmetry), ("subpix", Refiner::Subpix)];

/// How far from the corner the two fits look, as a share of the smallest square: the next
/// edges of the lattice are a square away (less under foreshortening), so half a square sees
/// only the two edges through the corner. The disc stops at 7 px: a fit's time goes with its
/// pixels, and on big squares more of them buy little (1 m band, 0.011 px of corner error at
/// 10 px, 0.014 at 7, for 317 pixels against 154; BENCHMARKS.md).
const REACH_OF_SQUARE: f32 = 0.5;
const REACH_MIN_PX: f64 = 2.0;
const REACH_MAX_PX: f64 = 7.0;

/// The softest a modelled edge may be: a pixel averages the light over its area, so even a
/// perfectly sharp edge spreads over a unit box (σ 0.29 px), whose tanh is ≈ 0.36 px wide.
/// Sharper, the model is a step between pixel centres, and the corner slides freely between
/// them (seen on an axis-aligned board at 1 m: σ of 10⁴ px).
const SOFTEST_EDGE_PX: f64 = 0.36;

/// A fit whose edges turned further than this from the lattice's (rad) has fitted something
/// else, and is refused.
const MAX_TURN_RAD: f64 = 0.35;

/// A fitted corner as uncertain as this (px) is no better than cornerSubPix's, and is refused.
const MAX_SIGMA_PX: f64 = 0.5;

/// A corner whose fit was refused keeps cornerSubPix's answer, whose error is 2.5× the fit's
/// at the median on the renderer's truth (BENCHMARKS.md): it weighs as that.
const REFUSED_SIGMA_RATIO: f32 = 2.5;

/// Refines `corners` in `gray` (8-bit, one channel): a whole chessboard in lattice order,
/// `cols` corners a row. `half` is cornerSubPix's half-window, `square_px` the smallest
/// square. Each corner's standard deviation, pixels, goes to `sigma` (0: not known).
pub fn refine(
    refiner: Refiner,
    gray: &Mat,
    corners: &mut Vector<Point2f>,
    cols: usize,
    square_px: f32,
    half: i32,
    sigma: &mut Vec<f32>,
) -> Result<(), String> {
    let criteria =
        TermCriteria::new(opencv::core::TermCriteria_EPS + opencv::core::TermCriteria_COUNT, 30, 0.001).map_err(cv)?;
    imgproc::corner_sub_pix(gray, corners, Size::new(half, half), Size::new(-1, -1), criteria).map_err(cv)?;
    sigma.clear();
    sigma.resize(corners.len(), 0.0);
    if refiner == Refiner::Subpix {
        return Ok(());
    }
    let image = Grey::of(gray)?;
    let reach = ((REACH_OF_SQUARE * square_px) as f64).clamp(REACH_MIN_PX, REACH_MAX_PX);
    for k in 0..corners.len() {
        let p = corners.get(k).map_err(cv)?;
        let c = Vector2::new(p.x as f64, p.y as f64);
        if !image.holds(c, reach + 2.0) {
            continue;
        }
        let fitted = match refiner {
            Refiner::Symmetry => symmetry(&image, c, reach),
            Refiner::Model => {
                let (u, v) = lattice_directions(corners, cols, k)?;
                model(&image, c, reach, u, v)
            }
            Refiner::Subpix => None,
        };
        if let Some((c, s)) = fitted.filter(|(_, s)| *s < MAX_SIGMA_PX) {
            corners.set(k, Point2f::new(c.x as f32, c.y as f32)).map_err(cv)?;
            sigma[k] = s as f32;
        }
    }
    if let Some(median) = median_sigma(sigma) {
        let refused = REFUSED_SIGMA_RATIO * median;
        sigma.iter_mut().filter(|s| **s == 0.0).for_each(|s| *s = refused);
    }
    Ok(())
}

/// The median of the known σs (finite and positive), or None if none is known.
pub fn median_sigma(sigma: &[f32]) -> Option<f32> {
    let mut known: heapless::Vec<f32, { crate::messages::MAX_CORNERS }> =
        sigma.iter().copied().filter(|s| s.is_finite() && *s > 0.0).collect();
    known.sort_unstable_by(f32::total_cmp);
    known.get(known.len() / 2).copied()
}

/// An 8-bit grey image, read in place, with bilinear samples.
struct Grey<'a> {
    px: &'a [u8],
    stride: usize,
    w: usize,
    h: usize,
}

impl<'a> Grey<'a> {
    fn of(m: &'a Mat) -> Result<Grey<'a>, String> {
        if m.typ() != CV_8UC1 || m.rows() < 2 || m.cols() < 2 {
            return Err(format!(
                "corner refinement: expected an 8-bit grey image, got type {} of {}x{}",
                m.typ(),
                m.cols(),
                m.rows()
            ));
        }
        let (w, h, stride) = (m.cols() as usize, m.rows() as usize, m.step1(0).map_err(cv)?);
        // SAFETY: an 8-bit Mat of h rows holds (h - 1) strides and one row of w bytes from
        // its data pointer; the slice borrows `m`, which outlives it and is not written.
        let px = unsafe { std::slice::from_raw_parts(m.data(), (h - 1) * stride + w) };
        Ok(Grey { px, stride, w, h })
    }

    /// True if every bilinear sample within `r` of `c` is inside the image.
    fn holds(&self, c: Vector2<f64>, r: f64) -> bool {
        c.x - r >= 0.0 && c.y - r >= 0.0 && c.x + r < (self.w - 1) as f64 && c.y + r < (self.h - 1) as f64
    }

    /// The bilinear value at (x, y) and its gradient.
    #[inline]
    fn sample(&self, x: f64, y: f64) -> (f64, f64, f64) {
        let (x0, y0) = (x.floor(), y.floor());
        let (fx, fy) = (x - x0, y - y0);
        let k = y0 as usize * self.stride + x0 as usize;
        let p = |k: usize| self.px[k] as f64;
        let (p00, p10, p01, p11) = (p(k), p(k + 1), p(k + self.stride), p(k + self.stride + 1));
        let top = p00 + fx * (p10 - p00);
        let bottom = p01 + fx * (p11 - p01);
        let gx = (1.0 - fy) * (p10 - p00) + fy * (p11 - p01);
        (top + fy * (bottom - top), gx, bottom - top)
    }

    #[inline]
    fn pixel(&self, x: usize, y: usize) -> f64 {
        self.px[y * self.stride + x] as f64
    }
}

/// Gauss–Newton on the point-symmetry cost over the half-disc of offsets (d and −d are one
/// pair). Returns the corner and its σ, or None if it ran off or the disc has no structure.
fn symmetry(image: &Grey, start: Vector2<f64>, reach: f64) -> Option<(Vector2<f64>, f64)> {
    let r = reach.floor() as i32;
    let mut c = start;
    let mut last = (Matrix2::zeros(), 0.0, 0usize);
    for _ in 0..20 {
        let (mut h, mut g, mut sse, mut n) = (Matrix2::<f64>::zeros(), Vector2::<f64>::zeros(), 0.0, 0usize);
        for dy in 0..=r {
            for dx in -r..=r {
                if (dy == 0 && dx <= 0) || ((dx * dx + dy * dy) as f64) > reach * reach {
                    continue;
                }
                let (ox, oy) = (dx as f64, dy as f64);
                let (a, ax, ay) = image.sample(c.x + ox, c.y + oy);
                let (b, bx, by) = image.sample(c.x - ox, c.y - oy);
                let res = a - b;
                let j = Vector2::new(ax - bx, ay - by);
                h += j * j.transpose();
                g += j * res;
                sse += res * res;
                n += 1;
            }
        }
        last = (h, sse, n);
        let step = -h.try_inverse()? * g;
        if !step.iter().all(|v| v.is_finite()) {
            return None;
        }
        c += step.map(|v| v.clamp(-0.5, 0.5));
        if (c - start).norm() > 0.5 * reach || !image.holds(c, reach + 1.0) {
            return None;
        }
        if step.norm() < 1e-3 {
            break;
        }
    }
    let (h, sse, n) = last;
    corner_sigma(h.try_inverse()?, sse, n, 2).map(|s| (c, s))
}

/// σ of a corner from the inverse of its normal matrix (the corner's 2×2 block) and the
/// noise its residuals leave: √(mean of the two variances).
fn corner_sigma(inverse: Matrix2<f64>, sse: f64, n: usize, params: usize) -> Option<f64> {
    if n <= params {
        return None;
    }
    let noise = sse / (n - params) as f64;
    let s = (0.5 * (inverse[(0, 0)] + inverse[(1, 1)]) * noise).sqrt();
    (s.is_finite() && s > 0.0).then_some(s)
}

/// The directions of the lattice's row and column at corner `k`, from its neighbours.
fn lattice_directions(
    corners: &Vector<Point2f>,
    cols: usize,
    k: usize,
) -> Result<(Vector2<f64>, Vector2<f64>), String> {
    let n = corners.len();
    let at = |i: usize| corners.get(i).map(|p| Vector2::new(p.x as f64, p.y as f64)).map_err(cv);
    let (i, j) = (k % cols, k / cols);
    let rows = n / cols;
    let along = |prev: Option<usize>, next: Option<usize>| -> Result<Vector2<f64>, String> {
        match (prev, next) {
            (Some(a), Some(b)) => Ok(at(b)? - at(a)?),
            (None, Some(b)) => Ok(at(b)? - at(k)?),
            (Some(a), None) => Ok(at(k)? - at(a)?),
            (None, None) => Ok(Vector2::zeros()),
        }
    };
    let u = along((i > 0).then(|| k - 1), (i + 1 < cols).then(|| k + 1))?;
    let v = along((j > 0).then(|| k - cols), (j + 1 < rows).then(|| k + cols))?;
    Ok((u, v))
}

/// Parameters of the corner model: cx, cy, θ₁, θ₂ (each edge's direction), a, b, s.
type Params = SVector<f64, 7>;

/// The largest disc of pixels a fit reads: 2·REACH_MAX_PX + 1 on a side.
const MAX_PIXELS: usize = (2 * REACH_MAX_PX as usize + 1) * (2 * REACH_MAX_PX as usize + 1);

/// A disc's pixels: x, y and grey level.
type Disc = heapless::Vec<[f64; 3], MAX_PIXELS>;

/// A blurred edge's profile across it, tanh, as 1 − 2/(e²ˣ + 1): one exponential, where
/// the library's tanh costs a third of the fit's time.
#[inline]
fn edge(x: f64) -> f64 {
    1.0 - 2.0 / ((2.0 * x).exp() + 1.0)
}

/// The model at parameters `p` over the disc: its sum of squared residuals, JᵀJ's diagonal
/// into `h` (the rest zero) and Jᵀr into `g`.
///
/// The diagonal only, on purpose, measured: until 2026-12 this summed JᵀJ with nalgebra's
/// `syger` (which writes the lower triangle) and then mirrored the empty upper one over it,
/// so the fit has always run on the diagonal, and every accuracy figure in BENCHMARKS.md
/// was made so. With the whole JᵀJ, the fit reaches the tanh model's own minimum, which is
/// farther from the renderer's true corners (`bench vision --only refine`, corner p95 at
/// 2 m 0.077 px against 0.066, at 4 m 0.098 against 0.085; the noisy band unchanged): the
/// tanh edge is not the lens's blur, and twelve diagonal steps from cornerSubPix's answer
/// stop short of its bias. Each corner's σ is from this diagonal too; the test below holds
/// it to the corners' true error.
fn model_pass(p: &Params, disc: &Disc, h: &mut SMatrix<f64, 7, 7>, g: &mut Params) -> f64 {
    let (s1, c1) = p[2].sin_cos();
    let (s2, c2) = p[3].sin_cos();
    let (a, b, inv_s) = (p[4], p[5], 1.0 / p[6]);
    let mut sse = 0.0;
    let (mut jj, mut jr) = (Params::zeros(), Params::zeros());
    for &[x, y, i] in disc {
        let (dx, dy) = (x - p[0], y - p[1]);
        // Signed distance to each edge: the normal of direction θ is (−sin θ, cos θ).
        let (d1, d2) = (-dx * s1 + dy * c1, -dx * s2 + dy * c2);
        let (t1, t2) = (edge(d1 * inv_s), edge(d2 * inv_s));
        let (k1, k2) = (b * (1.0 - t1 * t1) * t2 * inv_s, b * t1 * (1.0 - t2 * t2) * inv_s);
        let j = Params::from([
            k1 * s1 + k2 * s2,
            -k1 * c1 - k2 * c2,
            k1 * (-dx * c1 - dy * s1),
            k2 * (-dx * c2 - dy * s2),
            1.0,
            t1 * t2,
            -(k1 * d1 + k2 * d2) * inv_s,
        ]);
        let r = i - a - b * t1 * t2;
        sse += r * r;
        jj += j.component_mul(&j);
        jr += r * j;
    }
    *h = SMatrix::from_diagonal(&jj);
    *g = jr;
    sse
}

/// Levenberg–Marquardt of the corner model over the pixels of a disc around `start`, with
/// the edges starting along the lattice directions `u` and `v`.
fn model(
    image: &Grey,
    start: Vector2<f64>,
    reach: f64,
    u: Vector2<f64>,
    v: Vector2<f64>,
) -> Option<(Vector2<f64>, f64)> {
    if u.norm() == 0.0 || v.norm() == 0.0 {
        return None;
    }
    // The disc is fixed at the start, so that every step is judged on the same pixels.
    let r = reach.ceil() as i32;
    let (x0, y0) = (start.x.round() as i32, start.y.round() as i32);
    let mut disc = Disc::new();
    for y in y0 - r..=y0 + r {
        for x in x0 - r..=x0 + r {
            let (ex, ey) = (x as f64 - start.x, y as f64 - start.y);
            if ex * ex + ey * ey <= reach * reach {
                disc.push([x as f64, y as f64, image.pixel(x as usize, y as usize)]).ok()?;
            }
        }
    }
    let (th1, th2) = (u.y.atan2(u.x), v.y.atan2(v.x));
    let mut p = Params::from([start.x, start.y, th1, th2, 0.0, 1.0, 1.0]);
    // Offset and gain, linear given the edges: least squares of I on tanh·tanh.
    let (mut sq, mut sqq, mut si, mut sqi) = (0.0, 0.0, 0.0, 0.0);
    let (s1, c1, s2, c2) = (th1.sin(), th1.cos(), th2.sin(), th2.cos());
    for &[x, y, i] in &disc {
        let (dx, dy) = (x - start.x, y - start.y);
        let q = edge(-dx * s1 + dy * c1) * edge(-dx * s2 + dy * c2);
        (sq, sqq, si, sqi) = (sq + q, sqq + q * q, si + i, sqi + q * i);
    }
    let n = disc.len() as f64;
    let det = n * sqq - sq * sq;
    if det.abs() < 1e-9 {
        return None;
    }
    p[5] = (n * sqi - sq * si) / det;
    p[4] = (si - p[5] * sq) / n;
    if p[5].abs() < 2.0 {
        return None;
    }
    let (mut h, mut g) = (SMatrix::<f64, 7, 7>::zeros(), Params::zeros());
    let (mut trial_h, mut trial_g) = (h, g);
    let mut sse = model_pass(&p, &disc, &mut h, &mut g);
    let mut lambda = 1e-3;
    for _ in 0..MAX_ITERATIONS {
        let mut damped = h;
        for d in 0..7 {
            damped[(d, d)] *= 1.0 + lambda;
        }
        let Some(step) = damped.cholesky().map(|c| c.solve(&g)) else {
            lambda *= 10.0;
            continue;
        };
        let mut next = p + step;
        next[6] = next[6].max(SOFTEST_EDGE_PX);
        // The trial's normal equations come with its cost: a step is accepted far more
        // often than not, and then they are the next step's.
        let next_sse = model_pass(&next, &disc, &mut trial_h, &mut trial_g);
        if !(next_sse.is_finite() && next_sse < sse) {
            lambda *= 4.0;
            if lambda > 1e8 {
                break;
            }
            continue;
        }
        (p, sse, lambda, h, g) = (next, next_sse, (lambda / 3.0).max(1e-7), trial_h, trial_g);
        // A thousandth of a pixel is a tenth of the best corner's noise (BENCHMARKS.md).
        if step[0].hypot(step[1]) < 1e-3 {
            break;
        }
    }
    let c = Vector2::new(p[0], p[1]);
    // A line's direction is defined modulo π.
    let turn = |a: f64, b: f64| {
        ((a - b + std::f64::consts::FRAC_PI_2).rem_euclid(std::f64::consts::PI) - std::f64::consts::FRAC_PI_2).abs()
    };
    if (c - start).norm() > 0.5 * reach
        || p[6] >= reach
        || turn(p[2], th1) > MAX_TURN_RAD
        || turn(p[3], th2) > MAX_TURN_RAD
    {
        return None;
    }
    let inverse = h.try_inverse()?;
    corner_sigma(inverse.fixed_view::<2, 2>(0, 0).into_owned(), sse, disc.len(), 7).map(|s| (c, s))
}

/// Steps of Levenberg–Marquardt a corner may take; from cornerSubPix's answer most need
/// 3–8. A few crawl: where the rendered edge is sharper than the tanh can be, the fit leaves
/// residuals far above the noise and Gauss–Newton goes on at 0.002 px a step, the blur and
/// an edge's angle taking turns. At 20 steps those few were half the time of the slowest
/// frames (p99 3.2 ms at VGA, hover); at 12 the poses of the hover video moved by 0 mm at
/// the median and 0.25 mm at most, and their error against the truth did not change.
const MAX_ITERATIONS: usize = 12;

#[cfg(test)]
mod tests {
    use super::*;
    use opencv::core::CV_8UC1;

    /// A chessboard drawn by hand, not by the renderer: the image of lattice point (i, j) is
    /// o + i·e₁ + j·e₂ exactly (an affine view), each pixel the mean of 8×8 samples of the
    /// checker pattern, so the true corners are known in closed form.
    fn affine_board(
        o: [f64; 2],
        e1: [f64; 2],
        e2: [f64; 2],
        cols: usize,
        rows: usize,
        noise: f64,
        seed: u64,
    ) -> (Mat, Vec<[f64; 2]>) {
        let (w, h) = (200, 160);
        let det = e1[0] * e2[1] - e1[1] * e2[0];
        let mut img = Mat::new_rows_cols_with_default(h, w, CV_8UC1, 0.into()).unwrap();
        let mut state = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        let mut uniform = move || {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((state >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        };
        for y in 0..h {
            for x in 0..w {
                let mut sum = 0.0;
                for sy in 0..8 {
                    for sx in 0..8 {
                        let (px, py) = (
                            x as f64 - 0.5 + (sx as f64 + 0.5) / 8.0 - o[0],
                            y as f64 - 0.5 + (sy as f64 + 0.5) / 8.0 - o[1],
                        );
                        // Lattice coordinates of the sample, with (0, 0) the first inner corner.
                        let i = (px * e2[1] - py * e2[0]) / det;
                        let j = (py * e1[0] - px * e1[1]) / det;
                        let inside = i > -1.0 && j > -1.0 && i < cols as f64 && j < rows as f64;
                        let dark = inside && ((i.floor() as i64 + j.floor() as i64) % 2 == 0);
                        sum += if dark { 70.0 } else { 170.0 };
                    }
                }
                // Box–Muller from two uniforms.
                let g = (-2.0 * uniform().ln()).sqrt() * (std::f64::consts::TAU * uniform()).cos();
                *img.at_2d_mut::<u8>(y, x).unwrap() = (sum / 64.0 + noise * g).round().clamp(0.0, 255.0) as u8;
            }
        }
        let truth = (0..rows)
            .flat_map(|j| {
                (0..cols).map(move |i| {
                    [o[0] + i as f64 * e1[0] + j as f64 * e2[0], o[1] + i as f64 * e1[1] + j as f64 * e2[1]]
                })
            })
            .collect();
        (img, truth)
    }

    /// Mean corner error, px, of a refinement started 0.4 px off every true corner.
    fn mean_error(refiner: Refiner, img: &Mat, truth: &[[f64; 2]], cols: usize, square: f32) -> (f64, Vec<f32>) {
        let mut corners: Vector<Point2f> = truth
            .iter()
            .enumerate()
            .map(|(k, t)| {
                let a = k as f64 * 2.4;
                Point2f::new((t[0] + 0.4 * a.cos()) as f32, (t[1] + 0.4 * a.sin()) as f32)
            })
            .collect();
        let mut sigma = Vec::new();
        refine(refiner, img, &mut corners, cols, square, (0.4 * square).round() as i32, &mut sigma).unwrap();
        let e = corners.iter().zip(truth).map(|(p, t)| (p.x as f64 - t[0]).hypot(p.y as f64 - t[1])).sum::<f64>()
            / truth.len() as f64;
        (e, sigma)
    }

    #[test]
    fn every_refinement_finds_exact_corners_on_a_clean_board() {
        // Squares of about 14 px, sheared and turned: edges at 8° and 101°.
        let (e1, e2) = ([13.9, 1.95], [-2.7, 14.1]);
        let (img, truth) = affine_board([60.3, 40.7], e1, e2, 5, 4, 0.0, 1);
        for refiner in [Refiner::Subpix, Refiner::Symmetry, Refiner::Model] {
            let (e, sigma) = mean_error(refiner, &img, &truth, 5, 14.0);
            // Pixels are 8-bit: a clean edge quantised to 1/100 of its contrast leaves a few
            // hundredths of a pixel.
            assert!(e < 0.06, "{}: mean error {e:.4} px on a clean board", refiner.name());
            if refiner != Refiner::Subpix {
                assert!(sigma.iter().all(|s| *s > 0.0 && *s < 0.05), "{}: σ {sigma:?}", refiner.name());
            }
        }
    }

    #[test]
    fn the_fits_beat_cornersubpix_in_noise_and_know_their_error() {
        let (e1, e2) = ([11.8, 2.1], [-1.6, 12.2]);
        let (mut sum, mut sigmas, mut n) = ([0.0; 3], [0.0; 3], 0.0);
        for seed in 0..8 {
            // 100 grey levels of contrast, σ 8 of noise.
            let (img, truth) = affine_board([55.2, 38.6], e1, e2, 5, 4, 8.0, seed);
            for (m, refiner) in [Refiner::Subpix, Refiner::Symmetry, Refiner::Model].into_iter().enumerate() {
                let (e, sigma) = mean_error(refiner, &img, &truth, 5, 11.8);
                sum[m] += e;
                sigmas[m] += sigma.iter().map(|s| *s as f64).sum::<f64>() / sigma.len() as f64;
            }
            n += 1.0;
        }
        let [subpix, symmetry, model] = sum.map(|s| s / n);
        assert!(
            model < subpix && symmetry < subpix * 1.1,
            "mean errors: subpix {subpix:.3}, symmetry {symmetry:.3}, model {model:.3} px"
        );
        // The model's σ is that of each coordinate; the mean distance of a 2-D Gaussian of
        // that σ is σ·√(π/2). Within a factor 1.5 either way: 160 corners, and the board has no
        // blur, where the model's tanh edge is only an approximation. (Measured: 0.032 px
        // against 0.033 predicted.) The symmetry fit's σ is 2–3× too small, because its
        // Jacobian is made of noisy gradients: it serves only as a relative weight.
        let predicted = sigmas[2] / n * (std::f64::consts::PI / 2.0).sqrt();
        assert!(
            model < 1.5 * predicted && model > predicted / 1.5,
            "model: mean error {model:.3} px, σ predicts {predicted:.3}"
        );
        assert!(sigmas[1] > 0.0, "the symmetry fit gives every corner a σ");
    }
}
