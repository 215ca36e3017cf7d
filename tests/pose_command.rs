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

/// Translation and rotation vector per image, from a CSV whose columns hold the image's
/// name at `name`, then tx, ty, tz, rx, ry, rz from `first`.
fn poses(path: &std::path::Path, name: usize, first: usize) -> HashMap<String, [f64; 6]> {
    let (_, rows) = csv(path);
    rows.into_iter()
        .map(|r| {
            let v = |i: usize| r[first + i].parse::<f64>().unwrap();
            (r[name].clone(), [v(0), v(1), v(2), v(3), v(4), v(5)])
        })
        .collect()
}

#[test]
fn poses_agree_with_opencv_on_real_photographs() {
    let dir = tempfile::tempdir().unwrap();
    let images = photographs();
    let camera = format!("{DATA}/left_intrinsics.yml");
    let ours = dir.path().join("poses.csv");
    for (detector, solver) in [("sb", "ippe-lm"), ("classic", "ippe"), ("classic", "iterative")] {
        let mut args = vec![
            "pose",
            "--camera",
            &camera,
            "--board",
            "9x6",
            "--square",
            "0.025",
            "--detector",
            detector,
            "--refine",
            "subpix",
            "--solver",
            solver,
            "--out",
            ours.to_str().unwrap(),
        ];
        args.extend(images.iter().map(String::as_str));
        let out = run(&args);
        assert!(out.status.success(), "{}", text(&out.stderr));
        let peer = std::process::Command::new("python3")
            .arg(repo("tests/peers/opencv_pose.py"))
            .args([&camera, "9x6", "0.025", detector, solver])
            .args(&images)
            .output()
            .expect("python3 runs");
        assert!(peer.status.success(), "{}", text(&peer.stderr));
        let peer_csv = dir.path().join("peer.csv");
        std::fs::write(&peer_csv, &peer.stdout).unwrap();
        // poses.csv: frame,source,t_capture_s,tx..tz,rvec_x..z; the peer: source,tx..tz,rx..rz.
        let ours = poses(&ours, 1, 3);
        let theirs = poses(&peer_csv, 0, 1);
        assert_eq!(ours.len(), 13, "a board in every photograph");
        assert_eq!(ours.keys().collect::<std::collections::BTreeSet<_>>(), theirs.keys().collect());
        // The same OpenCV (4.6) on the same pixels: differences are only our 6-decimal CSV.
        for (name, a) in &ours {
            let b = theirs[name];
            for k in 0..6 {
                assert!((a[k] - b[k]).abs() < 2e-6, "{detector} {solver} {name}: ours {a:?}, OpenCV's {b:?}");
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
    let out = run(&[
        "pose",
        "--camera",
        missing.to_str().unwrap(),
        "--board",
        "9x6",
        "--square",
        "0.025",
        "--out",
        out_csv.to_str().unwrap(),
        image,
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        text(&out.stderr).contains(&format!("{}: camera file not found", missing.display())),
        "{}",
        text(&out.stderr)
    );

    let partial = dir.path().join("partial.yml");
    std::fs::write(&partial, "%YAML:1.0\n---\nimage_width: 640\nimage_height: 480\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 500., 0., 320., 0., 500., 240., 0., 0., 1. ]\n").unwrap();
    let out = run(&[
        "pose",
        "--camera",
        partial.to_str().unwrap(),
        "--board",
        "9x6",
        "--square",
        "0.025",
        "--out",
        out_csv.to_str().unwrap(),
        image,
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out.stderr).contains("missing field `distortion_coefficients`"), "{}", text(&out.stderr));

    let not_image = dir.path().join("a.png");
    std::fs::write(&not_image, b"not a png").unwrap();
    let out = run(&[
        "pose",
        "--camera",
        &format!("{DATA}/left_intrinsics.yml"),
        "--board",
        "9x6",
        "--square",
        "0.025",
        "--out",
        out_csv.to_str().unwrap(),
        not_image.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        text(&out.stderr).contains(&format!("{}: not an image OpenCV can read", not_image.display())),
        "{}",
        text(&out.stderr)
    );

    let out = run(&[
        "pose",
        "--camera",
        &format!("{DATA}/left_intrinsics.yml"),
        "--board",
        "4x4",
        "--square",
        "0.025",
        "--out",
        out_csv.to_str().unwrap(),
        image,
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out.stderr).contains("rotation-symmetric"), "{}", text(&out.stderr));

    // The wrong board size finds nothing, and says what to look at.
    let out = run(&[
        "pose",
        "--camera",
        &format!("{DATA}/left_intrinsics.yml"),
        "--board",
        "7x4",
        "--square",
        "0.025",
        "--out",
        out_csv.to_str().unwrap(),
        image,
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out.stderr).contains("no 7x4 board found in any of the 1 frames"), "{}", text(&out.stderr));
}

#[test]
fn a_video_gives_the_poses_of_its_frames() {
    let dir = tempfile::tempdir().unwrap();
    let images = photographs();
    let video = dir.path().join("left.avi");
    // The photographs as an MJPEG video at 5 fps, written by OpenCV's Python bindings.
    let script = "import cv2, sys\nout = sys.argv[1]\nw = cv2.VideoWriter(out, cv2.VideoWriter_fourcc(*'MJPG'), 5.0, (640, 480))\nfor p in sys.argv[2:]:\n    w.write(cv2.imread(p, cv2.IMREAD_COLOR))\nw.release()\n";
    let made = std::process::Command::new("python3").arg("-c").arg(script).arg(&video).args(&images).output().unwrap();
    assert!(made.status.success() && video.is_file(), "{}", text(&made.stderr));
    let camera = format!("{DATA}/left_intrinsics.yml");
    let from_video = dir.path().join("video.csv");
    let out = run(&[
        "pose",
        "--camera",
        &camera,
        "--board",
        "9x6",
        "--square",
        "0.025",
        "--out",
        from_video.to_str().unwrap(),
        video.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let from_images = dir.path().join("images.csv");
    let mut args = vec![
        "pose",
        "--camera",
        &camera,
        "--board",
        "9x6",
        "--square",
        "0.025",
        "--out",
        from_images.to_str().unwrap(),
    ];
    args.extend(images.iter().map(String::as_str));
    assert!(run(&args).status.success());
    let (_, v) = csv(&from_video);
    let (_, i) = csv(&from_images);
    assert_eq!(v.len(), 13, "every frame of the video has a board");
    for (k, (a, b)) in v.iter().zip(&i).enumerate() {
        assert_eq!(a[1], k.to_string(), "a video frame is named by its index");
        let t: f64 = a[2].parse().unwrap();
        assert!((t - k as f64 * 0.2).abs() < 1e-3, "frame {k} at {t} s in a 5 fps video");
        // MJPEG re-compresses the pixels, so corners move by a fraction of a pixel: at
        // 0.3–0.5 m from the camera that is well under 5 mm.
        for c in 3..6 {
            let d = (a[c].parse::<f64>().unwrap() - b[c].parse::<f64>().unwrap()).abs();
            assert!(d < 0.005, "frame {k} column {c}: video {} vs image {}", a[c], b[c]);
        }
    }
}

/// A video whose frames are not the size the camera file was calibrated at (the 640×480
/// photographs' video through `camera_1280x720.yml`) stops with exit 2, naming the frame, both
/// sizes and the camera file, rather than posing through the wrong calibration.
#[test]
fn a_camera_file_of_another_size_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let video = dir.path().join("left.avi");
    let script = "import cv2, sys\nout = sys.argv[1]\nw = cv2.VideoWriter(out, cv2.VideoWriter_fourcc(*'MJPG'), 5.0, (640, 480))\nfor p in sys.argv[2:]:\n    w.write(cv2.imread(p, cv2.IMREAD_COLOR))\nw.release()\n";
    let made = std::process::Command::new("python3")
        .arg("-c")
        .arg(script)
        .arg(&video)
        .args(&photographs()[..3])
        .output()
        .unwrap();
    assert!(made.status.success() && video.is_file(), "{}", text(&made.stderr));
    let camera = repo("configs/camera_1280x720.yml");
    let poses = dir.path().join("poses.csv");
    let out = run(&[
        "pose",
        "--camera",
        camera.to_str().unwrap(),
        "--board",
        "9x6",
        "--square",
        "0.025",
        "--out",
        poses.to_str().unwrap(),
        video.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(2), "{}", text(&out.stderr));
    let e = text(&out.stderr);
    assert!(
        e.contains("frame 0 is 640×480 pixels") && e.contains("camera_1280x720.yml is calibrated at 1280×720"),
        "{e}"
    );
    let (_, rows) = csv(&poses);
    assert!(rows.is_empty(), "poses were written through the wrong calibration: {rows:?}");
}

/// `pose --smooth`: the raw poses as always, and beside them the track smoothed at a fixed
/// lag, one pose for each raw one, nearer the renderer's truth. A hovering board at 2.0–2.5
/// m in noisy, low-contrast frames: per frame its position errs by about 1 mm; the smoother
/// (BENCHMARKS.md, "Vision: a smoothed track") takes a fifth to a quarter off that.
#[test]
fn a_smoothed_track_is_beside_the_raw_one_and_nearer_the_truth() {
    let dir = tempfile::tempdir().unwrap();
    let seq = dir.path().join("seq");
    let camera = repo("configs/camera_640x480.yml").display().to_string();
    let out = run(&[
        "synth",
        "--camera",
        &camera,
        "--trajectory",
        "hover",
        "--near",
        "1.95",
        "--noise",
        "5",
        "--blur",
        "0.7",
        "--lighting",
        "low-contrast",
        "--seconds",
        "10",
        "--fps",
        "30",
        "--format",
        "video",
        "--out",
        seq.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let video = std::fs::read_dir(&seq)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.extension().is_some_and(|x| x == "mkv" || x == "avi"))
        .expect("a video");
    let poses = dir.path().join("poses.csv");
    let out = run(&[
        "pose",
        "--camera",
        &camera,
        "--board",
        "4x5",
        "--square",
        "0.05",
        "--smooth",
        "0.2",
        "--out",
        poses.to_str().unwrap(),
        video.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    // poses.csv and truth.csv: frame,source,t_capture_s,tx,ty,tz,…
    let by_frame = |path: &std::path::Path| -> std::collections::BTreeMap<String, [f64; 3]> {
        let (_, rows) = csv(path);
        rows.into_iter().map(|r| (r[0].clone(), [3, 4, 5].map(|c| r[c].parse::<f64>().unwrap()))).collect()
    };
    let (raw, smoothed, truth) =
        (by_frame(&poses), by_frame(&dir.path().join("poses-smoothed.csv")), by_frame(&seq.join("truth.csv")));
    assert!(raw.len() >= 290, "{} raw poses of 300 frames", raw.len());
    assert_eq!(
        raw.keys().collect::<Vec<_>>(),
        smoothed.keys().collect::<Vec<_>>(),
        "a smoothed pose for every raw one"
    );
    let rms = |track: &std::collections::BTreeMap<String, [f64; 3]>| {
        let sum: f64 = track.iter().map(|(k, p)| (0..3).map(|i| (p[i] - truth[k][i]).powi(2)).sum::<f64>()).sum();
        (sum / track.len() as f64).sqrt()
    };
    let (r, s) = (rms(&raw), rms(&smoothed));
    assert!(s < 0.9 * r, "origin RMS error: raw {:.2} mm, smoothed {:.2} mm", 1e3 * r, 1e3 * s);
}
