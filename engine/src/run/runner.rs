//! The loop every stage runs, whatever the transport: take a message, call the stage, stamp
//! and count, sleep on the doorbell when there is nothing to do, pass end of stream on.
//! A stage sleeps in one place, its [`Waiter`]: on its doorbell (a worker), on its next
//! deadline or a link's descriptor (a source), and never with a timeout to look around.

use crate::error::StageError;
use crate::message::Header;
use crate::observe::latency::{EndToEnd, Latency};
use crate::observe::status::{StageReport, StageStatus};
use crate::os::clock::monotonic_ns;
use crate::os::signals::stop_requested;
use crate::os::wait::Waiter;
use crate::recovery::ledger::{Arrival, Ledger};
use crate::stage::{Input, Outputs, Poll, Source, StageImpl, Worker};
use crate::transport::queue::Queue;
use crate::transport::{Bell, InPort, OutPort};

const STATUS_PERIOD_NS: u64 = 500_000_000;

pub struct Ports {
    pub inputs: Vec<(InPort, Queue)>,
    pub outputs: Vec<OutPort>,
    pub bell: Bell,
    /// Whether a stage that fails (an error, a panic) still ends its outputs' streams, so
    /// that its consumers finish on what they have. Not when a restart will follow: the
    /// restarted stage carries the streams on.
    pub end_on_failure: bool,
    /// The stage's counts that outlive it, for a restart to carry on from (process runs).
    pub progress: Option<crate::recovery::resume::Progress>,
    /// Which life of the stage this is: 0 the first, n after its n-th restart (when
    /// `progress` holds what the earlier lives did).
    pub attempt: u32,
    /// A journaled worker's record of its inputs (see [`crate::recovery::journal`]).
    pub journal: Option<crate::recovery::journal::Journal>,
    ended: bool,
}

impl Ports {
    pub fn new(inputs: Vec<(InPort, Queue)>, outputs: Vec<OutPort>, bell: Bell, end_on_failure: bool) -> Ports {
        Ports { inputs, outputs, bell, end_on_failure, progress: None, attempt: 0, journal: None, ended: false }
    }

    /// What the earlier lives of this stage left, if this life follows a restart.
    fn earlier(&self) -> Option<&crate::recovery::resume::Progress> {
        self.progress.as_ref().filter(|_| self.attempt > 0)
    }

    fn end(&mut self) -> Result<(), StageError> {
        self.ended = true;
        for out in &mut self.outputs {
            out.send_end()?;
        }
        Ok(())
    }
}

/// The guard on every way out of a stage: whatever ends it, error and panic included, its
/// consumers are told that its streams have ended (unless a restart carries them on).
impl Drop for Ports {
    fn drop(&mut self) {
        if !self.ended && self.end_on_failure {
            let _ = self.end();
        }
    }
}

/// What the runner needs from its host (a stage process, or a thread of an in-process run).
pub trait Host {
    /// Live counters, about twice a second.
    fn status(&mut self, status: &StageStatus);
    /// Whether the producer of input `port` is gone for good (finished, or failed with no
    /// restart to come), as the supervisor, who saw it end, has said. Its end of stream may
    /// never reach us: sent before this life subscribed (after a restart), or never sent (a
    /// stage killed outright). The supervisor rings our doorbell when it says so.
    fn upstream_finished(&mut self, port: usize) -> bool;
    /// The CPU time this stage has used: its process's, or its thread's in an in-process run.
    fn cpu_ns(&self) -> u64;
    /// The most memory the stage has held at once, MB, where it is its own process (a
    /// thread shares its process's with every other stage, so has none of its own).
    fn peak_rss_mb(&self) -> Option<f64> {
        None
    }
}

struct Counters {
    stage: u32,
    status: StageStatus,
    process: Latency,
    transport: Latency,
    /// From capture until each frame is done here: its first message sent, or, at a stage
    /// without outputs, the frame taken. Every worker measures it; the front end reports the
    /// graph's ends. A frame held back (deferred) counts when it is sent.
    end_to_end: EndToEnd,
    last_status_ns: u64,
    /// When the status's percentiles were last worked out.
    p99_at_ns: u64,
    /// `status.processed` as the last status sent had it.
    sent_processed: u64,
    /// When the run loop began.
    started_ns: u64,
    /// Inputs of an earlier life given back to the stage after a restart.
    restored: u64,
    /// One per input.
    ledgers: Vec<Ledger>,
    /// A restarted source's frames or records not sent (see `run_source`).
    source_restart_cost: u64,
    /// How long the worker's last word took, once every input had ended (ns).
    finish_ns: u64,
}

impl Counters {
    fn new(stage: u32, ports: &mut Ports) -> Self {
        let ledgers = match ports.earlier() {
            Some(p) => ports
                .inputs
                .iter()
                .enumerate()
                .map(|(i, (_, q))| Ledger::after_restart(q.policy, p.seen(i), p.seen_origin(i)))
                .collect(),
            None => ports.inputs.iter().map(|(_, q)| Ledger::new(q.policy)).collect(),
        };
        let sent: Vec<u64> =
            ports.earlier().map(|p| (0..ports.outputs.len()).map(|k| p.port_sent(k)).collect()).unwrap_or_default();
        let mut status = StageStatus { stage, attempt: ports.attempt, ..Default::default() };
        for (k, (out, n)) in ports.outputs.iter_mut().zip(sent).enumerate() {
            out.carry_on_from(n);
            status.port_sent[k.min(crate::observe::status::STATUS_PORTS - 1)] += n;
        }
        if let Some(p) = ports.earlier() {
            for k in 0..ports.inputs.len().min(crate::observe::status::STATUS_PORTS) {
                status.input_seen[k] = p.seen(k);
            }
        }
        Counters {
            stage,
            status,
            process: Latency::new(),
            transport: Latency::new(),
            end_to_end: EndToEnd::default(),
            last_status_ns: 0,
            p99_at_ns: 0,
            sent_processed: 0,
            started_ns: monotonic_ns(),
            restored: 0,
            ledgers,
            source_restart_cost: 0,
            finish_ns: 0,
        }
    }

    /// Input `i` took the message `header` at `t_in`: the status says so, and the hop to it
    /// is timed.
    fn taken(&mut self, i: usize, header: &Header, t_in: u64) {
        if let Some(seen) = self.status.input_seen.get_mut(i) {
            *seen = header.port_seq;
        }
        if let Some(prev) = header.hops().last() {
            self.transport.record_ns(t_in.saturating_sub(prev.t_out_ns));
        }
    }

    fn processed_in(&mut self, ns: u64) {
        self.process.record_ns(ns);
        self.status.process_ns += ns;
    }

    /// The status's loss counts: the inputs' ledgers summed, and a source's own cost.
    fn sum_losses(&mut self) {
        let sum =
            |f: fn(&crate::observe::status::InputReport) -> u64| self.ledgers.iter().map(|l| f(&l.counts)).sum::<u64>();
        (self.status.skipped, self.status.lost) = (sum(|c| c.skipped), sum(|c| c.lost));
        self.status.restart_cost = self.source_restart_cost + sum(|c| c.restart_cost);
    }

    fn tick(&mut self, host: &mut dyn Host) {
        let now = monotonic_ns();
        if now - self.last_status_ns >= STATUS_PERIOD_NS {
            self.send_status(host, now);
        }
    }

    /// Before sleeping with no deadline: the status as it is, if it changed since the last
    /// one, so that the supervisor's watchdog never judges a stage by a count it has passed.
    fn settle(&mut self, host: &mut dyn Host) {
        if self.status.processed != self.sent_processed {
            self.send_status(host, monotonic_ns());
        }
    }

    fn send_status(&mut self, host: &mut dyn Host, now: u64) {
        // A histogram's percentile walks its buckets (tens of µs): at the status's period,
        // not with every status `settle` sends.
        if now - self.p99_at_ns >= STATUS_PERIOD_NS {
            self.p99_at_ns = now;
            (self.status.process_p99_ns, self.status.end_to_end_p99_ns) =
                (self.process.quantile_ns(0.99), self.end_to_end.latency.quantile_ns(0.99));
        }
        self.last_status_ns = now;
        self.sent_processed = self.status.processed;
        self.publish(host);
    }

    /// The status with its sums brought up to date, to the supervisor.
    fn publish(&mut self, host: &mut dyn Host) {
        self.sum_losses();
        (self.status.end_to_end_ns, self.status.end_to_end_count) = (self.end_to_end.sum_ns, self.end_to_end.count());
        host.status(&self.status);
    }

    fn count_sent(&mut self, port_sent: [u64; crate::observe::status::STATUS_PORTS]) {
        for (total, n) in self.status.port_sent.iter_mut().zip(port_sent) {
            *total += n;
        }
    }

    fn report(&mut self, name: &str, host: &mut dyn Host) -> StageReport {
        self.status.finished = 1;
        (self.status.process_p99_ns, self.status.end_to_end_p99_ns) =
            (self.process.quantile_ns(0.99), self.end_to_end.latency.quantile_ns(0.99));
        self.publish(host);
        StageReport {
            stage: name.to_string(),
            processed: self.status.processed,
            sent: self.status.sent,
            skipped: self.status.skipped,
            lost: self.status.lost,
            restart_cost: self.status.restart_cost,
            inputs: self.ledgers.iter().map(|l| l.counts.clone()).collect(),
            process: self.process.quantiles(),
            transport: self.transport.quantiles(),
            end_to_end: Some(self.end_to_end.latency.quantiles()).filter(|q| q.count > 0),
            within_period: self.end_to_end.within_period,
            period_ms: self.end_to_end.period_ns as f64 / 1e6,
            settled: self.end_to_end.settled.as_ref().map(|s| crate::observe::status::SettledReport {
                after_s: s.since_ns.saturating_sub(self.started_ns) as f64 * 1e-9,
                end_to_end: s.latency.quantiles(),
                within_period: s.within_period,
            }),
            cpu_s: host.cpu_ns() as f64 * 1e-9,
            finish_s: self.finish_ns as f64 * 1e-9,
            peak_rss_mb: host.peak_rss_mb(),
            counters: Default::default(),
            summary: None,
            ended: None,
        }
    }
}

pub fn run(
    stage: u32,
    name: &str,
    imp: StageImpl,
    mut ports: Ports,
    host: &mut dyn Host,
) -> Result<StageReport, StageError> {
    let mut counters = Counters::new(stage, &mut ports);
    let kill_after = kill_after_send(name, ports.attempt);
    let (own, summary) = match imp {
        StageImpl::Source(mut s) => {
            run_source(s.as_mut(), &mut ports, &mut counters, host, kill_after)?;
            (s.counters(), s.summary())
        }
        StageImpl::Worker(mut w) => {
            run_worker(w.as_mut(), &mut ports, &mut counters, host, kill_after)?;
            (w.counters(), w.summary())
        }
    };
    ports.end()?;
    crate::os::durable::sync_now();
    let mut report = counters.report(name, host);
    report.counters = own.into_iter().map(|(k, v)| (k.to_string(), v)).collect();
    if counters.restored > 0 {
        report.counters.insert("restored".into(), counters.restored);
    }
    report.summary = summary;
    Ok(report)
}

/// The environment variable that opens, for a test, the one window in which a source's
/// message can be sent twice: `STAGE:SEQ` kills STAGE's first life (SIGKILL) right after it
/// sends frame or record SEQ and before it stores that it has (`tests/faults.rs`). The
/// restarted source sends SEQ again, and its consumers' ledgers drop the repeat. A worker
/// named too (`capture:200,detect:200`) is killed once it has sent what frame SEQ gave and
/// stored that it has: the two restarted together.
pub const KILL_AFTER_SEND: &str = "POSEWATCH_KILL_AFTER_SEND";

/// The source sequence number (a frame or record) after which to kill this life, source or
/// worker, if [`KILL_AFTER_SEND`] names it.
/// Only in a build with the `test-hooks` feature (which `cargo test` turns on through the
/// root package's dev-dependencies): a release build ignores the variable, so nothing in a
/// flight's environment can kill its stages.
#[cfg(feature = "test-hooks")]
fn kill_after_send(name: &str, attempt: u32) -> Option<u64> {
    let value = std::env::var(KILL_AFTER_SEND).ok().filter(|_| attempt == 0)?;
    value
        .split(',')
        .filter_map(|one| one.split_once(':'))
        .find(|(stage, _)| *stage == name)
        .and_then(|(_, seq)| seq.parse().ok())
}

#[cfg(not(feature = "test-hooks"))]
fn kill_after_send(_name: &str, _attempt: u32) -> Option<u64> {
    None
}

fn run_source(
    source: &mut dyn Source,
    ports: &mut Ports,
    c: &mut Counters,
    host: &mut dyn Host,
    kill_after: Option<u64>,
) -> Result<(), StageError> {
    let waiter = Waiter::new()?;
    waiter.watch_stop()?;
    // After a restart, the frames or records between the last one sent and the first one
    // this life sends are what the restart cost (none, for a file read on from its mark).
    let mut resumed_from = ports.earlier().map(|p| p.next_seq());
    let origin = Header { period_ns: source.period_ns(), ..Header::default() };
    while !stop_requested() {
        let mut out = Outputs::new(&mut ports.outputs, c.stage, origin, monotonic_ns());
        let poll = source.poll(&mut out)?;
        let sent = out.sent();
        if sent > 0 {
            let seq = out.header.seq;
            if let Some(next) = resumed_from.take() {
                c.source_restart_cost = seq.saturating_sub(next);
            }
            let now = monotonic_ns();
            c.processed_in(now.saturating_sub(out.t_in_ns));
            c.status.processed += 1;
            c.status.sent += sent;
            c.count_sent(out.port_sent);
            if kill_after == Some(seq) {
                // SAFETY: raise has no preconditions; SIGKILL does not return.
                unsafe { libc::raise(libc::SIGKILL) };
            }
            if let Some(p) = &ports.progress {
                p.sent_seq(seq);
                store_sent(p, &ports.outputs);
            }
        }
        c.tick(host);
        match poll {
            Poll::Ready => {}
            Poll::Ended => break,
            Poll::WaitUntil(t) => {
                c.settle(host);
                waiter.wait(Some(t), None)?;
            }
            Poll::WaitReadable { fd, until_ns } => {
                c.settle(host);
                waiter.wait(until_ns, Some(fd))?;
            }
        }
    }
    Ok(())
}

/// Each output's count of messages so far, for a restarted life to number on from.
fn store_sent(progress: &crate::recovery::resume::Progress, outputs: &[OutPort]) {
    for (k, out) in outputs.iter().enumerate() {
        progress.set_port_sent(k, out.sent());
    }
}

fn run_worker(
    worker: &mut dyn Worker,
    ports: &mut Ports,
    c: &mut Counters,
    host: &mut dyn Host,
    kill_after: Option<u64>,
) -> Result<(), StageError> {
    restore_journal(worker, ports, c)?;
    let waiter = Waiter::new()?;
    waiter.watch(ports.bell.fd())?;
    let mut ended = vec![false; ports.inputs.len()];
    // Producers seen finished before the current pass: an input of theirs that is then empty
    // has ended, even if its end of stream went out before we subscribed (after a restart).
    let mut producer_done = vec![false; ports.inputs.len()];
    while !ended.iter().all(|e| *e) {
        let mut got = false;
        for (i, (input, queue)) in ports.inputs.iter_mut().enumerate() {
            if ended[i] {
                continue;
            }
            let (msg, passed_over) = input.recv_policy(queue.policy)?;
            let Some(msg) = msg else {
                // Empty, and its producer gone (a thread that failed) or finished: ended.
                ended[i] |= producer_done[i] || input.closed();
                continue;
            };
            got = true;
            if msg.header().is_end() {
                c.ledgers[i].ended(msg.header().port_seq, passed_over);
                ended[i] = true;
                continue;
            }
            let header = msg.header();
            if c.ledgers[i].arrived(header, passed_over) == Arrival::Repeat {
                continue;
            }
            if let Some(journal) = ports.journal.as_mut() {
                journal.record(i, msg.payload())?;
            }
            let t_in = monotonic_ns();
            c.taken(i, header, t_in);
            let mut out = Outputs::new(&mut ports.outputs, c.stage, *header, t_in).timed(&mut c.end_to_end);
            worker.process(&Input { port: i, header, payload: msg.payload() }, &mut out)?;
            let (sent, port_sent) = (out.sent(), out.port_sent);
            let t_done = monotonic_ns();
            c.processed_in(t_done.saturating_sub(t_in));
            if i == 0 && ports.outputs.is_empty() {
                // A sink: the frame's journey ends when it is taken.
                c.end_to_end.done(header, t_done);
            }
            c.status.processed += 1;
            c.status.sent += sent;
            c.count_sent(port_sent);
            if let Some(p) = &ports.progress {
                p.set_seen(i, header.port_seq, c.ledgers[i].last_origin());
                if sent > 0 {
                    store_sent(p, &ports.outputs);
                }
            }
            if kill_after == Some(header.seq) {
                // SAFETY: raise has no preconditions; SIGKILL does not return.
                unsafe { libc::raise(libc::SIGKILL) };
            }
        }
        c.tick(host);
        if !got && !ended.iter().all(|e| *e) {
            for (i, done) in producer_done.iter_mut().enumerate() {
                *done = !ended[i] && host.upstream_finished(i);
            }
            // A ring the drain finds is for a message sent since the inputs were looked at.
            if !producer_done.iter().any(|d| *d) && !ports.bell.drain()? {
                c.settle(host);
                waiter.wait(None, None)?;
                ports.bell.drain()?;
            }
        }
    }
    finish_worker(worker, ports, c)
}

/// What a journaled worker took before it was restarted, given back to it first.
fn restore_journal(worker: &mut dyn Worker, ports: &mut Ports, c: &mut Counters) -> Result<(), StageError> {
    if let Some(journal) = ports.journal.as_mut() {
        let earlier = journal.take_earlier();
        for (port, payload) in crate::recovery::journal::records(&earlier) {
            worker.restore(port, payload)?;
            c.restored += 1;
        }
    }
    Ok(())
}

/// Every input ended: the worker's last word, and its counts.
fn finish_worker(worker: &mut dyn Worker, ports: &mut Ports, c: &mut Counters) -> Result<(), StageError> {
    let t0 = monotonic_ns();
    let mut out = Outputs::new(&mut ports.outputs, c.stage, Header::default(), t0).timed(&mut c.end_to_end);
    worker.finish(&mut out)?;
    c.finish_ns = monotonic_ns().saturating_sub(t0);
    let (sent, port_sent) = (out.sent(), out.port_sent);
    c.status.sent += sent;
    c.count_sent(port_sent);
    if let Some(p) = &ports.progress {
        store_sent(p, &ports.outputs);
    }
    Ok(())
}
