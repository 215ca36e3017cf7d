//! `posewatch pose`: the capture → detect → pose → record stages as a one-shot command over
//! images or one video. It builds the graph in memory and runs it in process, so it runs
//! exactly the code a live graph runs.

use std::path::PathBuf;

use posewatch_engine::stage::params::Choices;
use posewatch_stages::vision::board::BoardSize;
use posewatch_stages::vision::detector::Detector;
use posewatch_stages::vision::refine::{Refiner, REFINERS};
use posewatch_stages::vision::{Solver, DETECTORS, SOLVERS};

use crate::choice;
use crate::failure::Failure;
use crate::run::{absolute, from_all, table, total, InlineGraph};

/// The chessboard, as every command that looks for one takes it.
#[derive(clap::Args)]
pub struct BoardArgs {
    /// Board size in inner corners, COLSxROWS (such as 4x5; charuco:CxR for a ChArUco board).
    #[arg(long, value_parser = choice::text::<BoardSize>)]
    pub board: BoardSize,
    /// Square size in metres.
    #[arg(long)]
    pub square: f64,
    /// Accept a rotation-symmetric board (such as OpenCV's 9x6); its pose may turn by 180°.
    #[arg(long)]
    pub allow_symmetric: bool,
}

#[derive(clap::Args)]
pub struct Args {
    /// Camera file, OpenCV FileStorage YAML (camera_matrix, distortion_coefficients).
    #[arg(long)]
    pub camera: PathBuf,
    #[command(flatten)]
    pub board: BoardArgs,
    #[arg(long, default_value = SOLVERS[0].0, value_parser = choice::of::<Solver>())]
    pub solver: Solver,
    #[arg(long, default_value = DETECTORS[0].0, value_parser = choice::of::<Detector>())]
    pub detector: Detector,
    /// Sub-pixel refinement after cornerSubPix: model, symmetry or subpix (cornerSubPix alone).
    #[arg(long, default_value = REFINERS[0].0, value_parser = choice::of::<Refiner>())]
    pub refine: Refiner,
    /// How long a pose guides the choice between the two planar poses, seconds. Default: 1 for
    /// a video, 0 for photographs (separate views say nothing about each other).
    #[arg(long)]
    pub continuity: Option<f64>,
    /// Also write the track smoothed at this lag, seconds, to STEM-smoothed.csv beside the
    /// poses (for a video; the raw per-frame poses are written as always).
    #[arg(long)]
    pub smooth: Option<f64>,
    /// Where to write the poses (a .tum file is written beside it).
    #[arg(long)]
    pub out: PathBuf,
    /// Image files, or one video file.
    #[arg(required = true)]
    pub inputs: Vec<PathBuf>,
}

const VIDEO_EXTENSIONS: &[&str] = &["avi", "mp4", "mkv", "mov", "webm", "mpg", "mpeg", "m4v"];

/// A file is taken for a video by its extension.
pub fn is_video(path: &std::path::Path) -> bool {
    path.extension().is_some_and(|e| VIDEO_EXTENSIONS.contains(&e.to_string_lossy().to_lowercase().as_str()))
}

pub fn main(args: Args) -> Result<(), Failure> {
    for input in &args.inputs {
        if !input.is_file() {
            return Err(Failure::Input(format!("{}: no such file", input.display())));
        }
    }
    let is_video = args.inputs.len() == 1 && is_video(&args.inputs[0]);
    let source = if is_video {
        format!("video:{}", absolute(&args.inputs[0]))
    } else {
        // One glob pattern per line, each a literal file name.
        let patterns: Vec<String> = args.inputs.iter().map(|p| glob::Pattern::escape(&absolute(p))).collect();
        format!("images:{}", patterns.join("\n"))
    };
    let stem = args.out.file_stem().map(|s| s.to_string_lossy().to_string()).unwrap_or_else(|| "poses".into());
    let out_dir = args
        .out
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("."));
    let continuity = args.continuity.unwrap_or(if is_video { 1.0 } else { 0.0 });
    let board = String::from(args.board.board);
    let board = board.as_str();
    let sym = args.board.allow_symmetric;
    let mut graph = InlineGraph::new("posewatch-pose")
        .stage("capture", "capture", table! { "source" => source, "pacing" => "fast" })
        .stage(
            "detect",
            "detect",
            table! {
                "inputs" => table! { "frames" => from_all("capture.frames") },
                "board" => board,
                "detector" => args.detector.word(),
                "refine" => args.refine.word(),
                "track" => is_video,
                "budget_ms" => 0.0,
                "allow_symmetric" => sym,
            },
        )
        .stage(
            "pose",
            "pose",
            table! {
                "inputs" => table! { "corners" => from_all("detect.corners") },
                "camera" => absolute(&args.camera),
                "board" => board,
                "square" => args.board.square,
                "solver" => args.solver.word(),
                "continuity_s" => continuity,
                "allow_symmetric" => sym,
                "smooth_s" => args.smooth.unwrap_or(0.0),
            },
        )
        .stage(
            "record",
            "record",
            table! { "inputs" => table! { "poses" => from_all("pose.poses") }, "name" => stem.as_str() },
        );
    if args.smooth.is_some() {
        let inputs = table! { "poses" => from_all("pose.smoothed") };
        graph = graph.stage(
            "record-smoothed",
            "record",
            table! { "inputs" => inputs, "name" => format!("{stem}-smoothed") },
        );
    }
    let summary = graph.run(out_dir, false)?;
    let (rows, frames) = (total(&summary, "rows"), total(&summary, "frames"));
    if rows == 0 && frames > 0 {
        return Err(Failure::Input(format!("posewatch pose: no {} board found in any of the {frames} frames: is the board size right (inner corners, COLSxROWS)?", args.board.board)));
    }
    eprintln!("posewatch pose: {rows} poses from {frames} frames → {}", args.out.display());
    Ok(())
}
