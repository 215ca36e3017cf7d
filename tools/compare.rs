//! `posewatch compare`: a recorded flight, offline. It runs `configs/flight-replay.toml` (built
//! into the binary) in process with its inputs set from the command line, so the offline
//! command and the replay graph are one thing, and a live graph runs the same stages; then
//! it writes the report (`posewatch report`).

use std::path::{Path, PathBuf};

use posewatch_engine::graph::Override;
use posewatch_engine::stage::params::Choices;
use posewatch_stages::flight::frames::PoseText;
use posewatch_stages::flight::track::{Hold, HOLDS};
use posewatch_stages::kinds::compare::OffsetClock;
use posewatch_stages::study::sample::MeasuredWith;

use crate::choice;
use crate::failure::Failure;
use crate::pose::BoardArgs;
use crate::run::{absolute, run_inline};

/// The replay graph, as the repository ships it.
pub const REPLAY_GRAPH: &str = include_str!("../configs/flight-replay.toml");

#[derive(clap::Args)]
pub struct Args {
    /// The frames, a glob (sorted by name), or --video.
    #[arg(long, conflicts_with = "video")]
    pub frames: Option<String>,
    #[arg(long)]
    pub video: Option<PathBuf>,
    /// CSV `source,t_unix_s`: each frame's capture time on the clock that stamped the tlog.
    #[arg(long)]
    pub frame_times: PathBuf,
    #[arg(long)]
    pub camera: PathBuf,
    #[command(flatten)]
    pub board: BoardArgs,
    /// The board's pose in the drone's body frame (FRD): X,Y,Z,ROLL,PITCH,YAW in m and deg.
    #[arg(long, allow_hyphen_values = true, value_parser = choice::text::<PoseText>)]
    pub board_mount: PoseText,
    /// The drone's log: a tlog, or an ArduPilot DataFlash .bin.
    #[arg(long)]
    pub telemetry: PathBuf,
    /// error_model.json from `posewatch study accuracy`.
    #[arg(long)]
    pub model: PathBuf,
    /// The drone's pose at a camera time: interpolate, or zoh (the seed's zero-order hold;
    /// the band then holds what the hold misses).
    #[arg(long, default_value = HOLDS[0].0, value_parser = choice::of::<Hold>())]
    pub hold: Hold,
    /// Leave the poses outside the error model's training range (whose bands are its
    /// extrapolation) out of the statistics and the verdict.
    #[arg(long)]
    pub in_range_only: bool,
    /// Use a model measured with another board or camera anyway (the report says so).
    #[arg(long)]
    pub allow_other_board: bool,
    /// fit: the clock offset between camera and telemetry is estimated; shared: one host
    /// clock stamped both (as in the seed), the offset is --time-offset and the drone
    /// estimator's latency is estimated instead.
    #[arg(long, default_value = "fit", value_parser = choice::of::<OffsetClock>())]
    pub clock: OffsetClock,
    /// Drone clock − camera clock (s): the first guess with --clock fit, the known value with --clock shared.
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    pub time_offset: f64,
    /// Refuse a flight with fewer camera poses than this share with a band: inside the model's
    /// training range, or (unless --in-range-only) outside it with an extrapolated band.
    #[arg(long, default_value_t = 0.5)]
    pub min_in_range: f64,
    #[arg(long)]
    pub out: PathBuf,
    #[arg(long, short)]
    pub quiet: bool,
}

fn exists(p: &Path, what: &str) -> Result<(), Failure> {
    if p.is_file() {
        Ok(())
    } else {
        Err(Failure::Input(format!("{}: no such file ({what})", p.display())))
    }
}

/// The log's pose messages, counted: a log with none is refused before anything runs.
fn check_telemetry(path: &Path) -> Result<String, Failure> {
    let data = std::fs::read(path).map_err(|e| Failure::Input(format!("{}: {e}", path.display())))?;
    let (mut attitude, mut position) = (0u64, 0u64);
    let kind = if posewatch_stages::telemetry::dataflash::looks_like(&data) {
        posewatch_stages::telemetry::dataflash::read(&data, |r| match r.format.name.as_str() {
            "ATT" => attitude += 1,
            "POS" | "GPS" => position += 1,
            _ => {}
        });
        "bin"
    } else {
        posewatch_stages::telemetry::tlog::read(&data, |_, p| {
            use mavlink::ardupilotmega::MavMessage::*;
            match p.decode() {
                Some(ATTITUDE(_) | ATTITUDE_QUATERNION(_)) => attitude += 1,
                Some(LOCAL_POSITION_NED(_) | GLOBAL_POSITION_INT(_)) => position += 1,
                _ => {}
            }
        });
        "tlog"
    };
    if attitude == 0 || position == 0 {
        return Err(Failure::Input(format!(
            "{}: {attitude} attitude and {position} position messages: the drone's pose needs both (ATTITUDE and LOCAL_POSITION_NED or GLOBAL_POSITION_INT in a tlog; ATT and POS or GPS in a DataFlash log)",
            path.display()
        )));
    }
    Ok(format!("{kind}:{}", absolute(path)))
}

/// The replay graph's settings from the command line, checked.
pub fn overrides(a: &Args) -> Result<Vec<Override>, Failure> {
    let source = match (&a.frames, &a.video) {
        (Some(glob), None) => format!("images:{}", absolute(Path::new(glob))),
        (None, Some(v)) => {
            exists(v, "--video")?;
            format!("video:{}", absolute(v))
        }
        _ => return Err(Failure::Input("expected one of --frames GLOB and --video FILE".into())),
    };
    exists(&a.frame_times, "--frame-times")?;
    exists(&a.camera, "--camera")?;
    exists(&a.telemetry, "--telemetry")?;
    // The model is read here for a clear error naming it (another version, not a model,
    // another board or camera).
    let board = posewatch_stages::vision::board::Board::new(a.board.board, a.board.square, true)
        .map_err(|e| Failure::Input(format!("--board: {e}")))?;
    let camera = posewatch_stages::vision::camera::Camera::load(&a.camera).map_err(Failure::Input)?;
    let measured_with = MeasuredWith::of(&board, &camera);
    let bander = posewatch_stages::study::error_model::Bander::load(&a.model, 2.0, &measured_with, a.allow_other_board)
        .map_err(Failure::Input)?;
    if let Some(d) = &bander.other_board {
        eprintln!("posewatch compare: warning: {} was measured with {d}; used anyway (--allow-other-board), and the report says so", a.model.display());
    }
    let telemetry = check_telemetry(&a.telemetry)?;
    let set = |stage: &str, param: &str, value: toml::Value| Override {
        stage: stage.to_string(),
        param: param.to_string(),
        value,
    };
    let board = || toml::Value::from(String::from(a.board.board));
    let list = vec![
        set("capture", "source", source.into()),
        set("capture", "frame_times", absolute(&a.frame_times).into()),
        set("detect", "board", board()),
        set("pose", "board", board()),
        set("pose", "square", a.board.square.into()),
        set("detect", "allow_symmetric", a.board.allow_symmetric.into()),
        set("pose", "allow_symmetric", a.board.allow_symmetric.into()),
        set("pose", "camera", absolute(&a.camera).into()),
        set("error-model", "model", absolute(&a.model).into()),
        set("error-model", "camera", absolute(&a.camera).into()),
        set("error-model", "board", board()),
        set("error-model", "square", a.board.square.into()),
        set("error-model", "allow_other_board", a.allow_other_board.into()),
        set("compare", "clock", a.clock.word().into()),
        set("compare", "time_offset_s", a.time_offset.into()),
        set("telemetry", "source", telemetry.into()),
        set("compare", "board_mount", String::from(a.board_mount.clone()).into()),
        set("compare", "hold", a.hold.word().into()),
        set("compare", "in_range_only", a.in_range_only.into()),
    ];
    Ok(list)
}

pub fn main(a: Args) -> Result<(), Failure> {
    let overrides = overrides(&a)?;
    std::fs::create_dir_all(&a.out).map_err(|e| Failure::Run(format!("{}: cannot create: {e}", a.out.display())))?;
    let run = run_inline("configs/flight-replay.toml", REPLAY_GRAPH, &overrides, a.out.clone(), a.quiet)?;
    let json: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(a.out.join("compare.json"))
            .map_err(|e| Failure::Run(format!("{}: {e}", a.out.join("compare.json").display())))?,
    )
    .map_err(|e| Failure::Run(e.to_string()))?;
    // Every pose has a band, in range or extrapolated; with --in-range-only only the first count.
    let in_range = json["in_range_fraction"].as_f64().unwrap_or(0.0);
    if a.in_range_only && in_range < a.min_in_range {
        return Err(Failure::Input(format!(
            "only {:.0} % of the camera poses lie inside the training range of {} (--min-in-range {:.0} %, --in-range-only): drop --in-range-only to use the others with their extrapolated bands, or study the camera over the distances and angles of this flight",
            100.0 * in_range,
            a.model.display(),
            100.0 * a.min_in_range
        )));
    }
    crate::report::flight::write(&a.out, false).map_err(Failure::Run)?;
    if !a.quiet {
        for text in run.reports.iter().filter_map(|r| r.summary.as_deref()) {
            println!("{text}");
        }
        eprintln!("posewatch compare: report in {}", a.out.join("report.html").display());
    }
    Ok(())
}
