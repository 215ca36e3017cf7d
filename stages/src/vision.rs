//! The OpenCV numerics the detect and pose stages run, as plain structs over plain data, so a
//! test or a one-shot command calls exactly what a live stage runs. Buffers are owned and
//! reused from frame to frame.

use opencv::calib3d;
use opencv::core::{Mat, Point2f, Point3f, Size, TermCriteria, Vector};
use opencv::imgproc;
use opencv::prelude::*;

use crate::board::Board;
use crate::camera::Camera;
use crate::geometry::{euler_from_matrix, matrix_from_rvec};

pub const SOLVERS: &[&str] = &["iterative", "ippe", "sqpnp"];

/// OpenCV's classic chessboard detector, with adaptive threshold and sub-pixel refinement.
pub struct CornerFinder {
    board: Board,
    /// Half-size of the cornerSubPix search window, in pixels.
    subpix_half: i32,
    gray: Mat,
    corners: Vector<Point2f>,
}

impl CornerFinder {
    pub fn new(board: Board, subpix_half: i32) -> Self {
        CornerFinder { board, subpix_half, gray: Mat::default(), corners: Vector::with_capacity(board.corners()) }
    }

    /// Finds the board in a grey or BGR image; the corners stay in [`CornerFinder::corners`].
    pub fn find(&mut self, image: &Mat) -> Result<bool, String> {
        let gray = if image.channels() == 3 {
            imgproc::cvt_color(image, &mut self.gray, imgproc::COLOR_BGR2GRAY, 0).map_err(cv)?;
            &self.gray
        } else {
            image
        };
        let size = Size::new(self.board.cols as i32, self.board.rows as i32);
        let flags = calib3d::CALIB_CB_ADAPTIVE_THRESH | calib3d::CALIB_CB_NORMALIZE_IMAGE | calib3d::CALIB_CB_FAST_CHECK;
        let found = calib3d::find_chessboard_corners(gray, size, &mut self.corners, flags).map_err(cv)?;
        if !found || self.corners.len() != self.board.corners() {
            self.corners.clear();
            return Ok(false);
        }
        let criteria = TermCriteria::new(opencv::core::TermCriteria_EPS + opencv::core::TermCriteria_COUNT, 30, 0.001).map_err(cv)?;
        let win = Size::new(self.subpix_half, self.subpix_half);
        imgproc::corner_sub_pix(gray, &mut self.corners, win, Size::new(-1, -1), criteria).map_err(cv)?;
        Ok(true)
    }

    pub fn corners(&self) -> &Vector<Point2f> {
        &self.corners
    }
}

/// A solved pose: T_camera_board.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Solved {
    pub rvec: [f64; 3],
    pub tvec: [f64; 3],
    pub euler: [f64; 3],
    pub reproj_rms_px: f64,
}

pub struct PnpSolver {
    flags: i32,
    object: Vector<Point3f>,
    k: Mat,
    dist: Mat,
    image: Vector<Point2f>,
    rvec: Mat,
    tvec: Mat,
    projected: Vector<Point2f>,
}

impl PnpSolver {
    pub fn new(camera: &Camera, board: &Board, solver: &str) -> Result<PnpSolver, String> {
        let flags = match solver {
            "iterative" => calib3d::SOLVEPNP_ITERATIVE,
            "ippe" => calib3d::SOLVEPNP_IPPE,
            "sqpnp" => calib3d::SOLVEPNP_SQPNP,
            other => return Err(format!("solver `{other}`: expected one of {}", SOLVERS.join(", "))),
        };
        let object = (0..board.corners())
            .map(|k| {
                let p = board.object_point(k);
                Point3f::new(p[0] as f32, p[1] as f32, p[2] as f32)
            })
            .collect();
        Ok(PnpSolver {
            flags,
            object,
            k: camera.matrix(),
            dist: camera.dist_mat(),
            image: Vector::with_capacity(board.corners()),
            rvec: Mat::default(),
            tvec: Mat::default(),
            projected: Vector::with_capacity(board.corners()),
        })
    }

    pub fn solve(&mut self, corners: &[[f32; 2]]) -> Result<Solved, String> {
        if corners.len() != self.object.len() {
            return Err(format!("{} corners for a board of {}", corners.len(), self.object.len()));
        }
        self.image.clear();
        for c in corners {
            self.image.push(Point2f::new(c[0], c[1]));
        }
        let ok = calib3d::solve_pnp(&self.object, &self.image, &self.k, &self.dist, &mut self.rvec, &mut self.tvec, false, self.flags).map_err(cv)?;
        if !ok {
            return Err("solvePnP found no pose".into());
        }
        calib3d::project_points(&self.object, &self.rvec, &self.tvec, &self.k, &self.dist, &mut self.projected, &mut opencv::core::no_array(), 0.0).map_err(cv)?;
        let sq: f64 = self.projected.iter().zip(self.image.iter()).map(|(p, q)| ((p.x - q.x) as f64).powi(2) + ((p.y - q.y) as f64).powi(2)).sum();
        let rvec = vec3(&self.rvec)?;
        let tvec = vec3(&self.tvec)?;
        Ok(Solved { rvec, tvec, euler: euler_from_matrix(&matrix_from_rvec(rvec)), reproj_rms_px: (sq / self.image.len() as f64).sqrt() })
    }
}

fn vec3(m: &Mat) -> Result<[f64; 3], String> {
    let v = |i: i32| m.at::<f64>(i).map(|x| *x).map_err(cv);
    Ok([v(0)?, v(1)?, v(2)?])
}

pub fn cv(e: opencv::Error) -> String {
    format!("OpenCV: {}", e.message)
}
