//! `posewatch calibrate`: a camera file from chessboard views (photographs, or every Nth frame
//! of a video). Views are found by the detect stage's own corner finder; the views it cannot
//! use are named with the reason, and so are views that fit far worse than the rest, which
//! are left out of a second, final calibration.

use std::path::{Path, PathBuf};

use opencv::core::Mat;
use opencv::prelude::*;
use opencv::videoio::{self, VideoCapture};
use posewatch_stages::vision::board::Board;
use posewatch_stages::vision::calibration::{self, calibrate, Calibration, Flags, Lens, LENSES};
use posewatch_stages::vision::detector::{Detector, Miss, SUBPIX_HALF_MAX};
use posewatch_stages::vision::refine::{Refiner, REFINERS};
use posewatch_stages::vision::{CornerFinder, DETECTORS};

use crate::choice;
use crate::failure::Failure;

#[derive(clap::Args)]
pub struct Args {
    #[command(flatten)]
    pub board: crate::pose::BoardArgs,
    /// Keep fx = fy (square pixels).
    #[arg(long)]
    pub fix_aspect_ratio: bool,
    /// Assume no tangential distortion (p1 = p2 = 0).
    #[arg(long)]
    pub zero_tangent_dist: bool,
    /// OpenCV's lens model: standard (k1 k2 p1 p2 k3), rational (and k4–k6) or prism (and
    /// s1–s4). A richer model fits the views better and may predict other views worse.
    #[arg(long, default_value = LENSES[0].0, value_parser = choice::table(LENSES))]
    pub lens: Lens,
    #[arg(long, default_value = DETECTORS[0].0, value_parser = choice::of::<Detector>())]
    pub detector: Detector,
    /// Sub-pixel refinement after cornerSubPix: model, symmetry or subpix (cornerSubPix alone).
    #[arg(long, default_value = REFINERS[0].0, value_parser = choice::of::<Refiner>())]
    pub refine: Refiner,
    /// From a video, use every Nth frame.
    #[arg(long, default_value_t = 10)]
    pub every: u64,
    /// Leave out views whose error is above this many times the median (and above 1 px).
    #[arg(long, default_value_t = 3.0)]
    pub outlier_factor: f64,
    /// The camera file to write (OpenCV FileStorage YAML).
    #[arg(long)]
    pub out: PathBuf,
    /// Image files, or one video file.
    #[arg(required = true)]
    pub inputs: Vec<PathBuf>,
}

/// A view with a board in it.
struct View {
    name: String,
    seen: calibration::View,
}

pub fn main(a: Args) -> Result<(), Failure> {
    let board = Board::new(a.board.board, a.board.square, a.board.allow_symmetric).map_err(Failure::Input)?;
    let mut finder = CornerFinder::new(board, a.detector, SUBPIX_HALF_MAX).map_err(Failure::Input)?.refining(a.refine);
    let mut views = Vec::new();
    let mut rejected: Vec<(String, String)> = Vec::new();
    let mut size: Option<(u32, u32)> = None;
    // The image size is the first view with a board's: a stray picture does not set it.
    let mut take = |name: String, image: &Mat, rejected: &mut Vec<(String, String)>| -> Result<(), Failure> {
        match finder.find(image).map_err(Failure::Run)? {
            Err(Miss::NotFound | Miss::OverBudget | Miss::Unchanged) => {
                rejected.push((name, format!("no {}x{} board found", board.cols, board.rows)))
            }
            Err(Miss::Unoriented(why)) => rejected.push((name, why)),
            Ok(()) => {
                let here = (image.cols() as u32, image.rows() as u32);
                match size {
                    Some(s) if s != here => rejected
                        .push((name, format!("is {}x{} where the first view is {}x{}", here.0, here.1, s.0, s.1))),
                    _ => {
                        size = Some(here);
                        views.push(View {
                            name,
                            seen: calibration::View { corners: finder.points(), ids: finder.ids().to_vec() },
                        });
                    }
                }
            }
        }
        Ok(())
    };
    if a.inputs.len() == 1 && crate::pose::is_video(&a.inputs[0]) {
        read_video(&a.inputs[0], a.every, &mut |name, image| take(name, image, &mut rejected))?;
    } else {
        for path in &a.inputs {
            let name = path.display().to_string();
            match opencv::imgcodecs::imread(&name, opencv::imgcodecs::IMREAD_COLOR) {
                Ok(m) if !m.empty() => take(name, &m, &mut rejected)?,
                _ => rejected.push((
                    name,
                    if path.is_file() { "cannot be read as an image".into() } else { "no such file".into() },
                )),
            }
        }
    }
    let (width, height) = size.unwrap_or((0, 0));
    let flags = Flags { fix_aspect_ratio: a.fix_aspect_ratio, zero_tangent_dist: a.zero_tangent_dist, lens: a.lens };
    let run = |views: &[View]| {
        calibrate(&views.iter().map(|v| v.seen.clone()).collect::<Vec<_>>(), &board, width, height, flags)
    };
    let first = run(&views).map_err(|e| Failure::Input(with_rejections(&e, &rejected)))?;
    let (views, mut result) =
        drop_outliers(views, first, a.outlier_factor, &mut rejected, &run).map_err(Failure::Input)?;
    let seen: Vec<calibration::View> = views.iter().map(|v| v.seen.clone()).collect();
    result.held_out_px = calibration::held_out_px(&seen, &board, width, height, flags).map_err(Failure::Run)?;
    let names: Vec<String> = views.iter().map(|v| v.name.clone()).collect();
    result.save(&a.out, &names).map_err(Failure::Run)?;
    report(&result, views.len(), &rejected, &a.out);
    Ok(())
}

/// Leaves out the views that fit far worse than the median, then calibrates once more.
fn drop_outliers(
    views: Vec<View>,
    first: Calibration,
    factor: f64,
    rejected: &mut Vec<(String, String)>,
    run: &dyn Fn(&[View]) -> Result<Calibration, String>,
) -> Result<(Vec<View>, Calibration), String> {
    let mut sorted = first.per_view_px.clone();
    sorted.sort_by(f64::total_cmp);
    let median = sorted[sorted.len() / 2];
    let limit = (factor * median).max(1.0);
    let (keep, out): (Vec<(View, f64)>, Vec<(View, f64)>) =
        views.into_iter().zip(first.per_view_px.iter().copied()).partition(|(_, e)| *e <= limit);
    if out.is_empty() {
        return Ok((keep.into_iter().map(|(v, _)| v).collect(), first));
    }
    for (v, e) in out {
        rejected.push((v.name, format!("fits at {e:.2} px RMS, more than {factor} × the median {median:.2} px")));
    }
    let keep: Vec<View> = keep.into_iter().map(|(v, _)| v).collect();
    let result = run(&keep)?;
    Ok((keep, result))
}

fn read_video(
    path: &Path,
    every: u64,
    take: &mut dyn FnMut(String, &Mat) -> Result<(), Failure>,
) -> Result<(), Failure> {
    let name = path.display();
    let mut cap = VideoCapture::from_file(name.to_string(), videoio::CAP_ANY)
        .map_err(|e| Failure::Input(format!("{name}: {}", e.message)))?;
    if !cap.is_opened().unwrap_or(false) {
        return Err(Failure::Input(format!("{name}: OpenCV cannot open it as a video")));
    }
    let mut frame = Mat::default();
    let mut index = 0u64;
    let mut shown = std::time::Instant::now();
    while cap.read(&mut frame).map_err(|e| Failure::Run(format!("{name}: {}", e.message)))? {
        if index.is_multiple_of(every.max(1)) {
            take(format!("{name} frame {index}"), &frame)?;
        }
        if shown.elapsed().as_secs() >= 1 {
            eprint!("\rcalibrate: frame {index}");
            shown = std::time::Instant::now();
        }
        index += 1;
    }
    Ok(())
}

fn with_rejections(error: &str, rejected: &[(String, String)]) -> String {
    let mut msg = format!("posewatch calibrate: {error}");
    for (name, why) in rejected {
        msg.push_str(&format!("\n  {name}: {why}"));
    }
    msg
}

/// A lens that predicts views held out this many times worse than it fits its own is warned
/// of. On OpenCV's left photographs: from all 13, 1.06× with the standard model and 1.11×
/// with the thin prism; from the first 6, 1.11× and 3.0×; from the first 4, 1.49× and 2.2×.
/// It does not see every overfit: from 13, the prism's poses are far worse on views it was
/// not fitted to (`bench vision --only stereo`), while each view's own pose, fitted to it,
/// hides that in its reprojection.
const OVERFIT_RATIO: f64 = 1.5;

fn report(c: &Calibration, used: usize, rejected: &[(String, String)], out: &Path) {
    let s = &c.intrinsics_std;
    let cam = &c.camera;
    println!("calibrated from {used} views: RMS reprojection error {:.3} px", c.rms_px);
    match c.held_out_px {
        Some(held) => {
            println!("  on views it was not fitted to: {held:.3} px (the views held out in {} blocks, in turn)", calibration::HELD_OUT_FOLDS);
            if held > OVERFIT_RATIO * c.rms_px {
                eprintln!(
                    "posewatch calibrate: warning: the lens predicts views it was not fitted to {:.1}× worse than it fits its own: \
                     its coefficients are more than these {used} views pin down. Take more views, spread over the image and tilted, or fit fewer coefficients (--lens standard, --zero-tangent-dist)",
                    held / c.rms_px
                );
            }
        }
        // Three views fit any lens the flags allow: a wild one would pass unseen.
        None => eprintln!(
            "posewatch calibrate: warning: from {used} views the lens cannot be checked on views it was not fitted to; that needs {}. Take more views, spread over the image and tilted",
            calibration::MIN_HELD_OUT_VIEWS
        ),
    }
    println!(
        "  fx {:.2} ± {:.2}  fy {:.2} ± {:.2}  cx {:.2} ± {:.2}  cy {:.2} ± {:.2} (px)",
        cam.fx, s[0], cam.fy, s[1], cam.cx, s[2], cam.cy, s[3]
    );
    println!("  distortion {:?}", cam.dist.iter().map(|d| format!("{d:.5}")).collect::<Vec<_>>());
    for (name, why) in rejected {
        println!("  rejected {name}: {why}");
    }
    println!("→ {}", out.display());
}
