//! The receiving side of a host's link: for every port of another host that this host
//! reads, it asks that host for the port's records (see [`super`]) and publishes each here,
//! in the producer's place, with the producer's own header: the same numbers, so a consumer
//! here counts a gap as it would at home; the same end of stream; the same hops, their times
//! moved onto this host's clock.
//!
//! It is the host's source of those ports: a stop request (Ctrl-C) ends them here, as it
//! ends a camera.

use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, Sender};
use zenoh::query::ConsolidationMode;
use zenoh::Wait;

use super::session::{ASK_TIMEOUT, SILENT};
use super::wire::{self, Record};
use super::{Lane, Reports};
use crate::graph::channels::channel_specs;
use crate::graph::plan::Ingress as Wanted;
use crate::graph::Graph;
use crate::message::Header;
use crate::os::clock::monotonic_ns;
use crate::transport::codec::Codec;
use crate::transport::ipc::{self, ChannelSpec};

/// After an answer with nothing in it (the other host not there yet), ask again after this.
const RETRY: Duration = Duration::from_millis(200);

enum Event {
    /// The answer's bytes as zenoh holds them: shared, not copied on the way here.
    Answer {
        port: usize,
        bytes: zenoh::bytes::ZBytes,
        asked_ns: u64,
        got_ns: u64,
    },
    Done {
        port: usize,
        answers: u32,
    },
}

/// Sends [`Event::Done`] when zenoh drops the question's callback: every answer has come.
struct Done {
    tx: Sender<Event>,
    port: usize,
    answers: AtomicU32,
}

impl Drop for Done {
    fn drop(&mut self) {
        let _ = self.tx.send(Event::Done { port: self.port, answers: self.answers.load(Ordering::Relaxed) });
    }
}

/// The other host's CLOCK_MONOTONIC minus ours, from the answer that came back quickest.
#[derive(Default)]
struct ClockOffset {
    offset_ns: i64,
    /// The round trip of that answer, its holding left out, and when it came.
    best_rtt_ns: u64,
    at: Option<Instant>,
}

impl ClockOffset {
    fn sample(&mut self, asked_ns: u64, got_ns: u64, sent_ns: u64, held_ns: u64) {
        let rtt = got_ns.saturating_sub(asked_ns).saturating_sub(held_ns);
        // A better round trip wins; an old best gives way after 10 s, as clocks drift.
        if self.at.is_none_or(|t| rtt <= self.best_rtt_ns || t.elapsed() > Duration::from_secs(10)) {
            self.offset_ns = sent_ns as i64 - (got_ns - rtt / 2) as i64;
            self.best_rtt_ns = rtt;
            self.at = Some(Instant::now());
        }
    }

    fn here(&self, remote_ns: u64) -> u64 {
        if remote_ns == 0 {
            return 0;
        }
        (remote_ns as i64 - self.offset_ns).max(0) as u64
    }
}

struct Port {
    name: String,
    key: String,
    from: String,
    specs: Vec<ChannelSpec>,
    out: Option<ipc::Out>,
    fixed: Option<usize>,
    codec: Option<Box<dyn Codec>>,
    capacity: usize,
    next: u64,
    run: u64,
    asking: bool,
    ask_after: Option<Instant>,
    heard: Option<Instant>,
    down_since: Option<Instant>,
    ended: bool,
    last_seq: u64,
    messages: u64,
    bytes: u64,
    lost: u64,
    outages: u32,
    down_s: f64,
    /// Batches and records from the other host that could not be read, skipped.
    malformed: u64,
    latency: hdrhistogram::Histogram<u64>,
    report: usize,
}

/// Why a record was not published: the other host's bytes (counted and skipped: nothing a
/// peer sends ends the lane), or this host's shared memory (the lane cannot go on).
enum Fault {
    Peer(String),
    Here(String),
}

pub struct Ingress {
    ports: Vec<Port>,
    session: zenoh::Session,
    host: String,
    tx: Sender<Event>,
    events: Receiver<Event>,
    stop: Arc<AtomicBool>,
    reports: Reports,
    clock: ClockOffset,
    node: iceoryx2::node::Node<ipc::Svc>,
}

impl Ingress {
    /// The ports on `lane`, after every stage of this host is up: the ports it publishes
    /// have their consumers. `None` if no port is on the lane.
    pub fn open(
        part: &Graph,
        lane: Lane,
        session: &zenoh::Session,
        config: &iceoryx2::config::Config,
        reports: &Reports,
        stop: Arc<AtomicBool>,
    ) -> Result<Option<Ingress>, String> {
        let here = part.part_of.ok_or("a link runs in a host's part of a graph")?;
        let wanted: Vec<Wanted> = crate::graph::plan::ingress(part, here)
            .into_iter()
            .filter(|w| Lane::of(part, w.stage, w.port) == lane)
            .collect();
        if wanted.is_empty() {
            return Ok(None);
        }
        let node = ipc::node(config, &lane.thread("ingress")).map_err(String::from)?;
        let (tx, events) = crossbeam_channel::unbounded();
        let mut ports = Vec::new();
        for w in wanted {
            let stage = &part.stages[w.stage];
            let out = stage.kind.outputs[w.port];
            let name = format!("{}.{}", stage.name, out.name);
            let from = part.hosts[stage.host].name.clone();
            let report = super::egress::push_report(reports, &name, "in", vec![from.clone()]);
            let mut port = Port {
                key: crate::graph::keys::key(&part.name, &stage.name, out.name),
                name,
                from,
                specs: channel_specs(part, w.stage, w.port),
                out: None,
                fixed: out.msg.fixed_size,
                codec: if out.msg.fixed_size.is_none() { (out.msg.codec)() } else { None },
                capacity: 0,
                next: 1,
                run: 0,
                asking: false,
                ask_after: None,
                heard: None,
                down_since: None,
                ended: false,
                last_seq: 0,
                messages: 0,
                bytes: 0,
                lost: 0,
                outages: 0,
                down_s: 0.0,
                malformed: 0,
                latency: hdrhistogram::Histogram::new_with_bounds(1_000, 60_000_000_000, 3).expect("valid bounds"),
                report,
            };
            if let Some(size) = port.fixed {
                port.open(&node, size)?;
            }
            ports.push(port);
        }
        let host = part.hosts[here].name.clone();
        Ok(Some(Ingress {
            ports,
            session: session.clone(),
            host,
            tx,
            events,
            stop,
            reports: reports.clone(),
            clock: ClockOffset::default(),
            node,
        }))
    }

    /// Until every port has ended: by its producer's end of stream, or by a stop request here.
    /// A lane that cannot go on (this host's shared memory failed it) says so at once and
    /// shows its ports down, rather than "up" until the run ends.
    pub fn run(mut self) -> Result<(), String> {
        let ran = self.run_ports();
        if let Err(e) = &ran {
            eprintln!(
                "posewatch: {e}; the link's lane from host(s) {} stops here",
                self.ports.iter().map(|p| p.from.as_str()).collect::<Vec<_>>().join(", ")
            );
            let mut reports = self.reports.lock().unwrap_or_else(|p| p.into_inner());
            for p in self.ports.iter().filter(|p| !p.ended) {
                reports[p.report].state = "down";
            }
        }
        ran
    }

    fn run_ports(&mut self) -> Result<(), String> {
        while !self.ports.iter().all(|p| p.ended) {
            if self.stop.load(Ordering::Relaxed) {
                for k in 0..self.ports.len() {
                    self.end_here(k)?;
                }
                break;
            }
            for k in 0..self.ports.len() {
                if !self.ports[k].asking
                    && !self.ports[k].ended
                    && self.ports[k].ask_after.is_none_or(|t| Instant::now() >= t)
                {
                    self.ask(k)?;
                }
            }
            match self.events.recv_timeout(Duration::from_millis(100)) {
                // Read in place when it came in one piece (poses do); joined when fragmented.
                Ok(Event::Answer { port, bytes, asked_ns, got_ns }) => {
                    self.answered(port, &bytes.to_bytes(), asked_ns, got_ns)?
                }
                Ok(Event::Done { port, answers }) => {
                    let p = &mut self.ports[port];
                    p.asking = false;
                    p.ask_after = (answers == 0).then(|| Instant::now() + RETRY);
                }
                Err(_) => {}
            }
            self.watch_states();
            self.publish_reports();
        }
        // Tell the other hosts that everything arrived (a question from past the end), so
        // that they need not linger for us: once each port's last question is done.
        let mut told = vec![false; self.ports.len()];
        let deadline = Instant::now() + Duration::from_secs(2);
        while told.iter().any(|t| !t) && Instant::now() < deadline {
            for k in 0..self.ports.len() {
                if !told[k] && !self.ports[k].asking {
                    told[k] = self.ask(k).is_ok();
                }
            }
            if let Ok(Event::Done { port, .. }) = self.events.recv_timeout(Duration::from_millis(50)) {
                self.ports[port].asking = false;
            }
        }
        self.publish_reports();
        Ok(())
    }

    fn ask(&mut self, k: usize) -> Result<(), String> {
        let p = &mut self.ports[k];
        let selector = format!("{}?from={}", crate::graph::keys::question_key(&p.key, &self.host), p.next);
        let done = Done { tx: self.tx.clone(), port: k, answers: AtomicU32::new(0) };
        let tx = self.tx.clone();
        let asked_ns = monotonic_ns();
        self.session
            .get(selector.as_str())
            .consolidation(ConsolidationMode::None)
            .timeout(ASK_TIMEOUT)
            // Express: not held back for batching with other messages.
            .express(true)
            .callback(move |reply| {
                done.answers.fetch_add(1, Ordering::Relaxed);
                if let Ok(sample) = reply.result() {
                    let _ = tx.send(Event::Answer {
                        port: k,
                        bytes: sample.payload().clone(),
                        asked_ns,
                        got_ns: monotonic_ns(),
                    });
                }
            })
            .wait()
            .map_err(|e| format!("link: cannot ask for `{}` ({selector}): {e}", p.name))?;
        p.asking = true;
        Ok(())
    }

    fn answered(&mut self, k: usize, bytes: &[u8], asked_ns: u64, got_ns: u64) -> Result<(), String> {
        let (head, records) = match wire::read_batch(bytes) {
            Ok(batch) => batch,
            Err(e) => {
                self.malformed(k, &e);
                return Ok(());
            }
        };
        self.clock.sample(asked_ns, got_ns, head.sent_ns, head.held_ns);
        let p = &mut self.ports[k];
        p.heard = Some(Instant::now());
        if p.run != head.run {
            if p.run != 0 {
                eprintln!(
                    "posewatch: link: host {} started its run again; `{}` carries on from its first record",
                    p.from, p.name
                );
                p.next = head.oldest;
            }
            p.run = head.run;
        }
        for r in records {
            if r.rec < self.ports[k].next {
                continue;
            }
            match self.forward(k, &r) {
                Ok(()) => {}
                Err(Fault::Peer(e)) => self.malformed(k, &e),
                Err(Fault::Here(e)) => return Err(e),
            }
        }
        Ok(())
    }

    /// Counts what the other host sent that could not be read; says so the first time.
    fn malformed(&mut self, k: usize, e: &str) {
        let p = &mut self.ports[k];
        if p.malformed == 0 {
            eprintln!(
                "posewatch: link: `{}` from host {}: {e}; skipped, and any more like it counted as malformed",
                p.name, p.from
            );
        }
        p.malformed += 1;
    }

    /// Publishes a record here, as its producer would have.
    fn forward(&mut self, k: usize, r: &Record) -> Result<(), Fault> {
        let mut header = r.header;
        header.t_capture_ns = self.clock.here(header.t_capture_ns);
        for hop in header.hops.iter_mut().take(header.n_hops as usize) {
            hop.t_in_ns = self.clock.here(hop.t_in_ns);
            hop.t_out_ns = self.clock.here(hop.t_out_ns);
        }
        let node = &self.node;
        let p = &mut self.ports[k];
        p.lost += r.rec - p.next;
        p.next = r.rec + 1;
        if header.is_end() {
            return p.send_end(node, header).map_err(Fault::Here);
        }
        let len = match (p.fixed, p.codec.as_mut()) {
            (Some(n), _) => n,
            (None, Some(c)) => c.decoded_len(r.data).map_err(Fault::Peer)?,
            (None, None) => r.data.len(),
        };
        if p.fixed.is_some() && r.data.len() != len {
            return Err(Fault::Peer(format!(
                "a record of {} bytes where its message type has {len}: another version of posewatch on host {}?",
                r.data.len(),
                p.from
            )));
        }
        if p.out.is_none() {
            p.open(node, len).map_err(Fault::Here)?;
        }
        if len > p.capacity {
            return Err(Fault::Peer(format!(
                "a message of {len} bytes after one of {}: the other host's frames changed size",
                p.capacity
            )));
        }
        let out = p.out.as_mut().expect("opened");
        let mut loan = out.loan(len).map_err(|e| Fault::Here(e.message))?;
        match (p.fixed, p.codec.as_mut()) {
            // The loan goes back unsent: nothing half-decoded is published.
            (None, Some(c)) => c.decode(r.data, loan.payload_mut()).map_err(Fault::Peer)?,
            _ => loan.payload_mut().copy_from_slice(r.data),
        }
        out.send(loan, header).map_err(|e| Fault::Here(e.message))?;
        p.last_seq = header.port_seq;
        p.messages += 1;
        p.bytes += r.data.len() as u64;
        if let Some(last) = header.hops().last() {
            let _ = p.latency.record(monotonic_ns().saturating_sub(last.t_out_ns).max(1_000));
        }
        Ok(())
    }

    /// Ends port `k` here: its producer is on another host that can no longer say so.
    fn end_here(&mut self, k: usize) -> Result<(), String> {
        let node = &self.node;
        let p = &mut self.ports[k];
        if p.ended {
            return Ok(());
        }
        let header = Header { port_seq: p.last_seq, ..Header::end_of_stream() };
        p.send_end(node, header)
    }

    fn watch_states(&mut self) {
        for p in &mut self.ports {
            let silent = p.heard.is_some_and(|t| t.elapsed() > SILENT) && !p.ended;
            match (silent, p.down_since) {
                (true, None) => {
                    p.down_since = Some(Instant::now());
                    p.outages += 1;
                    eprintln!("posewatch: link: nothing from host {} for {:.1} s: `{}` is down; what is sent meanwhile waits there, and comes when the link is back", p.from, SILENT.as_secs_f64(), p.name);
                }
                (false, Some(since)) => {
                    p.down_s += since.elapsed().as_secs_f64();
                    p.down_since = None;
                    eprintln!(
                        "posewatch: link: `{}` from host {} is back after {:.1} s",
                        p.name,
                        p.from,
                        since.elapsed().as_secs_f64()
                    );
                }
                _ => {}
            }
        }
    }

    fn publish_reports(&self) {
        let mut reports = self.reports.lock().expect("a link thread panicked");
        for p in &self.ports {
            let r = &mut reports[p.report];
            r.messages = p.messages;
            r.bytes = p.bytes;
            r.lost = p.lost;
            r.outages = p.outages;
            r.malformed = p.malformed;
            r.down_s = p.down_s + p.down_since.map_or(0.0, |t| t.elapsed().as_secs_f64());
            r.state = if p.ended {
                "ended"
            } else if p.heard.is_none() {
                "waiting"
            } else if p.down_since.is_some() {
                "down"
            } else {
                "up"
            };
            if !p.latency.is_empty() {
                r.latency_p50_ms = p.latency.value_at_quantile(0.5) as f64 * 1e-6;
                r.latency_p99_ms = p.latency.value_at_quantile(0.99) as f64 * 1e-6;
                r.latency_max_ms = p.latency.max() as f64 * 1e-6;
            }
        }
    }
}

impl Port {
    fn open(&mut self, node: &iceoryx2::node::Node<ipc::Svc>, capacity: usize) -> Result<(), String> {
        self.out = Some(
            ipc::Out::open(node, &self.specs, capacity).map_err(|e| format!("link: `{}`: {}", self.name, e.message))?,
        );
        self.capacity = capacity;
        Ok(())
    }

    fn send_end(&mut self, node: &iceoryx2::node::Node<ipc::Svc>, header: Header) -> Result<(), String> {
        if self.out.is_none() {
            self.open(node, self.fixed.unwrap_or(0))?;
        }
        let out = self.out.as_mut().expect("opened");
        let loan = out.loan(0).map_err(String::from)?;
        out.send(loan, header).map_err(String::from)?;
        self.ended = true;
        Ok(())
    }
}
