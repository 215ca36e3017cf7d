//! `posewatch telemetry decode`: the pose messages of a MAVLink telemetry log as CSV, and a
//! summary of everything in it, damage included.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::PathBuf;

use mavlink::ardupilotmega::MavMessage;
use mavlink::Message;
use posewatch_engine::stage::params::Choices;
use posewatch_stages::kinds::telemetry::PacketSource;
use posewatch_stages::telemetry::signing::Policy;
use posewatch_stages::telemetry::tlog;

use crate::choice;
use crate::failure::Failure;
use crate::run::{from_all, table, InlineGraph};

#[derive(clap::Subcommand)]
pub enum Command {
    /// One CSV row per ATTITUDE, ATTITUDE_QUATERNION, LOCAL_POSITION_NED or GLOBAL_POSITION_INT of a tlog (ATT, AHR2, POS, GPS of a DataFlash log; vehicle_attitude, vehicle_local_position, vehicle_global_position of a PX4 ULog), and per claim of the drone's own uncertainty (ODOMETRY, LOCAL_POSITION_NED_COV, GPS_RAW_INT; a ULog's eph and epv, vehicle_odometry).
    Decode(DecodeArgs),
    /// Record a live link (or replay a tlog) into a standard tlog.
    Record(RecordArgs),
}

#[derive(clap::Args)]
pub struct DecodeArgs {
    /// A telemetry log (.tlog), an ArduPilot DataFlash log (.bin) or a PX4 ULog (.ulg).
    pub file: PathBuf,
    #[arg(long)]
    pub out: PathBuf,
}

/// The decoded CSV's columns: a pose part's, then the σ a claim of the drone's own
/// uncertainty gives (empty where it claims nothing).
pub const DECODE_HEADER: &str = "t_log_us,message,time_boot_ms,roll_rad,pitch_rad,yaw_rad,x_m,y_m,z_m,lat_deg,lon_deg,alt_m,claimed_n_m,claimed_e_m,claimed_d_m,claimed_roll_rad,claimed_pitch_rad,claimed_yaw_rad";

/// A row's claim columns: the σ, empty where nothing is claimed (and for a row that claims nothing).
fn claims(sigma: Option<[f64; 6]>) -> String {
    let cell = |v: f64| if v.is_finite() { v.to_string() } else { String::new() };
    sigma.map_or_else(|| ",,,,,".into(), |s| s.map(cell).join(","))
}

pub fn main(cmd: Command) -> Result<(), Failure> {
    let a = match cmd {
        Command::Decode(a) => a,
        Command::Record(a) => return record(a),
    };
    let name = a.file.display();
    let data = std::fs::read(&a.file).map_err(|e| Failure::Input(format!("{name}: {e}")))?;
    if posewatch_stages::telemetry::dataflash::looks_like(&data) {
        return decode_dataflash(&a, &data);
    }
    if posewatch_stages::telemetry::ulog::looks_like(&data) {
        return decode_ulog(&a, &data);
    }
    let out = File::create(&a.out).map_err(|e| Failure::Input(format!("{}: {e}", a.out.display())))?;
    let mut csv = BufWriter::new(out);
    let io = |e: std::io::Error| Failure::Run(format!("{}: {e}", a.out.display()));
    writeln!(csv, "{DECODE_HEADER}").map_err(io)?;
    let mut counts: BTreeMap<&'static str, u64> = BTreeMap::new();
    let mut undecodable = 0u64;
    let mut failed: Option<std::io::Error> = None;
    let damage = tlog::read(&data, |t_us, packet| {
        let Some(msg) = packet.decode() else {
            undecodable += 1;
            return;
        };
        *counts.entry(msg.message_name()).or_default() += 1;
        if failed.is_none() {
            if let Err(e) = row(&mut csv, t_us, &msg) {
                failed = Some(e);
            }
        }
    });
    if let Some(e) = failed {
        return Err(io(e));
    }
    csv.flush().map_err(io)?;
    let packets: u64 = counts.values().sum();
    if packets == 0 {
        return Err(Failure::Input(format!(
            "{name}: no MAVLink packet in {} bytes: not a telemetry log (.tlog)",
            data.len()
        )));
    }
    println!("{name}: {packets} packets, {} bad bytes, {} CRC errors, {} bytes cut off at the end, {undecodable} undecodable", damage.bad_bytes, damage.crc_errors, damage.truncated_bytes);
    for (message, n) in &counts {
        println!("  {message:<28} {n}");
    }
    Ok(())
}

/// A DataFlash log: rows for ATT, AHR2 (attitude, degrees in the log, radians here), POS and
/// GPS (position); `t_log_us` stays empty, for the log has no host time.
fn decode_dataflash(a: &DecodeArgs, data: &[u8]) -> Result<(), Failure> {
    let out = File::create(&a.out).map_err(|e| Failure::Input(format!("{}: {e}", a.out.display())))?;
    let mut csv = BufWriter::new(out);
    let io = |e: std::io::Error| Failure::Run(format!("{}: {e}", a.out.display()));
    writeln!(csv, "{DECODE_HEADER}").map_err(io)?;
    let mut counts: BTreeMap<String, u64> = BTreeMap::new();
    let mut failed = None;
    let damage = posewatch_stages::telemetry::dataflash::read(data, |r| {
        *counts.entry(r.format.name.clone()).or_default() += 1;
        let name = r.format.name.as_str();
        if !matches!(name, "ATT" | "AHR2" | "POS" | "GPS") {
            return;
        }
        let num = |c: &str| r.get(c).map(|v| v.to_string()).unwrap_or_default();
        let rad = |c: &str| r.get(c).map(|v| v.to_radians().to_string()).unwrap_or_default();
        let boot_ms = r
            .get("TimeMS")
            .or_else(|| r.get("TimeUS").map(|us| (us / 1000.0).floor()))
            .map(|v| (v as u64).to_string())
            .unwrap_or_default();
        let (att, pos) = (matches!(name, "ATT" | "AHR2"), matches!(name, "AHR2" | "POS" | "GPS"));
        let att = if att { format!("{},{},{}", rad("Roll"), rad("Pitch"), rad("Yaw")) } else { ",,".into() };
        let pos = if pos { format!("{},{},{}", num("Lat"), num("Lng"), num("Alt")) } else { ",,".into() };
        if let Err(e) = writeln!(csv, ",{name},{boot_ms},{att},,,,{pos},{}", claims(None)) {
            failed.get_or_insert(e);
        }
    });
    if let Some(e) = failed {
        return Err(io(e));
    }
    csv.flush().map_err(io)?;
    let records: u64 = counts.values().sum();
    println!("{}: DataFlash log, {records} records, {} bad bytes", a.file.display(), damage.bad_bytes);
    for (name, n) in &counts {
        println!("  {name:<28} {n}");
    }
    Ok(())
}

/// A PX4 ULog: a row per sample of instance 0 of vehicle_attitude (roll, pitch, yaw of its
/// quaternion), vehicle_local_position (x, y, z) and vehicle_global_position (lat, lon, alt);
/// `t_log_us` is the sample's timestamp, µs since boot, and `time_boot_ms` that / 1000.
fn decode_ulog(a: &DecodeArgs, data: &[u8]) -> Result<(), Failure> {
    use posewatch_stages::telemetry::quad_pose::PosePart;
    use posewatch_stages::telemetry::ulog;
    let out = File::create(&a.out).map_err(|e| Failure::Input(format!("{}: {e}", a.out.display())))?;
    let mut csv = BufWriter::new(out);
    let io = |e: std::io::Error| Failure::Run(format!("{}: {e}", a.out.display()));
    writeln!(csv, "{DECODE_HEADER}").map_err(io)?;
    let mut counts: BTreeMap<(String, u8), u64> = BTreeMap::new();
    let mut failed = None;
    let damage = ulog::read(data, |s| {
        *counts.entry((s.topic.name.clone(), s.multi_id)).or_default() += 1;
        let claim = match ulog::claim_part(s) {
            Some(PosePart::Claim(c)) => Some(c),
            _ => None,
        };
        let t = s.timestamp_us();
        let (att, pos, fix) = match ulog::pose_part(s) {
            Some(PosePart::Attitude(r)) => (format!("{},{},{}", r[0], r[1], r[2]), ",,".into(), ",,".into()),
            // Written as the f32 they are (the log's type), so that they read back exactly.
            Some(PosePart::Local(n)) => {
                (",,".into(), format!("{},{},{}", n[0] as f32, n[1] as f32, n[2] as f32), ",,".into())
            }
            Some(PosePart::Fix(f)) => (",,".into(), ",,".into(), format!("{},{},{}", f[0], f[1], f[2] as f32)),
            _ if claim.is_some() => (",,".into(), ",,".into(), ",,".into()),
            _ => return,
        };
        if let Err(e) = writeln!(csv, "{t},{},{},{att},{pos},{fix},{}", s.topic.name, t / 1000, claims(claim)) {
            failed.get_or_insert(e);
        }
    })
    .map_err(|e| Failure::Input(format!("{}: {e}", a.file.display())))?;
    if let Some(e) = failed {
        return Err(io(e));
    }
    csv.flush().map_err(io)?;
    let samples: u64 = counts.values().sum();
    println!(
        "{}: PX4 ULog, {samples} samples, {} bad bytes, {} bad samples, {} bytes cut off at the end",
        a.file.display(),
        damage.bad_bytes,
        damage.bad_samples,
        damage.truncated_bytes
    );
    for ((name, multi), n) in &counts {
        let name = if *multi == 0 { name.clone() } else { format!("{name}/{multi}") };
        println!("  {name:<40} {n}");
    }
    Ok(())
}

/// The CSV row of a pose message; other messages write nothing.
fn row(w: &mut impl Write, t_us: u64, msg: &MavMessage) -> std::io::Result<()> {
    match msg {
        MavMessage::ATTITUDE(m) => {
            writeln!(w, "{t_us},ATTITUDE,{},{},{},{},,,,,,,{}", m.time_boot_ms, m.roll, m.pitch, m.yaw, claims(None))
        }
        MavMessage::ATTITUDE_QUATERNION(m) => {
            // PX4 sends its attitude so: roll, pitch and yaw as the pose stream takes them.
            let q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                m.q1 as f64,
                m.q2 as f64,
                m.q3 as f64,
                m.q4 as f64,
            ));
            let r = posewatch_stages::maths::geometry::euler_from_matrix(q.to_rotation_matrix().matrix());
            writeln!(
                w,
                "{t_us},ATTITUDE_QUATERNION,{},{},{},{},,,,,,,{}",
                m.time_boot_ms,
                r[0],
                r[1],
                r[2],
                claims(None)
            )
        }
        MavMessage::LOCAL_POSITION_NED(m) => {
            writeln!(w, "{t_us},LOCAL_POSITION_NED,{},,,,{},{},{},,,,{}", m.time_boot_ms, m.x, m.y, m.z, claims(None))
        }
        MavMessage::GLOBAL_POSITION_INT(m) => {
            writeln!(
                w,
                "{t_us},GLOBAL_POSITION_INT,{},,,,,,,{},{},{},{}",
                m.time_boot_ms,
                m.lat as f64 * 1e-7,
                m.lon as f64 * 1e-7,
                m.alt as f64 * 1e-3,
                claims(None)
            )
        }
        _ => match posewatch_stages::telemetry::quad_pose::claim_of(msg) {
            Some(c) => {
                writeln!(w, "{t_us},{},{},,,,,,,,,,{}", msg.message_name(), c.time_boot_ms, claims(Some(c.sigma)))
            }
            None => Ok(()),
        },
    }
}

#[derive(clap::Args)]
pub struct RecordArgs {
    /// serial:PATH:BAUD, udp:HOST:PORT or udpin:HOST:PORT (listen), udpout:HOST:PORT (send to), tcp:HOST:PORT (connect), tcpin:HOST:PORT (listen) or tlog:PATH.
    #[arg(long, value_parser = choice::text::<PacketSource>)]
    pub source: PacketSource,
    /// Seconds to record (0: until the source ends or Ctrl-C).
    #[arg(long, default_value_t = 0.0)]
    pub duration: f64,
    /// The telemetry log to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Ask the vehicle for its attitude and position streams, as a ground station does (for
    /// an ArduPilot whose stream rates are 0).
    #[arg(long)]
    pub request_streams: bool,
    /// MAVLink 2 signing: off, accepted (unsigned too) or required.
    #[arg(long, default_value = "off", value_parser = choice::of::<Policy>())]
    pub signing: Policy,
    /// The signing key: a file of 64 hex digits.
    #[arg(long)]
    pub signing_key: Option<PathBuf>,
}

/// `posewatch telemetry record`: the telemetry → tlog stages as a one-shot command, the same
/// code a graph runs.
pub fn record(a: RecordArgs) -> Result<(), Failure> {
    let stem = a.out.file_stem().map(|s| s.to_string_lossy().to_string()).unwrap_or_else(|| "telemetry".into());
    let out_dir =
        a.out.parent().filter(|p| !p.as_os_str().is_empty()).map(PathBuf::from).unwrap_or_else(|| PathBuf::from("."));
    if a.out.extension().is_none_or(|e| e != "tlog") {
        return Err(Failure::Input(format!("{}: expected a .tlog file name", a.out.display())));
    }
    let key = a.signing_key.as_deref().map(crate::run::absolute).unwrap_or_default();
    let telemetry = table! {
        "source" => String::from(a.source.clone()),
        "duration_s" => a.duration,
        "pacing" => "fast",
        "request_streams" => a.request_streams,
        "signing" => a.signing.word(),
        "signing_key" => key,
    };
    let summary = InlineGraph::new("posewatch-telemetry-record")
        .stage("telemetry", "telemetry", telemetry)
        .stage(
            "tlog",
            "tlog",
            table! { "inputs" => table! { "packets" => from_all("telemetry.packets") }, "name" => stem },
        )
        .run(out_dir, true)?;
    let get = |name: &str| crate::run::total(&summary, name);
    println!(
        "{}: {} packets recorded ({} bad bytes, {} CRC errors, {} reopenings of the link)",
        a.out.display(),
        get("records"),
        get("bad_bytes"),
        get("crc_errors"),
        get("reopened")
    );
    if a.signing != Policy::Off {
        let dropped = posewatch_stages::telemetry::signing::Dropped::ALL.map(|d| get(d.counter()));
        println!(
            "  signing {}: dropped {}",
            a.signing.word(),
            posewatch_stages::telemetry::signing::Dropped::tally(dropped)
        );
    }
    Ok(())
}
