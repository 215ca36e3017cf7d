//! The sending side of a host's link: it reads each of the host's ports that another host
//! reads, as one more consumer of it (the part's `link` stage), keeps what it took in a
//! bounded log per port, and answers the other hosts' questions from it (see [`super`]).
//!
//! It never holds back the producer: it takes every message at once. When a host stays
//! away, its records wait in the log; the log keeps the newest [`crate::graph::LOG_RECORDS`] (or the
//! host's `log_records`), and what
//! falls off before every reading host has it is counted as lost.

use std::collections::VecDeque;
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, Sender};
use zenoh::Wait;

use super::wire::{self, BatchHead};
use super::{Lane, Reports};
use crate::error::StageError;
use crate::graph::Graph;
use crate::graph::LOG_RECORDS;
use crate::message::Header;
use crate::observe::health::LinkReport;
use crate::os::clock::monotonic_ns;
use crate::os::wait::{EventFd, Waiter};
use crate::transport::codec::Codec;
use crate::transport::ipc::{self, bell_name};
use crate::transport::{Bell, InLink, InPort};

/// The longest a question is held with nothing to answer it: the asker hears at least this
/// often that the link is up.
pub const HOLD: Duration = Duration::from_millis(500);
/// And bytes, for ports of large messages (frames).
const LOG_BYTES: usize = 64 << 20;
/// One answer carries at most this much; the asker asks again at once for the rest.
const BATCH_BYTES: usize = 1 << 20;
/// After its inputs ended, how long the link waits for the other hosts to take what is left.
pub const LINGER: Duration = Duration::from_secs(60);
/// Questions waiting for the lane, all ports together; and held per port for records not
/// yet here. A reading host has one question out per port at a time, so these are far
/// beyond what honest hosts ask, and bound what others can make this host hold.
const MAX_QUESTIONS: usize = 256;
const MAX_HELD: usize = 64;

struct Record {
    rec: u64,
    header: Header,
    /// When the link took it (this host's clock).
    taken_ns: u64,
    data: Vec<u8>,
}

/// A question held until there is something to answer it with.
struct Asked {
    query: zenoh::query::Query,
    from: u64,
    since: Instant,
}

/// One port as the link sends it.
struct Port {
    name: String,
    input: InPort,
    policy: crate::transport::queue::QueuePolicy,
    /// The hosts that read it, and the first record number each still wants.
    hosts: Vec<(String, u64)>,
    log: VecDeque<Record>,
    log_bytes: usize,
    /// Buffers of records that went, reused.
    spare: Vec<Vec<u8>>,
    next: u64,
    ended: bool,
    codec: Option<Box<dyn Codec>>,
    /// At most one message a `1 / link_hz`, by the producer's capture time.
    every_ns: u64,
    last_ns: Option<u64>,
    asked: Vec<Asked>,
    /// The most records the log keeps.
    capacity: usize,
    /// Data messages logged, their bytes on the wire, and those dropped untaken.
    messages: u64,
    bytes: u64,
    dropped: u64,
    report: usize,
    _queryable: zenoh::query::Queryable<()>,
}

/// What a question brought: the port it is for, and the question.
type Question = (usize, zenoh::query::Query);

pub struct Egress {
    ports: Vec<Port>,
    bell: Bell,
    waiter: Waiter,
    questions: Receiver<Question>,
    rung: std::sync::Arc<EventFd>,
    run: u64,
    reports: Reports,
    batch: Vec<u8>,
    _node: iceoryx2::node::Node<ipc::Svc>,
}

/// Port `slot`'s questions, as zenoh hears them, queued for the lane's thread and its bell
/// rung. Full, the question is dropped unanswered (zenoh tells the asker, which asks again):
/// a peer asking faster than this lane answers costs memory no more.
fn offer(
    session: &zenoh::Session,
    key: &str,
    name: &str,
    tx: Sender<Question>,
    rung: std::sync::Arc<EventFd>,
    slot: usize,
) -> Result<zenoh::query::Queryable<()>, String> {
    let questions = crate::graph::keys::questions_of(key);
    session
        .declare_queryable(&questions)
        .callback(move |q| {
            if tx.try_send((slot, q)).is_ok() {
                rung.ring();
            }
        })
        .wait()
        .map_err(|e| format!("link: cannot offer `{name}` on zenoh ({questions}): {e}"))
}

impl Egress {
    /// Opens the link's inputs (the part's `link` stage) on `lane` and a zenoh queryable per
    /// port. Before any stage starts: the producers wait for every consumer, this one
    /// included. `None` if no port is on the lane.
    pub fn open(
        part: &Graph,
        lane: Lane,
        session: &zenoh::Session,
        config: &iceoryx2::config::Config,
        reports: &Reports,
        run: u64,
    ) -> Result<Option<Egress>, String> {
        let Some(link) = part.link_index() else { return Ok(None) };
        let decl = &part.stages[link];
        let on_lane = |input: &crate::graph::InputDecl| Lane::of(part, input.from_stage, input.from_port) == lane;
        if !decl.inputs.iter().any(on_lane) {
            return Ok(None);
        }
        let node = ipc::node(config, &lane.thread("egress")).map_err(String::from)?;
        let rung = std::sync::Arc::new(EventFd::new().map_err(String::from)?);
        let (tx, questions): (Sender<Question>, Receiver<Question>) = crossbeam_channel::bounded(MAX_QUESTIONS);
        let mut ports = Vec::new();
        for (k, input) in decl.inputs.iter().enumerate().filter(|(_, input)| on_lane(input)) {
            let (spec, reader) = crate::graph::channels::input_spec(part, link, k);
            let producer = &part.stages[input.from_stage];
            let out = producer.kind.outputs[input.from_port];
            let name = format!("{}.{}", producer.name, out.name);
            let key = crate::graph::keys::key(&part.name, &producer.name, out.name);
            let queryable = offer(session, &key, &name, tx.clone(), rung.clone(), ports.len())?;
            let hosts = part.reading_hosts(input.from_stage, input.from_port);
            let report = push_report(reports, &name, "out", hosts.clone());
            ports.push(Port {
                name,
                input: InPort::new(InLink::Ipc(
                    ipc::In::open(&node, &spec, reader, input.queue.depth).map_err(String::from)?,
                )),
                policy: input.queue.policy,
                hosts: hosts.into_iter().map(|h| (h, 1)).collect(),
                log: VecDeque::new(),
                log_bytes: 0,
                spare: Vec::new(),
                next: 1,
                ended: false,
                codec: if out.msg.fixed_size.is_none() { (out.msg.codec)() } else { None },
                every_ns: input.link_hz.map_or(0, |hz| (1e9 / hz) as u64),
                last_ns: None,
                asked: Vec::new(),
                capacity: part.part_of.map_or(LOG_RECORDS, |h| part.hosts[h].log_records),
                messages: 0,
                bytes: 0,
                dropped: 0,
                report,
                _queryable: queryable,
            });
        }
        let bell = Bell::Ipc(ipc::Bell::open(&node, &bell_name(&decl.name)).map_err(String::from)?);
        let waiter = Waiter::new().map_err(String::from)?;
        waiter.watch(bell.fd()).map_err(String::from)?;
        waiter.watch(rung.fd()).map_err(String::from)?;
        Ok(Some(Egress {
            ports,
            bell,
            waiter,
            questions,
            rung,
            run,
            reports: reports.clone(),
            batch: Vec::new(),
            _node: node,
        }))
    }

    /// Until every port has ended and every reading host has taken it all, or [`LINGER`]
    /// after the end for a host that stays away (after a stop request, `grace`; after a
    /// second one, not at all).
    pub fn run(mut self, grace: Duration) -> Result<(), String> {
        let mut all_ended_at: Option<Instant> = None;
        loop {
            self.bell.drain().map_err(String::from)?;
            self.rung.drain();
            for k in 0..self.ports.len() {
                self.take(k).map_err(|e| format!("link: `{}`: {}", self.ports[k].name, e.message))?;
            }
            while let Ok((k, query)) = self.questions.try_recv() {
                self.asked(k, query);
            }
            for k in 0..self.ports.len() {
                self.answer(k);
            }
            self.publish_reports();
            if self.ports.iter().all(|p| p.ended) {
                let since = *all_ended_at.get_or_insert_with(Instant::now);
                if self.ports.iter().all(|p| p.hosts.iter().all(|(_, want)| *want >= p.next)) {
                    break;
                }
                let linger = if crate::os::signals::stop_requested() { grace.min(LINGER) } else { LINGER };
                if since.elapsed() > linger || crate::os::signals::stop_now() {
                    let left: Vec<String> = self
                        .ports
                        .iter()
                        .flat_map(|p| {
                            p.hosts
                                .iter()
                                .filter(|(_, w)| *w < p.next)
                                .map(move |(h, w)| format!("`{}` to host {h}: {} records", p.name, p.next - w))
                        })
                        .collect();
                    eprintln!(
                        "posewatch: link: the run ended {:.0} s ago and these were never taken: {}",
                        since.elapsed().as_secs_f64(),
                        left.join(", ")
                    );
                    break;
                }
            }
            // Asleep only on a quiet bell: a ring found now is for a record not yet taken.
            if !self.bell.drain().map_err(String::from)? {
                self.waiter.wait(Some(monotonic_ns() + 100_000_000), None).map_err(String::from)?;
            }
        }
        // Questions still held are answered by dropping them: the asker hears the end.
        self.ports.iter_mut().for_each(|p| p.asked.clear());
        self.publish_reports();
        Ok(())
    }

    /// Takes what waits on port `k` into its log.
    fn take(&mut self, k: usize) -> Result<(), StageError> {
        let p = &mut self.ports[k];
        while !p.ended {
            let (msg, _skipped) = p.input.recv_policy(p.policy)?;
            let Some(msg) = msg else { break };
            let header = *msg.header();
            if header.is_end() {
                p.ended = true;
                let data = p.buffer();
                p.push(header, data);
                continue;
            }
            if p.every_ns > 0 && p.last_ns.is_some_and(|last| header.t_capture_ns < last + p.every_ns) {
                continue;
            }
            p.last_ns = Some(header.t_capture_ns);
            let mut data = p.buffer();
            match p.codec.as_mut() {
                Some(codec) => codec.encode(msg.payload(), &mut data).map_err(StageError::from)?,
                None => data.extend_from_slice(msg.payload()),
            }
            p.messages += 1;
            p.bytes += data.len() as u64;
            p.push(header, data);
        }
        Ok(())
    }

    fn asked(&mut self, k: usize, query: zenoh::query::Query) {
        let p = &mut self.ports[k];
        let params = query.parameters();
        let from = params.get("from").and_then(|v| v.parse::<u64>().ok()).unwrap_or(1).max(1);
        let asked = query.key_expr().as_str();
        if let Some(h) = p.hosts.iter_mut().find(|(name, _)| crate::graph::keys::asked_by(asked, name)) {
            h.1 = h.1.max(from);
        }
        p.forget_taken();
        if p.asked.len() >= MAX_HELD {
            p.asked.remove(0);
        }
        p.asked.push(Asked { query, from, since: Instant::now() });
    }

    /// Answers every question on port `k` that it can answer now, or has held long enough.
    fn answer(&mut self, k: usize) {
        let p = &mut self.ports[k];
        let mut held = Vec::new();
        for asked in p.asked.drain(..) {
            let has = p.next > asked.from;
            if !has && !p.ended && asked.since.elapsed() < HOLD {
                held.push(asked);
                continue;
            }
            let head = BatchHead {
                run: self.run,
                sent_ns: monotonic_ns(),
                held_ns: asked.since.elapsed().as_nanos() as u64,
                oldest: p.log.front().map_or(p.next, |r| r.rec),
                next: p.next,
            };
            let mut size = 0;
            let records = p.log.iter().filter(|r| r.rec >= asked.from).take_while(|r| {
                size += r.data.len() + 256;
                size <= BATCH_BYTES || size == r.data.len() + 256
            });
            wire::write_batch(
                &mut self.batch,
                head,
                records.map(|r| (r.rec, &r.header, r.taken_ns, r.data.as_slice())),
            );
            // A reply that cannot go (the asker gone) is the asker's to ask again.
            // Express: not held back for batching with other messages.
            let _ = asked.query.reply(asked.query.key_expr().clone(), self.batch.as_slice()).express(true).wait();
        }
        p.asked = held;
    }

    fn publish_reports(&self) {
        let mut reports = self.reports.lock().expect("a link thread panicked");
        for p in &self.ports {
            let r = &mut reports[p.report];
            r.messages = p.messages;
            r.bytes = p.bytes;
            r.lost = p.dropped;
            r.state = if p.ended && p.hosts.iter().all(|(_, w)| *w >= p.next) {
                "ended"
            } else if p.hosts.iter().any(|(_, w)| *w > 1) {
                "up"
            } else {
                "waiting"
            };
        }
    }
}

impl Port {
    /// An empty buffer for a record, one that went before if there is one.
    fn buffer(&mut self) -> Vec<u8> {
        let mut data = self.spare.pop().unwrap_or_default();
        data.clear();
        data
    }

    /// Logs a message, its header and its bytes for the wire; the oldest record goes when
    /// the log is full, counted as lost if a host had not taken it.
    fn push(&mut self, header: Header, data: Vec<u8>) {
        self.log_bytes += data.len();
        self.log.push_back(Record { rec: self.next, header, taken_ns: monotonic_ns(), data });
        self.next += 1;
        while self.log.len() > self.capacity || self.log_bytes > LOG_BYTES && self.log.len() > 1 {
            let old = self.log.pop_front().expect("not empty");
            if self.hosts.iter().any(|(_, want)| *want <= old.rec) {
                self.dropped += 1;
            }
            self.drop_record(old);
        }
    }

    /// Drops the records every reading host has.
    fn forget_taken(&mut self) {
        let all_have = self.hosts.iter().map(|(_, want)| *want).min().unwrap_or(u64::MAX);
        while self.log.front().is_some_and(|r| r.rec < all_have) {
            let old = self.log.pop_front().expect("not empty");
            self.drop_record(old);
        }
    }

    fn drop_record(&mut self, old: Record) {
        self.log_bytes -= old.data.len();
        if self.spare.len() < 64 {
            self.spare.push(old.data);
        }
    }
}

pub(super) fn push_report(reports: &Reports, port: &str, direction: &'static str, hosts: Vec<String>) -> usize {
    let mut r = reports.lock().expect("a link thread panicked");
    r.push(LinkReport { port: port.to_string(), direction, hosts, state: "waiting", ..Default::default() });
    r.len() - 1
}
