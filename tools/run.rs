//! `posewatch run GRAPH`: start the graph, show progress, print a summary at the end.

use std::path::{Path, PathBuf};
use std::time::Duration;

use posewatch_engine::graph::{Graph, Transport};
use posewatch_engine::observe::status::StageStatus;
use posewatch_engine::run::inproc::run_threads;
use posewatch_engine::run::supervisor::{run_processes, stage_process, RunOptions, RunSummary, StageArgs};

use crate::check::load;
use crate::failure::Failure;

#[derive(clap::Args)]
pub struct Args {
    /// The graph file (TOML).
    pub graph: PathBuf,
    /// Folder for what the graph records (poses.csv, ...) and run.json.
    #[arg(long, default_value = "out")]
    pub out: PathBuf,
    /// One process, a thread per stage, crossbeam channels (same stages, same results).
    #[arg(long)]
    pub inproc: bool,
    /// Override a parameter: stage.param=value (repeatable).
    #[arg(long = "set", value_name = "STAGE.PARAM=VALUE")]
    pub set: Vec<String>,
    /// Seconds stages get to finish after Ctrl-C before they are killed.
    #[arg(long, default_value_t = 5.0)]
    pub grace: f64,
    /// No progress lines.
    #[arg(long, short)]
    pub quiet: bool,
    /// In a graph of several hosts ([hosts.NAME]): the one whose stages this machine runs.
    #[arg(long)]
    pub host: Option<String>,
    /// Run into an output folder that holds an earlier flight, overwriting its files.
    #[arg(long)]
    pub force: bool,
}

#[derive(clap::Args)]
pub struct StageCmd {
    pub stage: String,
    #[arg(long)]
    pub graph: PathBuf,
    #[arg(long)]
    pub prefix: String,
    #[arg(long)]
    pub state: PathBuf,
    #[arg(long)]
    pub out: PathBuf,
    #[arg(long = "set")]
    pub set: Vec<String>,
    /// 0 for the first start, n for the n-th restart.
    #[arg(long, default_value_t = 0)]
    pub attempt: u32,
    #[arg(long)]
    pub host: Option<String>,
}

pub fn main(args: Args) -> Result<(), Failure> {
    let graph = host_part(load(&args.graph, &args.set)?, args.host.as_deref())?;
    if !args.force {
        refuse_an_earlier_flight(&args.out)?;
    }
    std::fs::create_dir_all(&args.out)
        .map_err(|e| Failure::Run(format!("{}: cannot create output folder: {e}", args.out.display())))?;
    let opts = RunOptions {
        out_dir: args.out.clone(),
        overrides: args.set.clone(),
        grace: Duration::from_secs_f64(args.grace.max(0.0)),
    };
    let inproc = args.inproc || graph.transport == Transport::Inproc;
    if inproc && graph.part_of.is_some() {
        return Err(Failure::Input(format!("{}: a graph of several hosts runs as processes, whose links to the other hosts the supervisor keeps; leave out --inproc and transport = \"inproc\"", args.graph.display())));
    }
    let mut progress = progress_lines(&graph, args.quiet);
    let summary =
        if inproc { run_threads(&graph, &opts, &mut progress) } else { run_processes(&graph, &opts, &mut progress) }
            .map_err(Failure::Run)?;
    print_summary(&graph, &summary, inproc);
    write_run_json(&args.out, &graph, &summary, inproc).map_err(Failure::Run)?;
    if let Some(f) = summary.failure {
        return Err(Failure::Run(f));
    }
    match losses(&graph, &summary) {
        lost if lost.is_empty() => Ok(()),
        lost => Err(Failure::DataLost(format!(
            "messages lost on inputs that keep every one (queue \"all\"): {}",
            lost.join("; ")
        ))),
    }
}

/// A run into a folder that holds a flight would truncate its files: a flight that ended
/// (its run.json) or one cut off (a power cut leaves the stages' scratch folder).
fn refuse_an_earlier_flight(out: &Path) -> Result<(), Failure> {
    let marks = [
        ("run.json", "a finished run's run.json"),
        (posewatch_engine::stage::spec::SCRATCH, "what a run cut off left"),
    ];
    let Some((_, what)) = marks.iter().find(|(name, _)| std::fs::symlink_metadata(out.join(name)).is_ok()) else {
        return Ok(());
    };
    let free = next_free(out);
    Err(Failure::Input(format!(
        "{}: holds an earlier flight ({what}), whose files this run would overwrite; give another folder (--out {} is free), or --force to overwrite it",
        out.display(),
        free.display()
    )))
}

/// `out-2`, `out-3`, ...: the first that does not exist yet.
fn next_free(out: &Path) -> PathBuf {
    let stem = out.as_os_str().to_string_lossy().trim_end_matches('/').to_string();
    (2..)
        .map(|n| PathBuf::from(format!("{stem}-{n}")))
        .find(|p| std::fs::symlink_metadata(p).is_err())
        .expect("some number is free")
}

/// The part of a graph of several hosts that `host` runs; a graph of one host as it is.
fn host_part(graph: Graph, host: Option<&str>) -> Result<Graph, Failure> {
    let names = || graph.hosts.iter().map(|h| h.name.as_str()).collect::<Vec<_>>().join(", ");
    match host {
        Some(h) if graph.has_hosts() => {
            graph.part(h).map_err(|e| Failure::Input(format!("{}: {}", graph.file.display(), e.message)))
        }
        Some(h) => Err(Failure::Input(format!(
            "{}: --host {h}, but the graph declares no [hosts.NAME]: it runs on one machine, without --host",
            graph.file.display()
        ))),
        None if graph.has_hosts() => Err(Failure::Input(format!(
            "{}: the graph spans hosts {}: run each machine's part with --host NAME",
            graph.file.display(),
            names()
        ))),
        None => Ok(graph),
    }
}

/// The inputs of `queue = "all"` that did not receive every message sent to them, outside
/// restarts (whose cost is reported with them), in words.
fn losses(graph: &Graph, summary: &RunSummary) -> Vec<String> {
    let mut found = Vec::new();
    for (decl, report) in graph.stages.iter().zip(&summary.reports) {
        for (input, counts) in decl.inputs.iter().zip(&report.inputs) {
            if counts.lost > 0 {
                found.push(format!(
                    "{} of {} lost on {}",
                    counts.lost,
                    counts.lost + counts.processed,
                    input_label(graph, decl, input)
                ));
            }
        }
    }
    found
}

/// `compare.bands (from error-model.bands)`.
fn input_label(
    graph: &Graph,
    decl: &posewatch_engine::graph::StageDecl,
    input: &posewatch_engine::graph::InputDecl,
) -> String {
    let from = &graph.stages[input.from_stage];
    format!(
        "{}.{} (from {}.{})",
        decl.name, decl.kind.inputs[input.port].name, from.name, from.kind.outputs[input.from_port].name
    )
}

/// The progress of a running graph, a line each time the supervisor reports: how many
/// messages each stage has processed so far.
pub fn progress_lines(graph: &Graph, quiet: bool) -> impl FnMut(f64, &[StageStatus]) {
    let names: Vec<String> = graph.stages.iter().map(|s| s.name.clone()).collect();
    move |t: f64, status: &[StageStatus]| {
        if !quiet {
            let parts: Vec<String> =
                status.iter().map(|s| format!("{} {}", names[s.stage as usize], s.processed)).collect();
            eprintln!("[{t:6.1} s] {}", parts.join(" · "));
        }
    }
}

/// Runs a graph a one-shot command wrote in memory (`name` stands for its file in messages),
/// in process, through the same stages and validation as a graph file.
pub fn run_inline(
    name: &str,
    text: &str,
    overrides: &[posewatch_engine::graph::Override],
    out_dir: PathBuf,
    quiet: bool,
) -> Result<RunSummary, Failure> {
    let graph =
        posewatch_engine::graph::validate::validate(Path::new(name), text, &posewatch_stages::registry(), overrides)
            .map_err(|e| Failure::Input(e.iter().map(|d| d.message.clone()).collect::<Vec<_>>().join("\n")))?;
    let opts = RunOptions { out_dir, overrides: Vec::new(), grace: Duration::from_secs(5) };
    let summary = run_threads(&graph, &opts, &mut progress_lines(&graph, quiet)).map_err(Failure::Input)?;
    match summary.failure {
        Some(f) => Err(Failure::Input(f)),
        None => Ok(summary),
    }
}

/// A counter summed over every stage's report.
pub fn total(summary: &RunSummary, counter: &str) -> u64 {
    summary.reports.iter().filter_map(|r| r.counters.get(counter)).sum()
}

/// A path as an absolute one, for graphs written in memory (their own folder is not the user's).
pub fn absolute(p: &Path) -> String {
    std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf()).display().to_string()
}

/// A TOML table from `key => value` pairs, each value anything a `toml::Value` is made from.
macro_rules! table {
    ($($key:expr => $value:expr),* $(,)?) => {{
        let mut table = toml::Table::new();
        $(table.insert($key.to_string(), toml::Value::from($value));)*
        table
    }};
}
pub(crate) use table;

/// A graph a one-shot command builds in code: the table its file would hold, stage by stage,
/// so that it goes through the validator a file goes through with no text to quote.
pub struct InlineGraph {
    name: String,
    stages: toml::Table,
}

impl InlineGraph {
    /// A graph of one process (`transport = "inproc"`), named in its errors as `name`.
    pub fn new(name: &str) -> InlineGraph {
        InlineGraph { name: name.to_string(), stages: toml::Table::new() }
    }

    /// Stage `name` of `kind`, with `params` (its inputs among them, see [`from_all`]).
    pub fn stage(mut self, name: &str, kind: &str, params: toml::Table) -> InlineGraph {
        let mut stage = table! { "kind" => kind };
        stage.extend(params);
        self.stages.insert(name.to_string(), toml::Value::Table(stage));
        self
    }

    /// Validated and run in this process, into `out_dir`.
    pub fn run(self, out_dir: PathBuf, quiet: bool) -> Result<RunSummary, Failure> {
        let graph = table! { "name" => self.name.as_str(), "transport" => "inproc" };
        let text =
            toml::to_string(&table! { "graph" => graph, "stages" => self.stages }).expect("a table of plain values");
        run_inline(&self.name, &text, &[], out_dir, quiet)
    }
}

/// An input that takes every message of `port` (`stage.port`).
pub fn from_all(port: &str) -> toml::Table {
    table! { "from" => port, "queue" => "all" }
}

pub fn stage_main(args: StageCmd) -> Result<(), Failure> {
    let graph = host_part(load(&args.graph, &args.set)?, args.host.as_deref())?;
    let sa = StageArgs {
        graph: args.graph,
        stage: args.stage,
        prefix: args.prefix,
        state_dir: args.state,
        out_dir: args.out,
        overrides: args.set,
        attempt: args.attempt,
        host: args.host,
    };
    stage_process(&graph, &sa).map_err(Failure::Stage)
}

/// A counter summed over the stages of one kind (reports are matched by name: a stage that
/// left none counts nothing).
fn counter(summary: &RunSummary, stage_kind: &str, graph: &Graph, name: &str) -> u64 {
    let of_kind = |r: &&posewatch_engine::observe::status::StageReport| {
        graph.stages.iter().any(|s| s.name == r.stage && s.kind.name == stage_kind)
    };
    summary.reports.iter().filter(of_kind).map(|r| r.counters.get(name).copied().unwrap_or(0)).sum()
}

fn print_summary(graph: &Graph, summary: &RunSummary, inproc: bool) {
    let here = (0..graph.stages.len()).filter(|&k| graph.runs(k)).count();
    let how = if inproc { format!("{here} threads, in process") } else { format!("{here} processes over iceoryx2") };
    let how = match graph.part_of {
        Some(h) => format!("{how}, host {} of {}", graph.hosts[h].name, graph.hosts.len()),
        None => how,
    };
    let end = if summary.failure.is_some() {
        "stopped by a failure"
    } else if summary.interrupted {
        "stopped"
    } else {
        "finished"
    };
    println!("posewatch: `{}` {end} in {:.1} s ({how})", graph.name, summary.wall_s);
    let runs_kind = |kind: &str| (0..graph.stages.len()).any(|k| graph.runs(k) && graph.stages[k].kind.name == kind);
    let counts: Vec<String> = [("capture", "frames", "frames in"), ("record", "rows", "poses out")]
        .iter()
        .filter(|(kind, _, _)| runs_kind(kind))
        .map(|(kind, n, label)| format!("{label}: {}", counter(summary, kind, graph, n)))
        .collect();
    if !counts.is_empty() {
        println!("  {}", counts.join("   "));
    }
    for r in &summary.restarts {
        let cost: Vec<String> = r.cost.iter().map(|c| c.to_string()).collect();
        println!("  restarts: {} {} (messages not processed: {})", r.stage, r.cost.len(), cost.join(", "));
    }
    for (name, n) in &summary.watchdog {
        println!("  killed by the watchdog (no progress for {} s): {name} {n}", graph.watchdog_s);
    }
    println!(
        "  {:<12} {:>8} {:>8} {:>6} {:>22} {:>22} {:>7} {:>8}",
        "stage", "in", "skipped", "lost", "process p50/p99 ms", "transport p50/p99 ms", "cpu %", "peak MB"
    );
    for r in summary.reports.iter().enumerate().filter(|(k, _)| graph.runs(*k)).map(|(_, r)| r) {
        let ms = |q: &posewatch_engine::observe::latency::Quantiles| {
            format!("{:.2} / {:.2}", q.p50_us / 1e3, q.p99_us / 1e3)
        };
        let transport = if r.transport.count > 0 { ms(&r.transport) } else { "-".into() };
        match &r.ended {
            Some(how) => println!("  {:<12} {how}", r.stage),
            None => println!(
                "  {:<12} {:>8} {:>8} {:>6} {:>22} {:>22} {:>7.1} {:>8}",
                r.stage,
                r.processed,
                r.skipped,
                r.lost,
                ms(&r.process),
                transport,
                100.0 * r.cpu_s / summary.wall_s.max(1e-9),
                r.peak_rss_mb.map_or("-".into(), |m| format!("{m:.0}"))
            ),
        }
    }
    for l in &summary.links {
        let (arrow, lat) = if l.direction == "in" {
            (
                "from",
                format!(
                    ", producer → here p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms",
                    l.latency_p50_ms, l.latency_p99_ms, l.latency_max_ms
                ),
            )
        } else {
            ("to", String::new())
        };
        let malformed =
            if l.malformed > 0 { format!(", {} malformed and skipped", l.malformed) } else { String::new() };
        println!(
            "  link: {} {arrow} host {}: {}, {} messages, {} kB, {} lost, {} outage(s) ({:.1} s down){malformed}{lat}",
            l.port,
            l.hosts.join(", "),
            l.state,
            l.messages,
            l.bytes / 1000,
            l.lost,
            l.outages,
            l.down_s
        );
    }
    for (k, r) in summary.reports.iter().enumerate().filter(|(k, _)| graph.runs(*k) && graph_end(graph, *k)) {
        // Reports are one per stage, in the graph's order.
        let Some(q) = r.end_to_end else { continue };
        let source = path_source(graph, k);
        println!(
            "  end to end ({} → {}): p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms",
            graph.stages[source].name,
            r.stage,
            q.p50_us / 1e3,
            q.p99_us / 1e3,
            q.max_us / 1e3
        );
        // Over every frame the source sent, if it ran here: one skipped, lost or never
        // finished counts too.
        if r.period_ms > 0.0 && graph.runs(source) {
            let frames = summary.reports[source].processed;
            println!(
                "    {:.1} % of {frames} frames done within a frame period ({:.1} ms); {} done at all",
                100.0 * r.within_period as f64 / frames.max(1) as f64,
                r.period_ms,
                q.count
            );
        }
        if let Some(w) = &r.settled {
            let q = &w.end_to_end;
            println!("    after {}'s warm-up ({:.1} s): p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms; {:.1} % of its {} frames done within a frame period", r.stage, w.after_s, q.p50_us / 1e3, q.p99_us / 1e3, q.max_us / 1e3, 100.0 * w.within_period as f64 / q.count.max(1) as f64, q.count);
        }
    }
    for text in summary.reports.iter().filter_map(|r| r.summary.as_deref()) {
        println!("\n{text}");
    }
}

/// A stage none of whose outputs another stage takes: where a path through the graph ends.
/// A viewer (every input a viewer's, the dashboard) watches the paths and ends none.
fn graph_end(graph: &Graph, stage: usize) -> bool {
    let viewer =
        graph.stages[stage].kind.inputs.iter().all(|p| p.viewer) && !graph.stages[stage].kind.inputs.is_empty();
    !viewer && !graph.stages.iter().any(|s| s.inputs.iter().any(|i| i.from_stage == stage))
}

/// The source at the start of a stage's first-input path (what its end-to-end latency counts from).
fn path_source(graph: &Graph, mut stage: usize) -> usize {
    while let Some(first) = graph.stages[stage].inputs.iter().find(|i| i.port == 0) {
        stage = first.from_stage;
    }
    stage
}

pub(crate) fn write_run_json(out: &Path, graph: &Graph, summary: &RunSummary, inproc: bool) -> Result<(), String> {
    let json = serde_json::json!({
        "graph": graph.name,
        "transport": if inproc { "inproc" } else { "ipc" },
        "interrupted": summary.interrupted,
        "failure": summary.failure,
        "wall_s": summary.wall_s,
        "restarts": summary.restarts.iter().map(|r| serde_json::json!({"stage": r.stage, "restarts": r.cost.len(), "messages_not_processed": r.cost})).collect::<Vec<_>>(),
        "watchdog": summary.watchdog.iter().map(|(n, k)| serde_json::json!({"stage": n, "kills": k})).collect::<Vec<_>>(),
        "host": graph.part_of.map(|h| graph.hosts[h].name.clone()),
        "stages": summary.reports.iter().enumerate().filter(|(k, _)| graph.runs(*k)).map(|(_, r)| r).collect::<Vec<_>>(),
        "links": summary.links,
    });
    let path = out.join("run.json");
    posewatch_engine::os::durable::write(&path, &serde_json::to_vec_pretty(&json).unwrap_or_default())
        .map_err(|e| format!("{}: {e}", path.display()))
}
