//! `posewatch bench`: the benchmarks, each in its own file ([`live`], [`vision`], [`stereo`],
//! [`dashboard`], [`soak`], [`fuzz`]; the shell and Python scripts beside them run these over
//! seeds), and here `bench transport`: cross-process latency of frame-sized messages,
//! iceoryx2 zero copy with event wake-up against a Unix-domain-socket copy, measured in the
//! same run.
//!
//! Both sides stamp CLOCK_MONOTONIC, which all processes share. Messages go one at a time
//! (the receiver acknowledges each), so queueing never enters the figures: what is measured
//! is hand-over plus wake-up. The zero-copy hop is also split: the sender's loan-to-notify
//! (send), the receiver's wait returning (woken, from the stamp), and its taking of the
//! sample (receive).

pub mod clock;
pub mod dashboard;
pub mod fuzz;
pub mod live;
mod procfs;
pub mod soak;
pub mod stereo;
pub mod vision;

use std::io::{Read, Write};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::PathBuf;
use std::process::{Command as Proc, Stdio};
use std::time::Duration;

use iceoryx2::prelude::*;
use posewatch_engine::observe::latency::{Latency, Quantiles};
use posewatch_engine::os::clock::monotonic_ns;
use posewatch_engine::transport::ipc::{self, Svc};

use crate::failure::Failure;

#[derive(clap::Subcommand)]
pub enum Command {
    /// Latency of one message between two processes, zero copy against a socket copy.
    Transport(TransportArgs),
    /// Detection rate, pose accuracy and time per distance band, detector and solver.
    Vision(crate::bench::vision::Args),
    /// Time per pose of the error-model stage's band, against the general RBF prediction.
    ErrorModel(ErrorModelArgs),
    /// Every parser of outside input fed mutated and arbitrary bytes: no panic, no hang,
    /// bounded memory.
    Fuzz(crate::bench::fuzz::Args),
    /// The live graph on a generated flight replayed at its real pace, pinned to N cores:
    /// capture → compare latency, frames done within a frame period, CPU per stage, and the
    /// graph's CPU when idle.
    Live(crate::bench::live::Args),
    /// What the dashboard costs the live graph: the replay without it and with it (and a
    /// client reading it), alternately, pinned to N cores.
    Dashboard(crate::bench::dashboard::Args),
    /// The demo graph for N minutes, each stage's memory, files and time per message sampled
    /// every minute, with their slopes.
    Soak(crate::bench::soak::Args),
    /// One live estimate of the offsets on flights of each length: its time should not grow
    /// with the flight.
    Clock(crate::bench::clock::Args),
}

#[derive(clap::Args)]
pub struct ErrorModelArgs {
    #[arg(long, default_value = "configs/error_model.json")]
    pub model: std::path::PathBuf,
    #[arg(long, default_value_t = 100_000)]
    pub poses: usize,
}

/// The band of `poses` poses spread over the model's training range, timed; beside it, the
/// same networks through `Network::predict` (a matrix per call), in the same run.
fn bench_error_model(a: &ErrorModelArgs) -> Result<(), Failure> {
    use posewatch_stages::messages::{Pose, SourceTag};
    use posewatch_stages::study::error_model::{Bander, ErrorModel};
    let model = ErrorModel::load(&a.model).map_err(Failure::Input)?;
    let bander = Bander::load(&a.model, 2.0, &model.measured_with, false).map_err(Failure::Input)?;
    let r = &model.training_range;
    let pose = |k: usize| {
        let f = |d: usize| r.min[d] + (r.max[d] - r.min[d]) * (((k * (d + 3) * 7919) % 1000) as f64 / 1000.0);
        let mut p = Pose::not_found(SourceTag::numbered(k as u64, 0.0));
        p.found = 1;
        p.tvec = [f(0), f(1), f(2)];
        p.euler = [f(3).to_radians(), f(4).to_radians(), f(5).to_radians()];
        for k in 0..6 {
            p.cov[k * 7] = if k < 3 { 1e-6 } else { 1e-5 };
        }
        p
    };
    let poses: Vec<Pose> = (0..a.poses.max(1)).map(pose).collect();
    let started = std::time::Instant::now();
    let mut sum = 0.0;
    // The stage's work per pose: the board's speed from the pose before, then the band.
    let mut track = bander.track();
    for (k, p) in poses.iter().enumerate() {
        let speed = track.next(k as f64 / 30.0, &posewatch_stages::study::error_model::inputs(p));
        sum += bander.band(p, speed).band[0];
    }
    let stage_ns = started.elapsed().as_nanos() as f64 / poses.len() as f64;
    let n = (poses.len() / 10).max(1);
    let started = std::time::Instant::now();
    for p in &poses[..n] {
        let x = nalgebra::DMatrix::from_column_slice(
            6,
            1,
            &[
                p.tvec[0],
                p.tvec[1],
                p.tvec[2],
                p.euler[0].to_degrees(),
                p.euler[1].to_degrees(),
                p.euler[2].to_degrees(),
            ],
        );
        sum += model.position.network.predict(&x).map_err(Failure::Run)?[(0, 0)]
            + model.orientation.network.predict(&x).map_err(Failure::Run)?[(0, 0)];
    }
    let general_ns = started.elapsed().as_nanos() as f64 / n as f64;
    println!("error-model band: {:.2} µs per pose ({} poses); Network::predict of both networks: {:.2} µs per pose ({n} poses); ratio {:.1}× (checksum {sum:.3})", stage_ns / 1e3, poses.len(), general_ns / 1e3, general_ns / stage_ns);
    Ok(())
}

#[derive(clap::Args, Clone)]
pub struct TransportArgs {
    #[arg(long, default_value_t = 921_600)]
    pub payload_bytes: usize,
    /// Every size from 64 B to 8 MiB (64, 4096, 65536, 921600, 8388608) in one run, where
    /// --payload-bytes gives one.
    #[arg(long)]
    pub sweep: bool,
    #[arg(long, default_value_t = 2000)]
    pub messages: usize,
    #[arg(long)]
    pub json: Option<PathBuf>,
}

/// The transports `bench transport` times, side by side.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Transport {
    Iceoryx2,
    Unix,
}

const TRANSPORTS: &[(&str, Transport)] = &[("iceoryx2", Transport::Iceoryx2), ("unix", Transport::Unix)];

#[derive(clap::Args)]
pub struct PeerArgs {
    #[arg(long, value_parser = crate::choice::table(TRANSPORTS))]
    pub transport: Transport,
    #[arg(long)]
    pub payload_bytes: usize,
    #[arg(long)]
    pub messages: usize,
    #[arg(long)]
    pub prefix: String,
    #[arg(long)]
    pub socket: PathBuf,
}

const WAIT: Duration = Duration::from_secs(5);

/// The payloads of `--sweep`: a pose, a page, a small image, a VGA BGR frame, 8 MiB.
const SWEEP: &[usize] = &[64, 4096, 65_536, 921_600, 8 << 20];

/// What a bench peer measured: the hop, and for zero copy its receiving side's split.
#[derive(serde::Serialize, serde::Deserialize)]
struct PeerFigures {
    latency: Quantiles,
    /// From the sender's stamp to the receiver's wait returning.
    woken: Option<Quantiles>,
    /// From the wait returning to the sample taken and read.
    receive: Option<Quantiles>,
}

/// One payload size, both transports, side by side.
struct Hop {
    payload_bytes: usize,
    zero_copy: PeerFigures,
    /// The sender's loan, stamp, send and notify.
    send: Quantiles,
    copy: Quantiles,
}

pub fn main(cmd: Command) -> Result<(), Failure> {
    let args = match cmd {
        Command::Transport(args) => args,
        Command::Vision(args) => return crate::bench::vision::main(args),
        Command::ErrorModel(args) => return bench_error_model(&args),
        Command::Fuzz(args) => return crate::bench::fuzz::main(args),
        Command::Soak(args) => return crate::bench::soak::main(args),
        Command::Live(args) => return crate::bench::live::main(args),
        Command::Dashboard(args) => return crate::bench::dashboard::main(args),
        Command::Clock(args) => return crate::bench::clock::main(args),
    };
    if args.payload_bytes < 8 || args.messages == 0 {
        return Err(Failure::Input("--payload-bytes must be at least 8 and --messages at least 1".into()));
    }
    let sizes = if args.sweep { SWEEP.to_vec() } else { vec![args.payload_bytes] };
    let mut hops = Vec::new();
    for &payload_bytes in &sizes {
        hops.push(measure_hop(&TransportArgs { payload_bytes, ..args.clone() })?);
    }
    print_hops(&hops, args.messages);
    let json = match &hops[..] {
        [one] => hop_json(one, args.messages),
        _ => {
            serde_json::json!({"messages": args.messages, "sweep": hops.iter().map(|h| hop_json(h, args.messages)).collect::<Vec<_>>()})
        }
    };
    if let Some(path) = &args.json {
        std::fs::write(path, serde_json::to_vec_pretty(&json).unwrap_or_default())
            .map_err(|e| Failure::Run(format!("{}: {e}", path.display())))?;
    }
    Ok(())
}

/// Both transports at one size, each through its own peer process.
fn measure_hop(args: &TransportArgs) -> Result<Hop, Failure> {
    let prefix = format!("pwbench{}_", std::process::id());
    posewatch_engine::transport::state::make_state_dir(&prefix).map_err(Failure::Run)?;
    let socket = std::env::temp_dir().join(format!("posewatch-bench-{}.sock", std::process::id()));
    let zero_copy = iceoryx_side(args, &prefix, &socket);
    let copy = socket_side(args, &prefix, &socket);
    let _ = std::fs::remove_file(&socket);
    posewatch_engine::transport::state::sweep_prefix(&prefix);
    let ((zero_copy, send), copy) = (zero_copy.map_err(Failure::Run)?, copy.map_err(Failure::Run)?);
    Ok(Hop { payload_bytes: args.payload_bytes, zero_copy, send, copy: copy.latency })
}

fn hop_json(h: &Hop, messages: usize) -> serde_json::Value {
    let q = |q: &Quantiles| serde_json::json!({"count": q.count, "p50_us": q.p50_us, "p99_us": q.p99_us, "p999_us": q.p999_us, "max_us": q.max_us});
    let result = |name: &str, x: &Quantiles| {
        let mut v = q(x);
        v["transport"] = name.into();
        v
    };
    serde_json::json!({
        "payload_bytes": h.payload_bytes,
        "messages": messages,
        "results": [result("iceoryx2-zero-copy", &h.zero_copy.latency), result("unix-socket-copy", &h.copy)],
        "zero_copy_split": {
            "send": q(&h.send),
            "woken": h.zero_copy.woken.as_ref().map(q),
            "receive": h.zero_copy.receive.as_ref().map(q),
        },
    })
}

fn print_hops(hops: &[Hop], messages: usize) {
    println!("{messages} messages a size, one at a time; µs, p50 / p99 / max");
    println!(
        "  {:>9}  {:>26}  {:>26}  {:>7}  zero copy split at p50: send, woken (from the stamp), receive",
        "payload", "iceoryx2 zero copy + event", "unix socket copy", "ratio"
    );
    for h in hops {
        let (z, c) = (&h.zero_copy.latency, &h.copy);
        let p50 = |q: &Option<Quantiles>| q.as_ref().map_or(f64::NAN, |q| q.p50_us);
        println!(
            "  {:>9}  {:>8.1} / {:>6.1} / {:>8.1}  {:>8.1} / {:>6.1} / {:>8.1}  {:>6.1}x  {:.1}, {:.1}, {:.1}",
            h.payload_bytes,
            z.p50_us,
            z.p99_us,
            z.max_us,
            c.p50_us,
            c.p99_us,
            c.max_us,
            c.p50_us / z.p50_us,
            h.send.p50_us,
            p50(&h.zero_copy.woken),
            p50(&h.zero_copy.receive)
        );
    }
}

fn spawn_peer(
    transport: Transport,
    args: &TransportArgs,
    prefix: &str,
    socket: &std::path::Path,
) -> Result<std::process::Child, String> {
    let exe = std::env::current_exe().map_err(|e| e.to_string())?;
    Proc::new(exe)
        .args([
            "bench-peer",
            "--transport",
            crate::choice::word(TRANSPORTS, transport),
            "--payload-bytes",
            &args.payload_bytes.to_string(),
            "--messages",
            &args.messages.to_string(),
            "--prefix",
            prefix,
        ])
        .arg("--socket")
        .arg(socket)
        .stdout(Stdio::piped())
        .spawn()
        .map_err(|e| format!("cannot start the bench peer: {e}"))
}

fn collect(child: std::process::Child) -> Result<PeerFigures, String> {
    let out = child.wait_with_output().map_err(|e| e.to_string())?;
    if !out.status.success() {
        return Err(format!("bench peer failed: {}", out.status));
    }
    serde_json::from_slice(&out.stdout).map_err(|e| format!("bench peer output: {e}"))
}

struct Bench {
    node: Node<Svc>,
}

impl Bench {
    fn new(prefix: &str, name: &str) -> Result<Bench, String> {
        let root =
            posewatch_engine::transport::state::iceoryx_root(&posewatch_engine::transport::state::state_dir_of(prefix));
        let config = ipc::config(prefix, &root).map_err(String::from)?;
        Ok(Bench { node: ipc::node(&config, name).map_err(String::from)? })
    }

    fn channel(
        &self,
    ) -> Result<iceoryx2::service::port_factory::publish_subscribe::PortFactory<Svc, [u8], u64>, String> {
        self.node
            .service_builder(&ServiceName::new("bench/frames").map_err(|e| format!("{e:?}"))?)
            .publish_subscribe::<[u8]>()
            .user_header::<u64>()
            .subscriber_max_buffer_size(2)
            .open_or_create()
            .map_err(|e| format!("bench channel: {e:?}"))
    }

    fn event(&self, name: &str) -> Result<iceoryx2::service::port_factory::event::PortFactory<Svc>, String> {
        // Only the peers' own notifications may wake a waiter: a port appearing is not an ack.
        self.node
            .service_builder(&ServiceName::new(name).map_err(|e| format!("{e:?}"))?)
            .event()
            .disable_notifier_created_event()
            .disable_notifier_dropped_event()
            .disable_notifier_dead_event()
            .open_or_create()
            .map_err(|e| format!("bench event: {e:?}"))
    }
}

fn iceoryx_side(
    args: &TransportArgs,
    prefix: &str,
    socket: &std::path::Path,
) -> Result<(PeerFigures, Quantiles), String> {
    let b = Bench::new(prefix, "bench-sender")?;
    let channel = b.channel()?;
    let publisher =
        channel.publisher_builder().initial_max_slice_len(args.payload_bytes).create().map_err(|e| format!("{e:?}"))?;
    let bell = b.event("bench/bell")?.notifier_builder().create().map_err(|e| format!("{e:?}"))?;
    let ack = b.event("bench/ack")?.listener_builder().create().map_err(|e| format!("{e:?}"))?;
    let child = spawn_peer(Transport::Iceoryx2, args, prefix, socket)?;
    // The peer says it is subscribed by a first acknowledgement.
    wait(&ack, "the bench peer did not subscribe")?;
    let mut send = Latency::new();
    for i in 0..args.messages {
        let sample = publisher.loan_slice_uninit(args.payload_bytes).map_err(|e| format!("{e:?}"))?;
        // SAFETY: shared memory holds bytes; the receiver reads them in place.
        let mut sample = unsafe { sample.assume_init() };
        // Touch the frame as a producer would at its edges; the full write is capture's work,
        // not the transport's, and the socket side is not charged for it either.
        sample.payload_mut()[0] = i as u8;
        let stamp = monotonic_ns();
        *sample.user_header_mut() = stamp;
        sample.send().map_err(|e| format!("{e:?}"))?;
        bell.notify().map_err(|e| format!("{e:?}"))?;
        send.record_ns(monotonic_ns().saturating_sub(stamp));
        wait(&ack, "the bench peer stopped acknowledging")?;
    }
    Ok((collect(child)?, send.quantiles()))
}

/// Sleeps until the other side notifies, or fails after [`WAIT`]. A wake-up that brings no
/// event is not the deadline: iceoryx2 signals an event twice, by its id and by a datagram
/// that wakes the listener, and when a listener already awake has taken the id, the datagram
/// that follows wakes the next wait with nothing to report. Read as "timed out", that made
/// one small-payload run in about twenty stop at once with "stopped sending within 5s"
/// (under strace, whose stops widen the gap, every run: tests/graph_run.rs). The engine's
/// waits look again and keep their deadline in the same way.
fn wait(listener: &iceoryx2::port::listener::Listener<Svc>, what: &str) -> Result<(), String> {
    let deadline = std::time::Instant::now() + WAIT;
    loop {
        let left = deadline.saturating_duration_since(std::time::Instant::now());
        if left.is_zero() {
            return Err(format!("{what} within {WAIT:?}"));
        }
        if listener.timed_wait(|_| {}, left).map_err(|e| format!("{e:?}"))? > 0 {
            return Ok(());
        }
    }
}

fn socket_side(args: &TransportArgs, prefix: &str, socket: &std::path::Path) -> Result<PeerFigures, String> {
    let _ = std::fs::remove_file(socket);
    let listener = UnixListener::bind(socket).map_err(|e| format!("{}: {e}", socket.display()))?;
    let child = spawn_peer(Transport::Unix, args, prefix, socket)?;
    let (mut stream, _) = listener.accept().map_err(|e| e.to_string())?;
    stream.set_read_timeout(Some(WAIT)).map_err(|e| e.to_string())?;
    let mut frame = vec![0u8; args.payload_bytes];
    let mut byte = [0u8; 1];
    for i in 0..args.messages {
        frame[8] = i as u8;
        frame[..8].copy_from_slice(&monotonic_ns().to_le_bytes());
        stream.write_all(&frame).map_err(|e| e.to_string())?;
        stream.read_exact(&mut byte).map_err(|e| format!("the bench peer stopped acknowledging: {e}"))?;
    }
    collect(child)
}

pub fn peer_main(args: PeerArgs) -> Result<(), Failure> {
    let q = match args.transport {
        Transport::Iceoryx2 => iceoryx_peer(&args),
        Transport::Unix => socket_peer(&args),
    }
    .map_err(Failure::Run)?;
    println!("{}", serde_json::to_string(&q).unwrap_or_default());
    Ok(())
}

fn iceoryx_peer(args: &PeerArgs) -> Result<PeerFigures, String> {
    let b = Bench::new(&args.prefix, "bench-receiver")?;
    let subscriber = b.channel()?.subscriber_builder().create().map_err(|e| format!("{e:?}"))?;
    let bell = b.event("bench/bell")?.listener_builder().create().map_err(|e| format!("{e:?}"))?;
    let ack = b.event("bench/ack")?.notifier_builder().create().map_err(|e| format!("{e:?}"))?;
    ack.notify().map_err(|e| format!("{e:?}"))?;
    let (mut lat, mut woken, mut receive) = (Latency::new(), Latency::new(), Latency::new());
    let mut checksum = 0u64;
    let mut got = 0;
    while got < args.messages {
        wait(&bell, "the bench sender stopped sending")?;
        let awake = monotonic_ns();
        while let Some(sample) = subscriber.receive().map_err(|e| format!("{e:?}"))? {
            // Read in place: first and last byte, where a consumer would start and end.
            checksum += sample.payload()[0] as u64 + *sample.payload().last().unwrap_or(&0) as u64;
            let (t, stamp) = (monotonic_ns(), *sample.user_header());
            lat.record_ns(t.saturating_sub(stamp));
            // A sample sent while the receiver was still awake (after its ack, before it
            // looked again) needed no wake-up: its wait ends when it was stamped.
            let since = awake.max(stamp);
            woken.record_ns(since - stamp);
            receive.record_ns(t.saturating_sub(since));
            got += 1;
            drop(sample);
            ack.notify().map_err(|e| format!("{e:?}"))?;
        }
    }
    std::hint::black_box(checksum);
    Ok(PeerFigures { latency: lat.quantiles(), woken: Some(woken.quantiles()), receive: Some(receive.quantiles()) })
}

fn socket_peer(args: &PeerArgs) -> Result<PeerFigures, String> {
    let mut stream = UnixStream::connect(&args.socket).map_err(|e| format!("{}: {e}", args.socket.display()))?;
    stream.set_read_timeout(Some(WAIT)).map_err(|e| e.to_string())?;
    let mut frame = vec![0u8; args.payload_bytes];
    let mut lat = Latency::new();
    for _ in 0..args.messages {
        stream.read_exact(&mut frame).map_err(|e| e.to_string())?;
        let t = monotonic_ns();
        let sent = u64::from_le_bytes(frame[..8].try_into().expect("8 bytes"));
        lat.record_ns(t.saturating_sub(sent));
        stream.write_all(&[1]).map_err(|e| e.to_string())?;
    }
    Ok(PeerFigures { latency: lat.quantiles(), woken: None, receive: None })
}
