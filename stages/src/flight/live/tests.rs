//! A live comparison's estimates against the order its inputs happen to arrive in.

use std::io::BufWriter;

use nalgebra::{Isometry3, Translation3, UnitQuaternion};

use super::{LiveComparison, Settings};
use crate::flight::track::Hold;
use crate::messages::{Banded, Pose, QuadPose, SourceTag, FRESH_ATTITUDE, FRESH_POSITION};

/// Telemetry's clock is this far ahead of the camera's.
const CLOCK_S: f64 = 0.15;

/// A uniform number in [-1, 1) from `k` (splitmix64): the drone's noise, the same every run.
fn noise(k: u64) -> f64 {
    let mut z = k.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    (z ^ (z >> 31)) as f64 / u64::MAX as f64 * 2.0 - 1.0
}

/// Where the drone truly is at `t` (s): a slow sway about a hover 2 m up.
fn truth(t: f64) -> ([f64; 3], [f64; 3]) {
    let ned = [0.3 * (0.4 * t).sin(), 0.2 * (0.3 * t).cos(), -2.0 + 0.1 * (0.5 * t).sin()];
    let rpy = [0.08 * (0.7 * t).sin(), 0.06 * (0.9 * t).cos(), 0.3 + 0.2 * (0.2 * t).sin()];
    (ned, rpy)
}

/// One input's message (a test's few thousand: their size is no matter).
#[allow(clippy::large_enum_variant)]
enum Message {
    Pose(Banded),
    Quad(QuadPose),
}

/// A 40 s flight: camera poses at 30 fps, exact, of a board on this mount; the drone's own
/// estimate at 50 Hz (its position at 10 Hz) with a seed-like error, 3° and 0.15 m of white
/// noise. Poses arrive `pose_late_s` after their frame, telemetry `quad_late_s` after its
/// stamp. [`estimates`] tells compare the mount is the identity: the camera pose it fits
/// cannot take the lever arm out, which leaves the clock's profile flat enough for an
/// estimate to reach the range's end (with the true mount, none does).
fn flight(pose_late_s: f64, quad_late_s: f64) -> Vec<(f64, Message)> {
    let mount = Isometry3::from_parts(
        Translation3::new(-0.15, 0.2, 0.08),
        UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, 0.0),
    );
    let launch_camera = Isometry3::from_parts(
        Translation3::new(1.5, 0.3, -0.15),
        UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, 0.4),
    );
    let body = |(n, r): ([f64; 3], [f64; 3])| {
        Isometry3::from_parts(Translation3::new(n[0], n[1], n[2]), UnitQuaternion::from_euler_angles(r[0], r[1], r[2]))
    };
    let mut out = Vec::new();
    for i in 0..1200u64 {
        let t = 100.0 + i as f64 / 30.0;
        let cb = launch_camera.inverse() * body(truth(t + CLOCK_S)) * mount;
        let mut pose = Pose::not_found(SourceTag::new(i, t, "frame"));
        pose.found = 1;
        pose.tvec = cb.translation.vector.into();
        pose.rvec = cb.rotation.scaled_axis().into();
        let banded = Banded {
            pose,
            band: [0.006, 0.006, 0.006, 0.2, 0.2, 0.2],
            sigma: [0.003, 0.003, 0.003, 0.1, 0.1, 0.1],
            in_range: 1,
            extrapolated: 0,
        };
        out.push((t + pose_late_s, Message::Pose(banded)));
    }
    for k in 0..(42 * 50) as u64 {
        let t = 99.0 + k as f64 / 50.0;
        let (ned, rpy) = truth(t);
        let e = |d: u64| noise(6 * k + d);
        let q = QuadPose {
            t_log_us: (t * 1e6).round() as u64,
            time_boot_ms: 0,
            fresh: FRESH_ATTITUDE | if k % 5 == 0 { FRESH_POSITION } else { 0 },
            rpy: std::array::from_fn(|d| rpy[d] + 3f64.to_radians() * e(d as u64)),
            ned: std::array::from_fn(|d| ned[d] + 0.15 * e(3 + d as u64)),
            attitude_age_ms: 0.0,
            position_age_ms: 0.0,
            claimed_sigma: [f64::NAN; 6],
            position_from_gps: 0,
            _pad: 0,
        };
        out.push((t + quad_late_s, Message::Quad(q)));
    }
    out.sort_by(|a, b| a.0.total_cmp(&b.0));
    out
}

/// The live estimates a comparison makes of `flight`, taking each message as it arrives.
fn estimates(flight: &[(f64, Message)]) -> Vec<(f64, f64, f64, bool)> {
    let dir = tempfile::tempdir().unwrap();
    let settings = Settings {
        // Not the flight's mount, on purpose (see `flight`).
        mount: Isometry3::identity(),
        hold: Hold::Interpolate,
        boot_clock: false,
        shared_clock: false,
        guess_s: 0.0,
        search_s: 0.5,
        step_s: 0.005,
        warmup_s: 3.0,
        settle_s: 10.0,
        reestimate_s: 5.0,
        in_range_only: false,
    };
    let csv_path = dir.path().join("compare.csv");
    let csv = BufWriter::new(std::fs::File::create(&csv_path).unwrap());
    let mut live = LiveComparison::new(settings, dir.path(), false, (csv, csv_path), None).unwrap();
    for (_, m) in flight {
        match m {
            Message::Pose(b) => drop(live.keep(b).unwrap()),
            Message::Quad(q) => live.track(q).unwrap(),
        }
        if let Some(o) = live.offsets_now().unwrap() {
            while live.compare_next(&o).unwrap().is_some() {}
        }
    }
    live.estimates.clone()
}

/// A replay gives the same live estimates whichever input's messages come first: each is
/// made from the poses up to its own and the track cut where it was due to read to. Read
/// from the track as it stood when it ran, the estimates of a video and of its frames
/// differed now and then (tests/flight.rs's `frames_give_what_the_video_gives`, on CI);
/// here, without the cut and with [`super::READ_PAST_S`] at 0, the second estimate differs
/// in its fourth digit. This flight's clock is not pinned down (the drone's noise outweighs
/// its motion), as on that flight: where the profile is flat, a little more track moves it.
#[test]
fn the_estimates_do_not_depend_on_which_input_came_first() {
    let (poses_first, telemetry_first) = (estimates(&flight(0.0, 3.0)), estimates(&flight(3.0, 0.0)));
    assert!(poses_first.len() >= 7, "{poses_first:?}");
    assert_eq!(poses_first, telemetry_first);
}

/// Where a flight does not pin its clock down, an estimate stays inside the offsets it
/// searched (±0.5 s here) and claims a σ the size of its ignorance: the fit's refinement
/// walked out of a flat profile to −0.513 s on this flight, and on a generated seed-like
/// hover to 1.6 s; held at the range's end, it claimed 78 ms there. The flight's mount is
/// not the one compare is told (see [`flight`]), so no estimate is pinned down, and none
/// may be confidently wrong: the truth within 3σ of each (at most 2.7σ, the last).
#[test]
fn an_estimate_stays_inside_the_offsets_searched() {
    let all = estimates(&flight(0.0, 0.0));
    assert!(all.iter().any(|e| e.1.abs() > 0.495), "no estimate at the range's end to judge: {all:?}");
    for (t, offset, sigma, provisional) in all {
        assert!((-0.5..=0.5).contains(&offset), "at {t} s: offset {offset} s, outside ±0.5 s");
        assert!(
            provisional && sigma > crate::flight::offsets::PINNED_SIGMA_S,
            "at {t} s: offset {offset} s claimed to σ {sigma} s"
        );
        assert!(
            (offset - CLOCK_S).abs() < 3.0 * sigma,
            "at {t} s: offset {offset} s claimed to σ {sigma} s, truth {CLOCK_S} s"
        );
        // At the range's end: the σ of an offset anywhere in it, 1 s/√12.
        if offset.abs() > 0.495 {
            assert!(sigma >= 0.288, "at {t} s: offset {offset} s, at the range's end, claimed to σ {sigma} s");
        }
    }
}
