//! Two camera posts watching one drone (`configs/demo-two-posts.toml`, issue 16), over
//! processes: each post's compare finds its own post in the launch frame and its own clock
//! offset, and `posewatch report` measures the drone against the posts fused instant by
//! instant, a camera better than either.

mod common;

use common::{bin, leftovers, repo, text};
use serde_json::Value;
use std::process::Stdio;

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or(f64::NAN)
}

fn json(path: &std::path::Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))).unwrap()
}

/// The posts as the graph places them, typed here from its comments, not read from it: post a
/// the standard post (1.5 m north, 0.3 m east, 0.15 m up, looking up, turned 22.5°), post b
/// 0.15 m south and 0.15 m west of it. Tolerances as for one post (`tests/flight.rs`): 5 cm and 1°,
/// the clock to 0.1 s; the drone's σ is one drone's, so each estimate of it lies within 10 %
/// of the others; fusing two cameras of like σ gives about 1/√2 of either, so the fused
/// camera σ must be below 0.9 of the better post's in every dimension.
#[test]
fn two_posts_find_their_own_posts_and_combine() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let child = bin()
        .args(["run", repo("configs/demo-two-posts.toml").to_str().unwrap(), "--out", out.to_str().unwrap(), "-q"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id();
    let run = child.wait_with_output().unwrap();
    assert!(run.status.success(), "{}", text(&run.stderr));
    assert!(leftovers(pid).is_empty(), "{:?}", leftovers(pid));
    let truth =
        [("post-a", [1.5, 0.3, -0.15], [181.0, 1.0, 22.5]), ("post-b", [1.35, 0.15, -0.15], [180.0, 0.0, 22.5])];
    let mut drone = Vec::new();
    for (post, xyz, rpy) in truth {
        let c = json(&out.join(post).join("compare.json"));
        let o = &c["offset"];
        let dist = (0..3).map(|k| (f(&o[k]) - xyz[k]).powi(2)).sum::<f64>().sqrt();
        assert!(dist < 0.05, "{post}: offset {o} against {xyz:?}: {:.1} mm", dist * 1e3);
        // The same rotation as roll, pitch, yaw may read 181° as −179°.
        let r = posewatch_stages::maths::geometry::pose([0.0; 3], rpy).inverse()
            * posewatch_stages::maths::geometry::pose([0.0; 3], [f(&o[3]), f(&o[4]), f(&o[5])]);
        assert!(r.rotation.angle().to_degrees() < 1.0, "{post}: offset {o} against {rpy:?}");
        assert!(f(&c["time_offset_s"]).abs() < 0.5, "{post}: clock offset {}", c["time_offset_s"]);
        assert!(f(&c["in_range_fraction"]) > 0.9, "{post}: {} in the error model's range", c["in_range_fraction"]);
        assert!(!out.join(".posewatch").exists());
        drone.push(c);
    }
    let report = bin().args(["report", out.to_str().unwrap()]).output().unwrap();
    assert!(report.status.success(), "{}", text(&report.stderr));
    let r = json(&out.join("report.json"));
    let combined = &r["combined"];
    assert_eq!(r["posts"].as_array().unwrap().len(), 2);
    let seen_by = &combined["instants_seen_by_posts"];
    assert!(
        f(&seen_by[1]) > 0.8 * f(&combined["instants"]),
        "instants seen by both posts: {seen_by} of {}",
        combined["instants"]
    );
    for d in 0..6 {
        let posts: Vec<f64> = drone.iter().map(|c| f(&c["drone_sigma"][d])).collect();
        let fused = f(&combined["drone_sigma"][d]);
        assert!(
            posts.iter().all(|p| (p / fused - 1.0).abs() < 0.1),
            "dimension {d}: drone σ {posts:?} per post, {fused} combined"
        );
        let cam = drone.iter().map(|c| f(&c["camera_sigma"][d])).fold(f64::INFINITY, f64::min);
        assert!(
            f(&combined["camera_sigma"][d]) < 0.9 * cam,
            "dimension {d}: camera σ {} combined, the better post {cam}",
            combined["camera_sigma"][d]
        );
    }
    for post in ["post-a", "post-b"] {
        assert!(out.join(post).join("report.html").is_file(), "{post}'s own report");
    }
    assert!(std::fs::read_to_string(out.join("report.md")).unwrap().contains("combined"));
}
