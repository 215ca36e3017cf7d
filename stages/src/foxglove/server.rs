//! The WebSocket server behind the `foxglove` stage, on std::net: a thread accepts, a thread
//! serves each client. The stage publishes through the [`Hub`]; a channel is made, and
//! advertised to every client, on its topic's first message, as an MCAP file makes its
//! channels. A message is encoded only if a client has subscribed to its topic (or it is
//! latched, see [`crate::ros2::latched`]: then it is kept, and sent to each later
//! subscriber).
//!
//! Every connection passes [`crate::dashboard::access`] first (its Host, and the token
//! beyond loopback), in the handshake. Each client has a bounded queue: what a slow one
//! cannot take is dropped for it and counted, and one that stops reading is closed after
//! [`WRITE_TIMEOUT`]. The stage never waits for a client, only for the hub's lock.

use std::collections::HashMap;
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::Duration;

use crossbeam_channel::{bounded, Receiver, RecvTimeoutError, Sender, TrySendError};
use tungstenite::handshake::server::{ErrorResponse, Request as Handshake, Response};
use tungstenite::http::{HeaderValue, StatusCode};
use tungstenite::{Message as Frame, WebSocket};

use super::{advertise, message_data, parse_request, server_info, status, Channel, Request, SUBPROTOCOL};
use crate::dashboard::access::{Access, Credentials};
use crate::dashboard::server::readable;
use crate::ros2::cdr::Cdr;
use crate::ros2::{latched, Message, Sink};

/// Clients at once; one more is closed unanswered.
const MAX_CLIENTS: usize = 16;
/// Messages waiting for one client: compare's bursts (the poses of its warm-up, and every
/// pose again under a new estimate of the offsets) are some hundreds of poses of 5 messages.
const QUEUE: usize = 4096;
/// How long a client may take over its handshake, and over each write.
const HANDSHAKE_DEADLINE: Duration = Duration::from_secs(2);
const WRITE_TIMEOUT: Duration = Duration::from_secs(2);
/// How long a closing client has to answer our close.
const CLOSE_GRACE: Duration = Duration::from_millis(500);
/// How often a client's thread looks at its socket for requests, and at the stop flag.
const POLL: Duration = Duration::from_millis(20);

/// The stage's side of the server.
pub struct Hub {
    shared: Arc<Shared>,
    addr: SocketAddr,
    accept: Option<JoinHandle<()>>,
    cdr: Cdr,
}

struct Shared {
    state: Mutex<State>,
    access: Access,
    server_name: String,
    session: String,
    stop: AtomicBool,
    clients: AtomicUsize,
    /// Messages a client's full queue did not take.
    dropped: AtomicU64,
}

#[derive(Default)]
struct State {
    channels: Vec<Channel>,
    by_topic: HashMap<String, u32>,
    clients: HashMap<u64, Client>,
    next_client: u64,
    /// The last message of each latched channel: its time and its CDR.
    latched: HashMap<u32, (u64, Arc<[u8]>)>,
}

struct Client {
    tx: Sender<Out>,
    /// Channel id → the client's subscription id.
    subscriptions: HashMap<u32, u32>,
}

enum Out {
    Text(String),
    Data { subscription: u32, receive_ns: u64, payload: Arc<[u8]> },
}

impl Hub {
    /// Listens on `listen` (`HOST:PORT`; port 0 takes a free one) for whom `access` admits,
    /// with a channel for each of `topics` (a topic and a message of its type) from the
    /// start; `name` is the server's, as Foxglove shows it.
    pub fn start(listen: &str, access: Access, name: String, topics: &[(&str, Message)]) -> Result<Hub, String> {
        let listener = TcpListener::bind(listen).map_err(|e| format!("listen = \"{listen}\": cannot listen there: {e} (another run's foxglove stage? give another port, or port 0 for any free one)"))?;
        listener.set_nonblocking(true).map_err(|e| format!("listen = \"{listen}\": {e}"))?;
        let addr = listener.local_addr().map_err(|e| format!("listen = \"{listen}\": {e}"))?;
        let session = format!("{}", posewatch_engine::os::clock::wall_anchor_ns());
        let mut state = State::default();
        for (topic, msg) in topics {
            state.add_channel(topic, msg);
        }
        let shared = Arc::new(Shared {
            state: Mutex::new(state),
            access,
            server_name: name,
            session,
            stop: AtomicBool::new(false),
            clients: AtomicUsize::new(0),
            dropped: AtomicU64::new(0),
        });
        let s = shared.clone();
        let accept = std::thread::Builder::new()
            .name("foxglove".into())
            .spawn(move || accept_loop(listener, s))
            .map_err(|e| format!("cannot start the foxglove stage's thread: {e}"))?;
        Ok(Hub { shared, addr, accept: Some(accept), cdr: Cdr::default() })
    }

    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// Whether any client takes `topic` now: if none does, its message need not be made.
    pub fn wanted(&self, topic: &str) -> bool {
        let s = self.shared.lock();
        s.by_topic.get(topic).is_some_and(|id| s.clients.values().any(|c| c.subscriptions.contains_key(id)))
    }

    pub fn clients(&self) -> usize {
        self.shared.clients.load(Ordering::SeqCst)
    }

    pub fn dropped(&self) -> u64 {
        self.shared.dropped.load(Ordering::SeqCst)
    }

    /// Closes every client's connection and stops listening.
    pub fn stop(&mut self) {
        self.shared.stop.store(true, Ordering::SeqCst);
        if let Some(t) = self.accept.take() {
            let _ = t.join();
        }
    }
}

impl Drop for Hub {
    fn drop(&mut self) {
        self.stop();
    }
}

impl Sink for Hub {
    /// Each message goes at its stamp: Foxglove orders a live connection's messages by the
    /// time each frame gives, and the publish time is on the camera's clock.
    fn publish(&mut self, topic: &str, msg: &Message, _publish_ns: u64) -> Result<(), String> {
        let receive_ns = msg.stamp().ns();
        let mut s = self.shared.lock();
        let channel = match s.by_topic.get(topic) {
            Some(&id) => id,
            None => s.add_channel(topic, msg),
        };
        let to: Vec<(Sender<Out>, u32)> =
            s.clients.values().filter_map(|c| c.subscriptions.get(&channel).map(|&sub| (c.tx.clone(), sub))).collect();
        let keep = latched(topic);
        if to.is_empty() && !keep {
            return Ok(());
        }
        self.cdr.reset();
        msg.encode(&mut self.cdr);
        let payload: Arc<[u8]> = self.cdr.as_bytes().into();
        if keep {
            s.latched.insert(channel, (receive_ns, payload.clone()));
        }
        drop(s);
        for (tx, subscription) in to {
            let data = Out::Data { subscription, receive_ns, payload: payload.clone() };
            if let Err(TrySendError::Full(_)) = tx.try_send(data) {
                self.shared.dropped.fetch_add(1, Ordering::SeqCst);
            }
        }
        Ok(())
    }
}

impl Shared {
    /// The state, even if a client's thread panicked holding it: every change to it is whole.
    fn lock(&self) -> MutexGuard<'_, State> {
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }
}

impl State {
    /// A new channel for `topic`, advertised to every client.
    fn add_channel(&mut self, topic: &str, msg: &Message) -> u32 {
        let id = self.channels.len() as u32 + 1;
        let channel = Channel { id, topic: topic.to_string(), schema_name: msg.type_name(), schema: msg.schema() };
        let text = advertise([&channel]);
        for c in self.clients.values() {
            let _ = c.tx.try_send(Out::Text(text.clone()));
        }
        self.channels.push(channel);
        self.by_topic.insert(topic.to_string(), id);
        id
    }
}

/// The server's threads run at idle priority: a client's frames wait for the stages.
fn accept_loop(listener: TcpListener, shared: Arc<Shared>) {
    if let Err(e) = posewatch_engine::os::priority::give_way() {
        eprintln!("foxglove: {e}; it runs at normal priority");
    }
    let mut threads: Vec<JoinHandle<()>> = Vec::new();
    while !shared.stop.load(Ordering::SeqCst) {
        threads.retain(|t| !t.is_finished());
        if !readable(&listener, POLL * 5) {
            continue;
        }
        while let Ok((stream, _)) = listener.accept() {
            if shared.clients.fetch_add(1, Ordering::SeqCst) >= MAX_CLIENTS {
                shared.clients.fetch_sub(1, Ordering::SeqCst);
                continue;
            }
            let s = shared.clone();
            match std::thread::Builder::new().name("foxglove-client".into()).spawn(move || {
                serve(stream, &s);
                s.clients.fetch_sub(1, Ordering::SeqCst);
            }) {
                Ok(t) => threads.push(t),
                Err(_) => eprintln!("foxglove: cannot start a thread for a client"),
            }
        }
    }
    // Each sees the flag within a poll, says goodbye and closes.
    for t in threads {
        let _ = t.join();
    }
}

fn serve(stream: TcpStream, shared: &Shared) {
    let _ = stream.set_read_timeout(Some(HANDSHAKE_DEADLINE));
    let _ = stream.set_write_timeout(Some(WRITE_TIMEOUT));
    let _ = stream.set_nodelay(true);
    let Ok(mut ws) = tungstenite::accept_hdr(stream, |req: &Handshake, resp: Response| admit(shared, req, resp)) else {
        return;
    };
    let (id, rx) = join(shared);
    let _ = run(&mut ws, shared, id, &rx);
    shared.lock().clients.remove(&id);
    goodbye(&mut ws);
}

/// The close handshake: ours, then the client's answer (for a while), so that the socket
/// closes with nothing unread and the client sees an orderly close, not a reset.
fn goodbye(ws: &mut Socket) {
    let _ = ws.get_ref().set_read_timeout(Some(CLOSE_GRACE));
    if ws.close(None).is_err() {
        return;
    }
    let deadline = std::time::Instant::now() + CLOSE_GRACE;
    while std::time::Instant::now() < deadline {
        if let Err(
            tungstenite::Error::ConnectionClosed | tungstenite::Error::AlreadyClosed | tungstenite::Error::Io(_),
        ) = ws.read()
        {
            return;
        }
    }
}

/// The handshake's checks: the access's, then the subprotocol, which the answer names.
fn admit(shared: &Shared, req: &Handshake, mut resp: Response) -> Result<Response, ErrorResponse> {
    let header = |name: &str| req.headers().get(name).and_then(|v| v.to_str().ok());
    let credentials = Credentials {
        host: header("host"),
        query: req.uri().query().unwrap_or(""),
        cookie: header("cookie"),
        authorization: header("authorization"),
    };
    let refuse = |status: StatusCode, message: String| {
        let mut r = ErrorResponse::new(Some(message + "\n"));
        *r.status_mut() = status;
        r
    };
    if let Err(r) = shared.access.admit(&credentials) {
        let status = StatusCode::from_bytes(&r.status.as_bytes()[..3]).unwrap_or(StatusCode::FORBIDDEN);
        return Err(refuse(status, r.message));
    }
    let offered = header("sec-websocket-protocol").unwrap_or("");
    if !offered.split(',').any(|p| p.trim() == SUBPROTOCOL) {
        return Err(refuse(
            StatusCode::BAD_REQUEST,
            format!("subprotocols offered: `{offered}`; this is a Foxglove WebSocket server: offer {SUBPROTOCOL}"),
        ));
    }
    resp.headers_mut().insert("sec-websocket-protocol", HeaderValue::from_static(SUBPROTOCOL));
    Ok(resp)
}

/// Registers a client, its first messages the server's name and every channel so far.
fn join(shared: &Shared) -> (u64, Receiver<Out>) {
    let (tx, rx) = bounded(QUEUE);
    let mut s = shared.lock();
    let _ = tx.try_send(Out::Text(server_info(&shared.server_name, &shared.session)));
    if !s.channels.is_empty() {
        let _ = tx.try_send(Out::Text(advertise(&s.channels)));
    }
    let id = s.next_client;
    s.next_client += 1;
    s.clients.insert(id, Client { tx, subscriptions: HashMap::new() });
    (id, rx)
}

type Socket = WebSocket<TcpStream>;

/// Until the run ends, the client goes, or it stops reading.
fn run(ws: &mut Socket, shared: &Shared, id: u64, rx: &Receiver<Out>) -> Result<(), tungstenite::Error> {
    // From here a read waits only for the rest of a frame that has begun.
    let _ = ws.get_ref().set_read_timeout(Some(WRITE_TIMEOUT));
    while !shared.stop.load(Ordering::SeqCst) {
        match rx.recv_timeout(POLL) {
            Ok(out) => {
                ws.write(frame(out))?;
                while let Ok(out) = rx.try_recv() {
                    ws.write(frame(out))?;
                }
                ws.flush()?;
            }
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => return Ok(()),
        }
        if readable(ws.get_ref(), Duration::ZERO) && !requests(ws, shared, id)? {
            return Ok(());
        }
    }
    Ok(())
}

/// Every request the client has sent, answered; false once it has closed. One read of the
/// socket may bring several, which wait in the WebSocket's buffer where `readable` does not
/// see them: so it reads until the socket has no more, without waiting.
fn requests(ws: &mut Socket, shared: &Shared, id: u64) -> Result<bool, tungstenite::Error> {
    ws.get_ref().set_nonblocking(true)?;
    let open = loop {
        match ws.read() {
            Ok(Frame::Text(text)) => answer(shared, id, &text),
            Ok(Frame::Close(_)) => break Ok(false),
            Ok(_) => {}
            Err(tungstenite::Error::Io(e)) if e.kind() == std::io::ErrorKind::WouldBlock => break Ok(true),
            Err(e) => break Err(e),
        }
    };
    ws.get_ref().set_nonblocking(false)?;
    // A ping's pong.
    ws.flush()?;
    open
}

fn frame(out: Out) -> Frame {
    match out {
        Out::Text(t) => Frame::text(t),
        Out::Data { subscription, receive_ns, payload } => {
            Frame::binary(message_data(subscription, receive_ns, &payload))
        }
    }
}

/// A client's request, done; what cannot be done is answered with a status message.
fn answer(shared: &Shared, id: u64, text: &str) {
    let mut s = shared.lock();
    let State { clients, by_topic, latched, .. } = &mut *s;
    let Some(client) = clients.get_mut(&id) else { return };
    let tx = client.tx.clone();
    let tell = |level: u8, message: String| {
        let _ = tx.try_send(Out::Text(status(level, &message)));
    };
    match parse_request(text) {
        Ok(Request::Subscribe(subs)) => {
            for (sub, channel) in subs {
                if !by_topic.values().any(|&c| c == channel) {
                    tell(2, format!("subscription {sub}: channel {channel} has not been advertised"));
                    continue;
                }
                client.subscriptions.insert(channel, sub);
                if let Some((t, payload)) = latched.get(&channel) {
                    let data = Out::Data { subscription: sub, receive_ns: *t, payload: payload.clone() };
                    let _ = tx.try_send(data);
                }
            }
        }
        Ok(Request::Unsubscribe(subs)) => client.subscriptions.retain(|_, sub| !subs.contains(sub)),
        Ok(Request::Other(op)) => tell(1, format!("op `{op}` is not supported: this server only publishes")),
        Err(e) => tell(2, format!("a request this server cannot read: {e}")),
    }
}
