//! One graph over two hosts: the demo split into `post` (capture, detect, pose) and `ground`
//! (the rest), as configs/demo-two-hosts.toml has it. Both hosts run on this machine, each
//! its own supervisor with its own iceoryx2 prefix and root, so no shared memory can join
//! them; zenoh over localhost TCP is their only link. Built only with the `zenoh` feature
//! (the default), since a one-machine posewatch refuses a host's part.

#![cfg(feature = "zenoh")]

mod common;

use std::net::{TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use serde_json::Value;

use common::*;

const SECONDS: f64 = 12.0;

/// One test at a time: each runs two or three real-time pipelines, which is all that two
/// cores carry without the link itself falling behind.
static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner())
}

fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

/// A shipped graph with the repository's files by absolute path, a shorter flight, any free
/// port for the dashboard, and the post's port `listen` (the ground connects to `connect`).
fn graph(dir: &Path, shipped: &str, listen: u16, connect: u16) -> PathBuf {
    let text = std::fs::read_to_string(repo(shipped))
        .unwrap()
        .replace("\"camera_640x480.yml\"", &format!("{:?}", repo("configs/camera_640x480.yml")))
        .replace("\"error_model.json\"", &format!("{:?}", repo("configs/error_model.json")))
        .replace("seconds = 30.0", &format!("seconds = {SECONDS:.1}"))
        .replace("duration_s = 31.0", &format!("duration_s = {:.1}", SECONDS + 1.0))
        .replace("listen = \"127.0.0.1:8080\"", "listen = \"127.0.0.1:0\"")
        .replace("listen = \"127.0.0.1:8765\"", "listen = \"127.0.0.1:0\"")
        .replace("listen = [\"tcp/127.0.0.1:7447\"]", &format!("listen = [\"tcp/127.0.0.1:{listen}\"]"))
        .replace("connect = [\"tcp/127.0.0.1:7447\"]", &format!("connect = [\"tcp/127.0.0.1:{connect}\"]"));
    let path = dir.join(Path::new(shipped).file_name().unwrap());
    std::fs::write(&path, text).unwrap();
    path
}

/// poses.csv by frame: the position (m) and angles (deg) of each.
fn poses(path: &Path) -> std::collections::BTreeMap<String, [f64; 6]> {
    let (h, rows) = csv(path);
    let col = |n: &str| h.iter().position(|c| c == n).unwrap_or_else(|| panic!("{}: no column {n}", path.display()));
    let cols = ["tx_m", "ty_m", "tz_m", "roll_deg", "pitch_deg", "yaw_deg"].map(col);
    rows.iter().map(|r| (r[col("frame")].clone(), cols.map(|c| r[c].parse().unwrap()))).collect()
}

fn run_json(out: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(out.join("run.json")).unwrap()).unwrap()
}

fn link<'a>(run: &'a Value, port: &str) -> &'a Value {
    run["links"]
        .as_array()
        .unwrap()
        .iter()
        .find(|l| l["port"] == port)
        .unwrap_or_else(|| panic!("no link report for {port}: {}", run["links"]))
}

/// Runs both hosts, `first` started a second before the other, and waits for both. The
/// post's clock is `post_ahead_s` ahead of the ground's: its supervisor and stages run in a
/// time namespace of their own, whose CLOCK_MONOTONIC is moved on, as two machines' clocks
/// differ. `mid` gets the post's and the ground's process ids 3 s after both started.
fn both(
    graph: &Path,
    dir: &Path,
    first: &str,
    post_ahead_s: u32,
    mid: impl FnOnce(u32, u32),
) -> (std::process::Output, std::process::Output) {
    let start = |host: &str| {
        if host != "post" || post_ahead_s == 0 {
            return spawn_run(graph, &dir.join(host), &["--host", host]);
        }
        // unshare execs posewatch, which then runs on the new clock, and so do its children.
        let ahead = post_ahead_s.to_string();
        std::process::Command::new("unshare")
            .args([
                "--time",
                "--monotonic",
                &ahead,
                "--boottime",
                &ahead,
                env!("CARGO_BIN_EXE_posewatch"),
                "run",
                graph.to_str().unwrap(),
                "--out",
                dir.join(host).to_str().unwrap(),
                "-q",
                "--host",
                host,
            ])
            .stdin(std::process::Stdio::null())
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .expect("unshare starts (util-linux, with time namespaces: Linux 5.6 or later)")
    };
    let second = if first == "post" { "ground" } else { "post" };
    let mut a = start(first);
    std::thread::sleep(Duration::from_secs(1));
    let mut b = start(second);
    std::thread::sleep(Duration::from_secs(3));
    let (first_pid, second_pid) = (a.id(), b.id());
    if first == "post" {
        mid(first_pid, second_pid)
    } else {
        mid(second_pid, first_pid)
    }
    let deadline = Duration::from_secs(90);
    assert!(
        wait_with_deadline(&mut a, deadline).is_some() && wait_with_deadline(&mut b, deadline).is_some(),
        "the hosts did not end within {deadline:?}"
    );
    let (a, b) = (a.wait_with_output().unwrap(), b.wait_with_output().unwrap());
    if first == "post" {
        (a, b)
    } else {
        (b, a)
    }
}

/// How far the post's clock runs ahead of the ground's in the first test: far more than any
/// pose's way across, so that a hop time left on the post's clock could not pass for one on
/// the ground's.
const POST_AHEAD_S: u32 = 1000;

/// The two hosts, started ground first, the post's clock 1000 s ahead of the ground's, end
/// by themselves and give the ground the poses a
/// one-host run of the same demo gives, within 0.1 mm and 0.001° (their detect stages read
/// `latest`, so either may pass over a frame the other solved: 95 % of frames in common).
/// The link moved the poses' hop times onto the ground's clock, and the ground compares them
/// with the drone as the one-host run does.
/// The post's link sent every pose and the ground's got them all, none lost; frames crossed
/// as JPEG at about 2 a second. Neither supervisor left anything behind.
#[test]
fn two_hosts_give_the_one_host_poses() {
    let _one = one_at_a_time();
    let tmp = tempfile::tempdir().unwrap();
    let one = graph(tmp.path(), "configs/demo.toml", 0, 0);
    let r = run(&["run", one.to_str().unwrap(), "--out", tmp.path().join("one").to_str().unwrap(), "-q"]);
    assert!(r.status.success(), "{}", text(&r.stderr));
    let port = free_port();
    let two = graph(tmp.path(), "configs/demo-two-hosts.toml", port, port);
    let mut threads_seen = None;
    let (post, ground) = both(&two, tmp.path(), "ground", POST_AHEAD_S, |post, ground| {
        threads_seen = Some((scheduling(post), scheduling(ground)))
    });
    assert!(post.status.success(), "post: {}", text(&post.stderr));
    assert!(ground.status.success(), "ground: {}", text(&ground.stderr));

    let (reference, got) = (poses(&tmp.path().join("one/poses.csv")), poses(&tmp.path().join("ground/poses.csv")));
    let common: Vec<&String> = got.keys().filter(|k| reference.contains_key(*k)).collect();
    assert!(
        common.len() as f64 >= 0.95 * reference.len() as f64,
        "{} frames in common of {} and {}",
        common.len(),
        reference.len(),
        got.len()
    );
    for k in common {
        let (a, b) = (reference[k], got[k]);
        for d in 0..6 {
            let tol = if d < 3 { 1e-4 } else { 1e-3 };
            assert!((a[d] - b[d]).abs() < tol, "frame {k}, dimension {d}: {} on one host, {} over two", a[d], b[d]);
        }
    }
    assert!(!tmp.path().join("post/poses.csv").exists(), "the post records nothing: record runs on the ground");

    let (post_run, ground_run) = (run_json(&tmp.path().join("post")), run_json(&tmp.path().join("ground")));
    assert_eq!((post_run["host"].as_str(), ground_run["host"].as_str()), (Some("post"), Some("ground")));
    let (sent, got_poses) = (link(&post_run, "pose.poses"), link(&ground_run, "pose.poses"));
    assert_eq!((sent["direction"].as_str(), got_poses["direction"].as_str()), (Some("out"), Some("in")));
    assert_eq!(sent["messages"], got_poses["messages"], "post sent {}, ground got {}", sent, got_poses);
    assert_eq!((sent["lost"].as_u64(), got_poses["lost"].as_u64()), (Some(0), Some(0)));
    let record = ground_run["stages"].as_array().unwrap().iter().find(|s| s["stage"] == "record").unwrap();
    assert_eq!(record["processed"], got_poses["messages"], "record took every pose that crossed: {record}");
    assert!(got_poses["latency_p99_ms"].as_f64().unwrap() > 0.0);
    let frames = link(&ground_run, "capture.frames");
    let n = frames["messages"].as_u64().unwrap() as f64;
    assert!((1.5 * SECONDS..=2.5 * SECONDS + 2.0).contains(&n), "{n} frames crossed in {SECONDS} s at 2 a second");
    // A JPEG of a VGA frame is a few tens of kB, where the frame is 300 kB as it is.
    assert!(frames["bytes"].as_f64().unwrap() / n < 100_000.0, "{}", frames);
    // compare ran on the ground, on the poses from the post, and found what one host finds:
    // a camera's time is its frame's time in its source, on no host's clock, so the clock
    // offset it fits differs from the one-host run's only by the second between the hosts'
    // starts. A pose's way across, from the producer's hop on the post to the ground, is as
    // short as on one clock: a hop time left on the post's clock would read as 1000 s, or as
    // 0, clamped to 1 µs.
    let compared: Value =
        serde_json::from_str(&std::fs::read_to_string(tmp.path().join("ground/compare.json")).unwrap()).unwrap();
    let one_host: Value =
        serde_json::from_str(&std::fs::read_to_string(tmp.path().join("one/compare.json")).unwrap()).unwrap();
    assert!(compared["in_range_fraction"].as_f64().unwrap() > 0.9, "{compared}");
    let (t_two, t_one) = (compared["time_offset_s"].as_f64().unwrap(), one_host["time_offset_s"].as_f64().unwrap());
    assert!((t_two - t_one).abs() < 2.0, "the camera's clock offset: {t_two} s over two hosts, {t_one} s on one");
    let p50 = got_poses["latency_p50_ms"].as_f64().unwrap();
    assert!((0.02..20.0).contains(&p50), "a pose's way across: p50 {p50} ms");
    for out in [&post, &ground] {
        assert!(text(&out.stdout).contains("link: "), "{}", text(&out.stdout));
    }
    // The link ran at real-time priority 10 (the default rt_priority): its own threads and
    // every thread zenoh started for it. The supervisor's main thread and every stage
    // process stayed at normal priority (or idle, a viewer's). (These tests run as root, which may raise it.)
    let (post_threads, ground_threads) = threads_seen.unwrap();
    for (host, threads, own) in [("post", &post_threads, "link-egress"), ("ground", &ground_threads, "link-ingress")] {
        let (link, rest): (Vec<&Thread>, Vec<&Thread>) = threads.iter().partition(|t| {
            t.name.starts_with(own) || ["rx-", "tx-", "net-", "acc-", "app-"].iter().any(|z| t.name.starts_with(z))
        });
        // A lane each: poses and the like on one thread, frames (coded as JPEG) on another
        // (a thread's name is cut at 15 characters).
        assert!(
            link.iter().any(|t| t.name == own) && link.iter().any(|t| t.name.starts_with(&format!("{own}-co"))),
            "{host}: {threads:?}"
        );
        assert!(link.iter().any(|t| t.name.starts_with("rx-")), "{host}: {threads:?}");
        assert!(
            link.iter().all(|t| (t.policy, t.rt_priority) == (libc::SCHED_FIFO as u32, 10)),
            "{host}: the link's threads at SCHED_FIFO 10: {link:?}"
        );
        // Normal, or idle (a viewer stage gives way), never real-time.
        assert!(
            rest.iter().all(|t| [libc::SCHED_OTHER, libc::SCHED_IDLE].contains(&(t.policy as i32))),
            "{host}: the supervisor's others and the stages not at real-time priority: {rest:?}"
        );
        assert!(rest.iter().any(|t| t.stage), "{host}: no stage process seen: {threads:?}");
    }
}

#[derive(Debug)]
struct Thread {
    name: String,
    /// In a stage's process, not the supervisor's.
    stage: bool,
    policy: u32,
    rt_priority: u32,
}

/// Every thread of the supervisor `pid` and of its children (the stages), with its
/// scheduling policy and real-time priority, from the kernel (/proc/PID/task/TID/stat).
fn scheduling(pid: u32) -> Vec<Thread> {
    // After the command's name, which is in parentheses: field 3 onwards; rt_priority is
    // field 40 and policy 41, and the parent's pid field 4.
    let fields = |stat: &str| {
        stat.rsplit_once(')')
            .map(|(_, rest)| rest.split_whitespace().map(String::from).collect::<Vec<_>>())
            .unwrap_or_default()
    };
    let children = std::fs::read_dir("/proc")
        .unwrap()
        .filter_map(|e| e.ok()?.file_name().to_str()?.parse::<u32>().ok())
        .filter(|p| {
            std::fs::read_to_string(format!("/proc/{p}/stat"))
                .is_ok_and(|s| fields(&s).get(1).and_then(|f| f.parse::<u32>().ok()) == Some(pid))
        });
    let mut out = Vec::new();
    for (process, stage) in std::iter::once((pid, false)).chain(children.map(|c| (c, true))) {
        for task in std::fs::read_dir(format!("/proc/{process}/task")).into_iter().flatten().flatten() {
            let (Ok(comm), Ok(stat)) =
                (std::fs::read_to_string(task.path().join("comm")), std::fs::read_to_string(task.path().join("stat")))
            else {
                continue;
            };
            let f = fields(&stat);
            let at = |n: usize| f.get(n - 3).and_then(|v| v.parse::<u32>().ok()).unwrap_or(u32::MAX);
            out.push(Thread { name: comm.trim().to_string(), stage, policy: at(41), rt_priority: at(40) });
        }
    }
    out
}

/// A TCP proxy between the hosts that can be cut: while cut it refuses connections and
/// drops the ones it carried.
struct Proxy {
    port: u16,
    up: Arc<AtomicBool>,
    conns: Arc<Mutex<Vec<TcpStream>>>,
}

impl Proxy {
    fn to(target: u16) -> Proxy {
        let listener = TcpListener::bind("127.0.0.1:0").unwrap();
        let port = listener.local_addr().unwrap().port();
        let up = Arc::new(AtomicBool::new(true));
        let conns: Arc<Mutex<Vec<TcpStream>>> = Default::default();
        let (up2, conns2) = (up.clone(), conns.clone());
        std::thread::spawn(move || {
            for client in listener.incoming().flatten() {
                if !up2.load(Ordering::SeqCst) {
                    drop(client);
                    continue;
                }
                let Ok(server) = TcpStream::connect(("127.0.0.1", target)) else { continue };
                conns2.lock().unwrap().extend([client.try_clone().unwrap(), server.try_clone().unwrap()]);
                for (mut from, mut to) in [(client.try_clone().unwrap(), server.try_clone().unwrap()), (server, client)]
                {
                    std::thread::spawn(move || {
                        let _ = std::io::copy(&mut from, &mut to);
                        let _ = to.shutdown(std::net::Shutdown::Both);
                    });
                }
            }
        });
        Proxy { port, up, conns }
    }

    fn cut(&self) {
        self.up.store(false, Ordering::SeqCst);
        for c in self.conns.lock().unwrap().drain(..) {
            let _ = c.shutdown(std::net::Shutdown::Both);
        }
    }

    fn restore(&self) {
        self.up.store(true, Ordering::SeqCst);
    }
}

/// The ground's link port `pose.poses` as its dashboard shows it, once `until` says yes
/// (within `wait`).
fn dashboard_link(ground: &Path, wait: Duration, until: impl Fn(&Value) -> bool) -> Option<Value> {
    let url = poll(Duration::from_secs(10), || std::fs::read_to_string(ground.join("dashboard.url")).ok())?;
    poll(wait, || {
        let state: Value = serde_json::from_str(&http_get(&url, "/state.json")?).ok()?;
        let port = state["health"]["links"].as_array()?.iter().find(|l| l["port"] == "pose.poses")?.clone();
        until(&port).then_some(port)
    })
}

/// What the ground's dashboard showed of the link: before the cut, during it.
type Shown = (Option<Value>, Option<Value>);

/// Runs both hosts, the post first, with the link between them cut for 5 s from 5 s in;
/// `post_log`: the post's `log_records`, if not the default.
fn cut_run(dir: &Path, post_log: Option<usize>) -> (std::process::Output, std::process::Output, Shown) {
    let post_port = free_port();
    let proxy = Proxy::to(post_port);
    let two = graph(dir, "configs/demo-two-hosts.toml", post_port, proxy.port);
    if let Some(n) = post_log {
        let text = std::fs::read_to_string(&two)
            .unwrap()
            .replace("[hosts.ground]", &format!("log_records = {n}\n\n[hosts.ground]"));
        std::fs::write(&two, text).unwrap();
    }
    let ground = dir.join("ground");
    let cutter = std::thread::spawn(move || {
        let start = std::time::Instant::now();
        let up =
            dashboard_link(&ground, Duration::from_secs(5), |l| l["state"] == "up" && l["messages"].as_u64() > Some(0));
        std::thread::sleep(Duration::from_secs(5).saturating_sub(start.elapsed()));
        proxy.cut();
        // The link says "down" after 1.5 s of silence; the dashboard shows it within a second.
        let down = dashboard_link(&ground, Duration::from_secs(4), |l| l["state"] == "down");
        std::thread::sleep(Duration::from_secs(10).saturating_sub(start.elapsed()));
        proxy.restore();
        (proxy, (up, down))
    });
    let (post, ground) = both(&two, dir, "post", 0, |_, _| {});
    let (_proxy, shown) = cutter.join().unwrap();
    (post, ground, shown)
}

/// The link is cut for 5 s mid-run, then restored; the post started first this time. Both
/// hosts keep running, say so, and end by themselves; every pose the post sent while the
/// link was down arrives afterwards: the ground records as many poses as the post sent,
/// with no gap on its inputs that keep every message (the run would exit 3).
#[test]
fn a_link_cut_for_5_s_loses_nothing() {
    let _one = one_at_a_time();
    let tmp = tempfile::tempdir().unwrap();
    let (post, ground, (up, down)) = cut_run(tmp.path(), None);
    assert!(post.status.success(), "post: {}", text(&post.stderr));
    // The ground's dashboard showed the link up with poses crossing, then down while it was cut.
    assert!(up.is_some() && down.is_some(), "the dashboard's link: before the cut {up:?}, during it {down:?}");
    assert!(ground.status.success(), "ground: {}", text(&ground.stderr));
    let ground_err = text(&ground.stderr);
    assert!(
        ground_err.contains("is down") && ground_err.contains("is back after"),
        "the ground said nothing of the cut: {ground_err}"
    );
    let (post_run, ground_run) = (run_json(&tmp.path().join("post")), run_json(&tmp.path().join("ground")));
    let (sent, got) = (link(&post_run, "pose.poses"), link(&ground_run, "pose.poses"));
    assert_eq!(sent["messages"], got["messages"], "post sent {sent}, ground got {got}");
    assert_eq!(got["lost"].as_u64(), Some(0));
    assert!(got["outages"].as_u64().unwrap() >= 1 && got["down_s"].as_f64().unwrap() > 2.0, "{got}");
    // record took every pose that crossed (it writes a row for those with a solved pose).
    let record = ground_run["stages"].as_array().unwrap().iter().find(|s| s["stage"] == "record").unwrap();
    assert_eq!(
        (record["processed"].as_u64(), record["lost"].as_u64()),
        (got["messages"].as_u64(), Some(0)),
        "{record}"
    );
}

/// With a log of only 30 poses a port on the post, the same 5 s cut (about 150 poses) is
/// more than the link can hold: the oldest fall off. The ground's link counts them (missing
/// between the numbers it got), and record's input, which keeps every message, counts the
/// same number, so the ground's run exits 3 and says where. The post's link counts what fell
/// off before the ground had said it had it: as many, or a few more (those on their way
/// when they fell off, which arrived). The post itself ends well.
#[test]
fn a_link_down_longer_than_its_log_counts_the_loss_and_exits_3() {
    let _one = one_at_a_time();
    let tmp = tempfile::tempdir().unwrap();
    let (post, ground, _) = cut_run(tmp.path(), Some(30));
    assert!(post.status.success(), "post: {}", text(&post.stderr));
    assert_eq!(ground.status.code(), Some(3), "ground: {}", text(&ground.stderr));
    let err = text(&ground.stderr);
    assert!(
        err.contains("messages lost on inputs that keep every one") && err.contains("record.poses (from pose.poses)"),
        "{err}"
    );
    let (post_run, ground_run) = (run_json(&tmp.path().join("post")), run_json(&tmp.path().join("ground")));
    let (sent, got) = (link(&post_run, "pose.poses"), link(&ground_run, "pose.poses"));
    let lost = got["lost"].as_u64().unwrap();
    assert!(lost >= 60, "{lost} poses fell off a log of 30 over a 5 s cut: {got}");
    assert_eq!(got["messages"].as_u64().unwrap() + lost, sent["messages"].as_u64().unwrap(), "sent {sent}, got {got}");
    let dropped = sent["lost"].as_u64().unwrap();
    assert!((lost..=lost + 10).contains(&dropped), "the post counts {dropped} fallen off, the ground {lost} missing");
    let record = ground_run["stages"].as_array().unwrap().iter().find(|s| s["stage"] == "record").unwrap();
    assert_eq!(record["lost"].as_u64(), Some(lost), "{record}");
}

/// Ctrl-C on both hosts 6 s into the 12 s run, as a person ends a field session: each
/// supervisor stops its sources and finishes, exit 0. The ground's compare.json is written
/// over what it compared, and its record wrote every pose that crossed (none lost on its
/// `all` input); what the post sent and the ground never took is the post's to name. Neither
/// supervisor leaves anything behind.
#[test]
fn ctrl_c_on_both_hosts_finishes_both() {
    let _one = one_at_a_time();
    let tmp = tempfile::tempdir().unwrap();
    let port = free_port();
    let two = graph(tmp.path(), "configs/demo-two-hosts.toml", port, port);
    let ground = spawn_run(&two, &tmp.path().join("ground"), &["--host", "ground"]);
    std::thread::sleep(Duration::from_secs(1));
    let post = spawn_run(&two, &tmp.path().join("post"), &["--host", "post"]);
    std::thread::sleep(Duration::from_secs(6));
    for child in [&post, &ground] {
        // SAFETY: a signal to a child this test started and has not yet waited for.
        unsafe { libc::kill(child.id() as i32, libc::SIGINT) };
    }
    let (post_pid, ground_pid) = (post.id(), ground.id());
    let (mut post, mut ground) = (post, ground);
    let deadline = Duration::from_secs(30);
    assert!(
        wait_with_deadline(&mut post, deadline).is_some() && wait_with_deadline(&mut ground, deadline).is_some(),
        "the hosts did not end within {deadline:?} of Ctrl-C"
    );
    let (post, ground) = (post.wait_with_output().unwrap(), ground.wait_with_output().unwrap());
    assert!(post.status.success(), "post: {:?} {}", post.status, text(&post.stderr));
    assert!(ground.status.success(), "ground: {:?} {}", ground.status, text(&ground.stderr));
    let ground_run = run_json(&tmp.path().join("ground"));
    let got = link(&ground_run, "pose.poses");
    let record = ground_run["stages"].as_array().unwrap().iter().find(|s| s["stage"] == "record").unwrap();
    assert!(got["messages"].as_u64().unwrap() > 60, "poses crossed before Ctrl-C: {got}");
    assert_eq!(
        (record["processed"].as_u64(), record["lost"].as_u64()),
        (got["messages"].as_u64(), Some(0)),
        "{record}"
    );
    let compare: Value =
        serde_json::from_str(&std::fs::read_to_string(tmp.path().join("ground/compare.json")).unwrap()).unwrap();
    assert!(compare["samples"].as_u64().unwrap() > 0, "{compare}");
    assert!(!tmp.path().join("ground/.posewatch").exists());
    for pid in [post_pid, ground_pid] {
        assert!(leftovers(pid).is_empty(), "{:?}", leftovers(pid));
    }
}

/// A peer that reaches the ground answers its questions for the post's poses with bytes
/// that are no batch, beside the post's own answers. The ground's link counts every such
/// answer as malformed, says so once, shows the count on its dashboard while the run goes
/// on, and still gets every pose the post sent: nothing a peer sends ends the lane.
#[test]
fn a_peer_s_malformed_answers_are_counted_and_the_link_goes_on() {
    use zenoh::Wait;
    let _one = one_at_a_time();
    let tmp = tempfile::tempdir().unwrap();
    let port = free_port();
    // The ground listens and the post connects, so that the stranger can reach the ground.
    let shipped = graph(tmp.path(), "configs/demo-two-hosts.toml", port, port);
    let endpoint = format!("[\"tcp/127.0.0.1:{port}\"]");
    let reversed = std::fs::read_to_string(&shipped)
        .unwrap()
        .replace(&format!("[hosts.post]\nlisten = {endpoint}"), &format!("[hosts.post]\nconnect = {endpoint}"))
        .replace(&format!("[hosts.ground]\nconnect = {endpoint}"), &format!("[hosts.ground]\nlisten = {endpoint}"));
    assert!(
        reversed.contains(&format!("[hosts.ground]\nlisten = {endpoint}")),
        "the hosts' sections moved: {reversed}"
    );
    let g = tmp.path().join("reversed.toml");
    std::fs::write(&g, reversed).unwrap();

    let stranger = zenoh::open(peer_config(&format!("tcp/127.0.0.1:{port}"), None)).wait().unwrap();
    let queryable = stranger.declare_queryable("posewatch/demo-two-hosts/pose/poses/log/*").wait().unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let answering = {
        let stop = stop.clone();
        std::thread::spawn(move || {
            let mut answered = 0u64;
            while !stop.load(Ordering::SeqCst) {
                if let Ok(Some(q)) = queryable.recv_timeout(Duration::from_millis(100)) {
                    answered += q.reply(q.key_expr().clone(), b"not a batch of records".to_vec()).wait().is_ok() as u64;
                }
            }
            answered
        })
    };
    let mut shown = None;
    let (post, ground) = both(&g, tmp.path(), "ground", 0, |_, _| {
        shown = dashboard_link(&tmp.path().join("ground"), Duration::from_secs(8), |l| {
            l["malformed"].as_u64().unwrap_or(0) > 0
        })
    });
    stop.store(true, Ordering::SeqCst);
    let answered = answering.join().unwrap();
    assert!(post.status.success(), "post: {}", text(&post.stderr));
    assert!(ground.status.success(), "ground: {}", text(&ground.stderr));
    assert!(answered > 0, "the stranger was never asked: it did not reach the ground");
    assert!(shown.is_some(), "the ground's dashboard never showed a malformed answer");
    assert!(text(&ground.stderr).contains("counted as malformed"), "{}", text(&ground.stderr));
    let (post_run, ground_run) = (run_json(&tmp.path().join("post")), run_json(&tmp.path().join("ground")));
    let (sent, got) = (link(&post_run, "pose.poses"), link(&ground_run, "pose.poses"));
    assert!(got["malformed"].as_u64().unwrap() > 0, "{got}");
    assert_eq!(sent["messages"], got["messages"], "post sent {sent}, ground got {got}");
    assert_eq!(got["lost"].as_u64(), Some(0), "{got}");
    let _ = stranger.close().wait();
}

/// Runs openssl in `dir`, which must succeed.
fn openssl(dir: &Path, args: &[&str]) {
    let out = std::process::Command::new("openssl").args(args).current_dir(dir).output().expect("openssl runs");
    assert!(out.status.success(), "openssl {}: {}", args.join(" "), text(&out.stderr));
}

/// A certificate authority `ca` in `dir`: ca.pem and ca.key, made with openssl.
fn authority(dir: &Path, ca: &str) {
    openssl(
        dir,
        &[
            "req",
            "-x509",
            "-newkey",
            "ec",
            "-pkeyopt",
            "ec_paramgen_curve:P-256",
            "-nodes",
            "-keyout",
            &format!("{ca}.key"),
            "-out",
            &format!("{ca}.pem"),
            "-days",
            "2",
            "-subj",
            &format!("/CN={ca}"),
        ],
    );
}

/// A folder `pki` in `dir` with these certificate authorities in it.
fn pki(dir: &Path, authorities: &[&str]) -> PathBuf {
    let pki = dir.join("pki");
    std::fs::create_dir(&pki).unwrap();
    for ca in authorities {
        authority(&pki, ca);
    }
    pki
}

/// NAME.pem and NAME.key in `dir`: a certificate for common name `cn`, signed by `ca`.
fn certificate(dir: &Path, ca: &str, name: &str, cn: &str) -> (PathBuf, PathBuf) {
    // The recipe of docs/field-guide.md, as a user follows it.
    std::fs::write(dir.join("ext.cnf"), "basicConstraints=CA:FALSE\nextendedKeyUsage=serverAuth,clientAuth\n").unwrap();
    openssl(
        dir,
        &[
            "req",
            "-newkey",
            "ec",
            "-pkeyopt",
            "ec_paramgen_curve:P-256",
            "-nodes",
            "-keyout",
            &format!("{name}.key"),
            "-out",
            &format!("{name}.csr"),
            "-subj",
            &format!("/CN={cn}"),
        ],
    );
    openssl(
        dir,
        &[
            "x509",
            "-req",
            "-in",
            &format!("{name}.csr"),
            "-CA",
            &format!("{ca}.pem"),
            "-CAkey",
            &format!("{ca}.key"),
            "-CAcreateserial",
            "-out",
            &format!("{name}.pem"),
            "-days",
            "2",
            "-extfile",
            "ext.cnf",
        ],
    );
    (dir.join(format!("{name}.pem")), dir.join(format!("{name}.key")))
}

/// A zenoh peer of the test's own that connects to `endpoint` (retrying until it is up),
/// with `tls` = (ca, cert, key) if given.
fn peer_config(endpoint: &str, tls: Option<(&Path, &Path, &Path)>) -> zenoh::Config {
    let mut config = zenoh::Config::default();
    let mut set = |k: &str, v: String| config.insert_json5(k, &v).unwrap_or_else(|e| panic!("{k} = {v}: {e}"));
    set("mode", "\"peer\"".into());
    set("connect/endpoints", format!("[\"{endpoint}\"]"));
    set("scouting/multicast/enabled", "false".into());
    set("connect/exit_on_failure", "false".into());
    set("connect/retry", "{ period_init_ms: 200, period_max_ms: 1000, period_increase_factor: 2 }".into());
    if let Some((ca, cert, key)) = tls {
        let q = |p: &Path| format!("{:?}", p.display().to_string());
        set("transport/link/tls/root_ca_certificate", q(ca));
        set("transport/link/tls/connect_certificate", q(cert));
        set("transport/link/tls/connect_private_key", q(key));
        set("transport/link/tls/enable_mtls", "true".into());
        set("transport/link/tls/verify_name_on_connect", "false".into());
    }
    config
}

/// A peer that tries to pass for a host: it offers to answer for every key of the graph
/// (forged answers), asks for them all, and acknowledges for the ground every record the post
/// will ever send, which would have the post forget them before the ground has them. It counts the questions it was asked,
/// the answers it got, and the most peers it was ever connected to.
struct Stranger {
    stop: Arc<AtomicBool>,
    thread: std::thread::JoinHandle<(u64, u64, usize)>,
}

impl Stranger {
    fn start(endpoint: &str, tls: Option<(&Path, &Path, &Path)>) -> Stranger {
        use zenoh::Wait;
        let session = zenoh::open(peer_config(endpoint, tls)).wait().unwrap();
        let stop = Arc::new(AtomicBool::new(false));
        let thread = {
            let stop = stop.clone();
            std::thread::spawn(move || {
                // Only others' questions and answers count, not its own.
                let remote = zenoh::sample::Locality::Remote;
                let queryable =
                    session.declare_queryable("posewatch/demo-two-hosts/**").allowed_origin(remote).wait().unwrap();
                let (mut asked, mut answers, mut peers) = (0, 0, 0);
                while !stop.load(Ordering::SeqCst) {
                    peers = peers.max(session.info().peers_zid().wait().count());
                    while let Ok(Some(q)) = queryable.try_recv() {
                        asked += 1;
                        let _ = q.reply(q.key_expr().clone(), b"forged".to_vec()).wait();
                    }
                    // Everything, and the ground's acknowledgement of records it never had.
                    for asked in [
                        "posewatch/demo-two-hosts/**",
                        "posewatch/demo-two-hosts/pose/poses/log/ground?from=4000000000",
                    ] {
                        if let Ok(replies) =
                            session.get(asked).allowed_destination(remote).timeout(Duration::from_millis(200)).wait()
                        {
                            while let Ok(r) = replies.recv() {
                                answers += r.result().is_ok() as u64;
                            }
                        }
                    }
                }
                let _ = session.close().wait();
                (asked, answers, peers)
            })
        };
        Stranger { stop, thread }
    }

    fn end(self) -> (u64, u64, usize) {
        self.stop.store(true, Ordering::SeqCst);
        self.thread.join().unwrap()
    }
}

/// Over TLS with mutual authentication, the hosts run as over TCP: every pose the post sent
/// reaches the ground. Three strangers try the ground's port all the while: a plain TCP
/// peer, one with a certificate that names `ground` from another authority, and one with a
/// certificate of the graph's own authority that names no host of the graph. The first two
/// never get a link; the third gets one (TLS lets it in) and then nothing over it: no
/// question reaches it, no answer comes to it, and no forged answer of its is taken.
#[test]
fn over_tls_only_the_graph_s_hosts_are_heard() {
    let _one = one_at_a_time();
    let tmp = tempfile::tempdir().unwrap();
    let pki = pki(tmp.path(), &["ca", "other-ca"]);
    let [post, ground, mallory] = ["post", "ground", "mallory"].map(|h| certificate(&pki, "ca", h, h));
    let false_ground = certificate(&pki, "other-ca", "false-ground", "ground");
    let (ca, other_ca) = (pki.join("ca.pem"), pki.join("other-ca.pem"));

    let port = free_port();
    let endpoint = format!("tls/127.0.0.1:{port}");
    let g = tls_graph(
        tmp.path(),
        port,
        &format!("[hosts.post]\nconnect = [\"{endpoint}\"]\n{}", tls(&ca, &post)),
        &format!("[hosts.ground]\nlisten = [\"{endpoint}\"]\n{}", tls(&ca, &ground)),
    );

    let strangers = [
        ("a plain TCP peer", Stranger::start(&format!("tcp/127.0.0.1:{port}"), None)),
        (
            "a `ground` of another authority",
            Stranger::start(&endpoint, Some((&other_ca, &false_ground.0, &false_ground.1))),
        ),
        ("a certificate of no host", Stranger::start(&endpoint, Some((&ca, &mallory.0, &mallory.1)))),
    ];
    let (post, ground) = both(&g, tmp.path(), "ground", 0, |_, _| {});
    let heard: Vec<(&str, (u64, u64, usize))> = strangers.into_iter().map(|(who, s)| (who, s.end())).collect();
    let (sent, got) = poses_crossed(tmp.path(), &post, &ground);
    assert!(sent["messages"].as_u64().unwrap() > 100, "{sent}");
    assert_eq!(sent["messages"], got["messages"], "post sent {sent}, ground got {got}");
    assert_eq!((got["lost"].as_u64(), got["malformed"].as_u64()), (Some(0), Some(0)), "{got}");
    for (who, (asked, answers, _)) in &heard {
        assert_eq!((*asked, *answers), (0, 0), "{who} was asked {asked} questions and got {answers} answers");
    }
    assert_eq!(heard[0].1 .2, 0, "a plain TCP peer got a link");
    assert_eq!(heard[1].1 .2, 0, "a certificate of another authority got a link");
    assert!(heard[2].1 .2 > 0, "the certificate of no host got no link: the test shows TLS, not the access control");
}

/// Both hosts ended well; the post's and the ground's reports of `pose.poses` crossing.
fn poses_crossed(dir: &Path, post: &std::process::Output, ground: &std::process::Output) -> (Value, Value) {
    assert!(post.status.success(), "post: {}", text(&post.stderr));
    assert!(ground.status.success(), "ground: {}", text(&ground.stderr));
    let (post_run, ground_run) = (run_json(&dir.join("post")), run_json(&dir.join("ground")));
    (link(&post_run, "pose.poses").clone(), link(&ground_run, "pose.poses").clone())
}

/// A host's `tls = { ca, cert, key }`.
fn tls(ca: &Path, (cert, key): &(PathBuf, PathBuf)) -> String {
    format!(
        "tls = {{ ca = {:?}, cert = {:?}, key = {:?} }}",
        ca.display().to_string(),
        cert.display().to_string(),
        key.display().to_string()
    )
}

/// The demo over two hosts, its `[hosts.post]` and `[hosts.ground]` sections replaced by
/// `post` and `ground` (each a section's text), the hosts' port `port`.
fn tls_graph(dir: &Path, port: u16, post: &str, ground: &str) -> PathBuf {
    let shipped = graph(dir, "configs/demo-two-hosts.toml", port, port);
    let text = std::fs::read_to_string(&shipped).unwrap();
    let (post_was, ground_was) = (
        format!("[hosts.post]\nlisten = [\"tcp/127.0.0.1:{port}\"]"),
        format!("[hosts.ground]\nconnect = [\"tcp/127.0.0.1:{port}\"]"),
    );
    assert!(text.contains(&post_was) && text.contains(&ground_was), "the hosts' sections moved: {text}");
    let g = dir.join("tls.toml");
    std::fs::write(&g, text.replace(&post_was, post).replace(&ground_was, ground)).unwrap();
    g
}

/// A host of the graph that shares no port with the post (`spare`, its certificate from the
/// graph's authority) connects to the post while the ground runs: it asks for every key, it
/// offers to answer for them, and it acknowledges for the ground every record the post will
/// ever send. Each host's access control gives another only the ports that cross between the
/// two, and only its own questions (the asker's name is in the question's key): `spare` gets
/// no answer and is asked nothing, and the ground loses nothing. (With one access list for
/// every host of the graph, as before, it got every port and its acknowledgements were taken.)
#[test]
fn over_tls_a_host_gets_only_its_ports_and_acknowledges_only_for_itself() {
    let _one = one_at_a_time();
    let tmp = tempfile::tempdir().unwrap();
    let pki = pki(tmp.path(), &["ca"]);
    let ca = pki.join("ca.pem");
    let [post, ground, spare] = ["post", "ground", "spare"].map(|h| certificate(&pki, "ca", h, h));
    let port = free_port();
    let endpoint = format!("tls/127.0.0.1:{port}");
    let g = tls_graph(
        tmp.path(),
        port,
        &format!("[hosts.post]\nlisten = [\"{endpoint}\"]\n{}", tls(&ca, &post)),
        &format!(
            "[hosts.ground]\nconnect = [\"{endpoint}\"]\n{}\n\n[hosts.spare]\n{}",
            tls(&ca, &ground),
            tls(&ca, &spare)
        ),
    );
    let stranger = Stranger::start(&endpoint, Some((&ca, &spare.0, &spare.1)));
    let (post_out, ground_out) = both(&g, tmp.path(), "post", 0, |_, _| {});
    let (asked, answers, peers) = stranger.end();
    let (sent, got) = poses_crossed(tmp.path(), &post_out, &ground_out);
    assert!(sent["messages"].as_u64().unwrap() > 100, "{sent}");
    assert_eq!(
        (sent["messages"].clone(), got["lost"].as_u64()),
        (got["messages"].clone(), Some(0)),
        "post sent {sent}, ground got {got}"
    );
    assert!(peers > 0, "`spare` got no link: the test shows TLS, not the access control");
    assert_eq!((asked, answers), (0, 0), "`spare` was asked {asked} questions and got {answers} answers");
}

/// `posewatch check` refuses a host's TLS that could not work, saying what to do: a
/// certificate that names another host or comes from another authority, a key that is not
/// the certificate's (or not a key), one of X.509 version 1, a file that is not PEM, a tcp/ endpoint beside TLS, and a tls/ endpoint without the files.
#[test]
fn check_refuses_tls_that_could_not_work_and_says_what_to_do() {
    let tmp = tempfile::tempdir().unwrap();
    let pki = tmp.path();
    authority(pki, "ca");
    authority(pki, "other-ca");
    certificate(pki, "ca", "post", "post");
    certificate(pki, "ca", "ground", "ground");
    certificate(pki, "other-ca", "stray", "post");
    std::fs::write(pki.join("notes.txt"), "not a certificate\n").unwrap();
    // Signed without the recipe's extensions: openssl then makes an X.509 version 1 one.
    openssl(
        pki,
        &["x509", "-req", "-in", "post.csr", "-CA", "ca.pem", "-CAkey", "ca.key", "-out", "old.pem", "-days", "2"],
    );
    let shipped = std::fs::read_to_string(repo("configs/demo-two-hosts.toml")).unwrap();
    let check = |post: &str, ground: &str| {
        let text = shipped
            .replace("[hosts.post]\nlisten = [\"tcp/127.0.0.1:7447\"]", &format!("[hosts.post]\n{post}"))
            .replace("[hosts.ground]\nconnect = [\"tcp/127.0.0.1:7447\"]", &format!("[hosts.ground]\n{ground}"));
        let g = pki.join("g.toml");
        std::fs::write(&g, text).unwrap();
        let out = run(&["check", g.to_str().unwrap()]);
        (out.status.code(), text_of(&out))
    };
    fn text_of(out: &std::process::Output) -> String {
        text(&out.stdout) + &text(&out.stderr)
    }
    let tls = |name: &str| format!("tls = {{ ca = \"ca.pem\", cert = \"{name}.pem\", key = \"{name}.key\" }}");
    let ground = format!("connect = [\"tls/127.0.0.1:7447\"]\n{}", tls("ground"));
    let (code, said) = check(&format!("listen = [\"tls/127.0.0.1:7447\"]\n{}", tls("post")), &ground);
    assert_eq!(code, Some(0), "{said}");
    for (post, want) in [
        (format!("listen = [\"tls/127.0.0.1:7447\"]\n{}", tls("ground")), "the certificate names `ground`, but it is host `post`'s: make it with the common name post"),
        ("listen = [\"tls/127.0.0.1:7447\"]\ntls = { ca = \"ca.pem\", cert = \"stray.pem\", key = \"stray.key\" }".to_string(), "stray.pem: issued by CN=other-ca, not by the authority CN=ca"),
        ("listen = [\"tls/127.0.0.1:7447\"]\ntls = { ca = \"ca.pem\", cert = \"notes.txt\", key = \"post.key\" }".to_string(), "notes.txt: not a PEM file"),
        ("listen = [\"tls/127.0.0.1:7447\"]\ntls = { ca = \"ca.pem\", cert = \"post.pem\", key = \"ground.key\" }".to_string(), "ground.key: not the key of the certificate"),
        ("listen = [\"tls/127.0.0.1:7447\"]\ntls = { ca = \"ca.pem\", cert = \"post.pem\", key = \"post.pem\" }".to_string(), "post.pem: not a PEM private key"),
        ("listen = [\"tls/127.0.0.1:7447\"]\ntls = { ca = \"ca.pem\", cert = \"old.pem\", key = \"post.key\" }".to_string(), "old.pem: an X.509 V1 certificate, which TLS refuses"),
        (format!("listen = [\"tcp/127.0.0.1:7447\"]\n{}", tls("post")), "endpoint `tcp/127.0.0.1:7447` is not TLS, but the host has `tls`: write it tls/ADDRESS"),
        ("listen = [\"tls/127.0.0.1:7447\"]".to_string(), "endpoint `tls/127.0.0.1:7447` is TLS: give the host its files, tls = { ca = \"ca.pem\", cert = \"post.pem\", key = \"post.key\" }"),
    ] {
        let (code, said) = check(&post, &ground);
        assert_eq!(code, Some(2), "{post}: {said}");
        assert!(said.contains(want) && said.contains("g.toml:"), "{post}: {said}");
    }
}
