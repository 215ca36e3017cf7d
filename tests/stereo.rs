//! `posewatch bench vision --only stereo` on OpenCV's stereo photographs and on their twin,
//! rendered by OpenCV alone (`tests/peers/opencv_stereo_twin.py`): the same lenses and board
//! poses, one rigid T_left_right that is known, a flat print, the photographs' JPEG quality.
//! The twin's truth comes by another road than posewatch's: OpenCV's own corners and
//! calibration chose it, and OpenCV's undistortPointsIter drew it.

mod common;

use common::*;
use serde_json::Value;

fn row<'a>(rows: &'a [Value], source: &str, refine: &str, weights: &str) -> &'a Value {
    rows.iter()
        .find(|r| r["source"] == source && r["refine"] == refine && r["weights"] == weights && r["lens"] == "standard")
        .unwrap_or_else(|| panic!("no {source} row for {refine}, {weights}: {rows:?}"))
}

fn number(row: &Value, key: &str) -> f64 {
    row[key].as_f64().unwrap_or_else(|| panic!("{key} in {row}"))
}

fn twins_left() -> Vec<String> {
    let tmp = std::env::temp_dir();
    let mut v: Vec<String> = std::fs::read_dir(&tmp)
        .unwrap()
        .filter_map(|e| e.ok()?.file_name().into_string().ok())
        .filter(|n| n.starts_with("posewatch-stereo-twin-"))
        .collect();
    v.sort();
    v
}

#[test]
fn the_model_s_corners_are_the_photographs_least_spread_and_the_rest_is_the_board_s() {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("stereo.json");
    let before = twins_left();
    let out = run(&["bench", "vision", "--only", "stereo", "--json", json.to_str().unwrap()]);
    assert!(out.status.success(), "{}{}", text(&out.stdout), text(&out.stderr));
    let doc: Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let rows = doc["stereo"].as_array().unwrap();
    let (photo_subpix, photo_model) =
        (row(rows, "photographs", "subpix", "equal"), row(rows, "photographs", "model", "1/(σ²+σ̃²)"));
    let (twin_subpix, twin_model) = (row(rows, "twin", "subpix", "equal"), row(rows, "twin", "model", "1/(σ²+σ̃²)"));
    for r in [photo_subpix, twin_subpix] {
        assert_eq!(r["pairs"], 13, "all 13 pairs measured: {r}");
    }

    // On the photographs the model's corners cut the spread, on the views the lens was
    // fitted to and held out: 0.71 against 0.89 mm and 0.74 against 0.92 (BENCHMARKS.md).
    // 0.9× leaves room for the noise of 13 pairs, not for losing the gain.
    for key in ["spread_t_mm", "spread_r_deg", "held_out_spread_t_mm", "held_out_spread_r_deg"] {
        let (m, s) = (number(photo_model, key), number(photo_subpix, key));
        assert!(m < 0.9 * s, "photographs, {key}: the model {m} against cornerSubPix {s}");
    }

    // On the twin nothing but the corners and the calibration spreads the pairs: the model
    // gives 0.071 mm and 0.012° (the twin is drawn from a fixed seed, so it is the same
    // each run). The bounds are twice that, and still a tenth of the photographs' spread.
    let (t, r) = (number(twin_model, "spread_t_mm"), number(twin_model, "spread_r_deg"));
    assert!(t < 0.15 && r < 0.025, "the twin's spread with the model: {t} mm, {r}°");
    assert!(
        t < 0.6 * number(twin_subpix, "spread_t_mm"),
        "the twin: the model {t} mm against cornerSubPix {}",
        number(twin_subpix, "spread_t_mm")
    );
    // And the pairs' mean is the truth the twin was drawn with: 0.037 mm and 0.008° off it.
    let (bt, br) = (number(twin_model, "mean_off_truth_t_mm"), number(twin_model, "mean_off_truth_r_deg"));
    assert!(bt < 0.1 && br < 0.02, "the twin's mean T_left_right off its truth by {bt} mm, {br}°");
    // The poses' own covariances predict the twin's spread: 0.082 mm for 0.071 measured.
    let predicted = number(twin_model, "predicted_spread_t_mm");
    assert!(
        (0.67..1.5).contains(&(t / predicted)),
        "the twin's spread {t} mm against the {predicted} its poses' σ predict"
    );

    // Each photograph's own noise is not shared by the other of its pair (the twin: 0.02);
    // on the photographs three quarters of the model's residual is (0.75): something both
    // cameras saw, the board's shape or motion at that moment, not its corners.
    let (photo_shared, twin_shared) = (number(photo_model, "shared_residuals"), number(twin_model, "shared_residuals"));
    assert!(twin_shared.abs() < 0.15, "the twin's residuals shared by a pair: {twin_shared}");
    assert!(photo_shared > 0.5, "the photographs' residuals shared by a pair: {photo_shared}");

    assert_eq!(twins_left(), before, "the bench left its twin behind");
}
