//! `posewatch bench fuzz`: every parser of outside input fed mutated and arbitrary bytes,
//! checked for panics, hangs and memory. A property-test harness rather than cargo-fuzz:
//! it runs on the stable toolchain the build uses, on the same code, with OpenCV linked.
//!
//! Inputs start from seeds (the repository's own files, slices of the real recordings in
//! `--data`, small valid inputs written here) and are mutated in stacks of byte
//! edits: flips, interesting values, deletions, insertions, repeats, truncations, splices,
//! numbers as text. One input in sixteen is arbitrary bytes. An input whose outcome (which
//! error, or success) is new joins the corpus, so mutations go deeper into the parser the
//! longer it runs. Everything follows from `--seed`: a failure is found again by its seed.

use std::panic::AssertUnwindSafe;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use crate::failure::Failure;

#[derive(clap::Args)]
pub struct Args {
    /// Only this target (mavlink, tlog, dataflash, ulog, nexus, camera, graph, frame-times).
    #[arg(long)]
    pub target: Option<String>,
    /// Inputs per target.
    #[arg(long, default_value_t = 2000)]
    pub execs: u64,
    /// Run each target this long instead (overrides --execs).
    #[arg(long)]
    pub seconds: Option<f64>,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Where a crashing or hanging input is written.
    #[arg(long, default_value = ".")]
    pub crashes: PathBuf,
    /// The longest one input may take.
    #[arg(long, default_value_t = 2.0)]
    pub timeout_s: f64,
    /// The process's peak resident memory may not pass this.
    #[arg(long, default_value_t = 1024)]
    pub max_rss_mb: u64,
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// The real recordings (`telemetry/`, `mocap/`, as in the shared data folder) whose
    /// slices seed the log parsers; without it those start from arbitrary bytes.
    #[arg(long)]
    pub data: Option<PathBuf>,
}

/// What one input did: whether something came out of it (a value, a packet, a record), and
/// which path it took: which error by its first words (numbers and quoted values dropped,
/// so that one error path is one outcome), or roughly what was found.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
struct Outcome {
    parsed: bool,
    kind: String,
}

struct Target {
    name: &'static str,
    run: fn(&[u8]) -> Outcome,
    /// The first inputs, from the recordings folder if one is given.
    seeds: fn(Option<&Path>) -> Vec<Vec<u8>>,
}

/// The largest input: parsers stream, so more bytes only make each run slower.
const MAX_INPUT: usize = 64 * 1024;
/// The most inputs kept per target; a new one then takes the place of a random one.
const MAX_CORPUS: usize = 4096;

fn targets() -> Vec<Target> {
    vec![
        Target {
            name: "mavlink",
            run: mavlink,
            seeds: |d| slices(d, &["telemetry/ardusub_small.tlog", "telemetry/ardusub_corrupt_2023-04-18.tlog"]),
        },
        Target {
            name: "tlog",
            run: tlog,
            seeds: |d| slices(d, &["telemetry/ardusub_small.tlog", "telemetry/ardusub_corrupt_2023-04-18.tlog"]),
        },
        Target { name: "dataflash", run: dataflash, seeds: |d| slices(d, &["telemetry/arducopter_log171.bin"]) },
        Target { name: "ulog", run: ulog, seeds: ulog_seeds },
        Target { name: "nexus", run: nexus, seeds: |d| slices(d, &["mocap/nexus_markers.csv"]) },
        Target {
            name: "camera",
            run: camera,
            seeds: |_| repo_files(&["configs/camera_640x480.yml", "configs/camera_1280x720.yml"]),
        },
        Target {
            name: "graph",
            run: graph,
            seeds: |_| {
                repo_files(&["configs/demo.toml", "configs/live.toml", "configs/hd.toml", "configs/flight-replay.toml"])
            },
        },
        Target {
            name: "frame-times",
            run: frame_times,
            seeds: |_| {
                vec![b"source,t_unix_s\nframe_0000.png,1700000000.000000\nframe_0001.png,1700000000.033333\nframe_0002.png,1700000000.066667\n".to_vec()]
            },
        },
        Target { name: "link-batch", run: link_batch, seeds: link_batch_seeds },
        Target { name: "link-frame", run: link_frame, seeds: link_frame_seeds },
        Target { name: "cdr", run: cdr, seeds: cdr_seeds },
        Target { name: "cdr-corners", run: cdr_corners, seeds: cdr_corners_seeds },
        Target {
            name: "foxglove",
            run: foxglove,
            seeds: |_| {
                vec![
                    br#"{"op":"subscribe","subscriptions":[{"id":0,"channelId":3},{"id":1,"channelId":5}]}"#.to_vec(),
                    br#"{"op":"unsubscribe","subscriptionIds":[1]}"#.to_vec(),
                ]
            },
        },
        Target {
            name: "http",
            run: http,
            seeds: |_| {
                vec![b"GET /events?after=12&token=0123456789abcdef HTTP/1.1\r\nHost: 192.168.1.20:8080\r\nCookie: a=b; posewatch_token=0123456789abcdef\r\nLast-Event-ID: 40\r\nAuthorization: Bearer x\r\n\r\n".to_vec(), b"GET / HTTP/1.1\r\nHost: localhost\r\n\r\n".to_vec()]
            },
        },
    ]
}

fn outcome<T>(r: Result<T, String>) -> Outcome {
    match r {
        Ok(_) => Outcome { parsed: true, kind: "ok".into() },
        Err(e) => Outcome { parsed: false, kind: error_kind(&e) },
    }
}

/// A stream format's outcome: its parsers never refuse, they count what is damaged.
fn found(items: u64, damaged: bool) -> Outcome {
    Outcome { parsed: items > 0, kind: format!("{} {}", items.min(3), damaged) }
}

/// An error message's words: without numbers, quoted values and punctuation, cut short, so
/// that one error path is one kind whatever values it names.
fn error_kind(e: &str) -> String {
    let mut kind = String::new();
    let mut quoted = false;
    for c in e.chars() {
        if c == '`' {
            quoted = !quoted;
        } else if !quoted && (c.is_ascii_alphabetic() || c == ' ') {
            kind.push(c);
        }
        if kind.len() >= 40 {
            break;
        }
    }
    kind
}

fn mavlink(data: &[u8]) -> Outcome {
    let mut decoded = 0u64;
    let damage = posewatch_stages::telemetry::framing::packets(data, |_, p| decoded += p.decode().is_some() as u64);
    found(decoded, damage.crc_errors > 0 || damage.bad_bytes > 0)
}

fn tlog(data: &[u8]) -> Outcome {
    let mut decoded = 0u64;
    let damage = posewatch_stages::telemetry::tlog::read(data, |_, p| decoded += p.decode().is_some() as u64);
    let _ = posewatch_stages::telemetry::tlog::whole_records(data);
    found(decoded, damage.bad_bytes > 0)
}

fn dataflash(data: &[u8]) -> Outcome {
    let mut records = 0u64;
    let damage = posewatch_stages::telemetry::dataflash::read(data, |r| {
        records += 1;
        let _ = (r.get("TimeUS"), r.get("Roll"), r.get("Lat"));
    });
    found(records, damage.bad_bytes > 0)
}

fn ulog(data: &[u8]) -> Outcome {
    use posewatch_stages::telemetry::ulog;
    let mut samples = 0u64;
    match ulog::read(data, |s| {
        samples += 1;
        let _ = (s.timestamp_us(), ulog::pose_part(s), s.get("x"));
    }) {
        Ok(damage) => found(samples, damage != ulog::Damage::default()),
        Err(e) => outcome::<()>(Err(e)),
    }
}

fn nexus(data: &[u8]) -> Outcome {
    outcome(
        posewatch_stages::study::mocap::Nexus::parse("fuzz.csv", &String::from_utf8_lossy(data))
            .map(|mut n| n.fill_gaps(10)),
    )
}

fn camera(data: &[u8]) -> Outcome {
    outcome(posewatch_stages::vision::camera::Camera::parse("fuzz.yml", &String::from_utf8_lossy(data)))
}

fn graph(data: &[u8]) -> Outcome {
    let registry = posewatch_stages::registry();
    let r = posewatch_engine::graph::validate::validate(
        Path::new("fuzz.toml"),
        &String::from_utf8_lossy(data),
        &registry,
        &[],
    );
    outcome(r.map_err(|d| d.first().map(|d| d.message.clone()).unwrap_or_default()))
}

fn frame_times(data: &[u8]) -> Outcome {
    outcome(posewatch_stages::vision::frame_files::parse_frame_times("FRAMES.csv", &String::from_utf8_lossy(data)))
}

/// A request head to the dashboard, through its parser and its access check (a token and
/// a name to match).
fn http(data: &[u8]) -> Outcome {
    use posewatch_stages::dashboard::access::{Access, Credentials};
    let access = Access::with_token("0123456789abcdef", &[]);
    outcome(posewatch_stages::dashboard::server::parse_head(data).and_then(|r| {
        let r = r.ok_or("not whole")?;
        let c = Credentials {
            host: r.host.as_deref(),
            query: &r.query,
            cookie: r.cookie.as_deref(),
            authorization: r.authorization.as_deref(),
        };
        access.admit(&c).map_err(|refusal| refusal.message)
    }))
}

/// A frame of an MCAP file, as `posewatch report` reads frames.mcap back (a file a user
/// hands it: its CDR is outside input).
fn cdr(data: &[u8]) -> Outcome {
    outcome(
        posewatch_stages::ros2::read_frame(data).map(|(stamp, format, jpeg)| (stamp.ns(), format.len(), jpeg.len())),
    )
}

fn cdr_seeds(_: Option<&Path>) -> Vec<Vec<u8>> {
    let mut c = posewatch_stages::ros2::cdr::Cdr::default();
    c.i32(1_750_000_000).u32(250_000_000).string("camera").string("jpeg").bytes(&[0xff, 0xd8, 0xff, 0xd9]);
    vec![c.as_bytes().to_vec()]
}

/// The corners of a frame in an MCAP file, as `posewatch report` reads them back.
fn cdr_corners(data: &[u8]) -> Outcome {
    outcome(posewatch_stages::ros2::read_corners(data).map(|(stamp, found, points)| (stamp.ns(), found, points.len())))
}

fn cdr_corners_seeds(_: Option<&Path>) -> Vec<Vec<u8>> {
    let mut c = posewatch_stages::messages::Corners::empty(bytemuck::Zeroable::zeroed());
    c.found = 1;
    c.count = 3;
    c.points[..3].copy_from_slice(&[[10.0, 20.0], [30.5, 40.25], [639.0, 479.0]]);
    let mut rec = posewatch_stages::ros2::LastMessage::default();
    posewatch_stages::ros2::record_corners(&mut rec, 1_750_000_000_250_000_000, 7, &c).expect("in memory");
    vec![rec.0]
}

/// A request a Foxglove client sends (anyone who reaches the port).
fn foxglove(data: &[u8]) -> Outcome {
    outcome(std::str::from_utf8(data).map_err(|e| e.to_string()).and_then(posewatch_stages::foxglove::parse_request))
}

/// A batch of records as another host's link answers a question (what a peer controls).
fn link_batch(data: &[u8]) -> Outcome {
    outcome(posewatch_engine::link::wire::read_batch(data).map(|(_, records)| records.len()))
}

fn link_batch_seeds(_: Option<&Path>) -> Vec<Vec<u8>> {
    use posewatch_engine::link::wire::{write_batch, BatchHead};
    let header = posewatch_engine::message::Header { seq: 7, ..Default::default() };
    let payloads: [&[u8]; 3] = [b"", b"a pose's bytes", &[0u8; 300]];
    let mut out = Vec::new();
    write_batch(
        &mut out,
        BatchHead { run: 1, sent_ns: 2, held_ns: 3, oldest: 1, next: 4 },
        payloads.iter().enumerate().map(|(k, p)| (k as u64 + 1, &header, 5, *p)),
    );
    vec![out]
}

/// A frame as it crosses to another host: its header, then JPEG.
fn link_frame(data: &[u8]) -> Outcome {
    let mut codec = posewatch_stages::vision::frame_link::JpegFrames::default();
    let decoded = codec.wire_len(data).and_then(|n| {
        let mut payload = vec![0u8; n];
        codec.from_wire(data, &mut payload).map(|_| n)
    });
    outcome(decoded)
}

fn link_frame_seeds(_: Option<&Path>) -> Vec<Vec<u8>> {
    use posewatch_stages::messages::FrameMeta;
    let (w, h) = (32u32, 24u32);
    let meta = FrameMeta { tag: bytemuck::Zeroable::zeroed(), width: w, height: h, channels: 1, stride: w };
    let mut frame = bytemuck::bytes_of(&meta).to_vec();
    frame.extend((0..w * h).map(|i| (i * 7 % 256) as u8));
    let mut wire = Vec::new();
    let ok = posewatch_stages::vision::frame_link::JpegFrames::default().to_wire(&frame, &mut wire);
    if ok.is_err() {
        return Vec::new();
    }
    vec![wire]
}

/// The repository the binary was built from: the seeds are its files.
const REPO: &str = env!("CARGO_MANIFEST_DIR");

/// The start, a middle slice and the end of each recording: headers, steady records and
/// whatever a cut-off log ends with.
/// The real ULogs cut to their layouts and first samples, in half an input: their formats
/// alone take 22–24 KB, and their parameters and info (which this parser passes over) as much.
fn ulog_seeds(data: Option<&Path>) -> Vec<Vec<u8>> {
    let mut seeds = Vec::new();
    let Some(data) = data else { return seeds };
    for f in ["telemetry/sample_log_small.ulg", "telemetry/sample_appended_multiple.ulg"] {
        let Ok(bytes) = std::fs::read(data.join(f)) else { continue };
        let (mut seed, mut pos) = (bytes[..16.min(bytes.len())].to_vec(), 16);
        while pos + 3 <= bytes.len() && seed.len() < MAX_INPUT / 2 {
            let end = (pos + 3 + u16::from_le_bytes([bytes[pos], bytes[pos + 1]]) as usize).min(bytes.len());
            if matches!(bytes[pos + 2], b'B' | b'F' | b'A' | b'D') {
                seed.extend_from_slice(&bytes[pos..end]);
            }
            pos = end;
        }
        seeds.push(seed);
    }
    seeds
}

fn slices(data: Option<&Path>, files: &[&str]) -> Vec<Vec<u8>> {
    let mut seeds = Vec::new();
    let Some(data) = data else { return seeds };
    for f in files {
        let Ok(bytes) = std::fs::read(data.join(f)) else { continue };
        let n = bytes.len();
        let size = MAX_INPUT.min(n) / 4;
        for start in [0, n / 2, n.saturating_sub(size)] {
            seeds.push(bytes[start..(start + size).min(n)].to_vec());
        }
    }
    seeds
}

fn repo_files(files: &[&str]) -> Vec<Vec<u8>> {
    files.iter().filter_map(|f| std::fs::read(Path::new(REPO).join(f)).ok()).collect()
}

/// splitmix64: small, fast and the same on every machine.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

/// Bytes that mean something to one of the formats: MAVLink and DataFlash start bytes,
/// separators of CSV, YAML and TOML, and the edges of integers.
const INTERESTING: &[u8] = &[
    0, 0xff, 0x7f, 0x80, 0xfd, 0xfe, 0xa3, 0x95, 0x80, b'\n', b',', b'"', b'[', b']', b'=', b':', b'{', b'-', b'.',
    b'%',
];
const NUMBERS: &[&str] = &[
    "0",
    "-1",
    "4294967296",
    "18446744073709551616",
    "1e308",
    "-1e308",
    "nan",
    "inf",
    "1024",
    "99999999",
    "0.0",
    "-0",
];

fn mutate(rng: &mut Rng, input: &mut Vec<u8>, corpus: &[Vec<u8>]) {
    for _ in 0..1 + rng.below(6) {
        let len = input.len();
        let at = rng.below(len + 1);
        match rng.below(9) {
            0 if len > 0 => input[at.min(len - 1)] ^= 1 << rng.below(8),
            1 if len > 0 => input[at.min(len - 1)] = INTERESTING[rng.below(INTERESTING.len())],
            2 => {
                let end = (at + 1 + rng.below(16)).min(len);
                input.drain(at.min(end)..end);
            }
            3 => {
                let bytes: Vec<u8> = (0..1 + rng.below(16)).map(|_| rng.next() as u8).collect();
                input.splice(at..at, bytes);
            }
            4 if len > 0 => {
                let from = rng.below(len);
                let piece = input[from..(from + 1 + rng.below(64)).min(len)].to_vec();
                for _ in 0..1 + rng.below(4) {
                    input.splice(at..at, piece.iter().copied());
                }
            }
            5 => input.truncate(at),
            6 if !corpus.is_empty() => {
                let other = &corpus[rng.below(corpus.len())];
                let from = rng.below(other.len() + 1);
                input.truncate(at);
                input.extend_from_slice(&other[from..]);
            }
            7 if len >= 4 => {
                let value = [0u32, u32::MAX, 0x7fff_ffff, 0x8000_0000, 256, 65535][rng.below(6)];
                let at = at.min(len - 4);
                input[at..at + 4].copy_from_slice(&value.to_le_bytes());
            }
            _ => {
                let n = NUMBERS[rng.below(NUMBERS.len())].as_bytes();
                input.splice(at..at, n.iter().copied());
            }
        }
    }
    input.truncate(MAX_INPUT);
}

/// The input being run, for the hang watcher: its start (monotonic ns, 0 when idle).
struct Running {
    started_ns: AtomicU64,
}

#[derive(Debug, serde::Serialize)]
pub struct TargetResult {
    pub target: String,
    pub execs: u64,
    pub seconds: f64,
    pub execs_per_s: f64,
    /// Inputs that parsed, and inputs refused with an error.
    pub parsed: u64,
    pub refused: u64,
    /// Inputs kept for their new outcome (the seeds included).
    pub corpus: usize,
    /// The slowest input.
    pub slowest_ms: f64,
}

pub fn main(a: Args) -> Result<(), Failure> {
    let all = targets();
    let chosen: Vec<&Target> = all.iter().filter(|t| a.target.as_deref().is_none_or(|n| n == t.name)).collect();
    if chosen.is_empty() {
        let names: Vec<&str> = all.iter().map(|t| t.name).collect();
        return Err(Failure::Input(format!(
            "--target {}: expected one of {}",
            a.target.unwrap_or_default(),
            names.join(", ")
        )));
    }
    if let Some(d) = a.data.as_deref().filter(|d| !d.join("telemetry").is_dir()) {
        return Err(Failure::Input(format!("--data {}: no telemetry/ folder in it; expected the recordings folder (telemetry/ and mocap/), as ../shared/data beside the repository", d.display())));
    }
    std::fs::create_dir_all(&a.crashes).map_err(|e| Failure::Run(format!("{}: {e}", a.crashes.display())))?;
    let running = Arc::new(Running { started_ns: AtomicU64::new(0) });
    let current: Arc<std::sync::Mutex<(String, Vec<u8>)>> = Default::default();
    watch_for_hangs(running.clone(), current.clone(), Duration::from_secs_f64(a.timeout_s), a.crashes.clone());
    let mut results = Vec::new();
    for t in chosen {
        let r = fuzz(t, &a, &running, &current)?;
        println!(
            "{:<12} {:>9} inputs in {:>7.1} s ({:>8.0}/s): {} parsed, {} refused, corpus {}, slowest {:.1} ms",
            r.target, r.execs, r.seconds, r.execs_per_s, r.parsed, r.refused, r.corpus, r.slowest_ms
        );
        results.push(r);
    }
    let rss = peak_rss_mb();
    println!("peak resident memory: {rss} MB (limit {} MB)", a.max_rss_mb);
    if let Some(path) = &a.json {
        let json = serde_json::json!({"seed": a.seed, "peak_rss_mb": rss, "targets": results});
        std::fs::write(path, serde_json::to_vec_pretty(&json).unwrap_or_default())
            .map_err(|e| Failure::Run(format!("{}: {e}", path.display())))?;
    }
    if rss > a.max_rss_mb {
        return Err(Failure::Run(format!("peak resident memory {rss} MB is over the limit of {} MB", a.max_rss_mb)));
    }
    Ok(())
}

fn fuzz(
    t: &Target,
    a: &Args,
    running: &Running,
    current: &std::sync::Mutex<(String, Vec<u8>)>,
) -> Result<TargetResult, Failure> {
    let mut rng = Rng(a.seed ^ fnv(t.name));
    let mut corpus: Vec<Vec<u8>> = (t.seeds)(a.data.as_deref());
    if corpus.is_empty() {
        corpus.push(Vec::new());
    }
    let mut outcomes = std::collections::HashSet::new();
    let (mut parsed, mut refused, mut execs, mut slowest) = (0u64, 0u64, 0u64, 0f64);
    let started = Instant::now();
    let deadline = a.seconds.map(Duration::from_secs_f64);
    loop {
        let done = match deadline {
            Some(d) => started.elapsed() >= d,
            None => execs >= a.execs,
        };
        if done {
            break;
        }
        // The seeds as they are first, then mutants; now and then arbitrary bytes.
        let input = if (execs as usize) < corpus.len() {
            corpus[execs as usize].clone()
        } else if rng.below(16) == 0 {
            (0..rng.below(512)).map(|_| rng.next() as u8).collect()
        } else {
            let mut input = corpus[rng.below(corpus.len())].clone();
            mutate(&mut rng, &mut input, &corpus);
            input
        };
        if let Ok(mut c) = current.lock() {
            c.0 = t.name.to_string();
            c.1.clone_from(&input);
        }
        let t0 = Instant::now();
        running.started_ns.store(posewatch_engine::os::clock::monotonic_ns(), Ordering::Release);
        let result = std::panic::catch_unwind(AssertUnwindSafe(|| (t.run)(&input)));
        running.started_ns.store(0, Ordering::Release);
        slowest = slowest.max(t0.elapsed().as_secs_f64() * 1e3);
        execs += 1;
        let outcome = match result {
            Ok(o) => o,
            Err(_) => {
                let path = a.crashes.join(format!("fuzz-crash-{}-seed{}-{execs}.bin", t.name, a.seed));
                let _ = std::fs::write(&path, &input);
                return Err(Failure::Run(format!(
                    "target {}: input {execs} (seed {}) panicked; it is in {}",
                    t.name,
                    a.seed,
                    path.display()
                )));
            }
        };
        if outcome.parsed {
            parsed += 1;
        } else {
            refused += 1;
        }
        if outcomes.insert(outcome) && (execs as usize) > corpus.len() {
            if corpus.len() < MAX_CORPUS {
                corpus.push(input);
            } else {
                let k = rng.below(MAX_CORPUS);
                corpus[k] = input;
            }
        }
    }
    let seconds = started.elapsed().as_secs_f64();
    Ok(TargetResult {
        target: t.name.to_string(),
        execs,
        seconds,
        execs_per_s: execs as f64 / seconds.max(1e-9),
        parsed,
        refused,
        corpus: corpus.len(),
        slowest_ms: slowest,
    })
}

/// A thread that ends the process if one input runs past the timeout, leaving the input in
/// a file: a hang cannot be caught, only noticed.
fn watch_for_hangs(
    running: Arc<Running>,
    current: Arc<std::sync::Mutex<(String, Vec<u8>)>>,
    timeout: Duration,
    dir: PathBuf,
) {
    std::thread::spawn(move || loop {
        std::thread::sleep(Duration::from_millis(100));
        let started = running.started_ns.load(Ordering::Acquire);
        if started != 0
            && posewatch_engine::os::clock::monotonic_ns().saturating_sub(started) > timeout.as_nanos() as u64
        {
            let (name, input) = current.lock().map(|c| c.clone()).unwrap_or_default();
            let path = dir.join(format!("fuzz-hang-{name}.bin"));
            let _ = std::fs::write(&path, &input);
            eprintln!("posewatch: target {name}: an input ran past {timeout:?}; it is in {}", path.display());
            std::process::exit(1);
        }
    });
}

fn fnv(s: &str) -> u64 {
    s.bytes().fold(0xcbf2_9ce4_8422_2325, |h, b| (h ^ b as u64).wrapping_mul(0x100_0000_01b3))
}

/// The process's peak resident set (VmHWM), MB.
fn peak_rss_mb() -> u64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.split_whitespace().next()?.parse::<u64>().ok())
        .unwrap_or(0)
        / 1024
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn error_kinds_drop_numbers_and_quoted_values() {
        assert_eq!(error_kind("fuzz.csv:12: `abc` is not a number"), "fuzzcsv  is not a number");
    }

    /// The same seed gives the same mutants; and mutants stay under the size limit.
    #[test]
    fn mutation_follows_the_seed() {
        let corpus = vec![b"source,t_unix_s\nframe,1.0\n".to_vec()];
        let run = |seed| {
            let mut rng = Rng(seed);
            (0..200)
                .map(|_| {
                    let mut x = corpus[0].clone();
                    mutate(&mut rng, &mut x, &corpus);
                    x
                })
                .collect::<Vec<_>>()
        };
        assert_eq!(run(7), run(7));
        assert_ne!(run(7), run(8));
        assert!(run(7).iter().all(|x| x.len() <= MAX_INPUT));
        assert!(run(7).iter().any(|x| *x != corpus[0]));
    }
}
