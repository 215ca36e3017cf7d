//! The stream's events, as JSON, in the units of the run's own files (m and deg; the keys of
//! compare.json where it has the same figure), so that a page, a script or a test reads them
//! as it reads the run's output.

use posewatch_engine::observe::health::{LinkHealth, StageHealth, ENDED, FINISHED, LINK_STATES};
use serde_json::{json, Value};

use super::Entry;
use crate::messages::DeviationStats;

/// The first event of every stream: what the run is.
pub fn hello(names: &[String], graph: &str) -> Value {
    json!({ "graph": graph, "stages": names, "units": ["m", "m", "m", "deg", "deg", "deg"], "dimensions": ["x", "y", "z", "roll", "pitch", "yaw"] })
}

/// Compared poses; `sent_ms` is the wall clock as they leave for the browser.
pub fn samples(entries: &[Entry], sent_ms: f64) -> Value {
    let rows: Vec<Value> = entries
        .iter()
        .map(|e| {
            let s = &e.sample;
            json!({ "id": e.id, "t": s.t_drone_s, "t_camera": s.t_camera_s, "drone": s.drone, "camera": s.camera, "deviation": s.deviation, "band": s.band, "sigma": s.sigma, "in_range": s.in_range != 0, "extrapolated": s.extrapolated != 0, "revision": s.revision, "concluded": s.concluded != 0, "made_ms": e.made_ms })
        })
        .collect();
    json!({ "samples": rows, "sent_ms": sent_ms })
}

/// The running statistics and the verdict so far (`concluded`: the run's final figures, as
/// compare.json has them).
pub fn stats(s: &DeviationStats, made_ms: f64) -> Value {
    let more = s.more_accurate.map(|c| match c {
        1 => "camera",
        -1 => "drone",
        _ => "undecided",
    });
    json!({
        "t_s": s.t_s, "samples": s.samples,
        "deviation_mean": s.mean, "deviation_std": s.std, "inside_band_fraction": s.inside_band,
        "drone_sigma": s.drone_sigma, "drone_sigma_ci95": s.drone_sigma_ci95, "camera_sigma": s.camera_sigma,
        "more_accurate": more, "offset": s.offset, "time_offset_s": s.time_offset_s,
        "concluded": s.concluded != 0, "provisional": s.provisional != 0, "made_ms": made_ms,
    })
}

/// Every stage's counts, latencies, restarts and watchdog kills; and each port of the host's
/// link, in a graph over several hosts.
pub fn health(names: &[String], health: &[StageHealth], links: &[LinkHealth]) -> Value {
    let ms = |ns: u64| ns as f64 / 1e6;
    let rows: Vec<Value> = names
        .iter()
        .zip(health)
        .map(|(name, h)| {
            let s = &h.status;
            let state = match h.state {
                FINISHED => "finished",
                ENDED => "ended",
                _ if s.finished != 0 => "finished",
                _ => "running",
            };
            let mean = |sum: u64, n: u64| if n > 0 { ms(sum) / n as f64 } else { 0.0 };
            json!({
                "stage": name, "state": state, "processed": s.processed, "sent": s.sent,
                "skipped": s.skipped, "lost": s.lost, "restarts": h.restarts, "watchdog_kills": h.watchdog_kills,
                "process_mean_ms": mean(s.process_ns, s.processed), "process_p99_ms": ms(s.process_p99_ns),
                "end_to_end_mean_ms": mean(s.end_to_end_ns, s.end_to_end_count), "end_to_end_p99_ms": ms(s.end_to_end_p99_ns),
            })
        })
        .collect();
    let links: Vec<Value> = links
        .iter()
        .map(|l| {
            json!({
                "port": l.port_name(), "direction": if l.direction == 1 { "in" } else { "out" },
                "state": LINK_STATES.get(l.state as usize).copied().unwrap_or("waiting"),
                "messages": l.messages, "bytes": l.bytes, "lost": l.lost, "outages": l.outages, "malformed": l.malformed, "down_s": l.down_ms as f64 / 1e3,
                "latency_p50_ms": l.latency_p50_us as f64 / 1e3, "latency_p99_ms": l.latency_p99_us as f64 / 1e3,
            })
        })
        .collect();
    json!({ "stages": rows, "links": links })
}

/// The preview frame's description; its pixels are at /frame.jpg?v=VERSION.
pub fn frame(p: &super::Preview) -> Value {
    json!({ "version": p.version, "index": p.index, "t_s": p.t_s, "width": p.width, "height": p.height, "found": p.found, "corners": p.corners })
}

/// One server-sent event: its name, its id if it has one, and its data on one line.
pub fn sse(out: &mut String, event: &str, id: Option<u64>, data: &Value) {
    use std::fmt::Write;
    let _ = writeln!(out, "event: {event}");
    if let Some(id) = id {
        let _ = writeln!(out, "id: {id}");
    }
    let _ = write!(out, "data: {data}\n\n");
}
