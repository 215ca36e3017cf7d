//! `posewatch bench live --cores N [--hd]`: the live graph on a recorded flight at its real pace
//! (`configs/live-replay.toml`), every process pinned to the first N cores, as on a
//! single-board computer. A flight is generated first (unpinned: it stands in for the
//! recording), then replayed; the figures come from the run's own run.json:
//! - capture → compare latency, p50 / p99 / max, of the frames that got through, and of
//!   those captured after compare's warm-up (the first 3 s of frames wait for its first,
//!   provisional, estimate, which no percentile of a short run can hide), and how long after
//!   the first pose the first comparison came;
//! - the share of *all* captured frames done within one frame period (a frame skipped,
//!   lost, without a board or still held at the end counts as not done);
//! - each stage's share of a core over the run (start-up included);
//! - and, separately, the same graph idle (one frame, then nothing from camera or drone for
//!   a while): the CPU all its processes use, supervisor included, from /proc.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use super::procfs::{children, cpu_ticks, ticks_per_s};
use crate::failure::Failure;

/// The replay both live benches run: a generated flight, on the first N cores.
#[derive(clap::Args)]
pub struct Replay {
    /// Cores the graph may use: the first N (CPU 0 to N-1).
    #[arg(long, default_value_t = 1)]
    pub cores: usize,
    /// Seconds of flight to replay.
    #[arg(long, default_value_t = 30.0)]
    pub seconds: f64,
    #[arg(long, default_value_t = 30.0)]
    pub fps: f64,
}

impl Replay {
    pub fn check(&self) -> Result<(), Failure> {
        let online = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
        if self.cores == 0 || self.cores > online {
            return Err(Failure::Input(format!("--cores {}: this machine has {online}", self.cores)));
        }
        Ok(())
    }
}

#[derive(clap::Args)]
pub struct Args {
    #[command(flatten)]
    pub replay: Replay,
    /// Replay a 1280×720 flight (camera `configs/camera_1280x720.yml`, error model
    /// `configs/error_model_1280x720.json`) where the default is 640×480.
    #[arg(long)]
    pub hd: bool,
    /// Replay the flight as a field camera sends it (`synth --look field --format mjpeg`:
    /// motion blur, rolling shutter, sensor noise, MJPEG at the camera's quality) where the
    /// default is a clean, lossless grey AVI.
    #[arg(long)]
    pub mjpeg: bool,
    /// Seconds the idle graph is measured for (after it has settled).
    #[arg(long, default_value_t = 10.0)]
    pub idle_s: f64,
    #[arg(long, default_value = "configs/live-replay.toml")]
    pub graph: PathBuf,
    /// STAGE.PARAM=VALUE for the replay, as `posewatch run --set` (to measure a setting
    /// against the graph's own, side by side).
    #[arg(long = "set")]
    pub set: Vec<String>,
    /// Keep the flight and the runs' output here (else a temporary folder, removed).
    #[arg(long)]
    pub keep: Option<PathBuf>,
    #[arg(long)]
    pub json: Option<PathBuf>,
}

pub fn main(a: Args) -> Result<(), Failure> {
    a.replay.check()?;
    let dir = a
        .keep
        .clone()
        .unwrap_or_else(|| std::env::temp_dir().join(format!("posewatch-bench-live-{}", std::process::id())));
    std::fs::create_dir_all(&dir).map_err(|e| Failure::Run(format!("{}: {e}", dir.display())))?;
    let result = measure(&a, &dir);
    if a.keep.is_none() {
        let _ = std::fs::remove_dir_all(&dir);
    }
    let doc = result?;
    if let Some(path) = &a.json {
        std::fs::write(path, serde_json::to_vec_pretty(&doc).unwrap_or_default())
            .map_err(|e| Failure::Run(format!("{}: {e}", path.display())))?;
    }
    Ok(())
}

fn measure(a: &Args, dir: &Path) -> Result<serde_json::Value, Failure> {
    let flight = dir.join("flight");
    let mut sets = generate_flight(&flight, a.replay.seconds, a.replay.fps, a.hd, a.mjpeg)?;
    if a.hd {
        sets.extend(file_sets(true)?);
    }
    let out = dir.join("replay");
    sets.extend(a.set.iter().cloned());
    eprintln!("bench live: replaying it through {} on {} core(s)", a.graph.display(), a.replay.cores);
    run_graph(a, &out, &sets)?;
    let run = read_json(&out.join("run.json"))?;
    let replay = replay_figures(&run)?;
    eprintln!("bench live: the same graph idle for {:.0} s", a.idle_s);
    let idle = idle_share(a, dir, &flight)?;
    print(a, &replay, idle);
    Ok(
        serde_json::json!({ "graph": a.graph, "set": a.set, "hd": a.hd, "mjpeg": a.mjpeg, "cores": a.replay.cores, "fps": a.replay.fps, "seconds": a.replay.seconds, "replay": replay, "idle_cpu_share": idle }),
    )
}

/// A flight generated into `flight` (a video with FRAMES.csv, and a tlog), at 640×480 or
/// (`hd`) 1280×720, clean and lossless or (`mjpeg`) as a field camera sends it, and the
/// `--set`s that replay it through the live graph.
pub(crate) fn generate_flight(
    flight: &Path,
    seconds: f64,
    fps: f64,
    hd: bool,
    mjpeg: bool,
) -> Result<Vec<String>, Failure> {
    eprintln!("bench: generating {seconds:.0} s of flight at {fps} fps in {}", flight.display());
    let s = |v: f64| v.to_string();
    let camera = if hd { "configs/camera_1280x720.yml" } else { "configs/camera_640x480.yml" };
    posewatch(
        &[
            "synth",
            "--camera",
            camera,
            "--board",
            "4x5",
            "--square",
            "0.1",
            "--trajectory",
            "flight",
            "--seconds",
            &s(seconds),
            "--fps",
            &s(fps),
            "--look",
            if mjpeg { "field" } else { "clean" },
            "--format",
            if mjpeg { "mjpeg" } else { "video" },
            "--out",
        ],
        &[flight],
        None,
    )?;
    Ok(vec![
        format!("capture.source=video:{}", flight.join("video.avi").display()),
        format!("capture.frame_times={}", flight.join("FRAMES.csv").display()),
        format!("telemetry.source=tlog:{}", flight.join("flight.tlog").display()),
    ])
}

/// The live graph's camera and error model, as absolute `--set`s: the HD ones, or (for a
/// graph read from another folder than its own) the 640×480 ones it names.
pub(crate) fn file_sets(hd: bool) -> Result<Vec<String>, Failure> {
    let abs = |p: &str| {
        std::fs::canonicalize(p)
            .map(|p| p.display().to_string())
            .map_err(|e| Failure::Input(format!("{p}: {e} (run the bench from the repository's root)")))
    };
    let (camera, model) = match hd {
        true => (abs("configs/camera_1280x720.yml")?, abs("configs/error_model_1280x720.json")?),
        false => (abs("configs/camera_640x480.yml")?, abs("configs/error_model.json")?),
    };
    Ok(vec![
        format!("pose.camera={camera}"),
        format!("error-model.camera={camera}"),
        format!("error-model.model={model}"),
    ])
}

/// Runs `posewatch ARGS PATHS`, pinned to `cores` if given, and waits for it.
pub(crate) fn posewatch(args: &[&str], paths: &[&Path], cores: Option<usize>) -> Result<(), Failure> {
    let mut cmd = Command::new(std::env::current_exe().map_err(|e| Failure::Run(e.to_string()))?);
    cmd.args(args).args(paths).stdout(Stdio::null()).stderr(Stdio::piped());
    if let Some(n) = cores {
        pin(&mut cmd, n);
    }
    let done = cmd.output().map_err(|e| Failure::Run(format!("posewatch {}: {e}", args[0])))?;
    if !done.status.success() {
        return Err(Failure::Run(format!(
            "posewatch {} failed ({}): {}",
            args[0],
            done.status,
            String::from_utf8_lossy(&done.stderr).trim()
        )));
    }
    Ok(())
}

fn run_graph(a: &Args, out: &Path, sets: &[String]) -> Result<(), Failure> {
    let graph = a.graph.to_string_lossy().to_string();
    let mut args = vec!["run", graph.as_str()];
    for s in sets {
        args.extend(["--set", s.as_str()]);
    }
    args.push("--out");
    posewatch(&args, &[out], Some(a.replay.cores))
}

/// The stage processes inherit the supervisor's affinity, so pinning it pins the graph.
pub(crate) fn pin(cmd: &mut Command, cores: usize) {
    use std::os::unix::process::CommandExt;
    // SAFETY: only sched_setaffinity, async-signal-safe, between fork and exec.
    unsafe {
        cmd.pre_exec(move || {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            for c in 0..cores {
                libc::CPU_SET(c, &mut set);
            }
            if libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        })
    };
}

pub(crate) fn read_json(path: &Path) -> Result<serde_json::Value, Failure> {
    let text = std::fs::read(path).map_err(|e| Failure::Run(format!("{}: {e}", path.display())))?;
    serde_json::from_slice(&text).map_err(|e| Failure::Run(format!("{}: {e}", path.display())))
}

/// The figures of a replay, from its run.json.
fn replay_figures(run: &serde_json::Value) -> Result<serde_json::Value, Failure> {
    let stages = run["stages"].as_array().ok_or_else(|| Failure::Run("run.json has no stages".into()))?;
    let stage = |name: &str| {
        stages
            .iter()
            .find(|s| s["stage"] == name)
            .ok_or_else(|| Failure::Run(format!("run.json has no stage `{name}`")))
    };
    let (capture, detect, compare) = (stage("capture")?, stage("detect")?, stage("compare")?);
    let frames = capture["processed"].as_u64().unwrap_or(0);
    let e2e = &compare["end_to_end"];
    let wall_s = run["wall_s"].as_f64().unwrap_or(0.0);
    let cpu: serde_json::Map<String, serde_json::Value> = stages
        .iter()
        .map(|s| {
            (
                s["stage"].as_str().unwrap_or("?").to_string(),
                serde_json::json!(s["cpu_s"].as_f64().unwrap_or(0.0) / wall_s.max(1e-9)),
            )
        })
        .collect();
    Ok(serde_json::json!({
        "wall_s": wall_s,
        "frames": frames,
        "skipped_by_detect": detect["inputs"][0]["skipped"],
        "board_not_found": detect["counters"]["missed"],
        "done_at_compare": e2e["count"],
        "within_period": compare["within_period"],
        "within_period_share": compare["within_period"].as_u64().unwrap_or(0) as f64 / frames.max(1) as f64,
        "period_ms": compare["period_ms"],
        "p50_ms": e2e["p50_us"].as_f64().unwrap_or(f64::NAN) / 1e3,
        "p99_ms": e2e["p99_us"].as_f64().unwrap_or(f64::NAN) / 1e3,
        "max_ms": e2e["max_us"].as_f64().unwrap_or(f64::NAN) / 1e3,
        "cpu_share": cpu,
        // What capture spends on a frame (a video's decoding, mostly), ms of CPU.
        "capture_cpu_ms_per_frame": capture["cpu_s"].as_f64().unwrap_or(f64::NAN) * 1e3 / frames.max(1) as f64,
        // How long after the first pose reached compare the first was compared (wall clock).
        "first_comparison_s": compare["counters"]["first_comparison_ms"].as_f64().unwrap_or(f64::NAN) / 1e3,
        // After compare's warm-up (its first estimate): the steady latency.
        "settled_after_s": compare["settled"]["after_s"],
        "settled_frames": compare["settled"]["end_to_end"]["count"],
        "settled_p50_ms": compare["settled"]["end_to_end"]["p50_us"].as_f64().unwrap_or(f64::NAN) / 1e3,
        "settled_p99_ms": compare["settled"]["end_to_end"]["p99_us"].as_f64().unwrap_or(f64::NAN) / 1e3,
        "settled_max_ms": compare["settled"]["end_to_end"]["max_us"].as_f64().unwrap_or(f64::NAN) / 1e3,
        "settled_within_period_share": compare["settled"]["within_period"].as_u64().unwrap_or(0) as f64 / compare["settled"]["end_to_end"]["count"].as_u64().unwrap_or(0).max(1) as f64,
    }))
}

/// The CPU share of a core that the live graph uses with nothing arriving: one image, then
/// a frame due only in 1000 s, and telemetry on a UDP port nobody sends to. Measured from
/// /proc over `idle_s`, after 5 s for start-up, over the supervisor and every stage.
fn idle_share(a: &Args, dir: &Path, flight: &Path) -> Result<f64, Failure> {
    let still = dir.join("idle-frame");
    std::fs::create_dir_all(&still).map_err(|e| Failure::Run(format!("{}: {e}", still.display())))?;
    first_frame_png(&flight.join("video.avi"), &still.join("000000.png"))?;
    let port = std::net::UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .map_err(|e| Failure::Run(format!("no free UDP port: {e}")))?
        .port();
    let graph = a.graph.to_string_lossy().to_string();
    let out = dir.join("idle");
    let mut sets = vec![
        format!("capture.source=images:{}/*.png", still.display()),
        "capture.fps=0.001".to_string(),
        "capture.frame_times=".to_string(),
        format!("telemetry.source=udp:127.0.0.1:{port}"),
    ];
    if a.hd {
        sets.extend(file_sets(true)?);
    }
    let mut cmd = Command::new(std::env::current_exe().map_err(|e| Failure::Run(e.to_string()))?);
    cmd.args(["run", graph.as_str()]);
    for s in &sets {
        cmd.args(["--set", s.as_str()]);
    }
    cmd.arg("--out").arg(&out).stdout(Stdio::null()).stderr(Stdio::null());
    pin(&mut cmd, a.replay.cores);
    let mut child = cmd.spawn().map_err(|e| Failure::Run(format!("posewatch run: {e}")))?;
    let settle = Instant::now() + Duration::from_secs(5);
    while Instant::now() < settle {
        if let Ok(Some(status)) = child.try_wait() {
            return Err(Failure::Run(format!("the idle graph ended early ({status})")));
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    let family = |root: u32| -> Vec<u32> { std::iter::once(root).chain(children(root)).collect() };
    let before: u64 = family(child.id()).iter().map(|p| cpu_ticks(*p)).sum();
    let t0 = Instant::now();
    std::thread::sleep(Duration::from_secs_f64(a.idle_s));
    let after: u64 = family(child.id()).iter().map(|p| cpu_ticks(*p)).sum();
    let elapsed = t0.elapsed().as_secs_f64();
    // SAFETY: kill() on our own child; SIGINT asks the supervisor for a graceful stop.
    unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGINT) };
    let _ = child.wait();
    Ok(after.saturating_sub(before) as f64 / ticks_per_s() / elapsed)
}

fn first_frame_png(video: &Path, png: &Path) -> Result<(), Failure> {
    use opencv::prelude::*;
    let mut cap =
        opencv::videoio::VideoCapture::from_file(video.to_string_lossy().to_string(), opencv::videoio::CAP_ANY)
            .map_err(|e| Failure::Run(e.message))?;
    let mut frame = opencv::core::Mat::default();
    if !cap.read(&mut frame).map_err(|e| Failure::Run(e.message))? {
        return Err(Failure::Run(format!("{}: no frame", video.display())));
    }
    match opencv::imgcodecs::imwrite(png.to_string_lossy().to_string(), &frame, &opencv::core::Vector::new()) {
        Ok(true) => Ok(()),
        _ => Err(Failure::Run(format!("{}: cannot write", png.display()))),
    }
}

fn print(a: &Args, r: &serde_json::Value, idle: f64) {
    let f = |k: &str| r[k].as_f64().unwrap_or(f64::NAN);
    let n = |k: &str| r[k].as_u64().unwrap_or(0);
    println!(
        "bench live: {} on {} core(s), {:.0} s of {} {} flight at {} fps ({:.1} s wall){}",
        a.graph.display(),
        a.replay.cores,
        a.replay.seconds,
        if a.hd { "1280×720" } else { "640×480" },
        if a.mjpeg { "MJPEG (field look)" } else { "raw grey" },
        a.replay.fps,
        f("wall_s"),
        a.set.iter().map(|s| format!(" --set {s}")).collect::<String>()
    );
    println!(
        "  capture → compare: p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms, over the {} frames done",
        f("p50_ms"),
        f("p99_ms"),
        f("max_ms"),
        n("done_at_compare")
    );
    println!(
        "  first comparison {:.1} s after the first pose reached compare (provisional until settle_s)",
        f("first_comparison_s")
    );
    println!("  after compare's warm-up ({:.1} s in): p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms, {:.1} % within a frame period, over {} frames", f("settled_after_s"), f("settled_p50_ms"), f("settled_p99_ms"), f("settled_max_ms"), 100.0 * f("settled_within_period_share"), n("settled_frames"));
    println!("  frames: {} captured, {} skipped by detect (queue latest), {} without a board found; {:.1} % done within a frame period ({:.1} ms)", n("frames"), n("skipped_by_detect"), n("board_not_found"), 100.0 * f("within_period_share"), f("period_ms"));
    let shares: Vec<String> = r["cpu_share"]
        .as_object()
        .map(|m| m.iter().map(|(k, v)| format!("{k} {:.1} %", 100.0 * v.as_f64().unwrap_or(0.0))).collect())
        .unwrap_or_default();
    println!("  cpu (share of a core, start-up included): {}", shares.join(", "));
    println!("  capture: {:.2} ms of CPU a frame (the video's decoding, mostly)", f("capture_cpu_ms_per_frame"));
    println!("  idle graph: {:.2} % of a core (supervisor and every stage)", 100.0 * idle);
}
