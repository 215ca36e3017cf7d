//! One board orientation for every detector (DESIGN.md): origin at the inner corner whose
//! diagonally-outside square is black, x along the COLS inner corners, y along the ROWS,
//! z = x × y into the board. A detector returns the grid in one of four orders (started from
//! any of its four outer corners); two are mirror images, two are turned by 180°. The mirror
//! is told from geometry, the 180° turn from the colour of the squares.

use opencv::core::{Mat, Point2f, Vector};
use opencv::prelude::*;

use crate::board::Board;

/// Grey levels by which the black squares must be darker than the white ones for the turn
/// to be decided; below that the frame cannot tell, and says so.
const MIN_CONTRAST: f32 = 4.0;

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
    // Square (i, j) lies between corners (i, j) and (i+1, j+1); with i + j even it must be
    // black, as the square diagonally outside the origin is. The 180° turn swaps the colours
    // of all of them, because the board has an odd number of squares on one side.
    let (mut even, mut odd, mut n_even, mut n_odd) = (0.0f32, 0.0f32, 0u32, 0u32);
    for j in 0..rows - 1 {
        for i in 0..cols - 1 {
            let c = (at(i, j, corners) + at(i + 1, j, corners) + at(i, j + 1, corners) + at(i + 1, j + 1, corners)) * 0.25;
            let v = patch_mean(grey, c);
            if (i + j) % 2 == 0 {
                even += v;
                n_even += 1;
            } else {
                odd += v;
                n_odd += 1;
            }
        }
    }
    let (even, odd) = (even / n_even.max(1) as f32, odd / n_odd.max(1) as f32);
    if (even - odd).abs() < MIN_CONTRAST {
        return Err(format!("the board's squares differ by {:.1} grey levels: too little to tell its orientation", (even - odd).abs()));
    }
    if even > odd {
        reverse(corners);
    }
    Ok(())
}

/// The mean grey level of the 3×3 pixels around `c`.
fn patch_mean(grey: &Mat, c: Point2f) -> f32 {
    let (x, y) = (c.x.round() as i32, c.y.round() as i32);
    let (mut sum, mut n) = (0.0f32, 0u32);
    for dy in -1..=1 {
        for dx in -1..=1 {
            if let Ok(v) = grey.at_2d::<u8>(y + dy, x + dx) {
                sum += *v as f32;
                n += 1;
            }
        }
    }
    sum / n.max(1) as f32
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
