//! The foxglove stage, as Foxglove meets it: the README's demo, live, to a client of the
//! Foxglove WebSocket protocol written from its spec (tests/peers/foxglove_ws_client.py, on
//! websocket-client), which decodes every message with the schema the server advertised, by
//! Foxglove's own ROS 2 decoder; and the handshake by hand, for those it must refuse.

mod common;

use std::io::{Read, Write};
use std::process::{Command, Stdio};
use std::time::Duration;

use serde_json::Value;

use common::*;

const IMAGE: &str = "/posewatch/camera/image/compressed";
const CORNERS: &str = "/posewatch/camera/corners";

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

fn stamp_ns(v: &Value) -> u64 {
    v[0].as_u64().unwrap() * 1_000_000_000 + v[1].as_u64().unwrap()
}

/// An upgrade request as a client would send it, by hand; the status line of the answer.
fn handshake(addr: &str, host: &str, path: &str, protocol: Option<&str>) -> String {
    let mut s = std::net::TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    let protocol = protocol.map(|p| format!("Sec-WebSocket-Protocol: {p}\r\n")).unwrap_or_default();
    write!(s, "GET {path} HTTP/1.1\r\nHost: {host}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n{protocol}\r\n").unwrap();
    let mut reply = Vec::new();
    let mut buf = [0u8; 1024];
    while !reply.windows(4).any(|w| w == b"\r\n\r\n") {
        match s.read(&mut buf) {
            Ok(0) | Err(_) => break,
            Ok(n) => reply.extend_from_slice(&buf[..n]),
        }
    }
    String::from_utf8_lossy(&reply).lines().next().unwrap_or("").to_string()
}

/// The demo on every address, watched from its start to its end by the peer:
/// - the handshake: a client without the token is refused 401, one through a name that is
///   not this machine's 403, one that does not offer foxglove.websocket.v1 400; the token's
///   holder gets the subprotocol, serverInfo, and every topic's channel at once (ROS 2
///   schemas, CDR), and a subscription to a channel that does not exist is answered with an
///   error status;
/// - the poses: the camera's with its band as covariance, the drone's, the deviations, /tf,
///   hundreds of each, each pose once (not again under a later estimate of the offsets), the deviation the drone's position less the camera's (to 1e-9 m),
///   and /tf_static's REP-103 frames, latched for a client that came after they were sent;
/// - unsubscribing from the drone's poses stops them (within 3 s: what was queued still
///   comes), the rest go on;
/// - the frames, about 2 a second, JPEG that OpenCV decodes to 640×480, each with its
///   corners at its stamp, where OpenCV's own detector finds them less half a pixel (the
///   bias within 0.15 px: see tests/flight.rs's check_corners);
/// - the run ends as ever, and closes the connection; its counters say what was sent.
#[test]
fn foxglove_sees_the_demo_live() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let mut run = Kill(spawn_run(
        &repo("configs/demo.toml"),
        &out,
        &["--set", "dashboard.listen=127.0.0.1:0", "--set", "foxglove.listen=0.0.0.0:0"],
    ));
    let url = wait_for_file(&out.join("foxglove.url"), Duration::from_secs(60));
    let (addr, token) = url.strip_prefix("ws://").unwrap().split_once("/?token=").expect("a URL with the token");
    let peer = Command::new("python3")
        .arg(repo("tests/peers/foxglove_ws_client.py"))
        .args([&url, "50", "16"])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("python3 runs");
    assert!(handshake(addr, addr, "/", Some("foxglove.websocket.v1")).contains(" 401 "));
    let with_token = format!("/?token={token}");
    assert!(handshake(addr, "evil.example:80", &with_token, Some("foxglove.websocket.v1")).contains(" 403 "));
    assert!(handshake(addr, addr, &with_token, None).contains(" 400 "));
    assert!(handshake(addr, addr, &with_token, Some("foxglove.websocket.v1")).contains(" 101 "));
    let seen = peer.wait_with_output().unwrap();
    assert!(seen.status.success(), "{}", text(&seen.stderr));
    let status = wait_with_deadline(&mut run.0, Duration::from_secs(60)).expect("the demo ends");
    assert!(status.success());
    let seen: Value = serde_json::from_slice(&seen.stdout).unwrap();

    assert_eq!(seen["subprotocol"], "foxglove.websocket.v1");
    assert_eq!(
        (&seen["server_info"]["op"], &seen["server_info"]["name"]),
        (&"serverInfo".into(), &"posewatch out".into())
    );
    let channels: Vec<(&str, &str)> = seen["channels"]
        .as_array()
        .unwrap()
        .iter()
        .inspect(|c| assert_eq!((c["encoding"].as_str(), c["schemaEncoding"].as_str()), (Some("cdr"), Some("ros2msg"))))
        .map(|c| (c["topic"].as_str().unwrap(), c["schemaName"].as_str().unwrap()))
        .collect();
    for want in [
        ("/posewatch/camera", "geometry_msgs/msg/PoseWithCovarianceStamped"),
        ("/posewatch/drone", "geometry_msgs/msg/PoseStamped"),
        ("/posewatch/deviation/position", "geometry_msgs/msg/Vector3Stamped"),
        ("/posewatch/deviation/orientation", "geometry_msgs/msg/Vector3Stamped"),
        ("/tf", "tf2_msgs/msg/TFMessage"),
        ("/tf_static", "tf2_msgs/msg/TFMessage"),
        (IMAGE, "sensor_msgs/msg/CompressedImage"),
        (CORNERS, "foxglove_msgs/msg/ImageAnnotations"),
    ] {
        assert!(channels.contains(&want), "{want:?} not in {channels:?}");
    }
    let statuses = seen["status"].as_array().unwrap();
    assert!(
        statuses.iter().any(|s| s["level"] == 2 && s["message"].as_str().unwrap().contains("channel 999999")),
        "{statuses:?}"
    );
    assert!(f(&seen["closed_at"]) < 50.0, "the run's end closed the connection");

    let messages = seen["messages"].as_array().unwrap();
    let on = |topic: &str| -> Vec<&Value> { messages.iter().filter(|m| m["topic"] == topic).collect() };
    let statics = on("/tf_static");
    assert_eq!(statics.len(), 1);
    let frames: Vec<(&str, &str)> = statics[0]["transforms"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| (t["parent"].as_str().unwrap(), t["child"].as_str().unwrap()))
        .collect();
    assert_eq!(frames, [("map", "launch"), ("body", "base_link")]);

    // Each pose's messages come together, in order, at one stamp.
    let (mut poses, mut last) = (0, std::collections::HashMap::new());
    for m in messages {
        let topic = m["topic"].as_str().unwrap();
        if topic == "/posewatch/deviation/position" {
            let (Some(c), Some(d)) = (last.get("/posewatch/camera"), last.get("/posewatch/drone")) else { continue };
            let (c, d): (&&Value, &&Value) = (c, d);
            if c["receive_ns"] != m["receive_ns"] || d["receive_ns"] != m["receive_ns"] {
                continue;
            }
            assert_eq!(stamp_ns(&m["stamp"]), m["receive_ns"].as_u64().unwrap());
            for k in 0..3 {
                let want = f(&d["position"][k]) - f(&c["position"][k]);
                assert!((f(&m["vector"][k]) - want).abs() < 1e-9, "{m}: drone {d}, camera {c}");
            }
            let cov = c["covariance"].as_array().unwrap();
            assert!(cov.iter().step_by(7).all(|v| f(v) > 0.0) && f(&cov[1]) == 0.0, "the band as variances: {cov:?}");
            poses += 1;
        }
        last.insert(topic, m);
    }
    assert!(poses >= 150, "{poses} whole poses");
    // Each pose once, as first compared: at most one per frame of the 30 s at 30 a second.
    let cameras = on("/posewatch/camera").len();
    assert!(cameras <= 905, "{cameras} camera poses: some sent twice");
    for topic in ["/posewatch/deviation/orientation", "/tf"] {
        assert!(on(topic).len() >= 300, "{} on {topic}", on(topic).len());
    }
    // What was queued for the client before it unsubscribed still comes: at most a queue's
    // worth (4096 messages), a second of the peer's decoding; past the warm-up's burst.
    let gone = f(&seen["unsubscribed_at"]) + 3.0;
    let drone_after = on("/posewatch/drone").iter().filter(|m| f(&m["at"]) > gone).count();
    let camera_after = on("/posewatch/camera").iter().filter(|m| f(&m["at"]) > gone).count();
    assert!(drone_after == 0 && camera_after >= 100, "after unsubscribing: {drone_after} drone, {camera_after} camera");

    let images: Vec<Value> = on(IMAGE).into_iter().cloned().collect();
    let corners: Vec<Value> = on(CORNERS).into_iter().cloned().collect();
    assert!((40..=62).contains(&images.len()), "{} frames in 30 s at 2 a second", images.len());
    for (k, i) in images.iter().enumerate() {
        assert_eq!(i["image"], serde_json::json!([640, 480, 3]), "frame {k}");
        assert_eq!(stamp_ns(&i["stamp"]), i["receive_ns"].as_u64().unwrap(), "frame {k}");
    }
    // The live frames, as the file's: each at its stamp, the receive time.
    let as_file = |v: &[Value]| -> Vec<Value> {
        v.iter()
            .map(|m| {
                let mut m = m.clone();
                m["log_time"] = m["receive_ns"].clone();
                m["publish_time"] = m["receive_ns"].clone();
                m
            })
            .collect()
    };
    common::check_corners(&as_file(&images), &as_file(&corners));

    // What the error model was applied to, as the error-model stage noted it for the report
    // and a campaign: the demo's board (4x5, 0.1 m) and camera (640×480), the model's own.
    let note: Value = serde_json::from_str(&std::fs::read_to_string(out.join("model.json")).unwrap()).unwrap();
    let with = &note["measured_with"];
    assert_eq!(
        (&with["board_cols"], &with["board_rows"], &with["square_m"], &with["image_width"], &with["image_height"]),
        (&4.into(), &5.into(), &0.1.into(), &640.into(), &480.into()),
        "{note}"
    );
    assert!(note["other_board"].is_null() && note["model"].as_str().unwrap().ends_with("error_model.json"), "{note}");

    let report: Value = serde_json::from_str(&std::fs::read_to_string(out.join("run.json")).unwrap()).unwrap();
    let stage = report["stages"].as_array().unwrap().iter().find(|s| s["stage"] == "foxglove").unwrap();
    let counters = &stage["counters"];
    assert!(f(&counters["frames"]) >= images.len() as f64 && f(&counters["poses"]) >= poses as f64, "{counters}");
}
