//! One board orientation for every detector (docs/method.md): origin at the inner corner whose
//! diagonally-outside square is black, x along the COLS inner corners, y along the ROWS,
//! z = x × y into the board. A detector returns the grid in one of four orders (started from
//! any of its four outer corners); two are mirror images, two are turned by 180°. The mirror
//! is told from geometry, the 180° turn from the colour of the squares.

use opencv::core::{Mat, Point2f, Vector};
use opencv::prelude::*;

use crate::vision::board::Board;

/// Grey levels by which the black squares must be darker than the white ones for the turn
/// to be decided; below that the frame cannot tell, and says so.
const MIN_CONTRAST: f32 = 4.0;

/// How far out the outer ring's lattice points are put, in steps of the grid.
const RING_STEP: f32 = 0.7;

/// The least step in grey between two squares that share an edge, as a share of the board's
/// median step. Past a hard shadow edge at 0.35 of the light (the synthetic sun), a lit black
/// square and a shaded white one differ by about 0.3 of the lit board's step.
const STEP_SHARE: f32 = 0.2;

/// Squares allowed the wrong colour: one, for a corner of the card hidden or in glare.
const MAX_WRONG_SQUARES: usize = 1;

/// Reorders `corners` (row by row, `board.cols` to a row) in place into the canonical order.
/// `grey` is the 8-bit image they were found in. Errors if the colours cannot be told apart.
pub fn canonicalise(corners: &mut Vector<Point2f>, board: &Board, grey: &Mat) -> Result<(), String> {
    let (cols, rows) = (board.cols as usize, board.rows as usize);
    if corners.len() != cols * rows {
        return Err(format!("{} corners for a {cols}x{rows} board", corners.len()));
    }
    let at = |i: usize, j: usize, c: &Vector<Point2f>| c.get(j * cols + i).unwrap_or_default();
    // The camera looks at the board's face and z points away from it, so in the image (x right,
    // y down) the x axis turns clockwise onto the y axis: their cross product is positive.
    let o = at(0, 0, corners);
    let (ex, ey) = (at(cols - 1, 0, corners) - o, at(0, rows - 1, corners) - o);
    if ex.x * ey.y - ex.y * ey.x < 0.0 {
        mirror_rows(corners, cols, rows);
    }
    if board.symmetric() {
        // Both 180° turns look the same: nothing in the picture can choose between them.
        return Ok(());
    }
    // Square (i, j) lies between lattice points (i, j) and (i+1, j+1); with i + j even it
    // must be black, as the square diagonally outside the origin is. The 180° turn swaps the
    // colours of all of them, because the board has an odd number of squares on one side.
    // All the board's squares are read, the outer ring too: a grid that took the board's
    // edge against its white margin for a row of corners fits PnP well, but its outer ring
    // then runs over the margin and fails to alternate. The ring's outer lattice points are
    // extrapolated only 0.7 of a step, so a ring square is read 0.35 of a square from its
    // inner edge: lens distortion bends the lattice, and a full step can land on the paper's
    // edge (OpenCV's sample photographs, k1 = -0.28, do that).
    let lattice = |i: i32, j: i32| -> Point2f {
        let (ci, cj) = (i.clamp(0, cols as i32 - 1), j.clamp(0, rows as i32 - 1));
        let p = at(ci as usize, cj as usize, corners);
        let zero = Point2f::new(0.0, 0.0);
        let step_i = if i < 0 {
            p - at(1, cj as usize, corners)
        } else if i >= cols as i32 {
            p - at(cols - 2, cj as usize, corners)
        } else {
            zero
        };
        let step_j = if j < 0 {
            p - at(ci as usize, 1, corners)
        } else if j >= rows as i32 {
            p - at(ci as usize, rows - 2, corners)
        } else {
            zero
        };
        p + (step_i + step_j) * RING_STEP
    };
    // Each square is judged against the squares beside it, not against one threshold for the
    // whole board: in the sun a shadowed white square is darker than a lit black one, and a
    // black square under the glare brighter than a white one in the shade, but across a
    // square's edge the print's contrast still shows.
    let (w, h) = (cols + 1, rows + 1);
    let mut grey_of = heapless::Vec::<Option<f32>, { 2 * crate::messages::MAX_CORNERS + 4 }>::new();
    for j in -1..rows as i32 {
        for i in -1..cols as i32 {
            let c = (lattice(i, j) + lattice(i + 1, j) + lattice(i, j + 1) + lattice(i + 1, j + 1)) * 0.25;
            let _ = grey_of.push(patch_mean(grey, c));
        }
    }
    let square = |i: usize, j: usize| if i < w && j < h { grey_of[j * w + i] } else { None };
    // Which way the board lies: an even square is black if, on the whole, the even squares
    // are darker than the squares beside them.
    let (mut lift_even, mut lift_odd, mut n_even, mut n_odd) = (0.0f32, 0.0f32, 0u32, 0u32);
    for (j, i) in (0..h).flat_map(|j| (0..w).map(move |i| (j, i))) {
        let Some(v) = square(i, j) else { continue };
        let beside = [square(i.wrapping_sub(1), j), square(i + 1, j), square(i, j.wrapping_sub(1)), square(i, j + 1)];
        let (sum, n) = beside.iter().flatten().fold((0.0, 0), |(s, n), g| (s + g, n + 1));
        if n > 0 {
            let lift = v - sum / n as f32;
            if (i + j) % 2 == 0 {
                (lift_even, n_even) = (lift_even + lift, n_even + 1)
            } else {
                (lift_odd, n_odd) = (lift_odd + lift, n_odd + 1)
            }
        }
    }
    // On an evenly lit board each square stands out from its neighbours by the whole
    // black-white step, so half the difference of the two mean lifts is that step.
    let contrast = (lift_odd / n_odd.max(1) as f32 - lift_even / n_even.max(1) as f32) / 2.0;
    if contrast.abs() < MIN_CONTRAST {
        return Err(format!(
            "the board's squares differ by {:.1} grey levels: too little to tell its orientation",
            contrast.abs()
        ));
    }
    let dark_is_even = contrast > 0.0;
    // Every two squares that share an edge must step from dark to light the way the board
    // lies, by a good part of the board's usual step. A square is the wrong colour where most
    // of its steps are not: a grid one square off reads a row of its squares off the white
    // margin or the background beyond, whose neighbours along it do not step at all.
    let step = |a: (usize, usize), b: (usize, usize)| -> Option<f32> {
        let (va, vb) = (square(a.0, a.1)?, square(b.0, b.1)?);
        let a_is_dark = (a.0 + a.1).is_multiple_of(2) == dark_is_even;
        Some(if a_is_dark { vb - va } else { va - vb })
    };
    let mut steps = heapless::Vec::<f32, { 4 * crate::messages::MAX_CORNERS + 8 }>::new();
    for (j, i) in (0..h).flat_map(|j| (0..w).map(move |i| (j, i))) {
        for s in [step((i, j), (i + 1, j)), step((i, j), (i, j + 1))].into_iter().flatten() {
            let _ = steps.push(s);
        }
    }
    steps.sort_unstable_by(f32::total_cmp);
    let least = (STEP_SHARE * steps.get(steps.len() / 2).copied().unwrap_or(0.0)).max(MIN_CONTRAST);
    let mut squares = 0;
    let mut wrong = 0;
    for (j, i) in (0..h).flat_map(|j| (0..w).map(move |i| (j, i))) {
        if square(i, j).is_none() {
            continue;
        }
        squares += 1;
        let beside = [(i.wrapping_sub(1), j), (i + 1, j), (i, j.wrapping_sub(1)), (i, j + 1)];
        let (bad, all) = beside
            .iter()
            .filter_map(|&b| step((i, j), b))
            .fold((0, 0), |(bad, all), s| (bad + (s < least) as u32, all + 1));
        if 2 * bad > all {
            wrong += 1;
        }
    }
    if wrong > MAX_WRONG_SQUARES {
        return Err(format!("{wrong} of the board's {squares} squares are not the colour a chessboard has there: the corners found are not the board's grid"));
    }
    if !dark_is_even {
        reverse(corners);
    }
    Ok(())
}

/// The mean grey level of the 3×3 pixels around `c`, or None if `c` is outside the image.
fn patch_mean(grey: &Mat, c: Point2f) -> Option<f32> {
    let (x, y) = (c.x.round() as i32, c.y.round() as i32);
    if x < 1 || y < 1 || x >= grey.cols() - 1 || y >= grey.rows() - 1 {
        return None;
    }
    let (mut sum, mut n) = (0.0f32, 0u32);
    for dy in -1..=1 {
        for dx in -1..=1 {
            if let Ok(v) = grey.at_2d::<u8>(y + dy, x + dx) {
                sum += *v as f32;
                n += 1;
            }
        }
    }
    Some(sum / n.max(1) as f32)
}

fn mirror_rows(c: &mut Vector<Point2f>, cols: usize, rows: usize) {
    for j in 0..rows {
        for i in 0..cols / 2 {
            let (a, b) = (j * cols + i, j * cols + cols - 1 - i);
            let (pa, pb) = (c.get(a).unwrap_or_default(), c.get(b).unwrap_or_default());
            let _ = c.set(a, pb);
            let _ = c.set(b, pa);
        }
    }
}

fn reverse(c: &mut Vector<Point2f>) {
    let n = c.len();
    for a in 0..n / 2 {
        let b = n - 1 - a;
        let (pa, pb) = (c.get(a).unwrap_or_default(), c.get(b).unwrap_or_default());
        let _ = c.set(a, pb);
        let _ = c.set(b, pa);
    }
}
