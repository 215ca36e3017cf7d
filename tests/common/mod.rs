//! Helpers for the integration tests: run the real binary, read what it wrote, and find
//! what a run may have left behind.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

pub fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_posewatch"))
}

pub fn repo(path: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(path)
}

/// A file of the shared recordings (`telemetry/…`, `mocap/…`): in `POSEWATCH_SHARED_DATA`
/// if set, else in the first `shared/data` beside the repository or beside a folder above it
/// (a clone at `work/main` or at `work/ci/main` finds `work/shared/data`). They are not
/// copied into the repository: their licences ask to be cited, not copied.
pub fn shared_data(file: &str) -> PathBuf {
    let root = match std::env::var_os("POSEWATCH_SHARED_DATA") {
        Some(dir) => PathBuf::from(dir),
        None => Path::new(env!("CARGO_MANIFEST_DIR")).ancestors().map(|a| a.join("shared/data")).find(|d| d.is_dir()).unwrap_or_else(|| {
            panic!("no shared/data folder beside {} or any folder above it: set POSEWATCH_SHARED_DATA to the recordings folder (telemetry/, mocap/)", env!("CARGO_MANIFEST_DIR"))
        }),
    };
    let path = root.join(file);
    assert!(path.is_file(), "{}: not found in the shared recordings", path.display());
    path
}

/// A graph: the synthetic source through detect and pose into record, every queue `all`.
pub fn synthetic_graph(dir: &Path, seconds: f64, pacing: &str, restart: &str) -> PathBuf {
    let camera = repo("configs/camera_640x480.yml");
    let text = format!(
        r#"[graph]
name = "test"

[stages.capture]
kind = "capture"
source = "synthetic"
camera = "{camera}"
seconds = {seconds}
pacing = "{pacing}"
restart = "{restart}"

[stages.detect]
kind = "detect"
inputs.frames = {{ from = "capture.frames", queue = "all" }}
board = "4x5"
restart = "{restart}"

[stages.pose]
kind = "pose"
inputs.corners = {{ from = "detect.corners", queue = "all" }}
camera = "{camera}"
board = "4x5"
square = 0.05
restart = "{restart}"

[stages.record]
kind = "record"
inputs.poses = {{ from = "pose.poses", queue = "all" }}
restart = "{restart}"
"#,
        camera = camera.display()
    );
    let path = dir.join("graph.toml");
    std::fs::write(&path, text).unwrap();
    path
}

/// Starts `posewatch run GRAPH --out OUT -q EXTRA...` with its output captured, for tests
/// that signal the run or its stages while it goes on.
pub fn spawn_run(graph: &Path, out: &Path, extra: &[&str]) -> Child {
    spawn_run_with(graph, out, extra, &[])
}

/// [`spawn_run`] with these environment variables set.
pub fn spawn_run_with(graph: &Path, out: &Path, extra: &[&str], env: &[(&str, &str)]) -> Child {
    bin()
        .args(["run", graph.to_str().unwrap(), "--out", out.to_str().unwrap(), "-q"])
        .args(extra)
        .envs(env.iter().copied())
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("posewatch starts")
}

pub fn run(args: &[&str]) -> Output {
    bin().args(args).stdin(Stdio::null()).output().expect("posewatch runs")
}

pub fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).to_string()
}

/// Rows of a CSV file with a header, as string fields.
pub fn csv(path: &Path) -> (Vec<String>, Vec<Vec<String>>) {
    let body = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut lines = body.lines();
    let header = lines.next().unwrap_or_default().split(',').map(String::from).collect();
    (header, lines.map(|l| l.split(',').map(String::from).collect()).collect())
}

/// iceoryx2 files of the runs supervised by `pid`: their prefix starts with `pw{pid}_`.
/// Written out here rather than calling the engine's own `supervisor::leftovers`, so that a
/// directory the engine forgets to look in still fails the test.
/// Node folders (named by id) count if a file in them carries the prefix, and so does the
/// run's state folder (`posewatch-PREFIX`, in $XDG_RUNTIME_DIR or the temporary folder).
pub fn leftovers(pid: u32) -> Vec<PathBuf> {
    leftovers_of(&format!("pw{pid}_"))
}

/// As [`leftovers`], of any prefix (the transport benchmark's is `pwbench{pid}_`).
pub fn leftovers_of(prefix: &str) -> Vec<PathBuf> {
    let prefix = prefix.to_string();
    let entries = |dir: &Path| {
        std::fs::read_dir(dir)
            .into_iter()
            .flatten()
            .flatten()
            .map(|e| (e.file_name().to_string_lossy().to_string(), e.path()))
            .collect::<Vec<_>>()
    };
    let mut found = Vec::new();
    for dir in ["/dev/shm", "/tmp/iceoryx2", "/tmp/iceoryx2/nodes", "/tmp/iceoryx2/services"] {
        found.extend(entries(Path::new(dir)).into_iter().filter(|(n, _)| n.starts_with(&prefix)).map(|(_, p)| p));
    }
    for (_, node) in entries(Path::new("/tmp/iceoryx2/nodes")) {
        if entries(&node).iter().any(|(n, _)| n.starts_with(&prefix)) {
            found.push(node);
        }
    }
    let state = std::env::var_os("XDG_RUNTIME_DIR")
        .map(PathBuf::from)
        .filter(|d| d.is_dir())
        .unwrap_or_else(std::env::temp_dir);
    found.extend(
        entries(&state).into_iter().filter(|(n, _)| n.starts_with(&format!("posewatch-{prefix}"))).map(|(_, p)| p),
    );
    found
}

/// Processes whose parent is `pid`.
pub fn children(pid: u32) -> Vec<(u32, String)> {
    let mut out = Vec::new();
    for e in std::fs::read_dir("/proc").into_iter().flatten().flatten() {
        let Ok(child) = e.file_name().to_string_lossy().parse::<u32>() else { continue };
        let Ok(stat) = std::fs::read_to_string(format!("/proc/{child}/stat")) else { continue };
        // The command name is in parentheses and may hold spaces; the parent pid follows it.
        let Some(rest) = stat.rsplit_once(')').map(|(_, r)| r) else { continue };
        let ppid: u32 = rest.split_whitespace().nth(1).and_then(|p| p.parse().ok()).unwrap_or(0);
        if ppid == pid {
            let cmdline = std::fs::read(format!("/proc/{child}/cmdline")).unwrap_or_default();
            out.push((child, String::from_utf8_lossy(&cmdline).replace('\0', " ")));
        }
    }
    out
}

/// Waits for a child with a deadline; kills it if the deadline passes.
pub fn wait_with_deadline(child: &mut Child, deadline: Duration) -> Option<std::process::ExitStatus> {
    let start = Instant::now();
    while start.elapsed() < deadline {
        if let Ok(Some(status)) = child.try_wait() {
            return Some(status);
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let _ = child.kill();
    let _ = child.wait();
    None
}

/// Waits until a stage process of the supervisor `pid` is running, and returns its pid.
pub fn stage_pid(pid: u32, stage: &str) -> u32 {
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(20) {
        if let Some((p, _)) = children(pid).into_iter().find(|(_, cmd)| cmd.contains(&format!(" stage {stage} "))) {
            return p;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    panic!("stage {stage} of supervisor {pid} never appeared");
}

/// A temporary folder shared by every test of one test binary (a session rendered once), and
/// removed when the binary exits: the harness has no hook after the last test, so the removal
/// is registered with atexit, which the harness's exit runs.
pub fn shared_dir() -> PathBuf {
    static DIRS: std::sync::Mutex<Vec<PathBuf>> = std::sync::Mutex::new(Vec::new());
    extern "C" fn remove_all() {
        if let Ok(dirs) = DIRS.lock() {
            for d in dirs.iter() {
                let _ = std::fs::remove_dir_all(d);
            }
        }
    }
    let dir = tempfile::tempdir().unwrap().keep();
    let mut dirs = DIRS.lock().unwrap();
    if dirs.is_empty() {
        // SAFETY: registering a plain function with no arguments; it only removes folders.
        unsafe { libc::atexit(remove_all) };
    }
    dirs.push(dir.clone());
    dir
}

/// GET `path` from the server at `url` (`http://HOST:PORT/`), the body if it answered 200.
pub fn http_get(url: &str, path: &str) -> Option<String> {
    use std::io::{Read, Write};
    // The URL a run writes to dashboard.url: `http://HOST:PORT/`, with `?token=…` where the
    // dashboard needs one (it goes as a bearer token).
    let (address, token) = url
        .trim()
        .trim_start_matches("http://")
        .split_once("/?token=")
        .map_or((url.trim().trim_start_matches("http://"), None), |(a, t)| (a, Some(t)));
    let host = address.trim_end_matches('/');
    let mut s = std::net::TcpStream::connect(host).ok()?;
    s.set_read_timeout(Some(Duration::from_secs(5))).ok()?;
    let bearer = token.map_or(String::new(), |t| format!("Authorization: Bearer {t}\r\n"));
    write!(s, "GET {path} HTTP/1.1\r\nHost: {host}\r\n{bearer}\r\n").ok()?;
    let mut reply = String::new();
    s.read_to_string(&mut reply).ok()?;
    let (head, body) = reply.split_once("\r\n\r\n")?;
    head.starts_with("HTTP/1.1 200").then(|| body.to_string())
}

/// Asks `look` every 100 ms until it says yes or `deadline` passes; the last answer.
pub fn poll<T>(deadline: Duration, mut look: impl FnMut() -> Option<T>) -> Option<T> {
    let start = Instant::now();
    loop {
        if let Some(t) = look() {
            return Some(t);
        }
        if start.elapsed() > deadline {
            return None;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// What tests/peers/mcap_ros2_read.py (Foxglove's mcap reader and ROS 2 decoder) finds in
/// an MCAP file: its summary, then one object per message.
pub fn mcap_messages(path: &Path) -> Vec<serde_json::Value> {
    let peer = Command::new("python3").arg(repo("tests/peers/mcap_ros2_read.py")).arg(path).output().unwrap();
    assert!(peer.status.success(), "{}", text(&peer.stderr));
    text(&peer.stdout).lines().map(|l| serde_json::from_str(l).unwrap()).collect()
}

/// Ends the run if the test fails before it has.
pub struct Kill(pub std::process::Child);

impl Drop for Kill {
    fn drop(&mut self) {
        if let Ok(None) = self.0.try_wait() {
            unsafe { libc::kill(self.0.id() as i32, libc::SIGINT) };
            wait_with_deadline(&mut self.0, Duration::from_secs(20));
        }
    }
}

/// The first line of a file another process writes, once it is whole.
pub fn wait_for_file(path: &Path, deadline: Duration) -> String {
    let start = Instant::now();
    while start.elapsed() < deadline {
        if let Ok(s) = std::fs::read_to_string(path) {
            if s.ends_with('\n') {
                return s.trim().to_string();
            }
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    panic!("{} did not appear within {deadline:?}", path.display());
}

/// The corners drawn over frames (an MCAP file's, or a live connection's with its receive time
/// as both times), as Foxglove's decoder reads them: almost every frame's (a stage's corners
/// input is a viewer's: a frame's may go by while it encodes one), each
/// at its frame's stamps, green, all 20 of the board; and where OpenCV's own detector (the
/// peer's, on the JPEG as decoded) puts the corners less half a pixel: Foxglove's pixel
/// (0, 0) is the top-left pixel's corner, OpenCV's its centre. The bias over every frame is
/// within 0.15 px of none (measured: under 0.01 px; the convention's error would be 0.5), each
/// frame's within 1 px RMS (JPEG at quality 80 and two refinements: measured under 0.25 px).
pub fn check_corners(images: &[serde_json::Value], corners: &[serde_json::Value]) {
    assert!(corners.len() * 10 >= images.len() * 9, "{} frames, corners for {}", images.len(), corners.len());
    let ns = |x: &serde_json::Value, k: &str| x[k].as_u64().unwrap();
    let f = |v: &serde_json::Value| v.as_f64().unwrap();
    let (mut bias, mut n) = ([0.0; 2], 0.0);
    for (k, c) in corners.iter().enumerate() {
        let image = images
            .iter()
            .find(|i| ns(i, "log_time") == ns(c, "log_time"))
            .unwrap_or_else(|| panic!("corners {k}: no frame at their stamp"));
        assert_eq!(ns(image, "publish_time"), ns(c, "publish_time"), "corners {k}");
        let a = &c["annotations"][0];
        assert_eq!(
            (c["circles"].as_u64(), c["texts"].as_u64(), a["type"].as_u64()),
            (Some(0), Some(0), Some(1)),
            "corners {k}"
        );
        assert_eq!(a["color"], serde_json::json!([0.1, 0.9, 0.2, 1.0]), "corners {k}: green, as a found board's");
        let stamp = a["stamp"][0].as_u64().unwrap() * 1_000_000_000 + a["stamp"][1].as_u64().unwrap();
        assert_eq!(stamp, ns(c, "log_time"), "corners {k}");
        let points = a["points"].as_array().unwrap();
        assert_eq!(points.len(), 20, "corners {k}");
        let Some(theirs) = image["chessboard"].as_array() else { continue };
        let mut sq = 0.0;
        for p in points {
            let p = [f(&p[0]) - 0.5, f(&p[1]) - 0.5];
            let q = theirs
                .iter()
                .map(|q| [f(&q[0]), f(&q[1])])
                .min_by(|a, b| (a[0] - p[0]).hypot(a[1] - p[1]).total_cmp(&(b[0] - p[0]).hypot(b[1] - p[1])))
                .unwrap();
            bias = [bias[0] + q[0] - p[0], bias[1] + q[1] - p[1]];
            sq += (q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2);
            n += 1.0;
        }
        assert!((sq / 20.0).sqrt() < 1.0, "corners {k}: {} px RMS from OpenCV's", (sq / 20.0).sqrt());
    }
    assert!(
        n >= 20.0 * 0.8 * corners.len() as f64,
        "OpenCV found the board in {} of {} frames",
        n / 20.0,
        corners.len()
    );
    let bias = [bias[0] / n, bias[1] / n];
    assert!(bias[0].abs() < 0.15 && bias[1].abs() < 0.15, "corners biased by {bias:?} px from OpenCV's");
}
