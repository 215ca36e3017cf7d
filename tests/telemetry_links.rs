//! Live links: real MAVLink bytes from pymavlink through a pseudo-terminal pair (the serial
//! path), UDP on loopback and TCP with a dropped connection, recorded by `posewatch telemetry
//! record` into a tlog and decoded back.

mod common;

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};

use common::*;

/// Starts the sender, waits for its `ready LINK`, records the link for `seconds`, and returns
/// (what the sender sent, what was recorded and decoded, the recorder's summary).
fn record_from(
    sender_args: &[&str],
    source: impl Fn(&str) -> String,
    seconds: &str,
) -> (Vec<String>, Vec<String>, String) {
    let (sent, got, summary, _) = record_telling(sender_args, source, seconds, &[]);
    (sent, got, summary)
}

/// [`record_from`] with more of the recorder's options, and what the sender said before it
/// sent (its `heard ...` lines).
fn record_telling(
    sender_args: &[&str],
    source: impl Fn(&str) -> String,
    seconds: &str,
    options: &[&str],
) -> (Vec<String>, Vec<String>, String, Vec<String>) {
    let dir = tempfile::tempdir().unwrap();
    let mut sender = Command::new("python3")
        .arg(repo("tests/peers/pymavlink_send.py"))
        .args(sender_args)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(sender.stdout.take().unwrap()).lines();
    let ready = lines.next().unwrap().unwrap();
    let link = ready.strip_prefix("ready ").unwrap_or_else(|| panic!("sender said {ready}")).to_string();
    let tlog = dir.path().join("rec.tlog");
    let out = run(&[
        &["telemetry", "record", "--source", &source(&link), "--duration", seconds, "--out", tlog.to_str().unwrap()],
        options,
    ]
    .concat());
    assert!(out.status.success(), "{}", text(&out.stderr));
    let rest: Vec<String> = lines.map(|l| l.unwrap()).collect();
    sender.wait().unwrap();
    let sent: Vec<String> = rest.iter().skip_while(|l| *l != "sent").skip(1).cloned().collect();
    let told: Vec<String> = rest.iter().take_while(|l| *l != "sent").cloned().collect();
    let csv_path = dir.path().join("rec.csv");
    let decoded = run(&["telemetry", "decode", tlog.to_str().unwrap(), "--out", csv_path.to_str().unwrap()]);
    assert!(decoded.status.success(), "{}", text(&decoded.stderr));
    let (_, rows) = csv(&csv_path);
    // message,time_boot_ms,roll,pitch,yaw, with the f32 values as f32.
    let got = rows
        .iter()
        .map(|r| {
            format!(
                "{},{},{}",
                r[1],
                r[2],
                [3, 4, 5].map(|i| (r[i].parse::<f64>().unwrap() as f32).to_string()).join(",")
            )
        })
        .collect();
    let sent = sent
        .iter()
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            format!(
                "{},{},{}",
                f[0],
                f[1],
                [2, 3, 4].map(|i| (f[i].parse::<f64>().unwrap() as f32).to_string()).join(",")
            )
        })
        .collect();
    (sent, got, text(&out.stdout), told)
}

#[test]
fn a_serial_link_through_a_pseudo_terminal_loses_no_packet() {
    let (sent, got, summary) = record_from(&["pty"], |path| format!("serial:{path}:57600"), "4");
    assert_eq!(sent.len(), 200);
    assert_eq!(got, sent, "{summary}");
    // 20 bursts of garbage, each with a start byte: counted, not fatal.
    assert!(summary.contains("200 packets recorded") && !summary.contains("(0 bad bytes"), "{summary}");
}

/// A USB serial adapter pulled out mid-flight and plugged back in (its by-id name gone for
/// 1 s, then naming a new device): the link is reopened and every packet sent after the
/// replug is recorded, as is every one before.
#[test]
fn a_serial_device_unplugged_and_plugged_back_is_reopened() {
    let dir = tempfile::tempdir().unwrap();
    let by_id = dir.path().join("usb-ArduPilot_fmuv3-if00");
    let (sent, got, summary) =
        record_from(&["replug", by_id.to_str().unwrap()], |path| format!("serial:{path}:57600"), "10");
    assert_eq!(sent.len(), 200);
    assert_eq!(got, sent, "{summary}");
    assert!(summary.contains("1 reopenings of the link"), "{summary}");
}

#[test]
fn udp_on_loopback_loses_no_packet() {
    let port = 20000 + (std::process::id() % 20000) as u16;
    let at = format!("127.0.0.1:{port}");
    let (sent, got, summary) = record_from(&["udp", &at], |link| format!("udp:{link}"), "4");
    assert_eq!(got, sent, "{summary}");
}

#[test]
fn a_dropped_tcp_connection_is_reopened_and_nothing_is_lost() {
    let port = 20000 + (std::process::id() % 20000) as u16 + 1;
    let (sent, got, summary) = record_from(&["tcp", &port.to_string()], |link| format!("tcp:{link}"), "4");
    assert_eq!(got, sent, "{summary}");
    assert!(summary.contains("1 reopenings of the link"), "{summary}");
}

/// A vehicle that sends only to a ground station it has heard, and streams nothing until
/// asked (an ArduPilot told to send to a UDP address, with its stream rates at 0), reached
/// by `udpout:` as MAVProxy spells it: pymavlink hears posewatch's HEARTBEAT as a ground
/// station's (type 6, system 255, component 190) and its REQUEST_DATA_STREAM for the
/// attitude at 50 Hz, addressed to the vehicle it heard; then every packet it sends arrives.
#[test]
fn udpout_reaches_a_vehicle_that_waits_for_a_ground_station_and_a_request() {
    let port = 20000 + (std::process::id() % 20000) as u16 + 2;
    let (sent, got, summary, told) = record_telling(
        &["vehicle-udp", &port.to_string(), "request"],
        |link| format!("udpout:{link}"),
        "6",
        &["--request-streams"],
    );
    assert_eq!(sent.len(), 200, "{told:?}");
    assert_eq!(got, sent, "{summary}");
    assert!(told.iter().any(|l| l == "heard HEARTBEAT type=6 sysid=255 compid=190"), "{told:?}");
    assert!(
        told.iter().any(|l| l.starts_with("heard REQUEST_DATA_STREAM target=1/1 stream=10 rate=50 start=1")),
        "{told:?}"
    );
}

/// MAVLink 2 signing, required: of packets pymavlink signs with the vehicle's key, sends
/// unsigned, signs with another key, or sends again (a replay), exactly the good ones are
/// recorded, and the others are counted by kind.
#[test]
fn required_signing_takes_only_the_keys_new_packets() {
    let dir = tempfile::tempdir().unwrap();
    let key = "5a".repeat(16) + &"c3".repeat(16);
    let key_file = dir.path().join("vehicle.key");
    std::fs::write(&key_file, format!("{key}\n")).unwrap();
    let port = 20000 + (std::process::id() % 20000) as u16 + 4;
    let at = format!("127.0.0.1:{port}");
    let (sent, got, summary, _) = record_telling(
        &["signed", &at, &key],
        |link| format!("udp:{link}"),
        "4",
        &["--signing", "required", "--signing-key", key_file.to_str().unwrap()],
    );
    assert_eq!(sent.len(), 80);
    assert_eq!(got, sent, "{summary}");
    assert!(
        summary.contains("signing required: dropped 40 unsigned, 40 with a bad signature, 40 replayed"),
        "{summary}"
    );
}

/// `tcpin:` listens, and the vehicle (or a router) connects to it.
#[test]
fn tcpin_takes_the_vehicle_s_connection() {
    let port = 20000 + (std::process::id() % 20000) as u16 + 3;
    let at = format!("127.0.0.1:{port}");
    let (sent, got, summary) = record_from(&["tcp-connect", &at], |link| format!("tcpin:{link}"), "4");
    assert_eq!(sent.len(), 200);
    assert_eq!(got, sent, "{summary}");
}

#[test]
fn bad_links_get_clear_errors_and_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    let out_tlog = dir.path().join("x.tlog");
    let out = run(&[
        "telemetry",
        "record",
        "--source",
        "serial:/dev/ttyNOPE9:57600",
        "--duration",
        "1",
        "--out",
        out_tlog.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out.stderr).contains("serial port /dev/ttyNOPE9: no such device"), "{}", text(&out.stderr));
    // A UDP port already taken.
    let taken = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let at = taken.local_addr().unwrap().to_string();
    let out = run(&[
        "telemetry",
        "record",
        "--source",
        &format!("udp:{at}"),
        "--duration",
        "1",
        "--out",
        out_tlog.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out.stderr).contains(&format!("udp:{at}: cannot listen")), "{}", text(&out.stderr));
    let out =
        run(&["telemetry", "record", "--source", "radio:7", "--duration", "1", "--out", out_tlog.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out.stderr).contains("unknown kind `radio`"), "{}", text(&out.stderr));
    let out = run(&[
        "telemetry",
        "record",
        "--source",
        "udpout:nowhere",
        "--duration",
        "1",
        "--out",
        out_tlog.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out.stderr).contains("`nowhere`: expected HOST:PORT"), "{}", text(&out.stderr));
}
