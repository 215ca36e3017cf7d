//! The `posewatch` command line: one module per subcommand.

mod align;
mod bands;
mod bench;
mod calibrate;
mod campaign;
mod check;
mod choice;
mod compare;
mod docs;
mod failure;
mod plan;
mod plot;
mod pose;
mod rbf;
mod report;
mod rpe;
mod run;
mod schema;
mod study;
mod synth;
mod telemetry;

use std::process::ExitCode;

use clap::{CommandFactory, Parser, Subcommand};

use failure::Failure;

#[derive(Parser)]
#[command(
    name = "posewatch",
    version,
    about = "Measures how well a drone knows its own pose, against a camera watching a board on it"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

// Parsed once per run: the size of its largest arguments costs nothing.
#[allow(clippy::large_enum_variant)]
#[derive(Subcommand)]
enum Command {
    /// Validate a graph file without running it.
    Check(check::Args),
    /// The JSON Schema of graph files, for editors that check TOML as it is typed.
    Schema,
    /// The reference pages of docs/ that are made from the code.
    #[command(subcommand)]
    Docs(docs::Command),
    /// Run a graph: one process per stage over shared memory (or threads with --inproc).
    Run(run::Args),
    /// Calibrate a camera from chessboard views: writes an OpenCV FileStorage camera file.
    Calibrate(calibrate::Args),
    /// Poses of a chessboard in images or a video, as poses.csv.
    Pose(pose::Args),
    /// Render an exact ground-truth sequence: frames (PNG and/or video), truth.csv, truth.tum.
    Synth(synth::Args),
    /// MAVLink telemetry logs.
    #[command(subcommand)]
    Telemetry(telemetry::Command),
    /// Absolute trajectory error of an estimate against a reference (TUM), as evo's evo_ape computes it.
    Align(align::Args),
    /// Relative pose error of an estimate against a reference (TUM), as evo's evo_rpe computes it.
    Rpe(rpe::Args),
    /// RBF error models (Matlab's newrb): train and predict.
    #[command(subcommand)]
    Rbf(rbf::Command),
    /// σ of each camera pose's error from an error model (as the error-model stage gives it).
    Bands(bands::Args),
    /// A recorded flight against the camera: the drone's pose error, with the report.
    Compare(compare::Args),
    /// The flight report (HTML, Markdown, PNG, JSON, TUM) from a comparison's folder, or combined over a folder of camera posts' folders.
    Report(report::Args),
    /// Many flights in one answer: whether the drone's σ differs between the levels of each condition.
    Campaign(campaign::Args),
    /// Before a flight: the drone's σ interval it will give and whether its verdict will be decided.
    Plan(plan::Args),
    /// Studies of the camera system itself.
    #[command(subcommand)]
    Study(study::Command),
    /// Measure the engine.
    #[command(subcommand)]
    Bench(bench::Command),
    /// One stage of a running graph (started by `posewatch run`, not by hand).
    #[command(hide = true)]
    Stage(run::StageCmd),
    /// The receiving side of `posewatch bench transport`.
    #[command(hide = true)]
    BenchPeer(bench::PeerArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Check(a) => check::main(a),
        Command::Schema => schema::main(),
        Command::Docs(c) => docs::main(c, Cli::command()),
        Command::Run(a) => run::main(a),
        Command::Pose(a) => pose::main(a),
        Command::Calibrate(a) => calibrate::main(a),
        Command::Synth(a) => synth::main(a),
        Command::Telemetry(c) => telemetry::main(c),
        Command::Align(a) => align::main(a),
        Command::Rpe(a) => rpe::main(a),
        Command::Rbf(c) => rbf::main(c),
        Command::Study(c) => study::main(c),
        Command::Bands(a) => bands::main(a),
        Command::Compare(a) => compare::main(a),
        Command::Report(a) => report::main(a),
        Command::Campaign(a) => campaign::main(a),
        Command::Plan(a) => plan::main(a),
        Command::Bench(c) => bench::main(c),
        Command::Stage(a) => run::stage_main(a),
        Command::BenchPeer(a) => bench::peer_main(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(Failure::Input(m)) => {
            eprintln!("{m}");
            ExitCode::from(2)
        }
        Err(Failure::Run(m)) => {
            eprintln!("posewatch: {m}");
            ExitCode::from(1)
        }
        Err(Failure::DataLost(m)) => {
            eprintln!("posewatch: {m}");
            ExitCode::from(3)
        }
        Err(Failure::Stage(e)) => {
            eprintln!("posewatch: {e}");
            ExitCode::from(e.kind.exit_code())
        }
    }
}
