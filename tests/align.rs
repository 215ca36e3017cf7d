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
