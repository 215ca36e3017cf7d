//! Camera calibration from chessboard views: OpenCV's calibrateCamera over the corners of the
//! views, with the uncertainty of each intrinsic and the error of each view, written as the
//! FileStorage YAML that OpenCV's own tools and `cv2.FileStorage` read.

use std::path::Path;

use opencv::calib3d;
use opencv::core::{FileStorage, FileStorageTrait, Mat, Point2f, Point3f, Size, TermCriteria, Vector, CV_64F};
use opencv::prelude::*;

use crate::vision::board::Board;
use crate::vision::camera::Camera;
use crate::vision::{PnpSolver, Solver, SolverOptions};

#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Flags {
    /// Keep fx / fy at 1 (square pixels).
    pub fix_aspect_ratio: bool,
    /// No tangential distortion (p1 = p2 = 0).
    pub zero_tangent_dist: bool,
    pub lens: Lens,
}

/// Which of OpenCV's lens models the calibration fits. The richer ones have more
/// coefficients than a dozen views of a board pin down: judge them on views they were not
/// fitted to (`bench vision --only stereo` does, and finds them worse there on OpenCV's own
/// photographs).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum Lens {
    /// k1, k2, p1, p2, k3: 5 coefficients.
    #[default]
    Standard,
    /// And the rational denominator k4, k5, k6: 8.
    Rational,
    /// And the thin prism s1–s4: 12. (Not the tilted sensor, which posewatch's own
    /// projection does not model.)
    Prism,
}

/// Each lens model as `--lens` names it; the first is the default.
pub const LENSES: &[(&str, Lens)] =
    &[("standard", Lens::Standard), ("rational", Lens::Rational), ("prism", Lens::Prism)];

impl Lens {
    /// The model as [`LENSES`] names it.
    pub fn name(self) -> &'static str {
        LENSES.iter().find(|(_, l)| *l == self).map_or("?", |(w, _)| w)
    }

    fn flags(self) -> i32 {
        match self {
            Lens::Standard => 0,
            Lens::Rational => calib3d::CALIB_RATIONAL_MODEL,
            Lens::Prism => calib3d::CALIB_RATIONAL_MODEL | calib3d::CALIB_THIN_PRISM_MODEL,
        }
    }

    /// How many distortion coefficients it has.
    fn coefficients(self) -> usize {
        [5, 8, 12][self as usize]
    }
}

#[derive(Debug, Clone)]
pub struct Calibration {
    pub camera: Camera,
    /// RMS reprojection error over all corners of all views, pixels (calibrateCamera's return).
    pub rms_px: f64,
    /// RMS reprojection error of each view, pixels.
    pub per_view_px: Vec<f64>,
    /// Standard deviations of fx, fy, cx, cy and each distortion coefficient, in
    /// OpenCV's order (k1, k2, p1, p2, k3, then k4–k6 and s1–s4 if the lens model has them).
    pub intrinsics_std: Vec<f64>,
    /// The RMS reprojection error on views the lens was not fitted to ([`held_out_px`]), if
    /// it was measured.
    pub held_out_px: Option<f64>,
}

/// One view of the board: its corners and their lattice indices.
#[derive(Debug, Clone, PartialEq)]
pub struct View {
    pub corners: Vec<[f32; 2]>,
    pub ids: Vec<u16>,
}

/// Calibrates from the corners of each view.
pub fn calibrate(views: &[View], board: &Board, width: u32, height: u32, flags: Flags) -> Result<Calibration, String> {
    if views.len() < 3 {
        return Err(format!(
            "{} views with a board: calibration needs at least 3, and 10 or more spread over the image give a good one",
            views.len()
        ));
    }
    let point = |k: u16| {
        let p = board.object_point(k as usize);
        Point3f::new(p[0] as f32, p[1] as f32, 0.0)
    };
    let objects: Vector<Vector<Point3f>> = views.iter().map(|v| v.ids.iter().map(|k| point(*k)).collect()).collect();
    let images: Vector<Vector<Point2f>> =
        views.iter().map(|v| v.corners.iter().map(|c| Point2f::new(c[0], c[1])).collect()).collect();
    let cv = |e: opencv::Error| format!("calibrateCamera: {}", e.message);
    // With CALIB_FIX_ASPECT_RATIO OpenCV keeps the ratio of the matrix it is given: 1.
    let mut k = Mat::eye(3, 3, CV_64F).and_then(|m| m.to_mat()).map_err(cv)?;
    let mut dist = Mat::default();
    let (mut rvecs, mut tvecs) = (Vector::<Mat>::new(), Vector::<Mat>::new());
    let (mut std_in, mut std_ex, mut per_view) = (Mat::default(), Mat::default(), Mat::default());
    let mut f = flags.lens.flags();
    if flags.fix_aspect_ratio {
        f |= calib3d::CALIB_FIX_ASPECT_RATIO;
    }
    if flags.zero_tangent_dist {
        f |= calib3d::CALIB_ZERO_TANGENT_DIST;
    }
    // calibrateCamera's own default criteria, so that its result is OpenCV's result.
    let criteria =
        TermCriteria::new(opencv::core::TermCriteria_COUNT + opencv::core::TermCriteria_EPS, 30, f64::EPSILON)
            .map_err(cv)?;
    let rms = calib3d::calibrate_camera_extended(
        &objects,
        &images,
        Size::new(width as i32, height as i32),
        &mut k,
        &mut dist,
        &mut rvecs,
        &mut tvecs,
        &mut std_in,
        &mut std_ex,
        &mut per_view,
        f,
        criteria,
    )
    .map_err(cv)?;
    let at = |m: &Mat, i: i32| m.at::<f64>(i).copied().map_err(cv);
    // OpenCV returns at least 5 coefficients, and more as the model asks.
    let n_dist = flags.lens.coefficients().min((dist.rows() * dist.cols()) as usize);
    let camera = Camera {
        width,
        height,
        fx: *k.at_2d::<f64>(0, 0).map_err(cv)?,
        fy: *k.at_2d::<f64>(1, 1).map_err(cv)?,
        cx: *k.at_2d::<f64>(0, 2).map_err(cv)?,
        cy: *k.at_2d::<f64>(1, 2).map_err(cv)?,
        dist: (0..n_dist as i32).map(|i| at(&dist, i)).collect::<Result<_, _>>()?,
        // A still board's views cannot tell a rolling shutter's readout; it is given.
        readout_ms: 0.0,
    };
    let per_view_px = (0..views.len() as i32).map(|i| at(&per_view, i)).collect::<Result<_, _>>()?;
    let intrinsics_std = (0..4 + n_dist as i32).map(|i| at(&std_in, i)).collect::<Result<_, _>>()?;
    Ok(Calibration { camera, rms_px: rms, per_view_px, intrinsics_std, held_out_px: None })
}

/// The views are held out this many blocks at a time.
pub const HELD_OUT_FOLDS: usize = 5;

/// Each calibration needs 3 views, so a lens can be checked on a view it was not fitted to
/// only from 4.
pub const MIN_HELD_OUT_VIEWS: usize = 4;

/// How well calibrations from the other views predict each block of views: the RMS
/// reprojection error (px) over every corner of views the lens was not fitted to, each
/// view's pose fitted to it and the lens held. The views are held out in [`HELD_OUT_FOLDS`]
/// blocks, in their order, since neighbouring frames of a video are nearly the same view.
/// A lens model with more coefficients than the views pin down fits them well and predicts
/// these badly. None with fewer than [`MIN_HELD_OUT_VIEWS`].
pub fn held_out_px(
    views: &[View],
    board: &Board,
    width: u32,
    height: u32,
    flags: Flags,
) -> Result<Option<f64>, String> {
    let (n, folds) = (views.len(), HELD_OUT_FOLDS.min(views.len()));
    if n < MIN_HELD_OUT_VIEWS {
        return Ok(None);
    }
    // A badly predicted view is the finding, not an error.
    let options = SolverOptions { max_rms_px: 1e6, ..SolverOptions::new(Solver::IppeLm) };
    let (mut sse, mut corners) = (0.0, 0usize);
    for f in 0..folds {
        let held = f * n / folds..(f + 1) * n / folds;
        let fitted: Vec<View> =
            views.iter().enumerate().filter(|(i, _)| !held.contains(i)).map(|(_, v)| v.clone()).collect();
        let lens = calibrate(&fitted, board, width, height, flags)?;
        let mut solver = PnpSolver::new(&lens.camera, board, &options)?;
        for v in &views[held] {
            let pose = solver.solve(&v.corners, &v.ids, &[], 0.0)?;
            sse += pose.reproj_rms_px.powi(2) * v.corners.len() as f64;
            corners += v.corners.len();
        }
    }
    Ok(Some((sse / corners.max(1) as f64).sqrt()))
}

impl Calibration {
    /// Writes the camera file, with the views it came from and how well each fitted.
    pub fn save(&self, path: &Path, view_names: &[String]) -> Result<(), String> {
        let name = path.display();
        let err = |e: opencv::Error| format!("{name}: cannot write camera file: {}", e.message);
        let mut fs =
            FileStorage::new(path.to_string_lossy().as_ref(), opencv::core::FileStorage_WRITE, "").map_err(err)?;
        self.camera.write(&mut fs).map_err(err)?;
        fs.write_f64("avg_reprojection_error", self.rms_px).map_err(err)?;
        if let Some(held) = self.held_out_px {
            fs.write_comment(&format!("the RMS reprojection error on views the lens was not fitted to ({HELD_OUT_FOLDS} blocks of views held out in turn)"), false).map_err(err)?;
            fs.write_f64("held_out_reprojection_error", held).map_err(err)?;
        }
        fs.write_mat(
            "per_view_reprojection_errors",
            &Mat::from_slice(&self.per_view_px).and_then(|m| m.t()?.to_mat()).map_err(err)?,
        )
        .map_err(err)?;
        fs.write_comment(
            "standard deviations of fx, fy, cx, cy and the distortion coefficients, in their order",
            false,
        )
        .map_err(err)?;
        fs.write_mat(
            "intrinsics_std",
            &Mat::from_slice(&self.intrinsics_std).and_then(|m| m.t()?.to_mat()).map_err(err)?,
        )
        .map_err(err)?;
        fs.write_i32("views", view_names.len() as i32).map_err(err)?;
        let names: Vector<String> = view_names.iter().map(String::as_str).collect();
        fs.write_str_vec("view_names", &names).map_err(err)?;
        fs.release().map_err(err)
    }
}
