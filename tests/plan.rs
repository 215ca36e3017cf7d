//! `posewatch plan` against the flights it plans: the predicted width of each dimension's
//! 95 % interval for the drone's σ within 25 % of the mean width over generated flights of
//! the same plan (`--check`), or within 3 standard errors of that mean where it is less
//! sure, for a drone whose error is white and for one whose error wanders over a second;
//! and the verdicts it predicts are the ones those flights give.

mod common;

use std::path::Path;

use serde_json::Value;

use common::*;

/// `posewatch plan` for the README's camera and board with `extra`, into `out`.
fn plan_run(out: &Path, extra: &[&str]) -> std::process::Output {
    let (camera, model) = (repo("configs/camera_640x480.yml"), repo("configs/error_model.json"));
    let mut args = vec!["plan", "--camera", camera.to_str().unwrap(), "--board", "4x5", "--square", "0.1"];
    args.extend(["--model", model.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    args.extend_from_slice(extra);
    run(&args)
}

fn plan(name: &str, extra: &[&str]) -> Value {
    let dir = tempfile::tempdir().unwrap();
    // The seed's hover: 1.5 m, yaw 22.5°, 40 s.
    let run = plan_run(dir.path(), &[&["--height", "1.5", "--yaw", "22.5", "--seconds", "40"], extra].concat());
    assert!(run.status.success(), "{name}: {}", text(&run.stderr));
    serde_json::from_str(&std::fs::read_to_string(dir.path().join("plan.json")).unwrap()).unwrap()
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("{v} is not a number"))
}

/// The predicted widths against the checked flights' mean, and the verdicts: at least
/// `agree` of the flights' 6 × N verdicts as predicted. The mean must lie within 25 % of
/// the prediction, or within 3 of its own standard errors (the flights' spread over √N)
/// where that is wider: a wandering drone's flight of 40 effective samples has a width that
/// varies by about 35 % from flight to flight, so the mean of four is known to about 19 %.
/// A prediction that forgot the wander (n 1200, not 40) would be 5× too narrow.
fn holds(name: &str, p: &Value, agree: usize) {
    let check = &p["check"];
    let widths = check["ci95_width"].as_array().unwrap();
    let n = widths.len() as f64;
    for d in 0..6 {
        let ratio = f(&check["mean_width_over_predicted"][d]);
        let each: Vec<f64> = widths.iter().map(|w| f(&w[d]) / f(&p["ci95_width"][d])).collect();
        let sd = (each.iter().map(|r| (r - ratio).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
        let tolerance = (3.0 * sd / n.sqrt()).max(0.25);
        assert!(
            (ratio - 1.0).abs() < tolerance,
            "{name}, dimension {d}: the flights' width is {ratio}× the predicted (within {tolerance}): {p}"
        );
    }
    let same: usize = check["more_accurate"]
        .as_array()
        .unwrap()
        .iter()
        .map(|flight| (0..6).filter(|&d| flight[d] == p["more_accurate"][d]).count())
        .sum();
    assert!(same >= agree, "{name}: {same} verdicts as predicted: {p}");
}

#[test]
fn a_plan_predicts_the_intervals_its_flights_give() {
    // The seed's drone, white: 1200 samples; an interval of about ±4 % of σ, and a flight's
    // width within 5 % of the prediction (BENCHMARKS.md, over ten flights), so two flights.
    let white = plan("white", &["--check", "2"]);
    assert!(f(&white["effective_samples"][0]) > 1000.0, "{white}");
    holds("white", &white, 12);
    // Its error wandering over 1 s: n_eff about n/(1 + 2a²/(1 − a²)), a = e^(−1/30), so 40 of
    // 1200; a flight's own width then varies by ±40 %, hence four flights.
    let wander = plan("wander", &["--correlation-s", "1", "--check", "4"]);
    let n_eff = f(&wander["effective_samples"][0]);
    assert!((35.0..45.0).contains(&n_eff), "{n_eff}");
    holds("wander", &wander, 24);
    // A drone as good as the camera in pitch (0.2° against 0.2°) cannot be told from it in
    // 40 s; the plan says how long would, and every other dimension is decided.
    let close = plan("close", &["--drone-sigma-m", "0.01,0.01,0.01", "--drone-sigma-deg", "1,0.2,0.1"]);
    assert_eq!(close["more_accurate"][4], "undecided", "{close}");
    assert!(f(&close["decided_after_s"][4]) > 40.0, "{close}");
    for d in [0, 1, 2, 3, 5] {
        assert_eq!(close["more_accurate"][d], "camera", "dimension {d}: {close}");
    }
}

/// `plan` with `extra`, refused: its message.
fn refused(extra: &[&str]) -> String {
    let dir = tempfile::tempdir().unwrap();
    let out = plan_run(dir.path(), extra);
    assert_eq!(out.status.code(), Some(2), "{extra:?}: {}", text(&out.stderr));
    text(&out.stderr)
}

#[test]
fn a_plan_that_cannot_be_flown_is_refused() {
    let err = refused(&["--fps", "0"]);
    assert!(err.contains("frame rate"), "{err}");
    let err = refused(&["--height", "9"]);
    assert!(err.contains("hover height 9 m"), "{err}");
}
