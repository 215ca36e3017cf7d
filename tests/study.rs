//! `posewatch study accuracy` end to end on a generated session with known answers:
//! `posewatch synth --trajectory study --mocap` renders 30 s of a board waved in front of a
//! 640×480 camera, records it by motion capture at 300 Hz (0.3 mm marker noise, 20 short
//! gaps, a clock started 1.2345 s before the video, markers placed a few mm and about 1° off
//! their nominal frames) and writes a camera file whose focal lengths are 2 % long.
//!
//! The targets are 0.5 % in focal length, 5 ms in time and 2 mm / 0.2° in both
//! offsets. The study does far better on this session (0.02 %, 0.1 ms, 0.3 mm, 0.01°: 12 000
//! corners at ~0.1 px constrain 15 parameters tightly), so the tests hold it to the targets
//! with room, and to tighter bounds where the point is that the method is exact.

mod common;

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use nalgebra::{Rotation3, UnitQuaternion, Vector3};
use posewatch_stages::study::pipeline::StudyError;
use serde_json::Value;

use common::*;

/// The session, rendered once for all tests in this file (frames and video both).
fn session() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = shared_dir();
        let camera = repo("configs/camera_640x480.yml");
        let out = run(&[
            "synth",
            "--camera",
            camera.to_str().unwrap(),
            "--board",
            "4x5",
            "--square",
            "0.1",
            "--trajectory",
            "study",
            "--near",
            "1.3",
            "--far",
            "2.3",
            "--seconds",
            "30",
            "--format",
            "both",
            "--mocap",
            "--out",
            dir.to_str().unwrap(),
        ]);
        assert!(out.status.success(), "{}", text(&out.stderr));
        dir
    })
}

/// A copy of the session's study.toml with `extra` appended and `replace` applied, in a
/// fresh folder beside the session (so its relative paths still resolve).
fn study_file(name: &str, replace: &[(&str, &str)], extra: &str) -> PathBuf {
    let dir = session();
    let mut text = std::fs::read_to_string(dir.join("study.toml")).unwrap();
    for (a, b) in replace {
        assert!(text.contains(a), "study.toml has no `{a}`");
        text = text.replace(a, b);
    }
    // 30 s give 18 s of training blocks: enough for a training set of 100 (10 per bin), not
    // for one uniform at the seed's p ≥ 0.45 (tests/error_model.rs holds a 45 s session to
    // that); these tests are of the rest of the study, so they ask for less.
    let path = dir.join(format!("{name}.toml"));
    let min_p = if extra.contains("min_p") { "" } else { "min_p = 0.01\n" };
    std::fs::write(&path, format!("{text}\n[training]\nsamples = 100\n{min_p}{extra}")).unwrap();
    path
}

fn study(config: &Path, out: &str) -> (Value, PathBuf) {
    let out = session().join(out);
    let r = run(&["study", "accuracy", config.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert!(r.status.success(), "{}", text(&r.stderr));
    let json: Value = serde_json::from_str(&std::fs::read_to_string(out.join("study.json")).unwrap()).unwrap();
    (json, out)
}

fn truth() -> Value {
    serde_json::from_str(&std::fs::read_to_string(session().join("mocap_truth.json")).unwrap()).unwrap()
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("{v} is not a number"))
}

fn v3(v: &Value) -> Vector3<f64> {
    Vector3::new(f(&v[0]), f(&v[1]), f(&v[2]))
}

fn rot(rpy_deg: &Value) -> UnitQuaternion<f64> {
    let e = v3(rpy_deg).map(f64::to_radians);
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_euler_angles(e.x, e.y, e.z))
}

/// Distance (m) and angle (deg) between two poses given as {xyz_m, rpy_deg}.
fn pose_gap(a: &Value, b: &Value) -> (f64, f64) {
    ((v3(&a["xyz_m"]) - v3(&b["xyz_m"])).norm(), rot(&a["rpy_deg"]).angle_to(&rot(&b["rpy_deg"])).to_degrees())
}

#[test]
fn the_study_recovers_focal_length_time_offset_and_both_transforms() {
    let (s, out) = study(&study_file("auto", &[], ""), "auto");
    let t = truth();
    for k in ["fx_px", "fy_px"] {
        let rel = (f(&s[k]) / f(&t[k]) - 1.0).abs();
        assert!(rel < 0.001, "{k}: {} against {}: {:.3} %", s[k], t[k], rel * 100.0);
    }
    let dt = (f(&s["time_offset_s"]) - f(&t["time_offset_s"])).abs();
    assert!(dt < 0.001, "time offset off by {:.2} ms", dt * 1e3);
    for (got, want) in [
        (&s["transforms"]["camera_markers_camera"], &t["marker_camera"]),
        (&s["transforms"]["board_markers_board"]["pose"], &t["marker_board"]),
    ] {
        let (d, a) = pose_gap(got, want);
        assert!(d < 0.002 && a < 0.2, "{got} against {want}: {:.2} mm, {a:.3}°", d * 1e3);
    }
    // The refinement explains the pixels far better than the 2 %-wrong start did.
    let r = &s["refinement"];
    assert!(f(&r["rms_after_px"]) < 0.3 && f(&r["rms_before_px"]) > 2.0 * f(&r["rms_after_px"]), "{r}");
    assert_eq!(s["frames_used"], 900);
    // The training set passes the χ² check asked of it (study_file's min_p: a 30 s session
    // cannot reach the seed's 0.45; tests/error_model.rs holds a 45 s one to that).
    for p in s["training_set"]["chi2_p"].as_array().unwrap() {
        assert!(f(p) >= 0.01, "χ² p-values {}", s["training_set"]["chi2_p"]);
    }
    for name in ["histograms.png", "timeseries.png", "error_vs_distance.png", "training.png", "sweep.png"] {
        let img = opencv::imgcodecs::imread(out.join(name).to_str().unwrap(), opencv::imgcodecs::IMREAD_COLOR).unwrap();
        assert!(opencv::prelude::MatTraitConst::cols(&img) >= 800, "{name} is not a readable plot");
    }
}

/// The errors are the camera's true errors plus the reference's own: the reference poses in
/// errors.csv match the renderer's exact poses (truth.csv) to the motion capture's noise
/// (0.3 mm markers give ~0.1 mm and ~0.03° on the board; bounds 1 mm and 0.15°). The two
/// sources are independent, so each dimension's σ is √(σ_cam² + σ_ref²) of the σ measured
/// against the truth, within 10 %; where the camera's error dominates (σ_ref < σ_cam / 2:
/// depth, roll, pitch here) that is the camera's own σ within 10 %. Each row's error is its
/// camera pose minus its reference pose.
#[test]
fn errors_are_the_cameras_errors_against_the_truth() {
    let (s, out) = study(&study_file("errors", &[], ""), "errors");
    let (head, rows) = csv(&out.join("errors.csv"));
    let cols = |p: &str| ["tx_m", "ty_m", "tz_m", "roll_deg", "pitch_deg", "yaw_deg"].map(|c| format!("{p}_{c}"));
    let mut want = vec!["source".to_string(), "t_video_s".into()];
    want.extend(cols("cam"));
    want.extend(cols("ref"));
    want.extend(
        ["err_x_m", "err_y_m", "err_z_m", "err_roll_deg", "err_pitch_deg", "err_yaw_deg", "distance_m"]
            .map(String::from),
    );
    want.extend(cols("pose_sigma"));
    want.extend(cols("ref_sigma"));
    want.push("role".into());
    assert_eq!(head, want);
    let (thead, truth_rows) = csv(&session().join("truth.csv"));
    let col = |h: &[String], n: &str| h.iter().position(|c| c == n).unwrap_or_else(|| panic!("no column {n}"));
    let num = |r: &[String], i: usize| r[i].parse::<f64>().unwrap();
    let (mut true_err, mut ref_err): (Vec<[f64; 6]>, Vec<[f64; 6]>) = (Vec::new(), Vec::new());
    for r in &rows {
        let truth = truth_rows
            .iter()
            .find(|t| t[col(&thead, "source")] == r[0])
            .unwrap_or_else(|| panic!("frame {} not in truth.csv", r[0]));
        let tr = |n: &str| num(truth, col(&thead, n));
        let true_t = Vector3::new(tr("tx_m"), tr("ty_m"), tr("tz_m"));
        let true_r = rot(&serde_json::json!([tr("roll_deg"), tr("pitch_deg"), tr("yaw_deg")]));
        let get = |n: &str| num(r, col(&head, n));
        let ref_t = Vector3::new(get("ref_tx_m"), get("ref_ty_m"), get("ref_tz_m"));
        let ref_r = rot(&serde_json::json!([get("ref_roll_deg"), get("ref_pitch_deg"), get("ref_yaw_deg")]));
        assert!(
            (ref_t - true_t).norm() < 0.001 && ref_r.angle_to(&true_r).to_degrees() < 0.15,
            "frame {}: reference {:.2} mm, {:.3}° from the truth",
            r[0],
            (ref_t - true_t).norm() * 1e3,
            ref_r.angle_to(&true_r).to_degrees()
        );
        for (k, c) in ["tx_m", "ty_m", "tz_m"].iter().enumerate() {
            assert!(
                (get(&format!("cam_{c}")) - get(&format!("ref_{c}")) - get(["err_x_m", "err_y_m", "err_z_m"][k])).abs()
                    < 1e-6
            );
        }
        let cam_r = rot(&serde_json::json!([get("cam_roll_deg"), get("cam_pitch_deg"), get("cam_yaw_deg")]));
        let e = (true_r.inverse() * cam_r).euler_angles();
        let cam_t = Vector3::new(get("cam_tx_m"), get("cam_ty_m"), get("cam_tz_m"));
        let d = cam_t - true_t;
        true_err.push([d.x, d.y, d.z, e.0.to_degrees(), e.1.to_degrees(), e.2.to_degrees()]);
        let (e, d) = ((true_r.inverse() * ref_r).euler_angles(), ref_t - true_t);
        ref_err.push([d.x, d.y, d.z, e.0.to_degrees(), e.1.to_degrees(), e.2.to_degrees()]);
    }
    let sd = |v: &[[f64; 6]], d: usize| {
        let n = v.len() as f64;
        let m = v.iter().map(|e| e[d]).sum::<f64>() / n;
        (v.iter().map(|e| (e[d] - m).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
    };
    // The reference's own σ as the study estimates it from the marker fits (RMS of the
    // per-frame ref_sigma columns) against its σ measured against the truth: within 25 %
    // (the fits see the markers' noise; the truth also sees the interpolation to frame times).
    for (d, c) in cols("ref_sigma").iter().enumerate() {
        let i = col(&head, c);
        let rms = (rows.iter().map(|r| num(r, i).powi(2)).sum::<f64>() / rows.len() as f64).sqrt();
        let measured = sd(&ref_err, d);
        assert!(
            (rms / measured - 1.0).abs() < 0.25,
            "dimension {d}: the study's reference σ {rms} against {measured} measured against the truth"
        );
    }
    for d in 0..6 {
        let (cam, reference, got) = (sd(&true_err, d), sd(&ref_err, d), f(&s["error_std"][d]));
        let both = cam.hypot(reference);
        assert!((got / both - 1.0).abs() < 0.1, "dimension {d}: study σ {got} against √(σ_cam² + σ_ref²) = {both}");
        if reference < cam / 2.0 {
            assert!((got / cam - 1.0).abs() < 0.1, "dimension {d}: study σ {got} against the camera's true σ {cam}");
        }
    }
    assert_eq!(s["error_covariance"].as_array().unwrap().len(), 6);
}

/// The error model file loads as the error-model stage will load it, with the seed's network
/// sizes when asked for them (`preset = "seed"`), predicts finite values across its training
/// range, records the board and camera it was measured with, and study.json reports the
/// networks' MSE raw and normalised beside the seed's.
#[test]
fn the_error_model_is_written_for_the_error_model_stage() {
    let (s, out) = study(&study_file("model", &[], "[networks]\npreset = \"seed\"\n"), "model");
    let model = posewatch_stages::study::error_model::ErrorModel::load(&out.join("error_model.json")).unwrap();
    assert_eq!(model.position.network.centres.len(), 85);
    assert_eq!(model.orientation.network.centres.len(), 60);
    let r = &model.training_range;
    let mid = nalgebra::DMatrix::from_fn(6, 1, |i, _| (r.min[i] + r.max[i]) / 2.0);
    let y = model.position.network.predict(&mid).unwrap();
    assert!(y.iter().all(|v| v.is_finite()));
    for net in ["position", "orientation"] {
        let n = &s["networks"][net];
        assert!(f(&n["train_mse"]) > 0.0 && f(&n["validation_mse"]) > 0.0, "{n}");
        assert!(f(&n["train_mse_normalised"]) > 0.0 && f(&n["seed_mse_normalised"]["validation"]) > 0.0, "{n}");
        assert_eq!(n["sweep"].as_array().unwrap().len(), 8 * (7 + 1)); // seven sizes and zero neurons, per spread
    }
    let m = &model.measured_with;
    assert_eq!((m.board_cols, m.board_rows, m.square_m, m.image_width, m.image_height), (4, 5, 0.1, 640, 480));
    assert!((m.fx / f(&truth()["fx_px"]) - 1.0).abs() < 0.005, "the refined camera's fx {}", m.fx);
    assert!(model.scale.iter().all(|s| *s > 0.0));
    for key in ["model", "pose_covariance", "constant"] {
        assert_eq!(s["model"]["test"][key]["coverage_2sigma"].as_array().unwrap().len(), 6, "{key}");
    }
    // Another version's file is refused by name.
    let text =
        std::fs::read_to_string(out.join("error_model.json")).unwrap().replacen("\"version\": 4", "\"version\": 99", 1);
    std::fs::write(out.join("v99.json"), text).unwrap();
    let e = posewatch_stages::study::error_model::ErrorModel::load(&out.join("v99.json")).unwrap_err();
    assert!(e.contains("v99.json") && e.contains("version"), "{e}");
}

/// The seed's way: tilt-peak synchronisation to within a frame period, and the video
/// instead of the frames with the seed's block-average resampling. The refinement still
/// lands on the targets.
#[test]
fn tilt_sync_video_input_and_block_averages() {
    let config =
        study_file("tilt", &[("frames = \"frames/*.png\"", "video = \"video.avi\"")], "[sync]\nmethod = \"tilt\"\n");
    let text = std::fs::read_to_string(&config).unwrap().replace("vicon = ", "resample = \"average\"\nvicon = ");
    std::fs::write(&config, text).unwrap();
    let (s, _) = study(&config, "tilt");
    let truth_offset = f(&truth()["time_offset_s"]);
    assert!((f(&s["sync"]["offset_s"]) - truth_offset).abs() < 1.0 / 30.0, "tilt sync {}", s["sync"]);
    assert!((f(&s["time_offset_s"]) - truth_offset).abs() < 0.005);
    assert!((f(&s["fx_px"]) / f(&truth()["fx_px"]) - 1.0).abs() < 0.005);
}

/// The study's refusal of `config`, from the library itself: a refusal of its input, never a
/// failure while it ran.
fn failing(config: &Path) -> String {
    match posewatch_stages::study::pipeline::run(config, true) {
        Err(StudyError::Input(m)) => m,
        Err(e) => panic!("expected a refusal of the input, got a failure: {e}"),
        Ok(_) => panic!("expected a refusal of {}", config.display()),
    }
}

/// The command line's refusal of `config`: exit 2, what was wrong on stderr, nothing written.
fn failing_cli(config: &Path) -> String {
    let out = session().join("failing");
    let r = run(&["study", "accuracy", config.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert_eq!(r.status.code(), Some(2), "expected a refusal: {}", text(&r.stderr));
    assert!(!out.exists(), "a refused study wrote its folder");
    text(&r.stderr)
}

#[test]
fn bad_input_is_named() {
    // A marker that is not in the export.
    let e = failing(&study_file("nomarker", &[("\"Board:B4\"", "\"Board:B9\"")], ""));
    assert!(e.contains("vicon.csv:3") && e.contains("Board:B9"), "{e}");
    // A CSV whose axis row is not Nexus's.
    let dir = session();
    let csv = std::fs::read_to_string(dir.join("vicon.csv")).unwrap();
    std::fs::write(dir.join("bad_header.csv"), csv.replacen("Frame,Sub Frame", "Time,Sub Frame", 1)).unwrap();
    let e = failing(&study_file("badheader", &[("vicon = \"vicon.csv\"", "vicon = \"bad_header.csv\"")], ""));
    assert!(e.contains("bad_header.csv:4") && e.contains("Frame,Sub Frame"), "{e}");
    // A marker lost for 0.2 s in the middle: too long to fill, named with its line.
    let mut lines: Vec<String> = csv.lines().map(String::from).collect();
    for line in lines.iter_mut().skip(3000).take(60) {
        let mut cells: Vec<&str> = line.split(',').collect();
        for c in cells.iter_mut().skip(5).take(3) {
            *c = "";
        }
        *line = cells.join(",");
    }
    std::fs::write(dir.join("long_gap.csv"), lines.join("\n")).unwrap();
    let e = failing(&study_file("longgap", &[("vicon = \"vicon.csv\"", "vicon = \"long_gap.csv\"")], ""));
    assert!(e.contains("long_gap.csv:3001") && e.contains("Board:B2") && e.contains("too long to fill"), "{e}");
    // Allowed to stay open, the board's other three markers carry those frames.
    let (s, _) = study(
        &study_file(
            "longgap_skip",
            &[("vicon = \"vicon.csv\"", "vicon = \"long_gap.csv\"")],
            "[mocap]\nlong_gaps = \"skip\"\n",
        ),
        "longgap_skip",
    );
    assert_eq!(s["mocap"]["open_gaps"], 1);
    // A session that cannot give a uniform training set at the p asked for, in any box of its
    // poses: refused, the dimension named, with the sizes tried down to min_samples.
    let e = failing(&study_file("notuniform", &[], "min_p = 0.99999\n"));
    assert!(
        e.contains("no uniform training set in any box")
            && e.contains("with 100 samples")
            && e.contains("cam_")
            && e.contains("below min_p"),
        "{e}"
    );
    // min_p must be a p-value.
    for bad in ["0", "1.5", "-0.2"] {
        let e = failing(&study_file(&format!("min_p_{bad}"), &[], &format!("min_p = {bad}\n")));
        assert!(e.contains(&format!("training.min_p = {bad}")) && e.contains("between 0 and 1"), "{e}");
    }
    // The command line says the same, with exit 2, and writes nothing.
    let e = failing_cli(&study_file("min_p_cli", &[], "min_p = 1.5\n"));
    assert!(e.contains("training.min_p = 1.5") && e.contains("between 0 and 1"), "{e}");
    // Frame times that go backwards, named with their line.
    let (_, rows) = common::csv(&dir.join("truth.csv"));
    let mut times = String::from("source,t_unix_s\n");
    for (i, r) in rows.iter().enumerate() {
        let t = if i == 10 { 0.2 } else { i as f64 / 30.0 };
        times += &format!("{:06}.png,{t}\n", r[0].parse::<usize>().unwrap());
    }
    std::fs::write(dir.join("backwards.csv"), times).unwrap();
    let e = failing(&study_file("backwards", &[("fps = ", "frame_times = \"backwards.csv\"\nfps = ")], ""));
    assert!(e.contains("backwards.csv:12") && e.contains("must increase"), "{e}");
    // A mistyped key in the study file, with its line.
    let e = failing(&study_file("typo", &[("fps = ", "fsp = ")], ""));
    assert!(e.contains("typo.toml") && e.contains("fsp") && e.contains("line"), "{e}");
}

/// `smooth_s` in a study: the error model is built for the smoothed track. Its camera
/// poses must be nearer the renderer's truth than the per-frame ones (RMS of the origin's
/// error over the same frames), and there must be as many of them.
#[test]
fn a_study_of_the_smoothed_track() {
    let (_, raw) = study(&study_file("raw-track", &[], ""), "raw-track");
    let (_, smoothed) =
        study(&study_file("smoothed-track", &[("fps = ", "smooth_s = 0.2\nfps = ")], ""), "smoothed-track");
    let (thead, truth_rows) = csv(&session().join("truth.csv"));
    let col = |h: &[String], n: &str| h.iter().position(|c| c == n).unwrap_or_else(|| panic!("no column {n}"));
    let truth: std::collections::HashMap<String, Vector3<f64>> = truth_rows
        .iter()
        .map(|t| {
            (
                t[col(&thead, "source")].clone(),
                Vector3::new(
                    t[col(&thead, "tx_m")].parse().unwrap(),
                    t[col(&thead, "ty_m")].parse().unwrap(),
                    t[col(&thead, "tz_m")].parse().unwrap(),
                ),
            )
        })
        .collect();
    let rms = |dir: &Path| {
        let (head, rows) = csv(&dir.join("errors.csv"));
        let get = |r: &[String], n: &str| r[col(&head, n)].parse::<f64>().unwrap();
        let sum: f64 = rows
            .iter()
            .map(|r| {
                (Vector3::new(get(r, "cam_tx_m"), get(r, "cam_ty_m"), get(r, "cam_tz_m")) - truth[&r[0]]).norm_squared()
            })
            .sum();
        ((sum / rows.len() as f64).sqrt(), rows.len())
    };
    let ((r, n_raw), (s, n_smoothed)) = (rms(&raw), rms(&smoothed));
    assert_eq!(n_raw, n_smoothed, "the same frames");
    assert!(s < r, "camera origin RMS error: per frame {:.3} mm, smoothed {:.3} mm", r * 1e3, s * 1e3);
}
