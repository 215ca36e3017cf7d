//! `posewatch pose` on real photographs, against OpenCV's own Python bindings; bad inputs.

mod common;

use std::collections::HashMap;

use common::*;

const DATA: &str = "/usr/share/doc/opencv-doc/examples/data";

fn photographs() -> Vec<String> {
    let names: Vec<String> = (1..=14).filter(|i| *i != 10).map(|i| format!("{DATA}/left{i:02}.jpg")).collect();
    assert!(std::path::Path::new(&names[0]).is_file(), "OpenCV's sample photographs are missing: run tools/setup");
    names
}

/// Translation and rotation per image, from a CSV with `source` first and six numbers at
/// the given columns.
fn poses(path: &std::path::Path, t_col: usize, r_col: usize) -> HashMap<String, [f64; 6]> {
    let (_, rows) = csv(path);
    rows.into_iter()
        .map(|r| {
            let v = |i: usize| r[i].parse::<f64>().unwrap();
            let key = if t_col == 3 { r[1].clone() } else { r[0].clone() };
            (key, [v(t_col), v(t_col + 1), v(t_col + 2), v(r_col), v(r_col + 1), v(r_col + 2)])
        })
        .collect()
}

#[test]
fn poses_agree_with_opencv_on_real_photographs() {
    let dir = tempfile::tempdir().unwrap();
    let images = photographs();
    let camera = format!("{DATA}/left_intrinsics.yml");
    let ours = dir.path().join("poses.csv");
    for solver in ["ippe", "iterative"] {
        let mut args = vec!["pose", "--camera", &camera, "--board", "9x6", "--square", "0.025", "--solver", solver, "--out", ours.to_str().unwrap()];
        args.extend(images.iter().map(String::as_str));
        let out = run(&args);
        assert!(out.status.success(), "{}", text(&out.stderr));
        let peer = std::process::Command::new("python3")
            .arg(repo("tests/peers/opencv_pose.py"))
            .args([&camera, "9x6", "0.025", solver])
            .args(&images)
            .output()
            .expect("python3 runs");
        assert!(peer.status.success(), "{}", text(&peer.stderr));
        let peer_csv = dir.path().join("peer.csv");
        std::fs::write(&peer_csv, &peer.stdout).unwrap();
        let ours = poses(&ours, 3, 6);
        let theirs = poses(&peer_csv, 1, 4);
        assert_eq!(ours.len(), 13, "a board in every photograph");
        assert_eq!(ours.keys().collect::<std::collections::BTreeSet<_>>(), theirs.keys().collect());
        // The same OpenCV (4.6) on the same pixels: differences are only our 6-decimal CSV.
        for (name, a) in &ours {
            let b = theirs[name];
            for k in 0..6 {
                assert!((a[k] - b[k]).abs() < 2e-6, "{solver} {name}: ours {a:?}, OpenCV's {b:?}");
            }
        }
    }
}

#[test]
fn bad_inputs_get_clear_errors_and_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    let out_csv = dir.path().join("p.csv");
    let image = &photographs()[0];
    let missing = dir.path().join("nope.yml");
    let out = run(&["pose", "--camera", missing.to_str().unwrap(), "--board", "9x6", "--square", "0.025", "--out", out_csv.to_str().unwrap(), image]);
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out.stderr).contains(&format!("{}: camera file not found", missing.display())), "{}", text(&out.stderr));

    let partial = dir.path().join("partial.yml");
    std::fs::write(&partial, "%YAML:1.0\n---\nimage_width: 640\nimage_height: 480\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 500., 0., 320., 0., 500., 240., 0., 0., 1. ]\n").unwrap();
    let out = run(&["pose", "--camera", partial.to_str().unwrap(), "--board", "9x6", "--square", "0.025", "--out", out_csv.to_str().unwrap(), image]);
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out.stderr).contains("missing field `distortion_coefficients`"), "{}", text(&out.stderr));

    let not_image = dir.path().join("a.png");
    std::fs::write(&not_image, b"not a png").unwrap();
    let out = run(&["pose", "--camera", &format!("{DATA}/left_intrinsics.yml"), "--board", "9x6", "--square", "0.025", "--out", out_csv.to_str().unwrap(), not_image.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out.stderr).contains(&format!("{}: not an image OpenCV can read", not_image.display())), "{}", text(&out.stderr));

    let out = run(&["pose", "--camera", &format!("{DATA}/left_intrinsics.yml"), "--board", "4x4", "--square", "0.025", "--out", out_csv.to_str().unwrap(), image]);
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out.stderr).contains("rotation-symmetric"), "{}", text(&out.stderr));
}
