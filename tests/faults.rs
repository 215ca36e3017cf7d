//! Faults lose nothing (issue 12), on the demo graph as a user runs it: real stage processes,
//! real signals. Ctrl-C finishes every stage; a killed source resumes after its last frame;
//! a killed sink carries on its file; a sink that cannot write stops the graph by name.

mod common;

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

use common::*;

/// The demo graph, 16 s long, with `restart = "on-failure"` on every stage if asked, its
/// files made absolute so that it runs from a temporary folder.
fn demo(dir: &Path, restart: bool) -> PathBuf {
    demo_of(dir, restart, 16.0)
}

fn demo_of(dir: &Path, restart: bool, seconds: f64) -> PathBuf {
    let mut text = String::new();
    for line in std::fs::read_to_string(repo("configs/demo.toml")).unwrap().lines() {
        if line.starts_with("restart =") {
            continue;
        }
        let line = line
            .replace("\"camera_640x480.yml\"", &format!("{:?}", repo("configs/camera_640x480.yml")))
            .replace("\"error_model.json\"", &format!("{:?}", repo("configs/error_model.json")))
            .replace("seconds = 30.0", &format!("seconds = {seconds:.1}"))
            .replace("duration_s = 31.0", &format!("duration_s = {:.1}", seconds + 1.0))
            // Any free port: tests run side by side, and a user's own demo may hold 8080.
            .replace("listen = \"127.0.0.1:8080\"", "listen = \"127.0.0.1:0\"")
            .replace("listen = \"127.0.0.1:8765\"", "listen = \"127.0.0.1:0\"");
        text.push_str(&line);
        text.push('\n');
        if restart && line.starts_with("kind =") {
            text.push_str("restart = \"on-failure\"\n");
        }
    }
    let path = dir.join("demo.toml");
    std::fs::write(&path, text).unwrap();
    path
}

/// The demo of `demo_of`, with the watchdog off and more stages appended.
fn demo_with(dir: &Path, seconds: f64, more: &str) -> PathBuf {
    let path = demo_of(dir, false, seconds);
    let text =
        std::fs::read_to_string(&path).unwrap().replace("name = \"demo\"\n", "name = \"demo\"\nwatchdog_s = 0\n");
    std::fs::write(&path, text + more).unwrap();
    path
}

/// Stops a stage process for a while (SIGSTOP, then SIGCONT).
fn freeze(stage: u32, from: Duration, for_: Duration) {
    std::thread::sleep(from);
    unsafe { libc::kill(stage as i32, libc::SIGSTOP) };
    std::thread::sleep(for_);
    unsafe { libc::kill(stage as i32, libc::SIGCONT) };
}

/// The tests here run the demo graph in real time, each needing most of a core: run side by
/// side on a small machine they starve each other's stages, and what they measure (poses
/// recorded, samples compared) is then the machine's, not posewatch's. So one at a time.
fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());
    SERIAL.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// A stage's row of the stages' health, as the run's dashboard serves it, once `until` says
/// yes (within 15 s).
fn dashboard_row(out: &Path, stage: &str, until: impl Fn(&serde_json::Value) -> bool) -> Option<serde_json::Value> {
    let url = std::fs::read_to_string(out.join("dashboard.url")).unwrap();
    poll(Duration::from_secs(15), || {
        let state: serde_json::Value = serde_json::from_str(&http_get(&url, "/state.json")?).ok()?;
        let row = state["health"]["stages"].as_array()?.iter().find(|s| s["stage"] == stage)?.clone();
        until(&row).then_some(row)
    })
}

fn run_json(out: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(out.join("run.json")).unwrap()).unwrap()
}

/// A stage's report in run.json, by name.
fn report<'a>(run: &'a serde_json::Value, stage: &str) -> &'a serde_json::Value {
    run["stages"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["stage"] == stage)
        .unwrap_or_else(|| panic!("no report of {stage}: {run}"))
}

/// poses.csv's rows, checked whole (every row has the header's fields), and how many frames
/// appear more than once.
fn poses(out: &Path) -> (usize, usize) {
    let (header, rows) = csv(&out.join("poses.csv"));
    for (k, r) in rows.iter().enumerate() {
        assert_eq!(r.len(), header.len(), "poses.csv row {}: {} fields, not {}: {r:?}", k + 2, r.len(), header.len());
    }
    let mut seen: HashMap<&str, usize> = HashMap::new();
    for r in &rows {
        *seen.entry(r[0].as_str()).or_default() += 1;
    }
    (rows.len(), seen.values().filter(|n| **n > 1).count())
}

/// Ctrl-C `after` into the run: it ends with status 0; every stage finished and reported;
/// compare.json covers every compared sample; poses.csv holds every pose produced; nothing
/// of the run is left.
fn ctrl_c_at(after: Duration) {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let mut child = spawn_run(&demo(dir.path(), false), &out, &[]);
    let pid = child.id();
    stage_pid(pid, "capture");
    std::thread::sleep(after);
    // SAFETY: signalling the process this test started.
    unsafe { libc::kill(pid as i32, libc::SIGINT) };
    let status = wait_with_deadline(&mut child, Duration::from_secs(30)).expect("the run ends within the grace period");
    let output = child.wait_with_output().unwrap();
    let (stdout, stderr) = (text(&output.stdout), text(&output.stderr));
    assert!(status.success(), "{stderr}");
    assert!(stdout.contains("` stopped in"), "{stdout}");
    let run = run_json(&out);
    for stage in ["capture", "detect", "pose", "error-model", "telemetry", "compare", "record"] {
        let r = report(&run, stage);
        assert!(r.get("ended").is_none(), "{stage} did not finish by itself: {r}");
        assert!(
            stdout.lines().any(|l| l.trim_start().starts_with(stage)
                && l.split_whitespace().nth(1).is_some_and(|n| n.parse::<u64>().is_ok())),
            "{stage} missing from the summary:\n{stdout}"
        );
    }
    let compare: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("compare.json")).expect("compare.json written")).unwrap();
    let (_, compared) = csv(&out.join("compare.csv"));
    assert!(compared.len() > 30, "{} samples compared", compared.len());
    assert_eq!(compare["samples"].as_u64(), Some(compared.len() as u64), "compare.json against compare.csv");
    let (rows, twice) = poses(&out);
    assert_eq!(twice, 0);
    let record = report(&run, "record");
    let without = record["counters"]["frames_without_pose"].as_u64().unwrap();
    assert_eq!(record["skipped"].as_u64(), Some(0));
    assert_eq!(
        rows as u64 + without,
        report(&run, "pose")["sent"].as_u64().unwrap(),
        "every pose produced is in poses.csv"
    );
    assert!(stdout.contains(&format!("poses out: {rows}")), "{stdout}");
    assert!(children(pid).is_empty());
    assert!(leftovers(pid).is_empty(), "left behind: {:?}", leftovers(pid));
}

#[test]
fn ctrl_c_early_finishes_every_stage() {
    let _serial = one_at_a_time();
    ctrl_c_at(Duration::from_secs(4));
}

#[test]
fn ctrl_c_late_finishes_every_stage() {
    let _serial = one_at_a_time();
    ctrl_c_at(Duration::from_secs(11));
}

/// A second Ctrl-C does not wait for the stages: what is on disk is whole rows.
#[test]
fn a_second_ctrl_c_stops_at_once_and_keeps_whole_rows() {
    let _serial = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let mut child = spawn_run(&demo(dir.path(), false), &out, &["--grace", "30"]);
    let pid = child.id();
    stage_pid(pid, "capture");
    std::thread::sleep(Duration::from_secs(4));
    unsafe { libc::kill(pid as i32, libc::SIGINT) };
    unsafe { libc::kill(pid as i32, libc::SIGINT) };
    wait_with_deadline(&mut child, Duration::from_secs(20)).expect("the run ends");
    let (rows, twice) = poses(&out);
    assert!(rows > 10, "{rows} poses");
    assert_eq!(twice, 0);
    assert!(children(pid).is_empty());
    assert!(leftovers(pid).is_empty(), "left behind: {:?}", leftovers(pid));
}

/// How a test kills a stage.
#[derive(Debug, Clone, Copy)]
enum Kill {
    /// `kill -9` from outside, 7 s into the run.
    At7s,
    /// SIGKILL from inside a source, right after it sent this frame and before it stored
    /// that it had (the runner's `POSEWATCH_KILL_AFTER_SEND`).
    AfterSending(u64),
}

fn kill_and_carry_on(stage: &str) -> (serde_json::Value, tempfile::TempDir) {
    kill_and_carry_on_by(stage, Kill::At7s)
}

/// `stage` killed, every stage restarted on failure: the run ends by itself with status 0,
/// no frame is recorded twice, and at least 95 % of the poses the pose stage sent are
/// recorded. Returns the output folder's run.json.
fn kill_and_carry_on_by(stage: &str, kill: Kill) -> (serde_json::Value, tempfile::TempDir) {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let failpoint = match kill {
        Kill::AfterSending(seq) => format!("{stage}:{seq}"),
        Kill::At7s => String::new(),
    };
    let env: &[(&str, &str)] = if failpoint.is_empty() { &[] } else { &[("POSEWATCH_KILL_AFTER_SEND", &failpoint)] };
    let mut child = spawn_run_with(&demo(dir.path(), true), &out, &[], env);
    let pid = child.id();
    let victim = stage_pid(pid, stage);
    if let Kill::At7s = kill {
        std::thread::sleep(Duration::from_secs(7));
        unsafe { libc::kill(victim as i32, libc::SIGKILL) };
    }
    // The dashboard shows the restart, from the supervisor's health board.
    let row = dashboard_row(&out, stage, |row| row["restarts"] == 1);
    assert!(row.is_some_and(|h| h["watchdog_kills"] == 0), "the dashboard never showed {stage}'s restart");
    let status = wait_with_deadline(&mut child, Duration::from_secs(60)).expect("the run ends by itself");
    let stderr = text(&child.wait_with_output().unwrap().stderr);
    assert!(status.success(), "{stderr}");
    assert!(
        stderr.contains(&format!("stage `{stage}` was killed by signal 9")) && stderr.contains("restart 1/3"),
        "{stderr}"
    );
    // posewatch gives iceoryx2 its configuration, even where iceoryx2 looks for the global one.
    assert!(!stderr.contains("config"), "{stderr}");
    let run = run_json(&out);
    let (rows, twice) = poses(&out);
    assert_eq!(twice, 0, "frames recorded twice after the restart of {stage}");
    let sent = report(&run, "pose")["sent"].as_u64().unwrap();
    assert!(rows as f64 >= 0.95 * sent as f64, "{rows} poses recorded of {sent} sent");
    // What the restart cost is counted, and every pose sent is accounted for: recorded, a
    // frame without a pose, or lost to record's own restart.
    let restarts = &run["restarts"][0];
    assert_eq!(restarts["stage"], stage, "{run}");
    let cost = restarts["messages_not_processed"].as_array().unwrap();
    assert_eq!(cost.len(), 1, "{restarts}");
    let record = report(&run, "record");
    let without = record["counters"]["frames_without_pose"].as_u64().unwrap();
    if stage == "pose" {
        // pose's `sent` is its last life's; record's input says what it got, all of it.
        assert_eq!(rows as u64 + without, record["inputs"][0]["processed"].as_u64().unwrap());
    } else if stage == "record" {
        // Its count of frames without a pose is its last life's; the first life's few are
        // the difference.
        let counted = rows as u64 + without + cost[0].as_u64().unwrap();
        assert!(
            counted <= sent && counted as f64 >= 0.95 * sent as f64,
            "{counted} poses accounted for of pose's {sent}"
        );
    } else {
        assert_eq!(rows as u64 + without, sent, "poses recorded and without a pose, against pose's {sent}");
    }
    assert_eq!(record["inputs"][0]["lost"], 0);
    assert!(leftovers(pid).is_empty(), "left behind: {:?}", leftovers(pid));
    (run, dir)
}

/// A restarted capture resumes after the last frame it sent: 16 s at 30 frames a second are
/// 480 frames, each sent once.
#[test]
fn a_killed_capture_resumes_after_its_last_frame() {
    let _serial = one_at_a_time();
    let (run, dir) = kill_and_carry_on("capture");
    let capture = report(&run, "capture");
    let resumed = capture["counters"]["resumed_at"].as_u64().unwrap();
    assert!(resumed > 30 && resumed < 480, "resumed at frame {resumed}");
    assert_eq!(resumed + capture["counters"]["frames"].as_u64().unwrap(), 480, "{capture}");
    let (rows, _) = poses(&dir.path().join("out"));
    assert!(rows >= 456, "{rows} poses of 480 frames");
}

/// The one window in which a frame could reach the graph twice: capture killed right after
/// it sent frame 200 and before it stored that it had. The restarted capture sends frame 200
/// again; detect drops the repeat and counts it, and every frame is recorded once (checked
/// by `kill_and_carry_on_by`). Without the drop, this test sees frame 200 twice.
#[test]
fn a_frame_sent_again_after_a_restart_is_taken_once() {
    let _serial = one_at_a_time();
    let (run, _dir) = kill_and_carry_on_by("capture", Kill::AfterSending(200));
    let capture = report(&run, "capture");
    assert_eq!(capture["counters"]["resumed_at"], 200, "{capture}");
    let detect = report(&run, "detect");
    assert_eq!(detect["inputs"][0]["repeated"], 1, "{detect}");
}

/// Capture and detect killed together: capture right after it sent frame 200 and before it
/// stored that it had, detect right after it processed frame 200 and stored that. Two
/// things must hold, and each failed before:
/// - the graph carries on. Capture's next life waits for its consumers' answer to its hello,
///   and the supervisor waited for capture's before it looked at detect: capture gave up
///   after 10 s and the run failed. Now a restart is not waited for, and detect is restarted
///   beside it.
/// - frame 200, sent again by capture's next life, is dropped by detect's, which knows the
///   last frame's number and origin from its state folder. Without the origin kept, it took
///   the repeat as new, and frame 200 was recorded twice.
#[test]
fn a_source_and_its_consumer_killed_together_take_each_frame_once() {
    let _serial = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let mut child =
        spawn_run_with(&demo(dir.path(), true), &out, &[], &[("POSEWATCH_KILL_AFTER_SEND", "capture:200,detect:200")]);
    let pid = child.id();
    let status = wait_with_deadline(&mut child, Duration::from_secs(60)).expect("the run ends by itself");
    let stderr = text(&child.wait_with_output().unwrap().stderr);
    assert!(status.success(), "{stderr}");
    for stage in ["capture", "detect"] {
        assert!(stderr.contains(&format!("stage `{stage}` was killed by signal 9")), "{stderr}");
    }
    let run = run_json(&out);
    assert_eq!(report(&run, "capture")["counters"]["resumed_at"], 200, "{run}");
    let detect = report(&run, "detect");
    assert_eq!(detect["inputs"][0]["repeated"], 1, "{detect}");
    let (rows, twice) = poses(&out);
    assert_eq!(twice, 0, "frames recorded twice");
    assert!(rows > 300, "{rows} poses of 480 frames");
    assert!(leftovers(pid).is_empty(), "left behind: {:?}", leftovers(pid));
}

/// A restart that cannot start because a file its parameters name is gone (error-model's
/// model, removed before it was killed) is not tried again, though the policy allows three:
/// every life would fail the same way. The graph stops with status 1, naming the stage, its
/// exit status and why; what was recorded stays, and nothing is left behind.
#[test]
fn a_restart_that_cannot_start_stops_the_graph_by_name() {
    let _serial = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let model = dir.path().join("model.json");
    std::fs::copy(repo("configs/error_model.json"), &model).unwrap();
    let graph = demo(dir.path(), true);
    let toml = std::fs::read_to_string(&graph)
        .unwrap()
        .replace(&format!("{:?}", repo("configs/error_model.json")), &format!("{model:?}"));
    std::fs::write(&graph, toml).unwrap();
    let out = dir.path().join("out");
    let mut child = spawn_run(&graph, &out, &[]);
    let pid = child.id();
    let victim = stage_pid(pid, "error-model");
    std::thread::sleep(Duration::from_secs(3));
    std::fs::remove_file(&model).unwrap();
    unsafe { libc::kill(victim as i32, libc::SIGKILL) };
    let status = wait_with_deadline(&mut child, Duration::from_secs(60)).expect("the run ends");
    let stderr = text(&child.wait_with_output().unwrap().stderr);
    assert_eq!(status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("stage `error-model`, restarted, failed to start") && stderr.contains("model.json"),
        "{stderr}"
    );
    assert!(
        stderr.contains("stage `error-model` exited with status 78 (its configuration is at fault); the graph stops, since a restart would fail the same way"),
        "{stderr}"
    );
    assert!(stderr.contains("restart 1/3") && !stderr.contains("restart 2/3"), "{stderr}");
    let (rows, _) = poses(&out);
    assert!(rows > 30, "{rows} poses kept from before the kill");
    assert!(children(pid).is_empty());
    assert!(leftovers(pid).is_empty(), "left behind: {:?}", leftovers(pid));
}

/// The workers between capture and record, killed in turn: each restart carries the run on,
/// and what it cost is counted (the frames or poses sent to it while it was down).
#[test]
fn killed_workers_carry_on_and_count_what_it_cost() {
    let _serial = one_at_a_time();
    for stage in ["detect", "pose", "error-model"] {
        let (run, _dir) = kill_and_carry_on(stage);
        let r = report(&run, stage);
        let cost = run["restarts"][0]["messages_not_processed"][0].as_u64().unwrap();
        assert_eq!(r["restart_cost"].as_u64(), Some(cost), "{stage}: {r}");
        assert!(cost < 90, "{stage}: {cost} messages lost to a restart of well under 3 s");
    }
}

/// A restarted record carries on poses.csv: the rows before the kill stay, the header once.
#[test]
fn a_killed_record_carries_on_its_file() {
    let _serial = one_at_a_time();
    let (_, dir) = kill_and_carry_on("record");
    let body = std::fs::read_to_string(dir.path().join("out/poses.csv")).unwrap();
    assert_eq!(body.lines().filter(|l| l.starts_with("frame,")).count(), 1, "one header");
    let first: u64 = body.lines().nth(1).unwrap().split(',').next().unwrap().parse().unwrap();
    assert!(first < 30, "the rows from before the kill are kept: the first is frame {first}");
}

/// A sink that cannot write (poses.tum is /dev/full: a disk that fills at the first pose)
/// names its file and the OS's error, the graph stops with status 1 instead of hanging, in
/// both transports, and what was written stays whole.
#[test]
fn a_full_disk_stops_the_graph_by_name() {
    let _serial = one_at_a_time();
    for inproc in [false, true] {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("out");
        std::fs::create_dir_all(&out).unwrap();
        std::os::unix::fs::symlink("/dev/full", out.join("poses.tum")).unwrap();
        let extra: &[&str] = if inproc { &["--inproc", "--grace", "3"] } else { &["--grace", "3"] };
        let mut child = spawn_run(&demo(dir.path(), false), &out, extra);
        let status = wait_with_deadline(&mut child, Duration::from_secs(40)).expect("the graph stops");
        let stderr = text(&child.wait_with_output().unwrap().stderr);
        assert_eq!(status.code(), Some(1), "inproc {inproc}: {stderr}");
        assert!(stderr.contains("poses.tum: No space left on device"), "inproc {inproc}: {stderr}");
        poses(&out);
        // A run that failed leaves no stage's scratch files (compare's flight) behind either.
        assert!(!out.join(".posewatch").exists(), "inproc {inproc}");
    }
}

/// A restarted compare carries on the flight its first life kept on disk: its statistics
/// cover the whole flight, not only what came after the restart.
#[test]
fn a_killed_compare_covers_the_whole_flight() {
    let _serial = one_at_a_time();
    let (run, dir) = kill_and_carry_on("compare");
    let out = dir.path().join("out");
    let compare: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("compare.json")).unwrap()).unwrap();
    let samples = compare["samples"].as_u64().unwrap();
    let (poses, _) = poses(&out);
    assert!(samples as f64 >= 0.9 * poses as f64, "{samples} samples compared of {poses} poses");
    let carried = report(&run, "compare")["counters"]["carried_on"].as_u64().unwrap_or(0);
    assert!(carried > 100, "camera poses carried on from the first life: {carried}");
    assert!(!out.join(".posewatch").exists(), "the flight's files are gone when the run ends");
}

/// detect frozen by SIGSTOP 8 s into the 30 s demo and never resumed: the watchdog kills it
/// after the graph's `watchdog_s` (3 s by default) and its restart carries on; the run ends
/// by itself with at least 80 % of the poses of its 900 frames, and the summary names the
/// watchdog's kill.
#[test]
fn the_watchdog_replaces_a_frozen_stage() {
    let _serial = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let mut child = spawn_run(&demo_of(dir.path(), true, 30.0), &out, &[]);
    let pid = child.id();
    let detect = stage_pid(pid, "detect");
    std::thread::sleep(Duration::from_secs(8));
    unsafe { libc::kill(detect as i32, libc::SIGSTOP) };
    let row = dashboard_row(&out, "detect", |row| row["watchdog_kills"] == 1);
    assert!(row.is_some_and(|h| h["restarts"] == 1), "the dashboard never showed the watchdog's kill of detect");
    let status = wait_with_deadline(&mut child, Duration::from_secs(60)).expect("the run ends by itself");
    let output = child.wait_with_output().unwrap();
    let (stdout, stderr) = (text(&output.stdout), text(&output.stderr));
    assert!(status.success(), "{stderr}");
    assert!(
        stderr.contains("stage `detect` has made no progress for 3.0 s with input waiting; the watchdog kills it"),
        "{stderr}"
    );
    assert!(stdout.contains("killed by the watchdog (no progress for 3 s): detect 1"), "{stdout}");
    assert_eq!(run_json(&out)["watchdog"][0]["stage"], "detect");
    let (rows, twice) = poses(&out);
    assert_eq!(twice, 0);
    assert!(rows >= 720, "{rows} poses of 900 frames");
    assert!(children(pid).is_empty());
    assert!(leftovers(pid).is_empty(), "left behind: {:?}", leftovers(pid));
}

/// A restarted `mcap` writes its file anew from every pose its earlier life took, which the
/// engine journaled for it on the output's disk (`.posewatch/mcap/`, not the state folder,
/// which is usually memory): killed mid-run, it still ends with what compare.csv holds, four
/// messages a row, as Foxglove's reader reads them.
#[test]
fn a_killed_mcap_writes_its_file_anew_from_the_journal_on_disk() {
    let _serial = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let g = demo_with(dir.path(), 12.0, "\n[stages.mcap]\nkind = \"mcap\"\ninputs.deviations = { from = \"compare.deviations\", queue = \"all\" }\nrestart = \"on-failure\"\n");
    let out = dir.path().join("out");
    let mut child = spawn_run(&g, &out, &[]);
    let pid = child.id();
    let victim = stage_pid(pid, "mcap");
    let journal = out.join(".posewatch").join("mcap").join("inputs.journal");
    // Compare's first poses come after its 3 s warm-up.
    let grown = poll(Duration::from_secs(20), || std::fs::metadata(&journal).ok().filter(|m| m.len() > 10_000));
    assert!(grown.is_some(), "no journal grew in {}", journal.display());
    unsafe { libc::kill(victim as i32, libc::SIGKILL) };
    let status = wait_with_deadline(&mut child, Duration::from_secs(60)).expect("the run ends by itself");
    let stderr = text(&child.wait_with_output().unwrap().stderr);
    assert!(status.success(), "{stderr}");
    assert!(stderr.contains("stage `mcap` was killed by signal 9") && stderr.contains("restart 1/"), "{stderr}");
    let messages = mcap_messages(&out.join("flight.mcap"));
    let (_, rows) = csv(&out.join("compare.csv"));
    assert!(rows.len() > 100, "{} poses compared", rows.len());
    assert_eq!(messages.len() - 1, 5 * rows.len(), "flight.mcap against compare.csv");
    assert!(!out.join(".posewatch").exists(), "the run's scratch folder outlived it");
}

/// `kill -9` of the supervisor: its stages die with it (no stage process is alive 3 s
/// later), and the next run sweeps everything it left in shared memory, iceoryx2's node
/// folders and its state folder.
#[test]
fn a_killed_supervisor_leaves_nothing_after_the_next_run() {
    let _serial = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let mut child = spawn_run(&demo(dir.path(), false), &dir.path().join("out"), &[]);
    let pid = child.id();
    stage_pid(pid, "capture");
    std::thread::sleep(Duration::from_secs(3));
    let stages: Vec<u32> = children(pid).into_iter().map(|(p, _)| p).collect();
    assert_eq!(stages.len(), 9, "{stages:?}");
    unsafe { libc::kill(pid as i32, libc::SIGKILL) };
    let _ = child.wait();
    std::thread::sleep(Duration::from_secs(3));
    let alive: Vec<u32> = stages
        .iter()
        .copied()
        .filter(|p| {
            std::fs::read_to_string(format!("/proc/{p}/stat"))
                .is_ok_and(|s| !s.rsplit_once(')').is_some_and(|(_, r)| r.trim_start().starts_with('Z')))
        })
        .collect();
    assert!(alive.is_empty(), "stages alive 3 s after their supervisor was killed: {alive:?}");
    assert!(!leftovers(pid).is_empty(), "a killed supervisor leaves its run's files");
    let g = synthetic_graph(dir.path(), 1.0, "fast", "never");
    let next = run(&["run", g.to_str().unwrap(), "--out", dir.path().join("next").to_str().unwrap(), "-q"]);
    assert!(next.status.success(), "{}", text(&next.stderr));
    assert!(leftovers(pid).is_empty(), "the next run left: {:?}", leftovers(pid));
}

/// A graph of 23 stages (the simulated drone's telemetry into 22 recorders) starts and
/// delivers everything: every service is sized for the graph, where iceoryx2's default of 20
/// nodes a service refused it, and the watchdog does not take a recorder that waited for its
/// producer to start as hung.
#[test]
fn a_graph_of_23_stages_runs() {
    let _serial = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let mut toml = "[graph]\nname = \"wide\"\n\n[stages.telemetry]\nkind = \"telemetry\"\nsource = \"sim\"\npacing = \"fast\"\nduration_s = 2.0\n".to_string();
    for i in 0..22 {
        toml += &format!(
            "\n[stages.rec{i}]\nkind = \"quad-record\"\ninputs.quad = \"telemetry.quad\"\nname = \"quad{i}\"\n"
        );
    }
    let graph = dir.path().join("wide.toml");
    std::fs::write(&graph, toml).unwrap();
    let out = dir.path().join("out");
    let mut child = spawn_run(&graph, &out, &[]);
    let pid = child.id();
    let status = wait_with_deadline(&mut child, Duration::from_secs(120)).expect("the run ends");
    let stderr = text(&child.wait_with_output().unwrap().stderr);
    assert!(status.success(), "{stderr}");
    assert!(!stderr.contains("watchdog"), "{stderr}");
    let sent = report(&run_json(&out), "telemetry")["sent"].as_u64().unwrap();
    for i in 0..22 {
        let (_, rows) = csv(&out.join(format!("quad{i}.csv")));
        assert!(
            rows.len() as u64 * 22 >= sent / 2,
            "quad{i}.csv: {} rows of {sent} messages sent to 22 recorders",
            rows.len()
        );
    }
    assert!(leftovers(pid).is_empty(), "left behind: {:?}", leftovers(pid));
}

/// A restarted telemetry source (the simulated drone) carries on after its last packet: the
/// comparison covers the flight, and the simulator's truth has no time twice. Killed 7 s in,
/// and killed right after packet 1000, the first of tick 800 (ticks 4m send 2 packets, the
/// rest 1), after its truth row and before it stored the packet as sent: its next life
/// resumes into tick 800, whose row is on disk. Before the truth file was read back, that
/// row was written twice (and the 7 s kill once fell in that window in the suite).
#[test]
fn a_killed_telemetry_source_carries_on() {
    let _serial = one_at_a_time();
    for kill in [Kill::At7s, Kill::AfterSending(1000)] {
        let (run, dir) = kill_and_carry_on_by("telemetry", kill);
        let out = dir.path().join("out");
        let compare: serde_json::Value =
            serde_json::from_slice(&std::fs::read(out.join("compare.json")).unwrap()).unwrap();
        let (poses, _) = poses(&out);
        let samples = compare["samples"].as_u64().unwrap();
        assert!(samples as f64 >= 0.9 * poses as f64, "{kill:?}: {samples} samples compared of {poses} poses");
        let (_, truth) = csv(&out.join("sim_truth.csv"));
        let times: std::collections::HashSet<&str> = truth.iter().map(|r| r[0].as_str()).collect();
        assert_eq!(times.len(), truth.len(), "{kill:?}: sim_truth.csv repeats a time");
        // No tick is missing either: the rows are every 5 ms from 0.
        let last: f64 = truth.last().unwrap()[0].parse().unwrap();
        assert_eq!(truth.len(), (last * 200.0).round() as usize + 1, "{kill:?}: sim_truth.csv skips a tick");
        if let Kill::AfterSending(_) = kill {
            // The pose that packet 1000 completed, sent again, and dropped by compare.
            assert_eq!(report(&run, "compare")["inputs"][1]["repeated"], 1, "{run}");
        }
    }
}

/// record, which keeps every pose (`queue = "all"`), frozen for 7 s with the watchdog off:
/// pose gives up on each pose after its 2 s deadline, record counts each one it never got by
/// the gap in the port's numbering, and the run, though it went to its end, exits with
/// status 3 and says where the poses were lost.
#[test]
fn poses_lost_on_a_keep_all_input_exit_3_and_say_where() {
    let _serial = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let mut child = spawn_run(&demo_with(dir.path(), 16.0, ""), &out, &[]);
    let pid = child.id();
    freeze(stage_pid(pid, "record"), Duration::from_secs(4), Duration::from_secs(7));
    let status = wait_with_deadline(&mut child, Duration::from_secs(60)).expect("the run ends by itself");
    let output = child.wait_with_output().unwrap();
    let (stdout, stderr) = (text(&output.stdout), text(&output.stderr));
    assert_eq!(status.code(), Some(3), "{stderr}");
    let run = run_json(&out);
    let lost = report(&run, "record")["inputs"][0]["lost"].as_u64().unwrap();
    // 7 s frozen, 2 s a pose: 3 given up, give or take the one in hand at each end.
    assert!((2..=5).contains(&lost), "{lost} poses lost\n{stdout}");
    assert!(
        stderr.contains(&format!("{lost} of ")) && stderr.contains("lost on record.poses (from pose.poses)"),
        "{stderr}"
    );
    let (rows, _) = poses(&out);
    let without = report(&run, "record")["counters"]["frames_without_pose"].as_u64().unwrap();
    assert_eq!(
        rows as u64 + without + lost,
        report(&run, "pose")["sent"].as_u64().unwrap(),
        "every pose recorded or counted lost"
    );
    assert!(leftovers(pid).is_empty(), "left behind: {:?}", leftovers(pid));
}

/// One port read both ways: record keeps every pose, a second recorder only the latest.
/// Freezing the second for 6 s holds nobody back (each policy has its own channel), so the
/// first records a pose of nearly every frame, and the second counts what it passed over.
#[test]
fn a_frozen_latest_reader_holds_back_no_keep_all_reader() {
    let _serial = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let more = "\n[stages.glance]\nkind = \"record\"\ninputs.poses = { from = \"pose.poses\", queue = \"latest\", depth = 1 }\nname = \"glance\"\n";
    let mut child = spawn_run(&demo_with(dir.path(), 16.0, more), &out, &[]);
    let pid = child.id();
    freeze(stage_pid(pid, "glance"), Duration::from_secs(4), Duration::from_secs(6));
    let status = wait_with_deadline(&mut child, Duration::from_secs(60)).expect("the run ends by itself");
    let stderr = text(&child.wait_with_output().unwrap().stderr);
    assert!(status.success(), "{stderr}");
    let run = run_json(&out);
    let (rows, _) = poses(&out);
    let frames = report(&run, "capture")["counters"]["frames"].as_u64().unwrap();
    assert!(rows as f64 >= 0.95 * frames as f64, "{rows} poses recorded of {frames} frames");
    assert_eq!(report(&run, "record")["inputs"][0]["lost"], 0);
    let glance = &report(&run, "glance")["inputs"][0];
    let (processed, skipped) = (glance["processed"].as_u64().unwrap(), glance["skipped"].as_u64().unwrap());
    // 6 s frozen with a queue of one: nearly all that pose sent meanwhile (180 at 30 frames a
    // second; fewer on a machine that renders slower).
    assert!(skipped > 30, "glance passed over {skipped} poses in 6 s frozen");
    assert_eq!(
        processed + skipped,
        report(&run, "pose")["sent"].as_u64().unwrap(),
        "glance: every pose processed or passed over"
    );
    assert!(leftovers(pid).is_empty(), "left behind: {:?}", leftovers(pid));
}

/// A power cut, as near as a test on a running machine can make one: every process of the
/// run killed at once (SIGKILL to its process group) at a moment drawn at random over its
/// start, its middle and its end, 20 times. Each time every row of poses.csv is whole but
/// perhaps the last one being written, and compare.json is either absent or whole: never
/// torn. What SIGKILL cannot show is the disk: the kernel's page cache outlives the
/// processes, so whether the rows were synced (every second, `engine::durable`) is not
/// tested here, only that nothing depends on a process finishing to be whole.
#[test]
fn a_run_killed_whole_at_random_keeps_whole_rows_and_no_torn_summary() {
    use std::os::unix::process::CommandExt;
    use std::process::Stdio;
    let _serial = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let graph = demo_of(dir.path(), false, 3.0);
    let mut pids = Vec::new();
    let mut state = 0x9e37_79b9_7f4a_7c15u64;
    let (mut finished, mut summaries) = (0, 0);
    for round in 0..20 {
        state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        let after = Duration::from_millis(300 + (state >> 33) % 6000);
        let out = dir.path().join(format!("out{round}"));
        let mut child = bin()
            .args(["run", graph.to_str().unwrap(), "--out", out.to_str().unwrap(), "-q"])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .process_group(0)
            .spawn()
            .expect("posewatch starts");
        let pid = child.id();
        pids.push(pid);
        std::thread::sleep(after);
        finished += matches!(child.try_wait(), Ok(Some(_))) as u32;
        // SAFETY: a signal to the process group the child leads.
        unsafe { libc::kill(-(pid as i32), libc::SIGKILL) };
        let _ = child.wait();
        if let Ok(text) = std::fs::read_to_string(out.join("poses.csv")) {
            let mut lines: Vec<&str> = text.split_inclusive('\n').collect();
            let fields = lines.first().map_or(0, |h| h.split(',').count());
            if lines.last().is_some_and(|l| !l.ends_with('\n')) {
                let torn = lines.pop().unwrap();
                assert!(torn.split(',').count() <= fields, "round {round}: a last row longer than a row: {torn}");
            }
            for (k, l) in lines.iter().enumerate() {
                assert_eq!(
                    l.trim_end().split(',').count(),
                    fields,
                    "round {round} ({after:?}): poses.csv line {} is not a whole row: {l}",
                    k + 1
                );
            }
        }
        if let Ok(bytes) = std::fs::read(out.join("compare.json")) {
            let v: serde_json::Value = serde_json::from_slice(&bytes)
                .unwrap_or_else(|e| panic!("round {round} ({after:?}): compare.json is torn: {e}"));
            assert!(v["samples"].is_u64(), "round {round}: {v}");
            summaries += 1;
        }
    }
    eprintln!("{finished} of 20 runs had ended by themselves before the kill; {summaries} left a compare.json");
    // The next run sweeps what the killed ones left.
    let g = synthetic_graph(dir.path(), 1.0, "fast", "never");
    let next = run(&["run", g.to_str().unwrap(), "--out", dir.path().join("next").to_str().unwrap(), "-q"]);
    assert!(next.status.success(), "{}", text(&next.stderr));
    for pid in pids {
        assert!(leftovers(pid).is_empty(), "run {pid} left: {:?}", leftovers(pid));
    }
}
