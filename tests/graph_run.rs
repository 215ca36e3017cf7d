//! Real graphs, real processes, real shared memory: the engine end to end.

mod common;

use std::time::Duration;

use nalgebra::Vector3;
use posewatch_stages::maths::geometry::{angle_between, matrix_from_rvec};
use posewatch_stages::synthetic::sequence::Settings;
use posewatch_stages::synthetic::trajectory::Trajectory;
use posewatch_stages::vision::board::Board;
use posewatch_stages::vision::camera::Camera;

use common::*;

const POSE_COLUMNS: usize = 14; // everything in poses.csv but latency_ms

/// Every graph the repository ships validates as it is.
#[test]
fn shipped_graphs_pass_check() {
    for (graph, stages) in [
        ("configs/demo.toml", 9),
        ("configs/flight-replay.toml", 8),
        ("configs/live.toml", 12),
        ("configs/live-replay.toml", 12),
        ("configs/hd.toml", 4),
        ("configs/demo-two-hosts.toml", 8),
        ("configs/demo-two-posts.toml", 11),
    ] {
        let out = run(&["check", repo(graph).to_str().unwrap()]);
        assert!(out.status.success(), "{graph}: {}", text(&out.stderr));
        assert!(text(&out.stdout).contains(&format!("ok: {stages} stages")), "{graph}: {}", text(&out.stdout));
    }
}

/// A viewer's input (the dashboard's) is refused with queue = "all", where it is written:
/// it must never hold back its producer.
#[test]
fn a_viewer_is_refused_a_queue_that_could_hold_back_its_producer() {
    let dir = tempfile::tempdir().unwrap();
    let g = dir.path().join("demo.toml");
    let graph = std::fs::read_to_string(repo("configs/demo.toml"))
        .unwrap()
        .replace("inputs.stats = \"compare.stats\"", "inputs.stats = { from = \"compare.stats\", queue = \"all\" }");
    std::fs::write(&g, &graph).unwrap();
    let out = run(&["check", g.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2), "{}", text(&out.stdout));
    let line = graph.lines().position(|l| l.contains("queue = \"all\" }") && l.contains("compare.stats")).unwrap() + 1;
    let err = text(&out.stderr);
    assert!(
        err.contains(&format!(":{line}:"))
            && err.contains("input `dashboard.stats` is a viewer's: its queue must be \"latest\""),
        "{err}"
    );
}

#[test]
fn check_names_file_line_and_column_and_exits_2() {
    let dir = tempfile::tempdir().unwrap();
    let g = dir.path().join("bad.toml");
    std::fs::write(
        &g,
        "[stages.capture]\nkind = \"capture\"\nsource = \"synthetic\"\n\n[stages.detect]\nkind = \"detekt\"\n",
    )
    .unwrap();
    let out = run(&["check", g.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    let err = text(&out.stderr);
    assert!(
        err.contains(&format!("{}:6:8: unknown stage kind `detekt`: did you mean `detect`?", g.display())),
        "{err}"
    );
    // `run` refuses the same graph before starting anything.
    let out = run(&["run", g.to_str().unwrap(), "--out", dir.path().join("o").to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));

    // A rotation-symmetric board is refused where it is written, with the reason.
    let sym = dir.path().join("sym.toml");
    std::fs::write(&sym, "[stages.detect]\nkind = \"detect\"\nboard = \"5x5\"\ninputs.frames = \"c.frames\"\n\n[stages.c]\nkind = \"capture\"\nsource = \"images:*.png\"\n").unwrap();
    let out = run(&["check", sym.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    let err = text(&out.stderr);
    assert!(
        err.contains(&format!(
            "{}:3:9: detect.board: board `5x5` (6 x 6 squares) is rotation-symmetric",
            sym.display()
        )),
        "{err}"
    );
    let out = run(&["check", sym.to_str().unwrap(), "--set", "detect.allow_symmetric=true"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    // A smoothing lag the smoother cannot take is refused by check, not at the run's start.
    let out = run(&["check", repo("configs/demo.toml").to_str().unwrap(), "--set", "pose.smooth_s=-1"]);
    assert_eq!(out.status.code(), Some(2));
    let err = text(&out.stderr);
    assert!(err.contains("pose.smooth_s: smoothing lag -1 s: expected more than 0 and at most 5 seconds"), "{err}");
    // A rolling shutter slower than the frame period, or a negative exposure, at its line.
    let shutter = dir.path().join("shutter.toml");
    std::fs::write(&shutter, "[stages.c]\nkind = \"capture\"\nsource = \"synthetic\"\ncamera = \"cam.yml\"\nfps = 30\nexposure_ms = 8\nreadout_ms = 40\n").unwrap();
    let err = text(&run(&["check", shutter.to_str().unwrap()]).stderr);
    assert!(
        err.contains(&format!(
            "{}:7:14: c.readout_ms: readout 40 ms: expected 0 to less than the frame period, 33.3 ms at 30 frames/s",
            shutter.display()
        )),
        "{err}"
    );
    let err = text(
        &run(&["check", shutter.to_str().unwrap(), "--set", "c.readout_ms=20", "--set", "c.exposure_ms=-1"]).stderr,
    );
    assert!(err.contains("c.exposure_ms: exposure -1 ms: expected 0 to the frame period"), "{err}");
    // A JPEG quality outside 1–100 at its line; a preset's readout too slow for the frame
    // rate at the look's.
    let field = dir.path().join("field.toml");
    std::fs::write(&field, "[stages.c]\nkind = \"capture\"\nsource = \"synthetic\"\ncamera = \"cam.yml\"\nfps = 60\nlook = \"field\"\njpeg_quality = 101\n").unwrap();
    let err = text(&run(&["check", field.to_str().unwrap()]).stderr);
    assert!(
        err.contains(&format!("{}:7:16: c.jpeg_quality: jpeg_quality 101: expected 1 to 100", field.display())),
        "{err}"
    );
    let err = text(&run(&["check", field.to_str().unwrap(), "--set", "c.jpeg_quality=60"]).stderr);
    assert!(err.contains(&format!("{}:6:8: c.look: readout 25 ms: expected 0 to less than the frame period, 16.7 ms at 60 frames/s (the `field` look's; set readout_ms to override it)", field.display())), "{err}");
    let out = run(&["check", field.to_str().unwrap(), "--set", "c.jpeg_quality=60", "--set", "c.readout_ms=12"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
}

/// Poses against the renderer's exact truth. Tolerances: the board is 1.0–1.6 m away, its
/// 20 corners span ~100 px, and the renderer adds σ = 2 grey levels of noise. Sub-pixel
/// corners are then good to ~0.05 px, which puts the depth error at a few mm and the
/// rotation error at a few tenths of a degree; the bounds leave room for the worst frame.
fn assert_matches_truth(rows: &[Vec<String>]) {
    let board = Board::parse("4x5", 0.05, false).unwrap();
    let camera = Camera::load(&repo("configs/camera_640x480.yml")).unwrap();
    let script = Settings::new(camera, board, Trajectory::Hover, 30.0, 2.0).script();
    let mut t_err = Vec::new();
    let mut r_err = Vec::new();
    for row in rows {
        let f = |i: usize| row[i].parse::<f64>().unwrap();
        let (r_true, t_true) = script.shot(f(0) as u64).pose.expect("a hover always shows the board");
        let t = Vector3::new(f(3), f(4), f(5));
        t_err.push((t - t_true).norm());
        r_err.push(angle_between(&matrix_from_rvec([f(6), f(7), f(8)]), &r_true).to_degrees());
    }
    t_err.sort_by(f64::total_cmp);
    r_err.sort_by(f64::total_cmp);
    let (t_med, t_max) = (t_err[t_err.len() / 2], t_err[t_err.len() - 1]);
    let (r_med, r_max) = (r_err[r_err.len() / 2], r_err[r_err.len() - 1]);
    assert!(t_med < 0.005 && t_max < 0.02, "translation error median {t_med} m, max {t_max} m");
    assert!(r_med < 0.5 && r_max < 2.0, "rotation error median {r_med}°, max {r_max}°");
}

#[test]
fn ipc_run_is_accurate_and_inproc_gives_the_same_poses() {
    let dir = tempfile::tempdir().unwrap();
    let g = synthetic_graph(dir.path(), 2.0, "fast", "never");
    let ipc_out = dir.path().join("ipc");
    let inproc_out = dir.path().join("inproc");
    let mut child = spawn_run(&g, &ipc_out, &[]);
    let pid = child.id();
    let status = wait_with_deadline(&mut child, Duration::from_secs(120)).expect("the run ends by itself");
    assert!(status.success());
    assert!(leftovers(pid).is_empty(), "left behind: {:?}", leftovers(pid));
    let out = run(&["run", g.to_str().unwrap(), "--out", inproc_out.to_str().unwrap(), "--inproc", "-q"]);
    assert!(out.status.success(), "{}", text(&out.stderr));

    let (header, ipc_rows) = csv(&ipc_out.join("poses.csv"));
    assert_eq!(header.join(","), posewatch_stages::vision::pose_files::POSES_CSV_HEADER);
    assert!(ipc_rows.len() >= 57, "60 frames, at most 3 without a board: got {}", ipc_rows.len());
    for row in &ipc_rows {
        let latency: f64 = row[14].parse().unwrap();
        assert!(latency > 0.0 && latency < 10_000.0, "latency_ms {latency}");
    }
    assert_matches_truth(&ipc_rows);
    let (_, inproc_rows) = csv(&inproc_out.join("poses.csv"));
    let strip = |rows: &[Vec<String>]| rows.iter().map(|r| r[..POSE_COLUMNS].to_vec()).collect::<Vec<_>>();
    assert_eq!(strip(&ipc_rows), strip(&inproc_rows), "the same stages must give the same poses in both transports");
    let tum = std::fs::read_to_string(ipc_out.join("poses.tum")).unwrap();
    assert_eq!(tum.lines().count(), ipc_rows.len());
    let run_json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(ipc_out.join("run.json")).unwrap()).unwrap();
    assert_eq!(run_json["stages"][0]["counters"]["frames"], 60);
}

/// The synthetic camera as a USB one delivers: 120 slots, a tenth dropped and a tenth
/// repeated (the last frame delivered, again, under its own slot's stamp). The counters say
/// how many; no frame is posed twice: each repeat is a frame without a pose (the pose stage
/// knows it by its corners), so the poses are the delivered new frames with a board.
#[test]
fn a_synthetic_usb_camera_drops_and_repeats_and_no_repeat_is_posed() {
    let dir = tempfile::tempdir().unwrap();
    let g = synthetic_graph(dir.path(), 4.0, "fast", "never");
    let out_dir = dir.path().join("out");
    let out = run(&[
        "run",
        g.to_str().unwrap(),
        "--out",
        out_dir.to_str().unwrap(),
        "--inproc",
        "-q",
        "--set",
        "capture.drop=0.1",
        "--set",
        "capture.repeat=0.1",
        "--set",
        "capture.frame_jitter_ms=2",
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let run_json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out_dir.join("run.json")).unwrap()).unwrap();
    let counter = |stage: &str, name: &str| {
        run_json["stages"].as_array().unwrap().iter().find(|s| s["stage"] == stage).unwrap()["counters"][name]
            .as_u64()
            .unwrap()
    };
    let (dropped, repeated, frames) =
        (counter("capture", "dropped"), counter("capture", "repeated"), counter("capture", "frames"));
    assert_eq!(frames + dropped, 120);
    // ±4σ of a binomial of 120 at 0.1: 5 to 19.
    assert!(
        (5..=19).contains(&dropped) && (5..=19).contains(&repeated),
        "{dropped} dropped, {repeated} repeated of 120"
    );
    assert_eq!(counter("pose", "repeated_frames"), repeated, "the pose stage must know every repeat, and nothing else");
    let (_, rows) = csv(&out_dir.join("poses.csv"));
    assert!(
        rows.len() as u64 + repeated <= frames && rows.len() as u64 + repeated + 6 >= frames,
        "{} poses of {frames} frames, {repeated} of them repeats",
        rows.len()
    );
    let mut times: Vec<f64> = rows.iter().map(|r| r[2].parse().unwrap()).collect();
    times.dedup();
    assert_eq!(times.len(), rows.len(), "a stamp posed twice");
}

#[test]
fn a_killed_stage_is_restarted_and_the_run_goes_on() {
    let dir = tempfile::tempdir().unwrap();
    let g = synthetic_graph(dir.path(), 4.0, "realtime", "on-failure");
    let out_dir = dir.path().join("out");
    let mut child = spawn_run(&g, &out_dir, &[]);
    let pid = child.id();
    let detect = stage_pid(pid, "detect");
    std::thread::sleep(Duration::from_millis(1500));
    // SAFETY: signalling a process this test's child started.
    unsafe { libc::kill(detect as i32, libc::SIGKILL) };
    let status = wait_with_deadline(&mut child, Duration::from_secs(60)).expect("the run ends by itself");
    let output = child.wait_with_output().unwrap();
    let err = text(&output.stderr);
    assert!(status.success(), "{err}");
    assert!(err.contains("stage `detect` was killed by signal 9") && err.contains("restart 1/3"), "{err}");
    let (_, rows) = csv(&out_dir.join("poses.csv"));
    assert!(rows.len() > 60, "poses before and after the restart: {}", rows.len());
    let run_json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out_dir.join("run.json")).unwrap()).unwrap();
    assert_eq!(run_json["restarts"][0]["stage"], "detect");
    assert!(leftovers(pid).is_empty(), "left behind: {:?}", leftovers(pid));
    assert!(children(pid).is_empty());
}

#[test]
fn a_killed_stage_without_restart_stops_the_graph() {
    let dir = tempfile::tempdir().unwrap();
    let g = synthetic_graph(dir.path(), 20.0, "realtime", "never");
    let mut child = spawn_run(&g, &dir.path().join("o"), &["--grace", "2"]);
    let pid = child.id();
    let pose = stage_pid(pid, "pose");
    // The source starts last, once every stage is connected: a kill before that is a
    // failure to start, not the one under test.
    stage_pid(pid, "capture");
    std::thread::sleep(Duration::from_millis(1000));
    unsafe { libc::kill(pose as i32, libc::SIGKILL) };
    let status = wait_with_deadline(&mut child, Duration::from_secs(30)).expect("the graph stops");
    let err = text(&child.wait_with_output().unwrap().stderr);
    assert_eq!(status.code(), Some(1), "{err}");
    assert!(
        err.contains("stage `pose` was killed by signal 9; the graph stops, since its restart policy is never"),
        "{err}"
    );
    assert!(leftovers(pid).is_empty(), "left behind: {:?}", leftovers(pid));
}

/// A stage whose configuration is at fault (a camera file of another image size than the
/// frames) is not restarted, though its policy allows it: every life would fail on its
/// first frame. Its exit status says the kind, and the graph stops at once, saying why.
#[test]
fn a_stage_configured_wrong_is_not_restarted() {
    let dir = tempfile::tempdir().unwrap();
    let g = synthetic_graph(dir.path(), 20.0, "realtime", "on-failure");
    let graph = std::fs::read_to_string(&g).unwrap();
    let (head, pose) = graph.split_once("[stages.pose]").unwrap();
    let other = repo("configs/camera_1280x720.yml");
    let pose =
        pose.replacen(&repo("configs/camera_640x480.yml").display().to_string(), &other.display().to_string(), 1);
    std::fs::write(&g, format!("{head}[stages.pose]{pose}")).unwrap();
    let mut child = spawn_run(&g, &dir.path().join("o"), &["--grace", "2"]);
    let pid = child.id();
    let status = wait_with_deadline(&mut child, Duration::from_secs(60)).expect("the graph stops");
    let err = text(&child.wait_with_output().unwrap().stderr);
    assert_eq!(status.code(), Some(1), "{err}");
    assert!(err.contains("is calibrated at 1280×720"), "{err}");
    assert!(
        err.contains("stage `pose` exited with status 78 (its configuration is at fault); the graph stops, since a restart would fail the same way"),
        "{err}"
    );
    assert!(!err.contains("restart 1/"), "{err}");
    assert!(leftovers(pid).is_empty(), "left behind: {:?}", leftovers(pid));
}

/// A stage that cannot be built says what kind of fault stopped it, by its exit status: a
/// camera file that is no camera file is the configuration's (78), a camera device that is
/// not there is the device's (69). Either way the graph does not start, and leaves nothing.
#[test]
fn a_stage_that_cannot_be_built_says_the_kind_of_fault() {
    let dir = tempfile::tempdir().unwrap();
    let g = synthetic_graph(dir.path(), 5.0, "fast", "on-failure");
    let graph = std::fs::read_to_string(&g).unwrap();
    let camera = repo("configs/camera_640x480.yml").display().to_string();
    let (head, pose) = graph.split_once("[stages.pose]").unwrap();
    let cases = [
        (
            format!("{head}[stages.pose]{}", pose.replacen(&camera, &g.display().to_string(), 1)),
            "pose",
            78,
            "configuration",
        ),
        (graph.replacen("source = \"synthetic\"", "source = \"camera:97\"", 1), "capture", 69, "device"),
    ];
    for (i, (toml, stage, code, kind)) in cases.into_iter().enumerate() {
        let file = dir.path().join(format!("case{i}.toml"));
        std::fs::write(&file, toml).unwrap();
        let mut child = spawn_run(&file, &dir.path().join(format!("o{i}")), &[]);
        let pid = child.id();
        let status = wait_with_deadline(&mut child, Duration::from_secs(60)).expect("the graph stops");
        let err = text(&child.wait_with_output().unwrap().stderr);
        assert_eq!(status.code(), Some(1), "{err}");
        let said = format!("stage `{stage}` failed to start (exited with status {code} (its {kind} is at fault))");
        assert!(err.contains(&said), "expected «{said}» in: {err}");
        assert!(leftovers(pid).is_empty(), "left behind: {:?}", leftovers(pid));
    }
}

#[test]
fn ctrl_c_stops_every_stage_and_keeps_what_was_recorded() {
    let dir = tempfile::tempdir().unwrap();
    let g = synthetic_graph(dir.path(), 60.0, "realtime", "never");
    let out_dir = dir.path().join("out");
    let mut child = spawn_run(&g, &out_dir, &[]);
    let pid = child.id();
    stage_pid(pid, "capture");
    std::thread::sleep(Duration::from_millis(2000));
    unsafe { libc::kill(pid as i32, libc::SIGINT) };
    let status =
        wait_with_deadline(&mut child, Duration::from_secs(15)).expect("a graceful stop within the grace period");
    let output = child.wait_with_output().unwrap();
    assert!(status.success(), "{}", text(&output.stderr));
    assert!(text(&output.stdout).contains("stopped"), "{}", text(&output.stdout));
    let (_, rows) = csv(&out_dir.join("poses.csv"));
    assert!(rows.len() >= 20, "two seconds at 30 fps were recorded: {}", rows.len());
    assert!(children(pid).is_empty());
    assert!(leftovers(pid).is_empty(), "left behind: {:?}", leftovers(pid));
}

/// A second run into a folder that holds a flight would truncate its files: it is refused,
/// naming a folder that is free and the way to overwrite, and the flight stays as it was.
/// A flight cut off by a power cut (no run.json, its scratch folder left) is kept the same way.
#[test]
fn a_second_run_into_a_flight_s_folder_is_refused_and_the_flight_kept() {
    let dir = tempfile::tempdir().unwrap();
    let g = synthetic_graph(dir.path(), 1.0, "fast", "never");
    let out = dir.path().join("out");
    let (g, o) = (g.to_str().unwrap(), out.to_str().unwrap());
    let args = |extra: &[&'static str]| -> Vec<&str> { [&["run", g, "--out", o, "-q"][..], extra].concat() };
    let first = run(&args(&[]));
    assert!(first.status.success(), "{}", text(&first.stderr));
    let poses = std::fs::read(out.join("poses.csv")).unwrap();
    assert!(poses.len() > 100, "the first run recorded poses");
    let refused = |why: &str| {
        let again = run(&args(&[]));
        let err = text(&again.stderr);
        assert_eq!(again.status.code(), Some(2), "{why}: {err}");
        assert!(
            err.contains(&format!("{}: holds an earlier flight", out.display()))
                && err.contains(&format!("--out {}-2 is free", out.display()))
                && err.contains("--force"),
            "{why}: {err}"
        );
        assert_eq!(std::fs::read(out.join("poses.csv")).unwrap(), poses, "{why}: the flight was touched");
    };
    refused("after a finished run");
    std::fs::remove_file(out.join("run.json")).unwrap();
    std::fs::create_dir(out.join(".posewatch")).unwrap();
    refused("after a run cut off");
    let forced = run(&args(&["--force"]));
    assert!(forced.status.success(), "{}", text(&forced.stderr));
    assert!(out.join("run.json").is_file() && !out.join(".posewatch").exists());
}

#[test]
fn bench_transport_measures_both_transports() {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("bench.json");
    let child = bin()
        .args(["bench", "transport", "--payload-bytes", "65536", "--messages", "200", "--json", json.to_str().unwrap()])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id();
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success(), "{}", text(&out.stderr));
    let left = leftovers_of(&format!("pwbench{pid}_"));
    assert!(left.is_empty(), "the benchmark left: {left:?}");
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    assert_eq!(v["payload_bytes"], 65536);
    assert_eq!(v["messages"], 200);
    let names: Vec<&str> = v["results"].as_array().unwrap().iter().map(|r| r["transport"].as_str().unwrap()).collect();
    assert_eq!(names, ["iceoryx2-zero-copy", "unix-socket-copy"]);
    for r in v["results"].as_array().unwrap() {
        let (p50, p99, max) =
            (r["p50_us"].as_f64().unwrap(), r["p99_us"].as_f64().unwrap(), r["max_us"].as_f64().unwrap());
        assert!(p50 > 0.0 && p50 <= p99 && p99 <= max, "{r}");
    }
    // Each message's wait returns before it is taken, so every quantile of the time to the
    // wake-up is at most the hop's; the sender's send and the taking are parts of it too.
    let split = &v["zero_copy_split"];
    let hop = &v["results"][0];
    for part in ["send", "woken", "receive"] {
        assert_eq!(split[part]["count"], 200, "{split}");
        assert!(split[part]["p50_us"].as_f64().unwrap() > 0.0, "{split}");
    }
    for q in ["p50_us", "p99_us", "max_us"] {
        assert!(split["woken"][q].as_f64().unwrap() <= hop[q].as_f64().unwrap(), "{q}: {split} against {hop}");
        assert!(split["receive"][q].as_f64().unwrap() <= hop[q].as_f64().unwrap(), "{q}: {split} against {hop}");
    }
}

/// `--sweep` times every size from 64 B to 8 MiB in one run, both transports each.
#[test]
fn bench_transport_sweeps_the_sizes_in_one_run() {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("sweep.json");
    let out = bin()
        .args(["bench", "transport", "--sweep", "--messages", "20", "--json", json.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    let sizes: Vec<u64> = v["sweep"].as_array().unwrap().iter().map(|h| h["payload_bytes"].as_u64().unwrap()).collect();
    assert_eq!(sizes, [64, 4096, 65_536, 921_600, 8 << 20]);
    for h in v["sweep"].as_array().unwrap() {
        for r in h["results"].as_array().unwrap() {
            assert_eq!(r["count"], 20, "{h}");
        }
    }
    let printed = text(&out.stdout);
    assert!(printed.contains("8388608") && printed.contains("zero copy split"), "{printed}");
}

/// The small-payload run that stopped about one time in twenty with "the bench sender
/// stopped sending within 5s": a wake-up that brought no event was read as the deadline
/// (`wait` in tools/bench/mod.rs). strace stops each process at every system call, which
/// widens the gap between an event's id and the datagram that rings for it; under strace the
/// old reading failed all three runs of 10 000 round trips tried. Every message arrives now.
#[test]
fn bench_transport_keeps_waiting_through_a_wake_up_without_an_event() {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("bench.json");
    let out = std::process::Command::new("strace")
        .args(["-f", "-qq", "-o", "/dev/null", env!("CARGO_BIN_EXE_posewatch")])
        .args(["bench", "transport", "--payload-bytes", "64", "--messages", "10000", "--json", json.to_str().unwrap()])
        .output()
        .expect("strace (tools/setup --dev installs it)");
    assert!(out.status.success(), "{}", text(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    assert_eq!(v["messages"], 10000);
    for r in v["results"].as_array().unwrap() {
        assert_eq!(r["count"], 10000, "every round trip timed: {r}");
    }
}
