//! `posewatch telemetry decode` against pymavlink on real Pixhawk logs and on a log that
//! pymavlink wrote and we damaged, and on input that is no log.

mod common;

use std::path::{Path, PathBuf};

use common::*;

fn data(name: &str) -> std::path::PathBuf {
    shared_data(&format!("telemetry/{name}"))
}

fn peer(script: &str, args: &[&str]) -> Vec<u8> {
    let out = std::process::Command::new("python3")
        .arg(repo(&format!("tests/peers/{script}")))
        .args(args)
        .output()
        .expect("python3 runs");
    assert!(out.status.success(), "{script}: {}", text(&out.stderr));
    out.stdout
}

fn decode(log: &std::path::Path, out: &std::path::Path) -> std::process::Output {
    run(&["telemetry", "decode", log.to_str().unwrap(), "--out", out.to_str().unwrap()])
}

/// Rows are equal if time, message and time_boot_ms are, the f32 fields are the same f32
/// (pymavlink widens them to doubles), and the degree and metre fields (computed in f64 from
/// integers, the same way) agree to 1e-12, as do the claimed σ (square roots in f64 of f32
/// variances, or of integer millimetres, both roads the same operations).
fn assert_same_rows(ours: &[Vec<String>], theirs: &[Vec<String>], what: &str) {
    compare_rows(ours, theirs, what, 9);
}

/// As [`assert_same_rows`], with columns from `first_f64` on compared as f64. The angles of
/// an ATTITUDE_QUATERNION, computed in f64 from its f32 quaternion by two roads, agree to
/// 1e-9 rad.
fn compare_rows(ours: &[Vec<String>], theirs: &[Vec<String>], what: &str, first_f64: usize) {
    assert_eq!(ours.len(), theirs.len(), "{what}: rows");
    for (k, (a, b)) in ours.iter().zip(theirs).enumerate() {
        assert_eq!(a[..3], b[..3], "{what} row {k}");
        assert_eq!((a.len(), b.len()), (18, 18), "{what} row {k}: columns");
        for c in 3..18 {
            let (x, y) = (&a[c], &b[c]);
            assert_eq!(x.is_empty(), y.is_empty(), "{what} row {k} column {c}");
            if x.is_empty() {
                continue;
            }
            let (x, y): (f64, f64) = (x.parse().unwrap(), y.parse().unwrap());
            if a[1] == "ATTITUDE_QUATERNION" && c < 6 {
                assert!((x - y).abs() <= 1e-9, "{what} row {k} column {c}: {x} vs {y}");
            } else if c < first_f64 {
                assert_eq!(x as f32, y as f32, "{what} row {k} column {c}");
            } else {
                assert!((x - y).abs() <= 1e-12 * y.abs().max(1.0), "{what} row {k} column {c}: {x} vs {y}");
            }
        }
    }
}

#[test]
fn real_pixhawk_logs_decode_as_pymavlink_reads_them() {
    let dir = tempfile::tempdir().unwrap();
    for name in ["ardusub_small.tlog", "ardusub_corrupt_2023-04-18.tlog"] {
        let log = data(name);
        let ours = dir.path().join("ours.csv");
        let out = decode(&log, &ours);
        assert!(out.status.success(), "{name}: {}", text(&out.stderr));
        let theirs = dir.path().join("theirs.csv");
        std::fs::write(&theirs, peer("pymavlink_decode.py", &[log.to_str().unwrap()])).unwrap();
        let (header, a) = csv(&ours);
        let (_, b) = csv(&theirs);
        assert_eq!(
            header.join(","),
            "t_log_us,message,time_boot_ms,roll_rad,pitch_rad,yaw_rad,x_m,y_m,z_m,lat_deg,lon_deg,alt_m,claimed_n_m,claimed_e_m,claimed_d_m,claimed_roll_rad,claimed_pitch_rad,claimed_yaw_rad"
        );
        assert!(a.len() > 6000, "{name}: {} rows", a.len());
        assert_same_rows(&a, &b, name);
        let summary = text(&out.stdout);
        assert!(
            summary.contains("ATTITUDE") && summary.contains("bad bytes") && summary.contains("CRC errors"),
            "{summary}"
        );
    }
}

/// A drone that claims its uncertainty (the simulated one's ODOMETRY, claiming half its noise
/// σ): the claim rows decode as pymavlink reads them, the square roots of the covariance's
/// diagonal, and say what was claimed (by hand: 0.5 × 0.15 m, 0.5 × 3.27°, …, f32-rounded).
#[test]
fn a_drone_s_claims_decode_as_pymavlink_reads_them() {
    let dir = tempfile::tempdir().unwrap();
    let camera = repo("configs/camera_640x480.yml");
    let out = run(&[
        "synth",
        "--camera",
        camera.to_str().unwrap(),
        "--trajectory",
        "flight",
        "--seconds",
        "2",
        "--drone-claims",
        "0.5",
        "--format",
        "none",
        "--out",
        dir.path().to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let log = dir.path().join("flight.tlog");
    let (ours, theirs) = (dir.path().join("ours.csv"), dir.path().join("theirs.csv"));
    assert!(decode(&log, &ours).status.success());
    std::fs::write(&theirs, peer("pymavlink_decode.py", &[log.to_str().unwrap()])).unwrap();
    let ((_, a), (_, b)) = (csv(&ours), csv(&theirs));
    assert_same_rows(&a, &b, "claims");
    let claims = rows_of(&a, "ODOMETRY");
    assert!(claims.len() >= 100, "{} claims", claims.len());
    let want = [0.075, 0.075, 0.075, 1.635f64.to_radians(), 0.95f64.to_radians(), 1f64.to_radians()];
    for (k, w) in want.iter().enumerate() {
        let got: f64 = claims[0][12 + k].parse().unwrap();
        assert!((got / w - 1.0).abs() < 1e-6, "claimed {k}: {got} against {w}");
    }
}

/// pymavlink writes 400 ATTITUDE packets as a tlog with garbage between records, every 7th
/// CRC broken and the last packet cut in half, and says which packets are intact: we must
/// return exactly those. (pymavlink itself, reading the same file back, finds 4 of 342.)
#[test]
fn a_damaged_log_decodes_to_exactly_its_valid_packets() {
    let dir = tempfile::tempdir().unwrap();
    for seed in ["1", "2"] {
        let log = dir.path().join(format!("damaged{seed}.tlog"));
        let expected = dir.path().join("expected.csv");
        std::fs::write(&expected, peer("pymavlink_write_damaged.py", &[log.to_str().unwrap(), seed])).unwrap();
        let ours = dir.path().join("ours.csv");
        let out = decode(&log, &ours);
        assert!(out.status.success(), "{}", text(&out.stderr));
        let (_, a) = csv(&ours);
        let (_, b) = csv(&expected);
        assert!(b.len() > 300, "seed {seed}: {} intact packets", b.len());
        assert_same_rows(&a, &b, &format!("seed {seed}"));
        let summary = text(&out.stdout);
        assert!(!summary.contains(" 0 CRC errors") && !summary.contains(" 0 bytes cut off"), "{summary}");
    }
}

/// The onboard log of a real ArduCopter quad: ATT, AHR2, POS and GPS records as pymavlink's
/// DFReader reads them, every value (degrees turned into radians the same way) to 1e-12.
#[test]
fn a_real_dataflash_log_decodes_as_pymavlink_reads_it() {
    let dir = tempfile::tempdir().unwrap();
    let log = data("arducopter_log171.bin");
    let ours = dir.path().join("ours.csv");
    let out = decode(&log, &ours);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let theirs = dir.path().join("theirs.csv");
    std::fs::write(&theirs, peer("pymavlink_decode.py", &[log.to_str().unwrap()])).unwrap();
    let (_, a) = csv(&ours);
    let (_, b) = csv(&theirs);
    assert!(a.iter().filter(|r| r[1] == "ATT").count() == 2383 && a.iter().any(|r| r[1] == "GPS"), "{} rows", a.len());
    compare_rows(&a, &b, "arducopter_log171.bin", 3);
    assert!(text(&out.stdout).contains("DataFlash log, 91458 records, 0 bad bytes"), "{}", text(&out.stdout));
}

#[test]
fn input_that_is_no_log_gets_a_clear_error_and_exit_2() {
    let dir = tempfile::tempdir().unwrap();
    let text_file = dir.path().join("notes.tlog");
    std::fs::write(&text_file, "this is not a telemetry log\n".repeat(50)).unwrap();
    let out = decode(&text_file, &dir.path().join("o.csv"));
    assert_eq!(out.status.code(), Some(2));
    assert!(
        text(&out.stderr)
            .contains(&format!("{}: no MAVLink packet in 1400 bytes: not a telemetry log", text_file.display())),
        "{}",
        text(&out.stderr)
    );
    let missing = dir.path().join("missing.tlog");
    let out = decode(&missing, &dir.path().join("o.csv"));
    assert_eq!(out.status.code(), Some(2));
    assert!(text(&out.stderr).contains(&format!("{}: No such file", missing.display())), "{}", text(&out.stderr));
}

/// A graph file in `dir` replaying `log` flat out: telemetry → tlog and → quad-record, every
/// message kept.
fn replay_graph(dir: &Path, log: &Path) -> PathBuf {
    let graph = dir.join("replay.toml");
    std::fs::write(
        &graph,
        format!(
            "[stages.telemetry]\nkind = \"telemetry\"\nsource = \"tlog:{}\"\npacing = \"fast\"\n\n[stages.tlog]\nkind = \"tlog\"\ninputs.packets = {{ from = \"telemetry.packets\", queue = \"all\" }}\n\n[stages.quad]\nkind = \"quad-record\"\ninputs.quad = {{ from = \"telemetry.quad\", queue = \"all\" }}\n",
            log.display()
        ),
    )
    .unwrap();
    graph
}

/// A real log replayed through a graph of processes: telemetry → tlog and → quad-record.
/// The tlog written must read in pymavlink exactly as the original does; the merged pose
/// stream must carry every ATTITUDE's angles and every LOCAL_POSITION_NED's position, in
/// order, with the right part marked fresh.
#[test]
fn a_replayed_log_is_recorded_losslessly_and_merged_into_the_pose_stream() {
    let dir = tempfile::tempdir().unwrap();
    let log = data("ardusub_small.tlog");
    let graph = replay_graph(dir.path(), &log);
    let out_dir = dir.path().join("out");
    let out = run(&["run", graph.to_str().unwrap(), "--out", out_dir.to_str().unwrap(), "-q"]);
    assert!(out.status.success(), "{}", text(&out.stderr));

    let recorded = out_dir.join("telemetry.tlog");
    let (a, b) = (dir.path().join("a.csv"), dir.path().join("b.csv"));
    std::fs::write(&a, peer("pymavlink_decode.py", &[recorded.to_str().unwrap()])).unwrap();
    std::fs::write(&b, peer("pymavlink_decode.py", &[log.to_str().unwrap()])).unwrap();
    let (_, theirs_recorded) = csv(&a);
    let (_, theirs_original) = csv(&b);
    assert_same_rows(&theirs_recorded, &theirs_original, "pymavlink on the recorded tlog");

    let (header, quad) = csv(&out_dir.join("quad.csv"));
    assert_eq!(header.join(","), posewatch_stages::kinds::quad_record::QUAD_CSV_HEADER);
    let attitude: Vec<&Vec<String>> = theirs_original.iter().filter(|r| r[1] == "ATTITUDE").collect();
    let fresh_att: Vec<&Vec<String>> = quad.iter().filter(|r| r[2] == "1").collect();
    assert_eq!(fresh_att.len(), attitude.len());
    for (q, m) in fresh_att.iter().zip(&attitude) {
        assert_eq!((q[0].as_str(), q[1].as_str()), (m[0].as_str(), m[2].as_str()));
        for k in 0..3 {
            assert_eq!(q[3 + k].parse::<f64>().unwrap() as f32, m[3 + k].parse::<f64>().unwrap() as f32);
        }
    }
    let local: Vec<&Vec<String>> = theirs_original.iter().filter(|r| r[1] == "LOCAL_POSITION_NED").collect();
    let fresh_pos: Vec<&Vec<String>> = quad.iter().filter(|r| r[2] == "2" && r[11] == "0").collect();
    assert_eq!(fresh_pos.len(), local.len());
    for (q, m) in fresh_pos.iter().zip(&local) {
        for k in 0..3 {
            assert_eq!(q[6 + k].parse::<f64>().unwrap() as f32, m[6 + k].parse::<f64>().unwrap() as f32);
        }
    }
}

/// The same graph of processes under strace, whose stops at every system call open the
/// races between a producer's send, its doorbell and a consumer's wait. Every message still
/// arrives, in order, and nothing waits out a deadline: the tlog written is the one a run
/// without strace writes, byte for byte, and so is the pose stream. Before stages drained
/// their doorbell before sleeping on it (`ipc::Bell::drain`), 3 runs of 3 here had a consumer
/// asleep with its input waiting until the watchdog killed it.
#[test]
fn a_graph_under_strace_loses_no_message_and_does_not_stall() {
    let dir = tempfile::tempdir().unwrap();
    let graph = replay_graph(dir.path(), &data("ardusub_small.tlog"));
    let (plain, traced) = (dir.path().join("plain"), dir.path().join("traced"));
    let out = run(&["run", graph.to_str().unwrap(), "--out", plain.to_str().unwrap(), "-q"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let errors = dir.path().join("stderr.txt");
    let mut child = std::process::Command::new("strace")
        .args(["-f", "-qq", "-o", "/dev/null", env!("CARGO_BIN_EXE_posewatch")])
        .args(["run", graph.to_str().unwrap(), "--out", traced.to_str().unwrap(), "-q"])
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::null())
        .stderr(std::fs::File::create(&errors).unwrap())
        .spawn()
        .expect("strace (tools/setup --dev installs it)");
    // A wake-up lost on a doorbell sleeps until the watchdog kills the stage (it waits with
    // no deadline of its own); one lost on a full queue's return bell would give the message
    // up after 2 s, and the files would differ.
    let status = wait_with_deadline(&mut child, std::time::Duration::from_secs(300));
    let said = std::fs::read_to_string(&errors).unwrap_or_default();
    assert!(status.is_some_and(|s| s.success()), "{status:?}: {said}");
    for file in ["telemetry.tlog", "quad.csv"] {
        let (a, b) = (std::fs::read(plain.join(file)).unwrap(), std::fs::read(traced.join(file)).unwrap());
        assert!(a == b, "{file}: {} bytes without strace, {} with", a.len(), b.len());
    }
}

/// Runs the simulated quadcopter through a graph of processes into quad-record, and returns
/// (truth by time_boot_ms, quad rows).
fn simulate(extra: &str, seconds: f64) -> (std::collections::HashMap<String, Vec<f64>>, Vec<Vec<String>>) {
    let dir = tempfile::tempdir().unwrap();
    let graph = dir.path().join("sim.toml");
    std::fs::write(&graph, format!("[stages.telemetry]\nkind = \"telemetry\"\nsource = \"sim\"\npacing = \"fast\"\nduration_s = {seconds:?}\n{extra}\n\n[stages.quad]\nkind = \"quad-record\"\ninputs.quad = {{ from = \"telemetry.quad\", queue = \"all\" }}\n")).unwrap();
    let out_dir = dir.path().join("out");
    let out = run(&["run", graph.to_str().unwrap(), "--out", out_dir.to_str().unwrap(), "-q"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let (header, truth) = csv(&out_dir.join("sim_truth.csv"));
    assert_eq!(header.join(","), "t_s,time_boot_ms,north_m,east_m,down_m,roll_deg,pitch_deg,yaw_deg");
    let truth =
        truth.into_iter().map(|r| (r[1].clone(), r[2..].iter().map(|v| v.parse().unwrap()).collect())).collect();
    (truth, csv(&out_dir.join("quad.csv")).1)
}

/// The simulator's estimate carries the error it was given: over 60 s (12 000 attitude and
/// 3 000 position samples) the realised mean is the bias within 4 standard errors, and the
/// realised σ the configured one within 5 % (its standard error is 0.6–1.3 %). It streams
/// ATTITUDE at 200 Hz and LOCAL_POSITION_NED at 50 Hz.
#[test]
fn the_simulated_quadcopter_carries_the_configured_error_at_pixhawk_rates() {
    let (truth, quad) = simulate("sim_bias_m = \"0.1,-0.05,0.02\"\nsim_noise_m = \"0.15,0.15,0.15\"\nsim_bias_deg = \"1,0,-2\"\nsim_noise_deg = \"3.27,1.9,2.0\"", 60.0);
    let (att, pos): (Vec<&Vec<String>>, Vec<&Vec<String>>) = quad.iter().partition(|r| r[2] == "1");
    assert_eq!((att.len(), pos.len()), (12000, 3000));
    let check = |rows: &[&Vec<String>],
                 cols: [usize; 3],
                 truth_cols: [usize; 3],
                 scale: f64,
                 bias: [f64; 3],
                 sigma: [f64; 3]| {
        for k in 0..3 {
            let e: Vec<f64> = rows
                .iter()
                .map(|r| r[cols[k]].parse::<f64>().unwrap() * scale - truth[&r[1]][truth_cols[k]])
                .map(|d| if scale != 1.0 { (d + 180.0).rem_euclid(360.0) - 180.0 } else { d })
                .collect();
            let n = e.len() as f64;
            let mean = e.iter().sum::<f64>() / n;
            let sd = (e.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
            assert!((mean - bias[k]).abs() < 4.0 * sigma[k] / n.sqrt(), "axis {k}: mean {mean} for bias {}", bias[k]);
            assert!((sd / sigma[k] - 1.0).abs() < 0.05, "axis {k}: σ {sd} for {}", sigma[k]);
        }
    };
    check(&att, [3, 4, 5], [3, 4, 5], 180.0 / std::f64::consts::PI, [1.0, 0.0, -2.0], [3.27, 1.9, 2.0]);
    check(&pos, [6, 7, 8], [0, 1, 2], 1.0, [0.1, -0.05, 0.02], [0.15, 0.15, 0.15]);
}

/// With no noise and a 0.2 s delay, the position the drone reports at t is the truth at
/// t − 0.2 s, to f32 precision.
#[test]
fn the_simulated_position_lags_by_the_configured_delay() {
    let (truth, quad) = simulate("sim_noise_m = \"0,0,0\"\nsim_noise_deg = \"0,0,0\"\nsim_delay_s = 0.2", 5.0);
    let pos: Vec<&Vec<String>> = quad.iter().filter(|r| r[2] == "2").collect();
    let mut checked = 0;
    for r in pos {
        let t: u64 = r[1].parse().unwrap();
        let Some(past) = t.checked_sub(200).and_then(|p| truth.get(&p.to_string())) else { continue };
        for k in 0..3 {
            let got: f64 = r[6 + k].parse().unwrap();
            assert!(
                (got - past[k]).abs() < 1e-6,
                "at {t} ms axis {k}: {got} against the truth {} at {} ms",
                past[k],
                t - 200
            );
        }
        checked += 1;
    }
    assert!(checked > 200, "{checked} samples");
}

/// The pose stream a `telemetry` stage with `source` makes, as quad-record writes it.
fn quad_stream(dir: &std::path::Path, source: &str) -> Vec<Vec<String>> {
    let graph = dir.join("quad.toml");
    std::fs::write(&graph, format!("[stages.telemetry]\nkind = \"telemetry\"\nsource = \"{source}\"\npacing = \"fast\"\n\n[stages.quad]\nkind = \"quad-record\"\ninputs.quad = {{ from = \"telemetry.quad\", queue = \"all\" }}\n")).unwrap();
    let out_dir = dir.join("out");
    let out = run(&["run", graph.to_str().unwrap(), "--out", out_dir.to_str().unwrap(), "-q"]);
    assert!(out.status.success(), "{source}: {}", text(&out.stderr));
    csv(&out_dir.join("quad.csv")).1
}

/// A DataFlash log as a source of the pose stream: every ATT record becomes an attitude
/// sample with the angles `telemetry decode` reads (in radians, the same f64), and GPS with a
/// 3D fix becomes north-east-down around the first fix, in the vehicle's boot milliseconds.
#[test]
fn a_dataflash_log_feeds_the_pose_stream() {
    let dir = tempfile::tempdir().unwrap();
    let log = data("arducopter_log171.bin");
    let quad = quad_stream(dir.path(), &format!("bin:{}", log.display()));
    let decoded = dir.path().join("decoded.csv");
    assert!(decode(&log, &decoded).status.success());
    let (_, rows) = csv(&decoded);
    let att: Vec<&Vec<String>> = rows.iter().filter(|r| r[1] == "ATT").collect();
    let fresh_att: Vec<&Vec<String>> = quad.iter().filter(|r| r[2] == "1").collect();
    assert_eq!(fresh_att.len(), att.len());
    for (q, a) in fresh_att.iter().zip(&att) {
        assert_eq!((&q[1], &q[3], &q[4], &q[5]), (&a[2], &a[3], &a[4], &a[5]));
    }
    let pos: Vec<&Vec<String>> = quad.iter().filter(|r| r[2] == "2").collect();
    assert!(pos.len() > 500, "{} positions", pos.len());
    assert_eq!(&pos[0][6..9], &["0", "0", "-0"], "the first fix is the origin");
    for p in &pos {
        let ned: Vec<f64> = p[6..9].iter().map(|v| v.parse().unwrap()).collect();
        assert!(ned.iter().all(|v| v.abs() < 500.0) && p[11] == "1" && p[10] == "0", "{p:?}");
    }
}

/// A recording stopped by Ctrl-C keeps every packet it had: the simulated drone streams in
/// real time into a tlog for two seconds, then the run is interrupted; the log must decode
/// whole (nothing cut off, nothing damaged) with two seconds' worth of packets.
#[test]
fn an_interrupted_recording_keeps_every_packet_it_had() {
    let dir = tempfile::tempdir().unwrap();
    let graph = dir.path().join("rec.toml");
    std::fs::write(&graph, "[stages.telemetry]\nkind = \"telemetry\"\nsource = \"sim\"\npacing = \"realtime\"\n\n[stages.tlog]\nkind = \"tlog\"\ninputs.packets = { from = \"telemetry.packets\", queue = \"all\" }\n").unwrap();
    let out_dir = dir.path().join("out");
    let mut child = spawn_run(&graph, &out_dir, &[]);
    let pid = child.id();
    stage_pid(pid, "telemetry");
    std::thread::sleep(std::time::Duration::from_millis(2000));
    unsafe { libc::kill(pid as i32, libc::SIGINT) };
    let status = wait_with_deadline(&mut child, std::time::Duration::from_secs(15)).expect("a graceful stop");
    assert!(status.success());
    let decoded = dir.path().join("d.csv");
    let out = decode(&out_dir.join("telemetry.tlog"), &decoded);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let summary = text(&out.stdout);
    assert!(summary.contains(" 0 bad bytes, 0 CRC errors, 0 bytes cut off"), "{summary}");
    let (_, rows) = csv(&decoded);
    // 250 packets a second (200 ATTITUDE + 50 LOCAL_POSITION_NED), less start-up time.
    assert!(rows.len() > 300, "{} packets in two seconds", rows.len());
}

/// Where Debian's libfaketime is (tools/setup installs it), in its build for programs of
/// several threads.
const FAKETIME: &str = "/usr/lib/x86_64-linux-gnu/faketime/libfaketimeMT.so.1";

/// The environment that has a program (and its children) see a wall clock that libfaketime
/// steps back 10 s `after_s` seconds after each started, the monotonic clock untouched, as
/// NTP leaves it. The step is checked to be real under it first, with a probe.
fn stepped_clock(after_s: u32) -> (Vec<(&'static str, String)>, u32) {
    assert!(std::path::Path::new(FAKETIME).is_file(), "{FAKETIME} is missing: tools/setup installs faketime");
    let env = vec![
        ("LD_PRELOAD", FAKETIME.to_string()),
        ("FAKETIME", "-10".into()),
        ("FAKETIME_START_AFTER_SECONDS", after_s.to_string()),
        ("FAKETIME_DONT_FAKE_MONOTONIC", "1".into()),
    ];
    let probe = format!("import time\nt0 = time.monotonic(); a = time.time()\nwhile time.monotonic() - t0 < {after_s} + 0.5: b = time.time()\nprint(b - a - (time.monotonic() - t0))");
    let probe = std::process::Command::new("python3")
        .args(["-c", &probe])
        .envs(env.iter().map(|(k, v)| (k, v)))
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let probe_pid = probe.id();
    let faked = probe.wait_with_output().unwrap();
    remove_faketime_files(probe_pid);
    let moved: f64 =
        text(&faked.stdout).trim().parse().unwrap_or_else(|_| panic!("the probe: {}", text(&faked.stderr)));
    assert!((-10.1..=-9.9).contains(&moved), "the faked clock moved {moved} s");
    (env, probe_pid)
}

/// libfaketime leaves a shared memory segment and a semaphore in /dev/shm, named for the
/// process that loaded it first.
fn remove_faketime_files(pid: u32) {
    for name in [format!("faketime_shm_{pid}"), format!("sem.faketime_sem_{pid}")] {
        let _ = std::fs::remove_file(std::path::Path::new("/dev/shm").join(name));
    }
}

/// A step of the system clock during a run (NTP arriving on a board computer without a
/// real-time clock) moves no stamp and loses no packet. The run's processes, and only they,
/// see a wall clock stepped back 10 s two seconds after each started, in a 4 s recording of
/// the simulated drone. The tlog's stamps must still rise tick by tick (the drone sends
/// every 5 ms) and span the recording's 4 s. Stamped with the wall clock as read, they fell
/// back 10 s at the step.
#[test]
fn a_clock_stepped_back_moves_no_stamp_and_loses_no_packet() {
    let dir = tempfile::tempdir().unwrap();
    let graph = dir.path().join("rec.toml");
    std::fs::write(&graph, "[stages.telemetry]\nkind = \"telemetry\"\nsource = \"sim\"\npacing = \"realtime\"\nduration_s = 4.0\n\n[stages.tlog]\nkind = \"tlog\"\ninputs.packets = { from = \"telemetry.packets\", queue = \"all\" }\n").unwrap();
    let (env, _) = stepped_clock(2);
    let out_dir = dir.path().join("out");
    let mut child =
        spawn_run_with(&graph, &out_dir, &[], &env.iter().map(|(k, v)| (*k, v.as_str())).collect::<Vec<_>>());
    let run_pid = child.id();
    let status = wait_with_deadline(&mut child, std::time::Duration::from_secs(30)).expect("the recording ends");
    let err = text(&child.wait_with_output().unwrap().stderr);
    remove_faketime_files(run_pid);
    assert!(status.success(), "{err}");
    let decoded = dir.path().join("d.csv");
    let out = decode(&out_dir.join("telemetry.tlog"), &decoded);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let (_, rows) = csv(&decoded);
    let t: Vec<f64> = rows.iter().map(|r| r[0].parse::<f64>().unwrap() / 1e6).collect();
    let worst = t
        .windows(2)
        .map(|w| w[1] - w[0])
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), d| (lo.min(d), hi.max(d)));
    // Ticks are 5 ms apart; a loaded machine may hold one back for a while, never by seconds.
    assert!(worst.0 >= 0.0 && worst.1 < 0.5, "stamps stepped: the gaps run from {} to {} s", worst.0, worst.1);
    let span = t.last().unwrap() - t[0];
    assert!((3.5..=4.5).contains(&span), "the stamps span {span} s of a 4 s recording");
    // 250 packets a second (200 ATTITUDE + 50 LOCAL_POSITION_NED).
    assert!(rows.len() >= 950, "{} packets in four seconds", rows.len());
}

/// The same step in the middle of the demo's 12 s flight, compared on the host's receive
/// clock (`quad_clock = "log"`, the telemetry stamped as it arrives, the clock offset fitted
/// from a first guess of the wall clock at the start): the comparison is the clean run's,
/// within what two runs differ by anyway. Every packet and every drone sample reaches
/// compare in both; each dimension's drone σ and mean deviation differ by less than four
/// standard errors of the difference of two runs' estimates (σ/√n_eff each, n_eff the
/// flight's effective samples). Stamped with the wall clock as read, the 7 s after the step
/// fell 10 s back, onto camera times that were already compared.
#[test]
fn a_clock_stepped_back_mid_flight_changes_no_deviation() {
    let dir = tempfile::tempdir().unwrap();
    let fly = |name: &str, env: &[(&str, String)]| -> (serde_json::Value, serde_json::Value) {
        let guess = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().as_secs_f64();
        let out_dir = dir.path().join(name);
        let sets = [
            "capture.seconds=12.0".to_string(),
            "telemetry.duration_s=13.0".into(),
            "compare.quad_clock=log".into(),
            format!("compare.time_offset_s={guess:.3}"),
            "compare.time_search_s=2.0".into(),
            "dashboard.listen=127.0.0.1:0".into(),
            "foxglove.listen=127.0.0.1:0".into(),
        ];
        let args: Vec<&str> = sets.iter().flat_map(|s| ["--set", s.as_str()]).collect();
        let mut child = spawn_run_with(
            &repo("configs/demo.toml"),
            &out_dir,
            &args,
            &env.iter().map(|(k, v)| (*k, v.as_str())).collect::<Vec<_>>(),
        );
        let run_pid = child.id();
        let status = wait_with_deadline(&mut child, std::time::Duration::from_secs(60)).expect("the flight ends");
        let err = text(&child.wait_with_output().unwrap().stderr);
        remove_faketime_files(run_pid);
        assert!(status.success(), "{name}: {err}");
        let read = |f: &str| -> serde_json::Value {
            serde_json::from_str(&std::fs::read_to_string(out_dir.join(f)).unwrap()).unwrap()
        };
        let run = read("run.json");
        let counters = |stage: &str| {
            run["stages"].as_array().unwrap().iter().find(|s| s["stage"] == stage).unwrap()["counters"].clone()
        };
        (
            read("compare.json"),
            serde_json::json!({ "telemetry": counters("telemetry"), "compare": counters("compare") }),
        )
    };
    let (clean, clean_counts) = fly("clean", &[]);
    let (env, _) = stepped_clock(5);
    let (stepped, stepped_counts) = fly("stepped", &env);
    for (stage, counter) in [("telemetry", "packets"), ("compare", "attitudes"), ("compare", "positions")] {
        assert_eq!(
            stepped_counts[stage][counter], clean_counts[stage][counter],
            "{stage} {counter}: clean {clean_counts}, stepped {stepped_counts}"
        );
    }
    let f = |v: &serde_json::Value| v.as_f64().unwrap();
    // A frame or two may be passed over by detect (its queue keeps the latest), no more.
    assert!(
        f(&stepped["samples"]) >= f(&clean["samples"]) - 3.0,
        "{} samples, {} clean",
        stepped["samples"],
        clean["samples"]
    );
    let n_eff = |r: &serde_json::Value, d: usize| f(&r["effective_samples"][d]);
    for d in 0..6 {
        let (a, b) = (f(&clean["drone_sigma"][d]), f(&stepped["drone_sigma"][d]));
        let se = (a * a / (2.0 * n_eff(&clean, d)) + b * b / (2.0 * n_eff(&stepped, d))).sqrt();
        assert!(
            (a - b).abs() < 4.0 * se,
            "dimension {d}: drone σ {b} stepped against {a} clean (4 standard errors: {})",
            4.0 * se
        );
        let (m, n) = (f(&clean["deviation_mean"][d]), f(&stepped["deviation_mean"][d]));
        let se = (a * a / n_eff(&clean, d) + b * b / n_eff(&stepped, d)).sqrt();
        assert!(
            (m - n).abs() < 4.0 * se,
            "dimension {d}: mean deviation {n} stepped against {m} clean (4 standard errors: {})",
            4.0 * se
        );
    }
}

/// The rows of one `message` of a decode CSV, in order.
fn rows_of<'a>(rows: &'a [Vec<String>], message: &str) -> Vec<&'a Vec<String>> {
    rows.iter().filter(|r| r[1] == message).collect()
}

/// The `n` rows of `topic` in our decode and in pyulog's, in order, agree: the same
/// timestamps; positions and altitude the same f32, latitude and longitude the same f64 (the
/// log's types); roll, pitch and yaw (from the quaternion, here through a rotation matrix,
/// there by the closed-form angles) to 1e-9 rad, which two f64 roads from one f32
/// quaternion keep well inside; a local position's claimed σ (eph/√2, epv) to 1e-12.
fn assert_same_ulog_rows(a: &[Vec<String>], b: &[Vec<String>], name: &str, topic: &str, n: usize) {
    let (x, y) = (rows_of(a, topic), rows_of(b, topic));
    assert_eq!((x.len(), y.len()), (n, n), "{name} {topic}");
    for (k, (p, q)) in x.iter().zip(&y).enumerate() {
        assert_eq!(p[..3], q[..3], "{name} {topic} sample {k}");
        assert_eq!((p.len(), q.len()), (18, 18), "{name} {topic} sample {k}: columns");
        for c in 3..18 {
            assert_eq!(p[c].is_empty(), q[c].is_empty(), "{name} {topic} sample {k} column {c}");
            if p[c].is_empty() {
                continue;
            }
            let (u, v): (f64, f64) = (p[c].parse().unwrap(), q[c].parse().unwrap());
            match c {
                3..=5 => assert!((u - v).abs() <= 1e-9, "{name} {topic} sample {k} column {c}: {u} vs {v}"),
                9 | 10 => assert_eq!(u, v, "{name} {topic} sample {k} column {c}"),
                12.. => assert!(
                    (u - v).abs() <= 1e-12 * v.abs().max(1.0),
                    "{name} {topic} sample {k} column {c}: {u} vs {v}"
                ),
                _ => assert_eq!(u as f32, v as f32, "{name} {topic} sample {k} column {c}"),
            }
        }
    }
}

/// Two real PX4 ULogs (one with data appended at a later offset), decoded as PX4's pyulog
/// reads them: every sample of vehicle_attitude and vehicle_local_position.
#[test]
fn real_px4_ulogs_decode_as_pyulog_reads_them() {
    let dir = tempfile::tempdir().unwrap();
    for (name, attitudes, locals) in [("sample_log_small.ulg", 1298, 636), ("sample_appended_multiple.ulg", 306, 95)] {
        let log = data(name);
        let ours = dir.path().join("ours.csv");
        let out = decode(&log, &ours);
        assert!(out.status.success(), "{name}: {}", text(&out.stderr));
        let theirs = dir.path().join("theirs.csv");
        std::fs::write(&theirs, peer("pyulog_decode.py", &[log.to_str().unwrap()])).unwrap();
        let (_, a) = csv(&ours);
        let (_, b) = csv(&theirs);
        for (topic, n) in
            [("vehicle_attitude", attitudes), ("vehicle_local_position", locals), ("vehicle_global_position", 0)]
        {
            assert_same_ulog_rows(&a, &b, name, topic, n);
        }
        let summary = text(&out.stdout);
        assert!(
            summary.contains("PX4 ULog") && summary.contains(" 0 bad bytes, 0 bad samples, 0 bytes cut off"),
            "{name}: {summary}"
        );
    }
}

/// A ULog feeds the pose stream as a DataFlash log does: every vehicle_attitude's angles and
/// every vehicle_local_position's NED position, in order, each marked fresh, at its µs / 1000;
/// and each local position carries the uncertainty it claims.
#[test]
fn a_px4_ulog_feeds_the_pose_stream() {
    let dir = tempfile::tempdir().unwrap();
    let log = data("sample_log_small.ulg");
    let quad = quad_stream(dir.path(), &format!("ulog:{}", log.display()));
    let decoded = dir.path().join("decoded.csv");
    assert!(decode(&log, &decoded).status.success());
    let (_, rows) = csv(&decoded);
    let fresh = |kind: &str| quad.iter().filter(|r| r[2] == kind).collect::<Vec<_>>();
    let (att, pos) = (rows_of(&rows, "vehicle_attitude"), rows_of(&rows, "vehicle_local_position"));
    let (fresh_att, fresh_pos) = (fresh("1"), fresh("2"));
    assert_eq!((fresh_att.len(), fresh_pos.len()), (att.len(), pos.len()));
    for (q, a) in fresh_att.iter().zip(&att) {
        assert_eq!((&q[1], &q[3], &q[4], &q[5]), (&a[2], &a[3], &a[4], &a[5]));
    }
    for (q, p) in fresh_pos.iter().zip(&pos) {
        assert_eq!(q[1], p[2]);
        for c in 0..3 {
            assert_eq!(q[6 + c].parse::<f64>().unwrap() as f32, p[6 + c].parse::<f32>().unwrap());
        }
        assert_eq!(q[11], "0", "a local position is not from GPS");
    }
    // What each local position claims, as pyulog reads eph and epv: σ north = σ east =
    // eph/√2, σ down = epv (m), to the f32 they are logged as; no attitude claimed.
    let claims = dir.path().join("claims.csv");
    std::fs::write(&claims, peer("pyulog_claims.py", &[log.to_str().unwrap()])).unwrap();
    let (_, claims) = csv(&claims);
    assert_eq!(claims.len(), fresh_pos.len());
    for (q, c) in fresh_pos.iter().zip(&claims) {
        let (eph, epv) = (c[1].parse::<f64>().unwrap(), c[2].parse::<f64>().unwrap());
        let got = |k: usize| q[12 + k].parse::<f64>().unwrap();
        for (k, want) in [eph / std::f64::consts::SQRT_2, eph / std::f64::consts::SQRT_2, epv].into_iter().enumerate() {
            assert!((got(k) - want).abs() <= 1e-12 * want.max(1.0), "{}: claimed {k} {} vs {want}", q[1], got(k));
        }
        assert!((3..6).all(|k| got(k).is_nan()), "{q:?}");
    }
}

/// PX4's live telemetry is MAVLink of the common set: ATTITUDE_QUATERNION and
/// LOCAL_POSITION_NED, packed by pymavlink with that dialect. Decoded as pymavlink reads
/// it, and merged into the pose stream with the angles the writer started from (to 1e-6
/// rad: the quaternion travels as f32).
#[test]
fn px4_attitude_quaternion_and_local_position_decode_and_merge() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("px4.tlog");
    peer("pymavlink_write_px4.py", &[log.to_str().unwrap()]);
    let ours = dir.path().join("ours.csv");
    assert!(decode(&log, &ours).status.success());
    let theirs = dir.path().join("theirs.csv");
    std::fs::write(&theirs, peer("pymavlink_decode.py", &[log.to_str().unwrap()])).unwrap();
    let (_, a) = csv(&ours);
    let (_, b) = csv(&theirs);
    assert_eq!((rows_of(&a, "ATTITUDE_QUATERNION").len(), rows_of(&a, "LOCAL_POSITION_NED").len()), (100, 100));
    assert_same_rows(&a, &b, "px4.tlog");
    let quad = quad_stream(dir.path(), &format!("tlog:{}", log.display()));
    let att: Vec<&Vec<String>> = quad.iter().filter(|r| r[2] == "1").collect();
    assert_eq!(att.len(), 100);
    for (k, r) in att.iter().enumerate() {
        let k = k as f64;
        let yaw = -3.0 + 0.06 * k;
        let want = [
            0.05 * (0.1 * k).sin(),
            -0.03,
            (yaw + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI,
        ];
        for c in 0..3 {
            let got: f64 = r[3 + c].parse().unwrap();
            let d = (got - want[c] + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
            assert!(d.abs() < 1e-6, "sample {k} angle {c}: {got} vs {}", want[c]);
        }
    }
    let pos: Vec<&Vec<String>> = quad.iter().filter(|r| r[2] == "2").collect();
    assert_eq!(pos.len(), 100);
    assert_eq!(
        pos[99][6..9].iter().map(|v| v.parse::<f64>().unwrap() as f32).collect::<Vec<_>>(),
        [9.9f32, -4.95, -2.98]
    );
}

/// A ULog with GPS and no local position, written by the ULog spec with Python's struct
/// (beside a second attitude instance, an info, and a logged string): decoded as pyulog
/// reads it, and its fixes are the pose stream's positions, north-east-down from the first.
#[test]
fn a_px4_ulog_with_only_gps_gives_positions_from_its_fixes() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("gps.ulg");
    peer("ulog_write_gps.py", &[log.to_str().unwrap()]);
    let ours = dir.path().join("ours.csv");
    let out = decode(&log, &ours);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let theirs = dir.path().join("theirs.csv");
    std::fs::write(&theirs, peer("pyulog_decode.py", &[log.to_str().unwrap()])).unwrap();
    let (_, a) = csv(&ours);
    let (_, b) = csv(&theirs);
    assert_same_ulog_rows(&a, &b, "gps.ulg", "vehicle_attitude", 200);
    assert_same_ulog_rows(&a, &b, "gps.ulg", "vehicle_global_position", 50);
    assert!(
        text(&out.stdout).contains("vehicle_attitude/1"),
        "the second instance is listed apart: {}",
        text(&out.stdout)
    );
    let quad = quad_stream(dir.path(), &format!("ulog:{}", log.display()));
    let pos: Vec<&Vec<String>> = quad.iter().filter(|r| r[2] == "2").collect();
    assert_eq!((quad.iter().filter(|r| r[2] == "1").count(), pos.len()), (200, 50));
    assert!(pos.iter().all(|r| r[11] == "1"), "positions come from GPS");
    assert_eq!(pos[0][6..9], ["0", "0", "-0"], "the first fix is the origin");
    // The last fix, the writer's k = 196: 196e-6 degrees north (21.7942 m on a 6371 km
    // sphere), 392e-6 degrees west (29.5052 m at 47.397742 degrees), 19.6 m up.
    let ned: Vec<f64> = pos[49][6..9].iter().map(|v| v.parse().unwrap()).collect();
    assert!(
        (ned[0] - 21.7942).abs() < 1e-3 && (ned[1] + 29.5052).abs() < 1e-3 && (ned[2] + 19.6).abs() < 1e-4,
        "{ned:?}"
    );
}
