//! The vision numerics against the renderer's exact truth: board orientation for every
//! detector, the covariance's consistency (NEES), and continuity in a video.

mod common;

use nalgebra::{Matrix6, Vector3, Vector6};
use opencv::core::{Mat, CV_8UC3};
use opencv::prelude::*;
use posewatch_stages::maths::geometry::{angle_between, matrix_from_euler, matrix_from_rvec};
use posewatch_stages::synthetic::look::{Lighting, Look};
use posewatch_stages::synthetic::render::Renderer;
use posewatch_stages::synthetic::sequence::Settings;
use posewatch_stages::synthetic::trajectory::{Shot, Trajectory};
use posewatch_stages::vision::board::Board;
use posewatch_stages::vision::camera::Camera;
use posewatch_stages::vision::detector::{Detector, SUBPIX_HALF_MAX};
use posewatch_stages::vision::{CornerFinder, PnpSolver, Solver, SolverOptions};

use common::*;

fn camera() -> Camera {
    Camera::load(&repo("configs/camera_640x480.yml")).unwrap()
}

fn frame(camera: &Camera) -> Mat {
    Mat::new_rows_cols_with_default(camera.height as i32, camera.width as i32, CV_8UC3, 0.into()).unwrap()
}

/// The board turned in its own plane by 0, 90, 180 and 270° (and tilted a little, so that
/// nothing is special about the view): every detector must give the rendered pose, not one
/// turned by 180° or mirrored. The tolerance, 3°, is several times the rotation error of a
/// board of 3 cm squares at 1.2 m (BENCHMARKS.md: 0.1–0.5°, more for the smallest board)
/// and a tenth of the nearest wrong answer (the mirror pose at this tilt is ~29° away).
#[test]
fn every_detector_gives_the_one_board_orientation_at_every_turn() {
    let camera = camera();
    for size in ["4x5", "5x4", "9x6"] {
        let board = Board::parse(size, 0.03, false).unwrap();
        let mut renderer = Renderer::new(&camera, board, 3, &Look::default()).unwrap();
        let mut img = frame(&camera);
        for turn in [0.0, 90.0, 180.0, 270.0, 33.0, 212.0] {
            let r = matrix_from_euler([12f64.to_radians(), -8f64.to_radians(), f64::to_radians(turn)]);
            let t = Vector3::new(0.02, -0.01, 1.2) - r * Vector3::from(board.centre());
            let shot = Shot { t_s: 0.0, pose: Some((r, t)), occluder: None };
            renderer.render(&shot, None, 0, 1, img.data_bytes_mut().unwrap()).unwrap();
            for detector in [Detector::Sb, Detector::Classic] {
                let mut finder = CornerFinder::new(board, detector, SUBPIX_HALF_MAX).unwrap();
                assert_eq!(finder.find(&img).unwrap(), Ok(()), "{size} {detector:?} at {turn}°: not found");
                let mut solver = PnpSolver::new(&camera, &board, &SolverOptions::new(Solver::IppeLm)).unwrap();
                let p = solver.solve(&finder.points(), finder.ids(), finder.sigma(), 0.0).unwrap();
                let err = angle_between(&matrix_from_rvec(p.rvec), &r).to_degrees();
                assert!(err < 3.0, "{size} {detector:?} at {turn}°: rotation off by {err:.1}°");
                let t_err = (Vector3::from(p.tvec) - t).norm();
                assert!(t_err < 0.01, "{size} {detector:?} at {turn}°: origin off by {t_err:.3} m");
            }
        }
    }
}

/// NEES of the per-frame covariance over random views at 1–2.5 m. If the covariance is
/// right, (error)ᵀ C⁻¹ (error) over the six dimensions is χ² with 6 degrees of freedom,
/// mean 6. Two things move it off 6 in a known direction: σ̂² is estimated from 34 degrees
/// of freedom per frame (a Student-like inflation of 6·34/32 ≈ 6.4), and corner errors are
/// not quite independent between neighbours. We accept 4 to 9: an overconfident covariance
/// (errors twice σ) gives ~24, an overcautious one (half) ~1.5, both far outside.
#[test]
fn covariance_is_consistent_by_nees() {
    let camera = camera();
    let board = Board::parse("4x5", 0.05, false).unwrap();
    let settings = Settings {
        near_m: 1.0,
        far_m: 2.5,
        max_tilt_deg: 45.0,
        ..Settings::new(camera.clone(), board, Trajectory::Random, 30.0, 200.0 / 30.0)
    };
    let mut seq = settings.build().unwrap();
    let mut img = frame(&camera);
    let mut finder = CornerFinder::new(board, Detector::Sb, SUBPIX_HALF_MAX).unwrap();
    let mut solver = PnpSolver::new(&camera, &board, &SolverOptions::new(Solver::IppeLm)).unwrap();
    let mut nees = Vec::new();
    for index in 0..seq.frames {
        let shot = seq.script.shot(index);
        let (r, t) = shot.pose.unwrap();
        seq.renderer.render(&shot, Some(&seq.script), index, 2, img.data_bytes_mut().unwrap()).unwrap();
        if finder.find(&img).unwrap().is_err() {
            continue;
        }
        let Ok(p) = solver.solve(&finder.points(), finder.ids(), finder.sigma(), shot.t_s) else { continue };
        // The error in the study's terms: the rotation error is R_true⁻¹·R_est, a perturbation
        // in the board frame, as nalgebra's own Euler angles (not posewatch's) read it.
        let (er, ep, ey) =
            nalgebra::Rotation3::from_matrix_unchecked(r.transpose() * matrix_from_rvec(p.rvec)).euler_angles();
        let e = Vector6::new(p.tvec[0] - t.x, p.tvec[1] - t.y, p.tvec[2] - t.z, er, ep, ey);
        let c = Matrix6::from_row_slice(&p.cov);
        nees.push((e.transpose() * c.try_inverse().unwrap() * e)[(0, 0)]);
    }
    assert!(nees.len() > 150, "only {} of {} frames gave a pose", nees.len(), seq.frames);
    let mean = nees.iter().sum::<f64>() / nees.len() as f64;
    let mut sorted = nees.clone();
    sorted.sort_by(f64::total_cmp);
    eprintln!("NEES over {} frames: mean {mean:.2}, median {:.2}", nees.len(), sorted[nees.len() / 2]);
    assert!((4.0..=9.0).contains(&mean), "mean NEES {mean:.2} over {} frames", nees.len());
}

/// Rotation errors (degrees) of poses.csv against truth.csv, frame by frame.
fn rotation_errors(poses: &std::path::Path, truth: &std::path::Path) -> Vec<f64> {
    let truth: std::collections::HashMap<String, Vec<String>> =
        csv(truth).1.into_iter().map(|r| (r[0].clone(), r)).collect();
    csv(poses)
        .1
        .iter()
        .map(|row| {
            let t = &truth[&row[0]];
            let rv = |r: &[String]| [6, 7, 8].map(|i| r[i].parse::<f64>().unwrap());
            angle_between(&matrix_from_rvec(rv(row)), &matrix_from_rvec(rv(t))).to_degrees()
        })
        .collect()
}

/// A small board 4 m away, nearly facing the camera, in very noisy low-contrast frames (σ 12
/// grey levels on a contrast of 65): the planar ambiguity at its worst. Frame by frame, noise
/// picks the mirror pose (~20° off) in about one frame in ten; over a video, the branch that
/// reprojects better over time is the true one. The same lossless frames go through
/// `posewatch pose` as photographs (no continuity) and as a video (continuity): the video
/// must have at most half the flips. Measured: 28 flips of 300 as photographs, 11 as a video.
/// The sequence is fixed by its seed, so the figures are too. (At σ 6 the fitted corner model
/// leaves only 9 flips as photographs, where cornerSubPix alone left 42: too few to judge
/// continuity by.) Flips after the board passes through facing the camera, where the
/// branches meet and history cannot say which is which, remain.
#[test]
fn continuity_halves_planar_flips_in_a_video() {
    let dir = tempfile::tempdir().unwrap();
    let cam = repo("configs/camera_640x480.yml");
    let seq = dir.path().join("seq");
    let out = run(&[
        "synth",
        "--camera",
        cam.to_str().unwrap(),
        "--trajectory",
        "hover",
        "--near",
        "3.7",
        "--noise",
        "12",
        "--lighting",
        "low-contrast",
        "--seconds",
        "20",
        "--fps",
        "15",
        "--seed",
        "5",
        "--format",
        "both",
        "--out",
        seq.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let truth = seq.join("truth.csv");
    let frames: Vec<String> = (0..300).map(|i| seq.join(format!("frames/{i:06}.png")).display().to_string()).collect();
    let base = ["pose", "--camera", cam.to_str().unwrap(), "--board", "4x5", "--square", "0.05", "--out"];
    let photos = dir.path().join("photos.csv");
    let mut args: Vec<&str> = base.to_vec();
    args.push(photos.to_str().unwrap());
    args.extend(frames.iter().map(String::as_str));
    assert!(run(&args).status.success());
    let video = dir.path().join("video.csv");
    let mut args: Vec<&str> = base.to_vec();
    let v = seq.join("video.avi");
    args.extend([video.to_str().unwrap(), v.to_str().unwrap()]);
    assert!(run(&args).status.success());
    let flips = |p: &std::path::Path| rotation_errors(p, &truth).iter().filter(|e| **e > 10.0).count();
    let (as_photos, as_video) = (flips(&photos), flips(&video));
    eprintln!("flips beyond 10°: {as_photos} as photographs, {as_video} as a video");
    assert!(as_photos >= 15, "the sequence should be ambiguous frame by frame, yet only {as_photos} flips");
    assert!(2 * as_video <= as_photos, "{as_video} flips in the video against {as_photos} in photographs");
}

/// `posewatch synth` writes what it says: a truth row per frame with the pose columns of
/// poses.csv, lossless PNG frames and the same frames as a video, frames without the board
/// and frames with part of it hidden; and `posewatch pose` on those frames finds the truth.
/// Tolerances: at 1–2 m a pose is good to a few mm and a few tenths of a degree
/// (BENCHMARKS.md); 2 cm and 2° leave room for the worst frame, not for a wrong pose.
#[test]
fn synth_writes_frames_and_truth_that_pose_recovers() {
    let dir = tempfile::tempdir().unwrap();
    let cam = repo("configs/camera_640x480.yml");
    let seq = dir.path().join("seq");
    let out = run(&[
        "synth",
        "--camera",
        cam.to_str().unwrap(),
        "--trajectory",
        "random",
        "--near",
        "1",
        "--far",
        "2",
        "--absent",
        "0.2",
        "--occlusion",
        "0.3",
        "--seconds",
        "4",
        "--fps",
        "15",
        "--format",
        "both",
        "--out",
        seq.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let (header, truth) = csv(&seq.join("truth.csv"));
    assert_eq!(header.join(","), format!("{},board_present,corners_visible,occluded,distance_m,omega_x_dps,omega_y_dps,omega_z_dps,v_x_mps,v_y_mps,v_z_mps", posewatch_stages::vision::pose_files::POSE_COLUMNS));
    assert_eq!(truth.len(), 60);
    let absent: Vec<&Vec<String>> = truth.iter().filter(|r| r[12] == "0").collect();
    let hidden: Vec<&Vec<String>> = truth.iter().filter(|r| r[12] == "1" && r[14] == "1").collect();
    assert!(!absent.is_empty() && !hidden.is_empty(), "{} absent, {} occluded of 60", absent.len(), hidden.len());
    assert!(absent.iter().all(|r| r[3].is_empty()), "a frame without the board has no pose");
    let tum = std::fs::read_to_string(seq.join("truth.tum")).unwrap();
    assert_eq!(tum.lines().count(), 60 - absent.len());

    // The video holds the same pixels as the PNG frames (FFV1 is lossless).
    let mut video =
        opencv::videoio::VideoCapture::from_file(seq.join("video.avi").to_str().unwrap(), opencv::videoio::CAP_ANY)
            .unwrap();
    let mut from_video = Mat::default();
    for i in [0, 17] {
        video.set(opencv::videoio::CAP_PROP_POS_FRAMES, i as f64).unwrap();
        assert!(video.read(&mut from_video).unwrap());
        let png = opencv::imgcodecs::imread(
            seq.join(format!("frames/{i:06}.png")).to_str().unwrap(),
            opencv::imgcodecs::IMREAD_COLOR,
        )
        .unwrap();
        assert_eq!(from_video.data_bytes().unwrap(), png.data_bytes().unwrap(), "frame {i}");
    }

    let poses = dir.path().join("poses.csv");
    let frames: Vec<String> = (0..60).map(|i| seq.join(format!("frames/{i:06}.png")).display().to_string()).collect();
    let mut args = vec![
        "pose",
        "--camera",
        cam.to_str().unwrap(),
        "--board",
        "4x5",
        "--square",
        "0.05",
        "--out",
        poses.to_str().unwrap(),
    ];
    args.extend(frames.iter().map(String::as_str));
    assert!(run(&args).status.success());
    let (_, rows) = csv(&poses);
    let truth_of: std::collections::HashMap<&str, &Vec<String>> = truth.iter().map(|r| (r[1].as_str(), r)).collect();
    let whole = truth.iter().filter(|r| r[12] == "1" && r[13] == "20").count();
    assert!(rows.len() * 10 >= whole * 9, "{} poses for {whole} frames with the whole board in view", rows.len());
    for row in &rows {
        let t = truth_of[row[1].as_str()];
        assert_eq!(t[12], "1", "{}: a pose where there is no board", row[1]);
        let v = |r: &[String], i: usize| {
            Vector3::new(r[i].parse().unwrap(), r[i + 1].parse().unwrap(), r[i + 2].parse::<f64>().unwrap())
        };
        let t_err = (v(row, 3) - v(t, 3)).norm();
        let r_err = angle_between(&matrix_from_rvec(v(row, 6).into()), &matrix_from_rvec(v(t, 6).into())).to_degrees();
        assert!(t_err < 0.02 && r_err < 2.0, "{}: off by {t_err:.3} m and {r_err:.2}°", row[1]);
    }
}

/// The field look as a USB camera streams it: the MJPEG video holds the very JPEG frames that
/// `--format jpeg` writes (FFmpeg's decoder within 1 grey level of libjpeg's), and its poses
/// are near the truth. Tolerances: with a 25 ms rolling shutter the board at 30–85 °/s is
/// sheared by up to 20 px, which no global-shutter solve removes: on a hand-held session at
/// 1.3–2.3 m the median translation error of a global-shutter solve is 1.5 mm and the 90th
/// percentile 6 mm (BENCHMARKS.md), so every pose within 4 cm and 2.5°. This session's
/// median is 1.07 mm; under 2 mm it must be, for a truth stamped at the first row's instant
/// (12.5 ms early) gives 3.05 mm: tried. Then the rolling-shutter solve, ≥ 3× better.
#[test]
fn a_field_camera_streams_mjpeg_that_pose_recovers() {
    let dir = tempfile::tempdir().unwrap();
    let cam = repo("configs/camera_640x480.yml");
    let synth = |format: &str| {
        let out = dir.path().join(format);
        let r = run(&[
            "synth",
            "--camera",
            cam.to_str().unwrap(),
            "--board",
            "4x5",
            "--square",
            "0.1",
            "--trajectory",
            "handheld",
            "--near",
            "1.3",
            "--far",
            "2.3",
            "--seconds",
            "3",
            "--seed",
            "3",
            "--look",
            "field",
            "--format",
            format,
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(r.status.success(), "{}", text(&r.stderr));
        out
    };
    let (mjpeg, jpeg) = (synth("mjpeg"), synth("jpeg"));
    let truth_text = std::fs::read_to_string(mjpeg.join("truth.csv")).unwrap();
    let (_, truth) = csv(&mjpeg.join("truth.csv"));
    assert_eq!(truth.len(), 90);
    let mut video = opencv::videoio::VideoCapture::from_file(
        mjpeg.join("video.avi").to_str().unwrap(),
        opencv::videoio::CAP_FFMPEG,
    )
    .unwrap();
    let (mut from_video, mut grey) = (Mat::default(), Mat::default());
    for i in 0..90 {
        assert!(video.read(&mut from_video).unwrap(), "frame {i} missing from the video");
        opencv::imgproc::cvt_color(&from_video, &mut grey, opencv::imgproc::COLOR_BGR2GRAY, 0).unwrap();
        let file = opencv::imgcodecs::imread(
            jpeg.join(format!("frames/{i:06}.jpg")).to_str().unwrap(),
            opencv::imgcodecs::IMREAD_GRAYSCALE,
        )
        .unwrap();
        let apart = grey
            .data_bytes()
            .unwrap()
            .iter()
            .zip(file.data_bytes().unwrap())
            .map(|(a, b)| a.abs_diff(*b))
            .max()
            .unwrap();
        assert!(apart <= 1, "frame {i}: the video is {apart} grey levels from the camera's JPEG");
    }
    // The truth names frames by index in a video and by file otherwise; the poses are the same.
    let jpeg_truth = std::fs::read_to_string(jpeg.join("truth.csv")).unwrap();
    let strip = |t: &str| t.lines().map(|l| l.splitn(3, ',').nth(2).unwrap_or("").to_string()).collect::<Vec<_>>();
    assert_eq!(strip(&truth_text), strip(&jpeg_truth));

    let truth_of: std::collections::HashMap<&str, &Vec<String>> = truth.iter().map(|r| (r[1].as_str(), r)).collect();
    let whole = truth.iter().filter(|r| r[12] == "1" && r[13] == "20").count();
    // (translation error m, rotation error °, angular rate °/s) of every pose through `camera`.
    let errors = |camera: &std::path::Path, name: &str| {
        let poses = dir.path().join(name);
        let r = run(&[
            "pose",
            "--camera",
            camera.to_str().unwrap(),
            "--board",
            "4x5",
            "--square",
            "0.1",
            "--out",
            poses.to_str().unwrap(),
            mjpeg.join("video.avi").to_str().unwrap(),
        ]);
        assert!(r.status.success(), "{}", text(&r.stderr));
        let (_, rows) = csv(&poses);
        assert!(
            rows.len() * 100 >= whole * 99,
            "{name}: {} poses for {whole} frames with the whole board in view",
            rows.len()
        );
        let v = |r: &[String], i: usize| {
            Vector3::new(r[i].parse().unwrap(), r[i + 1].parse().unwrap(), r[i + 2].parse::<f64>().unwrap())
        };
        rows.iter()
            .map(|row| {
                let t = truth_of[row[1].as_str()];
                let r_err =
                    angle_between(&matrix_from_rvec(v(row, 6).into()), &matrix_from_rvec(v(t, 6).into())).to_degrees();
                ((v(row, 3) - v(t, 3)).norm(), r_err, v(t, 16).norm())
            })
            .collect::<Vec<(f64, f64, f64)>>()
    };
    let median = |mut x: Vec<f64>| {
        x.sort_by(f64::total_cmp);
        x[x.len() / 2]
    };
    let global = errors(&cam, "global.csv");
    for (i, &(t_err, r_err, _)) in global.iter().enumerate() {
        assert!(t_err < 0.04 && r_err < 2.5, "pose {i}: off by {:.1} mm and {r_err:.2}°", 1e3 * t_err);
    }
    let global_median = median(global.iter().map(|e| e.0).collect());
    assert!(global_median < 0.002, "median translation error {:.2} mm", 1e3 * global_median);

    // The same frames through a camera file that knows its readout: solved at the rows'
    // instants, the errors fall. Measured here: translation 1.07 → 0.19 mm, rotation 0.58 →
    // 0.08°, and at 45 °/s and more 1.24 → 0.20 mm; the issue asks ≥ 3× at 60 °/s.
    let rolling_cam = dir.path().join("camera_rolling.yml");
    std::fs::write(&rolling_cam, std::fs::read_to_string(&cam).unwrap() + "readout_ms: 25.\n").unwrap();
    let rolling = errors(&rolling_cam, "rolling.csv");
    for (what, k) in [("translation", 0), ("rotation", 1)] {
        let pick = |e: &[(f64, f64, f64)], fast: bool| {
            median(e.iter().filter(|x| !fast || x.2 >= 45.0).map(|x| [x.0, x.1][k]).collect())
        };
        for fast in [false, true] {
            let (g, r) = (pick(&global, fast), pick(&rolling, fast));
            assert!(
                g >= 3.0 * r,
                "{what}{}: median {g:.5} with a global-shutter solve, {r:.5} with the rolling one",
                if fast { " at 45 °/s and more" } else { "" }
            );
        }
    }
}

/// Frames as a USB camera delivers them: some never come, some come again under a later
/// stamp, and every stamp is late by the transfer. The video, the truth and FRAMES.csv agree
/// row for row: a repeat is the frame before it, pixel for pixel, with its truth instant and
/// a stamp a period or more later; every stamp is at or after its instant and within 5σ of
/// jitter; the shares are what was asked (±4σ of a binomial over 240 slots); `pose` gives a
/// pose to every new frame and none to a repeat.
#[test]
fn synth_delivers_frames_as_a_usb_camera_does() {
    let dir = tempfile::tempdir().unwrap();
    let cam = repo("configs/camera_640x480.yml");
    let out = dir.path().join("usb");
    let r = run(&[
        "synth",
        "--camera",
        cam.to_str().unwrap(),
        "--board",
        "4x5",
        "--square",
        "0.1",
        "--trajectory",
        "flight",
        "--seconds",
        "8",
        "--format",
        "video",
        "--drop",
        "0.1",
        "--repeat",
        "0.1",
        "--frame-jitter-ms",
        "3",
        "--camera-lag",
        "0.05",
        "--t0-unix",
        "1000",
        "--supersample",
        "1",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(r.status.success(), "{}", text(&r.stderr));
    let (_, truth) = csv(&out.join("truth.csv"));
    let (_, stamps) = csv(&out.join("FRAMES.csv"));
    assert_eq!(truth.len(), stamps.len());
    let slots = 240.0;
    let dropped = slots - truth.len() as f64;
    assert!((dropped / slots - 0.1).abs() < 4.0 * (0.09f64 / slots).sqrt(), "{dropped} of 240 dropped");
    let mut video =
        opencv::videoio::VideoCapture::from_file(out.join("video.avi").to_str().unwrap(), opencv::videoio::CAP_ANY)
            .unwrap();
    let (mut frame, mut before) = (Mat::default(), Mat::default());
    let mut repeats = 0;
    for (k, (t, s)) in truth.iter().zip(&stamps).enumerate() {
        assert_eq!(t[1], s[0], "row {k}: truth and FRAMES.csv name different frames");
        assert!(video.read(&mut frame).unwrap(), "frame {k} missing from the video");
        let instant: f64 = t[2].parse().unwrap();
        let late = s[1].parse::<f64>().unwrap() - 1000.0 + 0.05 - instant;
        let repeat = k > 0 && t[2] == truth[k - 1][2];
        if repeat {
            repeats += 1;
            assert_eq!(
                frame.data_bytes().unwrap(),
                before.data_bytes().unwrap(),
                "row {k}: a repeat that is not the frame before"
            );
            assert!(late >= 1.0 / 30.0 - 1e-6, "row {k}: a repeat stamped {:.1} ms after its instant", late * 1e3);
        } else {
            assert!((-1e-6..0.015).contains(&late), "row {k}: stamped {:.2} ms after its instant (σ 3 ms)", late * 1e3);
            if k > 0 {
                assert_ne!(
                    frame.data_bytes().unwrap(),
                    before.data_bytes().unwrap(),
                    "row {k}: a new instant with the old image"
                );
            }
        }
        frame.copy_to(&mut before).unwrap();
    }
    assert!((repeats as f64 / slots - 0.1).abs() < 4.0 * (0.09f64 / slots).sqrt(), "{repeats} of 240 repeated");
    // The pose stage knows a repeat by its corners and gives it no pose: a stale pose under a
    // later stamp is worse than none. Every new frame with the whole board keeps its pose.
    let poses = dir.path().join("poses.csv");
    let r = run(&[
        "pose",
        "--camera",
        cam.to_str().unwrap(),
        "--board",
        "4x5",
        "--square",
        "0.1",
        "--out",
        poses.to_str().unwrap(),
        out.join("video.avi").to_str().unwrap(),
    ]);
    assert!(r.status.success(), "{}", text(&r.stderr));
    let (_, rows) = csv(&poses);
    let posed: std::collections::HashSet<&str> = rows.iter().map(|r| r[1].as_str()).collect();
    for (k, t) in truth.iter().enumerate() {
        let repeat = k > 0 && t[2] == truth[k - 1][2];
        if repeat {
            assert!(!posed.contains(t[1].as_str()), "frame {}: a repeat was posed", t[1]);
        } else if t[12] == "1" && t[13] == "20" {
            assert!(posed.contains(t[1].as_str()), "frame {}: a new frame with the whole board has no pose", t[1]);
        }
    }
}

/// Bad input to synth: each gets a clear error naming what was wrong, and exit status 2.
#[test]
fn synth_refuses_bad_input_with_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    let cam = repo("configs/camera_640x480.yml");
    let out_dir = dir.path().join("o");
    let partial = dir.path().join("partial.yml");
    std::fs::write(&partial, "%YAML:1.0\n---\nimage_width: 640\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 500., 0., 320., 0., 500., 240., 0., 0., 1. ]\ndistortion_coefficients: !!opencv-matrix\n   rows: 1\n   cols: 5\n   dt: d\n   data: [ 0., 0., 0., 0., 0. ]\n").unwrap();
    let cases: [(Vec<&str>, String); 9] = [
        (vec!["--camera", partial.to_str().unwrap()], format!("{}: missing field `image_height`", partial.display())),
        (vec!["--camera", cam.to_str().unwrap(), "--board", "5x5"], "rotation-symmetric".into()),
        (vec!["--camera", cam.to_str().unwrap(), "--board", "4by5"], "expected COLSxROWS".into()),
        (
            vec!["--camera", cam.to_str().unwrap(), "--absent", "1.5"],
            "absent 1.5: expected a share of frames from 0 to 1".into(),
        ),
        (
            vec!["--camera", cam.to_str().unwrap(), "--jpeg-quality", "101"],
            "--jpeg-quality: jpeg_quality 101: expected 1 to 100".into(),
        ),
        (vec!["--camera", cam.to_str().unwrap(), "--format", "mjpeg"], "--format mjpeg: needs a --jpeg-quality".into()),
        (
            vec!["--camera", cam.to_str().unwrap(), "--look", "field", "--fps", "60"],
            "readout 25 ms: expected 0 to less than the frame period, 16.7 ms at 60 frames/s".into(),
        ),
        (
            vec!["--camera", cam.to_str().unwrap(), "--drop", "0.7"],
            "--drop: drop 0.7: expected a share of frames from 0 to less than 0.5".into(),
        ),
        (
            vec!["--camera", cam.to_str().unwrap(), "--vibration-deg", "9"],
            "vibration 9°: expected an RMS of 0 to 5 degrees".into(),
        ),
    ];
    for (extra, expected) in cases {
        let mut args = vec!["synth", "--seconds", "0.1", "--out", out_dir.to_str().unwrap()];
        args.extend(extra.iter());
        let out = run(&args);
        assert_eq!(out.status.code(), Some(2), "{extra:?}: {}", text(&out.stderr));
        assert!(text(&out.stderr).contains(&expected), "{extra:?}: {}", text(&out.stderr));
    }
}

/// The search budget and tracking, by their bookkeeping rather than by the clock: with a
/// budget far below one search, the first frame is searched and then, as long as the board
/// stays in view, it is found around its last position without any whole-frame search; once
/// it is gone, frames are passed over (not searched) until the budget has paid for the search.
#[test]
fn tracking_keeps_the_board_and_the_budget_passes_over_frames() {
    let camera = camera();
    let board = Board::parse("4x5", 0.05, false).unwrap();
    let settings = Settings { absent: 0.0, ..Settings::new(camera.clone(), board, Trajectory::Hover, 30.0, 1.0) };
    let mut seq = settings.build().unwrap();
    let mut img = frame(&camera);
    let search =
        posewatch_stages::vision::detector::Search { track: true, follow: true, classic_first: true, budget_ms: 0.001 };
    let mut finder = CornerFinder::with_search(board, Detector::Sb, SUBPIX_HALF_MAX, search).unwrap();
    for index in 0..20 {
        seq.renderer
            .render(&seq.script.shot(index), Some(&seq.script), index, 2, img.data_bytes_mut().unwrap())
            .unwrap();
        assert_eq!(finder.find(&img).unwrap(), Ok(()), "frame {index}");
    }
    let t = finder.tally();
    assert_eq!((t.searched, t.followed + t.tracked, t.over_budget), (1, 19, 0), "{t:?}");
    // A hovering board is predicted well from its last two frames: after the first frame it
    // is followed, not detected again.
    assert!(t.followed >= 17, "{t:?}");
    // The board leaves: a blank frame is tried around the last position, then passed over.
    let blank = Shot { t_s: 0.0, pose: None, occluder: None };
    for index in 0..5 {
        seq.renderer.render(&blank, None, index, 2, img.data_bytes_mut().unwrap()).unwrap();
        assert_eq!(finder.find(&img).unwrap(), Err(posewatch_stages::vision::detector::Miss::OverBudget));
    }
    assert_eq!(finder.tally().searched, 1);
}

/// SB's second, stretched search only where it may help: on a stream that never shows the
/// board, on the first frame and every eighth missed in a row; once the board was found, on
/// every missed frame for the next 30; then every eighth again.
#[test]
fn the_stretched_search_runs_only_where_it_may_help() {
    let camera = camera();
    let board = Board::parse("4x5", 0.05, false).unwrap();
    let settings = Settings { absent: 0.0, ..Settings::new(camera.clone(), board, Trajectory::Hover, 30.0, 1.0) };
    let mut seq = settings.build().unwrap();
    let mut img = frame(&camera);
    let mut finder = CornerFinder::new(board, Detector::Sb, SUBPIX_HALF_MAX).unwrap();
    let blank = Shot { t_s: 0.0, pose: None, occluder: None };
    let mut empty = |finder: &mut CornerFinder, img: &mut Mat, frames: u64| {
        for index in 0..frames {
            seq.renderer.render(&blank, None, index, 2, img.data_bytes_mut().unwrap()).unwrap();
            assert!(finder.find(img).unwrap().is_err(), "empty frame {index}");
        }
    };
    empty(&mut finder, &mut img, 20);
    assert_eq!(finder.tally().stretched, 3, "frames 0, 8 and 16 of 20: {:?}", finder.tally());
    let mut seq = settings.build().unwrap();
    seq.renderer.render(&seq.script.shot(0), Some(&seq.script), 0, 2, img.data_bytes_mut().unwrap()).unwrap();
    assert_eq!(finder.find(&img).unwrap(), Ok(()));
    let before = finder.tally().stretched;
    empty(&mut finder, &mut img, 46);
    // 30 misses after the find, then misses 32 and 40 (every eighth from the 32nd).
    assert_eq!(finder.tally().stretched - before, 32, "{:?}", finder.tally());
}

/// A still scene is not searched again and again: on a stream of empty frames of grass (new
/// noise in each), every frame of the first 30 is searched whole; after them only every
/// eighth, the rest passed over as unchanged, also when the exposure brightens the whole
/// view by a quarter. A board that comes into view changes the scene and is found in the
/// very frame it appears in.
#[test]
fn a_still_scene_is_searched_again_only_when_it_changes() {
    use posewatch_stages::synthetic::look::Background;
    use posewatch_stages::vision::detector::{Miss, Search};
    let camera = camera();
    let board = Board::parse("4x5", 0.05, false).unwrap();
    let look = Look { background: Background::Grass, seed: 7, ..Look::default() };
    let settings = Settings { absent: 0.0, look, ..Settings::new(camera.clone(), board, Trajectory::Hover, 30.0, 1.0) };
    let mut seq = settings.build().unwrap();
    let mut img = frame(&camera);
    let stream = Search { track: true, follow: true, classic_first: true, budget_ms: 0.0 };
    let mut finder = CornerFinder::with_search(board, Detector::Sb, SUBPIX_HALF_MAX, stream).unwrap();
    let blank = Shot { t_s: 0.0, pose: None, occluder: None };
    for index in 0..60 {
        seq.renderer.render(&blank, None, index, 2, img.data_bytes_mut().unwrap()).unwrap();
        assert!(finder.find(&img).unwrap().is_err(), "empty frame {index}");
    }
    let t = finder.tally();
    // Misses 0–29, then 32, 40, 48 and 56.
    assert_eq!((t.searched, t.unchanged), (34, 26), "{t:?}");
    seq.renderer.render(&blank, None, 60, 2, img.data_bytes_mut().unwrap()).unwrap();
    // An auto exposure's step: 20 % darker (not brighter, which would clip the brightest
    // blades at 255 and change those cells for real, so the frame would rightly be searched).
    let mut darker = Mat::default();
    img.convert_to(&mut darker, -1, 0.8, 0.0).unwrap();
    assert_eq!(finder.find(&darker).unwrap(), Err(Miss::Unchanged), "{:?}", finder.tally());
    seq.renderer.render(&seq.script.shot(0), Some(&seq.script), 61, 2, img.data_bytes_mut().unwrap()).unwrap();
    assert_eq!(finder.find(&img).unwrap(), Ok(()), "the board came into view: {:?}", finder.tally());
    assert_eq!(finder.tally().searched, 35, "{:?}", finder.tally());
}

/// Lattice points (i0..i0+4, 0..5) of a 4x5 board of 50 mm squares at pose (r, t), projected
/// by OpenCV's projectPoints: the truth by another road than the renderer's.
fn lattice_4x5(
    camera: &Camera,
    r: &nalgebra::Matrix3<f64>,
    t: &Vector3<f64>,
    i0: i32,
) -> opencv::core::Vector<opencv::core::Point2f> {
    use opencv::core::{Point2f, Point3f, Vector};
    let object: Vector<Point3f> = (0..5)
        .flat_map(|j| (0..4).map(move |i| Point3f::new(((i + i0) as f64 * 0.05) as f32, (j as f64 * 0.05) as f32, 0.0)))
        .collect();
    let mut image = Vector::<Point2f>::new();
    let rv = posewatch_stages::maths::geometry::rvec_from_matrix(r);
    let (rvec, tvec) = (Mat::from_slice(&rv).unwrap(), Mat::from_slice(t.as_slice()).unwrap());
    opencv::calib3d::project_points(
        &object,
        &rvec,
        &tvec,
        &camera.matrix(),
        &camera.dist_mat(),
        &mut image,
        &mut opencv::core::no_array(),
        0.0,
    )
    .unwrap();
    image
}

/// A grid one column off, which takes the board's edge against its white margin for a column
/// of corners, is a perfect grid for PnP (it fits to a tenth of a pixel and gives a pose a
/// square away, or turned by 90° if the detector reads it transposed, as OpenCV's SB detector
/// once did on a 720p frame). The colours of the squares around it give it away: the
/// orientation rule must refuse it, and take the true grid. In the sun too, where a hard
/// shadow edge leaves the lit black squares darker than the shaded white ones and a glare
/// lifts its black squares above them, so no one threshold tells black from white.
#[test]
fn a_grid_one_column_off_is_refused() {
    let camera = camera();
    let board = Board::parse("4x5", 0.05, false).unwrap();
    for lighting in [Lighting::Even, Lighting::Sun] {
        let look = Look { lighting, ..Look::default() };
        let mut renderer = Renderer::new(&camera, board, 3, &look).unwrap();
        let mut img = frame(&camera);
        let r = matrix_from_euler([0.1, -0.15, 0.2]);
        let t = Vector3::new(0.0, 0.0, 1.0) - r * Vector3::from(board.centre());
        renderer
            .render(&Shot { t_s: 0.0, pose: Some((r, t)), occluder: None }, None, 0, 1, img.data_bytes_mut().unwrap())
            .unwrap();
        let mut grey = Mat::default();
        opencv::imgproc::cvt_color(&img, &mut grey, opencv::imgproc::COLOR_BGR2GRAY, 0).unwrap();
        let grid = |i0: i32| lattice_4x5(&camera, &r, &t, i0);
        let mut truth = grid(0);
        assert_eq!(
            posewatch_stages::vision::orientation::canonicalise(&mut truth, &board, &grey),
            Ok(()),
            "{lighting:?}"
        );
        for i0 in [1, -1] {
            let mut off = grid(i0);
            let err = posewatch_stages::vision::orientation::canonicalise(&mut off, &board, &grey).unwrap_err();
            assert!(err.contains("not the board's grid"), "{lighting:?}, {i0}: {err}");
        }
    }
}

/// Following trusts how well the board was predicted, not how slowly it moves, because a
/// lattice predicted a whole square off converges onto the neighbouring corners and must then
/// be refused. Here the board jumps by exactly one square (along x, along y, diagonally, and
/// back) between two frames, where following predicts it still: the grid it would take is the
/// true grid shifted by one lattice step, a perfect grid of corners. The finder must refuse it
/// and find the board's own corners, as OpenCV projects them, by detection.
#[test]
fn following_refuses_a_lattice_one_square_off() {
    let camera = camera();
    let board = Board::parse("4x5", 0.05, false).unwrap();
    let mut renderer = Renderer::new(&camera, board, 3, &Look::default()).unwrap();
    let r = matrix_from_euler([0.15, -0.1, 0.3]);
    let t0 = Vector3::new(0.0, 0.0, 1.2) - r * Vector3::from(board.centre());
    for (di, dj) in [(1.0, 0.0), (0.0, 1.0), (1.0, 1.0), (-1.0, 0.0)] {
        let search = posewatch_stages::vision::detector::Search {
            track: true,
            follow: true,
            classic_first: true,
            budget_ms: 0.0,
        };
        let mut finder = CornerFinder::with_search(board, Detector::Sb, SUBPIX_HALF_MAX, search).unwrap();
        let mut img = frame(&camera);
        let mut grey = Mat::default();
        let jumped = t0 + r * Vector3::new(0.05 * di, 0.05 * dj, 0.0);
        // Following needs the board's velocity, so two frames: the third frame is followed.
        for (k, t) in [t0, t0, t0, jumped].iter().enumerate() {
            renderer
                .render(
                    &Shot { t_s: k as f64 / 30.0, pose: Some((r, *t)), occluder: None },
                    None,
                    k as u64,
                    1,
                    img.data_bytes_mut().unwrap(),
                )
                .unwrap();
            assert_eq!(finder.find(&img).unwrap(), Ok(()), "jump ({di}, {dj}), frame {k}");
        }
        let tally = finder.tally();
        assert_eq!((tally.searched, tally.followed, tally.tracked), (1, 1, 2), "jump ({di}, {dj}): {tally:?}");
        let mut truth = lattice_4x5(&camera, &r, &jumped, 0);
        opencv::imgproc::cvt_color(&img, &mut grey, opencv::imgproc::COLOR_BGR2GRAY, 0).unwrap();
        posewatch_stages::vision::orientation::canonicalise(&mut truth, &board, &grey).unwrap();
        // The renderer's corners agree with OpenCV's projection to a few hundredths of a pixel
        // (3x3 supersampling); a lattice one square off is 20-30 px away.
        for (k, (found, want)) in finder.corners().iter().zip(truth.iter()).enumerate() {
            let off = (found - want).norm();
            assert!(off < 0.3, "jump ({di}, {dj}): corner {k} is {off:.2} px from the board's own");
        }
    }
}

/// Partial views: the same scripted views, every one with a bar across 25–50 % of the board,
/// rendered once with a chessboard and once with a ChArUco board of the same lattice. The
/// chessboard gives a pose only where every inner corner still shows; the ChArUco board
/// gives one in most frames, and each is right within its own reported uncertainty: every
/// coordinate within 4σ (σ from the pose's covariance, which the NEES test shows to be
/// consistent) plus 1 mm or 0.2°. A partial view of 8–12 corners at the image's edge has σ of
/// up to a degree, so a fixed tolerance would be either loose for whole views or wrong here.
#[test]
fn a_charuco_board_gives_poses_where_part_of_it_is_hidden() {
    let dir = tempfile::tempdir().unwrap();
    let cam = repo("configs/camera_640x480.yml");
    let mut found = Vec::new();
    for board in ["4x5", "charuco:4x5"] {
        let seq = dir.path().join(board.replace(':', "_"));
        let out = run(&[
            "synth",
            "--camera",
            cam.to_str().unwrap(),
            "--board",
            board,
            "--square",
            "0.05",
            "--trajectory",
            "random",
            "--near",
            "0.6",
            "--far",
            "1.2",
            "--max-tilt",
            "40",
            "--occlusion",
            "1",
            "--seconds",
            "4",
            "--fps",
            "15",
            "--out",
            seq.to_str().unwrap(),
        ]);
        assert!(out.status.success(), "{}", text(&out.stderr));
        let poses = seq.join("poses.csv");
        let frames: Vec<String> =
            (0..60).map(|i| seq.join(format!("frames/{i:06}.png")).display().to_string()).collect();
        let mut args = vec![
            "pose",
            "--camera",
            cam.to_str().unwrap(),
            "--board",
            board,
            "--square",
            "0.05",
            "--out",
            poses.to_str().unwrap(),
        ];
        args.extend(frames.iter().map(String::as_str));
        let out = run(&args);
        // Without a single pose, `pose` says so and exits 2 (the usual cause is a wrong size).
        let none =
            out.status.code() == Some(2) && text(&out.stderr).contains("no 4x5 board found in any of the 60 frames");
        assert!(out.status.success() || none, "{}", text(&out.stderr));
        let (_, truth) = csv(&seq.join("truth.csv"));
        let truth_of: std::collections::HashMap<&str, &Vec<String>> =
            truth.iter().map(|r| (r[1].as_str(), r)).collect();
        let (_, rows) = csv(&poses);
        for row in &rows {
            let t = truth_of[row[1].as_str()];
            // Columns 3–5 are tx..tz (m) and 9–11 roll..yaw (°); 15–20 their σ.
            // The rotation error as the study defines it: R_true⁻¹·R_est (board frame), read
            // by nalgebra's Euler angles, from the rvec columns 6–8.
            let rv = |r: &[String]| matrix_from_rvec([6, 7, 8].map(|i| r[i].parse::<f64>().unwrap()));
            let (er, ep, ey) = nalgebra::Rotation3::from_matrix_unchecked(rv(t).transpose() * rv(row)).euler_angles();
            let rot_err = [er, ep, ey].map(f64::to_degrees);
            for (k, col) in [3, 4, 5, 9, 10, 11].into_iter().enumerate() {
                let (est, tru, sigma): (f64, f64, f64) =
                    (row[col].parse().unwrap(), t[col].parse().unwrap(), row[15 + k].parse().unwrap());
                let (err, floor) = if k < 3 { (est - tru, 0.001) } else { (rot_err[k - 3], 0.2) };
                assert!(
                    err.abs() <= 4.0 * sigma + floor,
                    "{board} {}: {} off by {err:.4} with σ {sigma:.4} ({} corners)",
                    row[1],
                    ["tx", "ty", "tz", "roll", "pitch", "yaw"][k],
                    row[13]
                );
            }
            if board == "4x5" {
                assert_eq!(t[13], "20", "{}: a chessboard pose with only {} corners in view", row[1], t[13]);
            }
        }
        found.push(rows.len());
    }
    eprintln!("poses from 60 partly hidden views: chessboard {}, ChArUco {}", found[0], found[1]);
    assert!(found[1] >= 30 && found[1] >= 2 * found[0], "chessboard {} poses, ChArUco {}", found[0], found[1]);
}
