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
//! all six dimensions and at least 150 samples.
//!
//! The truth's error is computed here by another road than the study's: nalgebra's own Euler
//! angles of R_true⁻¹·R_cam, from the rvec columns of the two CSV files.

mod common;

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use nalgebra::{Rotation3, Vector3};
use serde_json::Value;

use common::*;

fn synth(dir: &Path, seconds: &str, seed: &str, mocap: bool) {
    let camera = repo("configs/camera_640x480.yml");
    let mut args = vec!["synth", "--camera", camera.to_str().unwrap(), "--board", "4x5", "--square", "0.1", "--trajectory", "study", "--near", "1.3", "--far", "2.3", "--seconds", seconds, "--seed", seed, "--format", "video", "--out", dir.to_str().unwrap()];
    if mocap {
        args.push("--mocap");
    }
    let out = run(&args);
    assert!(out.status.success(), "{}", text(&out.stderr));
}

/// The study of the 45 s session, and the independent 20 s session beside it.
fn sessions() -> &'static (PathBuf, PathBuf) {
    static DIRS: OnceLock<(PathBuf, PathBuf)> = OnceLock::new();
    DIRS.get_or_init(|| {
        let root = shared_dir();
        let (study, other) = (root.join("study45"), root.join("independent"));
        std::thread::scope(|s| {
            s.spawn(|| synth(&study, "45", "1", true));
            s.spawn(|| synth(&other, "20", "5", false));
        });
        let out = run(&["study", "accuracy", study.join("study.toml").to_str().unwrap(), "--out", study.join("study").to_str().unwrap(), "--quiet"]);
        assert!(out.status.success(), "{}", text(&out.stderr));
        (study, other)
    })
}

fn json(path: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn the_training_set_of_a_45_s_session_is_uniform() {
    let s = json(&sessions().0.join("study/study.json"));
    let t = &s["training_set"];
    assert!(t["samples"].as_u64().unwrap() >= 150, "{t}");
    for p in t["chi2_p"].as_array().unwrap() {
        assert!(p.as_f64().unwrap() >= 0.45, "{t}");
    }
    // The reference's own noise is estimated from the marker fits (the renderer put 0.3 mm
    // on every marker coordinate) and reported with and without.
    let sigma_m = s["camera_sigma"]["marker_sigma_m"].as_f64().unwrap();
    assert!((sigma_m / 0.0003 - 1.0).abs() < 0.05, "marker σ {sigma_m}");
    for d in 0..6 {
        let (with, without) = (s["camera_sigma"]["with_reference_noise"][d].as_f64().unwrap(), s["camera_sigma"]["without"][d].as_f64().unwrap());
        assert!(without <= with && without > 0.0, "dimension {d}: {with} with the reference's noise, {without} without");
    }
}

#[test]
fn the_bands_hold_on_an_independent_session() {
    let (study, other) = sessions();
    let camera = study.join("study/camera_refined.yml");
    let poses = other.join("poses.csv");
    let out = run(&["pose", "--camera", camera.to_str().unwrap(), "--board", "4x5", "--square", "0.1", "--out", poses.to_str().unwrap(), other.join("video.avi").to_str().unwrap()]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let bands = other.join("bands.csv");
    let out = run(&["bands", "--model", study.join("study/error_model.json").to_str().unwrap(), "--poses", poses.to_str().unwrap(), "--camera", camera.to_str().unwrap(), "--board", "4x5", "--square", "0.1", "--out", bands.to_str().unwrap()]);
    assert!(out.status.success(), "{}", text(&out.stderr));

    let (ph, prow) = csv(&poses);
    let (th, trow) = csv(&other.join("truth.csv"));
    let (bh, brow) = csv(&bands);
    assert_eq!(bh.join(","), "frame,source,sigma_tx_m,sigma_ty_m,sigma_tz_m,sigma_roll_deg,sigma_pitch_deg,sigma_yaw_deg,in_range");
    let col = |h: &[String], n: &str| h.iter().position(|c| c == n).unwrap_or_else(|| panic!("no column {n}"));
    let truth: std::collections::HashMap<&str, &Vec<String>> = trow.iter().map(|r| (r[col(&th, "source")].as_str(), r)).collect();
    let num = |r: &[String], h: &[String], n: &str| r[col(h, n)].parse::<f64>().unwrap();
    let rotation = |r: &[String], h: &[String]| Rotation3::new(Vector3::new(num(r, h, "rvec_x"), num(r, h, "rvec_y"), num(r, h, "rvec_z")));
    let (mut inside, mut sum_sigma, mut sum_e2, mut n) = ([0usize; 6], [0.0; 6], [0.0; 6], 0usize);
    for (p, b) in prow.iter().zip(&brow) {
        assert_eq!(p[col(&ph, "source")], b[col(&bh, "source")]);
        if b[col(&bh, "in_range")] != "1" {
            continue;
        }
        let t = truth[p[col(&ph, "source")].as_str()];
        let (er, ep, ey) = (rotation(t, &th).inverse() * rotation(p, &ph)).euler_angles();
        let mut e = [0.0; 6];
        for (k, c) in ["tx_m", "ty_m", "tz_m"].iter().enumerate() {
            e[k] = num(p, &ph, c) - num(t, &th, c);
        }
        e[3..].copy_from_slice(&[er.to_degrees(), ep.to_degrees(), ey.to_degrees()]);
        for (k, c) in ["sigma_tx_m", "sigma_ty_m", "sigma_tz_m", "sigma_roll_deg", "sigma_pitch_deg", "sigma_yaw_deg"].iter().enumerate() {
            let s = num(b, &bh, c);
            assert!(s > 0.0, "σ must be positive: {s}");
            inside[k] += (e[k].abs() <= 2.0 * s) as usize;
            sum_sigma[k] += s;
            sum_e2[k] += e[k] * e[k];
        }
        n += 1;
    }
    assert!(n >= 300, "{n} in-range poses of {}", prow.len());
    let share: Vec<f64> = inside.iter().map(|c| *c as f64 / n as f64).collect();
    let mean = share.iter().sum::<f64>() / 6.0;
    eprintln!("independent session: {n} in-range poses; inside ±2σ {share:?}, mean {mean:.3}");
    // Where the camera errs less than its reference (since the fitted corner model, the
    // camera's lateral error at 1.3–2.3 m is 0.04 mm against the motion capture's 0.1 mm),
    // the study cannot see the camera's error, and the band falls back to the pose's own σ:
    // it may then hold more than 99 %, and only the width check below judges it.
    let json: Value = serde_json::from_str(&std::fs::read_to_string(study.join("study/study.json")).unwrap()).unwrap();
    let unseen = |d: usize| json["camera_sigma"]["without"][d].as_f64().unwrap() < json["camera_sigma"]["reference"][d].as_f64().unwrap();
    for d in 0..6 {
        let most = if unseen(d) { 1.0 } else { 0.99 };
        assert!((0.90..=most).contains(&share[d]), "dimension {d}: {} inside ±2σ", share[d]);
        let ratio = (sum_sigma[d] / n as f64) / (sum_e2[d] / n as f64).sqrt();
        assert!(ratio <= 2.0, "dimension {d}: mean σ is {ratio:.2}× the true RMS error");
    }
    let most = if (0..6).any(unseen) { 0.99 } else { 0.985 };
    assert!((0.92..=most).contains(&mean), "mean coverage {mean}");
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
        let mut a = vec!["bands", "--model", model.to_str().unwrap(), "--poses", poses.to_str().unwrap(), "--camera", camera.to_str().unwrap(), "--board", "4x5", "--square", "0.05", "--out", out.to_str().unwrap()];
        a.extend_from_slice(extra);
        a.into_iter().map(String::from).collect::<Vec<_>>()
    };
    let refused = run(&args(&[]).iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(refused.status.code(), Some(2), "{}", text(&refused.stderr));
    let e = text(&refused.stderr);
    assert!(e.contains("error_model.json") && e.contains("0.1 m squares, not 4x5 of 0.05 m") && e.contains("--allow-other-board"), "{e}");
    assert!(!out.exists() && !out.with_extension("csv.tmp").exists(), "a refused run wrote {}", out.display());
    let allowed = run(&args(&["--allow-other-board"]).iter().map(String::as_str).collect::<Vec<_>>());
    assert!(allowed.status.success(), "{}", text(&allowed.stderr));
    assert!(text(&allowed.stderr).contains("warning") && csv(&out).1.len() == 2);
}
