//! `--inproc`: the same graph and the same stage code in one process, a thread per stage,
//! crossbeam channels between them. For tests, and for boards too small for many processes.

use std::time::{Duration, Instant};

use crossbeam_channel::{unbounded, Receiver, RecvTimeoutError, Sender};

use crate::graph::channels::capacity_of;
use crate::graph::Graph;
use crate::observe::status::{StageReport, StageStatus};
use crate::run::runner::{self, Host, Ports};
use crate::run::supervisor::{Progress, RunOptions, RunSummary};
use crate::stage::spec::BuildContext;
use crate::stage::StageImpl;
use crate::transport::inproc::{self as chan, Link};
use crate::transport::queue::Queue;
use crate::transport::{Bell, InLink, InPort, OutLink, OutPort};

/// Asks the graph to stop when dropped: on a stage thread's every way out but success.
struct StopOnFailure;

impl Drop for StopOnFailure {
    fn drop(&mut self) {
        crate::os::signals::request_stop();
    }
}

struct ThreadHost {
    status: Sender<StageStatus>,
}

impl Host for ThreadHost {
    fn status(&mut self, status: &StageStatus) {
        let _ = self.status.send(*status);
    }

    // Threads are never restarted, so every end of stream is seen on its channel.
    fn upstream_finished(&mut self, _port: usize) -> bool {
        false
    }

    // The stage's own thread only: a pool its libraries run (OpenCV's) is not counted.
    fn cpu_ns(&self) -> u64 {
        crate::os::clock::thread_cpu_ns()
    }
}

pub fn run_threads(graph: &Graph, opts: &RunOptions, progress: Progress) -> Result<RunSummary, String> {
    crate::os::durable::set_interval(graph.sync_s);
    crate::stage::spec::remove_scratch(&opts.out_dir);
    let result = run_stages(graph, opts, progress);
    crate::stage::spec::remove_scratch(&opts.out_dir);
    result
}

fn run_stages(graph: &Graph, opts: &RunOptions, progress: Progress) -> Result<RunSummary, String> {
    crate::os::signals::install();
    let started = Instant::now();
    let (health, table) = crate::observe::feed::HealthFeed::threads(graph.stage_names());
    let imps = build_all(graph, opts, &health)?;
    let bells: Vec<chan::Bell> = (0..graph.stages.len())
        .map(|_| crate::os::wait::EventFd::new().map(std::sync::Arc::new))
        .collect::<Result<_, _>>()
        .map_err(String::from)?;
    let (mut inputs, outputs) = wire(graph, &imps, &bells);
    let (status_tx, status_rx) = unbounded();
    // The first stage to fail is the run's failure; those after it are mostly its echo.
    let first_failure = FirstFailure::default();
    let mut handles = Vec::with_capacity(imps.len());
    for (s, (imp, outs)) in imps.into_iter().zip(outputs).enumerate() {
        let ins: Vec<_> = inputs[s].drain(..).map(|i| i.expect("validated graphs connect every input")).collect();
        let ports = (ins, outs, bells[s].clone());
        handles.push(spawn(graph, s, imp, ports, ThreadHost { status: status_tx.clone() }, first_failure.clone())?);
    }
    drop(status_tx);
    watch(&status_rx, &table, started, progress);
    let (reports, failure) = join_all(handles, graph);
    let failure = first_failure.lock().ok().and_then(|f| f.clone()).or(failure);
    let interrupted = failure.is_none() && crate::os::signals::stop_requested();
    Ok(RunSummary {
        reports,
        restarts: Vec::new(),
        watchdog: Vec::new(),
        interrupted,
        failure,
        wall_s: started.elapsed().as_secs_f64(),
        links: Vec::new(),
    })
}

/// The first failure of any stage thread, shared by them all.
type FirstFailure = std::sync::Arc<std::sync::Mutex<Option<String>>>;

/// A thread's ports before it makes them: its inputs with their queues, its outputs, its bell.
type ThreadPorts = (Vec<(chan::In, Queue)>, Vec<chan::Out>, chan::Bell);

/// Every stage built from its parameters, in the graph's order.
fn build_all(
    graph: &Graph,
    opts: &RunOptions,
    health: &crate::observe::feed::HealthFeed,
) -> Result<Vec<StageImpl>, String> {
    let build = |decl: &crate::graph::StageDecl| {
        (decl.kind.build)(&BuildContext {
            stage: &decl.name,
            params: &decl.params,
            out_dir: &opts.out_dir,
            attempt: 0,
            resume: 0,
            health,
        })
        .map_err(|e| format!("stage `{}`: {}", decl.name, e.message))
    };
    graph.stages.iter().map(build).collect()
}

/// One queue per consumer input; its receiving end goes to the consumer, a clone of both
/// ends to the producer. Each thread makes its ports from these: the transport's enums hold
/// iceoryx2's ports too, which are not `Send`.
fn wire(
    graph: &Graph,
    imps: &[StageImpl],
    bells: &[chan::Bell],
) -> (Vec<Vec<Option<(chan::In, Queue)>>>, Vec<Vec<chan::Out>>) {
    let mut inputs: Vec<Vec<Option<(chan::In, Queue)>>> =
        graph.stages.iter().map(|s| (0..s.inputs.len()).map(|_| None).collect()).collect();
    let mut outputs: Vec<Vec<chan::Out>> = Vec::with_capacity(graph.stages.len());
    for (s, decl) in graph.stages.iter().enumerate() {
        let mut ports = Vec::new();
        for (p, port) in decl.kind.outputs.iter().enumerate() {
            let mut links = Vec::new();
            for c in graph.consumers(s, p) {
                let (tx, rx) = chan::queue(c.queue.depth);
                links.push(Link { tx, rx: rx.clone(), policy: c.queue.policy, bell: bells[c.stage].clone() });
                inputs[c.stage][c.port] = Some((chan::In::new(rx), c.queue));
            }
            let capacity = port.msg.fixed_size.unwrap_or_else(|| capacity_of(&imps[s], p));
            ports.push(chan::Out::new(capacity, links));
        }
        outputs.push(ports);
    }
    (inputs, outputs)
}

/// Stage `s`'s thread. A stage that fails stops the graph, as the supervisor does with
/// processes: the sources end, and the rest drain and finish on what they have.
fn spawn(
    graph: &Graph,
    s: usize,
    imp: StageImpl,
    (ins, outs, bell): ThreadPorts,
    mut host: ThreadHost,
    first_failure: FirstFailure,
) -> Result<std::thread::JoinHandle<Result<StageReport, String>>, String> {
    let name = graph.stages[s].name.clone();
    std::thread::Builder::new()
        .name(format!("stage:{name}"))
        .spawn(move || {
            let failed = StopOnFailure;
            let ins = ins.into_iter().map(|(i, q)| (InPort::new(InLink::Inproc(i)), q)).collect();
            let outs = outs.into_iter().map(|o| OutPort::new(OutLink::Inproc(o))).collect();
            // Threads are never restarted: a failed one ends its streams.
            let ports = Ports::new(ins, outs, Bell::Inproc(bell), true);
            let result =
                runner::run(s as u32, &name, imp, ports, &mut host).map_err(|e| format!("stage `{name}`: {e}"));
            match &result {
                Ok(_) => std::mem::forget(failed),
                Err(e) => {
                    eprintln!("posewatch: {e}");
                    first_failure.lock().map(|mut f| f.get_or_insert_with(|| e.clone()).clone()).ok();
                }
            }
            result
        })
        .map_err(|e| format!("cannot start a thread: {e}"))
}

/// Every thread's report, in the graph's order, and the first failure among them; a thread
/// that failed or panicked has a report that says so.
fn join_all(
    handles: Vec<std::thread::JoinHandle<Result<StageReport, String>>>,
    graph: &Graph,
) -> (Vec<StageReport>, Option<String>) {
    let mut reports = Vec::new();
    let mut failure = None;
    for (h, decl) in handles.into_iter().zip(&graph.stages) {
        let why = match h.join() {
            Ok(Ok(r)) => {
                reports.push(r);
                continue;
            }
            Ok(Err(e)) => e,
            Err(_) => format!("stage `{}` panicked", decl.name),
        };
        reports.push(StageReport { stage: decl.name.clone(), ended: Some(why.clone()), ..Default::default() });
        failure = failure.or(Some(why));
    }
    (reports, failure)
}

/// Shows progress once a second until every stage thread has ended, and keeps the run's
/// health (threads are never restarted: a stage's health is its latest status). Each thread
/// holds a sender of `status` until it ends (or unwinds), so the channel's disconnection is
/// the end: the wait has the next progress line as its only deadline.
fn watch(
    status: &Receiver<StageStatus>,
    health: &std::sync::Mutex<Vec<crate::observe::health::StageHealth>>,
    started: Instant,
    progress: Progress,
) {
    let n = health.lock().map_or(0, |h| h.len());
    let mut latest: Vec<StageStatus> = (0..n).map(|i| StageStatus { stage: i as u32, ..Default::default() }).collect();
    let mut next = Instant::now() + Duration::from_secs(1);
    loop {
        match status.recv_deadline(next) {
            Ok(s) => {
                if let Some(slot) = latest.get_mut(s.stage as usize) {
                    *slot = s;
                }
                if let Some(h) = health.lock().ok().as_mut().and_then(|h| h.get_mut(s.stage as usize)) {
                    h.status = s;
                    h.state = if s.finished != 0 {
                        crate::observe::health::FINISHED
                    } else {
                        crate::observe::health::RUNNING
                    };
                }
            }
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => return,
        }
        // Looked at after every status too: a steady stream of them never times out.
        if Instant::now() >= next {
            next = Instant::now() + Duration::from_secs(1);
            progress(started.elapsed().as_secs_f64(), &latest);
        }
    }
}
