//! `posewatch bench soak --minutes N`: the demo graph, one process per stage, run for N
//! minutes without a break (the synthetic flight repeats every 36 s, the simulated drone
//! flies as long), sampled every minute: each stage's resident memory, open files, mean
//! time per message and share of a core over that minute; and at the end, each one's slope
//! per hour and its peak memory over its whole life. Flat is
//! the goal: a slope is a leak, or a queue that grows. The run's run.json goes into `--out`
//! as `posewatch run` writes it, with how long each stage's last word took (compare's final
//! pass over the whole flight).

use std::path::{Path, PathBuf};
use std::time::Duration;

use posewatch_engine::observe::status::StageStatus;
use posewatch_engine::run::supervisor::{run_processes, RunOptions};

use super::procfs::{children, cpu_ticks, ticks_per_s};
use crate::check::load;
use crate::failure::Failure;

#[derive(clap::Args)]
pub struct Args {
    #[arg(long, default_value_t = 30.0)]
    pub minutes: f64,
    #[arg(long, default_value = "configs/demo.toml")]
    pub graph: PathBuf,
    /// Where the run's files go (they grow with the run: the poses, the comparison).
    #[arg(long, default_value = "soak")]
    pub out: PathBuf,
    /// Seconds between samples.
    #[arg(long, default_value_t = 60.0)]
    pub every_s: f64,
    #[arg(long)]
    pub json: Option<PathBuf>,
}

/// One stage at one moment.
#[derive(Debug, Clone, Default, serde::Serialize)]
struct Sample {
    t_min: f64,
    rss_mb: f64,
    /// The anonymous part of the RSS: the heap and stacks, which no one else can reclaim. The
    /// rest is pages of files (the binary, a stage's mapped files) and of shared memory.
    anon_mb: f64,
    fds: u64,
    processed: u64,
    /// Mean time per message since the sample before (ms): wall time, so a core shared with
    /// busier stages lengthens it.
    process_ms: f64,
    /// The stage's process's share of a core since the sample before (%), its threads
    /// together: what it costs, where `process_ms` is how long it waits too.
    cpu_pct: f64,
    /// Mean capture-to-here time since the sample before (ms), for stages on a camera path.
    end_to_end_ms: Option<f64>,
}

pub fn main(a: Args) -> Result<(), Failure> {
    let seconds = a.minutes * 60.0;
    let overrides = vec![format!("capture.seconds={seconds}"), format!("telemetry.duration_s={}", seconds + 1.0)];
    let graph = load(&a.graph, &overrides)?;
    std::fs::create_dir_all(&a.out).map_err(|e| Failure::Run(format!("{}: {e}", a.out.display())))?;
    let names: Vec<String> = graph.stages.iter().map(|s| s.name.clone()).collect();
    let mut samples: Vec<Vec<Sample>> = vec![Vec::new(); names.len()];
    let mut before: Vec<StageStatus> = vec![StageStatus::default(); names.len()];
    // Per stage: its pid, CPU seconds and the run's time at the sample before.
    let mut cpu_before: Vec<(u32, f64, f64)> = vec![(0, 0.0, 0.0); names.len()];
    let mut next_t = a.every_s;
    let every = a.every_s;
    let mut progress = |t: f64, status: &[StageStatus]| {
        if t < next_t {
            return;
        }
        next_t += every;
        let pids = stage_pids();
        for s in status {
            let k = s.stage as usize;
            let (Some(name), Some(prev)) = (names.get(k), before.get(k)) else { continue };
            let pid = pids.iter().find(|(_, n)| n == name).map(|(pid, _)| *pid);
            let ((rss_mb, anon_mb), fds) = pid.map(|p| (rss_mb(p), fds(p))).unwrap_or(((0.0, 0.0), 0));
            let cpu_s = pid.map_or(0.0, |p| cpu_ticks(p) as f64 / ticks_per_s());
            let (was_pid, was_cpu, was_t) = cpu_before[k];
            // A restarted stage is a new process, its CPU counted from zero.
            let used = if pid == Some(was_pid) { cpu_s - was_cpu } else { cpu_s };
            let cpu_pct = 100.0 * used.max(0.0) / (t - was_t).max(1e-9);
            cpu_before[k] = (pid.unwrap_or(0), cpu_s, t);
            let per = |ns: u64, n: u64| if n > 0 { ns as f64 / n as f64 / 1e6 } else { 0.0 };
            let dn = s.processed.saturating_sub(prev.processed);
            let de = s.end_to_end_count.saturating_sub(prev.end_to_end_count);
            let sample = Sample {
                t_min: t / 60.0,
                rss_mb,
                anon_mb,
                fds,
                processed: s.processed,
                process_ms: per(s.process_ns.saturating_sub(prev.process_ns), dn),
                cpu_pct,
                end_to_end_ms: (de > 0).then(|| per(s.end_to_end_ns.saturating_sub(prev.end_to_end_ns), de)),
            };
            eprintln!(
                "[{:5.1} min] {:<12} rss {:7.1} MB (anon {:6.1})  fds {:3}  {:8} in  {:7.3} ms/msg  cpu {:5.1} %",
                sample.t_min,
                name,
                sample.rss_mb,
                sample.anon_mb,
                sample.fds,
                sample.processed,
                sample.process_ms,
                sample.cpu_pct
            );
            samples[k].push(sample);
            before[k] = *s;
        }
    };
    let opts = RunOptions { out_dir: a.out.clone(), overrides, grace: Duration::from_secs(10) };
    let summary = run_processes(&graph, &opts, &mut progress).map_err(Failure::Run)?;
    // As `posewatch run` writes it: each stage's figures, compare's final pass (`finish_s`).
    crate::run::write_run_json(&a.out, &graph, &summary, false).map_err(Failure::Run)?;
    if let Some(f) = &summary.failure {
        return Err(Failure::Run(f.clone()));
    }
    println!(
        "soak: `{}` for {:.1} min, sampled every {:.0} s; slopes per hour from the second sample on",
        graph.name,
        summary.wall_s / 60.0,
        a.every_s
    );
    println!(
        "  {:<12} {:>10} {:>9} {:>14} {:>14} {:>8} {:>10} {:>16} {:>18} {:>10}",
        "stage",
        "rss MB",
        "peak MB",
        "rss MB/h",
        "anon MB/h",
        "fds",
        "fds/h",
        "ms/msg (last)",
        "ms/msg per h",
        "cpu %/h"
    );
    let mut json = Vec::new();
    for (name, s) in names.iter().zip(&samples) {
        // The first minute holds start-up: caches filling, the first search of the board.
        let steady: &[Sample] = if s.len() > 2 { &s[1..] } else { s };
        let slope_h = |f: &dyn Fn(&Sample) -> f64| slope(steady.iter().map(|x| (x.t_min / 60.0, f(x))));
        let (rss, anon, fd, ms, cpu) = (
            slope_h(&|x| x.rss_mb),
            slope_h(&|x| x.anon_mb),
            slope_h(&|x| x.fds as f64),
            slope_h(&|x| x.process_ms),
            slope_h(&|x| x.cpu_pct),
        );
        let last = s.last().cloned().unwrap_or_default();
        // The whole life's peak, the last word's included (the samples see only the run).
        let peak = summary.reports.iter().find(|r| &r.stage == name).and_then(|r| r.peak_rss_mb);
        println!(
            "  {:<12} {:>10.1} {:>9} {:>+14.2} {:>+14.2} {:>8} {:>+10.2} {:>16.3} {:>+18.4} {:>+10.2}",
            name,
            last.rss_mb,
            peak.map_or("-".into(), |m| format!("{m:.1}")),
            rss,
            anon,
            last.fds,
            fd,
            last.process_ms,
            ms,
            cpu
        );
        json.push(serde_json::json!({"stage": name, "peak_rss_mb": peak, "rss_mb_per_h": rss, "anon_mb_per_h": anon, "fds_per_h": fd, "process_ms_per_h": ms, "cpu_pct_per_h": cpu, "samples": s}));
    }
    for r in summary.reports.iter().filter(|r| r.finish_s >= 0.05) {
        println!("  {}: its last word, once its inputs had ended, took {:.2} s", r.stage, r.finish_s);
    }
    if let Some(path) = &a.json {
        let doc = serde_json::json!({"graph": graph.name, "minutes": summary.wall_s / 60.0, "every_s": a.every_s, "stages": json});
        write(path, &doc)?;
    }
    Ok(())
}

fn write(path: &Path, doc: &serde_json::Value) -> Result<(), Failure> {
    std::fs::write(path, serde_json::to_vec_pretty(doc).unwrap_or_default())
        .map_err(|e| Failure::Run(format!("{}: {e}", path.display())))
}

/// Least-squares slope of y over x; 0 with fewer than two points.
fn slope(points: impl Iterator<Item = (f64, f64)>) -> f64 {
    let p: Vec<(f64, f64)> = points.collect();
    let n = p.len() as f64;
    if p.len() < 2 {
        return 0.0;
    }
    let (mx, my) = (p.iter().map(|q| q.0).sum::<f64>() / n, p.iter().map(|q| q.1).sum::<f64>() / n);
    let sxx: f64 = p.iter().map(|q| (q.0 - mx).powi(2)).sum();
    let sxy: f64 = p.iter().map(|q| (q.0 - mx) * (q.1 - my)).sum();
    if sxx > 0.0 {
        sxy / sxx
    } else {
        0.0
    }
}

/// This process's stage processes, as (pid, stage name).
fn stage_pids() -> Vec<(u32, String)> {
    let mut found = Vec::new();
    for pid in children(std::process::id()) {
        let cmdline = std::fs::read(format!("/proc/{pid}/cmdline")).unwrap_or_default();
        let args: Vec<String> = cmdline.split(|b| *b == 0).map(|a| String::from_utf8_lossy(a).to_string()).collect();
        if let Some(i) = args.iter().position(|a| a == "stage") {
            if let Some(name) = args.get(i + 1) {
                found.push((pid, name.clone()));
            }
        }
    }
    found
}

/// The process's resident memory and its anonymous part, MB.
fn rss_mb(pid: u32) -> (f64, f64) {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
    let field = |name: &str| {
        status
            .lines()
            .find_map(|l| l.strip_prefix(name))
            .and_then(|v| v.split_whitespace().next()?.parse::<f64>().ok())
            .unwrap_or(0.0)
            / 1024.0
    };
    (field("VmRSS:"), field("RssAnon:"))
}

fn fds(pid: u32) -> u64 {
    std::fs::read_dir(format!("/proc/{pid}/fd")).map(|d| d.count() as u64).unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::slope;

    #[test]
    fn slope_of_a_line_and_of_a_flat_one() {
        assert!((slope([(0.0, 1.0), (1.0, 3.0), (2.0, 5.0)].into_iter()) - 2.0).abs() < 1e-12);
        assert_eq!(slope([(0.0, 4.0), (1.0, 4.0)].into_iter()), 0.0);
        assert_eq!(slope([(0.0, 4.0)].into_iter()), 0.0);
    }
}
