//! `posewatch calibrate` against OpenCV's own calibrateCamera on real photographs, against
//! the known intrinsics of rendered views, and on bad input.

mod common;

use posewatch_stages::vision::camera::Camera;

use common::*;

const DATA: &str = "/usr/share/doc/opencv-doc/examples/data";

fn photographs() -> Vec<String> {
    let mut v: Vec<String> =
        glob::glob(&format!("{DATA}/left[0-9][0-9].jpg")).unwrap().map(|p| p.unwrap().display().to_string()).collect();
    v.sort();
    v
}

/// A number from a FileStorage matrix field, via the same reader users have (cv2 would do).
fn yaml_numbers(path: &std::path::Path, key: &str) -> Vec<f64> {
    let fs = opencv::core::FileStorage::new(path.to_str().unwrap(), opencv::core::FileStorage_READ, "").unwrap();
    use opencv::core::{FileNodeTraitConst, FileStorageTraitConst, MatTraitConst};
    let m = fs.get(key).unwrap().mat().unwrap();
    (0..m.rows() * m.cols()).map(|i| *m.at::<f64>(i).unwrap()).collect()
}

/// A number from a FileStorage scalar field.
fn yaml_real(path: &std::path::Path, key: &str) -> f64 {
    use opencv::core::{FileNodeTraitConst, FileStorageTraitConst};
    let fs = opencv::core::FileStorage::new(path.to_str().unwrap(), opencv::core::FileStorage_READ, "").unwrap();
    fs.get(key).unwrap().real().unwrap()
}

/// The same views, corners found by the same rules, the same OpenCV release (4.6): the
/// result must be OpenCV's to the last digits that survive f32 corners, 1e-6 relative; with
/// the standard lens model and with the thin prism's 12 coefficients.
#[test]
fn reproduces_opencv_calibrate_camera_on_real_photographs() {
    let dir = tempfile::tempdir().unwrap();
    for flags in [&[][..], &["--fix-aspect-ratio", "--zero-tangent-dist"][..], &["--lens", "prism"][..]] {
        let out_yml = dir.path().join("camera.yml");
        let mut args = vec![
            "calibrate",
            "--board",
            "9x6",
            "--square",
            "0.025",
            "--refine",
            "subpix",
            "--out",
            out_yml.to_str().unwrap(),
        ];
        args.extend(flags);
        let images = photographs();
        args.extend(images.iter().map(String::as_str));
        let out = run(&args);
        assert!(out.status.success(), "{}", text(&out.stderr));
        let ours = Camera::load(&out_yml).unwrap();
        let peer_flags: Vec<&str> = flags.iter().map(|f| f.trim_start_matches("--")).collect();
        let peer = std::process::Command::new("python3")
            .arg(repo("tests/peers/opencv_calibrate.py"))
            .arg(&out_yml)
            .args(["9x6", "0.025", "sb"])
            .args(&peer_flags)
            .output()
            .unwrap();
        assert!(peer.status.success(), "{}", text(&peer.stderr));
        let theirs: serde_json::Value = serde_json::from_slice(&peer.stdout).unwrap();
        // The thin prism's 12 coefficients are not each pinned down by 13 views (k1 near −7,
        // cancelled by the rational denominator): the f32 corners' last digits move them by
        // 1e-5. So with it the lens is compared by what it does, the pixels it projects to.
        let prism = flags.contains(&"prism");
        let tol = if prism { 1e-4 } else { 1e-6 };
        let close = |a: f64, b: f64, what: &str| {
            assert!((a - b).abs() <= tol * b.abs().max(1.0), "{flags:?} {what}: ours {a}, OpenCV's {b}")
        };
        close(ours.fx, theirs["fx"].as_f64().unwrap(), "fx");
        close(ours.fy, theirs["fy"].as_f64().unwrap(), "fy");
        close(ours.cx, theirs["cx"].as_f64().unwrap(), "cx");
        close(ours.cy, theirs["cy"].as_f64().unwrap(), "cy");
        // Every coefficient OpenCV fitted is in the file: 5, or 12 with the thin prism.
        assert_eq!(ours.dist.len(), theirs["dist"].as_array().unwrap().len(), "{flags:?}");
        assert_eq!(ours.dist.len(), if prism { 12 } else { 5 });
        let other = Camera {
            dist: theirs["dist"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect(),
            ..ours.clone()
        };
        if prism {
            // Rays across the image, to its corners: within a thousandth of a pixel.
            for (x, y) in [(0.0, 0.0), (0.3, 0.2), (-0.5, 0.35), (0.55, -0.4)] {
                let (a, b) = (
                    ours.project(&nalgebra::Vector3::new(x, y, 1.0)).unwrap(),
                    other.project(&nalgebra::Vector3::new(x, y, 1.0)).unwrap(),
                );
                assert!((a[0] - b[0]).hypot(a[1] - b[1]) < 1e-3, "ray ({x}, {y}): ours {a:?}, OpenCV's {b:?}");
            }
        } else {
            for (k, (a, b)) in ours.dist.iter().zip(&other.dist).enumerate() {
                close(*a, *b, &format!("dist[{k}]"));
            }
        }
        close(
            yaml_numbers(&out_yml, "per_view_reprojection_errors")[0],
            theirs["per_view"][0].as_f64().unwrap(),
            "per-view error",
        );
        // The error on views held out, by OpenCV's calibrateCamera, solvePnP and
        // projectPoints on the same blocks: the same least-squares poses, to 1e-6 relative,
        // and 1e-4 with the thin prism, whose coefficients f32 corners move (measured: 1e-7
        // and 4e-6).
        let (held, peer_held) =
            (yaml_real(&out_yml, "held_out_reprojection_error"), theirs["held_out"].as_f64().unwrap());
        let held_tol = if prism { 1e-4 } else { 1e-6 };
        assert!(
            (held / peer_held - 1.0).abs() < held_tol,
            "{flags:?}: held-out error ours {held}, OpenCV's {peer_held}"
        );
        if flags.contains(&"--fix-aspect-ratio") {
            assert_eq!(ours.fx, ours.fy);
            assert_eq!((ours.dist[2], ours.dist[3]), (0.0, 0.0));
        }
        // The odd photograph out (left.jpg is another scene) was not among the inputs; each
        // view used is named in the file.
        let names = std::fs::read_to_string(&out_yml).unwrap();
        assert!(names.contains("left14.jpg") && names.contains("views: 13"), "{names}");
    }
}

/// A lens richer than its views pin down is warned of, by its error on views it was not
/// fitted to: the thin prism's 12 coefficients from the first 6 photographs predict the
/// views outside each block 3× worse than they fit their own (the warning is at 1.5×). The
/// standard model from all 13 predicts them within 1.1× of its fit, and is not warned of.
/// From 3 views nothing can be held out, and that is warned of.
#[test]
fn a_lens_the_views_do_not_pin_down_is_warned_of() {
    let dir = tempfile::tempdir().unwrap();
    let out_yml = dir.path().join("camera.yml");
    let images = photographs();
    let calibrate = |lens: &str, views: &[String]| {
        let mut args = vec![
            "calibrate",
            "--board",
            "9x6",
            "--square",
            "0.025",
            "--lens",
            lens,
            "--out",
            out_yml.to_str().unwrap(),
        ];
        args.extend(views.iter().map(String::as_str));
        let out = run(&args);
        assert!(out.status.success(), "{}", text(&out.stderr));
        let ratio = yaml_real(&out_yml, "held_out_reprojection_error") / yaml_real(&out_yml, "avg_reprojection_error");
        (ratio, text(&out.stderr))
    };
    let (ratio, stderr) = calibrate("prism", &images[..6]);
    assert!(
        ratio > 2.0 && stderr.contains("warning") && stderr.contains("--lens standard"),
        "held out {ratio:.2}× the fit: {stderr}"
    );
    let (ratio, stderr) = calibrate("standard", &images);
    assert!(ratio > 1.0 && ratio < 1.2 && !stderr.contains("warning"), "held out {ratio:.2}× the fit: {stderr}");
    // Three views leave none to hold out: the prism's wild coefficients (k2 near 100 here)
    // cannot be caught, and the user is told so rather than left to trust them.
    let mut args =
        vec!["calibrate", "--board", "9x6", "--square", "0.025", "--lens", "prism", "--out", out_yml.to_str().unwrap()];
    args.extend(images[..3].iter().map(String::as_str));
    let out = run(&args);
    let stderr = text(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(
        stderr.contains("warning") && stderr.contains("cannot be checked") && stderr.contains("needs 4"),
        "{stderr}"
    );
    assert!(!std::fs::read_to_string(&out_yml).unwrap().contains("held_out_reprojection_error"));
}

/// Rendered views through configs/camera_640x480.yml (fx = fy = 554.256, centre (320, 240),
/// k1 = -0.08, k2 = 0.03): calibration must find them. Each intrinsic must lie within 3 of
/// its own reported standard deviations plus 0.1 % (the renderer and detector are not
/// perfectly unbiased), and the focal lengths within 0.3 % in any case.
#[test]
fn finds_the_known_intrinsics_of_rendered_views() {
    let dir = tempfile::tempdir().unwrap();
    let cam = repo("configs/camera_640x480.yml");
    let seq = dir.path().join("views");
    let out = run(&[
        "synth",
        "--camera",
        cam.to_str().unwrap(),
        "--board",
        "9x6",
        "--square",
        "0.025",
        "--trajectory",
        "random",
        "--near",
        "0.45",
        "--far",
        "0.8",
        "--seconds",
        "2",
        "--fps",
        "10",
        "--out",
        seq.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let out_yml = dir.path().join("camera.yml");
    let frames: Vec<String> = (0..20).map(|i| seq.join(format!("frames/{i:06}.png")).display().to_string()).collect();
    let mut args = vec!["calibrate", "--board", "9x6", "--square", "0.025", "--out", out_yml.to_str().unwrap()];
    args.extend(frames.iter().map(String::as_str));
    let out = run(&args);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let truth = Camera::load(&cam).unwrap();
    let got = Camera::load(&out_yml).unwrap();
    let std = yaml_numbers(&out_yml, "intrinsics_std");
    for (k, (name, a, b)) in
        [("fx", got.fx, truth.fx), ("fy", got.fy, truth.fy), ("cx", got.cx, truth.cx), ("cy", got.cy, truth.cy)]
            .into_iter()
            .enumerate()
    {
        assert!((a - b).abs() <= 3.0 * std[k] + 1e-3 * b, "{name}: {a:.2} ± {:.2}, truth {b}", std[k]);
    }
    assert!((got.fx / truth.fx - 1.0).abs() < 3e-3 && (got.fy / truth.fy - 1.0).abs() < 3e-3);
    assert!((got.dist[0] - truth.dist[0]).abs() < 0.01, "k1 {} against {}", got.dist[0], truth.dist[0]);
}

/// Bad views are named with the reason and left out; with no usable view, exit status 2.
#[test]
fn bad_views_are_named_and_too_few_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    let not_image = dir.path().join("notes.png");
    std::fs::write(&not_image, "this is text").unwrap();
    let missing = dir.path().join("missing.png");
    let out_yml = dir.path().join("camera.yml");
    let images = photographs();
    let mut args = vec![
        "calibrate",
        "--board",
        "9x6",
        "--square",
        "0.025",
        "--out",
        out_yml.to_str().unwrap(),
        not_image.to_str().unwrap(),
        missing.to_str().unwrap(),
    ];
    args.extend(images.iter().map(String::as_str));
    let out = run(&args);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let report = text(&out.stdout);
    assert!(report.contains(&format!("rejected {}: cannot be read as an image", not_image.display())), "{report}");
    assert!(report.contains(&format!("rejected {}: no such file", missing.display())), "{report}");

    // The wrong board size finds nothing: every view is named, and nothing is written.
    let wrong = dir.path().join("wrong.yml");
    let mut args =
        vec!["calibrate", "--board", "8x6", "--square", "0.025", "--allow-symmetric", "--out", wrong.to_str().unwrap()];
    args.extend(images.iter().map(String::as_str));
    let out = run(&args);
    assert_eq!(out.status.code(), Some(2));
    let err = text(&out.stderr);
    assert!(
        err.contains("0 views with a board: calibration needs at least 3")
            && err.contains("left01.jpg: no 8x6 board found"),
        "{err}"
    );
    assert!(!wrong.exists());

    let out = run(&["calibrate", "--board", "9x6", "--square=-1", "--out", wrong.to_str().unwrap(), &images[0]]);
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out.stderr).contains("expected a positive length in metres"), "{}", text(&out.stderr));
}
