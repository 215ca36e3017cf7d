//! The error model judged as a user would judge it: trained by `posewatch study accuracy` on
//! a generated 45 s session, then applied by `posewatch bands` to the poses of a second,
//! independent session of the same camera and board (another seed, another path), whose
//! exact truth the renderer knows.
//!
//! The targets, on the independent session's in-range poses: the true error inside
//! ±2σ for 90–99 % of them in every dimension (up to 100 % where the camera errs less than its
//! reference, which then cannot calibrate it) and 92–98.5 % on average over the six, and the
//! mean σ at most 2× the true RMS error in each dimension (a band that holds because it is
//! wide would fail this). And on the 45 s session itself: a training set with χ² p ≥ 0.45 in
//! all six dimensions and at least 100 samples.
//!
//! The same for a hand-held session (`--trajectory handheld`, another seed: three sines a
//! dimension at a pace that lingers and rushes), which is not uniform: its training set
//! cannot reach p 0.45 over its whole range, so the study trains in the largest box where it
//! can, and poses outside it get an extrapolated band. On an independent hand-held session
//! at least 90 % of poses get a band, and the targets above hold for the in-range and the
//! extrapolated poses, each counted apart.
//!
//! The truth's error is computed here by another road than the study's: nalgebra's own Euler
//! angles of R_true⁻¹·R_cam, from the rvec columns of the two CSV files.

mod common;

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use nalgebra::{Rotation3, Vector3};
use serde_json::Value;

use common::*;

/// A session of the README's camera and board; `look` "clean" writes lossless video, any
/// other look (`field`) MJPEG, as its camera would send it.
fn synth(dir: &Path, trajectory: &str, look: &str, seconds: &str, seed: &str, mocap: bool) {
    let camera = repo("configs/camera_640x480.yml");
    let format = if look == "clean" { "video" } else { "mjpeg" };
    let mut args = vec![
        "synth",
        "--camera",
        camera.to_str().unwrap(),
        "--board",
        "4x5",
        "--square",
        "0.1",
        "--trajectory",
        trajectory,
        "--look",
        look,
        "--near",
        "1.3",
        "--far",
        "2.3",
        "--seconds",
        seconds,
        "--seed",
        seed,
        "--format",
        format,
        "--out",
        dir.to_str().unwrap(),
    ];
    if mocap {
        args.push("--mocap");
    }
    let out = run(&args);
    assert!(out.status.success(), "{}", text(&out.stderr));
}

/// A study of a 45 s session of `trajectory` (seed `seed`) and an independent 20 s session
/// of it (seed `other_seed`) beside it, the second posed through the study's refined camera
/// and banded by its model.
fn pair(trajectory: &str, look: &str, seed: &str, other_seed: &str) -> (PathBuf, PathBuf) {
    let root = shared_dir();
    let (study, other) =
        (root.join(format!("{trajectory}-{look}-study")), root.join(format!("{trajectory}-{look}-independent")));
    std::thread::scope(|s| {
        s.spawn(|| synth(&study, trajectory, look, "45", seed, true));
        s.spawn(|| synth(&other, trajectory, look, "20", other_seed, false));
    });
    let out = run(&[
        "study",
        "accuracy",
        study.join("study.toml").to_str().unwrap(),
        "--out",
        study.join("study").to_str().unwrap(),
        "--quiet",
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let camera = study.join("study/camera_refined.yml");
    let poses = other.join("poses.csv");
    let out = run(&[
        "pose",
        "--camera",
        camera.to_str().unwrap(),
        "--board",
        "4x5",
        "--square",
        "0.1",
        "--out",
        poses.to_str().unwrap(),
        other.join("video.avi").to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let bands = other.join("bands.csv");
    let out = run(&[
        "bands",
        "--model",
        study.join("study/error_model.json").to_str().unwrap(),
        "--poses",
        poses.to_str().unwrap(),
        "--camera",
        camera.to_str().unwrap(),
        "--board",
        "4x5",
        "--square",
        "0.1",
        "--out",
        bands.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    (study, other)
}

/// The study trajectory's sessions: uniform by design.
fn sessions() -> &'static (PathBuf, PathBuf) {
    static DIRS: OnceLock<(PathBuf, PathBuf)> = OnceLock::new();
    DIRS.get_or_init(|| pair("study", "clean", "1", "5"))
}

/// Hand-held sessions: not uniform.
fn hand_held() -> &'static (PathBuf, PathBuf) {
    static DIRS: OnceLock<(PathBuf, PathBuf)> = OnceLock::new();
    DIRS.get_or_init(|| pair("handheld", "clean", "12", "112"))
}

/// Hand-held sessions through the field look: an 8 ms exposure, a 25 ms rolling-shutter
/// readout, gain, a soft lens and MJPEG at quality 75.
fn field() -> &'static (PathBuf, PathBuf) {
    static DIRS: OnceLock<(PathBuf, PathBuf)> = OnceLock::new();
    DIRS.get_or_init(|| pair("handheld", "field", "2", "102"))
}

fn json(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn the_training_set_of_a_45_s_session_is_uniform() {
    let s = json(&sessions().0.join("study/study.json"));
    let t = &s["training_set"];
    assert!(t["samples"].as_u64().unwrap() >= 100, "{t}");
    for p in t["chi2_p"].as_array().unwrap() {
        assert!(p.as_f64().unwrap() >= 0.45, "{t}");
    }
    // The reference's own noise is estimated from the marker fits (the renderer put 0.3 mm
    // on every marker coordinate) and reported with and without.
    let sigma_m = s["camera_sigma"]["marker_sigma_m"].as_f64().unwrap();
    assert!((sigma_m / 0.0003 - 1.0).abs() < 0.05, "marker σ {sigma_m}");
    for d in 0..6 {
        let (with, without) = (
            s["camera_sigma"]["with_reference_noise"][d].as_f64().unwrap(),
            s["camera_sigma"]["without"][d].as_f64().unwrap(),
        );
        assert!(
            without <= with && without > 0.0,
            "dimension {d}: {with} with the reference's noise, {without} without"
        );
    }
}

/// How the bands of an independent session (`pair`'s second folder) did against its truth: per domain
/// (in range, then extrapolated), the poses, the share inside ±2σ per dimension, and the
/// mean σ over the true RMS error per dimension; the poses of the session in all; and the
/// share inside ±2σ per third of the board's image speed (bands.csv's speed_px_s), in range
/// and extrapolated together, with the speeds between the thirds.
struct Held {
    poses: [usize; 2],
    share: [[f64; 6]; 2],
    ratio: [[f64; 6]; 2],
    all: usize,
    thirds: [[f64; 6]; 3],
    edges_px_s: [f64; 2],
}

/// Each pose's error against the renderer's truth, by the poses.csv's row: translation
/// t_cam − t_true (m), rotation nalgebra's Euler angles of R_true⁻¹·R_cam (deg).
fn true_errors(poses: &Path, truth: &Path) -> Vec<[f64; 6]> {
    let (ph, prow) = csv(poses);
    let (th, trow) = csv(truth);
    let col = |h: &[String], n: &str| h.iter().position(|c| c == n).unwrap_or_else(|| panic!("no column {n}"));
    let truth: std::collections::HashMap<&str, &Vec<String>> =
        trow.iter().map(|r| (r[col(&th, "source")].as_str(), r)).collect();
    let num = |r: &[String], h: &[String], n: &str| r[col(h, n)].parse::<f64>().unwrap();
    let rotation = |r: &[String], h: &[String]| {
        Rotation3::new(Vector3::new(num(r, h, "rvec_x"), num(r, h, "rvec_y"), num(r, h, "rvec_z")))
    };
    prow.iter()
        .map(|p| {
            let t = truth[p[col(&ph, "source")].as_str()];
            let (er, ep, ey) = (rotation(t, &th).inverse() * rotation(p, &ph)).euler_angles();
            let d = |c: &str| num(p, &ph, c) - num(t, &th, c);
            [d("tx_m"), d("ty_m"), d("tz_m"), er.to_degrees(), ep.to_degrees(), ey.to_degrees()]
        })
        .collect()
}

fn held(other: &Path) -> Held {
    let (ph, prow) = csv(&other.join("poses.csv"));
    let (bh, brow) = csv(&other.join("bands.csv"));
    assert_eq!(bh.join(","), "frame,source,sigma_tx_m,sigma_ty_m,sigma_tz_m,sigma_roll_deg,sigma_pitch_deg,sigma_yaw_deg,in_range,extrapolated,speed_px_s");
    let col = |h: &[String], n: &str| h.iter().position(|c| c == n).unwrap_or_else(|| panic!("no column {n}"));
    let errors = true_errors(&other.join("poses.csv"), &other.join("truth.csv"));
    let (mut inside, mut sum_sigma, mut sum_e2, mut n) = ([[0usize; 6]; 2], [[0.0; 6]; 2], [[0.0; 6]; 2], [0usize; 2]);
    let mut moving: Vec<(f64, [bool; 6])> = Vec::new();
    for ((p, b), e) in prow.iter().zip(&brow).zip(&errors) {
        assert_eq!(p[col(&ph, "source")], b[col(&bh, "source")]);
        let domain = match (b[col(&bh, "in_range")].as_str(), b[col(&bh, "extrapolated")].as_str()) {
            ("1", "0") => 0,
            ("0", "1") => 1,
            other => panic!("a pose neither in range nor extrapolated: {other:?}"),
        };
        let mut within = [false; 6];
        for (k, c) in ["sigma_tx_m", "sigma_ty_m", "sigma_tz_m", "sigma_roll_deg", "sigma_pitch_deg", "sigma_yaw_deg"]
            .iter()
            .enumerate()
        {
            let s: f64 = b[col(&bh, c)].parse().unwrap();
            assert!(s > 0.0, "σ must be positive: {s}");
            within[k] = e[k].abs() <= 2.0 * s;
            inside[domain][k] += within[k] as usize;
            sum_sigma[domain][k] += s;
            sum_e2[domain][k] += e[k] * e[k];
        }
        n[domain] += 1;
        if let Ok(v) = b[col(&bh, "speed_px_s")].parse::<f64>() {
            moving.push((v, within));
        }
    }
    let share = std::array::from_fn(|m| std::array::from_fn(|k| inside[m][k] as f64 / n[m].max(1) as f64));
    let ratio = std::array::from_fn(|m| {
        std::array::from_fn(|k| (sum_sigma[m][k] / n[m].max(1) as f64) / (sum_e2[m][k] / n[m].max(1) as f64).sqrt())
    });
    moving.sort_by(|a, b| a.0.total_cmp(&b.0));
    let third = |k: usize| &moving[k * moving.len() / 3..(k + 1) * moving.len() / 3];
    let thirds = std::array::from_fn(|k| {
        std::array::from_fn(|d| third(k).iter().filter(|m| m.1[d]).count() as f64 / third(k).len().max(1) as f64)
    });
    let edges_px_s = [1, 2].map(|k| moving.get(k * moving.len() / 3).map_or(0.0, |m| m.0));
    Held { poses: n, share, ratio, all: prow.len(), thirds, edges_px_s }
}

/// Where the camera errs less than its reference (since the fitted corner model, the
/// camera's lateral error at 1.3–2.3 m is 0.04 mm against the motion capture's 0.1 mm), the
/// study cannot see the camera's error, and the band falls back to the pose's own σ: it may
/// then hold more than 99 %, and only the width check judges it.
fn unseen(study: &Path) -> [bool; 6] {
    let json: Value = serde_json::from_str(&std::fs::read_to_string(study.join("study/study.json")).unwrap()).unwrap();
    std::array::from_fn(|d| {
        json["camera_sigma"]["without"][d].as_f64().unwrap() < json["camera_sigma"]["reference"][d].as_f64().unwrap()
    })
}

/// The targets for one domain's poses: 90–99 % inside ±2σ per dimension (100 % where
/// unseen), and the mean σ at most 2× the true RMS error (a band that holds because it is
/// wide fails this).
fn holds(what: &str, share: &[f64; 6], ratio: &[f64; 6], unseen: &[bool; 6]) {
    for d in 0..6 {
        let most = if unseen[d] { 1.0 } else { 0.99 };
        assert!((0.90..=most).contains(&share[d]), "{what}: dimension {d}: {} inside ±2σ", share[d]);
        assert!(ratio[d] <= 2.0, "{what}: dimension {d}: mean σ is {:.2}× the true RMS error", ratio[d]);
    }
}

#[test]
fn the_bands_hold_on_an_independent_session() {
    let (study, other) = sessions();
    let h = held(other);
    let n = h.poses[0];
    assert!(n >= 300, "{n} in-range poses of {}", h.all);
    let share = h.share[0];
    let mean = share.iter().sum::<f64>() / 6.0;
    eprintln!("independent session: {n} in-range poses; inside ±2σ {share:?}, mean {mean:.3}");
    let unseen = unseen(study);
    holds("in range", &share, &h.ratio[0], &unseen);
    let most = if unseen.iter().any(|u| *u) { 0.99 } else { 0.985 };
    assert!((0.92..=most).contains(&mean), "mean coverage {mean}");
}

/// The hand-held session gives a model where the whole range cannot: study.json says what
/// was cut and how many poses that leaves outside, which errors.csv bears out; the strict
/// study of the same session refuses, as before boxes.
#[test]
fn a_hand_held_session_is_trained_in_the_largest_box_that_holds_a_uniform_set() {
    let (study, _) = hand_held();
    let s = json(&study.join("study/study.json"));
    let t = &s["training_set"];
    assert!(
        t["chi2_p"].as_array().unwrap().iter().all(|p| p.as_f64().unwrap() >= 0.45)
            && t["samples"].as_u64().unwrap() >= 100,
        "{t}"
    );
    let cut = t["box"]["cut"].as_array().unwrap();
    assert!(!cut.is_empty(), "the hand-held session needed no cut: {t}");
    let (lo, hi) = (&t["box"]["min"], &t["box"]["max"]);
    let (head, rows) = csv(&study.join("study/errors.csv"));
    let cols: Vec<usize> = ["cam_tx_m", "cam_ty_m", "cam_tz_m", "cam_roll_deg", "cam_pitch_deg", "cam_yaw_deg"]
        .iter()
        .map(|c| head.iter().position(|h| h == c).unwrap())
        .collect();
    let outside = rows
        .iter()
        .filter(|r| {
            (0..6).any(|d| {
                let v: f64 = r[cols[d]].parse().unwrap();
                v < lo[d].as_f64().unwrap() - 1e-6 || v > hi[d].as_f64().unwrap() + 1e-6
            })
        })
        .count();
    assert_eq!(t["box"]["poses_outside"].as_u64().unwrap() as usize, outside, "{t}");
    assert!(outside > 0 && outside < rows.len() / 2, "{outside} of {} outside the box", rows.len());
    // Every role covers most of the session's bins: the stratified blocks.
    let r = &s["roles"];
    for role in ["train", "validation", "test"] {
        let reached: u64 = r[role]["bins_reached"].as_array().unwrap().iter().map(|v| v.as_u64().unwrap()).sum();
        let occupied: u64 = r["bins_occupied"].as_array().unwrap().iter().map(|v| v.as_u64().unwrap()).sum();
        assert!(reached as f64 >= 0.85 * occupied as f64, "{role} reaches {reached} of {occupied} bins: {r}");
    }
    // The strict study refuses the same session, as studies did before boxes.
    let strict = study.join("strict.toml");
    std::fs::write(
        &strict,
        std::fs::read_to_string(study.join("study.toml")).unwrap() + "\n[training]\nstrict = true\n",
    )
    .unwrap();
    let out = run(&[
        "study",
        "accuracy",
        strict.to_str().unwrap(),
        "--out",
        study.join("strict").to_str().unwrap(),
        "--quiet",
    ]);
    assert_eq!(out.status.code(), Some(2), "{}", text(&out.stderr));
    let e = text(&out.stderr);
    assert!(e.contains("no uniform training set over the session's whole range") && e.contains("strict"), "{e}");
    assert!(!study.join("strict").exists(), "a refused study wrote its folder");
}

/// On an independent hand-held session, at least 90 % of poses get a band (here all do:
/// in range or extrapolated), and both kinds hold their share, counted apart.
#[test]
fn the_bands_hold_in_range_and_beyond_on_an_independent_hand_held_session() {
    let (study, other) = hand_held();
    let h = held(other);
    eprintln!(
        "hand-held: {} in range, {} extrapolated of {}; inside ±2σ {:?} and {:?}",
        h.poses[0], h.poses[1], h.all, h.share[0], h.share[1]
    );
    assert!(h.poses[0] + h.poses[1] >= h.all * 9 / 10, "{:?} of {} poses have a band", h.poses, h.all);
    assert!(h.poses[1] >= 30, "too few extrapolated poses to judge: {:?}", h.poses);
    let unseen = unseen(study);
    holds("in range", &h.share[0], &h.ratio[0], &unseen);
    holds("extrapolated", &h.share[1], &h.ratio[1], &unseen);
}

/// The whole study on the field look, against the renderer's truth: the focal length within
/// 0.5 %; the camera's σ the study reports within 0.75–1.33× of its true error (the study's
/// poses then are the pose command's: a corner lattice followed from one frame, predicted
/// still, gave the last frame's corners on a smeared board and made it 1.7× in x); a motion
/// factor found; and on an independent field session ±2σ holds at least 90 % of the true
/// errors in every dimension and every third of the board's image speed. The pose-only
/// model of the same study, judged by the study on its own test blocks, is reported beside it.
#[test]
fn the_field_look_study_knows_its_camera_and_its_bands_hold_at_every_speed() {
    let (study, other) = field();
    let s = json(&study.join("study/study.json"));
    let truth = json(&study.join("mocap_truth.json"));
    let fx = s["fx_px"].as_f64().unwrap() / truth["fx_px"].as_f64().unwrap();
    assert!((fx - 1.0).abs() < 0.005, "fx {:.3} % off", 100.0 * (fx - 1.0));
    let poses = study.join("poses.csv");
    let camera = study.join("study/camera_refined.yml");
    let out = run(&[
        "pose",
        "--camera",
        camera.to_str().unwrap(),
        "--board",
        "4x5",
        "--square",
        "0.1",
        "--out",
        poses.to_str().unwrap(),
        study.join("video.avi").to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let errors = true_errors(&poses, &study.join("truth.csv"));
    for d in 0..6 {
        let n = errors.len() as f64;
        let mean = errors.iter().map(|e| e[d]).sum::<f64>() / n;
        let truth = (errors.iter().map(|e| (e[d] - mean).powi(2)).sum::<f64>() / n).sqrt();
        let said = s["camera_sigma"]["without"][d].as_f64().unwrap();
        assert!(
            (0.75..=1.33).contains(&(said / truth)),
            "dimension {d}: the study's camera σ {said} against the true {truth}"
        );
    }
    let motion = &s["model"]["motion"];
    assert!(
        motion["knee_px_s"].as_array().unwrap().iter().any(|k| k.is_f64()),
        "no motion factor on a field session: {motion}"
    );
    let h = held(other);
    eprintln!(
        "field: thirds split at {:?} px/s; inside ±2σ {:?}; the study's test blocks per third, pose only: {}",
        h.edges_px_s, h.thirds, motion["test_terciles"]["pose_only"]
    );
    for (k, third) in h.thirds.iter().enumerate() {
        for (d, share) in third.iter().enumerate() {
            assert!(*share >= 0.9, "third {k} of the speed, dimension {d}: {share} inside ±2σ");
        }
    }
}

/// A field session solved as a rolling shutter (its camera file with `readout_ms`), whose
/// training blocks leave one dimension too lumpy for any stretch once the others are cut in
/// the order x, y, z, roll, pitch, yaw (seed 9: refused "in any box" before the box search
/// tried every order): the study trains, in a box that cuts something, and says so.
#[test]
fn a_lumpy_rolling_shutter_session_still_gets_a_box() {
    let dir = shared_dir().join("rolling-lumpy");
    synth(&dir, "handheld", "field", "45", "9", true);
    let camera = std::fs::read_to_string(dir.join("camera_study.yml")).unwrap();
    std::fs::write(dir.join("camera_study.yml"), camera + "readout_ms: 25.\n").unwrap();
    let out = run(&[
        "study",
        "accuracy",
        dir.join("study.toml").to_str().unwrap(),
        "--out",
        dir.join("study").to_str().unwrap(),
        "--quiet",
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let s = json(&dir.join("study/study.json"));
    let b = &s["training_set"]["box"];
    assert!(!b["cut"].as_array().unwrap().is_empty() && b["poses_outside"].as_u64().unwrap() > 0, "{b}");
}

/// A session of 30 frames is refused, saying why, and nothing is written.
#[test]
fn a_session_too_short_for_a_model_is_refused() {
    let dir = shared_dir().join("short");
    synth(&dir, "handheld", "clean", "1", "3", true);
    let out = run(&[
        "study",
        "accuracy",
        dir.join("study.toml").to_str().unwrap(),
        "--out",
        dir.join("study").to_str().unwrap(),
        "--quiet",
    ]);
    assert_eq!(out.status.code(), Some(2), "{}", text(&out.stderr));
    let e = text(&out.stderr);
    assert!(e.contains("study.toml") && e.contains("too few") && e.contains("30"), "{e}");
    assert!(!dir.join("study").exists(), "a refused study wrote its folder");
}

/// A study whose camera file is of another image size than its video is refused before any
/// pose is solved, naming the camera file and both sizes, and nothing is written.
#[test]
fn a_study_through_a_camera_file_of_another_size_is_refused() {
    let dir = shared_dir().join("other-size");
    synth(&dir, "handheld", "clean", "1", "3", true);
    std::fs::copy(repo("configs/camera_1280x720.yml"), dir.join("camera_study.yml")).unwrap();
    let out = run(&[
        "study",
        "accuracy",
        dir.join("study.toml").to_str().unwrap(),
        "--out",
        dir.join("study").to_str().unwrap(),
        "--quiet",
    ]);
    assert_eq!(out.status.code(), Some(2), "{}", text(&out.stderr));
    let e = text(&out.stderr);
    assert!(e.contains("is 640×480 pixels") && e.contains("camera_study.yml is calibrated at 1280×720"), "{e}");
    assert!(!dir.join("study").exists(), "a refused study wrote its folder");
}

/// The model applied to poses of another board (0.05 m squares where it was measured with
/// 0.1 m) is refused by `posewatch bands` with exit 2, naming the model and what differs, and
/// no bands.csv is written; `--allow-other-board` writes it and says so.
#[test]
fn another_board_is_refused_and_nothing_is_written() {
    let (study, other) = sessions();
    let (_, rows) = csv(&study.join("truth.csv"));
    assert!(!rows.is_empty());
    // A poses.csv of two rows in the recorder's own format, from the study session's truth.
    let poses = other.join("two_poses.csv");
    let mut body = String::from("frame,source,t_capture_s,tx_m,ty_m,tz_m,rvec_x,rvec_y,rvec_z,roll_deg,pitch_deg,yaw_deg,reproj_rms_px,n_corners,latency_ms,sigma_tx_m,sigma_ty_m,sigma_tz_m,sigma_roll_deg,sigma_pitch_deg,sigma_yaw_deg\n");
    for r in &rows[100..102] {
        body += &format!("{},0.1,0.0002,0.0002,0.002,0.05,0.05,0.02\n", r[..12].join(",") + ",0.1,20");
    }
    std::fs::write(&poses, body).unwrap();
    let model = study.join("study/error_model.json");
    let camera = study.join("study/camera_refined.yml");
    let out = other.join("other_board.csv");
    let args = |extra: &[&'static str]| {
        let mut a = vec![
            "bands",
            "--model",
            model.to_str().unwrap(),
            "--poses",
            poses.to_str().unwrap(),
            "--camera",
            camera.to_str().unwrap(),
            "--board",
            "4x5",
            "--square",
            "0.05",
            "--out",
            out.to_str().unwrap(),
        ];
        a.extend_from_slice(extra);
        a.into_iter().map(String::from).collect::<Vec<_>>()
    };
    let refused = run(&args(&[]).iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(refused.status.code(), Some(2), "{}", text(&refused.stderr));
    let e = text(&refused.stderr);
    assert!(
        e.contains("error_model.json")
            && e.contains("0.1 m squares, not 4x5 of 0.05 m")
            && e.contains("--allow-other-board"),
        "{e}"
    );
    assert!(!out.exists() && !out.with_extension("csv.tmp").exists(), "a refused run wrote {}", out.display());
    let allowed = run(&args(&["--allow-other-board"]).iter().map(String::as_str).collect::<Vec<_>>());
    assert!(allowed.status.success(), "{}", text(&allowed.stderr));
    assert!(text(&allowed.stderr).contains("warning") && csv(&out).1.len() == 2);
}
