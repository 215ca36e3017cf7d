//! `posewatch align` against evo, the tool users compare trajectories with.

mod common;

use posewatch_stages::maths::rng::Rng;

use common::*;

/// A reference at 100 Hz along a curve, and an estimate at 30 Hz of the same motion seen in
/// another frame (turned 30° about z and tilted, moved by metres), with 2 cm of noise and
/// clocks that jitter by up to 8 ms; a stretch of the estimate lies outside the reference.
fn write_pair(dir: &std::path::Path) -> (std::path::PathBuf, std::path::PathBuf) {
    let mut rng = Rng::new(3, 0);
    let curve = |t: f64| [2.0 * (0.3 * t).sin(), 1.5 * (0.2 * t).cos(), 0.3 * t];
    let mut reference = String::from("# t tx ty tz qx qy qz qw\n");
    for k in 0..1000 {
        let t = 100.0 + k as f64 * 0.01;
        let p = curve(t);
        reference.push_str(&format!("{t:.6} {} {} {} 0 0 0 1\n", p[0], p[1], p[2]));
    }
    let r = nalgebra::Rotation3::from_euler_angles(0.1, -0.05, 30f64.to_radians());
    let mut estimate = String::new();
    for k in 0..330 {
        let t = 100.0 + k as f64 / 30.0 + 0.008 * rng.signed();
        let p = r * nalgebra::Vector3::from(curve(t)) + nalgebra::Vector3::new(4.0, -2.0, 1.0);
        let n = [rng.normal(), rng.normal(), rng.normal()].map(|v| 0.02 * v);
        estimate.push_str(&format!("{t:.6} {} {} {} 0 0 0 1\n", p.x + n[0], p.y + n[1], p.z + n[2]));
    }
    let (a, b) = (dir.join("ref.tum"), dir.join("est.tum"));
    std::fs::write(&a, reference).unwrap();
    std::fs::write(&b, estimate).unwrap();
    (a, b)
}

/// Every figure evo reports, to 1e-9: the same association (its nearest-time rule, within
/// --t-max-diff), the same Umeyama alignment, the same statistics.
#[test]
fn align_reproduces_evo_ape() {
    let dir = tempfile::tempdir().unwrap();
    let (reference, estimate) = write_pair(dir.path());
    for (align, max_diff) in [("se3", "0.01"), ("se3", "0.004"), ("none", "0.01")] {
        let json = dir.path().join("ape.json");
        let out = run(&[
            "align",
            "--reference",
            reference.to_str().unwrap(),
            "--estimate",
            estimate.to_str().unwrap(),
            "--align",
            align,
            "--t-max-diff",
            max_diff,
            "--json",
            json.to_str().unwrap(),
        ]);
        assert!(out.status.success(), "{}", text(&out.stderr));
        let ours: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
        let peer = std::process::Command::new("python3")
            .arg(repo("tests/peers/evo_ape.py"))
            .args([reference.to_str().unwrap(), estimate.to_str().unwrap(), align, max_diff])
            .output()
            .unwrap();
        assert!(peer.status.success(), "{}", text(&peer.stderr));
        let evo: serde_json::Value = serde_json::from_slice(&peer.stdout).unwrap();
        assert_eq!(ours["pairs"], evo["pairs"], "{align} {max_diff}");
        assert!(ours["pairs"].as_u64().unwrap() > 50);
        for k in ["rmse", "mean", "median", "std", "min", "max", "sse"] {
            let (a, b) =
                (ours["ape_translation_m"][k].as_f64().unwrap(), evo["ape_translation_m"][k].as_f64().unwrap());
            assert!((a - b).abs() <= 1e-9 * b.abs().max(1.0), "{align} {max_diff} {k}: ours {a}, evo {b}");
        }
        for i in 0..3 {
            let (a, b) = (
                ours["alignment"]["translation_m"][i].as_f64().unwrap(),
                evo["alignment"]["translation_m"][i].as_f64().unwrap(),
            );
            assert!((a - b).abs() < 1e-9, "{align}: translation {i}: {a} vs {b}");
            for j in 0..3 {
                let (a, b) = (
                    ours["alignment"]["rotation"][i][j].as_f64().unwrap(),
                    evo["alignment"]["rotation"][i][j].as_f64().unwrap(),
                );
                assert!((a - b).abs() < 1e-9, "{align}: rotation {i}{j}: {a} vs {b}");
            }
        }
    }
}

#[test]
fn bad_trajectories_get_clear_errors_and_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    let (reference, _) = write_pair(dir.path());
    let bad = dir.path().join("bad.tum");
    std::fs::write(&bad, "1.0 0 0 0 0 0 0 1\n2.0 0 0 zero 0 0 0 1\n").unwrap();
    let json = dir.path().join("x.json");
    let out = run(&[
        "align",
        "--reference",
        reference.to_str().unwrap(),
        "--estimate",
        bad.to_str().unwrap(),
        "--json",
        json.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out.stderr).contains(&format!("{}:2: expected 8 numbers", bad.display())), "{}", text(&out.stderr));
    let far = dir.path().join("far.tum");
    std::fs::write(&far, "5000.0 0 0 0 0 0 0 1\n5001.0 0 0 0 0 0 0 1\n5002.0 0 0 0 0 0 0 1\n").unwrap();
    let out = run(&[
        "align",
        "--reference",
        reference.to_str().unwrap(),
        "--estimate",
        far.to_str().unwrap(),
        "--json",
        json.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out.stderr).contains("0 pairs of poses within 0.01 s"), "{}", text(&out.stderr));
}

/// A reference at 100 Hz that turns as it moves (yaw and pitch), and an estimate at 30 Hz
/// of the same motion in another world frame, with 2 cm and 0.5° of noise; `jitter`: its
/// clock jitters by up to 8 ms, else it ticks at exactly 30 Hz.
fn write_turning_pair(dir: &std::path::Path, jitter: bool) -> (std::path::PathBuf, std::path::PathBuf) {
    use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
    let mut rng = Rng::new(7, 0);
    let pose = |t: f64| {
        let p = Vector3::new(2.0 * (0.3 * t).sin(), 1.5 * (0.2 * t).cos(), 0.3 * t);
        Isometry3::from_parts(
            Translation3::from(p),
            UnitQuaternion::from_euler_angles(0.0, 0.2 * (0.5 * t).sin(), 0.4 * t),
        )
    };
    let line = |t: f64, p: &Isometry3<f64>| {
        let (v, q) = (p.translation.vector, p.rotation.coords);
        format!("{t:.6} {} {} {} {} {} {} {}\n", v.x, v.y, v.z, q.x, q.y, q.z, q.w)
    };
    let world = Isometry3::from_parts(
        Translation3::new(4.0, -2.0, 1.0),
        UnitQuaternion::from_euler_angles(0.1, -0.05, 30f64.to_radians()),
    );
    let reference: String = (0..1000).map(|k| 100.0 + k as f64 * 0.01).map(|t| line(t, &pose(t))).collect();
    let mut estimate = String::new();
    for k in 0..330 {
        let t = 100.0 + k as f64 / 30.0 + if jitter { 0.008 * rng.signed() } else { 0.0 };
        let n = Vector3::new(rng.normal(), rng.normal(), rng.normal());
        let turn = UnitQuaternion::from_scaled_axis(
            Vector3::new(rng.normal(), rng.normal(), rng.normal()) * 0.5f64.to_radians(),
        );
        let p = world * pose(t) * Isometry3::from_parts(Translation3::from(0.02 * n), turn);
        estimate.push_str(&line(t, &p));
    }
    let (a, b) = (dir.join(format!("ref{jitter}.tum")), dir.join(format!("est{jitter}.tum")));
    std::fs::write(&a, reference).unwrap();
    std::fs::write(&b, estimate).unwrap();
    (a, b)
}

fn rpe_json(
    dir: &std::path::Path,
    reference: &std::path::Path,
    estimate: &std::path::Path,
    extra: &[&str],
) -> serde_json::Value {
    let json = dir.join("rpe.json");
    let mut args = vec!["rpe", "--reference", reference.to_str().unwrap(), "--estimate", estimate.to_str().unwrap()];
    args.extend_from_slice(extra);
    args.extend_from_slice(&["--json", json.to_str().unwrap()]);
    let out = run(&args);
    assert!(out.status.success(), "{}", text(&out.stderr));
    serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap()
}

fn evo_rpe(
    reference: &std::path::Path,
    estimate: &std::path::Path,
    delta: &str,
    unit: &str,
    all: bool,
) -> serde_json::Value {
    let peer = std::process::Command::new("python3")
        .arg(repo("tests/peers/evo_rpe.py"))
        .args([reference.to_str().unwrap(), estimate.to_str().unwrap(), delta, unit])
        .args([if all { "all" } else { "consecutive" }, "0.01"])
        .output()
        .unwrap();
    assert!(peer.status.success(), "{}", text(&peer.stderr));
    serde_json::from_slice(&peer.stdout).unwrap()
}

/// The same pairs and every statistic to 1e-6 of evo's, translation (m) and rotation (°).
fn same_as_evo(ours: &serde_json::Value, evo: &serde_json::Value, case: &str) {
    assert_eq!(ours["associated"], evo["associated"], "{case}");
    assert_eq!(ours["pairs"], evo["pairs"], "{case}");
    assert!(ours["pairs"].as_u64().unwrap() >= 10, "{case}: {}", ours["pairs"]);
    for part in ["rpe_translation_m", "rpe_rotation_deg"] {
        for k in ["rmse", "mean", "median", "std", "min", "max", "sse"] {
            let (a, b) = (ours[part][k].as_f64().unwrap(), evo[part][k].as_f64().unwrap());
            assert!((a - b).abs() <= 1e-6 * b.abs().max(1.0), "{case} {part} {k}: ours {a}, evo {b}");
        }
    }
}

/// evo_rpe's figures, to 1e-6, over spans in frames and in metres, consecutive and all
/// pairs, on an estimate in another world frame (which the relative error does not see).
#[test]
fn rpe_reproduces_evo_rpe() {
    let dir = tempfile::tempdir().unwrap();
    let (reference, estimate) = write_turning_pair(dir.path(), true);
    for (delta, unit, all) in [("1", "f", false), ("10", "f", true), ("0.5", "m", false), ("0.5", "m", true)] {
        let mut extra = vec!["--delta", delta, "--unit", unit];
        if all {
            extra.push("--all-pairs");
        }
        let ours = rpe_json(dir.path(), &reference, &estimate, &extra);
        same_as_evo(&ours, &evo_rpe(&reference, &estimate, delta, unit, all), &format!("{delta} {unit} all={all}"));
    }
}

/// A span in seconds, which evo has not, checked through one it has: at exactly 30 Hz, 0.34 s
/// is first reached after 11 frames (10 are 0.333 s), and the span nearest 0.34 s is 10
/// frames; so `--unit s` must give evo's figures for 11 consecutive and 10 all-pairs frames.
#[test]
fn rpe_in_seconds_is_evo_s_in_frames_at_a_steady_rate() {
    let dir = tempfile::tempdir().unwrap();
    let (reference, estimate) = write_turning_pair(dir.path(), false);
    let ours = rpe_json(dir.path(), &reference, &estimate, &["--delta", "0.34", "--unit", "s"]);
    same_as_evo(&ours, &evo_rpe(&reference, &estimate, "11", "f", false), "0.34 s consecutive");
    let ours = rpe_json(dir.path(), &reference, &estimate, &["--delta", "0.34", "--unit", "s", "--all-pairs"]);
    same_as_evo(&ours, &evo_rpe(&reference, &estimate, "10", "f", true), "0.34 s all pairs");
    let json = dir.path().join("x.json");
    let (r, e) = (reference.to_str().unwrap(), estimate.to_str().unwrap());
    let out = run(&["rpe", "--reference", r, "--estimate", e, "--delta", "2.5", "--json", json.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2), "{}", text(&out.stderr));
    assert!(
        text(&out.stderr).contains("--delta 2.5: expected a positive whole number of frames"),
        "{}",
        text(&out.stderr)
    );
    let out = run(&[
        "rpe",
        "--reference",
        r,
        "--estimate",
        e,
        "--delta",
        "500",
        "--unit",
        "m",
        "--json",
        json.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(2), "{}", text(&out.stderr));
    assert!(text(&out.stderr).contains("are 500 m apart: try a smaller --delta"), "{}", text(&out.stderr));
}
