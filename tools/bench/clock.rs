//! `posewatch bench clock --minutes 1,10,30,60`: one estimate of the offsets, as compare
//! makes it live, on flights of each length: the drone's track kept in files as the live
//! stage keeps it (its resident pages handed back before each estimate, as compare does), and
//! 2000 camera poses spread over the flight. The drone is the demo's (the seed's errors,
//! white at 200 Hz attitude and 50 Hz position), hovering and swaying; the camera exact.
//!
//! An estimate's time should not grow with the flight: it reads a fixed number of poses.
//! What it reads of the track does grow (the smoothing spans the flight, and the poses'
//! reads spread over it), and this is where that shows. The smoothing is also timed alone.

use std::time::Instant;

use nalgebra::Matrix6;
use posewatch_stages::flight::camera_track::CameraTrack;
use posewatch_stages::flight::frames::body_pose;
use posewatch_stages::flight::offsets::{camera_window_s, estimate, Clock, Sampled, PROFILE_STEP_S};
use posewatch_stages::flight::track::{with_motion, Observation, QuadTrack};
use posewatch_stages::maths::geometry::pose;
use posewatch_stages::maths::rng::Rng;
use posewatch_stages::synthetic::quad_sim::Hover;

use crate::failure::Failure;

#[derive(clap::Args)]
pub struct Args {
    /// The flights' lengths, minutes.
    #[arg(long, value_delimiter = ',', default_value = "1,10,30,60")]
    pub minutes: Vec<f64>,
    /// Estimates timed per length (the median is reported, with the range).
    #[arg(long, default_value_t = 5)]
    pub rounds: usize,
}

/// The camera's frame rate, and how many poses an estimate reads (as compare's live one).
const FPS: f64 = 30.0;
const POSES: usize = 2000;

pub fn main(a: Args) -> Result<(), Failure> {
    if a.rounds == 0 || a.minutes.iter().any(|m| !(m.is_finite() && *m >= 0.5)) {
        return Err(Failure::Input("--rounds must be at least 1, and each of --minutes at least 0.5".into()));
    }
    println!(
        "one live estimate of the offsets ({POSES} poses, clock ±0.5 s at {} ms), median of {} rounds [range]",
        PROFILE_STEP_S * 1e3,
        a.rounds
    );
    println!("{:>8} {:>10} {:>22} {:>22}", "minutes", "samples", "estimate (ms)", "smoothing alone (ms)");
    for &minutes in &a.minutes {
        let dir = tempfile::tempdir().map_err(|e| Failure::Run(format!("a folder for the track: {e}")))?;
        let (quad, poses) = flight(dir.path(), minutes * 60.0)?;
        let clock = Clock::Fit { lo: -0.5, hi: 0.5, step: PROFILE_STEP_S };
        let (mut whole, mut smoothing) = (Vec::new(), Vec::new());
        for _ in 0..a.rounds {
            quad.release(10.0);
            let started = Instant::now();
            let o = estimate(&poses, &quad, &mount(), clock).map_err(Failure::Run)?;
            whole.push(started.elapsed().as_secs_f64() * 1e3);
            std::hint::black_box(o);
            quad.release(10.0);
            let started = Instant::now();
            let (first, last) = (poses.obs[0].t_s, poses.obs[poses.obs.len() - 1].t_s);
            std::hint::black_box(quad.smoothed(0.5 / FPS, first - 0.5, last + 0.5).map_err(Failure::Run)?);
            smoothing.push(started.elapsed().as_secs_f64() * 1e3);
        }
        let samples = (minutes * 60.0 * 250.0) as usize;
        println!("{minutes:>8} {samples:>10} {:>22} {:>22}", spread(whole), spread(smoothing));
    }
    Ok(())
}

/// The board's mount on the drone, as the demo's.
fn mount() -> nalgebra::Isometry3<f64> {
    pose([-0.15, 0.2, 0.08], [180.0, 0.0, 0.0])
}

/// The drone's track in `dir` for `seconds` of the swaying hover (attitude 200 Hz, position
/// 50 Hz, with the seed's white errors), and 2000 of the camera's exact poses spread over it.
fn flight(dir: &std::path::Path, seconds: f64) -> Result<(QuadTrack, Sampled), Failure> {
    let launch_camera = pose([1.5, 0.3, -0.15], [181.0, 1.0, 22.5]);
    let mount = mount();
    let mut quad = QuadTrack::in_files(dir, false).map_err(Failure::Run)?;
    let mut rng = Rng::new(7, 0);
    let (att_deg, pos_m): ([f64; 3], f64) = ([3.27, 1.9, 2.0], 0.15);
    for k in 0..(200.0 * seconds) as usize {
        let t = k as f64 / 200.0;
        let (ned, rpy) = Hover::SWAYING.truth(t);
        let rpy: [f64; 3] = std::array::from_fn(|i| rpy[i] + att_deg[i].to_radians() * rng.normal());
        quad.push_attitude(t, rpy).map_err(Failure::Run)?;
        if k % 4 == 0 {
            let ned: [f64; 3] = std::array::from_fn(|i| ned[i] + pos_m * rng.normal());
            quad.push_position(t, ned).map_err(Failure::Run)?;
        }
    }
    let frames = (FPS * (seconds - 2.0)) as usize;
    let mut all: Vec<Observation> = (0..frames)
        .map(|i| {
            let t = i as f64 / FPS + 1.0;
            let (ned, rpy) = Hover::SWAYING.truth(t);
            let seen = launch_camera.inverse() * body_pose(ned, rpy) * mount;
            Observation::still(t, seen, Matrix6::from_diagonal_element(1e-8))
        })
        .collect();
    with_motion(&mut all);
    let picked = (0..frames).step_by(frames.div_ceil(POSES));
    let clock = Clock::Fit { lo: -0.5, hi: 0.5, step: PROFILE_STEP_S };
    let poses = Sampled {
        obs: picked.clone().map(|i| all[i]).collect(),
        frame_gaps_s: picked.clone().filter(|i| i + 1 < frames).map(|i| all[i + 1].t_s - all[i].t_s).collect(),
        camera: CameraTrack::about(picked, frames, camera_window_s(clock), |j| (all[j].t_s, all[j].camera_board)),
    };
    Ok((quad, poses))
}

/// "median [lowest–highest]" of times in ms.
fn spread(mut v: Vec<f64>) -> String {
    v.sort_by(f64::total_cmp);
    format!("{:.1} [{:.1}–{:.1}]", v[v.len() / 2], v[0], v[v.len() - 1])
}
