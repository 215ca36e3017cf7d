//! The dashboard's HTTP server, on std::net: a thread accepts (and reads the run's health
//! twice a second), a thread serves each browser. Routes:
//! - `/`: the page;
//! - `/events`: the live stream, as server-sent events (`hello`, then `samples`, `stats`,
//!   `health`, `frame` as they change, and `end` when the run ends). A browser that comes
//!   back sends the last id it had (`Last-Event-ID`, or `?after=ID`) and gets what it
//!   missed, as far as the board's history reaches;
//! - `/frame.jpg`: the latest preview frame;
//! - `/state.json`: the latest of everything, for a script.
//!
//! Every request passes [`super::access`] first (its Host, and the token beyond loopback).
//! A browser that stops reading is dropped after [`WRITE_TIMEOUT`], one that does not finish
//! its request after [`REQUEST_DEADLINE`]; live streams are counted apart from the rest, so
//! the page still loads while they are all taken. Nothing a browser does reaches the stage,
//! which only ever waits for the board's lock.

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::os::fd::AsRawFd;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use posewatch_engine::observe::feed::HealthFeed;
use serde_json::json;

use super::access::{Access, Credentials};
use super::{events, Blackboard, Entry, Seen, PAGE};

/// Connections served at once, whatever they do; one more is closed unanswered. Each holds a
/// thread for at most [`REQUEST_DEADLINE`] unless it is a stream.
const MAX_CONNECTIONS: usize = 160;
/// Live streams at once, among those; one more is answered 503, and pages still load.
const MAX_STREAMS: usize = 32;
/// How long a browser may take to send its whole request (a browser sends it at once), and
/// to take each write.
const REQUEST_DEADLINE: Duration = Duration::from_secs(2);
const WRITE_TIMEOUT: Duration = Duration::from_secs(2);
/// The health's refresh, and the longest a stream stays silent (a comment keeps it open
/// and finds a browser that has gone).
const TICK: Duration = Duration::from_millis(500);
/// Compared poses in one `samples` event.
const CHUNK: usize = 500;
/// How long the end waits for the browsers to be told.
const END_GRACE: Duration = Duration::from_secs(2);

pub struct Server {
    addr: SocketAddr,
    stop: Arc<AtomicBool>,
    clients: Arc<AtomicUsize>,
    accept: Option<JoinHandle<()>>,
}

/// What every browser's thread needs.
struct Shared {
    board: Arc<Blackboard>,
    names: Arc<[String]>,
    graph: String,
    access: Access,
    clients: Arc<AtomicUsize>,
    streams: AtomicUsize,
}

impl Server {
    /// Listens on `listen` (`HOST:PORT`; port 0 takes a free one) and serves `board` to whom
    /// `access` admits.
    pub fn start(
        listen: &str,
        access: Access,
        board: Arc<Blackboard>,
        feed: HealthFeed,
        graph: String,
    ) -> Result<Server, String> {
        let listener = TcpListener::bind(listen).map_err(|e| format!("listen = \"{listen}\": cannot listen there: {e} (another run's dashboard? give another port, or port 0 for any free one)"))?;
        listener.set_nonblocking(true).map_err(|e| format!("listen = \"{listen}\": {e}"))?;
        let addr = listener.local_addr().map_err(|e| format!("listen = \"{listen}\": {e}"))?;
        let stop = Arc::new(AtomicBool::new(false));
        let clients = Arc::new(AtomicUsize::new(0));
        let shared = Arc::new(Shared {
            board,
            names: feed.names.clone(),
            graph,
            access,
            clients: clients.clone(),
            streams: AtomicUsize::new(0),
        });
        let flag = stop.clone();
        let accept = std::thread::Builder::new()
            .name("dashboard".into())
            .spawn(move || accept_loop(listener, shared, feed, flag))
            .map_err(|e| format!("cannot start the dashboard's thread: {e}"))?;
        Ok(Server { addr, stop, clients, accept: Some(accept) })
    }

    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// After [`Blackboard::end`]: gives the browsers a moment to be told, then stops listening.
    pub fn stop(&mut self) {
        let deadline = Instant::now() + END_GRACE;
        while self.clients.load(Ordering::SeqCst) > 0 && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(20));
        }
        self.halt();
    }

    /// Stops listening and waits for the accepting thread (at most one tick).
    fn halt(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.accept.take() {
            let _ = t.join();
        }
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        self.halt();
    }
}

/// The server's threads run at idle priority: on a core the graph shares, a browser's JSON
/// and JPEG wait for the stages, never the other way round. (The threads it starts inherit it.)
fn accept_loop(listener: TcpListener, shared: Arc<Shared>, feed: HealthFeed, stop: Arc<AtomicBool>) {
    if let Err(e) = posewatch_engine::os::priority::give_way() {
        eprintln!("dashboard: {e}; it runs at normal priority");
    }
    let mut health = match feed.reader("dashboard-health") {
        Ok(r) => Some(r),
        Err(e) => {
            eprintln!("dashboard: the stages' health cannot be shown: {e}");
            None
        }
    };
    let mut next_health = Instant::now();
    while !stop.load(Ordering::SeqCst) {
        if Instant::now() >= next_health {
            next_health = Instant::now() + TICK;
            if let Some(h) = health.as_mut() {
                let now = h.read().to_vec();
                let links: Vec<_> = h.links().copied().collect();
                let mut s = shared.board.lock();
                if s.health != now || s.links != links {
                    s.health = now;
                    s.links = links;
                    s.health_version += 1;
                    drop(s);
                    shared.board.tell();
                }
            }
        }
        if !readable(&listener, next_health.saturating_duration_since(Instant::now())) {
            continue;
        }
        while let Ok((stream, _)) = listener.accept() {
            let shared = shared.clone();
            // Closed unanswered: an answer could block on a peer that does not read.
            if shared.clients.fetch_add(1, Ordering::SeqCst) >= MAX_CONNECTIONS {
                shared.clients.fetch_sub(1, Ordering::SeqCst);
                continue;
            }
            let spawned = std::thread::Builder::new().name("dashboard-client".into()).spawn(move || {
                serve(stream, &shared);
                shared.clients.fetch_sub(1, Ordering::SeqCst);
            });
            if spawned.is_err() {
                eprintln!("dashboard: cannot start a thread for a browser");
            }
        }
    }
}

/// Whether a listener has a connection waiting, or a stream bytes to read (or its end),
/// within `timeout`.
pub fn readable(socket: &impl AsRawFd, timeout: Duration) -> bool {
    let mut fd = libc::pollfd { fd: socket.as_raw_fd(), events: libc::POLLIN, revents: 0 };
    // SAFETY: poll on one descriptor we own, with a valid pollfd.
    unsafe { libc::poll(&mut fd, 1, timeout.as_millis().min(i32::MAX as u128) as i32) > 0 }
}

/// What a browser asked for: the path, its query, the id it last had, and what
/// [`Access`] reads.
pub struct Request {
    pub path: String,
    pub query: String,
    pub last_event_id: Option<u64>,
    pub host: Option<String>,
    pub cookie: Option<String>,
    pub authorization: Option<String>,
}

fn read_request(stream: &mut TcpStream) -> Result<Request, String> {
    let deadline = Instant::now() + REQUEST_DEADLINE;
    let mut buf = [0u8; 8192];
    let mut n = 0;
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        if left.is_zero() {
            return Err(format!("the request took over {} s", REQUEST_DEADLINE.as_secs_f64()));
        }
        stream.set_read_timeout(Some(left)).map_err(|e| e.to_string())?;
        let got = stream.read(&mut buf[n..]).map_err(|e| e.to_string())?;
        if got == 0 {
            return Err("closed before a whole request".into());
        }
        n += got;
        match parse_head(&buf[..n])? {
            Some(req) => return Ok(req),
            None if n < buf.len() => continue,
            None => return Err(format!("request head over {} bytes", buf.len())),
        }
    }
}

/// A request head as a browser (or anyone) sent it: the request, None while it is not
/// whole yet, or why it is not one the dashboard serves. Public for the fuzz target: these
/// are the first bytes a stranger controls.
pub fn parse_head(bytes: &[u8]) -> Result<Option<Request>, String> {
    let mut headers = [httparse::EMPTY_HEADER; 32];
    let mut req = httparse::Request::new(&mut headers);
    match req.parse(bytes) {
        Ok(httparse::Status::Complete(_)) => {
            if req.method != Some("GET") {
                return Err(format!("method {:?}: only GET is served", req.method));
            }
            let target = req.path.unwrap_or("/");
            let (path, query) = target.split_once('?').unwrap_or((target, ""));
            let header = |name: &str| {
                req.headers
                    .iter()
                    .find(|h| h.name.eq_ignore_ascii_case(name))
                    .and_then(|h| std::str::from_utf8(h.value).ok())
                    .map(|v| v.trim().to_string())
            };
            let last_event_id = header("last-event-id").and_then(|v| v.parse().ok());
            Ok(Some(Request {
                path: path.to_string(),
                query: query.to_string(),
                last_event_id,
                host: header("host"),
                cookie: header("cookie"),
                authorization: header("authorization"),
            }))
        }
        Ok(httparse::Status::Partial) => Ok(None),
        Err(e) => Err(format!("not an HTTP request: {e}")),
    }
}

fn serve(mut stream: TcpStream, shared: &Shared) {
    let _ = stream.set_write_timeout(Some(WRITE_TIMEOUT));
    let _ = stream.set_nodelay(true);
    let req = match read_request(&mut stream) {
        Ok(r) => r,
        Err(e) => {
            let _ = reply(&stream, "400 Bad Request", "text/plain", format!("{e}\n").as_bytes());
            return;
        }
    };
    let credentials = Credentials {
        host: req.host.as_deref(),
        query: &req.query,
        cookie: req.cookie.as_deref(),
        authorization: req.authorization.as_deref(),
    };
    let token_in_query = match shared.access.admit(&credentials) {
        Ok(q) => q,
        Err(r) => {
            let _ = reply(&stream, r.status, "text/plain", format!("{}\n", r.message).as_bytes());
            return;
        }
    };
    let _ = match req.path.as_str() {
        "/" | "/index.html" => {
            let keep = if token_in_query { shared.access.cookie_header() } else { String::new() };
            reply_with(&stream, "200 OK", "text/html; charset=utf-8", &keep, PAGE.as_bytes())
        }
        "/events" => {
            if shared.streams.fetch_add(1, Ordering::SeqCst) >= MAX_STREAMS {
                shared.streams.fetch_sub(1, Ordering::SeqCst);
                let _ = reply(
                    &stream,
                    "503 Service Unavailable",
                    "text/plain",
                    format!("{MAX_STREAMS} live streams are open on this dashboard already\n").as_bytes(),
                );
                return;
            }
            let streamed = stream_events(&mut stream, shared, after(&req));
            shared.streams.fetch_sub(1, Ordering::SeqCst);
            streamed
        }
        "/frame.jpg" => match jpeg(&shared.board) {
            Some(bytes) => reply(&stream, "200 OK", "image/jpeg", &bytes),
            None => reply(&stream, "404 Not Found", "text/plain", b"no frame yet\n"),
        },
        "/state.json" => reply(&stream, "200 OK", "application/json", state_json(shared).as_bytes()),
        _ => reply(&stream, "404 Not Found", "text/plain", b"not here: try /\n"),
    };
}

/// The last id a returning browser had: its header, else `?after=ID`.
fn after(req: &Request) -> u64 {
    req.last_event_id
        .or_else(|| req.query.split('&').find_map(|kv| kv.strip_prefix("after=")).and_then(|v| v.parse().ok()))
        .unwrap_or(0)
}

fn reply(stream: &TcpStream, status: &str, kind: &str, body: &[u8]) -> std::io::Result<()> {
    reply_with(stream, status, kind, "", body)
}

/// `headers`: more header lines, each ending in CRLF.
fn reply_with(mut stream: &TcpStream, status: &str, kind: &str, headers: &str, body: &[u8]) -> std::io::Result<()> {
    write!(stream, "HTTP/1.1 {status}\r\nContent-Type: {kind}\r\nContent-Length: {}\r\nCache-Control: no-store\r\nConnection: close\r\n{headers}\r\n", body.len())?;
    stream.write_all(body)?;
    stream.flush()
}

/// The live stream, until the run ends or the browser goes.
fn stream_events(stream: &mut TcpStream, shared: &Shared, after: u64) -> std::io::Result<()> {
    write!(stream, "HTTP/1.1 200 OK\r\nContent-Type: text/event-stream\r\nCache-Control: no-store\r\nConnection: keep-alive\r\n\r\nretry: 1000\n\n")?;
    let mut text = String::with_capacity(64 * 1024);
    events::sse(&mut text, "hello", None, &events::hello(&shared.names, &shared.graph));
    stream.write_all(text.as_bytes())?;
    let mut seen = Seen::default();
    {
        // An id from another run (the graph was started again) is not resumed from.
        let s = shared.board.lock();
        seen.sample = if after <= s.received { after } else { 0 };
    }
    let mut fresh: Vec<Entry> = Vec::with_capacity(CHUNK);
    loop {
        text.clear();
        let (gap, stats, health, frame, ended) = {
            let s = shared.board.wait_past(seen, TICK);
            fresh.clear();
            // Ids are consecutive, so the first one wanted is found by arithmetic.
            let first = s.samples.front().map_or(s.received + 1, |e| e.id);
            let gap = seen.sample + 1 < first && seen.sample > 0 && seen.sample < s.received;
            let skip = (seen.sample + 1).saturating_sub(first) as usize;
            fresh.extend(s.samples.iter().skip(skip).take(CHUNK));
            if let Some(last) = fresh.last() {
                seen.sample = last.id;
            }
            let stats =
                (seen.stats != s.stats_version).then(|| s.stats.map(|(st, made)| events::stats(&st, made))).flatten();
            let health = (seen.health != s.health_version).then(|| events::health(&shared.names, &s.health, &s.links));
            let frame = (seen.preview != s.preview.version).then(|| events::frame(&s.preview));
            (seen.stats, seen.health, seen.preview) = (s.stats_version, s.health_version, s.preview.version);
            // The end is said once every pose before it has gone out.
            let ended = s.ended && seen.sample >= s.received;
            (gap, stats, health, frame, ended)
        };
        if gap {
            events::sse(&mut text, "gap", None, &json!({ "resumed_after": fresh.first().map_or(0, |e| e.id - 1) }));
        }
        if !fresh.is_empty() {
            events::sse(&mut text, "samples", Some(seen.sample), &events::samples(&fresh, now_ms()));
        }
        for (name, v) in [("stats", stats), ("health", health), ("frame", frame)] {
            if let Some(v) = v {
                events::sse(&mut text, name, None, &v);
            }
        }
        if ended {
            events::sse(&mut text, "end", None, &json!({ "samples": seen.sample }));
        }
        if text.is_empty() {
            text.push_str(":\n\n");
        }
        stream.write_all(text.as_bytes())?;
        if ended {
            return stream.flush();
        }
    }
}

/// The preview as JPEG, made once per preview for every browser that asks.
fn jpeg(board: &Blackboard) -> Option<Vec<u8>> {
    let (version, w, h, channels, pixels) = {
        let s = board.lock();
        let p = &s.preview;
        if p.version == 0 {
            return None;
        }
        if p.jpeg_version == p.version {
            return Some(p.jpeg.clone());
        }
        (p.version, p.width, p.height, p.channels, p.pixels.clone())
    };
    let bytes = encode_jpeg(w, h, channels, &pixels)
        .map_err(|e| eprintln!("dashboard: cannot make the preview's JPEG: {e}"))
        .ok()?;
    let mut s = board.lock();
    if s.preview.version == version {
        s.preview.jpeg = bytes.clone();
        s.preview.jpeg_version = version;
    }
    Some(bytes)
}

fn encode_jpeg(w: u32, h: u32, channels: u32, pixels: &[u8]) -> Result<Vec<u8>, String> {
    use opencv::core::VectorToVec;
    let mut out = opencv::core::Vector::<u8>::new();
    crate::vision::jpeg::encode(w, h, channels, w * channels, pixels, 80, &mut out)?;
    Ok(out.to_vec())
}

fn state_json(shared: &Shared) -> String {
    let s = shared.board.lock();
    let last: Vec<Entry> = s.samples.iter().rev().take(1).copied().collect();
    json!({
        "hello": events::hello(&shared.names, &shared.graph),
        "received": s.received,
        "latest": events::samples(&last, now_ms())["samples"],
        "stats": s.stats.map(|(st, made)| events::stats(&st, made)),
        "health": events::health(&shared.names, &s.health, &s.links),
        "frame": (s.preview.version > 0).then(|| events::frame(&s.preview)),
        "ended": s.ended,
    })
    .to_string()
}

/// The wall clock, ms since the Unix epoch (what a browser's Date.now() reads), on the run's
/// anchor like every other stamp of the run.
pub fn now_ms() -> f64 {
    posewatch_engine::os::clock::wall_us() as f64 / 1e3
}
