//! One OS process per stage: the supervisor starts them (consumers before producers, so no
//! message is sent before its reader exists), watches them, restarts a crashed one by its
//! policy, stops them all on Ctrl-C or SIGTERM, and cleans up iceoryx2's shared memory after
//! every exit, so that nothing of a run is left in /dev/shm or its state folder.

use std::io::{BufRead, BufReader};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use crate::error::{ErrorKind, StageError};
use crate::graph::channels::{capacity_of, channel_specs, input_spec};
use crate::graph::{Graph, RestartMode};
use crate::link::host::HostLink;
use crate::observe::board::HealthBoard;
use crate::observe::status::{StageReport, StageStatus};
use crate::os::clock::monotonic_ns;
use crate::os::signals::{stop_now, stop_requested};
use crate::os::wait::Waiter;
use crate::run::runner::{self, Host, Ports};
use crate::stage::spec::BuildContext;
use crate::stage::StageImpl;
use crate::transport::ipc::{self, bell_name};
use crate::transport::state::{iceoryx_root, make_state_dir, sweep_prefix};
use crate::transport::{Bell, InLink, InPort, OutLink, OutPort};

/// What a stage process writes on its stdout once its ports are open.
const READY: &str = "posewatch-stage-ready";
const READY_TIMEOUT: Duration = Duration::from_secs(60);
const STATUS_SERVICE: &str = "posewatch/status";

#[derive(Debug, Clone)]
pub struct RunOptions {
    pub out_dir: PathBuf,
    /// `--set` arguments as given, passed on to every stage process.
    pub overrides: Vec<String>,
    /// How long stages get to finish after a stop request before they are killed.
    pub grace: Duration,
}

/// What the supervisor passes to a stage process on its command line.
#[derive(Debug, Clone)]
pub struct StageArgs {
    pub graph: PathBuf,
    pub stage: String,
    pub prefix: String,
    pub state_dir: PathBuf,
    pub out_dir: PathBuf,
    pub overrides: Vec<String>,
    /// 0 for the first start, n for the n-th restart.
    pub attempt: u32,
    /// The host whose part of the graph it belongs to, in a graph of several.
    pub host: Option<String>,
}

/// The restarts of one stage.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct Restarts {
    pub stage: String,
    /// What each restart cost, in order: the messages the stage never processed because of
    /// it (held when it died, or sent while it was down; a source's frames not sent).
    pub cost: Vec<u64>,
}

#[derive(Debug, Clone, Default)]
pub struct RunSummary {
    /// One per stage, in the graph's order; a stage that left no report has one that says why.
    pub reports: Vec<StageReport>,
    pub restarts: Vec<Restarts>,
    /// Stages the watchdog killed, and how often.
    pub watchdog: Vec<(String, u32)>,
    /// The run was stopped by a signal rather than by the end of its input.
    pub interrupted: bool,
    /// Why the graph stopped early, if a stage failed for good.
    pub failure: Option<String>,
    pub wall_s: f64,
    /// What the host's link carried to and from the other hosts, port by port.
    pub links: Vec<crate::observe::health::LinkReport>,
}

/// Live progress, as the supervisor sees it: the latest status of every stage.
pub type Progress<'a> = &'a mut dyn FnMut(f64, &[StageStatus]);

struct Running {
    child: Child,
    /// Readable once the child has exited: what the supervisor's waiter watches. Dropped
    /// once the child is reaped for good, since it stays readable.
    pidfd: Option<std::os::fd::OwnedFd>,
    restarts: u32,
    finished: bool,
    /// How the stage ended, if not by itself with success.
    ended: Option<String>,
    /// Its messages processed when it last made progress, and since when a message has
    /// been waiting with none of it processed (see [`hung`]).
    progress: (u64, Option<Instant>),
    watchdog: u32,
    /// What each restart cost, as its next life counted it (see [`Restarts::cost`]).
    cost: Vec<u64>,
    /// A restarted life not yet ready: its first stdout line to come, and since when.
    starting: Option<(Ready, Instant)>,
}

impl Running {
    fn new(child: Child, waiter: &Waiter) -> Result<Running, String> {
        let pidfd = watch_child(&child, waiter)?;
        Ok(Running {
            child,
            pidfd: Some(pidfd),
            restarts: 0,
            finished: false,
            ended: None,
            progress: (0, None),
            watchdog: 0,
            cost: Vec::new(),
            starting: None,
        })
    }

    /// Why a restarted life will not start, once that is known: it wrote something other
    /// than [`READY`] (it failed), or it has not been ready for [`READY_TIMEOUT`].
    fn failed_to_start(&mut self) -> Option<String> {
        let (ready, since) = self.starting.as_ref()?;
        let why = match ready.try_recv() {
            Ok(Some(line)) if line == READY => None,
            Err(std::sync::mpsc::TryRecvError::Empty) if since.elapsed() < READY_TIMEOUT => return None,
            Err(std::sync::mpsc::TryRecvError::Empty) => {
                Some(format!("did not open its ports within {READY_TIMEOUT:?}"))
            }
            _ => Some("failed to start".to_string()),
        };
        self.starting = None;
        why
    }

    /// Why a restarted life that has exited never became ready, if it did not. Its first
    /// line may still be on its way from the reader thread when the exit is seen (a stage
    /// that fails at once, on a loaded machine), so it is waited for, briefly: the pipe is
    /// whole by now.
    fn exited_before_ready(&mut self) -> Option<String> {
        let (ready, _) = self.starting.take()?;
        match ready.recv_timeout(Duration::from_millis(500)) {
            Ok(Some(line)) if line == READY => None,
            _ => Some("failed to start".to_string()),
        }
    }

    /// The stage is gone for good: its exit is no longer news.
    fn gone(&mut self) {
        self.finished = true;
        self.pidfd = None;
    }

    /// A status from the life after restart n carries what restart n cost.
    fn heard(&mut self, status: &StageStatus) {
        if let Some(cost) = (status.attempt as usize).checked_sub(1).and_then(|n| self.cost.get_mut(n)) {
            *cost = status.restart_cost;
        }
    }
}

/// A pidfd for the child, watched by the supervisor's waiter.
fn watch_child(child: &Child, waiter: &Waiter) -> Result<std::os::fd::OwnedFd, String> {
    use std::os::fd::{AsRawFd, FromRawFd};
    // SAFETY: pidfd_open on our own child, not yet reaped; the descriptor is owned at once.
    let fd = unsafe { libc::syscall(libc::SYS_pidfd_open, child.id() as libc::pid_t, 0) };
    if fd < 0 {
        return Err(format!("pidfd_open: {}", std::io::Error::last_os_error()));
    }
    // SAFETY: a new descriptor, ours alone.
    let fd = unsafe { std::os::fd::OwnedFd::from_raw_fd(fd as i32) };
    waiter.watch(fd.as_raw_fd()).map_err(String::from)?;
    Ok(fd)
}

/// How often the supervisor looks at the stages' statuses when no child has exited: for
/// the progress line and the watchdog, whose 3 s it judges to within this.
const LOOK_PERIOD: Duration = Duration::from_millis(250);

/// The stages here that read an output of `stage`.
fn consumers_of(graph: &Graph, stage: usize) -> Vec<usize> {
    (0..graph.stages.len())
        .filter(|&c| graph.stages[c].here && graph.stages[c].inputs.iter().any(|i| i.from_stage == stage))
        .collect()
}

/// The watchdog: a worker with a message waiting on an input (its producer has sent past
/// the last one it took there) that has processed nothing for `watchdog_s` is hung
/// (stopped, or stuck in a call that never returns); it is killed, and its restart policy
/// takes over. The clock starts when a message is first seen waiting, not at the last
/// progress: a stage that waited idle for its producer is not late.
fn hung(graph: &Graph, i: usize, r: &mut Running, latest: &[StageStatus]) -> bool {
    let decl = &graph.stages[i];
    // A life still starting is judged by READY_TIMEOUT instead.
    if graph.watchdog_s <= 0.0 || decl.inputs.is_empty() || r.finished || r.starting.is_some() {
        return false;
    }
    let processed = latest[i].processed;
    if processed != r.progress.0 {
        r.progress = (processed, None);
        return false;
    }
    let inputs: Vec<(usize, usize, usize)> = decl
        .inputs
        .iter()
        .map(|x| (x.from_stage, x.from_port, graph.stages[x.from_stage].kind.outputs.len()))
        .collect();
    if !input_waiting(&inputs, &latest[i], latest) {
        r.progress.1 = None;
        return false;
    }
    r.progress.1.get_or_insert_with(Instant::now).elapsed().as_secs_f64() > graph.watchdog_s
}

/// Whether a consumer has a message waiting, by the numbers: on some input, its producer
/// has sent past the last message the consumer saw there. Comparing counts, not changes
/// since the consumer's last progress, so that a producer's status arriving after the
/// consumer's (it sent, then said so) is not taken for new input. `inputs`: each input's
/// producer, port and the producer's number of ports. Only the inputs and ports that
/// statuses count one by one are judged.
fn input_waiting(inputs: &[(usize, usize, usize)], consumer: &StageStatus, latest: &[StageStatus]) -> bool {
    use crate::observe::status::STATUS_PORTS;
    inputs.iter().take(STATUS_PORTS).enumerate().any(|(k, &(from, port, ports))| {
        let counted_alone = port < STATUS_PORTS - 1 || ports <= STATUS_PORTS;
        counted_alone && latest[from].port_sent[port.min(STATUS_PORTS - 1)] > consumer.input_seen[k]
    })
}

pub fn run_processes(graph: &Graph, opts: &RunOptions, progress: Progress) -> Result<RunSummary, String> {
    crate::os::signals::install();
    crate::transport::state::sweep_stale_runs();
    let prefix = format!("pw{}_{:x}_", std::process::id(), monotonic_ns() & 0xffff_ffff);
    let state_dir = make_state_dir(&prefix)?;
    crate::stage::spec::remove_scratch(&opts.out_dir);
    let result = supervise(graph, opts, &prefix, &state_dir, progress);
    crate::stage::spec::remove_scratch(&opts.out_dir);
    let _ = std::fs::remove_dir_all(&state_dir);
    sweep_prefix(&prefix);
    result
}

fn supervise(
    graph: &Graph,
    opts: &RunOptions,
    prefix: &str,
    state_dir: &Path,
    progress: Progress,
) -> Result<RunSummary, String> {
    let mut s = Supervisor::open(graph, opts, prefix, state_dir)?;
    s.start()?;
    loop {
        s.look(&mut *progress);
        if s.all_done() {
            break;
        }
        s.nap()?;
    }
    Ok(s.summary())
}

type StatusChannel =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<crate::transport::ipc::Svc, StageStatus, ()>;
type StatusSubscriber = iceoryx2::port::subscriber::Subscriber<crate::transport::ipc::Svc, StageStatus, ()>;

/// One run of a graph's processes, from their start to its summary: what the supervisor
/// keeps between its looks at the stages.
struct Supervisor<'g> {
    graph: &'g Graph,
    opts: &'g RunOptions,
    prefix: &'g str,
    state_dir: &'g Path,
    started: Instant,
    config: iceoryx2::config::Config,
    node: iceoryx2::node::Node<crate::transport::ipc::Svc>,
    _status: StatusChannel,
    statuses: StatusSubscriber,
    doors: Doors,
    health: HealthBoard,
    waiter: Waiter,
    running: Vec<Option<Running>>,
    /// The latest status of every stage.
    latest: Vec<StageStatus>,
    link: Option<HostLink>,
    /// The stages of other hosts whose ports the link publishes here: gone when it is done.
    stand_ins: Vec<usize>,
    stand_ins_gone: bool,
    stop: Stopping,
    /// Why the graph stops early, if a stage failed for good.
    failure: Option<String>,
    last_progress: Instant,
    last_health: Instant,
}

/// How far a stop has gone: asked for (by a signal, or by a stage failing for good) with the
/// end of its grace, and whether the stages still running were then killed.
#[derive(Default)]
struct Stopping {
    interrupted: bool,
    deadline: Option<Instant>,
    killed: bool,
}

/// Tells the consumers of a stage gone for good, who may never see its end of stream.
struct Doors {
    gone: ipc::GoneBoard,
    bells: Vec<ipc::Ringer>,
}

impl Doors {
    fn say_gone(&self, graph: &Graph, stage: usize) {
        self.gone.set_gone(stage);
        for c in consumers_of(graph, stage) {
            self.bells[c].ring();
        }
    }
}

impl<'g> Supervisor<'g> {
    /// The run's shared memory opened: the status channel, the boards, every stage's bell.
    fn open(graph: &'g Graph, opts: &'g RunOptions, prefix: &'g str, state_dir: &'g Path) -> Result<Self, String> {
        let started = Instant::now();
        let n = graph.stages.len();
        let config = ipc::config(prefix, &iceoryx_root(state_dir)).map_err(String::from)?;
        let node = ipc::node(&config, "supervisor").map_err(String::from)?;
        let status = status_channel(&node, n).map_err(String::from)?;
        let statuses = status.subscriber_builder().create().map_err(|e| format!("status subscriber: {e:?}"))?;
        let gone = ipc::GoneBoard::create(&node, n).map_err(String::from)?;
        let health = HealthBoard::create(&node, n).map_err(String::from)?;
        let bells = graph
            .stages
            .iter()
            .map(|s| ipc::Ringer::open(&node, &bell_name(&s.name)))
            .collect::<Result<_, _>>()
            .map_err(String::from)?;
        let waiter = Waiter::new().map_err(String::from)?;
        waiter.watch_stop().map_err(String::from)?;
        let stand_ins = graph
            .part_of
            .map(|h| crate::graph::plan::ingress(graph, h).iter().map(|w| w.stage).collect())
            .unwrap_or_default();
        Ok(Supervisor {
            graph,
            opts,
            prefix,
            state_dir,
            started,
            config,
            node,
            _status: status,
            statuses,
            doors: Doors { gone, bells },
            health,
            waiter,
            running: (0..n).map(|_| None).collect(),
            latest: (0..n).map(|i| StageStatus { stage: i as u32, ..Default::default() }).collect(),
            link: None,
            stand_ins,
            stand_ins_gone: false,
            stop: Stopping::default(),
            failure: None,
            last_progress: Instant::now(),
            last_health: Instant::now(),
        })
    }

    /// What stage `stage`'s process is started with, for its `attempt`-th life.
    fn args(&self, stage: &str, attempt: u32) -> StageArgs {
        StageArgs {
            graph: self.graph.file.clone(),
            stage: stage.to_string(),
            prefix: self.prefix.to_string(),
            state_dir: self.state_dir.to_path_buf(),
            out_dir: self.opts.out_dir.clone(),
            overrides: self.opts.overrides.clone(),
            attempt,
            host: self.graph.part_of.map(|h| self.graph.hosts[h].name.clone()),
        }
    }

    /// Every stage started, consumers before producers, each waited for until its ports are
    /// open; what started is stopped again if one cannot start.
    fn start(&mut self) -> Result<(), String> {
        let started = self.start_in_order();
        if started.is_err() {
            stop_all(&mut self.running, self.opts.grace);
            ipc::cleanup_dead_nodes(&self.node);
        }
        started
    }

    fn start_in_order(&mut self) -> Result<(), String> {
        // The host's link first: its egress is a consumer that producers here wait for.
        self.link = HostLink::start(self.graph, &self.config, self.opts.grace)?;
        let mut order = self.graph.topological_order();
        order.reverse();
        for i in order.into_iter().filter(|&i| self.graph.runs(i)) {
            let child = start_stage(&self.args(&self.graph.stages[i].name, 0))?;
            self.running[i] = Some(Running::new(child, &self.waiter)?);
        }
        // Then the ingress, which publishes the other hosts' ports to the consumers now up.
        match self.link.as_mut() {
            Some(l) => l.start_ingress(self.graph),
            None => Ok(()),
        }
    }

    /// One look at the run: the statuses taken and shown, a stop heeded, every stage tended.
    fn look(&mut self, progress: &mut dyn FnMut(f64, &[StageStatus])) {
        take_statuses(&self.statuses, &mut self.latest, &mut self.running);
        self.show(progress);
        self.heed_stop();
        for i in 0..self.running.len() {
            self.tend(i);
        }
        if !self.stand_ins_gone && self.link.as_ref().is_some_and(|l| l.ingress_done()) {
            self.stand_ins_gone = true;
            self.stand_ins.iter().for_each(|&i| self.doors.say_gone(self.graph, i));
        }
    }

    /// The progress line once a second, and the health board at its period.
    fn show(&mut self, progress: &mut dyn FnMut(f64, &[StageStatus])) {
        if self.last_progress.elapsed() >= Duration::from_millis(1000) {
            self.last_progress = Instant::now();
            progress(self.started.elapsed().as_secs_f64(), &self.latest);
        }
        if self.last_health.elapsed() >= HEALTH_PERIOD {
            self.last_health = Instant::now();
            self.health.write(&health_of(&self.latest, &self.running));
            if let Some(l) = &self.link {
                self.health.write_links(&l.reports());
            }
        }
    }

    /// The stop ladder: a first request asks every stage to finish within the grace; a
    /// second request, or the grace running out, kills what is still running.
    fn heed_stop(&mut self) {
        if stop_requested() && self.stop.deadline.is_none() {
            self.stop.interrupted = true;
            eprintln!("posewatch: stop requested; stopping stages (grace {:?})", self.opts.grace);
            self.ask_all_to_stop();
            if let Some(l) = &self.link {
                l.stop();
            }
        }
        if stop_now() && !self.stop.killed {
            self.kill_all("asked twice to stop; killing the stages now (what they wrote stays)");
        }
        if self.stop.deadline.is_some_and(|d| Instant::now() > d) && !self.stop.killed {
            self.kill_all("grace period over; killing the stages still running");
        }
    }

    fn ask_all_to_stop(&mut self) {
        signal_all(&self.running, libc::SIGTERM);
        self.stop.deadline = Some(Instant::now() + self.opts.grace);
    }

    fn kill_all(&mut self, why: &str) {
        self.stop.killed = true;
        eprintln!("posewatch: {why}");
        signal_all(&self.running, libc::SIGKILL);
    }

    /// One stage looked after: a restarted life that will not start and a hung stage are
    /// killed; a stage that exited is done with, or restarted by its policy.
    fn tend(&mut self, i: usize) {
        let graph = self.graph;
        let Some(r) = self.running[i].as_mut().filter(|r| !r.finished) else { return };
        if let Some(why) = r.failed_to_start() {
            eprintln!("posewatch: stage `{}`, restarted, {why}", graph.stages[i].name);
            // SAFETY: kill() on a child we spawned and have not reaped; its exit is seen below.
            unsafe { libc::kill(r.child.id() as libc::pid_t, libc::SIGKILL) };
        }
        if self.stop.deadline.is_none() && hung(graph, i, r, &self.latest) {
            r.watchdog += 1;
            eprintln!(
                "posewatch: stage `{}` has made no progress for {:.1} s with input waiting; the watchdog kills it",
                graph.stages[i].name, graph.watchdog_s
            );
            // SAFETY: kill() on a child we spawned and have not reaped; SIGKILL ends a stopped one too.
            unsafe { libc::kill(r.child.id() as libc::pid_t, libc::SIGKILL) };
            r.progress.1 = None;
        }
        let Ok(Some(status)) = r.child.try_wait() else { return };
        if let Some(why) = r.exited_before_ready() {
            eprintln!("posewatch: stage `{}`, restarted, {why}", graph.stages[i].name);
        }
        if status.success() {
            r.gone();
            self.doors.say_gone(graph, i);
        } else {
            self.failed(i, status);
        }
    }

    /// Stage `i` exited in failure: restarted if its policy allows, no stop is under way and
    /// its configuration is not at fault (a restart would fail the same way); otherwise
    /// gone for good, and the rest of the graph stopped.
    fn failed(&mut self, i: usize, status: ExitStatus) {
        let graph = self.graph;
        let (name, policy) = (&graph.stages[i].name, graph.stages[i].restart);
        let cleaned = ipc::cleanup_dead_nodes(&self.node);
        let how = describe_exit(status);
        let stopping = self.stop.deadline.is_some();
        let restarts = self.running[i].as_ref().map_or(0, |r| r.restarts);
        let configured_wrong = status.code().and_then(ErrorKind::of_exit_code) == Some(ErrorKind::Config);
        let may_restart = policy.mode == RestartMode::OnFailure && restarts < policy.max_restarts;
        if !stopping && may_restart && !configured_wrong {
            eprintln!(
                "posewatch: stage `{name}` {how}; cleaned {cleaned} dead node(s); restart {}/{}",
                restarts + 1,
                policy.max_restarts
            );
            match self.restart(i) {
                Ok(()) => return,
                Err(e) => self.failure = Some(format!("stage `{name}` {how} and could not be restarted: {e}")),
            }
        } else if !stopping {
            let why = if configured_wrong && may_restart {
                "a restart would fail the same way".to_string()
            } else if policy.mode == RestartMode::Never {
                "its restart policy is never".to_string()
            } else {
                format!("it was restarted {restarts} times already")
            };
            self.failure = Some(format!("stage `{name}` {how}; the graph stops, since {why}"));
        }
        // Gone for good: its consumers finish on what they have (a stage killed outright
        // could not say so itself), and a failure stops the rest of the graph.
        if let Some(r) = self.running[i].as_mut() {
            r.gone();
            r.ended = Some(how);
        }
        self.doors.say_gone(graph, i);
        if !stopping {
            eprintln!("posewatch: {}", self.failure.as_deref().unwrap_or_default());
            self.ask_all_to_stop();
        }
    }

    /// Stage `i`'s next life. Not waited for until it is ready, as at the start: a
    /// restarted producer waits for its consumers, and one of them may have died with it,
    /// for the next look to restart.
    fn restart(&mut self, i: usize) -> Result<(), String> {
        let Some(r) = self.running[i].as_mut() else { return Err("not running".to_string()) };
        r.restarts += 1;
        r.cost.push(0);
        let attempt = r.restarts;
        let args = self.args(&self.graph.stages[i].name, attempt);
        let (child, ready) = spawn_stage(&args)?;
        let pidfd = watch_child(&child, &self.waiter)?;
        if let Some(r) = self.running[i].as_mut() {
            r.child = child;
            r.pidfd = Some(pidfd);
            r.starting = Some((ready, Instant::now()));
            // The new life starts from its own count; its producers' from now.
            r.progress = (u64::MAX, None);
        }
        Ok(())
    }

    /// Every stage here finished, and the link too (unless the stages had to be killed).
    fn all_done(&self) -> bool {
        self.running.iter().flatten().all(|r| r.finished)
            && self.link.as_ref().is_none_or(|l| l.finished() || self.stop.killed)
    }

    /// Until a child exits, a stop is asked for, or it is time to look again.
    fn nap(&self) -> Result<(), String> {
        let grace_left =
            self.stop.deadline.filter(|_| !self.stop.killed).map(|d| d.saturating_duration_since(Instant::now()));
        let nap = grace_left.map_or(LOOK_PERIOD, |g| g.min(LOOK_PERIOD));
        self.waiter.wait(Some(monotonic_ns() + nap.as_nanos() as u64), None).map_err(String::from)?;
        Ok(())
    }

    /// The run's summary, once every stage is done: the last statuses, as the stages sent
    /// them when they finished, and each stage's report.
    fn summary(mut self) -> RunSummary {
        ipc::cleanup_dead_nodes(&self.node);
        take_statuses(&self.statuses, &mut self.latest, &mut self.running);
        self.health.write(&health_of(&self.latest, &self.running));
        let (restarts, reports, watchdog) = (self.restarts(), self.reports(), self.watchdog_kills());
        let (links, link_failure) = self.link.take().map(|l| l.end()).unwrap_or_default();
        RunSummary {
            reports,
            restarts,
            watchdog,
            interrupted: self.stop.interrupted,
            failure: self.failure.take().or(link_failure),
            wall_s: self.started.elapsed().as_secs_f64(),
            links,
        }
    }

    fn restarts(&self) -> Vec<Restarts> {
        let stages = self.graph.stages.iter().zip(&self.running);
        stages
            .filter_map(|(s, r)| {
                r.as_ref().filter(|r| r.restarts > 0).map(|r| Restarts { stage: s.name.clone(), cost: r.cost.clone() })
            })
            .collect()
    }

    fn watchdog_kills(&self) -> Vec<(String, u32)> {
        let stages = self.graph.stages.iter().zip(&self.running);
        stages
            .filter_map(|(s, r)| r.as_ref().filter(|r| r.watchdog > 0).map(|r| (s.name.clone(), r.watchdog)))
            .collect()
    }

    /// One report per stage, in the graph's order; a stage that left none has one that says why.
    fn reports(&self) -> Vec<StageReport> {
        let graph = self.graph;
        let report = |(i, (s, r)): (usize, (&crate::graph::StageDecl, &Option<Running>))| {
            if !graph.runs(i) {
                let ended = Some(format!("on host {}", graph.hosts[s.host].name));
                return StageReport { stage: s.name.clone(), ended, ..Default::default() };
            }
            StageReport::read(&report_path(self.state_dir, &s.name)).unwrap_or_else(|e| {
                let how = r.as_ref().and_then(|r| r.ended.clone()).unwrap_or_else(|| format!("left no report ({e})"));
                StageReport { stage: s.name.clone(), ended: Some(how), ..Default::default() }
            })
        };
        graph.stages.iter().zip(&self.running).enumerate().map(report).collect()
    }
}

/// How often the supervisor writes the run's health: a live view's refresh.
const HEALTH_PERIOD: Duration = Duration::from_millis(500);

/// Each stage's health from its latest status and what the supervisor saw of it.
fn health_of(latest: &[StageStatus], running: &[Option<Running>]) -> Vec<crate::observe::health::StageHealth> {
    use crate::observe::health::{StageHealth, ENDED, FINISHED, RUNNING};
    latest
        .iter()
        .zip(running)
        .map(|(s, r)| {
            let state = match r {
                Some(r) if r.finished => {
                    if r.ended.is_some() {
                        ENDED
                    } else {
                        FINISHED
                    }
                }
                Some(_) => RUNNING,
                None => ENDED,
            };
            let (restarts, watchdog_kills) = r.as_ref().map_or((0, 0), |r| (r.restarts, r.watchdog));
            StageHealth { status: *s, restarts, watchdog_kills, state, _pad: 0 }
        })
        .collect()
}

/// Every status waiting: the latest of each stage kept, and each restart's cost noted.
fn take_statuses(
    sub: &iceoryx2::port::subscriber::Subscriber<crate::transport::ipc::Svc, StageStatus, ()>,
    latest: &mut [StageStatus],
    running: &mut [Option<Running>],
) {
    while let Ok(Some(sample)) = sub.receive() {
        let s = *sample.payload();
        if let Some(slot) = latest.get_mut(s.stage as usize) {
            *slot = s;
        }
        if let Some(r) = running.get_mut(s.stage as usize).and_then(|r| r.as_mut()) {
            r.heard(&s);
        }
    }
}

fn describe_exit(status: ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (status.code(), status.signal()) {
        (Some(code), _) => match ErrorKind::of_exit_code(code).filter(|k| *k != ErrorKind::Internal) {
            Some(kind) => format!("exited with status {code} ({})", kind.words()),
            None => format!("exited with status {code}"),
        },
        (None, Some(sig)) => format!("was killed by signal {sig}"),
        _ => "ended".to_string(),
    }
}

fn signal_all(running: &[Option<Running>], signal: libc::c_int) {
    for r in running.iter().flatten().filter(|r| !r.finished) {
        // SAFETY: kill() on a child we spawned and have not reaped.
        unsafe { libc::kill(r.child.id() as libc::pid_t, signal) };
    }
}

fn stop_all(running: &mut [Option<Running>], grace: Duration) {
    signal_all(running, libc::SIGTERM);
    let deadline = Instant::now() + grace;
    for r in running.iter_mut().flatten() {
        // A stage's pidfd turns readable when it exits: wait on it, not on a timer. A stage
        // without one has been reaped already.
        if let Some(fd) = &r.pidfd {
            exited_by(fd, deadline);
        }
        let _ = r.child.kill();
        let _ = r.child.wait();
    }
}

/// Waits until the process behind `pidfd` has exited or `deadline` has passed.
fn exited_by(pidfd: &std::os::fd::OwnedFd, deadline: Instant) {
    use std::os::fd::AsRawFd;
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        let mut poll = libc::pollfd { fd: pidfd.as_raw_fd(), events: libc::POLLIN, revents: 0 };
        // SAFETY: one pollfd of ours, for the call's length. A signal (EINTR) tries again.
        let n = unsafe { libc::poll(&mut poll, 1, left.as_millis().min(i32::MAX as u128) as i32) };
        if n >= 0 || std::io::Error::last_os_error().kind() != std::io::ErrorKind::Interrupted || left.is_zero() {
            return;
        }
    }
}

/// A stage's first line on stdout, once it has written one (None: it closed stdout first).
type Ready = std::sync::mpsc::Receiver<Option<String>>;

/// Starts a stage and waits until it has opened its ports.
fn start_stage(args: &StageArgs) -> Result<Child, String> {
    let (mut child, ready) = spawn_stage(args)?;
    wait_ready(&mut child, &ready, &args.stage)?;
    Ok(child)
}

/// Starts a stage's process; `Ready` gives its first line, and its later ones are passed on.
fn spawn_stage(args: &StageArgs) -> Result<(Child, Ready), String> {
    let exe = std::env::current_exe().map_err(|e| format!("cannot find the posewatch binary: {e}"))?;
    let mut cmd = Command::new(exe);
    cmd.arg("stage").arg(&args.stage);
    // Every life of every stage stamps on the supervisor's one anchor (see clock::wall_us).
    cmd.env(crate::os::clock::WALL_ANCHOR_ENV, crate::os::clock::wall_anchor_ns().to_string());
    cmd.arg("--graph").arg(&args.graph).arg("--prefix").arg(&args.prefix);
    cmd.arg("--state")
        .arg(&args.state_dir)
        .arg("--out")
        .arg(&args.out_dir)
        .arg("--attempt")
        .arg(args.attempt.to_string());
    for o in &args.overrides {
        cmd.arg("--set").arg(o);
    }
    if let Some(h) = &args.host {
        cmd.arg("--host").arg(h);
    }
    cmd.stdin(Stdio::null()).stdout(Stdio::piped()).stderr(Stdio::inherit());
    let supervisor = std::process::id() as libc::pid_t;
    // SAFETY: only async-signal-safe calls between fork and exec.
    unsafe {
        cmd.pre_exec(move || {
            // The stage dies with the supervisor, whatever kills it; and if the supervisor
            // died before that was set, at once.
            libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL);
            if libc::getppid() != supervisor {
                return Err(std::io::Error::other("the supervisor is gone"));
            }
            // Its own process group: a Ctrl-C reaches the supervisor, which stops stages in order.
            libc::setpgid(0, 0);
            Ok(())
        });
    }
    let mut child = cmd.spawn().map_err(|e| format!("cannot start stage `{}`: {e}", args.stage))?;
    let stdout = child.stdout.take().expect("stdout is piped");
    let (tx, rx) = std::sync::mpsc::channel();
    // A thread, because a pipe read has no timeout; it ends when the child closes stdout.
    std::thread::spawn(move || {
        let mut lines = BufReader::new(stdout).lines();
        let first = lines.next();
        let _ = tx.send(first.and_then(|l| l.ok()));
        for line in lines.map_while(Result::ok) {
            println!("{line}");
        }
    });
    Ok((child, rx))
}

fn wait_ready(child: &mut Child, ready: &Ready, stage: &str) -> Result<(), String> {
    match ready.recv_timeout(READY_TIMEOUT) {
        Ok(Some(line)) if line == READY => Ok(()),
        Ok(_) => {
            let status = child.wait().map(describe_exit).unwrap_or_default();
            Err(format!("stage `{stage}` failed to start ({status})"))
        }
        Err(_) => {
            let _ = child.kill();
            let _ = child.wait();
            Err(format!("stage `{stage}` did not open its ports within {READY_TIMEOUT:?}"))
        }
    }
}

fn report_path(state_dir: &Path, stage: &str) -> PathBuf {
    state_dir.join(format!("{stage}.report.json"))
}

fn status_channel(
    node: &iceoryx2::node::Node<crate::transport::ipc::Svc>,
    stages: usize,
) -> Result<
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<crate::transport::ipc::Svc, StageStatus, ()>,
    StageError,
> {
    node.service_builder(
        &iceoryx2::prelude::ServiceName::new(STATUS_SERVICE).map_err(|e| StageError::from(format!("{e:?}")))?,
    )
    .publish_subscribe::<StageStatus>()
    .enable_safe_overflow(true)
    .subscriber_max_buffer_size(4 * stages.max(1))
    .max_publishers(3 * stages.max(1) + 1)
    .max_subscribers(2)
    // iceoryx2's default of 20 would refuse a graph of 20 stages.
    .max_nodes(3 * stages.max(1) + 2)
    .open_or_create()
    .map_err(|e| StageError::from(format!("cannot open status channel: {e:?}")))
}

/// The body of `posewatch stage NAME ...`: one stage in this process, wired by iceoryx2.
/// It fails with the fault's kind, which its exit status carries to the supervisor.
pub fn stage_process(graph: &Graph, args: &StageArgs) -> Result<(), StageError> {
    crate::os::signals::install();
    crate::os::durable::set_interval(graph.sync_s);
    let index = graph
        .stage_index(&args.stage)
        .ok_or_else(|| format!("no stage `{}` in {}", args.stage, graph.file.display()))?;
    let decl = &graph.stages[index];
    let config = ipc::config(&args.prefix, &iceoryx_root(&args.state_dir)).map_err(String::from)?;
    let node = ipc::node(&config, &args.stage).map_err(String::from)?;
    let fail = |e: StageError| e.within(format_args!("stage `{}`", args.stage));

    let mut inputs = Vec::new();
    for (k, input) in decl.inputs.iter().enumerate() {
        let (spec, reader) = input_spec(graph, index, k);
        inputs.push((
            InPort::new(InLink::Ipc(ipc::In::open(&node, &spec, reader, input.queue.depth).map_err(fail)?)),
            input.queue,
        ));
    }
    let bell = Bell::Ipc(ipc::Bell::open(&node, &bell_name(&decl.name)).map_err(fail)?);
    let progress = crate::recovery::resume::Progress::open(
        &args.state_dir.join(format!("{}.progress", decl.name)),
        decl.kind.outputs.len(),
        decl.inputs.len(),
    )?;
    let resume = if args.attempt > 0 && decl.inputs.is_empty() { progress.next_seq() } else { 0 };
    let health =
        crate::observe::feed::HealthFeed::ipc(graph.stage_names(), &args.prefix, iceoryx_root(&args.state_dir));
    let imp = (decl.kind.build)(&BuildContext {
        stage: &decl.name,
        params: &decl.params,
        out_dir: &args.out_dir,
        attempt: args.attempt,
        resume,
        health: &health,
    })
    .map_err(fail)?;
    let mut outputs = Vec::new();
    for (p, port) in decl.kind.outputs.iter().enumerate() {
        let capacity = port.msg.fixed_size.unwrap_or_else(|| capacity_of(&imp, p));
        outputs.push(OutPort::new(OutLink::Ipc(
            ipc::Out::open(&node, &channel_specs(graph, index, p), capacity).map_err(fail)?,
        )));
    }
    let status = status_channel(&node, graph.stages.len()).map_err(fail)?;
    let publisher = status.publisher_builder().create().map_err(|e| format!("status publisher: {e:?}"))?;
    println!("{READY}");
    let producers: Vec<usize> = decl.inputs.iter().map(|i| i.from_stage).collect();
    let gone = ipc::GoneView::open(&node, &producers).map_err(fail)?;
    let mut host = ProcessHost { gone, publisher };
    // A failure that a restart will follow leaves the streams open for the restarted stage.
    let restart_follows = decl.restart.mode == RestartMode::OnFailure && args.attempt < decl.restart.max_restarts;
    let mut ports = Ports::new(inputs, outputs, bell, !restart_follows);
    ports.progress = Some(progress);
    ports.attempt = args.attempt;
    if matches!(&imp, StageImpl::Worker(w) if w.journaled()) {
        // On the output's disk: the state folder is usually tmpfs, and a long flight's
        // journal would grow in memory.
        let dir = crate::stage::spec::scratch_dir_of(&args.out_dir, &decl.name)?;
        ports.journal = Some(crate::recovery::journal::Journal::open(&dir.join("inputs.journal"), args.attempt > 0)?);
    }
    let report = runner::run(index as u32, &decl.name, imp, ports, &mut host).map_err(fail)?;
    report.write(&report_path(&args.state_dir, &decl.name)).map_err(|e| format!("cannot write report: {e}"))?;
    Ok(())
}

struct ProcessHost {
    gone: ipc::GoneView,
    publisher: iceoryx2::port::publisher::Publisher<crate::transport::ipc::Svc, StageStatus, ()>,
}

impl Host for ProcessHost {
    fn status(&mut self, status: &StageStatus) {
        let _ = self.publisher.send_copy(*status);
    }

    fn upstream_finished(&mut self, port: usize) -> bool {
        self.gone.gone(port)
    }

    fn cpu_ns(&self) -> u64 {
        crate::os::clock::process_cpu_ns()
    }

    // Read as the report is written, after the last word: a final pass's peak is in it.
    fn peak_rss_mb(&self) -> Option<f64> {
        Some(crate::os::memory::peak_rss_mb())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The producer's status came after the consumer's: it says 3 sent, the consumer has
    /// seen 3. Nothing waits, whatever the order statuses arrived in; a fourth waits.
    #[test]
    fn a_message_waits_only_if_it_was_sent_past_what_was_seen() {
        let producer = StageStatus { stage: 0, port_sent: [3, 0, 0, 0], ..Default::default() };
        let mut consumer = StageStatus { stage: 1, processed: 3, input_seen: [3, 0, 0, 0], ..Default::default() };
        let latest = |c: &StageStatus| vec![producer, *c];
        assert!(!input_waiting(&[(0, 0, 1)], &consumer, &latest(&consumer)));
        consumer.input_seen[0] = 2;
        assert!(input_waiting(&[(0, 0, 1)], &consumer, &latest(&consumer)));
        // A port the statuses sum with others (the 5th of a producer of 5) is not judged.
        let mut five = producer;
        five.port_sent[3] = 9;
        assert!(!input_waiting(&[(0, 4, 5)], &consumer, &[five, consumer]));
    }
}
