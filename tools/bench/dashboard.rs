//! `posewatch bench dashboard --cores N [--viewer foxglove]`: what a viewer costs the live
//! graph, the dashboard or Foxglove's connection. One generated flight replayed through
//! configs/live-replay.toml at its real pace, pinned to the first N cores, alternately without
//! the viewer's stage and with it, `--rounds` times each. With it, a client (this process,
//! unpinned: it stands for the phone or the laptop) takes everything, as the page or Foxglove
//! does: the dashboard's event stream and every preview frame, or every Foxglove channel.
//! From each run's run.json: every stage's p99 time per message and capture → compare p99
//! after the warm-up; the viewer's share of a core; and, from the dashboard's client, the
//! delay from compare's send to the stream bringing it (the browser's own part is in
//! tests/dashboard.rs's output; Foxglove's messages carry the drone's clock, not the send's).

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use serde_json::{json, Value};

use crate::bench::live::{file_sets, generate_flight, pin, read_json};
use crate::failure::Failure;

#[derive(clap::Args)]
pub struct Args {
    #[command(flatten)]
    pub replay: crate::bench::live::Replay,
    /// Runs of each, alternating.
    #[arg(long, default_value_t = 2)]
    pub rounds: usize,
    #[arg(long, default_value = "configs/live-replay.toml")]
    pub graph: PathBuf,
    /// STAGE.PARAM=VALUE for both replays (one of the viewer's for the runs with it only).
    #[arg(long = "set")]
    pub set: Vec<String>,
    /// The viewer measured: its stage's name in the graph.
    #[arg(long, value_enum, default_value_t = Viewer::Dashboard)]
    pub viewer: Viewer,
    #[arg(long)]
    pub json: Option<PathBuf>,
}

#[derive(Clone, Copy, PartialEq, clap::ValueEnum)]
pub enum Viewer {
    Dashboard,
    Foxglove,
}

impl Viewer {
    fn stage(self) -> &'static str {
        match self {
            Viewer::Dashboard => "dashboard",
            Viewer::Foxglove => "foxglove",
        }
    }
}

pub fn main(a: Args) -> Result<(), Failure> {
    a.replay.check()?;
    let dir = std::env::temp_dir().join(format!("posewatch-bench-dashboard-{}", std::process::id()));
    std::fs::create_dir_all(&dir).map_err(|e| Failure::Run(format!("{}: {e}", dir.display())))?;
    let result = measure(&a, &dir);
    let _ = std::fs::remove_dir_all(&dir);
    let doc = result?;
    if let Some(p) = &a.json {
        std::fs::write(p, serde_json::to_vec_pretty(&doc).unwrap_or_default())
            .map_err(|e| Failure::Run(format!("{}: {e}", p.display())))?;
    }
    Ok(())
}

fn measure(a: &Args, dir: &Path) -> Result<Value, Failure> {
    let mut sets = generate_flight(&dir.join("flight"), a.replay.seconds, a.replay.fps, false, false)?;
    sets.extend(file_sets(false)?);
    let viewer = a.viewer.stage();
    // Any free port for each viewer the graph has: the other one stays, idle.
    sets.extend(["dashboard.listen=127.0.0.1:0".into(), "foxglove.listen=127.0.0.1:0".into()]);
    sets.extend(a.set.iter().cloned());
    let without = without_viewer(&a.graph, dir, viewer)?;
    let mut runs: Vec<(bool, Value, Option<Client>)> = Vec::new();
    for round in 0..a.rounds {
        for with in [false, true] {
            eprintln!("bench dashboard: round {}, {} the {viewer}", round + 1, if with { "with" } else { "without" });
            let out = dir.join(format!("run-{round}-{with}"));
            let graph = if with { a.graph.clone() } else { without.clone() };
            let own = format!("{viewer}.");
            let set: Vec<String> = sets.iter().filter(|s| with || !s.starts_with(&own)).cloned().collect();
            let client = replay(a, &graph, &set, &out, with)?;
            runs.push((with, read_json(&out.join("run.json"))?, client));
        }
    }
    Ok(summarise(a, &runs))
}

/// The graph without its viewer's stage, in `dir` (its files are given as absolute `--set`s).
fn without_viewer(graph: &Path, dir: &Path, viewer: &str) -> Result<PathBuf, Failure> {
    let text = std::fs::read_to_string(graph).map_err(|e| Failure::Input(format!("{}: {e}", graph.display())))?;
    let mut table: toml::Table =
        toml::from_str(&text).map_err(|e| Failure::Input(format!("{}: {e}", graph.display())))?;
    let stages = table
        .get_mut("stages")
        .and_then(|s| s.as_table_mut())
        .ok_or_else(|| Failure::Input(format!("{}: no [stages]", graph.display())))?;
    stages
        .remove(viewer)
        .ok_or_else(|| Failure::Input(format!("{}: no {viewer} stage to go without", graph.display())))?;
    let path = dir.join(format!("without-{viewer}.toml"));
    std::fs::write(&path, toml::to_string(&table).map_err(|e| Failure::Run(e.to_string()))?)
        .map_err(|e| Failure::Run(format!("{}: {e}", path.display())))?;
    Ok(path)
}

/// One replay; with the viewer, a client reads it throughout.
fn replay(a: &Args, graph: &Path, sets: &[String], out: &Path, with: bool) -> Result<Option<Client>, Failure> {
    let mut cmd = std::process::Command::new(std::env::current_exe().map_err(|e| Failure::Run(e.to_string()))?);
    cmd.arg("run").arg(graph).arg("--out").arg(out).arg("-q");
    for s in sets {
        cmd.args(["--set", s]);
    }
    cmd.stdout(std::process::Stdio::null()).stderr(std::process::Stdio::piped());
    pin(&mut cmd, a.replay.cores);
    let child = cmd.spawn().map_err(|e| Failure::Run(format!("posewatch run: {e}")))?;
    let client = match (with, a.viewer) {
        (false, _) => None,
        (true, Viewer::Dashboard) => Some(read_stream(&wait_url(&out.join("dashboard.url"))?)?),
        (true, Viewer::Foxglove) => Some(read_foxglove(&wait_url(&out.join("foxglove.url"))?)?),
    };
    let done = child.wait_with_output().map_err(|e| Failure::Run(e.to_string()))?;
    if !done.status.success() {
        return Err(Failure::Run(format!(
            "the replay failed ({}): {}",
            done.status,
            String::from_utf8_lossy(&done.stderr).trim()
        )));
    }
    Ok(client)
}

/// What the client saw: each pose's delay from compare's send to its arrival here (ms; the
/// dashboard's only), the frames it had and the messages.
struct Client {
    delays_ms: Vec<f64>,
    frames: u64,
    frame_bytes: u64,
    messages: u64,
}

/// The URL a viewer writes once it listens.
fn wait_url(url_file: &Path) -> Result<String, Failure> {
    let start = Instant::now();
    loop {
        match std::fs::read_to_string(url_file) {
            Ok(s) if s.ends_with('\n') => return Ok(s.trim().to_string()),
            _ if start.elapsed() > Duration::from_secs(60) => {
                return Err(Failure::Run(format!("{} did not appear", url_file.display())))
            }
            _ => std::thread::sleep(Duration::from_millis(20)),
        }
    }
}

/// Subscribes to every channel Foxglove's connection advertises, and takes every message
/// until the run closes it.
fn read_foxglove(url: &str) -> Result<Client, Failure> {
    use tungstenite::client::IntoClientRequest;
    let fail = |e: String| Failure::Run(format!("{url}: {e}"));
    let mut req = url.into_client_request().map_err(|e| fail(e.to_string()))?;
    req.headers_mut()
        .insert("sec-websocket-protocol", tungstenite::http::HeaderValue::from_static("foxglove.websocket.v1"));
    let host = url.trim_start_matches("ws://").split('/').next().unwrap_or_default().to_string();
    let stream = TcpStream::connect(&host).map_err(|e| fail(e.to_string()))?;
    let (mut ws, _) = tungstenite::client(req, stream).map_err(|e| fail(e.to_string()))?;
    let mut client = Client { delays_ms: Vec::new(), frames: 0, frame_bytes: 0, messages: 0 };
    let mut image = None;
    loop {
        match ws.read() {
            Ok(tungstenite::Message::Text(t)) => {
                let v: Value = serde_json::from_str(&t).unwrap_or_default();
                let Some(channels) = v["channels"].as_array().filter(|_| v["op"] == "advertise") else { continue };
                let subs: Vec<Value> =
                    channels.iter().map(|c| json!({ "id": c["id"], "channelId": c["id"] })).collect();
                image = image.or(channels
                    .iter()
                    .find(|c| c["topic"] == posewatch_stages::ros2::IMAGE)
                    .and_then(|c| c["id"].as_u64()));
                let subscribe = json!({ "op": "subscribe", "subscriptions": subs }).to_string();
                ws.send(tungstenite::Message::text(subscribe)).map_err(|e| fail(e.to_string()))?;
            }
            Ok(tungstenite::Message::Binary(b)) if b.len() >= 13 => {
                client.messages += 1;
                let sub = u32::from_le_bytes([b[1], b[2], b[3], b[4]]) as u64;
                if Some(sub) == image {
                    client.frames += 1;
                    client.frame_bytes += b.len() as u64 - 13;
                }
            }
            Ok(tungstenite::Message::Close(_)) | Err(_) => break,
            Ok(_) => {}
        }
    }
    Ok(client)
}

/// Reads the event stream until its end, fetching each preview frame it announces.
fn read_stream(url: &str) -> Result<Client, Failure> {
    let host = url.trim_start_matches("http://").trim_end_matches('/').to_string();
    let fail = |e: std::io::Error| Failure::Run(format!("{url}: {e}"));
    let mut s = TcpStream::connect(&host).map_err(fail)?;
    write!(s, "GET /events HTTP/1.1\r\nHost: {host}\r\n\r\n").map_err(fail)?;
    let mut lines = BufReader::new(s);
    let mut client = Client { delays_ms: Vec::new(), frames: 0, frame_bytes: 0, messages: 0 };
    let mut event = String::new();
    let mut line = String::new();
    while lines.read_line(&mut line).map_err(fail)? > 0 {
        let l = line.trim_end();
        if let Some(e) = l.strip_prefix("event: ") {
            event = e.to_string();
        } else if let Some(data) = l.strip_prefix("data: ") {
            let now = posewatch_stages::dashboard::server::now_ms();
            let v: Value = serde_json::from_str(data).unwrap_or_default();
            client.messages += 1;
            match event.as_str() {
                "samples" => client.delays_ms.extend(
                    v["samples"].as_array().into_iter().flatten().map(|s| now - s["made_ms"].as_f64().unwrap_or(now)),
                ),
                "frame" => {
                    client.frame_bytes += fetch(&host, "/frame.jpg").map_err(fail)?;
                    client.frames += 1;
                }
                "end" => break,
                _ => {}
            }
        }
        line.clear();
    }
    Ok(client)
}

fn fetch(host: &str, path: &str) -> std::io::Result<u64> {
    let mut s = TcpStream::connect(host)?;
    write!(s, "GET {path} HTTP/1.1\r\nHost: {host}\r\n\r\n")?;
    let mut body = Vec::new();
    s.read_to_end(&mut body)?;
    Ok(body.len() as u64)
}

fn quantile(v: &[f64], q: f64) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    s.get(((s.len() as f64 - 1.0) * q).round() as usize).copied().unwrap_or(f64::NAN)
}

fn summarise(a: &Args, runs: &[(bool, Value, Option<Client>)]) -> Value {
    let stage_p99 = |run: &Value, name: &str| {
        run["stages"]
            .as_array()
            .and_then(|s| s.iter().find(|s| s["stage"] == name))
            .and_then(|s| s["process"]["p99_us"].as_f64())
            .map(|us| us / 1e3)
    };
    let names: Vec<String> = runs
        .iter()
        .find(|r| !r.0)
        .and_then(|r| r.1["stages"].as_array())
        .map(|s| s.iter().filter_map(|s| s["stage"].as_str().map(String::from)).collect())
        .unwrap_or_default();
    // The median over the rounds of each kind.
    let med = |with: bool, f: &dyn Fn(&Value) -> Option<f64>| {
        quantile(&runs.iter().filter(|r| r.0 == with).filter_map(|r| f(&r.1)).collect::<Vec<_>>(), 0.5)
    };
    println!(
        "bench dashboard: the {} in {} on {} core(s), {:.0} s of flight at {} fps, {} rounds of each, alternating{}",
        a.viewer.stage(),
        a.graph.display(),
        a.replay.cores,
        a.replay.seconds,
        a.replay.fps,
        a.rounds,
        a.set.iter().map(|s| format!(" --set {s}")).collect::<String>()
    );
    // Each round's figure too: how far apart two runs of the same graph are says what a
    // difference between the medians is worth.
    let rounds = |with: bool, n: &str| -> Vec<f64> {
        runs.iter().filter(|r| r.0 == with).filter_map(|r| stage_p99(&r.1, n)).collect()
    };
    let spread = |v: &[f64]| {
        v.iter().copied().fold(f64::NEG_INFINITY, f64::max) - v.iter().copied().fold(f64::INFINITY, f64::min)
    };
    println!("  p99 time per message, ms (median of the rounds; in brackets, the rounds' spread: max − min)");
    println!("  {:<12} {:>17} {:>17} {:>9}", "stage", "without", "with", "added");
    let mut stages = Vec::new();
    let mut worst: f64 = f64::NEG_INFINITY;
    for n in &names {
        let (wo, w) = (med(false, &|r| stage_p99(r, n)), med(true, &|r| stage_p99(r, n)));
        let (swo, sw) = (spread(&rounds(false, n)), spread(&rounds(true, n)));
        worst = worst.max(w - wo);
        println!("  {n:<12} {wo:>8.3} [{swo:>6.3}] {w:>8.3} [{sw:>6.3}] {:>+9.3}", w - wo);
        stages.push(json!({ "stage": n, "without_ms": wo, "with_ms": w, "without_rounds_ms": rounds(false, n), "with_rounds_ms": rounds(true, n) }));
    }
    let settled = |r: &Value| {
        r["stages"]
            .as_array()
            .and_then(|s| s.iter().find(|s| s["stage"] == "compare"))
            .and_then(|c| c["settled"]["end_to_end"]["p99_us"].as_f64())
            .map(|us| us / 1e3)
    };
    let (e_wo, e_w) = (med(false, &settled), med(true, &settled));
    let share = med(true, &|r| {
        let wall = r["wall_s"].as_f64()?;
        r["stages"].as_array()?.iter().find(|s| s["stage"] == a.viewer.stage())?["cpu_s"].as_f64().map(|c| c / wall)
    });
    let delays: Vec<f64> = runs.iter().filter_map(|r| r.2.as_ref()).flat_map(|c| c.delays_ms.iter().copied()).collect();
    let frames: u64 = runs.iter().filter_map(|r| r.2.as_ref()).map(|c| c.frames).sum();
    let bytes: u64 = runs.iter().filter_map(|r| r.2.as_ref()).map(|c| c.frame_bytes).sum();
    let messages: u64 = runs.iter().filter_map(|r| r.2.as_ref()).map(|c| c.messages).sum();
    println!("  most added to a stage's p99: {worst:+.3} ms");
    println!("  capture → compare p99 after warm-up: {e_wo:.2} ms without, {e_w:.2} ms with");
    println!("  the {}'s share of a core (its process, start-up included): {:.2} %", a.viewer.stage(), 100.0 * share);
    if !delays.is_empty() {
        println!(
            "  compare's send → the stream at the client: p50 {:.1} ms, p99 {:.1} ms, max {:.1} ms over {} poses",
            quantile(&delays, 0.5),
            quantile(&delays, 0.99),
            quantile(&delays, 1.0),
            delays.len()
        );
    }
    println!(
        "  the client took {messages} messages, {frames} frames among them, {:.0} kB each",
        bytes as f64 / frames.max(1) as f64 / 1e3
    );
    json!({ "viewer": a.viewer.stage(), "cores": a.replay.cores, "seconds": a.replay.seconds, "fps": a.replay.fps, "rounds": a.rounds, "stages": stages, "most_added_p99_ms": worst, "settled_p99_ms": [e_wo, e_w], "viewer_core_share": share, "messages": messages, "delay_ms": { "p50": quantile(&delays, 0.5), "p99": quantile(&delays, 0.99), "max": quantile(&delays, 1.0), "count": delays.len() }, "preview_frames": frames })
}
