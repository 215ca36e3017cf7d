//! ChArUco boards (OpenCV's aruco module): a chessboard whose white squares carry ArUco
//! markers, so every corner has an identity and any part of the board that shows two
//! markers gives corners, and a pose. Dictionary DICT_4X4_50, markers 0.7 of a square.
//!
//! Frame: the same as a chessboard's (docs/method.md), the lattice of inner corners row by row, x
//! along a row, z into the board, origin at the inner corner by the black top-left square of
//! the printed board. OpenCV 4.6 numbers ChArUco corners in just that order (checked against
//! rendered boards by the tests), so its ids are our lattice indices.

use opencv::aruco::{self, CharucoBoard, DetectorParameters, Dictionary, PREDEFINED_DICTIONARY_NAME};
use opencv::core::{Mat, Point2f, Ptr, Size, Vector};
use opencv::prelude::*;

use crate::vision::board::Board;

const MARKER_FRACTION: f32 = 0.7;

pub struct Charuco {
    cols: usize,
    rows: usize,
    board: Ptr<CharucoBoard>,
    dictionary: Ptr<Dictionary>,
    params: Ptr<DetectorParameters>,
    marker_corners: Vector<Vector<Point2f>>,
    marker_ids: Vector<i32>,
    rejected: Vector<Vector<Point2f>>,
    corners: Vector<Point2f>,
    ids: Vector<i32>,
}

fn cv(e: opencv::Error) -> String {
    format!("OpenCV aruco: {}", e.message)
}

impl Charuco {
    pub fn new(board: &Board) -> Result<Charuco, String> {
        let dictionary = aruco::get_predefined_dictionary(PREDEFINED_DICTIONARY_NAME::DICT_4X4_50).map_err(cv)?;
        let sq = board.square_m as f32;
        let cb =
            CharucoBoard::create(board.cols as i32 + 1, board.rows as i32 + 1, sq, MARKER_FRACTION * sq, &dictionary)
                .map_err(cv)?;
        let mut params = DetectorParameters::create().map_err(cv)?;
        // Sub-pixel marker corners make the interpolated chessboard corners better.
        params.set_corner_refinement_method(aruco::CORNER_REFINE_SUBPIX);
        Ok(Charuco {
            cols: board.cols as usize,
            rows: board.rows as usize,
            board: cb,
            dictionary,
            params,
            marker_corners: Vector::new(),
            marker_ids: Vector::new(),
            rejected: Vector::new(),
            corners: Vector::with_capacity(board.corners()),
            ids: Vector::with_capacity(board.corners()),
        })
    }

    /// The printed board, `px` pixels to a square, without margin; row 0 is the top.
    pub fn texture(&mut self, px: i32) -> Result<Mat, String> {
        let size = Size::new((self.cols as i32 + 1) * px, (self.rows as i32 + 1) * px);
        let mut img = Mat::default();
        self.board.draw(size, &mut img, 0, 1).map_err(cv)?;
        Ok(img)
    }

    /// Finds the markers in a grey image and the chessboard corners between them; returns how
    /// many corners it found ([`Charuco::corners`], [`Charuco::ids`]).
    pub fn find(&mut self, gray: &Mat) -> Result<usize, String> {
        self.corners.clear();
        self.ids.clear();
        aruco::detect_markers(
            gray,
            &self.dictionary,
            &mut self.marker_corners,
            &mut self.marker_ids,
            &self.params,
            &mut self.rejected,
        )
        .map_err(cv)?;
        if self.marker_ids.is_empty() {
            return Ok(0);
        }
        let n = aruco::interpolate_corners_charuco(
            &self.marker_corners,
            &self.marker_ids,
            gray,
            &self.board,
            &mut self.corners,
            &mut self.ids,
            &opencv::core::no_array(),
            &opencv::core::no_array(),
            2,
        )
        .map_err(cv)?;
        Ok(n.max(0) as usize)
    }

    pub fn corners(&self) -> &Vector<Point2f> {
        &self.corners
    }

    /// The lattice index (row by row, from the board's origin) of the k-th corner found.
    pub fn lattice_index(&self, k: usize) -> usize {
        self.ids.get(k).unwrap_or(0).max(0) as usize
    }
}
