//! The vision numerics against the renderer's exact truth: board orientation for every
//! detector, the covariance's consistency (NEES), and continuity in a video.

mod common;

use common::*;
use nalgebra::{Matrix6, Vector3, Vector6};
use opencv::core::{Mat, CV_8UC3};
use opencv::prelude::*;
use posewatch_stages::board::Board;
use posewatch_stages::camera::Camera;
use posewatch_stages::geometry::{angle_between, euler_from_matrix, matrix_from_euler, matrix_from_rvec};
use posewatch_stages::render::{Look, Renderer};
use posewatch_stages::synthetic::Settings;
use posewatch_stages::trajectory::{Shot, Trajectory};
use posewatch_stages::vision::detector::{Detector, SUBPIX_HALF_MAX};
use posewatch_stages::vision::{CornerFinder, PnpSolver, SolverOptions};

fn camera() -> Camera {
    Camera::load(&repo("configs/camera_640x480.yml")).unwrap()
}

fn frame(camera: &Camera) -> Mat {
    Mat::new_rows_cols_with_default(camera.height as i32, camera.width as i32, CV_8UC3, 0.into()).unwrap()
}

fn corners(finder: &CornerFinder) -> Vec<[f32; 2]> {
    finder.corners().iter().map(|p| [p.x, p.y]).collect()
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
            renderer.render(&shot, 0, 1, img.data_bytes_mut().unwrap()).unwrap();
            for detector in [Detector::Sb, Detector::Classic] {
                let mut finder = CornerFinder::new(board, detector, SUBPIX_HALF_MAX);
                assert_eq!(finder.find(&img).unwrap(), Ok(()), "{size} {detector:?} at {turn}°: not found");
                let mut solver = PnpSolver::new(&camera, &board, &SolverOptions::new("ippe-lm")).unwrap();
                let p = solver.solve(&corners(&finder), 0.0).unwrap();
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
    let settings = Settings { near_m: 1.0, far_m: 2.5, max_tilt_deg: 45.0, ..Settings::new(camera.clone(), board, Trajectory::Random, 30.0, 200.0 / 30.0) };
    let mut seq = settings.build().unwrap();
    let mut img = frame(&camera);
    let mut finder = CornerFinder::new(board, Detector::Sb, SUBPIX_HALF_MAX);
    let mut solver = PnpSolver::new(&camera, &board, &SolverOptions::new("ippe-lm")).unwrap();
    let mut nees = Vec::new();
    for index in 0..seq.frames {
        let shot = seq.script.shot(index);
        let (r, t) = shot.pose.unwrap();
        seq.renderer.render(&shot, index, 2, img.data_bytes_mut().unwrap()).unwrap();
        if finder.find(&img).unwrap().is_err() {
            continue;
        }
        let Ok(p) = solver.solve(&corners(&finder), shot.t_s) else { continue };
        let truth = euler_from_matrix(&r);
        let wrap = |a: f64| (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
        let e = Vector6::new(p.tvec[0] - t.x, p.tvec[1] - t.y, p.tvec[2] - t.z, wrap(p.euler[0] - truth[0]), wrap(p.euler[1] - truth[1]), wrap(p.euler[2] - truth[2]));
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
