//! The dashboard in a real browser: Debian's chromium, headless, driven over the DevTools
//! protocol by tests/peers/dashboard_browser.py, watching the README's demo as it runs.

mod common;

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;

use common::*;

/// Each test runs the demo in real time, most of a core: one at a time.
fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());
    SERIAL.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("{v} is not a number"))
}

/// The demo, watched from start to end through a link that is cut for 4 s mid-run:
/// - the page loads with the token in its URL, and keeps it for its stream and frames;
/// - the page loads and its values move while the demo runs (poses, statistics, the
///   frame with its corners, every stage's row);
/// - the cut shows as "reconnecting", nothing arrives during it, and afterwards the page
///   has every pose the dashboard received, each once: none lost to the cut, none twice;
/// - at the end every number on the page equals compare.json's, the number the page
///   holds exactly (both are the shortest decimal of one f64) and the one it shows to its
///   digits.
#[test]
fn the_dashboard_shows_the_demo_live_and_resumes_after_a_cut() {
    let _serial = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    // On every address, so the page needs its token: the browser is given it once, in the URL.
    let mut run = Kill(spawn_run(
        &repo("configs/demo.toml"),
        &out,
        &["--set", "dashboard.listen=0.0.0.0:0", "--set", "foxglove.listen=127.0.0.1:0"],
    ));
    let url = wait_for_file(&out.join("dashboard.url"), Duration::from_secs(60));
    assert!(url.contains("/?token="), "{url}");
    let browser = Command::new("python3")
        .arg(repo("tests/peers/dashboard_browser.py"))
        .args([&url, "--cut-after", "8", "--cut-for", "4"])
        .stdin(Stdio::null())
        .output()
        .expect("python3 runs");
    assert!(browser.status.success(), "{}", text(&browser.stderr));
    let status = wait_with_deadline(&mut run.0, Duration::from_secs(60)).expect("the demo ends");
    let mut stderr = String::new();
    std::io::Read::read_to_string(run.0.stderr.as_mut().unwrap(), &mut stderr).unwrap();
    assert!(status.success(), "{stderr}");
    let seen: Value = serde_json::from_slice(&browser.stdout).unwrap();
    let timeline = seen["timeline"].as_array().unwrap();
    let fin = &seen["final"];

    // It loaded, and it moved while the demo ran.
    assert_eq!(timeline[0]["title"], "posewatch — live");
    let running: Vec<&Value> = timeline.iter().filter(|l| l["ended"] == false).collect();
    let distinct = |key: &str| {
        let mut v: Vec<f64> = running.iter().filter_map(|l| l[key].as_f64()).collect();
        v.dedup();
        v.len()
    };
    assert!(distinct("lastId") >= 20, "poses moved through {} values while the demo ran", distinct("lastId"));
    assert!(distinct("stats_samples") >= 10, "statistics moved through {} values", distinct("stats_samples"));
    assert!(distinct("frame") >= 10, "the frame changed {} times", distinct("frame"));
    assert_eq!(timeline.last().unwrap()["state"], "ended");
    assert!(f(&fin["frame_loaded"]) == 320.0, "the preview is 320 pixels wide: {}", fin["frame_loaded"]);
    if fin["frame"]["found"] == true {
        assert_eq!(fin["frame"]["corners"].as_array().unwrap().len(), 20, "a 4x5 board's corners");
    }
    let stages: Vec<&str> = fin["health"].as_array().unwrap().iter().map(|r| r[0].as_str().unwrap()).collect();
    assert_eq!(
        stages,
        ["capture", "detect", "pose", "error-model", "telemetry", "compare", "record", "dashboard", "foxglove"]
    );

    // The cut: seen by the page, nothing through it, everything after it.
    let cut = &seen["cut"];
    assert_eq!(cut["state_during"], "reconnecting", "{cut}");
    assert_eq!(cut["id_during"], cut["at_id"], "nothing arrives through a cut link: {cut}");
    assert!(timeline.iter().any(|l| f(&l["connects"]) >= 2.0), "the page connected again");
    assert_eq!(fin["gaps"], 0);
    let report: Value = serde_json::from_str(&std::fs::read_to_string(out.join("run.json")).unwrap()).unwrap();
    let dashboard = report["stages"].as_array().unwrap().iter().find(|s| s["stage"] == "dashboard").unwrap();
    let received = dashboard["counters"]["samples"].as_u64().unwrap();
    assert!(received > f(&cut["at_id"]) as u64 + 30, "{received} received, {} before the cut", cut["at_id"]);
    assert_eq!(fin["lastId"].as_u64(), Some(received), "the page had every pose the dashboard received");
    // Its ring queue took the poses compare releases at once after its warm-up, and those
    // it sends again under later offsets (a `latest` queue kept about 70 % of them): all but
    // a few, if the machine let the viewer keep up.
    let compared = report["stages"].as_array().unwrap().iter().find(|s| s["stage"] == "compare").unwrap()["counters"]
        ["compared"]
        .as_u64()
        .unwrap();
    assert!(
        received as f64 >= 0.95 * compared as f64,
        "the dashboard received {received} of the {compared} poses compared"
    );
    // The page holds each pose once (a pose sent again replaced its sample), in time order;
    // and at the end what it plots, the last 30 s, is compare.csv: every pose's final
    // offsets, to the digits the CSV has.
    let samples = fin["samples"].as_array().unwrap();
    let times: Vec<f64> = samples.iter().map(|s| f(&s["t_camera"])).collect();
    assert!(times.windows(2).all(|w| w[0] < w[1]), "the page's poses are not each once, in time order");
    let (head, rows) = csv(&out.join("compare.csv"));
    let col = |n: &str| head.iter().position(|h| h == n).unwrap();
    let by_time: std::collections::HashMap<String, &Vec<String>> =
        rows.iter().map(|r| (format!("{:.6}", r[col("t_camera_s")].parse::<f64>().unwrap()), r)).collect();
    let last = times.last().copied().unwrap();
    let mut matched = 0;
    for s in samples.iter().filter(|s| f(&s["t_camera"]) >= last - 30.0) {
        assert_eq!(s["concluded"], true, "a pose of the last 30 s on the page is not the final offsets': {s}");
        let row = by_time
            .get(&format!("{:.6}", f(&s["t_camera"])))
            .unwrap_or_else(|| panic!("no compare.csv row at {}", s["t_camera"]));
        for (key, prefix) in [("drone", "drone"), ("camera", "camera"), ("deviation", "dev"), ("band", "band")] {
            for (d, dim) in ["x_m", "y_m", "z_m", "roll_deg", "pitch_deg", "yaw_deg"].iter().enumerate() {
                let want: f64 = row[col(&format!("{prefix}_{dim}"))].parse().unwrap();
                assert!(
                    (f(&s[key][d]) - want).abs() <= 1e-6,
                    "{key}[{d}] at {}: the page {} and compare.csv {want}",
                    s["t_camera"],
                    s[key][d]
                );
            }
        }
        matched += 1;
    }
    assert!(matched >= 600, "{matched} poses of the last 30 s on the page");

    // The end: the page's figures are the run's.
    let result: Value = serde_json::from_str(&std::fs::read_to_string(out.join("compare.json")).unwrap()).unwrap();
    let shown = fin["shown"].as_array().unwrap();
    let mut checked = 0;
    for s in shown {
        let (key, dim, value, text) =
            (s[0].as_str().unwrap(), s[1].as_u64(), s[2].as_str().unwrap(), s[3].as_str().unwrap());
        let Some(truth) = (match dim {
            Some(d) if result.get(key).is_some() => Some(&result[key][d as usize]),
            None => result.get(key),
            _ => None,
        }) else {
            continue;
        };
        match key {
            "more_accurate" => assert_eq!(value, truth.as_str().unwrap(), "{key}[{dim:?}]"),
            "drone_sigma_ci95" => assert_eq!(&serde_json::from_str::<Value>(value).unwrap(), truth, "{key}[{dim:?}]"),
            _ => {
                let v: f64 = value.parse().unwrap();
                assert_eq!(v, f(truth), "{key}[{dim:?}]: the page holds {value}, compare.json {truth}");
                // What the person reads: the same number, to the digits shown.
                let digits = text.trim_end_matches(" %").split('.').nth(1).map_or(0, str::len) as i32;
                let scale = if text.ends_with(" %") { 100.0 } else { 1.0 };
                let read: f64 = text.trim_end_matches(" %").parse().unwrap();
                assert!(
                    (read - scale * v).abs() <= 0.5 * 10f64.powi(-digits) + 1e-9,
                    "{key}[{dim:?}] shows {text} for {v}"
                );
            }
        }
        checked += 1;
    }
    assert_eq!(checked, 6 * 7 + 2, "six dimensions of seven figures, the samples and the clock offset");
    assert_eq!(fin["stats"]["concluded"], true);
    let l: Vec<f64> = fin["latencies"].as_array().unwrap().iter().map(f).collect();
    let q = |p: f64| {
        let mut s = l.clone();
        s.sort_by(f64::total_cmp);
        s.get(((s.len() as f64 - 1.0) * p).round() as usize).copied().unwrap_or(f64::NAN)
    };
    eprintln!("delays from compare's send to the page, over {} updates: p50 {:.0} ms, p99 {:.0} ms, max {:.0} ms (figures: BENCHMARKS.md, \"The dashboard\")", l.len(), q(0.5), q(0.99), q(1.0));
}

/// In a run of threads (`--inproc`) the dashboard shows every stage's health too: the
/// in-process watcher keeps the table the supervisor keeps on its blackboard.
#[test]
fn an_inproc_run_shows_its_stages_health() {
    let _serial = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let mut run = Kill(spawn_run(
        &repo("configs/demo.toml"),
        &out,
        &["--inproc", "--set", "dashboard.listen=127.0.0.1:0", "--set", "foxglove.listen=127.0.0.1:0"],
    ));
    let url = wait_for_file(&out.join("dashboard.url"), Duration::from_secs(60));
    let health = poll(Duration::from_secs(20), || {
        let state: Value = serde_json::from_str(&http_get(&url, "/state.json")?).ok()?;
        let rows = state["health"]["stages"].as_array()?.clone();
        rows.iter()
            .all(|r| r["stage"] == "compare" || r["stage"] == "dashboard" || f(&r["processed"]) > 30.0)
            .then_some(rows)
    });
    let rows = health.expect("every stage's counts on the dashboard");
    assert_eq!(rows.len(), 9);
    assert!(rows.iter().all(|r| r["state"] == "running" && r["restarts"] == 0), "{rows:?}");
    assert!(f(&rows[2]["process_p99_ms"]) > 0.0, "pose's p99: {}", rows[2]);
    unsafe { libc::kill(run.0.id() as i32, libc::SIGINT) };
    wait_with_deadline(&mut run.0, Duration::from_secs(30)).expect("the run stops");
}

/// One request as raw bytes; the status line and the headers of the answer.
fn ask(addr: &str, request: &str) -> (String, String) {
    use std::io::{Read, Write};
    let mut s = std::net::TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    s.write_all(request.as_bytes()).unwrap();
    let mut reply = Vec::new();
    let mut buf = [0u8; 4096];
    // Enough for the head: a stream does not end.
    while !reply.windows(4).any(|w| w == b"\r\n\r\n") {
        match s.read(&mut buf) {
            Ok(0) | Err(_) => break,
            Ok(n) => reply.extend_from_slice(&buf[..n]),
        }
    }
    let text = String::from_utf8_lossy(&reply).into_owned();
    let (head, _) = text.split_once("\r\n\r\n").unwrap_or((&text, ""));
    let (status, headers) = head.split_once("\r\n").unwrap_or((head, ""));
    (status.to_string(), headers.to_string())
}

/// The dashboard on every address, as the live graph has it: a stranger without the token
/// gets 401 on every route, a page through a name that is not this machine's (DNS rebinding)
/// 403, the token's holder everything (by query once, then by cookie); and while 64 clients
/// send their requests a byte at a time and 64 hold the live stream, the page still loads,
/// before the slow ones' deadline has passed. The hello says the run's name, not its path.
#[test]
fn strangers_get_nothing_and_slow_clients_do_not_lock_the_page_out() {
    use std::io::{Read, Write};
    let _serial = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let _run = Kill(spawn_run(
        &repo("configs/demo.toml"),
        &out,
        &["--set", "dashboard.listen=0.0.0.0:0", "--set", "foxglove.listen=127.0.0.1:0"],
    ));
    let url = wait_for_file(&out.join("dashboard.url"), Duration::from_secs(60));
    use std::os::unix::fs::PermissionsExt;
    assert_eq!(
        std::fs::metadata(out.join("dashboard.url")).unwrap().permissions().mode() & 0o077,
        0,
        "dashboard.url holds the token: this user's only"
    );
    let (addr, token) = url.trim_start_matches("http://").split_once("/?token=").expect("a URL with a token");
    assert_eq!(token.len(), 32);
    for path in
        ["/", "/index.html", "/events", "/frame.jpg", "/state.json", "/nothing", &format!("/?token={}", &token[1..])]
    {
        let (status, _) = ask(addr, &format!("GET {path} HTTP/1.1\r\nHost: {addr}\r\n\r\n"));
        assert!(status.starts_with("HTTP/1.1 401"), "{path}: {status}");
    }
    let (status, _) = ask(
        addr,
        &format!("GET /?token={token} HTTP/1.1\r\nHost: evil.example:{}\r\n\r\n", addr.rsplit(':').next().unwrap()),
    );
    assert!(status.starts_with("HTTP/1.1 403"), "a foreign Host: {status}");
    let (status, headers) = ask(addr, &format!("GET /?token={token} HTTP/1.1\r\nHost: {addr}\r\n\r\n"));
    assert!(status.starts_with("HTTP/1.1 200"), "{status}");
    let cookie = headers.lines().find_map(|l| l.strip_prefix("Set-Cookie: ")).expect("the token kept as a cookie");
    assert!(cookie.starts_with(&format!("posewatch_token={token};")) && cookie.contains("HttpOnly"), "{cookie}");
    let by_cookie = |path: &str| {
        ask(addr, &format!("GET {path} HTTP/1.1\r\nHost: {addr}\r\nCookie: posewatch_token={token}\r\n\r\n")).0
    };
    assert!(by_cookie("/state.json").starts_with("HTTP/1.1 200"));
    let state: Value = serde_json::from_str(&http_get(&url, "/state.json").expect("state by bearer token")).unwrap();
    assert_eq!(state["hello"]["graph"], "out", "the run's folder by name only");

    // 64 that never finish their request, 64 that hold the stream.
    let slow: Vec<std::net::TcpStream> = (0..64)
        .map(|_| {
            let mut s = std::net::TcpStream::connect(addr).unwrap();
            s.write_all(b"GET / HTTP/1.1\r\nHo").unwrap();
            s
        })
        .collect();
    let opened = Instant::now();
    let mut streams = Vec::new();
    let mut refused = 0;
    for _ in 0..64 {
        let mut s = std::net::TcpStream::connect(addr).unwrap();
        s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
        write!(s, "GET /events HTTP/1.1\r\nHost: {addr}\r\nCookie: posewatch_token={token}\r\n\r\n").unwrap();
        let mut head = [0u8; 12];
        s.read_exact(&mut head).unwrap();
        match &head[9..12] {
            b"200" => streams.push(s),
            b"503" => refused += 1,
            other => panic!("a stream answered {}", String::from_utf8_lossy(other)),
        }
    }
    assert!(
        !streams.is_empty() && refused > 0,
        "{} streams and {refused} refused: the streams have a limit of their own",
        streams.len()
    );
    let (status, _) = ask(addr, &format!("GET /?token={token} HTTP/1.1\r\nHost: {addr}\r\n\r\n"));
    assert!(status.starts_with("HTTP/1.1 200"), "the page while every stream is taken: {status}");
    let loaded = opened.elapsed();
    // The page came while the slow clients were still held (each is cut 2 s after it
    // connected): it did not wait for them to go.
    for mut s in slow {
        s.set_nonblocking(true).unwrap();
        let mut b = [0u8; 1];
        let still_open = matches!(s.read(&mut b), Err(ref e) if e.kind() == std::io::ErrorKind::WouldBlock);
        assert!(still_open, "a slow client was let go before the page loaded ({loaded:?} after they connected): the page waited for the deadline");
    }
}
