//! `posewatch compare` and the replay graph on generated flights with known answers:
//! `posewatch synth --trajectory flight` renders 40 s of the board under the simulated drone
//! (its yaw holding 0, 22.5 and 45°, as in the seed) from the camera below it, and writes
//! the drone's own estimate as a tlog: the truth plus white noise of chosen σ, on a clock
//! 0.12 s ahead of the camera's, in a launch frame 1.5 m from the camera.
//!
//! The issue's targets: every σ of the drone's error as realised over the flight (its
//! estimate against the simulator's truth) recovered within ±10 %, and the camera's pose in
//! the launch frame within 5 cm and 1°. The camera's own error (~1 mm, ~0.1°) is far below
//! the drone's, so the deviation's σ is the drone's to well within that.

mod common;

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use nalgebra::UnitQuaternion;
use serde_json::Value;

use common::*;

/// The flight's video and frames, rendered once; the tlog of the seed's error levels beside them.
fn flight() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = shared_dir();
        synth(&dir, &["--format", "both"], "0.15,0.15,0.15", "3.27,1.9,2.0");
        dir
    })
}

fn synth(dir: &Path, extra: &[&str], noise_m: &str, noise_deg: &str) {
    let camera = repo("configs/camera_640x480.yml");
    let mut args = vec![
        "synth",
        "--camera",
        camera.to_str().unwrap(),
        "--board",
        "4x5",
        "--square",
        "0.1",
        "--trajectory",
        "flight",
        "--seconds",
        "40",
        "--drone-noise-m",
        noise_m,
        "--drone-noise-deg",
        noise_deg,
        "--out",
        dir.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let out = run(&args);
    assert!(out.status.success(), "{}", text(&out.stderr));
}

/// A tlog of another error level for the same flight (no frames rendered).
fn tlog(name: &str, noise_m: &str, noise_deg: &str) -> PathBuf {
    tlog_with(name, noise_m, noise_deg, &[])
}

/// The same, with more of `synth`'s options.
fn tlog_with(name: &str, noise_m: &str, noise_deg: &str, extra: &[&str]) -> PathBuf {
    let dir = flight().join(name);
    synth(&dir, &[&["--format", "none", "--seed", "7"], extra].concat(), noise_m, noise_deg);
    dir.join("flight.tlog")
}

fn compare(telemetry: &Path, model: &Path, out: &str) -> std::process::Output {
    compare_from(&["--video", flight().join("video.avi").to_str().unwrap()], telemetry, model, out)
}

fn compare_from(images: &[&str], telemetry: &Path, model: &Path, out: &str) -> std::process::Output {
    compare_saying(images, telemetry, model, out, &["-q"])
}

/// `compare`, with `more` options (without `-q` it prints every stage's summary).
fn compare_saying(images: &[&str], telemetry: &Path, model: &Path, out: &str, more: &[&str]) -> std::process::Output {
    let dir = flight();
    let out = dir.join(out);
    let mut args = vec!["compare"];
    args.extend_from_slice(images);
    run(&[
        &args[..],
        &[
            "--frame-times",
            dir.join("FRAMES.csv").to_str().unwrap(),
            "--camera",
            repo("configs/camera_640x480.yml").to_str().unwrap(),
            "--board",
            "4x5",
            "--square",
            "0.1",
            "--board-mount",
            "-0.15,0.2,0.08,180,0,0",
            "--telemetry",
            telemetry.to_str().unwrap(),
            "--model",
            model.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
        more,
    ]
    .concat())
}

fn report(out: &str) -> Value {
    serde_json::from_str(&std::fs::read_to_string(flight().join(out).join("report.json")).unwrap()).unwrap()
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("{v} is not a number"))
}

/// The drone's error as realised: each ATTITUDE and LOCAL_POSITION_NED in the tlog against
/// the simulator's truth at its tick, within the video's 40 s; σ per dimension (m, deg).
fn realised_sigma(tlog: &Path) -> [f64; 6] {
    let csv = tlog.with_extension("decoded.csv");
    let out = run(&["telemetry", "decode", tlog.to_str().unwrap(), "--out", csv.to_str().unwrap()]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let (th, truth) = common::csv(&tlog.parent().unwrap().join("flight_truth.csv"));
    let (h, rows) = common::csv(&csv);
    let col = |h: &[String], n: &str| h.iter().position(|c| c == n).unwrap();
    let mut err: [Vec<f64>; 6] = Default::default();
    for r in &rows {
        let t = (r[col(&h, "t_log_us")].parse::<f64>().unwrap() - 1.75e15) / 1e6;
        if t > 40.0 {
            continue;
        }
        let tick = &truth[(t * 200.0).round() as usize];
        let truth_at = |n: &str| tick[col(&th, n)].parse::<f64>().unwrap();
        let get = |n: &str| r[col(&h, n)].parse::<f64>().unwrap();
        match r[col(&h, "message")].as_str() {
            "ATTITUDE" => {
                // The attitude error as the deviation measures it: Euler angles' differences.
                let e =
                    UnitQuaternion::from_euler_angles(get("roll_rad"), get("pitch_rad"), get("yaw_rad")).euler_angles();
                for (k, (got, want)) in
                    [(e.0, "roll_deg"), (e.1, "pitch_deg"), (e.2, "yaw_deg")].into_iter().enumerate()
                {
                    err[3 + k].push(posewatch_stages::maths::geometry::wrap_deg(got.to_degrees() - truth_at(want)));
                }
            }
            "LOCAL_POSITION_NED" => {
                for (k, (got, want)) in
                    [("x_m", "north_m"), ("y_m", "east_m"), ("z_m", "down_m")].into_iter().enumerate()
                {
                    err[k].push(get(got) - truth_at(want));
                }
            }
            _ => {}
        }
    }
    std::array::from_fn(|d| {
        let v = &err[d];
        let m = v.iter().sum::<f64>() / v.len() as f64;
        (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() - 1) as f64).sqrt()
    })
}

/// The deviation's σ is the drone's as realised, within ±10 %.
fn check_flight_sigma(r: &Value, tlog: &Path) {
    let realised = realised_sigma(tlog);
    for d in 0..6 {
        let got = f(&r["deviation_std"][d]);
        assert!(
            (got / realised[d] - 1.0).abs() < 0.1,
            "dimension {d}: deviation σ {got} against the realised σ {}",
            realised[d]
        );
    }
}

fn check_flight(r: &Value, tlog: &Path) {
    let truth: Value = serde_json::from_str(&std::fs::read_to_string(flight().join("flight.json")).unwrap()).unwrap();
    check_flight_sigma(r, tlog);
    let off = |k: usize| f(&r["offset"][k]) - f(&truth["offset"][k]);
    let dist = (off(0).powi(2) + off(1).powi(2) + off(2).powi(2)).sqrt();
    assert!(dist < 0.05, "offset {} against {}: {:.1} mm", r["offset"], truth["offset"], dist * 1e3);
    for k in 3..6 {
        assert!(
            posewatch_stages::maths::geometry::wrap_deg(off(k)).abs() < 1.0,
            "offset {} against {}",
            r["offset"],
            truth["offset"]
        );
    }
    assert!((f(&r["time_offset_s"]) - 0.12).abs() < 0.05, "clock offset {}", r["time_offset_s"]);
    // The camera (σ ~1 mm, ~0.1°) is the more accurate system in every dimension.
    assert!(r["more_accurate"].as_array().unwrap().iter().all(|m| m == "camera"), "{}", r["more_accurate"]);
}

#[test]
fn the_seeds_error_levels_are_recovered() {
    let out = compare(&flight().join("flight.tlog"), &repo("configs/error_model.json"), "seed");
    assert!(out.status.success(), "{}", text(&out.stderr));
    let r = report("seed");
    // Every frame but one or two at the start (before the log's first sample, on its clock).
    assert!(f(&r["samples"]) >= 1195.0, "{} samples of 1200 frames", r["samples"]);
    check_flight(&r, &flight().join("flight.tlog"));
    // The drone's error per yaw hold (0, 22.5, 45°) is the same noise: σ of roll within 15 %
    // of the whole flight's in each (≈400 samples each: ±4 % sampling error).
    let (h, rows) = common::csv(&flight().join("seed").join("compare.csv"));
    let col = |n: &str| h.iter().position(|c| c == n).unwrap();
    for yaw in [0.0, 22.5, 45.0] {
        let dev: Vec<f64> = rows
            .iter()
            .filter(|r| (r[col("camera_yaw_deg")].parse::<f64>().unwrap() - yaw).abs() < 1.0)
            .map(|r| r[col("dev_roll_deg")].parse().unwrap())
            .collect();
        assert!(dev.len() > 200, "yaw {yaw}: {} samples", dev.len());
        let m = dev.iter().sum::<f64>() / dev.len() as f64;
        let sd = (dev.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (dev.len() - 1) as f64).sqrt();
        assert!((sd / f(&r["deviation_std"][3]) - 1.0).abs() < 0.15, "yaw {yaw}: roll σ {sd}");
    }
    for name in [
        "report.html",
        "report.md",
        "estimate_vs_camera.png",
        "deviation_histograms.png",
        "training_range.png",
        "drone.tum",
        "camera.tum",
    ] {
        assert!(flight().join("seed").join(name).is_file(), "no {name}");
    }
}

#[test]
fn a_quieter_and_a_noisier_drone() {
    for (name, m, deg) in [("quiet", "0.05,0.05,0.08", "1.0,1.0,0.5"), ("noisy", "0.4,0.3,0.5", "6,4,5")] {
        let t = tlog(name, m, deg);
        let out = compare(&t, &repo("configs/error_model.json"), &format!("{name}_out"));
        assert!(out.status.success(), "{}", text(&out.stderr));
        check_flight(&report(&format!("{name}_out")), &t);
    }
}

/// `posewatch run GRAPH` on the recorded flight: its video, frame times and tlog.
fn run_on_flight(graph: &str, out: &Path) -> std::process::Output {
    let dir = flight();
    let set = |k: &str, v: String| format!("{k}={v}");
    let mut args = vec![
        "run".to_string(),
        repo(graph).display().to_string(),
        "--out".into(),
        out.display().to_string(),
        "-q".into(),
        "--set".into(),
        set("capture.source", format!("video:{}", dir.join("video.avi").display())),
        "--set".into(),
        set("capture.frame_times", dir.join("FRAMES.csv").display().to_string()),
        "--set".into(),
        set("telemetry.source", format!("tlog:{}", dir.join("flight.tlog").display())),
    ];
    // Any free port for a graph with a dashboard: tests run side by side.
    if std::fs::read_to_string(repo(graph)).unwrap().contains("[stages.dashboard]") {
        args.extend(["--set".into(), "dashboard.listen=127.0.0.1:0".into()]);
    }
    if std::fs::read_to_string(repo(graph)).unwrap().contains("[stages.foxglove]") {
        args.extend(["--set".into(), "foxglove.listen=127.0.0.1:0".into()]);
    }
    run(&args.iter().map(String::as_str).collect::<Vec<_>>())
}

/// The replay graph, run with `posewatch run` on the same files, writes what the offline
/// command writes: the same compare.csv and compare.json, byte for byte.
#[test]
fn the_replay_graph_equals_the_offline_command() {
    let dir = flight();
    let out = compare(&dir.join("flight.tlog"), &repo("configs/error_model.json"), "offline");
    assert!(out.status.success(), "{}", text(&out.stderr));
    let replay = dir.join("replay");
    let r = run_on_flight("configs/flight-replay.toml", &replay);
    assert!(r.status.success(), "{}", text(&r.stderr));
    assert!(text(&r.stdout).contains("the drone's pose error"), "{}", text(&r.stdout));
    for name in ["compare.csv", "compare.json"] {
        let (a, b) =
            (std::fs::read(dir.join("offline").join(name)).unwrap(), std::fs::read(replay.join(name)).unwrap());
        assert!(a == b, "{name} differs between posewatch compare and the replay graph");
    }
}

/// The live graph on the recorded flight at its real pace (configs/live-replay.toml: one
/// process per stage, detect on queue `latest`, compare re-estimating on its background
/// thread) finds the flight's answers as the offline command does, and says when compare's
/// warm-up ended: the frames after it are timed apart in run.json. flight.mcap ends as
/// compare.csv does: every pose under the final offsets, in order.
#[test]
fn the_live_replay_finds_the_flights_answers() {
    let dir = flight();
    let out = dir.join("live-replay");
    let r = run_on_flight("configs/live-replay.toml", &out);
    assert!(r.status.success(), "{}", text(&r.stderr));
    let result: Value = serde_json::from_str(&std::fs::read_to_string(out.join("compare.json")).unwrap()).unwrap();
    // Detect may pass over a frame it is late for (queue latest): 1 % of 1200 at most.
    assert!(f(&result["samples"]) >= 1180.0, "{} samples of 1200 frames", result["samples"]);
    check_flight(&result, &dir.join("flight.tlog"));
    let run_json: Value = serde_json::from_str(&std::fs::read_to_string(out.join("run.json")).unwrap()).unwrap();
    let compare = run_json["stages"].as_array().unwrap().iter().find(|s| s["stage"] == "compare").unwrap();
    // Warm-up is 3 s of camera time: the first (provisional) estimate comes after it, well
    // before the end, and within 5 s of the first pose (the issue's target).
    let after = f(&compare["settled"]["after_s"]);
    assert!((3.0..35.0).contains(&after), "compare settled {after} s in");
    let first = f(&compare["counters"]["first_comparison_ms"]) / 1e3;
    assert!((2.0..5.0).contains(&first), "the first comparison {first} s after the first pose");
    assert!(f(&compare["settled"]["end_to_end"]["count"]) > 500.0, "{}", compare["settled"]);
    assert!(f(&compare["cpu_s"]) > 0.0);
    // The mcap stage recorded every pose compare compared under the final offsets, as
    // Foxglove's reader decodes them: five messages each (the fifth /tf's launch → body, the
    // drone's pose), the deviations the drone's pose minus the camera's, each the row of compare.csv.
    let lines = mcap_messages(&out.join("flight.mcap"));
    let compared = f(&compare["counters"]["compared"]);
    assert!(compared >= 1000.0, "{compared} compared");
    let (head, rows) = common::csv(&out.join("compare.csv"));
    assert_eq!((lines[0]["profile"].as_str(), f(&lines[0]["messages"]) as usize), (Some("ros2"), 5 * rows.len()));
    let col = |n: &str| head.iter().position(|h| h == n).unwrap();
    let nums =
        |x: &Value, key: &str| -> Vec<f64> { x[key].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect() };
    for (m, row) in lines[1..].chunks(5).zip(&rows) {
        let (camera, drone, dev) = (nums(&m[0], "position"), nums(&m[1], "position"), nums(&m[2], "vector"));
        let body = &m[4]["transforms"][0];
        assert_eq!((body["parent"].as_str(), body["child"].as_str()), (Some("launch"), Some("body")), "{m:?}");
        assert_eq!(nums(body, "translation"), drone, "{m:?}");
        for (d, axis) in ["x", "y", "z"].iter().enumerate() {
            assert!((dev[d] - (drone[d] - camera[d])).abs() < 1e-12, "{m:?}");
            for (got, name) in [(camera[d], "camera"), (drone[d], "drone"), (dev[d], "dev")] {
                let want: f64 = row[col(&format!("{name}_{axis}_m"))].parse().unwrap();
                assert!(
                    (got - want).abs() <= 1e-6,
                    "{name} {axis} at {}: flight.mcap {got}, compare.csv {want}",
                    row[col("t_camera_s")]
                );
            }
        }
        assert!(nums(&m[0], "covariance").iter().step_by(7).all(|c| *c > 0.0 && *c < 1e-2), "{:?}", m[0]["covariance"]);
    }
    check_frames(&out, &dir.join("FRAMES.csv"), compared as usize);
}

/// The mcap-frames stage of the live replay recorded the camera's frames at 2 a second by
/// camera time (the flight is 40 s; its input is a viewer's, so one a little later when the
/// one due went by while it was busy), each a JPEG that OpenCV decodes to the camera's 640×480,
/// published at its own frame's time in FRAMES.csv (to 1 µs: the times are near 1.75e9 s)
/// and logged on the drone's clock at that time plus the live offset of its moment: one of
/// compare's estimates, held to 0.25 s (or 3σ) of the final once compare calls it settled.
/// `posewatch report --mcap` then puts the same frames in report.mcap, stamped again at their
/// camera time plus the final offset, to the nanosecond.
fn check_frames(out: &Path, frame_times: &Path, compared: usize) {
    let frames = mcap_messages(&out.join("frames.mcap"));
    let on = |topic: &str| -> Vec<Value> { frames[1..].iter().filter(|x| x["topic"] == topic).cloned().collect() };
    let (images, corners) = (on("/posewatch/camera/image/compressed"), on("/posewatch/camera/corners"));
    assert!((60..=81).contains(&images.len()), "{} frames in 40 s at 2 a second", images.len());
    assert_eq!(f(&frames[0]["messages"]) as usize, images.len() + corners.len());
    common::check_corners(&images, &corners);
    let compare: Value = serde_json::from_str(&std::fs::read_to_string(out.join("compare.json")).unwrap()).unwrap();
    let dt = f(&compare["time_offset_s"]);
    // (offset, σ, provisional) of each estimate compare made.
    let estimates: Vec<(f64, f64, bool)> = compare["estimates"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| (f(&e["time_offset_s"]), f(&e["time_offset_sigma_s"]), e["provisional"] == true))
        .collect();
    assert!(estimates.iter().any(|e| !e.2), "no settled estimate in 40 s: {estimates:?}");
    let ns = |x: &Value, k: &str| x[k].as_u64().unwrap() as i64;
    let (h, rows) = common::csv(frame_times);
    let t_col = h.iter().position(|c| c == "t_unix_s").unwrap();
    let times: Vec<f64> = rows.iter().map(|r| r[t_col].parse().unwrap()).collect();
    for (k, x) in images.iter().enumerate() {
        assert_eq!(
            (x["topic"].as_str(), x["schema"].as_str(), x["format"].as_str(), x["frame_id"].as_str()),
            (
                Some("/posewatch/camera/image/compressed"),
                Some("sensor_msgs/msg/CompressedImage"),
                Some("jpeg"),
                Some("camera")
            ),
            "frame {k}"
        );
        assert_eq!(
            x["image"].as_array().map(|a| (a[0].as_u64(), a[1].as_u64())),
            Some((Some(640), Some(480))),
            "frame {k}: {x}"
        );
        assert_eq!(
            x["stamp"][0].as_i64().unwrap() * 1_000_000_000 + x["stamp"][1].as_i64().unwrap(),
            ns(x, "log_time"),
            "frame {k}"
        );
        // Stamped live with the offset of the moment, one of compare's estimates (to 1 µs,
        // as stamps near 1.75e9 s allow): a provisional one may be tenths of a second off
        // (the clock of a hover that has not turned yet, or the 8 s estimate when a loaded
        // machine passed over frames), a settled one is near the final; `report --mcap`
        // stamps them all again below.
        let offset = (ns(x, "log_time") - ns(x, "publish_time")) as f64 * 1e-9;
        let estimate = estimates.iter().find(|(o, _, _)| (o - offset).abs() < 1e-6);
        let Some(&(_, sigma, provisional)) = estimate else {
            panic!("frame {k}: offset {offset} s is none of compare's estimates {estimates:?}")
        };
        assert!(
            provisional || (offset - dt).abs() < 0.25f64.max(3.0 * sigma),
            "frame {k}: a settled offset {offset} s (σ {sigma} s), final {dt} s"
        );
        let t = ns(x, "publish_time") as f64 * 1e-9;
        assert!(times.iter().any(|f| (f - t).abs() < 1e-6), "frame {k}: published at {t} s, no frame's time");
        if k > 0 {
            let gap = (ns(x, "publish_time") - ns(&images[k - 1], "publish_time")) as f64 * 1e-9;
            // A viewer may be passed over the frame that was due, when it was busy: then the next.
            assert!((0.5 - 1e-6..1.0).contains(&gap), "frames {} and {k}: {gap} s apart", k - 1);
        }
    }
    let r = run(&["report", out.to_str().unwrap(), "--mcap"]);
    assert!(r.status.success(), "{}", text(&r.stderr));
    let report = mcap_messages(&out.join("report.mcap"));
    let again: Vec<&Value> =
        report[1..].iter().filter(|x| x["topic"] == "/posewatch/camera/image/compressed").collect();
    let corners_again: Vec<&Value> = report[1..].iter().filter(|x| x["topic"] == "/posewatch/camera/corners").collect();
    let (_, compared_rows) = common::csv(&out.join("compare.csv"));
    assert_eq!(
        (again.len(), corners_again.len(), report.len() - 1 - again.len() - corners_again.len()),
        (images.len(), corners.len(), 5 * compared_rows.len() + 1)
    );
    for (k, (x, y)) in corners_again.iter().zip(&corners).enumerate() {
        assert_eq!(
            (&x["annotations"][0]["points"], ns(x, "publish_time")),
            (&y["annotations"][0]["points"], ns(y, "publish_time")),
            "corners {k}"
        );
        assert_eq!(ns(x, "log_time"), ns(x, "publish_time") + (dt * 1e9).round() as i64, "corners {k}");
    }
    assert!(compared_rows.len() >= compared.min(1000));
    for (k, (x, y)) in again.iter().zip(&images).enumerate() {
        assert_eq!(
            (ns(x, "publish_time"), x["bytes"].as_u64()),
            (ns(y, "publish_time"), y["bytes"].as_u64()),
            "frame {k}"
        );
        let want = ns(x, "publish_time") + (dt * 1e9).round() as i64;
        assert_eq!(ns(x, "log_time"), want, "frame {k}");
    }
}

/// The frames as PNG files give the comparison the video gives (its raw frames are exact): the same
/// compare.json, and compare.csv rows that differ only in naming their frame.
#[test]
fn frames_give_what_the_video_gives() {
    let dir = flight();
    let glob = dir.join("frames").join("*.png");
    let (a, b) = (
        compare(&dir.join("flight.tlog"), &repo("configs/error_model.json"), "from_video"),
        compare_from(
            &["--frames", glob.to_str().unwrap()],
            &dir.join("flight.tlog"),
            &repo("configs/error_model.json"),
            "from_frames",
        ),
    );
    assert!(a.status.success() && b.status.success(), "{}{}", text(&a.stderr), text(&b.stderr));
    let read = |d: &str, f: &str| std::fs::read_to_string(dir.join(d).join(f)).unwrap();
    assert_eq!(read("from_video", "compare.json"), read("from_frames", "compare.json"));
    let rows = |d: &str| {
        read(d, "compare.csv")
            .lines()
            .map(|l| l.split_once(',').map(|(_, rest)| rest.to_string()).unwrap_or_default())
            .collect::<Vec<_>>()
    };
    assert_eq!(rows("from_video"), rows("from_frames"));
    assert!(read("from_frames", "compare.csv").lines().nth(1).unwrap().starts_with("0000"), "rows name their PNG");
}

fn refused(telemetry: &Path, model: &Path) -> String {
    let out = compare(telemetry, model, "refused");
    assert_eq!(out.status.code(), Some(2), "expected a refusal: {}", text(&out.stderr));
    text(&out.stderr)
}

#[test]
fn bad_input_is_named() {
    let dir = flight();
    let model = repo("configs/error_model.json");
    // A tlog without a single pose message: records of garbage.
    let junk = dir.join("junk.tlog");
    std::fs::write(&junk, (0..4000u32).map(|i| (i * 7919 % 251) as u8).collect::<Vec<_>>()).unwrap();
    let e = refused(&junk, &model);
    assert!(e.contains("junk.tlog") && e.contains("0 attitude and 0 position"), "{e}");
    // A model from a later version than this posewatch reads (the shipped one is version 3).
    let text_model = std::fs::read_to_string(&model).unwrap();
    let v5 = dir.join("model_v5.json");
    std::fs::write(&v5, text_model.replacen("\"version\": 3", "\"version\": 5", 1)).unwrap();
    let e = refused(&dir.join("flight.tlog"), &v5);
    assert!(e.contains("model_v5.json") && e.contains("version"), "{e}");
    // A model trained farther away than this flight: its poses are outside the range. They
    // get its extrapolated bands and count; with --in-range-only the flight is refused.
    let mut m: Value = serde_json::from_str(&text_model).unwrap();
    m["training_range"]["min"][2] = serde_json::json!(1.6);
    let far = dir.join("model_far.json");
    std::fs::write(&far, serde_json::to_string(&m).unwrap()).unwrap();
    let out = compare(&dir.join("flight.tlog"), &far, "far");
    assert!(out.status.success(), "{}", text(&out.stderr));
    let r = report("far");
    assert!(f(&r["extrapolated_samples"]) > 0.5 * f(&r["samples"]) && f(&r["samples"]) > 1000.0, "{r}");
    assert_eq!(r["samples_used"], "in range and extrapolated");
    let out = compare_from(
        &["--video", dir.join("video.avi").to_str().unwrap(), "--in-range-only"],
        &dir.join("flight.tlog"),
        &far,
        "refused",
    );
    assert_eq!(out.status.code(), Some(2), "expected a refusal: {}", text(&out.stderr));
    let e = text(&out.stderr);
    assert!(e.contains("training range") && e.contains("model_far.json") && e.contains("--in-range-only"), "{e}");
}

/// The flight's tlog as a MAVLink router or a bad link would deliver it, with packets
/// inserted by pymavlink (tests/peers/pymavlink_insert_hostile.py): quaternions of zeros,
/// NaN rolls, a time_boot_ms of 4e9, and a second vehicle 50 m away. Every one is left out
/// and counted by kind, and compare's figures and rows are those of the clean log to the
/// last digit.
#[test]
fn hostile_packets_change_no_figure_and_are_counted() {
    let dir = flight();
    let hostile = dir.join("hostile.tlog");
    let peer = std::process::Command::new("python3")
        .arg(repo("tests/peers/pymavlink_insert_hostile.py"))
        .arg(dir.join("flight.tlog"))
        .arg(&hostile)
        .output()
        .expect("python3 runs");
    assert!(peer.status.success(), "{}", text(&peer.stderr));
    let inserted: Value = serde_json::from_slice(&peer.stdout).unwrap();
    let model = repo("configs/error_model.json");
    let video_file = dir.join("video.avi");
    let video = ["--video", video_file.to_str().unwrap()];
    let clean = compare(&dir.join("flight.tlog"), &model, "clean-for-hostile");
    assert!(clean.status.success(), "{}", text(&clean.stderr));
    let out = compare_saying(&video, &hostile, &model, "hostile", &[]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    for file in ["compare.json", "compare.csv", "quad.csv"] {
        let (a, b) = (
            std::fs::read(dir.join("clean-for-hostile").join(file)).unwrap(),
            std::fs::read(dir.join("hostile").join(file)).unwrap(),
        );
        assert!(a == b, "{file} differs between the clean and the hostile log");
    }
    let said = text(&out.stdout);
    let n = |k: &str| inserted[k].as_u64().unwrap();
    let not_finite = format!("{} not finite", n("zero_quaternion") + n("nan_roll"));
    let jumped = format!("{} with a time_boot_ms that jumped", n("time_jump"));
    let others = format!("{} from vehicles other than system 1, component 1", n("other_vehicle"));
    for want in [&not_finite, &jumped, &others] {
        assert!(said.contains(want.as_str()), "`{want}` not in the summary:\n{said}");
    }
    assert!(text(&out.stderr).contains("system 2, component 1 sends pose messages too"), "{}", text(&out.stderr));
}

/// The live graph in its own processes, its telemetry a signed UDP port on loopback that
/// pymavlink feeds with the flight's tlog (tests/peers/pymavlink_replay_udp.py), once
/// clean and once with an attacker's and a second vehicle's packets mixed in: unsigned,
/// forged, replayed, NaN, a time jump, system 2. Each is counted by kind, none is lost,
/// and compare.json and compare.csv are those of the clean run to the last digit. The
/// drone's clock is its time_boot_ms (`quad_clock = "boot"`), so that what is compared does
/// not depend on when a datagram happened to arrive.
#[test]
fn hostile_packets_on_a_running_graph_s_udp_port_change_no_figure() {
    let dir = flight();
    let key = "3c".repeat(16) + &"a5".repeat(16);
    let key_file = dir.join("udp-vehicle.key");
    std::fs::write(&key_file, format!("{key}\n")).unwrap();
    let truth: Value = serde_json::from_str(&std::fs::read_to_string(dir.join("flight.json")).unwrap()).unwrap();
    // time_boot_ms counts from the simulator's 0, which the camera stamps t0 − 0.12 s.
    let boot_minus_camera = -(f(&truth["t0_unix_s"]) - f(&truth["time_offset_s"]));
    let speed = 2.0;
    let live = |name: &str, hostile: bool| -> (Value, Value, String) {
        let port = std::net::UdpSocket::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
        let graph = dir.join(format!("{name}.toml"));
        std::fs::write(&graph, udp_graph(name, port, &key_file, boot_minus_camera, 40.0 / speed + 8.0)).unwrap();
        let out = dir.join(name);
        let sender = std::process::Command::new("python3")
            .arg(repo("tests/peers/pymavlink_replay_udp.py"))
            .args([dir.join("flight.tlog").to_str().unwrap(), &format!("127.0.0.1:{port}"), &key, &speed.to_string()])
            .args(hostile.then_some("hostile"))
            .stdout(std::process::Stdio::piped())
            .spawn()
            .expect("python3 runs");
        let run_out = run(&["run", graph.to_str().unwrap(), "--out", out.to_str().unwrap(), "-q"]);
        let sent = sender.wait_with_output().unwrap();
        assert!(run_out.status.success(), "{name}: {}", text(&run_out.stderr));
        assert!(sent.status.success(), "{name}: the sender failed");
        let sent: Value = serde_json::from_slice(&sent.stdout).unwrap();
        let run_json: Value = serde_json::from_str(&std::fs::read_to_string(out.join("run.json")).unwrap()).unwrap();
        let telemetry = run_json["stages"].as_array().unwrap().iter().find(|s| s["stage"] == "telemetry").unwrap()
            ["counters"]
            .clone();
        (sent, telemetry, text(&run_out.stdout))
    };
    let (clean_sent, clean, _) = live("udp-clean", false);
    let (sent, counted, said) = live("udp-hostile", true);
    let n = |v: &Value, k: &str| v[k].as_u64().unwrap_or_else(|| panic!("no `{k}` in {v}"));
    assert_eq!(n(&clean, "packets"), n(&clean_sent, "vehicle"), "the clean run lost datagrams: {clean}");
    let every: u64 = sent.as_object().unwrap().values().map(|v| v.as_u64().unwrap()).sum();
    assert_eq!(n(&counted, "packets"), every, "the hostile run lost datagrams: sent {sent}, counted {counted}");
    for (counter, kind) in [
        ("unsigned_dropped", "unsigned"),
        ("bad_signature_dropped", "bad_signature"),
        ("replayed_dropped", "replayed"),
        ("rejected_not_finite", "not_finite"),
        ("rejected_time_jump", "time_jump"),
        ("other_vehicles", "other_vehicle"),
    ] {
        assert!(n(&sent, kind) > 0, "the sender sent no {kind}");
        assert_eq!(n(&counted, counter), n(&sent, kind), "{counter}: {counted}");
    }
    let dropped = format!(
        "packets dropped by signing: {} unsigned, {} with a bad signature, {} replayed",
        n(&sent, "unsigned"),
        n(&sent, "bad_signature"),
        n(&sent, "replayed")
    );
    assert!(said.contains(&dropped), "`{dropped}` not in the summary:\n{said}");
    for file in ["compare.json", "compare.csv"] {
        let (a, b) = (
            std::fs::read_to_string(dir.join("udp-clean").join(file)).unwrap(),
            std::fs::read_to_string(dir.join("udp-hostile").join(file)).unwrap(),
        );
        let first = a.lines().zip(b.lines()).enumerate().find(|(_, (x, y))| x != y);
        assert!(
            a == b,
            "{file} differs between the clean and the hostile run ({} and {} lines), first at {first:?}",
            a.lines().count(),
            b.lines().count()
        );
    }
    let r: Value = serde_json::from_slice(&std::fs::read(dir.join("udp-clean/compare.json")).unwrap()).unwrap();
    assert!(f(&r["samples"]) > 1000.0, "{}", r["samples"]);
}

/// The replay graph of configs/flight-replay.toml in processes of their own (iceoryx2
/// between them), its telemetry from a signed UDP port, every queue lossless.
fn udp_graph(name: &str, port: u16, key: &Path, boot_minus_camera: f64, seconds: f64) -> String {
    let (dir, camera, model) = (flight(), repo("configs/camera_640x480.yml"), repo("configs/error_model.json"));
    let (video, frames) = (dir.join("video.avi"), dir.join("FRAMES.csv"));
    format!(
        r#"[graph]
name = "{name}-{pid}"

[stages.capture]
kind = "capture"
source = "video:{video}"
frame_times = "{frames}"
pacing = "fast"

[stages.detect]
kind = "detect"
inputs.frames = {{ from = "capture.frames", queue = "all" }}
board = "4x5"
track = true
budget_ms = 0.0

[stages.pose]
kind = "pose"
inputs.corners = {{ from = "detect.corners", queue = "all" }}
camera = "{camera}"
board = "4x5"
square = 0.1
solver = "ippe-lm"
continuity_s = 1.0

[stages.error-model]
kind = "error-model"
inputs.poses = {{ from = "pose.poses", queue = "all" }}
model = "{model}"
camera = "{camera}"
board = "4x5"
square = 0.1

[stages.telemetry]
kind = "telemetry"
source = "udpin:127.0.0.1:{port}"
signing = "required"
signing_key = "{key}"
duration_s = {seconds:?}

[stages.compare]
kind = "compare"
inputs.bands = {{ from = "error-model.bands", queue = "all" }}
inputs.quad = {{ from = "telemetry.quad", queue = "all" }}
board_mount = "-0.15,0.2,0.08,180,0,0"
quad_clock = "boot"
time_offset_s = {boot_minus_camera:?}
"#,
        pid = std::process::id(),
        video = video.display(),
        frames = frames.display(),
        camera = camera.display(),
        model = model.display(),
        key = key.display(),
    )
}

/// Attitude stamped 4 ms and position 7 ms after the instants they describe, by a drone
/// whose estimate is otherwise exact (positions at 50 Hz). The fit finds the clock (the
/// frames' 0.12 s plus the attitude's 4 ms) and the position's lag behind the attitude
/// (3 ms), each within 1 ms; with the default read the band holds 85–99.5 % of the
/// deviations in every dimension (one clock for both streams and a held position held 16 %
/// in x). With the clock held at the frames' 0.12 s, each stream's latency is found within
/// 1 ms.
#[test]
fn each_stream_s_latency_is_recovered() {
    let t = tlog_with("latencies", "0,0,0", "0,0,0", &["--attitude-delay", "0.004", "--position-delay", "0.007"]);
    let out = compare(&t, &repo("configs/error_model.json"), "latencies_out");
    assert!(out.status.success(), "{}", text(&out.stderr));
    let r = report("latencies_out");
    assert!((f(&r["time_offset_s"]) - 0.124).abs() < 0.001, "clock offset {}", r["time_offset_s"]);
    assert!((f(&r["position_lag_s"]) - 0.003).abs() < 0.001, "position lag {}", r["position_lag_s"]);
    for d in 0..6 {
        let inside = f(&r["inside_band_fraction"][d]);
        assert!(
            (0.85..=0.995).contains(&inside),
            "dimension {d}: {inside} inside the band (camera σ {})",
            r["camera_sigma"][d]
        );
    }
    let dir = flight();
    let o = compare_from(
        &["--video", dir.join("video.avi").to_str().unwrap(), "--clock", "shared", "--time-offset", "0.12"],
        &t,
        &repo("configs/error_model.json"),
        "latencies_shared",
    );
    assert!(o.status.success(), "{}", text(&o.stderr));
    let r = report("latencies_shared");
    let l = &r["stream_latency_s"];
    assert!(
        (f(&l["attitude"]) - 0.004).abs() < 0.001 && (f(&l["position"]) - 0.007).abs() < 0.001,
        "stream latencies {l}"
    );
}

/// The verdict on a seed-like drone (150 mm per axis, 3.27° roll, 1.9° pitch, 1° yaw): its own
/// σ (the camera's share removed) within ±10 % of the σ realised in the flight, the 95 %
/// interval holding that σ in at least 5 of 6 dimensions, and "camera" everywhere.
#[test]
fn a_seed_like_drone_gets_its_sigma_with_an_interval() {
    let t = tlog("seedlike", "0.15,0.15,0.15", "3.27,1.9,1.0");
    let out = compare(&t, &repo("configs/error_model.json"), "seedlike_out");
    assert!(out.status.success(), "{}", text(&out.stderr));
    let r = report("seedlike_out");
    let realised = realised_sigma(&t);
    let mut held = 0;
    for d in 0..6 {
        let (got, ci) = (f(&r["drone_sigma"][d]), [f(&r["drone_sigma_ci95"][d][0]), f(&r["drone_sigma_ci95"][d][1])]);
        assert!(
            (got / realised[d] - 1.0).abs() < 0.1,
            "dimension {d}: drone σ {got} against the realised {}",
            realised[d]
        );
        assert!(ci[0] < got && got < ci[1], "dimension {d}: {got} outside its own interval {ci:?}");
        held += (ci[0] <= realised[d] && realised[d] <= ci[1]) as usize;
    }
    assert!(
        held >= 5,
        "the interval held the realised σ in {held} of 6 dimensions: {} against {realised:?}",
        r["drone_sigma_ci95"]
    );
    assert!(r["more_accurate"].as_array().unwrap().iter().all(|m| m == "camera"), "{}", r["more_accurate"]);
    // The relative error over 1 s of a drone whose error is white: the difference of two
    // independent errors, so by hand sqrt(2·Σσ²) in position and (small angles) in attitude,
    // with σ the drone's own as the verdict found it (the camera's share is a few mm).
    let sigma = |d: std::ops::Range<usize>| d.map(|k| f(&r["drone_sigma"][k]).powi(2)).sum::<f64>();
    let rpe = &r["relative_error"]["spans"][0]["rpe"];
    for (part, want) in [("translation_m", (2.0 * sigma(0..3)).sqrt()), ("rotation_deg", (2.0 * sigma(3..6)).sqrt())] {
        let got = f(&rpe[part]["rmse"]);
        assert!((got / want - 1.0).abs() < 0.15, "RPE over 1 s, {part}: {got} against {want} by hand");
    }
    assert!(f(&rpe["pairs"]) > 500.0, "{rpe}");
    assert_eq!(
        f(&r["out_of_range"]) as usize + f(&r["samples"]) as usize,
        std::fs::read_to_string(flight().join("seedlike_out/compare.csv")).unwrap().lines().count() - 1
    );
}

/// The drone's claimed uncertainty checked against the camera (ODOMETRY's pose covariance,
/// sent by the simulated seed-like drone with each position): a drone that claims its σ
/// right has a Gaussian's 95.45 % of its deviations inside ±2σ of the claim (with the
/// camera's share added), to 3 standard errors of a share over the verdict's effective
/// samples (the drone's error wanders, so a 40 s flight holds a few hundred independent
/// ones, not its 1200 and more; measured 92.7–97.7 % over seeds), and a realised-over-claimed
/// ratio within 10 % of 1; one that claims half its σ, a ratio within 10 % of 2 and its
/// interval about it, and a share far below; one that claims nothing, nothing checked.
#[test]
fn the_drone_s_claimed_uncertainty_is_checked() {
    for (claims, ratio) in [("1", 1.0), ("0.5", 2.0), ("0", f64::NAN)] {
        let name = format!("claims{claims}");
        let t = tlog_with(&name, "0.15,0.15,0.15", "3.27,1.9,1.0", &["--drone-claims", claims]);
        let out = compare(&t, &repo("configs/error_model.json"), &format!("{name}_out"));
        assert!(out.status.success(), "{}", text(&out.stderr));
        let r = report(&format!("{name}_out"));
        let c = &r["claimed_uncertainty"];
        if claims == "0" {
            assert!(c.is_null(), "a drone that claims nothing has nothing checked: {c}");
            continue;
        }
        for d in 0..6 {
            assert!(f(&c["samples"][d]) > 500.0, "dimension {d}: {c}");
            let got = f(&c["realised_over_claimed"][d]);
            assert!((got / ratio - 1.0).abs() < 0.1, "claims ×{claims}, dimension {d}: realised/claimed {got}");
            let ci = [f(&c["realised_over_claimed_ci95"][d][0]), f(&c["realised_over_claimed_ci95"][d][1])];
            assert!(ci[0] < got && got < ci[1], "dimension {d}: {got} outside {ci:?}");
            let (inside, n) = (f(&c["inside_claimed_2sigma"][d]), f(&r["effective_samples"][d]));
            let gaussian = 0.9545;
            if claims == "1" {
                let se = (gaussian * (1.0 - gaussian) / n).sqrt();
                assert!(
                    (inside - gaussian).abs() < 3.0 * se,
                    "dimension {d}: {inside} inside the claim's ±2σ, over {n} effective samples (±{se})"
                );
            } else {
                assert!(inside < 0.8, "claims half, dimension {d}: {inside} inside the claim's ±2σ");
            }
        }
    }
}

/// A perfect drone (its estimate the simulator's truth, interpolated at the camera's times):
/// what deviates is the camera's own error and what the fitted offsets' own error adds (the
/// clock's, 0.1 ms, moves yaw by 0.002° on the 11°/s yaw ramps, as much as the camera's yaw
/// σ there). The band holds both, carried into the launch frame: it holds 85–100 % of the
/// samples in every dimension (measured 92–97 %; yaw was 87 % with the camera's error
/// alone, and 84 % on an earlier error model), and no verdict says "camera".
/// A drone whose attitude is perfect and whose north is 150 mm off is the more accurate
/// system in roll and pitch, the camera in north. (Yaw is not clear-cut even then: the clock
/// offset is found to ~10 ms on a hover, which at the yaw ramps' 11°/s is ~0.1° of yaw, far
/// above the camera's 0.014°.)
#[test]
fn a_perfect_drone_lies_inside_the_band() {
    let t = tlog("perfect", "0,0,0", "0,0,0");
    let out = run(&[
        "compare",
        "--video",
        flight().join("video.avi").to_str().unwrap(),
        "--frame-times",
        flight().join("FRAMES.csv").to_str().unwrap(),
        "--camera",
        repo("configs/camera_640x480.yml").to_str().unwrap(),
        "--board",
        "4x5",
        "--square",
        "0.1",
        "--board-mount",
        "-0.15,0.2,0.08,180,0,0",
        "--telemetry",
        t.to_str().unwrap(),
        "--model",
        repo("configs/error_model.json").to_str().unwrap(),
        "--hold",
        "interpolate",
        "--out",
        flight().join("perfect_out").to_str().unwrap(),
        "-q",
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let r = report("perfect_out");
    for d in 0..6 {
        let inside = f(&r["inside_band_fraction"][d]);
        assert!(
            (0.85..=1.0).contains(&inside),
            "dimension {d}: {inside} inside the band (camera σ {})",
            r["camera_sigma"][d]
        );
        assert_ne!(r["more_accurate"][d], "camera", "dimension {d}: {}", r["drone_sigma_ci95"][d]);
    }
    // A perfect drone's relative error over 1 s is the camera's own: about what two
    // independent camera errors make, sqrt(2·Σσ²) with the camera's σ (measured 1.03× in
    // position and 1.02× in attitude). A pairing or frame fault would show the flight's
    // motion instead, metres and tens of degrees.
    let camera = |d: std::ops::Range<usize>| (2.0 * d.map(|k| f(&r["camera_sigma"][k]).powi(2)).sum::<f64>()).sqrt();
    let rpe = &r["relative_error"]["spans"][0]["rpe"];
    for (part, want) in [("translation_m", camera(0..3)), ("rotation_deg", camera(3..6))] {
        let ratio = f(&rpe[part]["rmse"]) / want;
        assert!((0.5..1.5).contains(&ratio), "a perfect drone's RPE over 1 s, {part}: {ratio}× the camera's {want}");
    }
    let t = tlog("attitude_perfect", "0.15,0,0", "0,0,0");
    let out = compare(&t, &repo("configs/error_model.json"), "attitude_perfect_out");
    assert!(out.status.success(), "{}", text(&out.stderr));
    let r = report("attitude_perfect_out");
    let verdict: Vec<&str> = r["more_accurate"].as_array().unwrap().iter().map(|v| v.as_str().unwrap()).collect();
    assert_eq!(
        (verdict[0], verdict[3], verdict[4]),
        ("camera", "drone", "drone"),
        "{verdict:?}: drone σ {} against the camera's {}",
        r["drone_sigma_ci95"],
        r["camera_sigma"]
    );
}

/// One clock (`--clock shared`): the time offset is held where it is given, not fitted, and
/// the shift that would align the drone's estimate with the camera is reported as the
/// estimator's latency. This flight's frames are stamped 0.12 s behind the tlog: held at 0,
/// that shift is found as a latency of 0.12 s (within 50 ms, the clock fit's own bound on a
/// hover); held at 0.12, the latency is near zero and the deviations are the fitted run's.
#[test]
fn a_shared_clock_holds_the_offset_and_finds_the_latency() {
    let dir = flight();
    let shared = |offset: &str, out: &str| {
        let o = run(&[
            "compare",
            "--video",
            dir.join("video.avi").to_str().unwrap(),
            "--frame-times",
            dir.join("FRAMES.csv").to_str().unwrap(),
            "--camera",
            repo("configs/camera_640x480.yml").to_str().unwrap(),
            "--board",
            "4x5",
            "--square",
            "0.1",
            "--board-mount",
            "-0.15,0.2,0.08,180,0,0",
            "--telemetry",
            dir.join("flight.tlog").to_str().unwrap(),
            "--model",
            repo("configs/error_model.json").to_str().unwrap(),
            "--clock",
            "shared",
            "--time-offset",
            offset,
            "--out",
            dir.join(out).to_str().unwrap(),
            "-q",
        ]);
        assert!(o.status.success(), "{}", text(&o.stderr));
        report(out)
    };
    let r = shared("0", "shared0");
    assert_eq!(f(&r["time_offset_s"]), 0.0);
    assert_eq!(r["clock"], "shared");
    assert!((f(&r["estimate_latency_s"]) - 0.12).abs() < 0.05, "latency {}", r["estimate_latency_s"]);
    let md = std::fs::read_to_string(dir.join("shared0/report.md")).unwrap();
    assert!(md.contains("lags the camera by"), "{md}");
    let r = shared("0.12", "shared12");
    assert_eq!(f(&r["time_offset_s"]), 0.12);
    assert!(f(&r["estimate_latency_s"]).abs() < 0.05, "latency {}", r["estimate_latency_s"]);
    check_flight_sigma(&r, &dir.join("flight.tlog"));
}

/// Roll, pitch, yaw (degrees) of a unit quaternion x, y, z, w by the closed-form Z-Y-X
/// angles: the test's own road back from what the MCAP carries.
fn zyx_deg(q: &[f64]) -> [f64; 3] {
    let (x, y, z, w) = (q[0], q[1], q[2], q[3]);
    let roll = (2.0 * (w * x + y * z)).atan2(1.0 - 2.0 * (x * x + y * y));
    let pitch = (2.0 * (w * y - z * x)).clamp(-1.0, 1.0).asin();
    let yaw = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
    [roll.to_degrees(), pitch.to_degrees(), yaw.to_degrees()]
}

/// `posewatch report --mcap` writes what Foxglove's own Python reader (mcap, with
/// mcap-ros2-support decoding by the schemas in the file) reads back as ROS 2 messages: per
/// compared frame, the camera's pose with the band's σ² as covariance, the drone's pose and
/// both deviations, every one stamped on the drone's clock and equal to compare.csv (poses
/// back through the quaternion to 1e-9°).
#[test]
fn the_report_as_mcap_reads_back_in_foxglove_s_reader() {
    let out = compare(&flight().join("flight.tlog"), &repo("configs/error_model.json"), "mcap");
    assert!(out.status.success(), "{}", text(&out.stderr));
    let dir = flight().join("mcap");
    let out = run(&["report", dir.to_str().unwrap(), "--mcap"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let lines = mcap_messages(&dir.join("report.mcap"));
    let (h, rows) = common::csv(&dir.join("compare.csv"));
    let col = |n: &str| h.iter().position(|c| c == n).unwrap();
    let num = |r: &Vec<String>, n: &str| r[col(n)].parse::<f64>().unwrap();
    let summary = &lines[0];
    assert_eq!(summary["profile"], "ros2");
    // Five messages per compared pose, and /tf_static's once.
    assert_eq!(summary["messages"].as_u64(), Some(5 * rows.len() as u64 + 1));
    assert!(rows.len() >= 1195, "{} rows", rows.len());
    let dt = f(&serde_json::from_str::<Value>(&std::fs::read_to_string(dir.join("compare.json")).unwrap()).unwrap()
        ["time_offset_s"]);
    let dims = ["x_m", "y_m", "z_m", "roll_deg", "pitch_deg", "yaw_deg"];
    let wrap = |d: f64| (d + 180.0).rem_euclid(360.0) - 180.0;
    // serde_json reads Python's shortest decimals to within an ulp, not always to the bit.
    let same =
        |a: &[f64], b: &[f64]| a.len() == b.len() && a.iter().zip(b).all(|(x, y)| (x - y).abs() <= 1e-15 * y.abs());
    static_frames_read_back(&dir, summary, &lines[1]);
    // The shipped Foxglove layout names only topics a report has (the frames' and their
    // corners' when it has them).
    let layout = std::fs::read_to_string(repo("configs/foxglove-layout.json")).unwrap();
    serde_json::from_str::<Value>(&layout).expect("the layout is JSON");
    let channels: Vec<&str> = summary["channels"].as_array().unwrap().iter().map(|c| c.as_str().unwrap()).collect();
    let named: Vec<&str> =
        layout.split('"').filter(|s| s.starts_with('/')).map(|s| s.split('.').next().unwrap()).collect();
    assert!(named.len() >= 8, "{named:?}");
    for topic in named {
        let frames = ["/posewatch/camera/image/compressed", "/posewatch/camera/corners"];
        assert!(channels.contains(&topic) || frames.contains(&topic), "the layout names {topic}");
    }
    for (k, (r, m)) in rows.iter().zip(lines[2..].chunks(5)).enumerate() {
        let ns = ((num(r, "t_camera_s") + dt) * 1e9).round() as u64;
        let topics: Vec<&str> = m.iter().map(|x| x["topic"].as_str().unwrap()).collect();
        assert_eq!(
            topics,
            [
                "/posewatch/camera",
                "/posewatch/drone",
                "/posewatch/deviation/position",
                "/posewatch/deviation/orientation",
                "/tf"
            ],
            "row {k}"
        );
        assert_eq!(m[4]["log_time"].as_u64(), Some(ns), "row {k}");
        for x in &m[..4] {
            assert_eq!(x["log_time"].as_u64(), Some(ns), "row {k}");
            assert_eq!(
                x["stamp"][0].as_u64().unwrap() * 1_000_000_000 + x["stamp"][1].as_u64().unwrap(),
                ns,
                "row {k}"
            );
            assert_eq!((x["frame_id"].as_str(), x["encoding"].as_str()), (Some("launch"), Some("ros2msg/cdr")));
        }
        for (msg, prefix, schema) in [
            (&m[0], "camera", "geometry_msgs/msg/PoseWithCovarianceStamped"),
            (&m[1], "drone", "geometry_msgs/msg/PoseStamped"),
        ] {
            assert_eq!(msg["schema"], schema);
            let p: Vec<f64> = msg["position"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
            assert!(same(&p, &[0, 1, 2].map(|d| num(r, &format!("{prefix}_{}", dims[d])))), "row {k} {prefix}: {p:?}");
            let q: Vec<f64> = msg["orientation"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
            let rpy = zyx_deg(&q);
            for d in 0..3 {
                assert!(
                    wrap(rpy[d] - num(r, &format!("{prefix}_{}", dims[3 + d]))).abs() < 1e-9,
                    "row {k} {prefix} angle {d}: {rpy:?}"
                );
            }
        }
        let cov: Vec<f64> = m[0]["covariance"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
        for (i, c) in cov.iter().enumerate() {
            let (a, b) = (i / 6, i % 6);
            let sigma = num(r, &format!("sigma_{}", dims[a]));
            let want = if a != b {
                0.0
            } else if a < 3 {
                sigma * sigma
            } else {
                sigma.to_radians().powi(2)
            };
            assert!(same(&[*c], &[want]), "row {k} covariance {i}: {c} vs {want}");
        }
        let v =
            |x: &Value| -> Vec<f64> { x["vector"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect() };
        assert!(same(&v(&m[2]), &[0, 1, 2].map(|d| num(r, &format!("dev_{}", dims[d])))), "row {k}: {:?}", v(&m[2]));
        assert!(
            same(&v(&m[3]), &[3, 4, 5].map(|d| num(r, &format!("dev_{}", dims[d])).to_radians())),
            "row {k}: {:?}",
            v(&m[3])
        );
    }
}

/// report.mcap's /tf_static, as Foxglove's reader decodes it: the camera in the launch frame
/// (compare.json's offset), the board on the body (the mount given), and REP-103's ENU and
/// FLU frames (by hand: ENU's x, y, z are NED's y, x, −z; FLU's are FRD's x, −y, −z); and each
/// channel's offered QoS as rosbag2 writes it, reliable, /tf_static transient-local.
fn static_frames_read_back(dir: &Path, summary: &Value, tf_static: &Value) {
    assert_eq!(tf_static["topic"], "/tf_static");
    let compare: Value = serde_json::from_str(&std::fs::read_to_string(dir.join("compare.json")).unwrap()).unwrap();
    let nums = |x: &Value| -> Vec<f64> { x.as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect() };
    let offset = nums(&compare["offset"]);
    let frames: Vec<&Value> = tf_static["transforms"].as_array().unwrap().iter().collect();
    let find = |parent: &str, child: &str| {
        *frames
            .iter()
            .find(|t| t["parent"] == parent && t["child"] == child)
            .unwrap_or_else(|| panic!("no {parent} → {child} in {tf_static}"))
    };
    let camera = find("launch", "camera");
    assert!(nums(&camera["translation"]).iter().zip(&offset).all(|(a, b)| (a - b).abs() < 1e-12), "{camera}");
    let rpy = zyx_deg(&nums(&camera["rotation"]));
    assert!(
        (0..3).all(|d| ((rpy[d] - offset[3 + d] + 180.0).rem_euclid(360.0) - 180.0).abs() < 1e-9),
        "{rpy:?} against {offset:?}"
    );
    let board = find("body", "board");
    assert!(nums(&board["translation"]).iter().zip([-0.15, 0.2, 0.08]).all(|(a, b)| (a - b).abs() < 1e-12), "{board}");
    // A quaternion (x, y, z, w) turns v as q v q*: NED's north (1, 0, 0) must land on ENU's y.
    let turn = |q: &[f64], v: [f64; 3]| {
        let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[3], q[0], q[1], q[2]));
        let r = q * nalgebra::Vector3::from(v);
        [r.x, r.y, r.z]
    };
    let close = |a: [f64; 3], b: [f64; 3]| a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-12);
    let enu = nums(&find("map", "launch")["rotation"]);
    assert!(
        close(turn(&enu, [1.0, 0.0, 0.0]), [0.0, 1.0, 0.0]) && close(turn(&enu, [0.0, 0.0, 1.0]), [0.0, 0.0, -1.0]),
        "{enu:?}"
    );
    let flu = nums(&find("body", "base_link")["rotation"]);
    assert!(
        close(turn(&flu, [0.0, 1.0, 0.0]), [0.0, -1.0, 0.0]) && close(turn(&flu, [0.0, 0.0, 1.0]), [0.0, 0.0, -1.0]),
        "{flu:?}"
    );
    let qos = summary["qos"].as_object().unwrap();
    assert_eq!(qos.len(), 6, "{qos:?}");
    for (topic, profiles) in qos {
        let p = &profiles[0];
        assert_eq!(p["reliability"], 1, "{topic}: {p}");
        assert_eq!(p["durability"], if topic == "/tf_static" { 1 } else { 2 }, "{topic}: {p}");
    }
}

/// The whole method on the field camera over a rocking drone: 40 s through the field look (8
/// ms exposure, 25 ms rolling-shutter readout, gain 4, a soft lens, MJPEG at quality 75) of a
/// drone whose attitude loop rocks it 4° (rates up to 60–73 °/s), with the seed's drone errors.
/// `compare` (the README's camera file, so a global-shutter solve, and the clean look's error
/// model) still gives the drone's σ within ±10 % of the σ realised, the camera's pose in the
/// launch frame within 5 cm and 1°, the clock within 50 ms of the 120 ms put in, and "camera"
/// in every dimension: the drone's error (150 mm, 1–3°) dwarfs the field camera's (~2 mm,
/// ~0.3°). Judged against its own generator's answers (flight.json), not compare's helpers.
#[test]
fn a_field_camera_over_a_rocking_drone_gives_the_seeds_answers() {
    let dir = shared_dir();
    synth(
        &dir,
        &["--look", "field", "--format", "mjpeg", "--rocking-deg", "4", "--seed", "11"],
        "0.15,0.15,0.15",
        "3.27,1.9,1.0",
    );
    let out = dir.join("out");
    let cmd = run(&[
        "compare",
        "--video",
        dir.join("video.avi").to_str().unwrap(),
        "--frame-times",
        dir.join("FRAMES.csv").to_str().unwrap(),
        "--camera",
        repo("configs/camera_640x480.yml").to_str().unwrap(),
        "--board",
        "4x5",
        "--square",
        "0.1",
        "--board-mount",
        "-0.15,0.2,0.08,180,0,0",
        "--telemetry",
        dir.join("flight.tlog").to_str().unwrap(),
        "--model",
        repo("configs/error_model.json").to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "-q",
    ]);
    assert!(cmd.status.success(), "{}", text(&cmd.stderr));
    let r: Value = serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    let truth: Value = serde_json::from_str(&std::fs::read_to_string(dir.join("flight.json")).unwrap()).unwrap();
    let realised = realised_sigma(&dir.join("flight.tlog"));
    for d in 0..6 {
        let got = f(&r["drone_sigma"][d]);
        assert!(
            (got / realised[d] - 1.0).abs() < 0.1,
            "dimension {d}: drone σ {got} against the realised {}",
            realised[d]
        );
    }
    let off = |k: usize| f(&r["offset"][k]) - f(&truth["offset"][k]);
    assert!(
        (off(0).powi(2) + off(1).powi(2) + off(2).powi(2)).sqrt() < 0.05,
        "offset {} against {}",
        r["offset"],
        truth["offset"]
    );
    for k in 3..6 {
        assert!(
            posewatch_stages::maths::geometry::wrap_deg(off(k)).abs() < 1.0,
            "offset {} against {}",
            r["offset"],
            truth["offset"]
        );
    }
    assert!((f(&r["time_offset_s"]) - 0.12).abs() < 0.05, "clock offset {}", r["time_offset_s"]);
    assert!(r["more_accurate"].as_array().unwrap().iter().all(|m| m == "camera"), "{}", r["more_accurate"]);
}
